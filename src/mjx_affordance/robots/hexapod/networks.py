"""The hexapod's recurrent one-step predictor and its proposer (original-code.md 3.4).

Layer names follow the original and the default sizes reproduce its parameter counts
(``networks.py`` has the conventions).
"""

from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from mjx_affordance import networks
from mjx_affordance.networks import TorchDense

# The predictor's raw sigma at the start of every rollout: sigma^2 = ELU(-4) + 1.001 ~ 0.0193
# (original-code.md 3.4).
INITIAL_RAW_SIGMA = -4.0
# Sizes (original-code.md 3.4): 24 sensors, 18 joints x (cos, sin) clock coefficients.
STATE_SIZE = 24
ACTION_SIZE = 36


class HexapodPredictor(nn.Module):
    """One recurrent step of the hexapod predictor (original-code.md 3.4).

    ns = cat[state, raw_sigma]; u = cat[action + eps_a, ns + eps_n]; h = ELU(p1 u);
    h += ELU(p3(ELU(p2 h))); h += ELU(p5(ELU(p4 h))); ns <- ns + residual_scale * p6(h).
    The noise eps ~ N(0, input_noise_std^2), fresh per call, enters only p1's input: the residual
    base stays clean. Start a rollout from raw_sigma = INITIAL_RAW_SIGMA.
    """

    hidden: int = 256
    # Scale of the residual update of mean and raw sigma (the original's 0.2 * p6).
    residual_scale: float = 0.2
    # Std of the Gaussian input noise used while training the predictor (the original's 0.02).
    input_noise_std: float = 0.02

    @nn.compact
    def __call__(
        self,
        state: jax.Array,
        raw_sigma: jax.Array,
        action: jax.Array,
        key: jax.Array | None = None,
    ) -> tuple[jax.Array, jax.Array]:
        ns = jnp.concatenate([state, raw_sigma])
        noisy_action, noisy_ns = action, ns
        if key is not None:
            action_key, state_key = jax.random.split(key)
            noise_a = jax.random.normal(action_key, action.shape, action.dtype)
            noise_n = jax.random.normal(state_key, ns.shape, ns.dtype)
            noisy_action = action + self.input_noise_std * noise_a
            noisy_ns = ns + self.input_noise_std * noise_n

        def layer(name: str, h: jax.Array) -> jax.Array:
            return nn.elu(TorchDense(self.hidden, name=name)(h))

        h = layer("p1", jnp.concatenate([noisy_action, noisy_ns]))
        h = h + layer("p3", layer("p2", h))
        h = h + layer("p5", layer("p4", h))
        ns = ns + self.residual_scale * TorchDense(ns.shape[0], name="p6")(h)
        return ns[: state.shape[0]], ns[state.shape[0] :]


class HexapodProposer(nn.Module):
    """Hexapod proposer: (state [S], omega [C]) -> clock coefficients [A], |a| < action_scale.

    a = action_scale * tanh(dprop(ELU(d2(ELU(d1 cat[state, omega]))))). The 36 outputs are the cos
    (first 18) and sin (last 18) coefficients of the joint targets.
    """

    hidden: int = 128
    action_size: int = ACTION_SIZE
    # Bound on every coefficient (the original's 0.3 * tanh): amplitude < 0.3 * sqrt(2) < 0.5 limit.
    action_scale: float = 0.3

    @nn.compact
    def __call__(self, state: jax.Array, omega: jax.Array) -> jax.Array:
        h = nn.elu(TorchDense(self.hidden, name="d1")(jnp.concatenate([state, omega])))
        h = nn.elu(TorchDense(self.hidden, name="d2")(h))
        return self.action_scale * jnp.tanh(TorchDense(self.action_size, name="dprop")(h))


class HexapodNetworks(NamedTuple):
    """predictor.apply(params, state [24], raw_sigma [24], action [36], key=None)
    -> (next_state [24], next_raw_sigma [24]);
    proposer.apply(params, state [24], omega [2]) -> action [36]."""

    predictor: networks.Network
    proposer: networks.Network


def make_networks(
    predictor_hidden: int = 256,
    proposer_hidden: int = 128,
    *,
    state_size: int = STATE_SIZE,
    action_size: int = ACTION_SIZE,
    control_dims: int = 2,
    residual_scale: float = 0.2,
    input_noise_std: float = 0.02,
    action_scale: float = 0.3,
) -> HexapodNetworks:
    """The hexapod's recurrent one-step predictor and its proposer (original-code.md 3.4).

    With the defaults the predictor holds 297 264 parameters and the proposer 24 612, as in the
    original. Input noise is applied when ``predictor.apply`` gets a ``key``.

    Args:
      predictor_hidden: width of p1-p5 (the original's HIDDEN2).
      proposer_hidden: width of d1, d2 (the original's HIDDEN).
      state_size: sensors per state.
      action_size: clock coefficients per action.
      control_dims: dimension of omega.
      residual_scale: scale of the predictor's residual update.
      input_noise_std: std of the predictor's input noise.
      action_scale: bound on the proposer's outputs.

    Returns:
      HexapodNetworks(predictor, proposer).
    """
    state = jnp.zeros((state_size,))
    predictor = networks.plain_network(
        HexapodPredictor(predictor_hidden, residual_scale, input_noise_std),
        state,
        jnp.full((state_size,), INITIAL_RAW_SIGMA),
        jnp.zeros((action_size,)),
    )
    proposer = networks.plain_network(
        HexapodProposer(proposer_hidden, action_size, action_scale),
        state,
        jnp.zeros((control_dims,)),
    )
    return HexapodNetworks(predictor, proposer)
