"""The affordance interface on the hexapod: walk to a target by re-planning every time point.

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

These four always re-plan in the walk's frame (``continue``).
"""

import functools
from collections.abc import Callable
from typing import Literal, get_args

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import configs, grid, hexapod_sim, hexapod_training, networks
from mjx_affordance.envs import hexapod
from mjx_affordance.envs import hexapod_constants as HC

Replan = configs.WalkReplan
REPLANS = get_args(configs.WalkReplan)
Sigma = configs.WalkSigma
SIGMAS = get_args(configs.WalkSigma)
Planner = Literal["learned", "true", "measured", "corrected", "measured_then_learned"]
PLANNERS = get_args(Planner)
MAP_PLANNERS = ("measured", "corrected", "measured_then_learned")  # they read the actual map


def make_planner(
    config: configs.HexapodConfig,
    model: hexapod_training.HexapodModel,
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
        offset = 0.0 if replan == "continue" else hexapod_training.displacement(state, origin)
        wanted = target - offset
        omega, outcomes = hexapod_training.plan_omega(
            model, params, state, wanted, steps_left, config.horizon, frame, raw_sigma
        )
        relative = hexapod.relative_sensors(state, frame)
        action = model.nets.proposer.apply(params["proposer"], relative, omega)
        return omega, action, outcomes + offset

    return plan


def _frame(replan: Replan, state: jax.Array, origin: jax.Array) -> jax.Array:
    """The state a re-plan's networks see positions from: the walk's start (``continue``) or
    the current state (``restart``)."""
    return origin if replan == "continue" else state


def make_sigma_step(model: hexapod_training.HexapodModel, replan: Replan = "continue") -> Callable:
    """``step(params, state, origin, raw_sigma, action) -> raw_sigma``: the predictor's raw sigma
    after ``action`` from the true ``state`` (in the planner's frame, as ``make_planner``'s), for
    ``sigma="carry"``. Shapes as make_planner's."""

    def step(params, state, origin, raw_sigma, action):
        relative = hexapod.relative_sensors(state, _frame(replan, state, origin))
        _, raw_sigma = model.nets.predictor.apply(params["predictor"], relative, raw_sigma, action)
        return raw_sigma

    return step


def batched_planner(
    config: configs.HexapodConfig,
    model: hexapod_training.HexapodModel,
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


def _true_plan(model, params, sim, data, targets, steps_left: int) -> jax.Array:
    """Omegas [W, 2] by the inverse map of each world's TRUE grid: G forks per world."""
    outcomes = true_grids(model, params, sim, data, steps_left)
    return invert_grids(outcomes, targets, model.side, model.symmetric)


def random_grid_targets(
    key: jax.Array, outcomes: jax.Array, n: int, config: configs.HexapodConfig
) -> jax.Array:
    """``n`` reachable targets [n, 2]: the true outcome grid [G, 2] at random omegas."""
    omegas = jax.random.uniform(key, (n, 2), minval=-1.0, maxval=1.0)
    interpolate = lambda omega: grid.bilinear_outcome(
        outcomes, omega, config.grid_side, symmetric=config.symmetric_grid
    )
    return jax.vmap(interpolate)(omegas)


def measured_map(
    config: configs.HexapodConfig,
    model: hexapod_training.HexapodModel,
    params: dict,
    sim: hexapod_sim.HexapodSimulator,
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


def walk_to_targets(
    config: configs.HexapodConfig,
    model: hexapod_training.HexapodModel,
    params: dict,
    sim: hexapod_sim.HexapodSimulator,
    targets: jax.Array,
    plan: Callable | None = None,
    replan: Replan | None = None,
    planner: Planner = "learned",
    measure_side: int | None = None,
    sigma: Sigma | None = None,
    hold: int | None = None,
    measured: jax.Array | None = None,
) -> dict:
    """Walks one robot per target [W, 2] (displacements from the rest state) for ``horizon``
    time points, re-planning from the true state before each.

    Args:
      plan: a planner from :func:`make_planner` (default: one for ``replan``).
      replan: "continue" or "restart" (module docstring); default ``config.walk_replan``.
      planner: "learned" (the predictor), "true" (MJX forks), "measured" (the actual grid from
        rest, omega held), "corrected" (the predictor, corrected by its error on that grid) or
        "measured_then_learned" (the measured omega held, then the predictor); module
        docstring.
      measure_side: the lattice of omegas of the planners that measure the actual map
        ("measured", "measured_then_learned"): measure_side^2 worlds, the grid's value
        convention; default: the grid's side.
      sigma: the predictor's raw sigma at each re-plan of the planners that use it ("learned",
        "corrected", "measured_then_learned"), "reset" or "carry" (module docstring; carried
        through held time points too); default ``config.walk_sigma``. With ``plan`` given,
        "carry" carries it in ``replan``'s frame.
      hold: "measured_then_learned"'s time points of held omega, 0..horizon (0: the learned
        planner alone; horizon: the measured planner); default horizon - 1.
      measured: the actual map from rest [measure_side^2, 2] (:func:`measured_map` with the same
        ``measure_side``), for the planners that read it ("measured", "corrected",
        "measured_then_learned"); default: measured here.

    Returns:
      {"reached": [W, 2] final displacements, "error": [W] distances to the targets,
       "path": [W, horizon + 1, 2] displacement after each time point, "omegas": [W, horizon, 2]}.
    """
    if planner not in PLANNERS:
        raise ValueError(f"planner must be one of {', '.join(PLANNERS)}; got {planner!r}")
    measures = planner in ("measured", "measured_then_learned")
    if measure_side is not None and (not measures or measure_side < 2):
        raise ValueError(
            f"measure_side is for the measured and measured_then_learned planners, an integer "
            f">= 2; got {measure_side!r} with planner {planner!r}"
        )
    if hold is not None and (planner != "measured_then_learned" or not 0 <= hold <= config.horizon):
        raise ValueError(
            f"hold is for the measured_then_learned planner, 0..{config.horizon} time points; got "
            f"{hold!r} with planner {planner!r}"
        )
    reads_map = planner in MAP_PLANNERS
    side = model.side if measure_side is None else measure_side  # of the grid that is inverted
    if measured is not None and (not reads_map or tuple(measured.shape) != (side * side, 2)):
        raise ValueError(
            f"measured is the actual map of the measured and corrected planners, shape "
            f"({side * side}, 2) for measure_side {side}; got shape {tuple(measured.shape)} with "
            f"planner {planner!r}"
        )
    hold = config.horizon - 1 if hold is None else hold
    if planner != "learned":  # the other planners re-plan in the walk's frame (module docstring)
        replan = "continue"
    replan = replan or config.walk_replan
    sigma = sigma or config.walk_sigma
    plan_all, carry = batched_planner(config, model, replan, sigma, plan)
    n = targets.shape[0]
    data = sim.start_batch(n)
    start = sim.sensors(data)
    state = start
    raw_sigma = jnp.full_like(start, networks.INITIAL_RAW_SIGMA)
    invert = lambda grids: invert_grids(grids, targets, side, model.symmetric)
    if reads_map:
        if measured is None:
            measured = measured_map(config, model, params, sim, measure_side)
        actual = jnp.asarray(measured)
    path, omegas = [np.zeros((n, 2))], []
    for t in range(config.horizon):
        left = config.horizon - t
        if planner == "true":
            omega = _true_plan(model, params, sim, data, targets, left)
            action = sim.policy_actions(params["proposer"], state, omega)
        elif planner == "measured" or (planner == "measured_then_learned" and t < hold):
            if t == 0:
                omega = invert(jnp.broadcast_to(actual, (n, *actual.shape)))
            action = sim.policy_actions(params["proposer"], state, omega)
        else:
            omega, action, predicted = plan_all(params, state, start, targets, left, raw_sigma)
            if planner == "corrected":
                if t == 0:  # every world is at rest: its predicted grid is the one from rest
                    correction = actual - predicted[0]
                omega = invert(predicted + correction * (left / config.horizon))
                action = sim.policy_actions(params["proposer"], state, omega)
        if planner not in ("true", "measured"):  # the planners that read the predictor
            raw_sigma = carry(params, state, start, raw_sigma, action)
        data, state = sim.step(data, action)
        path.append(np.asarray(hexapod_training.displacement(state, start)))
        omegas.append(np.asarray(omega))
    path = np.stack(path, axis=1)
    reached = path[:, -1]
    return {
        "reached": reached,
        "error": np.linalg.norm(reached - np.asarray(targets), axis=-1),
        "path": path,
        "omegas": np.stack(omegas, axis=1),
    }


def walk_playouts(
    config: configs.HexapodConfig,
    model: hexapod_training.HexapodModel,
    params: dict,
    sim: hexapod_sim.HexapodSimulator,
    key: jax.Array,
    planner: tuple[Callable, Callable] | None = None,
    noise: float | None = None,
) -> dict:
    """B = ``sim.batch`` playouts of the walking controller itself, from the rest state: the
    data of ``config.walk_playouts_per_cycle`` (the controller's own walks, as DAgger collects a
    learner's own trajectories).

    A playout is legs of ``horizon`` time points (the last one shorter if ``playout_length`` is
    not a multiple). At a leg's start, from the state reached, a target is drawn: the grid the
    predictor imagines over the leg's time points, interpolated at a fresh omega ~ U(-1, 1)^2
    (a target the current model believes reachable). Then the learned planner (``walk_replan``
    in the leg's frame, the raw sigma by ``walk_sigma``, carried across legs) re-plans from the
    true state every time point, as :func:`walk_to_targets`' learned planner, and executes its
    action plus U(-n, n) per coefficient.

    Args:
      planner: ``batched_planner(config, model, config.walk_replan, config.walk_sigma)``, made
        once so that repeated calls reuse its programs; default: made here.
      noise: n; default ``config.proposer_noise``.

    Returns:
      {"starts": [B, S] (xy = 0), "actions": [B, L, 36] executed (noise included), "states":
       [B, L, S] after each time point, relative to the start (the layout of
       ``sim.proposer_playouts``), "targets": [B, legs, 2] each leg's target (a displacement from
       the leg's start), "error": [B, legs] the leg's distance from it}.
    """
    n = sim.batch
    length, horizon = config.playout_length, config.horizon
    noise = config.proposer_noise if noise is None else noise
    plan_all, carry = planner or batched_planner(
        config, model, config.walk_replan, config.walk_sigma
    )
    _, omega_key, noise_key = jax.random.split(key, 3)  # the recorded runs' three-way split
    shape = (n, length, HC.ACTION_SIZE)
    noises = noise * jax.random.uniform(noise_key, shape, minval=-1.0, maxval=1.0)
    data = sim.start_batch(n)
    state = sim.sensors(data)
    raw_sigma = jnp.full_like(state, networks.INITIAL_RAW_SIGMA)
    interpolate = jax.vmap(
        lambda g, o: grid.bilinear_outcome(g, o, model.side, symmetric=model.symmetric)
    )
    actions, states, leg_targets, errors = [], [], [], []
    for leg_start in range(0, length, horizon):
        leg = min(horizon, length - leg_start)
        origin = state
        _, _, imagined = plan_all(params, state, origin, jnp.zeros((n, 2)), leg, raw_sigma)
        omegas = jax.random.uniform(
            jax.random.fold_in(omega_key, leg_start), (n, 2), minval=-1.0, maxval=1.0
        )
        targets = interpolate(imagined, omegas)
        for t in range(leg):
            _, action, _ = plan_all(params, state, origin, targets, leg - t, raw_sigma)
            action = action + noises[:, leg_start + t]
            raw_sigma = carry(params, state, origin, raw_sigma, action)
            data, state = sim.step(data, action)
            actions.append(action)
            states.append(sim.relative(state))
        reached = hexapod_training.displacement(state, origin)
        leg_targets.append(targets)
        errors.append(jnp.linalg.norm(reached - targets, axis=-1))
    return {
        "starts": sim.starts(n),
        "actions": jnp.stack(actions, axis=1),
        "states": jnp.stack(states, axis=1),
        "targets": jnp.stack(leg_targets, axis=1),
        "error": jnp.stack(errors, axis=1),
    }
