"""The Ant's learner: the hexapod's (``hexapod/learner.py``: Gaussian NLL over recurrent
multi-step unrolls, the proposer's spread steps), with the Ant's networks.

The hexapod's learner touches the body only through its networks (passed in the model) and the
sensors' xy scale (0.1, the Ant's too: constants.py), so every step is reused as it is.
"""

import jax

from mjx_affordance import grid
from mjx_affordance.robots.ant import networks
from mjx_affordance.robots.ant.config import AntConfig
from mjx_affordance.robots.hexapod import learner as hexapod_learner

AntModel = hexapod_learner.HexapodModel  # (nets, grid [G, 2], side, symmetric, sensor_velocity)

init_params = hexapod_learner.init_params
displacement = hexapod_learner.displacement
predict_rollout = hexapod_learner.predict_rollout
predictor_loss = hexapod_learner.predictor_loss
held_out_size = hexapod_learner.held_out_size
make_predictor_epoch = hexapod_learner.make_predictor_epoch
make_test_metrics = hexapod_learner.make_test_metrics
make_optimizers = hexapod_learner.make_optimizers
proposer_loss = hexapod_learner.proposer_loss
make_proposer_steps = hexapod_learner.make_proposer_steps


def make_model(config: AntConfig) -> AntModel:
    """The networks and control grid of a config."""
    nets = networks.make_networks(
        predictor_hidden=config.predictor_hidden,
        proposer_hidden=config.proposer_hidden,
        residual_scale=config.residual_scale,
        input_noise_std=config.input_noise_std,
        action_scale=config.action_scale,
        state_size=config.state_size,
    )
    control = grid.make_control_grid(
        config.grid_side, config.grid_dims, symmetric=config.symmetric_grid
    )
    return AntModel(nets, control, config.grid_side, config.symmetric_grid, config.sensor_velocity)


def example_key() -> jax.Array:
    """A fixed key for examples and compiles."""
    return jax.random.key(0)
