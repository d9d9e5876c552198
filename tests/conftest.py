"""Test configuration: the CPU XLA flag before JAX starts, strict numerics, shared fixtures."""

import pathlib

from mjx_affordance import platform

# The persistent compilation cache lets tests (and the notebooks they run) that build the same
# programs in new closures or new processes skip recompiling.
platform.configure(compilation_cache=str(pathlib.Path.home() / ".cache/mjx_affordance/jax-tests"))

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
