"""Walking to targets with the hexapod's planners (``control.py``): evaluation walks and the
controller's own walks as data.

At each time point a walk reads the TRUE state of every world (one per target), re-plans omega
with its planner and executes one time point of the proposer's action in the simulator.
"""

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import grid
from mjx_affordance.robots.hexapod import control, learner, networks, sim
from mjx_affordance.robots.hexapod.config import HexapodConfig


def walk_to_targets(
    config: HexapodConfig,
    model: learner.HexapodModel,
    params: dict,
    sim: sim.Simulator,
    targets: jax.Array,
    plan: Callable | None = None,
    replan: control.Replan | None = None,
    planner: control.Planner = "learned",
    measure_side: int | None = None,
    sigma: control.Sigma | None = None,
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
      measured: the actual map from rest [measure_side^2, 2] (:func:`control.measured_map` with
        the same ``measure_side``), for the planners that read it ("measured", "corrected",
        "measured_then_learned"); default: measured here.

    Returns:
      {"reached": [W, 2] final displacements, "error": [W] distances to the targets,
       "path": [W, horizon + 1, 2] displacement after each time point, "omegas": [W, horizon, 2]}.
    """
    if planner not in control.PLANNERS:
        raise ValueError(f"planner must be one of {', '.join(control.PLANNERS)}; got {planner!r}")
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
    reads_map = planner in control.MAP_PLANNERS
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
    plan_all, carry = control.batched_planner(config, model, replan, sigma, plan)
    n = targets.shape[0]
    data = sim.start_batch(n)
    start = sim.sensors(data)
    state = start
    raw_sigma = jnp.full_like(start, networks.INITIAL_RAW_SIGMA)
    invert = lambda grids: control.invert_grids(grids, targets, side, model.symmetric)
    if reads_map:
        if measured is None:
            measured = control.measured_map(config, model, params, sim, measure_side)
        actual = jnp.asarray(measured)
    path, omegas = [np.zeros((n, 2))], []
    for t in range(config.horizon):
        left = config.horizon - t
        if planner == "true":
            omega = control.true_plan(model, params, sim, data, targets, left)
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
        path.append(np.asarray(learner.displacement(state, start)))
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
    config: HexapodConfig,
    model: learner.HexapodModel,
    params: dict,
    sim: sim.Simulator,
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
      planner: ``control.batched_planner(config, model, config.walk_replan,
        config.walk_sigma)``, made once so that repeated calls reuse its programs; default: made
        here.
      noise: n; default ``config.proposer_noise``.

    Returns:
      {"starts": [B, S] (xy = 0), "actions": [B, L, A] executed (noise included; A =
       ``config.action_size``, 36 for the hexapod), "states": [B, L, S] after each time point,
       relative to the start (the layout of ``sim.proposer_playouts``), "targets": [B, legs, 2]
       each leg's target (a displacement from the leg's start), "error": [B, legs] the leg's
       distance from it}.
    """
    n = sim.batch
    length, horizon = config.playout_length, config.horizon
    noise = config.proposer_noise if noise is None else noise
    plan_all, carry = planner or control.batched_planner(
        config, model, config.walk_replan, config.walk_sigma
    )
    _, omega_key, noise_key = jax.random.split(key, 3)  # the recorded runs' three-way split
    shape = (n, length, config.action_size)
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
        reached = learner.displacement(state, origin)
        leg_targets.append(targets)
        errors.append(jnp.linalg.norm(reached - targets, axis=-1))
    return {
        "starts": sim.starts(n),
        "actions": jnp.stack(actions, axis=1),
        "states": jnp.stack(states, axis=1),
        "targets": jnp.stack(leg_targets, axis=1),
        "error": jnp.stack(errors, axis=1),
    }
