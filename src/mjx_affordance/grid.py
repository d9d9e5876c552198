"""Control grids over omega space, their neighbour structure, and the omega <-> outcome maps.

A grid of side k in n dimensions has G = k**n points. Point p has the C-order multi-index
(m_0, ..., m_{n-1}) (m_{n-1} varies fastest) and coordinate j = value[m_{n-1-j}], so in 2-D
p = row * k + col with omega_x = value[col] and omega_y = value[row], as in the original notebooks
(original-code.md section 1). The structure (neighbours, cells) is static numpy; values are jax.
"""

import jax
import jax.numpy as jnp
import numpy as np

# Gauss-Newton iterations of the inverse bilinear map. From the cell centre, 6 are exact to float32
# round-off for the mildly warped cells of a trained outcome grid; affine cells need one.
_INVERSE_ITERATIONS = 6
# Tikhonov term on the 2x2 normal equations, relative to their trace: keeps degenerate (collapsed)
# cells finite without moving the solution of well-conditioned ones.
_RELATIVE_DAMPING = 1e-9
# Smallest absolute value a normal-equation determinant or edge length may take (avoids 0 / 0).
_TINY = 1e-30


def _validate(side: int, dims: int) -> None:
    if side < 2:
        raise ValueError(f"side must be an integer >= 2 (points per axis); got {side}")
    if dims < 1:
        raise ValueError(f"dims must be an integer >= 1 (control dimensions); got {dims}")


def _check_outcomes(outcomes: jax.Array, side: int, dims: tuple[int, ...] | None) -> None:
    """Raises ValueError unless outcomes is [side**2, D] with D in dims (None: any D)."""
    _validate(side, 2)
    bad_dim = dims is not None and outcomes.shape[-1] not in dims
    if outcomes.ndim != 2 or outcomes.shape[0] != side * side or bad_dim:
        raise ValueError(
            f"outcomes must have shape [side**2 = {side * side}, D] with D in {dims}; "
            f"got {outcomes.shape}"
        )


def _axis_spec(side: int, symmetric: bool) -> tuple[float, float]:
    """First value and spacing of the per-axis values: symmetric linspace(-1, 1, k), or the
    original's asymmetric 2 * arange(k) / k - 1 (values -1 ... 1 - 2 / k)."""
    if symmetric:
        return -1.0, 2.0 / (side - 1)
    return -1.0, 2.0 / side


def make_control_grid(side: int, dims: int = 2, *, symmetric: bool = True) -> jax.Array:
    """The control points of a cubic grid in [-1, 1]**dims.

    Args:
      side: k, points per axis (>= 2).
      dims: n, the control dimension (>= 1).
      symmetric: True for linspace(-1, 1, k) per axis; False for the original's asymmetric values
        2 * arange(k) / k - 1.

    Returns:
      [k**n, n] float32 control points; coordinate 0 varies fastest with the flat index.

    Raises:
      ValueError: if side < 2 or dims < 1.
    """
    _validate(side, dims)
    first, step = _axis_spec(side, symmetric)
    values = jnp.asarray(
        first + step * np.arange(side), jnp.float32
    )  # float64 arithmetic, then cast
    mesh = jnp.meshgrid(*([values] * dims), indexing="ij")  # mesh[a] varies with m_a
    return jnp.stack([mesh[dims - 1 - j].reshape(-1) for j in range(dims)], axis=-1)


def neighbour_pairs(side: int, dims: int = 2) -> np.ndarray:
    """Index pairs of grid points adjacent along one axis.

    Args:
      side: k, points per axis (>= 2).
      dims: n, the control dimension (>= 1).

    Returns:
      [n * k**(n-1) * (k-1), 2] int pairs (p, q), q = p + k**j for a step along coordinate j;
      all pairs along coordinate 0 first, then coordinate 1, and so on.
    """
    _validate(side, dims)
    index = np.arange(side**dims).reshape((side,) * dims)
    pairs = []
    for coordinate in range(dims):
        axis = dims - 1 - coordinate
        low = np.take(index, np.arange(side - 1), axis=axis).reshape(-1)
        high = np.take(index, np.arange(1, side), axis=axis).reshape(-1)
        pairs.append(np.stack([low, high], axis=-1))
    return np.concatenate(pairs, axis=0)


def grid_cells(side: int) -> np.ndarray:
    """Corner indices of each cell of a 2-D grid, counter-clockwise in omega space.

    Args:
      side: k, points per axis (>= 2).

    Returns:
      [(k-1)**2, 4] int corners (p00, p10, p11, p01), where pXY is offset X along omega_x and Y
      along omega_y; cell c = row * (k-1) + col has p00 = row * k + col.
    """
    _validate(side, 2)
    row, col = np.meshgrid(np.arange(side - 1), np.arange(side - 1), indexing="ij")
    p00 = (row * side + col).reshape(-1)
    return np.stack([p00, p00 + 1, p00 + side + 1, p00 + side], axis=-1)


def _bilinear(corners: jax.Array, uv: jax.Array) -> jax.Array:
    """corners [4, D] (p00, p10, p11, p01), uv [2] -> the bilinear point [D]."""
    u, v = uv[0], uv[1]
    return (
        (1 - u) * (1 - v) * corners[0]
        + u * (1 - v) * corners[1]
        + u * v * corners[2]
        + (1 - u) * v * corners[3]
    )


def bilinear_outcome(
    outcomes: jax.Array, omega: jax.Array, side: int, *, symmetric: bool = True
) -> jax.Array:
    """Interpolates the outcome grid of one state at an arbitrary control point.

    Args:
      outcomes: [k*k, D] outcomes of the grid points, in make_control_grid order.
      omega: [2] control point; coordinates outside the grid's range are clamped to it.
      side: k, points per axis.
      symmetric: the grid's value convention (see make_control_grid).

    Returns:
      [D] the bilinear interpolation of the cell containing omega.
    """
    _check_outcomes(outcomes, side, None)
    first, step = _axis_spec(side, symmetric)
    position = jnp.clip((omega - first) / step, 0.0, side - 1.0)  # [2] fractional (col, row)
    cell = jnp.clip(jnp.floor(position), 0, side - 2).astype(jnp.int32)
    uv = position - cell
    corners = outcomes[jnp.asarray(grid_cells(side))[cell[1] * (side - 1) + cell[0]]]
    return _bilinear(corners, uv)


def _gauss_newton_uv(corners: jax.Array, target: jax.Array) -> jax.Array:
    """corners [4, D], target [D] -> uv [2] in [0, 1]**2 minimising |bilinear(uv) - target|.

    Projected Gauss-Newton from the cell centre (Newton for D = 2): each step solves the 2x2 normal
    equations and clips to the unit square.
    """
    edge_u = corners[1] - corners[0]
    edge_v = corners[3] - corners[0]
    twist = corners[2] - corners[1] - corners[3] + corners[0]

    def step(_, uv):
        residual = _bilinear(corners, uv) - target
        jac = jnp.stack([edge_u + uv[1] * twist, edge_v + uv[0] * twist], axis=-1)  # [D, 2]
        normal = jac.T @ jac + _RELATIVE_DAMPING * jnp.trace(jac.T @ jac) * jnp.eye(2)
        rhs = jac.T @ residual
        det = normal[0, 0] * normal[1, 1] - normal[0, 1] * normal[1, 0]
        det = jnp.where(jnp.abs(det) > _TINY, det, _TINY)
        # Cramer's rule for the 2x2 system normal @ delta = rhs.
        delta_u = normal[1, 1] * rhs[0] - normal[0, 1] * rhs[1]
        delta_v = normal[0, 0] * rhs[1] - normal[1, 0] * rhs[0]
        return jnp.clip(uv - jnp.stack([delta_u, delta_v]) / det, 0.0, 1.0)

    return jax.lax.fori_loop(0, _INVERSE_ITERATIONS, step, jnp.full((2,), 0.5, target.dtype))


# The cell edges as (from, to) corner indices, and the (u, v) of each corner (p00, p10, p11, p01).
_EDGE_FROM = np.array([0, 1, 2, 3])
_EDGE_TO = np.array([1, 2, 3, 0])
_CORNER_UV = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def _segment_parameter(start: jax.Array, end: jax.Array, target: jax.Array) -> jax.Array:
    """start, end, target [D] -> [] t in [0, 1] of the segment point nearest the target."""
    along = end - start
    t = jnp.dot(target - start, along) / jnp.maximum(jnp.dot(along, along), _TINY)
    return jnp.clip(t, 0.0, 1.0)


def _edge_uvs(corners: jax.Array, target: jax.Array) -> jax.Array:
    """corners [4, D], target [D] -> [4, 2] uv of the closest point on each cell edge.

    Bilinear cells have straight edges, so the closest edge point is a closed-form projection.
    """
    t = jax.vmap(_segment_parameter, in_axes=(0, 0, None))(
        corners[_EDGE_FROM], corners[_EDGE_TO], target
    )
    uv_from = jnp.asarray(_CORNER_UV[_EDGE_FROM], target.dtype)
    uv_to = jnp.asarray(_CORNER_UV[_EDGE_TO], target.dtype)
    return uv_from + t[:, None] * (uv_to - uv_from)


def omega_for_target(
    outcomes: jax.Array, target: jax.Array, side: int, *, symmetric: bool = True
) -> jax.Array:
    """The control point whose interpolated outcome is nearest a target (the affordance interface).

    For every cell the inverse bilinear map is solved by projected Gauss-Newton (least squares when
    D = 3, i.e. the target is projected onto the curved cell surface), and the closest point of each
    of the cell's four straight edges is added as a candidate. The candidate (over all cells) with
    the smallest residual |bilinear(u, v) - target| wins, and omega interpolates that cell's control
    corners at (u, v). A target inside the outcome grid is therefore reached exactly; a target
    outside it gets the nearest point of the grid surface (clipped to the grid's boundary: (u, v)
    never leaves [0, 1]**2, and the edge candidates make the boundary point the euclidean nearest
    one). On folded grids several cells may contain the target; the first in cell order wins.

    Args:
      outcomes: [k*k, D] outcome grid of one state (D = 2 or 3), in make_control_grid order.
      target: [D] the desired outcome.
      side: k, points per axis.
      symmetric: the grid's value convention (see make_control_grid).

    Returns:
      [2] omega within the grid's range.

    Raises:
      ValueError: if outcomes is not [k*k, 2] or [k*k, 3].
    """
    _check_outcomes(outcomes, side, (2, 3))
    corners = outcomes[grid_cells(side)]  # [C, 4, D]
    interior = jax.vmap(_gauss_newton_uv, in_axes=(0, None))(corners, target)  # [C, 2]
    edges = jax.vmap(_edge_uvs, in_axes=(0, None))(corners, target)  # [C, 4, 2]
    candidates = jnp.concatenate([interior[:, None], edges], axis=1)  # [C, 5, 2]
    points = jax.vmap(jax.vmap(_bilinear, in_axes=(None, 0)))(corners, candidates)  # [C, 5, D]
    residual = jnp.sum((points - target[None, None]) ** 2, axis=-1).reshape(-1)
    best = jnp.argmin(residual)
    cell, uv = best // candidates.shape[1], candidates.reshape(-1, 2)[best]
    first, step = _axis_spec(side, symmetric)
    col_row = jnp.stack([cell % (side - 1), cell // (side - 1)]).astype(uv.dtype)
    return first + step * (col_row + uv)


def _triangle_areas(corners: jax.Array) -> jax.Array:
    """corners [4, 2] -> [4] signed areas (x2) of the triangles of both diagonal splits."""

    def cross(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    p00, p10, p11, p01 = corners
    split_00_11 = [cross(p00, p10, p11), cross(p00, p11, p01)]
    split_10_01 = [cross(p10, p11, p01), cross(p10, p01, p00)]
    return jnp.stack(split_00_11 + split_10_01)


def fold_fraction(outcomes_2d: jax.Array, side: int) -> jax.Array:
    """Fraction of folded cells of a 2-D outcome grid.

    Each cell's corners (p00, p10, p11, p01) are counter-clockwise in omega space. Its orientation
    is the sign of its signed (shoelace) area, which equals the sum of the two triangles of either
    diagonal split. A cell is *self-intersecting* (a bow-tie) when, for BOTH diagonal splits, the
    two triangles' signed areas have different signs (a simple non-convex cell has one split with
    equal signs and is not counted). The majority orientation is the sign held by more
    non-self-intersecting cells (ties go to counter-clockwise). A cell is folded if it is
    self-intersecting, or its orientation differs from the majority, or its area is exactly zero.
    A cleanly unfolded grid, however rotated or mirrored, scores 0.

    Args:
      outcomes_2d: [k*k, 2] outcome grid, in make_control_grid order.
      side: k, points per axis.

    Returns:
      [] float32 fraction of the (k-1)**2 cells that are folded.
    """
    _check_outcomes(outcomes_2d, side, (2,))
    areas = jax.vmap(_triangle_areas)(outcomes_2d[grid_cells(side)])  # [C, 4]
    signs = jnp.sign(areas)
    self_intersecting = (signs[:, 0] != signs[:, 1]) & (signs[:, 2] != signs[:, 3])
    orientation = jnp.sign(areas[:, 0] + areas[:, 1])
    positive = jnp.sum((orientation > 0) & ~self_intersecting)
    negative = jnp.sum((orientation < 0) & ~self_intersecting)
    majority = jnp.where(positive >= negative, 1.0, -1.0)
    folded = self_intersecting | (orientation != majority)
    return jnp.mean(folded.astype(jnp.float32))
