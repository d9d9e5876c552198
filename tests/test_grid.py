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
# n = 1: a polyline in the plane; n = 3: a cube of 3**3 = 27 cells (few compiled shapes: every n = 1
# and n = 3 map below runs on these sides and on 32 targets).
SIDE_1D = 6
SIDE_3D = 4
_AFFINE_A3 = np.array([[1.2, 0.3, -0.2], [0.1, 0.9, 0.4], [-0.3, 0.2, 1.1]])  # det 1.25: skewed
_AFFINE_B3 = np.array([0.1, -0.4, 0.3])
_PROJECT = np.array([[1.0, 0.3, -0.5], [0.2, 0.8, 0.6]])  # [2, 3]: n = 3 onto D = 2, rank 2


@functools.partial(jax.jit, static_argnums=(2, 3))
def _inverse_many(outcomes, targets, side, dims=2):
    invert = lambda target: grid.omega_for_target(outcomes, target, side, dims=dims)
    return jax.vmap(invert)(targets)


@functools.partial(jax.jit, static_argnums=2)
def _forward_many(outcomes, omegas, side):
    return jax.vmap(grid.bilinear_outcome, in_axes=(None, 0, None))(outcomes, omegas, side)


_fold_fraction = jax.jit(grid.fold_fraction, static_argnums=(1, 2))


def _affine(omega: np.ndarray) -> np.ndarray:
    return omega @ _AFFINE_A.T + _AFFINE_B[None]


def _warp(omega: np.ndarray) -> np.ndarray:
    """A smooth nonlinear (non-bilinear) map of the square that keeps the grid unfolded."""
    x, y = omega[:, 0], omega[:, 1]
    return np.stack([x + 0.3 * np.sin(2 * y), y + 0.2 * x**2], axis=-1)


def _random_omegas(n: int, seed: int = 0, dims: int = 2) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, dims)).astype(np.float32)


def _curve(omega: np.ndarray) -> np.ndarray:
    """A smooth injective curve in the plane (n = 1, D = 2): an arc of 229 degrees, widening."""
    w = omega[:, 0]
    return np.stack([np.cos(2 * w), np.sin(2 * w) + 0.3 * w], axis=-1)


def _affine3(omega: np.ndarray) -> np.ndarray:
    return omega @ _AFFINE_A3.T + _AFFINE_B3[None]


def _warp3(omega: np.ndarray) -> np.ndarray:
    """A smooth nonlinear map of the cube that keeps the grid unfolded: J - I has Frobenius norm
    sqrt(0.5**2 + 0.4**2 + 0.4**2) < 1, so the map is injective, and det J = 1 + 0.08 xz cos 2y."""
    x, y, z = omega[:, 0], omega[:, 1], omega[:, 2]
    return np.stack([x + 0.25 * np.sin(2 * y), y + 0.2 * z**2, z + 0.2 * x**2], axis=-1)


def _nearest_on_polyline(vertices: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """[k, D] polyline, [T, D] targets -> [T] float64 distance to the nearest polyline point."""
    start, along = vertices[:-1], vertices[1:] - vertices[:-1]  # [k-1, D]
    t = np.einsum("tsd,sd->ts", targets[:, None] - start[None], along) / np.sum(along**2, -1)
    points = start[None] + np.clip(t, 0, 1)[..., None] * along[None]  # [T, k-1, D]
    return np.min(np.linalg.norm(points - targets[:, None], axis=-1), axis=1)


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


def test_control_grid_and_neighbours_1d_3d():
    np.testing.assert_array_equal(grid.make_control_grid(3, dims=1), [[-1.0], [0.0], [1.0]])
    np.testing.assert_array_equal(grid.neighbour_pairs(3, 1), [[0, 1], [1, 2]])
    # k = 2, n = 3: flat p = x + 2 y + 4 z; steps along x (+1), then y (+2), then z (+4).
    along_x, along_y, along_z = (
        [[0, 1], [2, 3], [4, 5], [6, 7]],
        [[0, 2], [1, 3], [4, 6], [5, 7]],
        [[0, 4], [1, 5], [2, 6], [3, 7]],
    )
    np.testing.assert_array_equal(grid.neighbour_pairs(2, 3), along_x + along_y + along_z)


def test_grid_cells_1d_3d():
    np.testing.assert_array_equal(grid.grid_cells(3, 1), [[0, 1], [1, 2]])
    np.testing.assert_array_equal(grid.grid_cells(3), grid.grid_cells(3, 2))  # dims defaults to 2
    cells = grid.grid_cells(3, 3)  # k = 3: p = x + 3 y + 9 z; the cell order is x fastest
    assert cells.shape == (8, 8)
    # Gray-code corners of cell (0, 0, 0): 000, 100, 110, 010, then 011, 111, 101, 001 (xyz).
    np.testing.assert_array_equal(cells[0], [0, 1, 4, 3, 12, 13, 10, 9])
    np.testing.assert_array_equal(cells[1], cells[0] + 1)  # cell (1, 0, 0)
    np.testing.assert_array_equal(cells[2], cells[0] + 3)  # cell (0, 1, 0)
    np.testing.assert_array_equal(cells[7], cells[0] + 13)  # cell (1, 1, 1)
    offsets = grid.cell_corner_offsets(3)
    corners = np.asarray(grid.make_control_grid(3, 3))[cells]  # [8 cells, 8 corners, 3]
    np.testing.assert_array_equal(corners - corners[:, :1], np.broadcast_to(offsets, (8, 8, 3)))
    # Consecutive corners (cyclically) share an edge: their offsets differ along one axis.
    assert np.all(np.abs(offsets - np.roll(offsets, -1, axis=0)).sum(axis=-1) == 1)


def test_forward_1d_3d_hits_nodes_and_is_exact_for_affine_maps():
    for side, dims, smooth, affine in (
        (SIDE_1D, 1, _curve, lambda w: w @ [[0.7, -1.2]] + 0.5),
        (SIDE_3D, 3, _warp3, _affine3),
    ):
        g = np.asarray(grid.make_control_grid(side, dims))
        outcomes = jnp.asarray(smooth(g), jnp.float32)
        np.testing.assert_allclose(
            _forward_many(outcomes, jnp.asarray(g), side), outcomes, atol=1e-6
        )
        # Multilinear interpolation reproduces affine maps everywhere, and clamps outside the cube.
        omegas = _random_omegas(32, seed=4, dims=dims) * 1.2  # some coordinates beyond +-1
        interpolated = _forward_many(jnp.asarray(affine(g), jnp.float32), jnp.asarray(omegas), side)
        np.testing.assert_allclose(interpolated, affine(np.clip(omegas, -1, 1)), atol=1e-5)


def test_inverse_1d_round_trip_and_nearest_point():
    g = np.asarray(grid.make_control_grid(SIDE_1D, 1))
    outcomes = jnp.asarray(_curve(g), jnp.float32)
    omegas = jnp.asarray(_random_omegas(32, seed=5, dims=1))
    targets = _forward_many(outcomes, omegas, SIDE_1D)  # points on the polyline
    recovered = _inverse_many(outcomes, targets, SIDE_1D, 1)
    np.testing.assert_allclose(recovered, omegas, atol=1e-5)  # the curve does not cross itself
    # Off the polyline: the reached point is the nearest point of the polyline (closed form, f64).
    outside = np.random.default_rng(6).uniform(-2, 2, (32, 2)).astype(np.float32)
    reached = _forward_many(
        outcomes, _inverse_many(outcomes, jnp.asarray(outside), SIDE_1D, 1), SIDE_1D
    )
    distance = np.linalg.norm(np.asarray(reached, np.float64) - outside, axis=-1)
    nearest = _nearest_on_polyline(np.asarray(outcomes, np.float64), outside.astype(np.float64))
    np.testing.assert_allclose(distance, nearest, atol=1e-5)
    assert np.mean(distance) > 0.3


def test_inverse_3d_exact_on_affine_and_warped_grids():
    g = np.asarray(grid.make_control_grid(SIDE_3D, 3))
    omegas = _random_omegas(32, seed=7, dims=3)
    affine = jnp.asarray(_affine3(g), jnp.float32)
    recovered = _inverse_many(affine, jnp.asarray(_affine3(omegas), jnp.float32), SIDE_3D, 3)
    np.testing.assert_allclose(recovered, omegas, atol=1e-5)
    warped = jnp.asarray(_warp3(g), jnp.float32)
    targets = _forward_many(warped, jnp.asarray(omegas), SIDE_3D)
    recovered = _inverse_many(warped, targets, SIDE_3D, 3)
    np.testing.assert_allclose(_forward_many(warped, recovered, SIDE_3D), targets, atol=1e-5)
    np.testing.assert_allclose(recovered, omegas, atol=1e-5)  # the warp is injective


def test_inverse_3d_outside_gives_nearest_surface_point():
    g = np.asarray(grid.make_control_grid(SIDE_3D, 3))
    outcomes = jnp.asarray(_affine3(g), jnp.float32)
    targets = np.random.default_rng(8).uniform(-3, 3, (32, 3)).astype(np.float32)
    reached = _forward_many(
        outcomes, _inverse_many(outcomes, jnp.asarray(targets), SIDE_3D, 3), SIDE_3D
    )
    distance = np.linalg.norm(np.asarray(reached) - targets, axis=-1)
    # Brute force: the affine image of a dense 81 x 81 sampling of each face of the cube, the
    # parallelepiped's surface; inside targets (distance 0) are no farther than it either.
    s, t = (m.reshape(-1) for m in np.meshgrid(np.linspace(-1, 1, 81), np.linspace(-1, 1, 81)))
    faces = [
        np.roll(np.stack([np.full_like(s, v), s, t], -1), j, axis=-1)
        for j in range(3)
        for v in (-1, 1)
    ]
    dense = _affine3(np.concatenate(faces))
    nearest = np.min(np.linalg.norm(dense[None] - targets[:, None], axis=-1), axis=1)
    assert np.all(distance <= nearest + 1e-5)
    assert np.mean(distance) > 0.5  # most of these targets are really outside the grid


def test_inverse_3d_least_squares_in_the_plane():
    # n = 3 onto D = 2: many omegas per target; any one that reaches it (or the nearest point).
    g = np.asarray(grid.make_control_grid(SIDE_3D, 3))
    outcomes = jnp.asarray(g @ _PROJECT.T, jnp.float32)
    targets = _forward_many(outcomes, jnp.asarray(_random_omegas(32, seed=9, dims=3)), SIDE_3D)
    recovered = _inverse_many(outcomes, targets, SIDE_3D, 3)
    np.testing.assert_allclose(_forward_many(outcomes, recovered, SIDE_3D), targets, atol=1e-5)
    outside = np.random.default_rng(10).uniform(-3, 3, (32, 2)).astype(np.float32)
    recovered = _inverse_many(outcomes, jnp.asarray(outside), SIDE_3D, 3)
    distance = np.linalg.norm(
        np.asarray(_forward_many(outcomes, recovered, SIDE_3D)) - outside, axis=-1
    )
    dense = np.asarray(grid.make_control_grid(21, 3), np.float64) @ _PROJECT.T  # holds the edges
    nearest = np.min(np.linalg.norm(dense[None] - outside[:, None], axis=-1), axis=1)
    assert np.all(distance <= nearest + 1e-5)
    assert np.mean(distance) > 0.3


def test_fold_fraction_1d():
    # A straight polyline along x (k = 5) and a right-angle L turn are unfolded; D = 1 works too.
    line = np.stack([np.arange(5.0), np.zeros(5)], axis=-1)
    assert float(_fold_fraction(jnp.asarray(line), 5, 1)) == 0.0
    l_turn = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])  # s0 . s1 = 0: exactly 90 degrees
    assert float(_fold_fraction(l_turn, 3, 1)) == 0.0
    # Point 3 moved back to (1.5, 0.5): segments (1, 0), (1, 0), (-0.5, 0.5), (2.5, -0.5); the
    # turns at vertices 2 (dot -0.5) and 3 (dot -1.5) go back: 2 of the 3 inner vertices.
    folded = line.copy()
    folded[3] = [1.5, 0.5]
    np.testing.assert_allclose(_fold_fraction(jnp.asarray(folded), 5, 1), 2 / 3)
    np.testing.assert_allclose(_fold_fraction(jnp.asarray(folded[:, :1]), 5, 1), 2 / 3)  # D = 1
    repeated = line.copy()
    repeated[1] = repeated[0]  # a zero-length first segment: vertex 1 has no direction
    np.testing.assert_allclose(_fold_fraction(jnp.asarray(repeated), 5, 1), 1 / 3)


def test_fold_fraction_3d():
    g = np.asarray(grid.make_control_grid(SIDE_3D, 3))
    assert float(_fold_fraction(jnp.asarray(_warp3(g), jnp.float32), SIDE_3D, 3)) == 0.0
    # A mirror image is one consistent (negative) orientation: still unfolded.
    mirrored = jnp.asarray(_affine3(g)[:, ::-1].copy(), jnp.float32)
    assert float(_fold_fraction(mirrored, SIDE_3D, 3)) == 0.0
    # 3 x 3 x 3 grid with points 0 = (-1, -1, -1) and 1 = (0, -1, -1) swapped. At corner p0 the
    # Jacobian of cell 0 = [-1, 0]**3 has columns (-1, 0, 0), (-1, 1, 0), (-1, 0, 1), det -1, while
    # its other corners keep det > 0: twisted. Cell 1 = [0, 1] x [-1, 0]**2 is stretched (its first
    # corner moves to (-1, -1, -1)) but keeps det > 0 at all 8 corners. 1 of 8 cells is folded.
    swapped = np.asarray(grid.make_control_grid(3, 3))[[1, 0, *range(2, 27)]]
    assert float(_fold_fraction(jnp.asarray(swapped), 3, 3)) == 0.125


def test_n_dim_shape_validation():
    with pytest.raises(ValueError, match=r"omega must have shape \[n\].*\(4,\)"):
        grid.bilinear_outcome(jnp.zeros((16, 2)), jnp.zeros(4), 2)
    with pytest.raises(ValueError, match=r"side\*\*3 = 27.*\(9, 2\)"):
        grid.multilinear_outcome(jnp.zeros((9, 2)), jnp.zeros(3), 3)  # n = 3 needs 27 rows
    with pytest.raises(ValueError, match="dims must be one of"):
        grid.omega_for_target(jnp.zeros((81, 2)), jnp.zeros(2), 3, dims=4)
    with pytest.raises(ValueError, match=r"target must have shape \[D\].*\(3,\)"):
        grid.omega_for_target(jnp.zeros((27, 2)), jnp.zeros(3), 3, dims=3)
    with pytest.raises(ValueError, match=r"D in \(1, 2, 3\).*\(3, 4\)"):
        grid.omega_for_target(jnp.zeros((3, 4)), jnp.zeros(4), 3, dims=1)
    with pytest.raises(ValueError, match=r"orientation only in D = n.*\(27, 2\)"):
        grid.fold_fraction(jnp.zeros((27, 2)), 3, 3)
