"""Losses of the predictor and the proposer: spread objectives, grid smoothness, Gaussian NLL.

Each function works on ONE example (one state's outcome grid, or one prediction); vmap and average
at the call site. The paper (arXiv 1708.04391) has no numbered equations, so citations name its
subsection; original-code.md documents the original notebooks.
"""

import jax
import jax.numpy as jnp
import numpy as np

Metrics = dict[str, jax.Array]

# The floor on the predicted variance: the original's sigma^2 = ELU(raw) + 1.001 (original-code.md
# 3.5).
DEFAULT_MIN_VARIANCE = 1e-3
# The reacher proposer's smoothness weight: loss = -minD + 0.1 * delta (original-code.md 2.7).
DEFAULT_SMOOTHNESS_WEIGHT = 0.1
# Soft-min temperature, in the units of the (squared) distance. Tune it to the outcome scale: the
# hexapod's final min squared distance is ~0.05 (scaled units), the reacher's is O(1).
DEFAULT_SOFTMIN_TEMPERATURE = 1e-2

SPREAD_OBJECTIVES = ("min", "softmin", "nn")
NLL_FORMS = ("original", "standard")
SIGMA_REGULARISER_FORMS = ("original", "mean_sigma")


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}; got {value!r}")


def _safe_sqrt(x: jax.Array) -> jax.Array:
    """sqrt with a zero (not NaN) gradient at 0, for coincident points."""
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def pairwise_sq_distances(x: jax.Array) -> jax.Array:
    """Squared euclidean distances between all points.

    Args:
      x: [G, D] points.

    Returns:
      [G, G] d[i, j] = sum_c (x[j, c] - x[i, c])**2 (zero diagonal). Computed from differences, not
      |x|^2 - 2 x.y + |y|^2, so small distances between far-out points keep their precision.
    """
    return jnp.sum((x[None, :, :] - x[:, None, :]) ** 2, axis=-1)


def _off_diagonal_distances(x: jax.Array, squared: bool) -> jax.Array:
    """x [G, D] -> [G, G] (squared) distances with +inf on the diagonal."""
    if x.shape[0] < 2:
        raise ValueError(f"x must hold at least 2 points; got shape {x.shape}")
    eye = jnp.eye(x.shape[0], dtype=bool)
    d_sq = jnp.where(eye, jnp.inf, pairwise_sq_distances(x))
    return d_sq if squared else _safe_sqrt(d_sq)


def min_pairwise_distance(x: jax.Array, *, squared: bool = True) -> jax.Array:
    """The original proposer objective minD: the smallest distance between two distinct points.

    Paper, Method ("maximise the minimum distance between them"); original-code.md 1:
    min over ordered pairs i != j of the SQUARED euclidean distance (the original adds 1e6 to the
    diagonal; here it is masked with +inf). Only the closest pair receives a gradient.

    Args:
      x: [G, D] outcomes of the G grid points (G >= 2).
      squared: True (the original) for the squared distance, False for the plain distance.

    Returns:
      [] the minimum.
    """
    return jnp.min(_off_diagonal_distances(x, squared))


def soft_min_pairwise_distance(
    x: jax.Array, temperature: float | jax.Array, *, squared: bool = True
) -> jax.Array:
    """A smooth lower bound of min_pairwise_distance that gives a gradient to every pair.

    soft_min = -T * logsumexp(-d_ij / T) over the G (G - 1) / 2 unordered pairs i < j (no
    normalising constant). It satisfies min - T log(G (G - 1) / 2) <= soft_min <= min and tends to
    the hard minimum as T -> 0; pair ij gets the gradient weight softmax(-d / T)_ij.

    Args:
      x: [G, D] outcomes of the G grid points (G >= 2).
      temperature: T > 0, in the units of d.
      squared: True for squared distances (like the original's minD), False for plain distances.

    Returns:
      [] the soft minimum.
    """
    upper_i, upper_j = np.triu_indices(x.shape[0], k=1)
    d = _off_diagonal_distances(x, squared)[upper_i, upper_j]
    return -temperature * jax.nn.logsumexp(-d / temperature)


def mean_nearest_neighbour_distance(x: jax.Array, *, squared: bool = False) -> jax.Array:
    """Mean over points of the distance to the nearest other point (a spacing in outcome units).

    Args:
      x: [G, D] outcomes of the G grid points (G >= 2).
      squared: False for the plain distance, True for the squared distance.

    Returns:
      [] mean_i min_{j != i} d_ij.
    """
    return jnp.mean(jnp.min(_off_diagonal_distances(x, squared), axis=-1))


def grid_smoothness(outputs: jax.Array, side: int, dims: int = 2) -> jax.Array:
    """The original reacher's neighbour smoothness delta (original-code.md 2.7), for n-dim grids.

    delta = sum over the n omega coordinates j of mean((G_lo - G_hi)**2), where G is outputs
    reshaped to [k, ..., k (n axes, the last = omega coordinate 0), D_all] and G_lo, G_hi are its
    slices 0 ... k-2 and 1 ... k-1 along coordinate j; each term is a mean over its own
    k**(n-1) (k - 1) D_all elements. For n = 2 this is the original's
    mean((G[:, :-1] - G[:, 1:])**2) + mean((G[:-1, :] - G[1:, :])**2) with G [k (row = omega_y),
    k (col = omega_x), D_all]. The original applies it to all 24 predicted link coordinates.

    Args:
      outputs: [k**n, D_all] every predicted output of the grid points, in make_control_grid order.
      side: k, points per axis (>= 2).
      dims: n, the grid dimension (>= 1).

    Returns:
      [] delta.

    Raises:
      ValueError: if side < 2, dims < 1, or outputs is not [k**n, D_all].
    """
    if side < 2 or dims < 1:
        raise ValueError(f"side must be >= 2 and dims >= 1; got side {side}, dims {dims}")
    if outputs.ndim != 2 or outputs.shape[0] != side**dims:
        raise ValueError(
            f"outputs must have shape [side**dims = {side**dims}, D_all]; got {outputs.shape}"
        )
    g = outputs.reshape((side,) * dims + (-1,))
    delta = None
    for coordinate in range(dims):
        axis = dims - 1 - coordinate  # coordinate 0 varies fastest: the last grid axis
        low = jax.lax.slice_in_dim(g, 0, side - 1, axis=axis)
        high = jax.lax.slice_in_dim(g, 1, side, axis=axis)
        term = jnp.mean((low - high) ** 2)
        delta = term if delta is None else delta + term
    return delta


def spread_loss(
    outcomes_target: jax.Array,
    outputs_all: jax.Array,
    side: int,
    *,
    objective: str = "min",
    smoothness_weight: float | jax.Array = DEFAULT_SMOOTHNESS_WEIGHT,
    temperature: float | jax.Array = DEFAULT_SOFTMIN_TEMPERATURE,
    squared: bool = True,
    dims: int = 2,
) -> tuple[jax.Array, Metrics]:
    """The proposer's loss for one state: -spread + smoothness_weight * smoothness.

    The reacher's loss is -minD(tip) + 0.1 * delta (paper, Experiments: Reaching task;
    original-code.md 2.7); the hexapod's original uses smoothness_weight = 0 and adds
    sigma_regulariser instead.

    Args:
      outcomes_target: [G, D] grid outcomes in the target space (e.g. the tip position).
      outputs_all: [G, D_all] all predicted outputs, for the smoothness term.
      side: k, points per axis (G = k**dims).
      objective: "min" (min_pairwise_distance, the original), "softmin"
        (soft_min_pairwise_distance) or "nn" (mean_nearest_neighbour_distance).
      smoothness_weight: weight of grid_smoothness; may be traced.
      temperature: soft-min temperature (objective "softmin" only); may be traced.
      squared: whether the spread uses squared distances (forwarded to every objective).
      dims: n, the grid dimension, for the smoothness term's neighbours (2: the reacher and hexapod
        grids).

    Returns:
      ([] loss, metrics with "spread", "smoothness" and "min_sq_distance", the hard minimum squared
      distance, which is logged whatever the objective).

    Raises:
      ValueError: for an unknown objective.
    """
    _check_choice("objective", objective, SPREAD_OBJECTIVES)
    if objective == "min":
        spread = min_pairwise_distance(outcomes_target, squared=squared)
    elif objective == "softmin":
        spread = soft_min_pairwise_distance(outcomes_target, temperature, squared=squared)
    else:
        spread = mean_nearest_neighbour_distance(outcomes_target, squared=squared)
    smoothness = grid_smoothness(outputs_all, side, dims)
    loss = -spread + smoothness_weight * smoothness
    metrics = {
        "spread": spread,
        "smoothness": smoothness,
        "min_sq_distance": jax.lax.stop_gradient(min_pairwise_distance(outcomes_target)),
    }
    return loss, metrics


def variance_from_raw(
    raw: jax.Array, min_variance: float | jax.Array = DEFAULT_MIN_VARIANCE
) -> jax.Array:
    """The predicted variance sigma^2 = ELU(raw) + 1 + min_variance >= min_variance (any shape).

    The original's ELU(raw) + 1.001 (original-code.md 3.4): smooth, ~exp(raw) for raw < 0, linear
    for raw > 0, and equal to 1 + min_variance at raw = 0.

    ELU(raw) + 1 is evaluated as exp(raw) for raw <= 0 (identical value and gradient): the literal
    form cancels in float32 (ELU(-4) + 1 keeps only ~5 digits).
    """
    elu_plus_one = jnp.where(raw > 0, raw + 1.0, jnp.exp(jnp.minimum(raw, 0.0)))
    return elu_plus_one + min_variance


def gaussian_nll(
    mean: jax.Array,
    raw_sigma: jax.Array,
    target: jax.Array,
    *,
    min_variance: float | jax.Array = DEFAULT_MIN_VARIANCE,
    form: str = "original",
    weight: jax.Array | None = None,
) -> tuple[jax.Array, Metrics]:
    """The hexapod predictor's Gaussian negative log-likelihood (paper, Experiments: hexapod).

    With var = variance_from_raw(raw_sigma) and all means over every element:
      "original" (the code, original-code.md 3.5): tau = 1 / var,
        L = mean(tau * (y - mu)**2) - 0.5 * mean(log tau)
          = mean((y - mu)**2 / var) + 0.5 * mean(log var),
        whose minimiser is var = 2 (y - mu)**2 (NOT the standard NLL).
      "standard": L = 0.5 * mean((y - mu)**2 / var + log var), minimised at var = (y - mu)**2; the
        constant 0.5 log(2 pi) is dropped.

    Args:
      mean: [...] predicted means (e.g. [T, 24] over a rollout).
      raw_sigma: [...] raw (pre-activation) uncertainties, same shape.
      target: [...] observed values, same shape.
      min_variance: the variance floor (the original's 0.001).
      form: "original" or "standard".
      weight: None, or weights broadcastable to ``mean`` (e.g. 0 for the time points an unroll
        does not cover): every mean above becomes the weighted mean sum(w x) / sum(w).

    Returns:
      ([] loss, metrics with "nll", "mse" = mean((y - mu)**2) and "mean_variance").

    Raises:
      ValueError: for an unknown form.
    """
    _check_choice("form", form, NLL_FORMS)
    variance = variance_from_raw(raw_sigma, min_variance)
    sq_error = (target - mean) ** 2
    if weight is None:
        average = jnp.mean
    else:
        weight = jnp.broadcast_to(weight, mean.shape)
        average = lambda x: jnp.sum(weight * x) / jnp.sum(weight)
    if form == "original":
        nll = average(sq_error / variance) + 0.5 * average(jnp.log(variance))
    else:
        nll = 0.5 * average(sq_error / variance + jnp.log(variance))
    metrics = {"nll": nll, "mse": average(sq_error), "mean_variance": average(variance)}
    return nll, metrics


def sigma_regulariser(
    raw_sigma: jax.Array,
    alpha: float | jax.Array,
    *,
    min_variance: float | jax.Array = DEFAULT_MIN_VARIANCE,
    form: str = "original",
) -> jax.Array:
    """The proposer's uncertainty penalty, ADDED to its loss (paper, Experiments: hexapod).

    Sign: the paper writes the added term as -alpha log<sigma>, which taken literally would reward
    uncertainty, while its text says the term "encourages the proposer to avoid high uncertainty
    points". The original code adds +alpha * mean(log sigma^2) (original-code.md 3.5), which
    penalises uncertainty, so both forms here are positive multiples of a log-uncertainty (the
    paper's expression is read as a term to MAXIMISE):
      "original": +alpha * mean(log var), the code (mean over sensors and grid points).
      "mean_sigma": +alpha * log(mean(sqrt(var))), the paper's log of the mean standard deviation.

    Args:
      raw_sigma: [...] raw uncertainties at the final step (e.g. [G, 24]).
      alpha: the regularisation weight; may be traced.
      min_variance: the variance floor (the original's 0.001).
      form: "original" or "mean_sigma".

    Returns:
      [] the penalty.

    Raises:
      ValueError: for an unknown form.
    """
    _check_choice("form", form, SIGMA_REGULARISER_FORMS)
    variance = variance_from_raw(raw_sigma, min_variance)
    if form == "original":
        return alpha * jnp.mean(jnp.log(variance))
    return alpha * jnp.log(jnp.mean(jnp.sqrt(variance)))
