"""The multilinear map of one grid cell and its inverse: the candidates of grid.omega_for_target.

A cell of an n-dim grid (n = 1, 2, 3) has 2**n corners, ordered by cell_corner_offsets (a Gray
code: consecutive corners share an edge; for n = 2 the counter-clockwise p00, p10, p11, p01). The
functions here work in the cell's coordinates u in [0, 1]**n (u_j along omega coordinate j); they
know nothing of grid sizes or value conventions, and grid.py imports them (never the reverse).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np

# Gauss-Newton iterations of the inverse cell map. From the cell centre, 6 are exact to float32
# round-off for the mildly warped cells of a trained outcome grid; affine cells need one.
_INVERSE_ITERATIONS = 6
# Tikhonov term on the normal equations, relative to their trace: keeps degenerate (collapsed)
# cells finite without moving the solution of well-conditioned ones.
_RELATIVE_DAMPING = 1e-9
# Smallest absolute value a normal-equation determinant or edge length may take (avoids 0 / 0).
_TINY = 1e-30


@functools.cache
def cell_corner_offsets(dims: int) -> np.ndarray:
    """The offsets of a cell's corners from its first corner, in grid_cells order.

    Corner i has the offsets of the reflected binary Gray code i ^ (i >> 1), bit j along omega
    coordinate j: consecutive corners (and the last and the first) differ along one coordinate.
    n = 1: (0), (1); n = 2: (0, 0), (1, 0), (1, 1), (0, 1), counter-clockwise; n = 3: the n = 2
    square at u_2 = 0, then its reflection at u_2 = 1: (0, 1, 1), (1, 1, 1), (1, 0, 1), (0, 0, 1).

    Args:
      dims: n, the control dimension (>= 1).

    Returns:
      [2**n, n] int offsets in {0, 1} (read-only).
    """
    if dims < 1:
        raise ValueError(f"dims must be an integer >= 1 (control dimensions); got {dims}")
    gray = np.arange(2**dims) ^ (np.arange(2**dims) >> 1)
    offsets = (gray[:, None] >> np.arange(dims)[None]) & 1
    offsets.setflags(write=False)
    return offsets


def _corner_index(dims: int, bits) -> int:
    """The position in cell_corner_offsets(dims) of the corner with the given offsets."""
    return int(np.flatnonzero((cell_corner_offsets(dims) == np.asarray(bits)).all(axis=1))[0])


def cell_point(corners: jax.Array, u: jax.Array) -> jax.Array:
    """The multilinear interpolation of one cell.

    Args:
      corners: [2**n, D] the cell's corner outcomes, in cell_corner_offsets order.
      u: [n] cell coordinates (in [0, 1]**n inside the cell).

    Returns:
      [D] sum over corners of prod_j (u_j or 1 - u_j) * corner (for n = 2 the bilinear
      (1-u)(1-v) p00 + u(1-v) p10 + uv p11 + (1-u)v p01, evaluated in that order).
    """
    coordinates = [u[j] for j in range(u.shape[-1])]
    point = None
    for corner, bits in enumerate(cell_corner_offsets(u.shape[-1])):
        weight = None
        for coordinate, bit in zip(coordinates, bits, strict=True):
            factor = coordinate if bit else 1 - coordinate
            weight = factor if weight is None else weight * factor
        term = weight * corners[corner]
        point = term if point is None else point + term
    return point


def _solve(matrix: jax.Array, rhs: jax.Array) -> jax.Array:
    """matrix [m, m] (m = 2, 3), rhs [m] -> x [m] with matrix @ x = rhs, by Cramer's rule."""
    if matrix.shape[0] == 2:
        rows = [jnp.stack([matrix[1, 1], -matrix[0, 1]]), jnp.stack([-matrix[1, 0], matrix[0, 0]])]
        det = matrix[0, 0] * matrix[1, 1] - matrix[0, 1] * matrix[1, 0]
    else:
        columns = [matrix[:, 0], matrix[:, 1], matrix[:, 2]]
        rows = [jnp.cross(columns[(i + 1) % 3], columns[(i + 2) % 3]) for i in range(3)]
        det = jnp.dot(columns[0], rows[0])
    det = jnp.where(jnp.abs(det) > _TINY, det, _TINY)
    return jnp.stack([jnp.dot(row, rhs) for row in rows]) / det


def _damped(matrix: jax.Array) -> jax.Array:
    return matrix + _RELATIVE_DAMPING * jnp.trace(matrix) * jnp.eye(matrix.shape[0])


def _gauss_newton_uv(corners: jax.Array, target: jax.Array) -> jax.Array:
    """corners [4, D], target [D] -> uv [2] in [0, 1]**2 minimising |bilinear(uv) - target|.

    Projected Gauss-Newton from the cell centre (Newton for D = 2): each step solves the 2x2 normal
    equations and clips to the unit square.
    """
    edge_u = corners[1] - corners[0]
    edge_v = corners[3] - corners[0]
    twist = corners[2] - corners[1] - corners[3] + corners[0]

    def step(_, uv):
        residual = cell_point(corners, uv) - target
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


def _gauss_newton_uvw(corners: jax.Array, target: jax.Array) -> jax.Array:
    """corners [8, D] (D = 2, 3), target [D] -> u [3] in [0, 1]**3 minimising the residual.

    Projected Gauss-Newton from the cell centre, clipped to the unit cube after each step: Newton
    for D = 3; for D = 2 the minimum-norm step J^T (J J^T)^-1 r (the 3x3 normal matrix would be
    singular).
    """
    jacobian = jax.jacfwd(cell_point, argnums=1)

    def step(_, u):
        residual = cell_point(corners, u) - target
        jac = jacobian(corners, u)  # [D, 3]
        if jac.shape[0] >= 3:
            delta = _solve(_damped(jac.T @ jac), jac.T @ residual)
        else:
            delta = jac.T @ _solve(_damped(jac @ jac.T), residual)
        return jnp.clip(u - delta, 0.0, 1.0)

    return jax.lax.fori_loop(0, _INVERSE_ITERATIONS, step, jnp.full((3,), 0.5, target.dtype))


def _segment_parameter(start: jax.Array, end: jax.Array, target: jax.Array) -> jax.Array:
    """start, end, target [D] -> [] t in [0, 1] of the segment point nearest the target."""
    along = end - start
    t = jnp.dot(target - start, along) / jnp.maximum(jnp.dot(along, along), _TINY)
    return jnp.clip(t, 0.0, 1.0)


# The n = 2 cell edges as (from, to) corner indices, and the (u, v) of each corner, as they were
# before the n-dim edges: kept so that the n = 2 inverse map keeps its results bit for bit.
_EDGE_FROM = np.array([0, 1, 2, 3])
_EDGE_TO = np.array([1, 2, 3, 0])
_CORNER_UV = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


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


@functools.cache
def _cube_edges(dims: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The n * 2**(n-1) edges of the unit n-cube: (low corner [E], high corner [E], axis [E, n])."""
    offsets = cell_corner_offsets(dims)
    low, high, axis = [], [], []
    for j in range(dims):
        for bits in offsets[offsets[:, j] == 0]:
            low.append(_corner_index(dims, bits))
            high.append(_corner_index(dims, bits + np.eye(dims, dtype=int)[j]))
            axis.append(np.eye(dims)[j])
    return np.array(low), np.array(high), np.array(axis)


def _edge_coordinates(corners: jax.Array, target: jax.Array) -> jax.Array:
    """corners [2**n, D], target [D] -> [n * 2**(n-1), n] u of the closest point on each edge."""
    dims = int(np.log2(corners.shape[0]))
    low, high, axis = _cube_edges(dims)
    t = jax.vmap(_segment_parameter, in_axes=(0, 0, None))(corners[low], corners[high], target)
    start = jnp.asarray(cell_corner_offsets(dims)[low], target.dtype)
    return start + t[:, None] * jnp.asarray(axis, target.dtype)


@functools.cache
def _cube_faces() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The 6 faces of the unit cube: corners [6, 4] (counter-clockwise in the face's coordinates
    (a, b), the free axes in increasing order), and u = base + s * axis_a + t * axis_b ([6, 3]
    each) of the face point with face coordinates (s, t)."""
    corners, base, axis_a, axis_b = [], [], [], []
    for j in range(3):
        a, b = (axis for axis in range(3) if axis != j)
        for side in (0, 1):
            face = []
            for da, db in ((0, 0), (1, 0), (1, 1), (0, 1)):
                bits = np.zeros(3, int)
                bits[[j, a, b]] = side, da, db
                face.append(_corner_index(3, bits))
            corners.append(face)
            base.append(side * np.eye(3)[j])
            axis_a.append(np.eye(3)[a])
            axis_b.append(np.eye(3)[b])
    return tuple(np.array(x) for x in (corners, base, axis_a, axis_b))


def _face_coordinates(corners: jax.Array, target: jax.Array) -> jax.Array:
    """corners [8, D], target [D] -> [6, 3] u of each face's (bilinear) inverse for the target."""
    face_corners, base, axis_a, axis_b = _cube_faces()
    st = jax.vmap(_gauss_newton_uv, in_axes=(0, None))(corners[face_corners], target)  # [6, 2]
    dtype = target.dtype
    return (
        jnp.asarray(base, dtype)
        + st[:, :1] * jnp.asarray(axis_a, dtype)
        + st[:, 1:] * jnp.asarray(axis_b, dtype)
    )


def cell_candidates(corners: jax.Array, target: jax.Array) -> jax.Array:
    """Candidate cell coordinates, for every cell, of the point nearest a target.

    n = 1 (a polyline): the closest point of each segment, in closed form (1 candidate per cell).
    n = 2: projected Gauss-Newton for the cell's inverse bilinear map, then the closest point of
    each of the 4 straight edges (5 candidates).
    n = 3: projected Gauss-Newton in the 3 cell coordinates, the inverse bilinear map of each of the
    6 faces, and the closest point of each of the 12 straight edges (19 candidates). The nearest
    point of a cell lies inside it, inside a face or on an edge (vertices are edge end points), so
    one candidate is that point whenever Gauss-Newton converges.

    Args:
      corners: [C, 2**n, D] corner outcomes of every cell, in cell_corner_offsets order.
      target: [D] the desired outcome.

    Returns:
      [C, M, n] candidates u in [0, 1]**n (M = 1, 5, 19 for n = 1, 2, 3).
    """
    dims = int(np.log2(corners.shape[1]))
    edges = jax.vmap(_edge_coordinates, in_axes=(0, None))
    if dims == 1:
        return edges(corners, target)
    if dims == 2:
        interior = jax.vmap(_gauss_newton_uv, in_axes=(0, None))(corners, target)  # [C, 2]
        legacy_edges = jax.vmap(_edge_uvs, in_axes=(0, None))(corners, target)  # [C, 4, 2]
        return jnp.concatenate([interior[:, None], legacy_edges], axis=1)
    interior = jax.vmap(_gauss_newton_uvw, in_axes=(0, None))(corners, target)  # [C, 3]
    faces = jax.vmap(_face_coordinates, in_axes=(0, None))(corners, target)  # [C, 6, 3]
    return jnp.concatenate([interior[:, None], faces, edges(corners, target)], axis=1)
