"""Tests of grid.py: values and order, neighbours and cells, omega <-> outcome maps, folds."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_affordance import grid

# Rank promotion "raise" for the whole module (the fixture is in conftest.py).
pytestmark = pytest.mark.usefixtures("strict_numerics")

SIDE = 5
_AFFINE_A = np.array([[1.3, 0.4], [-0.5, 0.9]])  # det = 1.17 + 0.2 = 1.37: invertible, skewed
_AFFINE_B = np.array([0.2, -1.0])


@functools.partial(jax.jit, static_argnums=2)
def _inverse_many(outcomes, targets, side):
    return jax.vmap(grid.omega_for_target, in_axes=(None, 0, None))(outcomes, targets, side)


@functools.partial(jax.jit, static_argnums=2)
def _forward_many(outcomes, omegas, side):
    return jax.vmap(grid.bilinear_outcome, in_axes=(None, 0, None))(outcomes, omegas, side)


_fold_fraction = jax.jit(grid.fold_fraction, static_argnums=1)


def _affine(omega: np.ndarray) -> np.ndarray:
    return omega @ _AFFINE_A.T + _AFFINE_B[None]


def _warp(omega: np.ndarray) -> np.ndarray:
    """A smooth nonlinear (non-bilinear) map of the square that keeps the grid unfolded."""
    x, y = omega[:, 0], omega[:, 1]
    return np.stack([x + 0.3 * np.sin(2 * y), y + 0.2 * x**2], axis=-1)


def _random_omegas(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, 2)).astype(np.float32)


def test_control_grid_values_and_order():
    g = np.asarray(grid.make_control_grid(3))
    # linspace(-1, 1, 3) = (-1, 0, 1); p = row * 3 + col, x = col, y = row.
    assert g.shape == (9, 2)
    np.testing.assert_array_equal(g[1], [0.0, -1.0])  # row 0, col 1
    np.testing.assert_array_equal(g[3], [-1.0, 0.0])  # row 1, col 0
    np.testing.assert_array_equal(g[8], [1.0, 1.0])


def test_control_grid_asymmetric_matches_original():
    g = np.asarray(grid.make_control_grid(7, symmetric=False))
    # 2 * arange(7) / 7 - 1 = -1, -5/7, ..., 5/7 (max 0.714 for k = 7).
    np.testing.assert_allclose(g[:7, 0], 2 * np.arange(7) / 7 - 1, atol=1e-7)
    np.testing.assert_allclose(g[::7, 1], 2 * np.arange(7) / 7 - 1, atol=1e-7)


def test_control_grid_n_dims_last_index_fastest():
    g = np.asarray(grid.make_control_grid(2, dims=3))
    assert g.shape == (8, 3)
    np.testing.assert_array_equal(g[1], [1, -1, -1])  # flat 1 steps coordinate 0
    np.testing.assert_array_equal(g[2], [-1, 1, -1])  # flat 2 = k steps coordinate 1
    np.testing.assert_array_equal(g[4], [-1, -1, 1])  # flat 4 = k**2 steps coordinate 2


@pytest.mark.parametrize(("side", "dims", "field"), [(1, 2, "side"), (3, 0, "dims")])
def test_control_grid_validation(side, dims, field):
    with pytest.raises(ValueError, match=field):
        grid.make_control_grid(side, dims)


def test_outcome_shape_validation():
    with pytest.raises(ValueError, match="side"):
        grid.omega_for_target(jnp.zeros((9, 2)), jnp.zeros(2), 4)  # 9 rows, side 4 needs 16
    with pytest.raises(ValueError, match="D in"):
        grid.fold_fraction(jnp.zeros((9, 3)), 3)  # fold_fraction is 2-D only


def test_neighbour_pairs_are_unit_steps():
    side, dims = 3, 3
    pairs = grid.neighbour_pairs(side, dims)
    assert pairs.shape == (dims * side ** (dims - 1) * (side - 1), 2)  # 3 * 9 * 2 = 54
    g = np.asarray(grid.make_control_grid(side, dims))
    steps = np.abs(g[pairs[:, 1]] - g[pairs[:, 0]])
    np.testing.assert_allclose(steps.sum(axis=-1), 1.0)  # spacing 2 / (3 - 1) = 1 along one axis
    assert np.all((steps > 0).sum(axis=-1) == 1)
    assert len({tuple(p) for p in pairs}) == len(pairs)


def test_grid_cells_counter_clockwise():
    cells = grid.grid_cells(3)
    np.testing.assert_array_equal(cells[0], [0, 1, 4, 3])  # (p00, p10, p11, p01) of cell (0, 0)
    np.testing.assert_array_equal(cells[3], [4, 5, 8, 7])
    corners = np.asarray(grid.make_control_grid(3))[cells]  # [4, 4, 2]
    x, y = corners[..., 0], corners[..., 1]
    shoelace = 0.5 * np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
    np.testing.assert_allclose(shoelace, 1.0)  # each cell is a unit square, positive = CCW


def test_bilinear_outcome_hits_nodes_and_clamps():
    g = grid.make_control_grid(SIDE)
    outcomes = jnp.asarray(_warp(np.asarray(g)), jnp.float32)
    np.testing.assert_allclose(_forward_many(outcomes, g, SIDE), outcomes, atol=1e-6)
    # Outside the range the omega is clamped: (3, -7) -> (1, -1), the last grid point of row 0.
    clamped = _forward_many(outcomes, jnp.array([[3.0, -7.0]]), SIDE)[0]
    np.testing.assert_allclose(clamped, outcomes[SIDE - 1], atol=1e-6)


def test_inverse_exact_on_affine_grid():
    g = np.asarray(grid.make_control_grid(SIDE))
    outcomes = jnp.asarray(_affine(g), jnp.float32)
    omegas = _random_omegas(32)
    recovered = _inverse_many(outcomes, jnp.asarray(_affine(omegas), jnp.float32), SIDE)
    np.testing.assert_allclose(recovered, omegas, atol=1e-5)


def test_inverse_round_trip_on_warped_grid():
    g = np.asarray(grid.make_control_grid(SIDE))
    outcomes = jnp.asarray(_warp(g), jnp.float32)
    omegas = jnp.asarray(_random_omegas(32, seed=1))
    targets = _forward_many(outcomes, omegas, SIDE)
    recovered = _inverse_many(outcomes, targets, SIDE)
    np.testing.assert_allclose(_forward_many(outcomes, recovered, SIDE), targets, atol=1e-5)
    np.testing.assert_allclose(recovered, omegas, atol=1e-5)  # the warp is injective


def test_inverse_outside_gives_nearest_grid_point():
    g = np.asarray(grid.make_control_grid(SIDE))
    outcomes = jnp.asarray(_affine(g), jnp.float32)
    targets = np.random.default_rng(2).uniform(-4, 4, (32, 2)).astype(np.float32)
    reached = _forward_many(outcomes, _inverse_many(outcomes, jnp.asarray(targets), SIDE), SIDE)
    distance = np.linalg.norm(np.asarray(reached) - targets, axis=-1)
    # Brute force: the affine image of a dense 101 x 101 sampling of the square.
    dense = _affine(np.asarray(grid.make_control_grid(101), np.float64))
    nearest = np.min(np.linalg.norm(dense[None] - targets[:, None], axis=-1), axis=1)
    # The reached point lies on the grid surface, so it can be no nearer than the true nearest
    # point; it must be at least as near as every sampled point.
    assert np.all(distance <= nearest + 1e-5)
    assert np.mean(distance) > 0.5  # most of these targets are really outside the grid


def test_inverse_projects_3d_targets_onto_surface():
    g = np.asarray(grid.make_control_grid(SIDE))
    embed = np.array([[1.0, 0.2], [0.1, 1.0], [0.5, -0.3]])  # [3, 2] plane in 3-D
    normal = np.cross(embed[:, 0], embed[:, 1])
    normal /= np.linalg.norm(normal)
    omegas = _random_omegas(32, seed=3)
    # Targets 0.3 off the plane along its normal project back to the same omega.
    targets = omegas @ embed.T + 0.3 * normal[None]
    outcomes = jnp.asarray(g @ embed.T, jnp.float32)
    recovered = _inverse_many(outcomes, jnp.asarray(targets, jnp.float32), SIDE)
    np.testing.assert_allclose(recovered, omegas, atol=1e-5)


def test_fold_fraction():
    g = np.asarray(grid.make_control_grid(SIDE))
    assert float(_fold_fraction(jnp.asarray(_affine(g)), SIDE)) == 0.0
    # A mirror image is one consistent (clockwise) orientation: still unfolded.
    assert float(_fold_fraction(jnp.asarray(_affine(g)[:, ::-1].copy()), SIDE)) == 0.0
    # 3 x 3 grid with points 0 = (-1, -1) and 1 = (0, -1) swapped. Cell 0 = (p0, p1, p4, p3) becomes
    # (0,-1), (-1,-1), (0,0), (-1,0): its edges p1-p4 and p3-p0 cross, a bow-tie. Cell 1 =
    # (p1, p2, p5, p4) becomes (-1,-1), (1,-1), (1,0), (0,0): a CCW trapezoid. Cells 2, 3 are
    # untouched, so 1 of 4 cells is folded.
    swapped = np.asarray(grid.make_control_grid(3))[[1, 0, 2, 3, 4, 5, 6, 7, 8]]
    assert float(_fold_fraction(jnp.asarray(swapped), 3)) == 0.25
