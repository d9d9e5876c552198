"""Metrics on the TRUE simulator (MJX): the reacher on held-out scenes, the hexapod from rest.

Keys of :func:`evaluate_reacher` (lengths in world units; the arm's reach is 8):

- ``free_min_spacing`` / ``free_nn_spacing``: smallest / mean nearest-neighbour distance between the
  tips that the k x k grid's actions actually reach in the obstacle-free scene.
- ``free_coverage``: fraction of reference tips (random actions, same scene) within
  ``coverage_radius`` of some grid tip.
- ``free_fold_fraction``: fraction of folded cells of the grid's tips seen from above (grid.py).
- ``free_pred_error_mean``: mean distance between predicted and actual grid tips.
- ``reach_error_median_free`` and ``reach_error_rel_median_free`` (over the reach): median distance
  between random reachable targets (tips of random actions) and the tip reached by the proposer at
  the omega that the inverse map of the actual outcome grid gives.
- ``aware_*`` / ``blind_*``: the same spacing, coverage and fold metrics over obstacle scenes, with
  the true camera image (aware) or the obstacle-free image (blind), averaged over scenes;
  ``aware_beats_blind_min_spacing`` / ``..._coverage``: fraction of scenes where aware > blind.
- ``reach_error_median_obstacles``: reach error in obstacle scenes (aware).
- ``reach_projection_median_free``: median distance from those targets to the actual grid's
  surface (the bilinear point at the chosen omega): the part of the reach error that a perfect
  interpolation would still leave, because a 2-D grid cannot pass through a 3-D reachable set.
- ``span_reach_error_median_free`` / ``span_reach_error_rel_median_free`` /
  ``span_reach_error_median_obstacles``: the reach error on targets inside the interface's span
  (the actual grid's surface at random omegas): how well interpolating omega reaches what the grid
  claims.

Keys of :func:`evaluate_hexapod` (in-plane displacements from the rest state, physical units; the
robot's radius is 2, its body's 1):

- ``max_displacement``: the farthest final displacement of the grid's policies (``horizon`` time
  points); ``random_max_displacement``: the same over as many random gaits (U(-0.25, 0.25)).
- ``min_spacing`` / ``nn_spacing``: smallest / mean nearest-neighbour distance of the actual grid.
- ``fold_fraction``: fraction of folded cells of the actual grid (grid.py).
- ``pred_error_median``: median distance between predicted and actual grid displacements.
- ``coverage_cells`` / ``random_coverage_cells``: distinct ``coverage_cell``-sized squares of the
  plane holding a final displacement of the grid / of as many random gaits ("unique coordinates").
- ``walk_error_median`` / ``walk_error_max``: distance to ``walk_targets`` random reachable targets
  (the actual grid interpolated at random omegas) after walking to them with control.py (the
  learned planner, re-planning every time point).
- ``walk_error_median_measured_then_learned`` / ``walk_error_max_measured_then_learned``: the
  same walks with control.py's ``measured_then_learned`` planner: the actual map's omega
  (measured from rest on a lattice of cells half the grid's) held for all time points but the
  last, which the learned planner re-plans.
"""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import configs, data, grid, losses, training
from mjx_affordance.envs import hexapod, reacher
from mjx_affordance.envs import reacher_constants as RC

_EVAL_STREAM = 999_999  # fold_in index of the held-out scenes (training uses 0..cycles+1)


def _grid_stats(tips: jax.Array, reference: jax.Array, side: int, radius: float) -> dict:
    """Spacing, coverage and folds of ONE scene's grid tips [G, 3] against reference tips [R, 3]."""
    nearest = jnp.min(jnp.linalg.norm(reference[:, None] - tips[None], axis=-1), axis=1)
    return {
        "min_spacing": jnp.sqrt(losses.min_pairwise_distance(tips)),
        "nn_spacing": losses.mean_nearest_neighbour_distance(tips),
        "coverage": jnp.mean(nearest <= radius),
        "fold_fraction": grid.fold_fraction(tips[:, :2], side),
    }


def evaluate_reacher(
    config: configs.ReacherConfig,
    model: training.ReacherModel,
    params: dict,
    sim: data.ReacherSimulator,
) -> tuple[dict, dict]:
    """All reacher metrics (module docstring) and the arrays the figures need."""
    key = jax.random.fold_in(jax.random.key(config.seed), _EVAL_STREAM)
    scene_key, ref_key, target_key = jax.random.split(key, 3)
    n_scenes, n_ref, side = config.eval_scenes, config.eval_reference_actions, config.grid_side
    g = side * side
    obstacle = data.sample_scenes(scene_key, n_scenes, min_obstacles=1)
    scenes = jax.tree.map(  # scene 0: obstacle-free; 1..n: obstacle scenes
        lambda e, o: jnp.concatenate([e[None], o]), reacher.empty_scene(), obstacle
    )
    images = sim.images(scenes)
    blank = jnp.broadcast_to(images[0], images.shape)
    grid_actions = jax.jit(jax.vmap(lambda i: training.propose_grid(model, params, i)))
    predicted = jax.jit(jax.vmap(lambda i: training.predicted_grid(model, params, i)))
    aware_actions, blind_actions = grid_actions(images), grid_actions(blank)
    reference_actions = data.random_actions(ref_key, (n_scenes + 1) * n_ref).reshape(-1, n_ref, 8)
    actions = jnp.concatenate([aware_actions, blind_actions, reference_actions], axis=1)
    per_scene = actions.shape[1]
    repeated = jax.tree.map(lambda x: jnp.repeat(x, per_scene, axis=0), scenes)
    outcomes = sim.outcomes(repeated, actions.reshape(-1, 8)).reshape(n_scenes + 1, per_scene, -1)
    tips = outcomes[..., training.TIP]
    aware_tips, blind_tips, ref_tips = tips[:, :g], tips[:, g : 2 * g], tips[:, 2 * g :]
    stats = jax.vmap(_grid_stats, in_axes=(0, 0, None, None))
    aware = stats(aware_tips, ref_tips, side, config.coverage_radius)
    blind = stats(blind_tips, ref_tips, side, config.coverage_radius)
    predicted_tips = predicted(images)[..., training.TIP]

    # Reach: omega from the inverse map of the actual grid, executed. Two target sets per scene:
    # tips of random actions (the arm's reachable set, 3-D) and points of the actual grid's own
    # surface at random omegas (the interface's span, 2-D).
    n_targets = config.eval_reach_targets
    arm_key, span_key = jax.random.split(target_key)
    target_idx = jax.random.randint(arm_key, (n_scenes + 1, n_targets), 0, n_ref)
    arm_targets = jnp.take_along_axis(ref_tips, target_idx[..., None], axis=1)
    span_omegas = jax.random.uniform(span_key, (n_scenes + 1, n_targets, 2), minval=-1, maxval=1)
    interpolate = jax.vmap(  # over scenes, then targets
        jax.vmap(
            lambda o, w: grid.bilinear_outcome(o, w, side, symmetric=config.symmetric_grid),
            (None, 0),
        )
    )
    span_targets = jax.jit(interpolate)(aware_tips, span_omegas)
    targets = jnp.concatenate([arm_targets, span_targets], axis=1)
    omega = jax.jit(
        jax.vmap(
            jax.vmap(
                lambda t, o: grid.omega_for_target(o, t, side, symmetric=config.symmetric_grid),
                (0, None),
            )
        )
    )(targets, aware_tips)
    projection = np.asarray(
        jnp.linalg.norm(jax.jit(interpolate)(aware_tips, omega) - targets, axis=-1)
    )

    def reach_actions(image, omegas):
        feats = training.features(model, params["predictor"], image)
        return jax.vmap(model.nets.proposer.apply, (None, None, 0))(
            params["proposer"], feats, omegas
        )

    reach = jax.jit(jax.vmap(reach_actions))(images, omega)
    per_scene = targets.shape[1]
    repeated = jax.tree.map(lambda x: jnp.repeat(x, per_scene, axis=0), scenes)
    reached = sim.outcomes(repeated, reach.reshape(-1, 8)).reshape(n_scenes + 1, per_scene, -1)
    errors = np.asarray(jnp.linalg.norm(reached[..., training.TIP] - targets, axis=-1))
    reach_error, span_error = errors[:, :n_targets], errors[:, n_targets:]

    aware, blind = jax.device_get(aware), jax.device_get(blind)
    metrics = {f"free_{k}": float(v[0]) for k, v in aware.items()}
    pred_error = np.linalg.norm(np.asarray(predicted_tips - aware_tips), axis=-1)
    metrics["free_pred_error_mean"] = float(pred_error[0].mean())
    metrics["obstacles_pred_error_mean"] = float(pred_error[1:].mean())
    metrics["reach_error_median_free"] = float(np.median(reach_error[0]))
    metrics["reach_error_rel_median_free"] = metrics["reach_error_median_free"] / RC.ARM_REACH
    metrics["reach_error_median_obstacles"] = float(np.median(reach_error[1:]))
    metrics["reach_projection_median_free"] = float(np.median(projection[0, :n_targets]))
    metrics["span_reach_error_median_free"] = float(np.median(span_error[0]))
    metrics["span_reach_error_rel_median_free"] = (
        metrics["span_reach_error_median_free"] / RC.ARM_REACH
    )
    metrics["span_reach_error_median_obstacles"] = float(np.median(span_error[1:]))
    for name in aware:
        metrics[f"aware_{name}"] = float(aware[name][1:].mean())
        metrics[f"blind_{name}"] = float(blind[name][1:].mean())
    for name in ("min_spacing", "coverage"):
        wins = aware[name][1:] > blind[name][1:]
        metrics[f"aware_beats_blind_{name}"] = float(np.mean(wins))
    metrics["eval_scenes"] = n_scenes
    arrays = {
        "scenes": jax.device_get(scenes),
        "aware_tips": np.asarray(aware_tips),
        "blind_tips": np.asarray(blind_tips),
        "predicted_tips": np.asarray(predicted_tips),
        "reference_tips": np.asarray(ref_tips),
    }
    return metrics, arrays


def _spacing(points: np.ndarray) -> dict:
    return {
        "min_spacing": float(np.sqrt(losses.min_pairwise_distance(jnp.asarray(points)))),
        "nn_spacing": float(losses.mean_nearest_neighbour_distance(jnp.asarray(points))),
    }


def unique_cells(points: np.ndarray, cell: float) -> int:
    """How many distinct ``cell`` x ``cell`` squares of the plane hold one of ``points`` [N, 2]."""
    return len({tuple(c) for c in np.floor(np.asarray(points) / cell).astype(np.int64)})


def evaluate_hexapod(
    config: configs.HexapodConfig,
    model,
    params: dict,
    sim,
) -> tuple[dict, dict]:
    """All hexapod metrics (module docstring) and the arrays the figures need.

    ``model`` is a hexapod_training.HexapodModel, ``sim`` a hexapod_sim.HexapodSimulator.
    """
    from mjx_affordance import control, hexapod_training

    key = jax.random.fold_in(jax.random.key(config.seed), _EVAL_STREAM)
    random_key, target_key = jax.random.split(key)
    side, horizon = config.grid_side, config.horizon
    outcome = sim.grid_outcomes(params["proposer"], horizon)
    actual = np.asarray(outcome["displacement"])
    rest = jnp.asarray(sim.start_state)
    start = hexapod.relative_sensors(rest, rest)
    imagine = jax.jit(lambda p, s: hexapod_training.imagine_grid(model, p, s, horizon))
    _, means, _ = imagine(params, start)
    predicted = np.asarray(hexapod_training.displacement(means[:, -1], start))
    _, _, random_states = sim.random_playouts(random_key)
    random_reached = np.asarray(
        hexapod_training.displacement(random_states[: side * side, horizon - 1], start)
    )
    targets = control.random_grid_targets(
        target_key, jnp.asarray(actual), config.walk_targets, config
    )
    walk = control.walk_to_targets(config, model, params, sim, targets)
    fine = control.refined_side(side, 2)
    then_learned = control.walk_to_targets(
        config, model, params, sim, targets, planner="measured_then_learned", measure_side=fine
    )
    metrics = {
        "max_displacement": float(np.max(np.linalg.norm(actual, axis=-1))),
        "random_max_displacement": float(np.max(np.linalg.norm(random_reached, axis=-1))),
        **_spacing(actual),
        "fold_fraction": float(grid.fold_fraction(jnp.asarray(actual), side)),
        "pred_error_median": float(np.median(np.linalg.norm(predicted - actual, axis=-1))),
        "coverage_cells": unique_cells(actual, config.coverage_cell),
        "random_coverage_cells": unique_cells(random_reached, config.coverage_cell),
        "walk_error_median": float(np.median(walk["error"])),
        "walk_error_max": float(np.max(walk["error"])),
        "walk_error_median_measured_then_learned": float(np.median(then_learned["error"])),
        "walk_error_max_measured_then_learned": float(np.max(then_learned["error"])),
        "walk_targets": int(config.walk_targets),
    }
    arrays = {
        "actual": actual,
        "predicted": predicted,
        "trajectory": np.asarray(outcome["trajectory"]),
        "qpos": np.asarray(outcome["qpos"]),
        "targets": np.asarray(targets),
        "walk_path": walk["path"],
        "random_reached": random_reached,
    }
    return metrics, arrays
