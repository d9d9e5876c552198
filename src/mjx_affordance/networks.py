"""Generic network layers: PyTorch-initialised dense layers and functional ``Network`` pairs.

Every module is written for ONE example (no batch axis) and is vmapped by the caller, e.g. over the
control grid: ``jax.vmap(proposer.apply, in_axes=(None, None, 0))(params, features, grid)``. The
factories return ``Network(init, apply)`` pairs whose params are plain pytrees (nested dicts). Each
robot's networks (``robots/<name>/networks.py``) are built from these; activations are ELU
(alpha = 1) and the init is PyTorch's default, as in the original.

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


class Network(NamedTuple):
    """A functional network: ``init(key) -> params`` and ``apply(params, *inputs, ...)``."""

    init: Callable[[jax.Array], Params]
    apply: Callable[..., Any]


def dropout_network(module: nn.Module, *example_inputs: jax.Array) -> Network:
    """A Network whose apply takes an optional key: dropout is on iff a key is given."""

    def init(key: jax.Array) -> Params:
        return module.init(key, *example_inputs)["params"]

    def apply(params: Params, *inputs: jax.Array, key: jax.Array | None = None) -> jax.Array:
        rngs = None if key is None else {"dropout": key}
        return module.apply({"params": params}, *inputs, deterministic=key is None, rngs=rngs)

    return Network(init, apply)


def plain_network(module: nn.Module, *example_inputs: jax.Array) -> Network:
    """A Network whose apply forwards its inputs (and keyword arguments) to the module."""

    def init(key: jax.Array) -> Params:
        return module.init(key, *example_inputs)["params"]

    def apply(params: Params, *inputs: jax.Array, **kwargs: Any) -> Any:
        return module.apply({"params": params}, *inputs, **kwargs)

    return Network(init, apply)
