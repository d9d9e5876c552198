"""The reacher's depth encoder, predictor and proposer (original-code.md 2.6).

Layer names follow the original (p1...p8, d1...d6, dprop) and the default sizes reproduce its
parameter counts (``networks.py`` has the conventions).
"""

from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from mjx_affordance import networks
from mjx_affordance.networks import TorchDense

# Sizes (original-code.md 2.6): 24 x 24 depth image, 8 joints, 8 link end positions x xyz.
DEPTH_SIZE = 576
ACTION_SIZE = 8
OUTCOME_SIZE = 24


class DepthEncoder(nn.Module):
    """Reacher p1: features = drop(ELU(p1(depth))), depth [D_in] -> [hidden].

    The input is the normalised linear depth image, flattened; the original's ``1 - s`` on its
    z-buffer values is not applied. The proposer reads these features (see ReacherProposer).
    """

    hidden: int = 512
    dropout: float = 0.1

    @nn.compact
    def __call__(self, depth: jax.Array, deterministic: bool = True) -> jax.Array:
        h = nn.elu(TorchDense(self.hidden, name="p1")(depth))
        return nn.Dropout(self.dropout)(h, deterministic=deterministic)


class ReacherPredictor(nn.Module):
    """Reacher p2-p8: (features [hidden], action [A]) -> absolute link end positions [outcome_size].

    h = z + drop(ELU(p3(drop(ELU(p2 z))))); h = cat[h, a]; h = drop(ELU(p5(drop(ELU(p4 h)))));
    h = h + drop(ELU(p7(drop(ELU(p6 h))))); y = p8(h). Dropout is on only if not deterministic.
    """

    hidden: int = 512
    outcome_size: int = OUTCOME_SIZE
    dropout: float = 0.1

    @nn.compact
    def __call__(
        self, features: jax.Array, action: jax.Array, deterministic: bool = True
    ) -> jax.Array:
        def layer(name: str, h: jax.Array) -> jax.Array:
            h = nn.elu(TorchDense(self.hidden, name=name)(h))
            return nn.Dropout(self.dropout)(h, deterministic=deterministic)

        h = features + layer("p3", layer("p2", features))
        h = jnp.concatenate([h, action])
        h = layer("p5", layer("p4", h))
        h = h + layer("p7", layer("p6", h))
        return TorchDense(self.outcome_size, name="p8")(h)


class ReacherProposer(nn.Module):
    """Reacher proposer: (features [F], omega [C]) -> absolute target joint angles [A] in (-1, 1).

    The features are the DepthEncoder's output under the predictor's encoder params. The caller
    computes them once per state and wraps them in ``jax.lax.stop_gradient``: the proposer never
    trains the encoder (in the original, p1 is not in the proposer's optimiser).
    """

    hidden: int = 128
    action_size: int = ACTION_SIZE

    @nn.compact
    def __call__(self, features: jax.Array, omega: jax.Array) -> jax.Array:
        def layer(name: str, h: jax.Array) -> jax.Array:
            return nn.elu(TorchDense(self.hidden, name=name)(h))

        z = layer("d1", jnp.concatenate([features, omega]))
        z = z + layer("d3", layer("d2", z))
        z = z + layer("d5", layer("d4", z))
        z = layer("d6", z)
        return jnp.tanh(TorchDense(self.action_size, name="dprop")(z))


class ReacherNetworks(NamedTuple):
    """encoder.apply(params, depth [576], key=None) -> features [512];
    predictor.apply(params, features [512], action [8], key=None) -> outcome [24];
    proposer.apply(params, features [512], omega [2]) -> action [8]."""

    encoder: networks.Network
    predictor: networks.Network
    proposer: networks.Network


def make_networks(
    encoder_hidden: int = 512,
    predictor_hidden: int = 512,
    proposer_hidden: int = 128,
    dropout: float = 0.1,
    *,
    depth_size: int = DEPTH_SIZE,
    action_size: int = ACTION_SIZE,
    outcome_size: int = OUTCOME_SIZE,
    control_dims: int = 2,
) -> ReacherNetworks:
    """The reacher's encoder, predictor and proposer (original-code.md 2.6).

    With the defaults, encoder + predictor hold 1 887 768 parameters and the proposer 149 512, as
    in the original. Dropout (rate ``dropout`` after every ELU of encoder and predictor) is applied
    when ``apply`` gets a ``key``; the proposer has none.

    Args:
      encoder_hidden: width of p1, i.e. the feature size.
      predictor_hidden: width of p2-p7; must equal encoder_hidden (p2/p3 is a residual block on
        the features).
      proposer_hidden: width of d1-d6.
      dropout: dropout rate.
      depth_size: flattened depth image size.
      action_size: number of joints.
      outcome_size: predicted outputs (link end positions).
      control_dims: dimension of omega.

    Returns:
      ReacherNetworks(encoder, predictor, proposer).

    Raises:
      ValueError: if predictor_hidden != encoder_hidden.
    """
    if predictor_hidden != encoder_hidden:
        raise ValueError(
            f"predictor_hidden ({predictor_hidden}) must equal encoder_hidden ({encoder_hidden}): "
            "the first predictor block is a residual on the encoder features"
        )
    depth = jnp.zeros((depth_size,))
    features = jnp.zeros((encoder_hidden,))
    encoder = networks.dropout_network(DepthEncoder(encoder_hidden, dropout), depth)
    predictor = networks.dropout_network(
        ReacherPredictor(predictor_hidden, outcome_size, dropout),
        features,
        jnp.zeros((action_size,)),
    )
    proposer = networks.plain_network(
        ReacherProposer(proposer_hidden, action_size), features, jnp.zeros((control_dims,))
    )
    return ReacherNetworks(encoder, predictor, proposer)
