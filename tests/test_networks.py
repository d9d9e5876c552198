"""Tests of networks.py: parameter counts, init, vmap == loop, noise/dropout, rollout gradients."""

import jax
import jax.numpy as jnp
import jax.test_util
import numpy as np
import pytest

from mjx_affordance.robots.hexapod import networks as hexapod_networks
from mjx_affordance.robots.reacher import networks as reacher_networks

# Rank promotion "raise" for the whole module (the fixture is in conftest.py).
pytestmark = pytest.mark.usefixtures("strict_numerics")

BATCH = 3


def _count(params) -> int:
    return sum(leaf.size for leaf in jax.tree.leaves(params))


# Small widths keep compilation short; test_parameter_counts_match_original covers the defaults.
@pytest.fixture(scope="module")
def reacher():
    return reacher_networks.make_networks(
        encoder_hidden=32, predictor_hidden=32, proposer_hidden=16
    )


@pytest.fixture(scope="module")
def reacher_params(reacher):
    keys = jax.random.split(jax.random.key(0), 3)
    return tuple(net.init(k) for net, k in zip(reacher, keys, strict=True))


@pytest.fixture(scope="module")
def hexapod():
    return hexapod_networks.make_networks(predictor_hidden=16, proposer_hidden=16)


@pytest.fixture(scope="module")
def hexapod_params(hexapod):
    keys = jax.random.split(jax.random.key(1))
    return tuple(net.init(k) for net, k in zip(hexapod, keys, strict=True))


def _normal(seed: int, *shape: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=shape).astype(np.float32)


def _assert_vmap_equals_loop(apply, params, batched_args):
    """vmap(apply) over the leading axis of every arg == stacking single calls, both under jit."""
    batched = jax.jit(jax.vmap(apply, in_axes=(None,) + (0,) * len(batched_args)))
    single = jax.jit(apply)
    expected = [single(params, *(a[i] for a in batched_args)) for i in range(BATCH)]
    expected = jax.tree.map(lambda *xs: jnp.stack(xs), *expected)
    got = batched(params, *batched_args)
    jax.tree.map(lambda g, e: np.testing.assert_allclose(g, e, rtol=1e-5, atol=1e-6), got, expected)
    return got


def test_parameter_counts_match_original():
    reacher, hexapod = reacher_networks.make_networks(), hexapod_networks.make_networks()
    key = jax.random.key(0)
    shapes = lambda net: jax.eval_shape(net.init, key)
    # 576*512+512 + 2*(512*512+512) + (520*512+512) + 3*(512*512+512) + (512*24+24) = 1 887 768.
    assert _count(shapes(reacher.encoder)) + _count(shapes(reacher.predictor)) == 1_887_768
    # 514*128+128 + 5*(128*128+128) + 128*8+8 = 149 512.
    assert _count(shapes(reacher.proposer)) == 149_512
    # 84*256+256 + 4*(256*256+256) + 256*48+48 = 297 264.
    assert _count(shapes(hexapod.predictor)) == 297_264
    # 26*128+128 + 128*128+128 + 128*36+36 = 24 612.
    assert _count(shapes(hexapod.proposer)) == 24_612


def test_init_is_pytorch_default(hexapod_params):
    for name, layer in hexapod_params[0].items():
        bound = 1.0 / np.sqrt(layer["kernel"].shape[0])
        for leaf in (layer["kernel"], layer["bias"]):
            assert np.max(np.abs(leaf)) <= bound, name
            assert np.max(np.abs(leaf)) > 0.5 * bound, name  # uses the range (P(fail) < 2e-5)


def test_mismatched_reacher_widths_raise():
    with pytest.raises(ValueError, match="predictor_hidden"):
        reacher_networks.make_networks(encoder_hidden=64, predictor_hidden=32)


def test_reacher_vmap_equals_loop(reacher, reacher_params):
    """encoder -> proposer -> predictor for one example (the proposer training path)."""

    def one_example(params, depth, omega):
        encoder_params, predictor_params, proposer_params = params
        features = jax.lax.stop_gradient(reacher.encoder.apply(encoder_params, depth))
        action = reacher.proposer.apply(proposer_params, features, omega)
        return action, reacher.predictor.apply(predictor_params, features, action)

    depth = np.random.default_rng(3).uniform(size=(BATCH, reacher_networks.DEPTH_SIZE))
    omega = _normal(5, BATCH, 2)
    action, outcome = _assert_vmap_equals_loop(one_example, reacher_params, (depth, omega))
    assert action.shape == (BATCH, reacher_networks.ACTION_SIZE)
    assert outcome.shape == (BATCH, reacher_networks.OUTCOME_SIZE)
    assert np.all(np.abs(action) < 1.0)


def test_reacher_dropout_only_with_key(reacher, reacher_params):
    predictor_params = reacher_params[1]
    features, action = _normal(7, BATCH, 32), _normal(8, BATCH, 8)
    deterministic = jax.jit(jax.vmap(reacher.predictor.apply, in_axes=(None, 0, 0)))
    dropped = jax.jit(
        jax.vmap(
            lambda p, f, a, k: reacher.predictor.apply(p, f, a, key=k), in_axes=(None, 0, 0, 0)
        )
    )
    clean = deterministic(predictor_params, features, action)
    # One key per example: identical inputs get different dropout masks.
    same_features = np.repeat(features[:1], BATCH, axis=0)
    same_action = np.repeat(action[:1], BATCH, axis=0)
    keys = jax.random.split(jax.random.key(9), BATCH)
    noisy = dropped(predictor_params, same_features, same_action, keys)
    assert not np.allclose(noisy[0], noisy[1])
    assert not np.allclose(noisy[0], clean[0])
    # The same key reproduces the same mask.
    np.testing.assert_array_equal(
        noisy, dropped(predictor_params, same_features, same_action, keys)
    )


def test_hexapod_vmap_equals_loop(hexapod, hexapod_params):
    """proposer -> one noisy predictor step for one example."""

    def one_example(params, state, raw_sigma, omega, noise_key):
        predictor_params, proposer_params = params
        action = hexapod.proposer.apply(proposer_params, state, omega)
        return action, hexapod.predictor.apply(
            predictor_params, state, raw_sigma, action, key=noise_key
        )

    state = _normal(11, BATCH, hexapod_networks.STATE_SIZE)
    raw_sigma = np.full((BATCH, hexapod_networks.STATE_SIZE), hexapod_networks.INITIAL_RAW_SIGMA)
    omega = _normal(12, BATCH, 2)
    noise_keys = jax.random.split(jax.random.key(13), BATCH)
    action, (mean, sigma) = _assert_vmap_equals_loop(
        one_example, hexapod_params, (state, raw_sigma, omega, noise_keys)
    )
    assert action.shape == (BATCH, hexapod_networks.ACTION_SIZE)
    assert mean.shape == sigma.shape == (BATCH, hexapod_networks.STATE_SIZE)
    assert np.all(np.abs(action) < 0.3)


def test_hexapod_predictor_noise_and_residual(hexapod_params):
    params = hexapod_params[0]
    state, action = _normal(14, 24), _normal(15, 36)
    raw_sigma = np.full((24,), hexapod_networks.INITIAL_RAW_SIGMA, np.float32)
    key = jax.random.key(16)

    def step(**fields):
        net = hexapod_networks.make_networks(predictor_hidden=16, **fields)
        return jax.jit(net.predictor.apply)

    clean = step()(params, state, raw_sigma, action)
    noisy = step()(params, state, raw_sigma, action, key=key)
    assert not np.allclose(noisy[0], clean[0])
    # input_noise_std = 0 with a key is the clean step; residual_scale = 0 returns the inputs.
    quiet = step(input_noise_std=0.0)(params, state, raw_sigma, action, key=key)
    np.testing.assert_allclose(quiet[0], clean[0], rtol=1e-6)
    mean, sigma = step(residual_scale=0.0)(params, state, raw_sigma, action)
    np.testing.assert_array_equal(mean, state)
    np.testing.assert_array_equal(sigma, raw_sigma)


def test_hexapod_rollout_gradient_matches_finite_differences(hexapod, hexapod_params):
    """A 3-step recurrent rollout of the one-step model, in float64.

    Noise-free: the input noise is additive and independent of the differentiated arguments, and
    leaving it out saves compiling the float64 sampler.
    """
    rng = np.random.default_rng(18)
    with jax.enable_x64(True):
        params = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), hexapod_params[0])
        state0 = jnp.asarray(rng.normal(size=24))
        actions = jnp.asarray(rng.normal(size=(3, 36)))
        targets = jnp.asarray(rng.normal(size=(3, 24)))

        def rollout_loss(params, state0, actions):
            def step(carry, action):
                carry = hexapod.predictor.apply(params, *carry, action)
                return carry, carry

            raw0 = jnp.full((24,), hexapod_networks.INITIAL_RAW_SIGMA, jnp.float64)
            _, (means, raws) = jax.lax.scan(step, (state0, raw0), actions)
            return jnp.mean((means - targets) ** 2) + jnp.mean(raws**2)

        jax.test_util.check_grads(
            jax.jit(rollout_loss), (params, state0, actions), order=1, modes=["rev"]
        )
