"""The affordance interface on the hexapod: the planners that pick omega for a target.

At each time point the controller reads the TRUE state, predicts the outcome grid of the time
points left (the proposer closed loop through the learned predictor), picks omega by the inverse
map of that grid (grid.omega_for_target), and executes one time point of the proposer's action
in MJX. Everything is batched over targets (worlds).

Re-planning (``replan``):

- ``"continue"`` (default): the grid policies continue from the current state in the frame of the
  walk's start, the frame they were trained in (the proposer sees its displacement so far, as at
  later time points of a training rollout); the target stays the displacement from the start.
- ``"restart"``: every time point starts fresh grid policies from the current state (the
  proposer sees xy = 0 and the first time points of its gaits), aimed at the displacement still
  wanted.

The predictor's raw sigma (``sigma``): every training unroll starts from rest with the raw
sigma ``networks.INITIAL_RAW_SIGMA`` and carries it, recurrently, to its later time points. A
re-plan mid-walk starts from a true mid-walk state:

- ``"reset"``: with the rest state's raw sigma, a pairing the predictor never saw in training
  (the original's ``generate`` from any state);
- ``"carry"``: with the raw sigma carried along the walk, one predictor step from each true
  state with the action executed there, the pairing of a training unroll's later time points.

Planner (``planner``): ``"learned"`` predicts the grid through the predictor (the interface as
the paper defines it); ``"true"`` simulates every grid policy's continuation in MJX from a copy
of each world (G worlds per target): the interface's floor with a perfect predictor. Two planners
use the ACTUAL outcome grid from rest, simulated once (G worlds, shared by every target, since
every walk starts at rest):

- ``"measured"``: omega from the inverse map of the actual grid, held for the whole walk (the
  proposer's policy still closes the loop on the true state every time point): the paper's
  "reach a target by interpolating the grid", without re-planning. The proposer is a function of
  a continuous omega, so the actual map can be measured on a finer lattice than the training
  grid (``measure_side``, e.g. 13 for a 7 x 7 grid: cells of half the size) at no cost but
  worlds.
- ``"corrected"``: the learned planner (``continue``) whose predicted grid is corrected by the
  predictor's error on the grid from rest, ``(actual - predicted) * steps_left / horizon``: exact
  at the start, fading as the walk goes on.
- ``"measured_then_learned"``: the measured planner's omega held for the first ``hold`` time
  points (default all but the last), then the learned planner (``continue``) re-plans from the
  true state for the rest: the actual map steers the bulk of the walk and the predictor corrects
  its drift where its own error is smallest, one or two time points ahead.

These four always re-plan in the walk's frame (``continue``). ``walk.py`` walks with them.
"""

import functools
from collections.abc import Callable
from typing import Literal, get_args

import jax
import jax.numpy as jnp

from mjx_affordance import grid
from mjx_affordance.robots.hexapod import dynamics, env, learner, sim
from mjx_affordance.robots.hexapod.config import HexapodConfig, WalkReplan, WalkSigma

Replan = WalkReplan


REPLANS = get_args(WalkReplan)


Sigma = WalkSigma


SIGMAS = get_args(WalkSigma)


Planner = Literal["learned", "true", "measured", "corrected", "measured_then_learned"]


PLANNERS = get_args(Planner)


MAP_PLANNERS = ("measured", "corrected", "measured_then_learned")  # they read the actual map


def plan_omega(
    model: learner.HexapodModel,
    params: dict,
    state: jax.Array,
    target: jax.Array,
    steps_left,
    horizon: int | None = None,
    origin: jax.Array | None = None,
    raw_sigma: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """The control point whose imagined outcome reaches a target displacement (the affordance).

    Two frames (``origin``):

    - None (a fresh policy from here): the grid policies start at ``state`` as if at their first
      time point (the proposer sees xy = 0) and ``target`` is the displacement wanted from the
      current position.
    - the walk's start state: the grid policies CONTINUE from ``state`` in the frame they were
      trained in (the proposer sees xy relative to ``origin``, as at later time points of a
      training rollout) and ``target`` is the displacement wanted from ``origin``.

    Args:
      model: the run's networks and grid.
      params: {'predictor', 'proposer'} params.
      state: [24] the current state (absolute, or relative to ``origin``).
      target: [2] the wanted displacement (physical units), from the current position or, with
        ``origin``, from the origin.
      steps_left: time points of the plan (static, unless ``horizon`` is given).
      horizon: if given (static, >= steps_left), the grid is imagined over ``horizon`` time points
        and read at ``steps_left``, which may then be traced: one program for every steps_left.
      origin: [24] None, or the state the frame and the target are measured from.
      raw_sigma: [24] the predictor's raw sigma at ``state`` (:func:`imagine_grid`).

    Returns:
      (omega [2], predicted_grid [G, 2] the grid's imagined displacements after steps_left, from
      the current position or, with ``origin``, from the origin).
    """
    origin = state if origin is None else origin
    state = env.relative_sensors(state, origin)
    steps = steps_left if horizon is None else horizon
    _, means, _ = dynamics.imagine_grid(model, params, state, steps, raw_sigma)
    zero = env.relative_sensors(origin, origin)
    predicted = learner.displacement(jnp.take(means, steps_left - 1, axis=1), zero)
    omega = grid.omega_for_target(predicted, target, model.side, symmetric=model.symmetric)
    return omega, predicted


def make_planner(
    config: HexapodConfig,
    model: learner.HexapodModel,
    replan: Replan = "continue",
) -> Callable:
    """A planner ``plan(params, state, origin, target, steps_left, raw_sigma=None) -> (omega,
    action, grid)``.

    Shapes: state and origin [24], target [2], steps_left [], raw_sigma [24] or None (the rest
    state's), omega [2], action [36], grid [G, 2].

    ``state`` is the true sensor vector (absolute), ``origin`` the walk's start (absolute),
    ``target`` the displacement wanted from the origin (physical units), ``steps_left`` (traced,
    1..horizon) the time points left. The grid is the imagined displacements from the origin
    after ``steps_left``. One program serves every ``steps_left``: the grid is imagined over the
    full horizon and read at the time point ``steps_left``.
    """
    if replan not in REPLANS:
        raise ValueError(f"replan must be one of {', '.join(REPLANS)}; got {replan!r}")

    def plan(params, state, origin, target, steps_left, raw_sigma=None):
        frame = _frame(replan, state, origin)
        offset = 0.0 if replan == "continue" else learner.displacement(state, origin)
        wanted = target - offset
        omega, outcomes = plan_omega(
            model, params, state, wanted, steps_left, config.horizon, frame, raw_sigma
        )
        relative = env.relative_sensors(state, frame)
        action = model.nets.proposer.apply(params["proposer"], relative, omega)
        return omega, action, outcomes + offset

    return plan


def _frame(replan: Replan, state: jax.Array, origin: jax.Array) -> jax.Array:
    """The state a re-plan's networks see positions from: the walk's start (``continue``) or
    the current state (``restart``)."""
    return origin if replan == "continue" else state


def make_sigma_step(model: learner.HexapodModel, replan: Replan = "continue") -> Callable:
    """``step(params, state, origin, raw_sigma, action) -> raw_sigma``: the predictor's raw sigma
    after ``action`` from the true ``state`` (in the planner's frame, as ``make_planner``'s), for
    ``sigma="carry"``. Shapes as make_planner's."""

    def step(params, state, origin, raw_sigma, action):
        relative = env.relative_sensors(state, _frame(replan, state, origin))
        _, raw_sigma = model.nets.predictor.apply(params["predictor"], relative, raw_sigma, action)
        return raw_sigma

    return step


def batched_planner(
    config: HexapodConfig,
    model: learner.HexapodModel,
    replan: Replan = "continue",
    sigma: Sigma = "reset",
    plan: Callable | None = None,
) -> tuple[Callable, Callable]:
    """``(plan, carry)`` jitted over worlds: ``plan(params, states, origins, targets, steps_left,
    raw_sigmas)`` as make_planner's (``plan``, default one for ``replan``), and ``carry(params,
    states, origins, raw_sigmas, actions) -> raw_sigmas``, make_sigma_step's for ``sigma`` "carry"
    and the raw sigmas unchanged for "reset". ``params`` and ``steps_left`` are shared."""
    if sigma not in SIGMAS:
        raise ValueError(f"sigma must be one of {', '.join(SIGMAS)}; got {sigma!r}")
    plan = plan or make_planner(config, model, replan)
    plan_all = jax.jit(jax.vmap(plan, in_axes=(None, 0, 0, 0, None, 0)))
    if sigma == "reset":
        return plan_all, lambda params, states, origins, raw_sigmas, actions: raw_sigmas
    step = make_sigma_step(model, replan)
    return plan_all, jax.jit(jax.vmap(step, in_axes=(None, 0, 0, 0, 0)))


def refined_side(side: int, factor: int) -> int:
    """The side of a lattice of omegas whose cells are ``factor`` times smaller than a
    ``side`` x ``side`` grid's (the grid's nodes among its own): the measured planners'
    ``measure_side``."""
    return factor * (side - 1) + 1


@functools.partial(jax.jit, static_argnames=("side", "symmetric"))
def invert_grids(outcomes: jax.Array, targets: jax.Array, side: int, symmetric: bool):
    """grid.omega_for_target per world: grids [W, G, 2], targets [W, 2] -> omegas [W, 2]."""
    invert = lambda g, t: grid.omega_for_target(g, t, side, symmetric=symmetric)
    return jax.vmap(invert)(outcomes, targets)


def true_grids(model, params, sim, data, steps: int) -> jax.Array:
    """Each world's TRUE grid [W, G, 2]: every grid policy continued from a copy of the world
    (G forks per world) for ``steps`` time points, displacements from the rest state."""
    n, g = jax.tree.leaves(data)[0].shape[0], model.grid.shape[0]
    forks = sim.fork(data, g)
    omegas = jnp.tile(model.grid, (n, 1))
    outcomes = sim.continued_outcomes(params["proposer"], forks, omegas, steps)
    return outcomes.reshape(n, g, 2)


def true_plan(model, params, sim, data, targets, steps_left: int) -> jax.Array:
    """Omegas [W, 2] by the inverse map of each world's TRUE grid: G forks per world."""
    outcomes = true_grids(model, params, sim, data, steps_left)
    return invert_grids(outcomes, targets, model.side, model.symmetric)


def random_grid_targets(
    key: jax.Array, outcomes: jax.Array, n: int, config: HexapodConfig
) -> jax.Array:
    """``n`` reachable targets [n, 2]: the true outcome grid [G, 2] at random omegas."""
    omegas = jax.random.uniform(key, (n, 2), minval=-1.0, maxval=1.0)
    interpolate = lambda omega: grid.bilinear_outcome(
        outcomes, omega, config.grid_side, symmetric=config.symmetric_grid
    )
    return jax.vmap(interpolate)(omegas)


def measured_map(
    config: HexapodConfig,
    model: learner.HexapodModel,
    params: dict,
    sim: sim.Simulator,
    measure_side: int | None = None,
) -> jax.Array:
    """The ACTUAL map from rest [S^2, 2]: the final displacement of the proposer's policy at
    every omega of an S x S lattice (S = ``measure_side``; default: the grid itself, the actual
    outcome grid), closed loop on the true state for ``horizon`` time points, S^2 worlds. What
    the measured planners of :func:`walk_to_targets` invert; measure it once and pass it as
    ``measured`` to walk many times with the same lattice."""
    if measure_side is not None and (
        not isinstance(measure_side, int) or isinstance(measure_side, bool) or measure_side < 2
    ):
        raise ValueError(f"measure_side must be an integer >= 2; got {measure_side!r}")
    if measure_side is None:
        return jnp.asarray(sim.grid_outcomes(params["proposer"], config.horizon)["displacement"])
    lattice = grid.make_control_grid(measure_side, symmetric=model.symmetric)
    rest = sim.start_batch(lattice.shape[0])
    return sim.continued_outcomes(params["proposer"], rest, lattice, config.horizon)
