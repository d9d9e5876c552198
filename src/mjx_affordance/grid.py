"""Control grids over omega space, their neighbour structure, and the omega <-> outcome maps.

A grid of side k in n dimensions has G = k**n points. Point p has the C-order multi-index
(m_0, ..., m_{n-1}) (m_{n-1} varies fastest) and coordinate j = value[m_{n-1-j}], so in 2-D
p = row * k + col with omega_x = value[col] and omega_y = value[row], as in the original notebooks
(original-code.md section 1). The structure (neighbours, cells) is static numpy; values are jax.
The omega <-> outcome maps and fold_fraction take n = 1, 2, 3; the cell-local multilinear map and
its inverse (the candidates of omega_for_target) are in grid_inverse.py.
"""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance.grid_inverse import cell_candidates, cell_corner_offsets, cell_point


def _validate(side: int, dims: int) -> None:
    if side < 2:
        raise ValueError(f"side must be an integer >= 2 (points per axis); got {side}")
    if dims < 1:
        raise ValueError(f"dims must be an integer >= 1 (control dimensions); got {dims}")


# The control dimensions n of the omega <-> outcome maps and of fold_fraction.
SUPPORTED_DIMS = (1, 2, 3)


def _check_dims(dims: int) -> None:
    if dims not in SUPPORTED_DIMS:
        raise ValueError(f"dims must be one of {SUPPORTED_DIMS} (control dimensions); got {dims}")


def _check_outcomes(
    outcomes: jax.Array, side: int, dims: int, allowed: tuple[int, ...] | None, why: str = ""
) -> None:
    """Raises ValueError unless outcomes is [side**dims, D] with D in allowed (None: any D >= 1)."""
    _validate(side, dims)
    rows = side**dims
    shaped = outcomes.ndim == 2 and outcomes.shape[0] == rows and outcomes.shape[1] >= 1
    if not shaped or (allowed is not None and outcomes.shape[1] not in allowed):
        d_text = "any D >= 1" if allowed is None else f"D in {allowed}"
        raise ValueError(
            f"outcomes must have shape [side**{dims} = {rows}, D] with {d_text}{why}; "
            f"got {outcomes.shape}"
        )


def _check_vector(name: str, vector: jax.Array, sizes: tuple[int, ...], meaning: str) -> None:
    """Raises ValueError unless vector is [m] with m in sizes."""
    if vector.ndim != 1 or vector.shape[0] not in sizes:
        raise ValueError(
            f"{name} must have shape [{meaning}] with {meaning} in {sizes}; got {vector.shape}"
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


def grid_cells(side: int, dims: int = 2) -> np.ndarray:
    """Corner indices of each cell of an n-dim grid.

    Args:
      side: k, points per axis (>= 2).
      dims: n, the control dimension (>= 1).

    Returns:
      [(k-1)**n, 2**n] int corners. Cell c has the multi-index (c_0, ..., c_{n-1}),
      c = sum_j c_j (k-1)**j, and first corner p = sum_j c_j k**j; corner i is p plus the offsets
      grid_inverse.cell_corner_offsets(n)[i] (a Gray code). n = 1: (p, p+1); n = 2: (p00, p10,
      p11, p01), counter-clockwise in omega space, pXY offset X along omega_x and Y along omega_y,
      so cell c = row * (k-1) + col has p00 = row * k + col; n = 3: that square at offset 0 along
      omega_2, then its mirror image (p011, p111, p101, p001) at offset 1.
    """
    _validate(side, dims)
    cell = np.indices((side - 1,) * dims).reshape(dims, -1)  # cell[a] = c_{n-1-a}
    first = sum(cell[dims - 1 - j] * side**j for j in range(dims))
    offsets = cell_corner_offsets(dims) @ side ** np.arange(dims)
    return first[:, None] + offsets[None]


def multilinear_outcome(
    outcomes: jax.Array, omega: jax.Array, side: int, *, symmetric: bool = True
) -> jax.Array:
    """Interpolates the outcome grid of one state at an arbitrary control point.

    Linear (n = 1), bilinear (n = 2) or trilinear (n = 3) in the cell containing omega; the grid
    dimension n is omega's length.

    Args:
      outcomes: [k**n, D] outcomes of the grid points, in make_control_grid order.
      omega: [n] control point (n = 1, 2, 3); coordinates outside the grid's range are clamped.
      side: k, points per axis.
      symmetric: the grid's value convention (see make_control_grid).

    Returns:
      [D] the multilinear interpolation of the cell containing omega.

    Raises:
      ValueError: if omega is not [n] with n in (1, 2, 3), or outcomes is not [k**n, D].
    """
    _check_vector("omega", omega, SUPPORTED_DIMS, "n")
    dims = omega.shape[0]
    _check_outcomes(outcomes, side, dims, None)
    first, step = _axis_spec(side, symmetric)
    position = jnp.clip((omega - first) / step, 0.0, side - 1.0)  # [n] fractional multi-index
    cell = jnp.clip(jnp.floor(position), 0, side - 2).astype(jnp.int32)
    u = position - cell
    flat = cell[0]
    for j in range(1, dims):
        flat = cell[j] * (side - 1) ** j + flat
    corners = outcomes[jnp.asarray(grid_cells(side, dims))[flat]]
    return cell_point(corners, u)


# The name from when grids were 2-D only; other modules call it.
bilinear_outcome = multilinear_outcome


def omega_for_target(
    outcomes: jax.Array, target: jax.Array, side: int, *, symmetric: bool = True, dims: int = 2
) -> jax.Array:
    """The control point whose interpolated outcome is nearest a target (the affordance interface).

    Every cell proposes candidates in its coordinates u in [0, 1]**n (grid_inverse.cell_candidates):
    n = 1, the closest point of each segment of the outcome polyline (closed form); n = 2, the
    inverse bilinear map by projected Gauss-Newton (least squares when D = 3: the target is
    projected onto the curved cell surface) and the closest point of each of the cell's 4 straight
    edges; n = 3, the inverse trilinear map by projected Gauss-Newton (least squares with
    minimum-norm steps when D = 2), the inverse bilinear map of each of its 6 faces and the closest
    point of each of its 12 edges. The candidate (over all cells) with the smallest residual
    |outcome(u) - target| wins, and omega interpolates that cell's control corners at u. A target
    inside an unfolded outcome grid is therefore reached to round-off; a target outside it gets the
    nearest point of the grid (u never leaves [0, 1]**n, and the edge and face candidates make the
    boundary point the euclidean nearest one, exactly for straight edges and flat faces). On folded
    grids several cells may contain the target; the first in cell order wins.

    Args:
      outcomes: [k**n, D] outcome grid of one state, in make_control_grid order (D = 1, 2, 3 for
        n = 1; D = 2, 3 for n = 2, 3).
      target: [D] the desired outcome.
      side: k, points per axis.
      symmetric: the grid's value convention (see make_control_grid).
      dims: n, the grid dimension (1, 2, 3).

    Returns:
      [n] omega within the grid's range.

    Raises:
      ValueError: if dims is not 1, 2, 3, outcomes is not [k**n, D] with such a D, or target is
        not [D].
    """
    _check_dims(dims)
    _check_outcomes(outcomes, side, dims, (1, 2, 3) if dims == 1 else (2, 3))
    _check_vector("target", target, (outcomes.shape[1],), "D")
    corners = outcomes[grid_cells(side, dims)]  # [C, 2**n, D]
    candidates = cell_candidates(corners, target)  # [C, M, n]
    points = jax.vmap(jax.vmap(cell_point, in_axes=(None, 0)))(corners, candidates)  # [C, M, D]
    residual = jnp.sum((points - target[None, None]) ** 2, axis=-1).reshape(-1)
    best = jnp.argmin(residual)
    cell, u = best // candidates.shape[1], candidates.reshape(-1, dims)[best]
    first, step = _axis_spec(side, symmetric)
    digits = []  # the cell's multi-index, c_0 first
    for _ in range(dims - 1):
        digits.append(cell % (side - 1))
        cell = cell // (side - 1)
    return first + step * (jnp.stack([*digits, cell]).astype(u.dtype) + u)


def _triangle_areas(corners: jax.Array) -> jax.Array:
    """corners [4, 2] -> [4] signed areas (x2) of the triangles of both diagonal splits."""

    def cross(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    p00, p10, p11, p01 = corners
    split_00_11 = [cross(p00, p10, p11), cross(p00, p11, p01)]
    split_10_01 = [cross(p10, p11, p01), cross(p10, p01, p00)]
    return jnp.stack(split_00_11 + split_10_01)


def _fold_fraction_1d(outcomes: jax.Array) -> jax.Array:
    """outcomes [k, D] -> [] fraction of the polyline's k - 2 vertices where it turns back."""
    if outcomes.shape[0] < 3:
        return jnp.zeros((), jnp.float32)
    segments = outcomes[1:] - outcomes[:-1]  # [k-1, D]
    turn = jnp.sum(segments[:-1] * segments[1:], axis=-1)  # [k-2] cos(angle) * lengths
    length_sq = jnp.sum(segments**2, axis=-1)
    folded = (turn < 0) | (length_sq[:-1] == 0) | (length_sq[1:] == 0)
    return jnp.mean(folded.astype(jnp.float32))


def _corner_jacobians(dims: int) -> tuple[np.ndarray, np.ndarray]:
    """(high, low) [2**n, n] corner indices: the Jacobian of the multilinear cell map at corner i
    has column j = corner high[i, j] - corner low[i, j] (the cell edge along u_j through i)."""
    offsets = cell_corner_offsets(dims)
    lookup = {tuple(bits): i for i, bits in enumerate(offsets)}

    def corner(bits, j, bit):
        return lookup[tuple(np.where(np.arange(dims) == j, bit, bits))]

    high = [[corner(bits, j, 1) for j in range(dims)] for bits in offsets]
    low = [[corner(bits, j, 0) for j in range(dims)] for bits in offsets]
    return np.array(high), np.array(low)


def _fold_fraction_3d(outcomes: jax.Array, side: int) -> jax.Array:
    """outcomes [k**3, 3] -> [] fraction of cells not oriented like the majority (or twisted)."""
    high, low = _corner_jacobians(3)
    corners = outcomes[grid_cells(side, 3)]  # [C, 8, 3]
    columns = corners[:, high] - corners[:, low]  # [C, 8 corners, 3 (u_j), 3 (D)]
    det = jnp.sum(columns[..., 0, :] * jnp.cross(columns[..., 1, :], columns[..., 2, :]), axis=-1)
    positive = jnp.all(det > 0, axis=-1)  # [C]
    negative = jnp.all(det < 0, axis=-1)
    majority_positive = jnp.sum(positive) >= jnp.sum(negative)
    unfolded = jnp.where(majority_positive, positive, negative)
    return jnp.mean((~unfolded).astype(jnp.float32))


def fold_fraction(outcomes: jax.Array, side: int, dims: int = 2) -> jax.Array:
    """Fraction of folded cells (n = 2, 3) or turning points (n = 1) of an outcome grid.

    n = 2 (D = 2): each cell's corners (p00, p10, p11, p01) are counter-clockwise in omega space.
    Its orientation is the sign of its signed (shoelace) area, which equals the sum of the two
    triangles of either diagonal split. A cell is *self-intersecting* (a bow-tie) when, for BOTH
    diagonal splits, the two triangles' signed areas have different signs (a simple non-convex cell
    has one split with equal signs and is not counted). The majority orientation is the sign held by
    more non-self-intersecting cells (ties go to counter-clockwise). A cell is folded if it is
    self-intersecting, or its orientation differs from the majority, or its area is exactly zero.

    n = 3 (D = 3): the orientation of a cell at a corner is the sign of the Jacobian determinant of
    its trilinear map there (6 times the signed volume of the tetrahedron of the corner and its 3
    edge neighbours). A cell is oriented if the determinants at all 8 corners are positive, or all
    negative; the majority orientation is the one more cells have (ties go to positive). A cell is
    folded unless it has the majority orientation: mixed signs (a twisted cell, or one with a
    re-entrant corner: stricter than the n = 2 rule, which spares simple non-convex cells) and zero
    determinants (degenerate cells) count as folded.

    n = 1 (any D): a polyline has no orientation in D >= 2, so a fold is a local reversal: the
    fraction of the k - 2 inner vertices where consecutive segments s_i, s_{i+1} turn back by more
    than 90 degrees (s_i . s_{i+1} < 0, in D = 1 a change of direction), or where one of them has
    zero length. It is 0 for k = 2. Loops that cross themselves without a sharp turn are not
    counted.

    A cleanly unfolded grid, however rotated or mirrored, scores 0 in every n.

    Args:
      outcomes: [k**n, D] outcome grid, in make_control_grid order (D = n for n = 2, 3).
      side: k, points per axis.
      dims: n, the grid dimension (1, 2, 3).

    Returns:
      [] float32 fraction of the (k-1)**n cells (n = 2, 3) or k - 2 vertices (n = 1) that fold.

    Raises:
      ValueError: if dims is not 1, 2, 3, or outcomes is not [k**n, D] with D = n for n = 2, 3
        (cells have an orientation only when they fill the target space).
    """
    _check_dims(dims)
    why = "" if dims == 1 else " (n-dim cells have an orientation only in D = n)"
    _check_outcomes(outcomes, side, dims, None if dims == 1 else (dims,), why)
    if dims == 1:
        return _fold_fraction_1d(outcomes)
    if dims == 3:
        return _fold_fraction_3d(outcomes, side)
    areas = jax.vmap(_triangle_areas)(outcomes[grid_cells(side)])  # [C, 4]
    signs = jnp.sign(areas)
    self_intersecting = (signs[:, 0] != signs[:, 1]) & (signs[:, 2] != signs[:, 3])
    orientation = jnp.sign(areas[:, 0] + areas[:, 1])
    positive = jnp.sum((orientation > 0) & ~self_intersecting)
    negative = jnp.sum((orientation < 0) & ~self_intersecting)
    majority = jnp.where(positive >= negative, 1.0, -1.0)
    folded = self_intersecting | (orientation != majority)
    return jnp.mean(folded.astype(jnp.float32))


def as_points(values, size: int, name: str = "targets") -> tuple[np.ndarray, bool]:
    """``values`` ([size] or [N, size], finite) as float32 [N, size], and whether one was given.

    Raises:
      ValueError: naming ``name`` and the bad shape or value.
    """
    points = np.asarray(values, np.float32)
    if points.ndim not in (1, 2) or points.shape[-1] != size:
        raise ValueError(f"{name} must be [{size}] or [N, {size}], got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"{name} must be finite, got {values!r}")
    return points.reshape(-1, size), points.ndim == 1
