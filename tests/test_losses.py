"""Tests of losses.py: hand-computed values, soft-min limits, gradients, validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_affordance import losses

# Rank promotion "raise" for the whole module (the fixture is in conftest.py).
pytestmark = pytest.mark.usefixtures("strict_numerics")

# A 3-4-5 triangle: squared distances d01 = 9, d02 = 16, d12 = 9 + 16 = 25.
TRIANGLE = jnp.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])

# Jitted once per objective: compiling whole losses is cheaper than op-by-op dispatch on the CPU.
_spread_loss = jax.jit(losses.spread_loss, static_argnums=2, static_argnames=("objective", "dims"))


def test_pairwise_sq_distances():
    expected = np.array([[0, 9, 16], [9, 0, 25], [16, 25, 0]])
    np.testing.assert_allclose(losses.pairwise_sq_distances(TRIANGLE), expected)


def test_min_pairwise_distance_by_hand():
    assert float(losses.min_pairwise_distance(TRIANGLE)) == 9.0  # min(9, 16, 25)
    assert float(losses.min_pairwise_distance(TRIANGLE, squared=False)) == 3.0  # sqrt(9)
    # Two coincident points are a real pair at distance 0, not the masked diagonal.
    doubled = jnp.concatenate([TRIANGLE, TRIANGLE[:1]])
    assert float(losses.min_pairwise_distance(doubled)) == 0.0
    grad = jax.grad(lambda x: losses.min_pairwise_distance(x, squared=False))(doubled)
    assert np.all(np.isfinite(grad))


def test_min_pairwise_distance_gradient_reaches_one_pair():
    # d01 = |x1 - x0|^2: grad wrt x0 = -2 (x1 - x0) = (-6, 0), wrt x1 = (6, 0), x2 untouched.
    grad = jax.grad(losses.min_pairwise_distance)(TRIANGLE)
    np.testing.assert_allclose(grad, [[-6.0, 0.0], [6.0, 0.0], [0.0, 0.0]])


def test_soft_min_by_hand_and_limit():
    # T = 1: -log(e^-9 + e^-16 + e^-25) = 9 - log(1 + e^-7 + e^-16).
    expected = 9.0 - np.log1p(np.exp(-7.0) + np.exp(-16.0))
    np.testing.assert_allclose(
        losses.soft_min_pairwise_distance(TRIANGLE, 1.0), expected, rtol=1e-6
    )
    temperatures = (10.0, 3.0, 1.0, 0.01)
    gaps = [9.0 - float(losses.soft_min_pairwise_distance(TRIANGLE, t)) for t in temperatures]
    # gap = T log(1 + e^(-7/T) + e^(-16/T)): about 5.3, 0.29, 9e-4, then 0 to float32 precision.
    assert all(g >= 0 for g in gaps)  # a lower bound of the hard min
    assert gaps[0] > gaps[1] > gaps[2] > 0 and gaps[3] < 1e-6  # -> hard min as T -> 0
    # Unlike the hard min, every point gets a gradient.
    grad = jax.grad(losses.soft_min_pairwise_distance)(TRIANGLE, 3.0)
    assert np.all(np.linalg.norm(grad, axis=-1) > 0)


def test_mean_nearest_neighbour_distance_by_hand():
    # Nearest neighbours: x0 -> x1 (3), x1 -> x0 (3), x2 -> x0 (4): mean 10 / 3.
    np.testing.assert_allclose(losses.mean_nearest_neighbour_distance(TRIANGLE), 10 / 3, rtol=1e-6)
    # Squared: (9 + 9 + 16) / 3 = 34 / 3.
    np.testing.assert_allclose(
        losses.mean_nearest_neighbour_distance(TRIANGLE, squared=True), 34 / 3, rtol=1e-6
    )


def test_grid_smoothness_by_hand():
    # side 2, one output: grid [[0, 1], [2, 4]] (rows = omega_y). Along x: (0-1)^2 = 1, (2-4)^2 = 4,
    # mean 2.5; along y: (0-2)^2 = 4, (1-4)^2 = 9, mean 6.5; delta = 9.
    outputs = jnp.array([[0.0], [1.0], [2.0], [4.0]])
    assert float(losses.grid_smoothness(outputs, 2)) == 9.0
    # Each term is a mean over its own elements: a second identical output column changes nothing.
    assert float(losses.grid_smoothness(jnp.tile(outputs, (1, 2)), 2)) == 9.0
    with pytest.raises(ValueError, match="side"):
        losses.grid_smoothness(outputs, 3)


def test_grid_smoothness_1d_3d_by_hand():
    # n = 1, k = 3: outputs 0, 1, 3 -> (0-1)^2 = 1, (1-3)^2 = 4, mean 2.5.
    assert float(losses.grid_smoothness(jnp.array([[0.0], [1.0], [3.0]]), 3, dims=1)) == 2.5
    # n = 3, k = 2: p = x + 2 y + 4 z with output p^2 = 0, 1, 4, 9, 16, 25, 36, 49. Along x the
    # pairs (p, p + 1) differ by 1, 5, 9, 13 -> mean square 276 / 4 = 69; along y (p, p + 2) by
    # 4, 8, 20, 24 -> 1056 / 4 = 264; along z (p, p + 4) by 16, 24, 32, 40 -> 3456 / 4 = 864.
    cube = (jnp.arange(8.0) ** 2)[:, None]
    assert float(losses.grid_smoothness(cube, 2, dims=3)) == 69.0 + 264.0 + 864.0
    # The same 8 outputs read as a 2-D grid would need side**2 = 8 rows: no side fits.
    with pytest.raises(ValueError, match=r"side\*\*dims = 9.*\(8, 1\)"):
        losses.grid_smoothness(cube, 3, dims=2)
    with pytest.raises(ValueError, match=r"side\*\*dims = 4.*\(4,\)"):
        losses.grid_smoothness(jnp.zeros(4), 2)  # the outputs need a D_all axis


def test_spread_loss_objectives():
    points = jnp.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0], [3.0, 4.0]])  # 2 x 2 grid
    outputs = jnp.array([[0.0], [1.0], [2.0], [4.0]])  # smoothness 9 (see above)
    # min: squared distances 9, 16, 25, 25, 16, 9 -> 9; loss = -9 + 0.1 * 9 = -8.1.
    loss, metrics = _spread_loss(points, outputs, 2)
    np.testing.assert_allclose(loss, -8.1, rtol=1e-6)
    assert float(metrics["spread"]) == 9.0 and float(metrics["smoothness"]) == 9.0
    # nn (squared): every point's nearest squared distance is 9 -> spread 9, same loss.
    loss_nn, _ = _spread_loss(points, outputs, 2, objective="nn")
    np.testing.assert_allclose(loss_nn, -8.1, rtol=1e-6)
    # softmin, T = 1: two pairs at 9 -> spread = 9 - log(2 + 2 e^-7 + 2 e^-16).
    loss_soft, metrics_soft = _spread_loss(points, outputs, 2, objective="softmin", temperature=1.0)
    spread = 9.0 - np.log(2 + 2 * np.exp(-7.0) + 2 * np.exp(-16.0))
    np.testing.assert_allclose(loss_soft, -spread + 0.9, rtol=1e-6)
    assert float(metrics_soft["min_sq_distance"]) == 9.0
    with pytest.raises(ValueError, match="'min', 'softmin', 'nn'"):
        losses.spread_loss(points, outputs, 2, objective="max")


def test_spread_loss_passes_dims_to_smoothness():
    # n = 1, k = 4: tips at x = 0, 3, 4, 8 (min squared spacing 1), outputs 0, 1, 3, 6 (smoothness
    # (1 + 4 + 9) / 3 = 14 / 3): loss = -1 + 0.1 * 14 / 3.
    points = jnp.array([[0.0, 0.0], [3.0, 0.0], [4.0, 0.0], [8.0, 0.0]])
    outputs = jnp.array([[0.0], [1.0], [3.0], [6.0]])
    loss, metrics = _spread_loss(points, outputs, 4, dims=1)
    np.testing.assert_allclose(metrics["smoothness"], 14 / 3, rtol=1e-6)
    np.testing.assert_allclose(loss, -1.0 + 0.1 * 14 / 3, rtol=1e-6)


def test_gaussian_nll_by_hand():
    mean = jnp.array([0.0, 0.0])
    raw = jnp.array([0.0, 1.0])  # ELU(0) = 0, ELU(1) = 1 -> var = (1.001, 2.001)
    target = jnp.array([1.0, 2.0])  # squared errors (1, 4), mse 2.5
    var = np.array([1.001, 2.001])
    loss, metrics = losses.gaussian_nll(mean, raw, target)
    # original: mean(tau (y - mu)^2) - 0.5 mean(log tau), tau = 1 / var.
    original = np.mean(np.array([1.0, 4.0]) / var) - 0.5 * np.mean(np.log(1 / var))
    np.testing.assert_allclose(loss, original, rtol=1e-6)
    np.testing.assert_allclose(metrics["mse"], 2.5)
    loss_std, _ = losses.gaussian_nll(mean, raw, target, form="standard")
    np.testing.assert_allclose(loss_std, 0.5 * np.mean(np.array([1.0, 4.0]) / var + np.log(var)))
    # The original's initial raw sigma -4: var = e^-4 - 1 + 1.001 = e^-4 + 0.001.
    np.testing.assert_allclose(
        losses.variance_from_raw(jnp.array(-4.0)), np.exp(-4) + 1e-3, rtol=1e-6
    )
    with pytest.raises(ValueError, match="form"):
        losses.gaussian_nll(mean, raw, target, form="paper")


def test_gaussian_nll_weights_are_a_weighted_mean():
    mean, raw, target = jnp.zeros(3), jnp.array([0.0, 1.0, 2.0]), jnp.array([1.0, 2.0, 9.0])
    weight = jnp.array([1.0, 1.0, 0.0])  # the last element is not covered
    loss, metrics = losses.gaussian_nll(mean, raw, target, form="standard", weight=weight)
    expected, expected_metrics = losses.gaussian_nll(mean[:2], raw[:2], target[:2], form="standard")
    np.testing.assert_allclose(loss, expected, rtol=1e-6)
    for name in ("mse", "mean_variance"):
        np.testing.assert_allclose(metrics[name], expected_metrics[name], rtol=1e-6)


def test_gaussian_nll_minimisers():
    # original form is minimised at var = 2 (y - mu)^2, the standard NLL at var = (y - mu)^2.
    def best_variance(form):
        raws = jnp.linspace(-0.9, 3.0, 3901)  # var = raw + 1.001 for raw > 0
        nll = jax.jit(
            jax.vmap(lambda r: losses.gaussian_nll(jnp.zeros(()), r, jnp.ones(()), form=form)[0])
        )
        return float(losses.variance_from_raw(raws[jnp.argmin(nll(raws))]))

    np.testing.assert_allclose(best_variance("original"), 2.0, atol=2e-3)
    np.testing.assert_allclose(best_variance("standard"), 1.0, atol=2e-3)


def test_sigma_regulariser_by_hand():
    raw = jnp.array([0.0, 1.0])  # var = (1.001, 2.001)
    var = np.array([1.001, 2.001])
    np.testing.assert_allclose(
        losses.sigma_regulariser(raw, 0.01), 0.01 * np.mean(np.log(var)), rtol=1e-6
    )
    np.testing.assert_allclose(
        losses.sigma_regulariser(raw, 0.01, form="mean_sigma"),
        0.01 * np.log(np.mean(np.sqrt(var))),
        rtol=1e-6,
    )
    # Both penalise uncertainty: the gradient wrt raw sigma is positive.
    assert np.all(jax.grad(losses.sigma_regulariser)(raw, 0.01) > 0)
    with pytest.raises(ValueError, match="mean_sigma"):
        losses.sigma_regulariser(raw, 0.01, form="paper")
