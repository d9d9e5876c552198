"""Test configuration: the CPU XLA flag before JAX starts, strict numerics, shared fixtures."""

from mjx_affordance import platform

platform.configure()

import jax  # noqa: E402
import pytest  # noqa: E402

# MJX itself relies on implicit rank promotion, so "raise" cannot be global; the pure-JAX modules'
# tests use `strict_numerics` to turn it on locally.


@pytest.fixture
def strict_numerics():
    with jax.numpy_rank_promotion("raise"):
        yield


@pytest.fixture(scope="session")
def reacher_model():
    from mjx_affordance.envs import reacher

    return reacher.make_model()
