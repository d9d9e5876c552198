"""Predictor, proposer and depth-encoder networks of both experiments (original-code.md 2.6, 3.4).

Every module is written for ONE example (no batch axis) and is vmapped by the caller, e.g. over the
control grid: ``jax.vmap(proposer.apply, in_axes=(None, None, 0))(params, features, grid)``. The
factories return ``Network(init, apply)`` pairs whose params are plain pytrees (nested dicts).
Layer names follow the original (p1...p8, d1...d6, dprop) and the default sizes reproduce its
parameter counts. Activations are ELU (alpha = 1) and the init is PyTorch's default.

Dropout and input noise are active only when ``apply`` gets a ``key``. Under vmap, pass one key per
example (``jax.random.split(key, batch)``, mapped over): a shared key gives every example the same
dropout mask and noise.
"""

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

Params = Any  # a pytree of arrays

# The hexapod predictor's raw sigma at the start of every rollout: sigma^2 = ELU(-4) + 1.001
# ~ 0.0193 (original-code.md 3.4).
INITIAL_RAW_SIGMA = -4.0

# Reacher sizes (original-code.md 2.6): 24 x 24 depth image, 8 joints, 8 link end positions x xyz.
REACHER_DEPTH_SIZE = 576
REACHER_ACTION_SIZE = 8
REACHER_OUTCOME_SIZE = 24
# Hexapod sizes (original-code.md 3.4): 24 sensors, 18 joints x (cos, sin) clock coefficients.
HEXAPOD_STATE_SIZE = 24
HEXAPOD_ACTION_SIZE = 36
# Both experiments use a 2-D control space omega.
CONTROL_DIMS = 2


def torch_uniform_init(fan_in: int) -> Callable[..., jax.Array]:
    """PyTorch's default Linear/Conv1d init of weights and biases, U(+-1/sqrt(fan_in)).

    Args:
      fan_in: the layer's input size.

    Returns:
      An initializer ``init(key, shape, dtype=float32) -> [shape]``.
    """
    bound = 1.0 / math.sqrt(fan_in)

    def init(key: jax.Array, shape: tuple[int, ...], dtype: Any = jnp.float32) -> jax.Array:
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


class TorchDense(nn.Module):
    """An affine layer for one example, x [fan_in] -> x @ kernel + bias [features], PyTorch init."""

    features: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        init = torch_uniform_init(x.shape[-1])
        kernel = self.param("kernel", init, (x.shape[-1], self.features))
        bias = self.param("bias", init, (self.features,))
        return x @ kernel + bias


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
    outcome_size: int = REACHER_OUTCOME_SIZE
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
    action_size: int = REACHER_ACTION_SIZE

    @nn.compact
    def __call__(self, features: jax.Array, omega: jax.Array) -> jax.Array:
        def layer(name: str, h: jax.Array) -> jax.Array:
            return nn.elu(TorchDense(self.hidden, name=name)(h))

        z = layer("d1", jnp.concatenate([features, omega]))
        z = z + layer("d3", layer("d2", z))
        z = z + layer("d5", layer("d4", z))
        z = layer("d6", z)
        return jnp.tanh(TorchDense(self.action_size, name="dprop")(z))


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
    action_size: int = HEXAPOD_ACTION_SIZE
    # Bound on every coefficient (the original's 0.3 * tanh): amplitude < 0.3 * sqrt(2) < 0.5 limit.
    action_scale: float = 0.3

    @nn.compact
    def __call__(self, state: jax.Array, omega: jax.Array) -> jax.Array:
        h = nn.elu(TorchDense(self.hidden, name="d1")(jnp.concatenate([state, omega])))
        h = nn.elu(TorchDense(self.hidden, name="d2")(h))
        return self.action_scale * jnp.tanh(TorchDense(self.action_size, name="dprop")(h))


class Network(NamedTuple):
    """A functional network: ``init(key) -> params`` and ``apply(params, *inputs, ...)``."""

    init: Callable[[jax.Array], Params]
    apply: Callable[..., Any]


class ReacherNetworks(NamedTuple):
    """encoder.apply(params, depth [576], key=None) -> features [512];
    predictor.apply(params, features [512], action [8], key=None) -> outcome [24];
    proposer.apply(params, features [512], omega [2]) -> action [8]."""

    encoder: Network
    predictor: Network
    proposer: Network


class HexapodNetworks(NamedTuple):
    """predictor.apply(params, state [24], raw_sigma [24], action [36], key=None)
    -> (next_state [24], next_raw_sigma [24]);
    proposer.apply(params, state [24], omega [2]) -> action [36]."""

    predictor: Network
    proposer: Network


def _dropout_network(module: nn.Module, *example_inputs: jax.Array) -> Network:
    """A Network whose apply takes an optional key: dropout is on iff a key is given."""

    def init(key: jax.Array) -> Params:
        return module.init(key, *example_inputs)["params"]

    def apply(params: Params, *inputs: jax.Array, key: jax.Array | None = None) -> jax.Array:
        rngs = None if key is None else {"dropout": key}
        return module.apply({"params": params}, *inputs, deterministic=key is None, rngs=rngs)

    return Network(init, apply)


def _plain_network(module: nn.Module, *example_inputs: jax.Array) -> Network:
    """A Network whose apply forwards its inputs (and keyword arguments) to the module."""

    def init(key: jax.Array) -> Params:
        return module.init(key, *example_inputs)["params"]

    def apply(params: Params, *inputs: jax.Array, **kwargs: Any) -> Any:
        return module.apply({"params": params}, *inputs, **kwargs)

    return Network(init, apply)


def make_reacher_networks(
    encoder_hidden: int = 512,
    predictor_hidden: int = 512,
    proposer_hidden: int = 128,
    dropout: float = 0.1,
    *,
    depth_size: int = REACHER_DEPTH_SIZE,
    action_size: int = REACHER_ACTION_SIZE,
    outcome_size: int = REACHER_OUTCOME_SIZE,
    control_dims: int = CONTROL_DIMS,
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
    encoder = _dropout_network(DepthEncoder(encoder_hidden, dropout), depth)
    predictor = _dropout_network(
        ReacherPredictor(predictor_hidden, outcome_size, dropout),
        features,
        jnp.zeros((action_size,)),
    )
    proposer = _plain_network(
        ReacherProposer(proposer_hidden, action_size), features, jnp.zeros((control_dims,))
    )
    return ReacherNetworks(encoder, predictor, proposer)


def make_hexapod_networks(
    predictor_hidden: int = 256,
    proposer_hidden: int = 128,
    *,
    state_size: int = HEXAPOD_STATE_SIZE,
    action_size: int = HEXAPOD_ACTION_SIZE,
    control_dims: int = CONTROL_DIMS,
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
    predictor = _plain_network(
        HexapodPredictor(predictor_hidden, residual_scale, input_noise_std),
        state,
        jnp.full((state_size,), INITIAL_RAW_SIGMA),
        jnp.zeros((action_size,)),
    )
    proposer = _plain_network(
        HexapodProposer(proposer_hidden, action_size, action_scale),
        state,
        jnp.zeros((control_dims,)),
    )
    return HexapodNetworks(predictor, proposer)
