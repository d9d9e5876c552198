"""The Ant's networks: the hexapod's recurrent one-step predictor and closed-loop proposer
(``hexapod/networks.py``) at the Ant's sizes (14 or 20 sensors, 24 torque coefficients)."""

from mjx_affordance.robots.ant import constants as AC
from mjx_affordance.robots.hexapod import networks as hexapod_networks

INITIAL_RAW_SIGMA = hexapod_networks.INITIAL_RAW_SIGMA
AntNetworks = hexapod_networks.HexapodNetworks


def make_networks(
    predictor_hidden: int = 256,
    proposer_hidden: int = 128,
    *,
    state_size: int = AC.SENSOR_SIZE,
    residual_scale: float = 0.2,
    input_noise_std: float = 0.02,
    action_scale: float = AC.RANDOM_ACTION_SCALE,
) -> AntNetworks:
    """The hexapod's networks (``hexapod_networks.make_networks``) with 24 actions.

    Returns:
      AntNetworks(predictor, proposer): ``predictor.apply(params, state [S], raw_sigma [S],
      action [24], key=None)``, ``proposer.apply(params, state [S], omega [2]) -> action [24]``.
    """
    return hexapod_networks.make_networks(
        predictor_hidden, proposer_hidden, state_size=state_size, action_size=AC.ACTION_SIZE,
        residual_scale=residual_scale, input_noise_std=input_noise_std,
        action_scale=action_scale,
    )  # fmt: skip
