"""The reacher's metrics on the TRUE simulator, in held-out scenes, and its figures.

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

Held-out keys of :func:`policy_reach` (omegas from a key of their own): targets are the TRUE tips
of the proposer's policies at random continuous omegas, reachable by construction, inverted on the
actual grid and played out:

- ``policy_reach_error_median_free`` / ``..._obstacles``: median distance to those targets in the
  free scene (``eval_policy_targets`` omegas) and over the obstacle scenes (as many, spread).
- ``reach_radius_median``: median distance of the free scene's reference tips (random actions)
  from the first pivot: the measured radius of the reachable dome.
- ``policy_reach_error_rel_median_free`` / ``..._obstacles``: the same over that radius.
- ``..._free_lookup`` / ``..._obstacles_lookup`` of both: the same targets inverted on the table
  that ``mjx_affordance.Run`` inverts on (``affordances.py``): the actual outcomes at a grid of
  ``lookup_side`` points a side (4k - 3), finer than the trained k x k grid.
"""

import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import grid, losses
from mjx_affordance.algorithm import evaluate as evaluation
from mjx_affordance.robots.reacher import affordances, env, figures, learner, sim
from mjx_affordance.robots.reacher import constants as RC
from mjx_affordance.robots.reacher.config import ReacherConfig

_EVAL_STREAM = 999_999  # fold_in index of the held-out scenes (training uses 0..cycles+1)
_POLICY_STREAM = 888_888  # fold_in index of policy_reach's omegas


def _grid_stats(
    tips: jax.Array, reference: jax.Array, side: int, radius: float, dims: int = 2
) -> dict:
    """Spacing, coverage and folds of ONE scene's grid tips [G, 3] against reference tips [R, 3]."""
    nearest = jnp.min(jnp.linalg.norm(reference[:, None] - tips[None], axis=-1), axis=1)
    return {
        "min_spacing": jnp.sqrt(losses.min_pairwise_distance(tips)),
        "nn_spacing": losses.mean_nearest_neighbour_distance(tips),
        "coverage": jnp.mean(nearest <= radius),
        "fold_fraction": _folds(tips, side, dims),
    }


def _folds(tips: jax.Array, side: int, dims: int) -> jax.Array:
    """The fold fraction of a grid of tips [G, 3]: a 2-D grid seen from above (the top view's
    (x, y)), a 1-D or 3-D grid in space (grid.fold_fraction)."""
    return grid.fold_fraction(tips[:, :2] if dims == 2 else tips, side, dims)


def evaluate_reacher(
    config: ReacherConfig,
    model: learner.ReacherModel,
    params: dict,
    simulator: sim.Simulator,
) -> tuple[dict, dict]:
    """All reacher metrics (module docstring) and the arrays the figures need."""
    key = jax.random.fold_in(jax.random.key(config.seed), _EVAL_STREAM)
    scene_key, ref_key, target_key = jax.random.split(key, 3)
    n_scenes, n_ref, side = config.eval_scenes, config.eval_reference_actions, config.grid_side
    dims = config.grid_dims
    g = side**dims
    obstacle = sim.sample_scenes(scene_key, n_scenes, min_obstacles=1)
    scenes = jax.tree.map(  # scene 0: obstacle-free; 1..n: obstacle scenes
        lambda e, o: jnp.concatenate([e[None], o]), env.empty_scene(), obstacle
    )
    images = simulator.images(scenes)
    blank = jnp.broadcast_to(images[0], images.shape)
    grid_actions = jax.jit(jax.vmap(lambda i: learner.propose_grid(model, params, i)))
    predicted = jax.jit(jax.vmap(lambda i: learner.predicted_grid(model, params, i)))
    aware_actions, blind_actions = grid_actions(images), grid_actions(blank)
    reference_actions = sim.random_actions(ref_key, (n_scenes + 1) * n_ref).reshape(-1, n_ref, 8)
    actions = jnp.concatenate([aware_actions, blind_actions, reference_actions], axis=1)
    per_scene = actions.shape[1]
    repeated = jax.tree.map(lambda x: jnp.repeat(x, per_scene, axis=0), scenes)
    outcomes = simulator.outcomes(repeated, actions.reshape(-1, 8))
    outcomes = outcomes.reshape(n_scenes + 1, per_scene, -1)
    tips = outcomes[..., learner.TIP]
    aware_tips, blind_tips, ref_tips = tips[:, :g], tips[:, g : 2 * g], tips[:, 2 * g :]
    stats = jax.vmap(_grid_stats, in_axes=(0, 0, None, None, None))
    aware = stats(aware_tips, ref_tips, side, config.coverage_radius, dims)
    blind = stats(blind_tips, ref_tips, side, config.coverage_radius, dims)
    predicted_tips = predicted(images)[..., learner.TIP]

    # Reach: omega from the inverse map of the actual grid, executed. Two target sets per scene:
    # tips of random actions (the arm's reachable set, 3-D) and points of the actual grid's own
    # surface at random omegas (the interface's span, 2-D).
    n_targets = config.eval_reach_targets
    arm_key, span_key = jax.random.split(target_key)
    target_idx = jax.random.randint(arm_key, (n_scenes + 1, n_targets), 0, n_ref)
    arm_targets = jnp.take_along_axis(ref_tips, target_idx[..., None], axis=1)
    span_omegas = jax.random.uniform(span_key, (n_scenes + 1, n_targets, dims), minval=-1, maxval=1)
    interpolate = jax.vmap(  # over scenes, then targets
        jax.vmap(
            lambda o, w: grid.multilinear_outcome(o, w, side, symmetric=config.symmetric_grid),
            (None, 0),
        )
    )
    span_targets = jax.jit(interpolate)(aware_tips, span_omegas)
    targets = jnp.concatenate([arm_targets, span_targets], axis=1)
    omega = jax.jit(
        jax.vmap(
            jax.vmap(
                lambda t, o: grid.omega_for_target(
                    o, t, side, symmetric=config.symmetric_grid, dims=dims
                ),
                (0, None),
            )
        )
    )(targets, aware_tips)
    projection = np.asarray(
        jnp.linalg.norm(jax.jit(interpolate)(aware_tips, omega) - targets, axis=-1)
    )

    def reach_actions(image, omegas):
        feats = learner.features(model, params["predictor"], image)
        return jax.vmap(model.nets.proposer.apply, (None, None, 0))(
            params["proposer"], feats, omegas
        )

    reach = jax.jit(jax.vmap(reach_actions))(images, omega)
    per_scene = targets.shape[1]
    repeated = jax.tree.map(lambda x: jnp.repeat(x, per_scene, axis=0), scenes)
    reached = simulator.outcomes(repeated, reach.reshape(-1, 8))
    reached = reached.reshape(n_scenes + 1, per_scene, -1)
    errors = np.asarray(jnp.linalg.norm(reached[..., learner.TIP] - targets, axis=-1))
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
    radius = float(np.median(np.linalg.norm(np.asarray(ref_tips[0]) - RC.FIRST_PIVOT, axis=-1)))
    metrics.update(policy_reach(config, model, params, simulator, scenes, images, aware_tips))
    metrics["reach_radius_median"] = radius
    for name in ("free", "obstacles", "free_lookup", "obstacles_lookup"):
        metrics[f"policy_reach_error_rel_median_{name}"] = (
            metrics[f"policy_reach_error_median_{name}"] / radius
        )
    arrays = {
        "scenes": jax.device_get(scenes),
        "aware_tips": np.asarray(aware_tips),
        "blind_tips": np.asarray(blind_tips),
        "predicted_tips": np.asarray(predicted_tips),
        "reference_tips": np.asarray(ref_tips),
    }
    return metrics, arrays


def table_tips(model, params, simulator, scenes, feats, omegas) -> jax.Array:
    """The actual tips [S, L, 3] of the proposer's actions at control points ``omegas`` [L, n] in
    every scene of ``scenes`` [S], from the scenes' encoder features ``feats`` [S, F]."""
    n, per_scene = feats.shape[0], omegas.shape[0]
    act = jax.jit(jax.vmap(model.nets.proposer.apply, (None, 0, 0)))
    actions = act(
        params["proposer"], jnp.repeat(feats, per_scene, axis=0), jnp.tile(omegas, (n, 1))
    )
    repeated = jax.tree.map(lambda x: jnp.repeat(x, per_scene, axis=0), scenes)
    return simulator.outcomes(repeated, actions)[:, learner.TIP].reshape(n, per_scene, -1)


def policy_reach(config, model, params, simulator, scenes, images, aware_tips) -> dict:
    """``policy_reach_error_median_*`` and their ``_lookup`` twins (module docstring) over scenes
    [S] (scene 0 free) with their images [S, 24, 24] and actual grid tips [S, G, 3]."""
    n_free, n_obstacle_scenes = config.eval_policy_targets, config.eval_scenes
    per_scene = max(1, n_free // n_obstacle_scenes)
    scene = np.concatenate(
        [np.zeros(n_free, np.int32), np.repeat(np.arange(1, n_obstacle_scenes + 1), per_scene)]
    )
    key = jax.random.fold_in(jax.random.key(config.seed), _POLICY_STREAM)
    omegas = jax.random.uniform(key, (len(scene), config.grid_dims), minval=-1, maxval=1)
    encoder = jax.lax.stop_gradient(params["predictor"])
    feats = jax.jit(jax.vmap(lambda i: learner.features(model, encoder, i)))(images)
    act = jax.jit(jax.vmap(model.nets.proposer.apply, (None, 0, 0)))
    played, played_feats = jax.tree.map(lambda x: x[scene], scenes), feats[scene]
    targets = simulator.outcomes(played, act(params["proposer"], played_feats, omegas))
    targets = targets[:, learner.TIP]
    lookup_side = affordances.default_lookup_side(model)
    lookup = grid.make_control_grid(lookup_side, config.grid_dims, symmetric=config.symmetric_grid)
    lookup_tips = table_tips(model, params, simulator, scenes, feats, lookup)
    metrics = {"policy_reach_targets": int(len(scene)), "lookup_side": lookup_side}
    inverse_tables = {"": (config.grid_side, aware_tips), "_lookup": (lookup_side, lookup_tips)}
    for suffix, (side, tips) in inverse_tables.items():
        invert = jax.vmap(
            lambda t, o, side=side: grid.omega_for_target(
                o, t, side, symmetric=config.symmetric_grid, dims=config.grid_dims
            )
        )
        omega = jax.jit(invert)(targets, jnp.asarray(tips)[scene])
        reached = simulator.outcomes(played, act(params["proposer"], played_feats, omega))
        errors = np.asarray(jnp.linalg.norm(reached[:, learner.TIP] - targets, axis=-1))
        metrics[f"policy_reach_error_median_free{suffix}"] = float(np.median(errors[:n_free]))
        metrics[f"policy_reach_error_median_obstacles{suffix}"] = float(np.median(errors[n_free:]))
    return metrics


def evaluate(out: pathlib.Path, config: ReacherConfig, stages, state: dict, history: list) -> dict:
    """The run's metrics (module docstring) and its figures in ``out`` (``types.Robot.evaluate``):
    ``outcome_grid_free.png`` (actual and predicted tips, top view), ``aware_vs_blind.png`` (the
    paper's Fig. 3), ``training_curves.png``."""
    simulator = sim.make_simulator(config)
    start = time.perf_counter()
    values, arrays = evaluate_reacher(config, stages.model, state["params"], simulator)
    eval_s = time.perf_counter() - start
    values["predictor_test_mse"] = history[-1]["predictor_test_mse"]
    values["final_proposer_spread"] = history[-1]["proposer_spread"][-1]
    timings = ("collect_s", "predictor_s", "proposer_s")
    evaluation.add_wall_clock(values, history, timings, eval_s, simulator)
    values["evaluation_sim"] = simulator.backend  # which physics measured the outcomes
    values["physics_steps"] = physics_steps(config, history)
    side = config.grid_side
    figures.plot_outcome_grid(
        arrays["aware_tips"][0], side, out / "outcome_grid_free.png",
        predicted=arrays["predicted_tips"][0], title="obstacle-free scene: tips, top view",
        dims=config.grid_dims,
    )  # fmt: skip
    scenes = arrays["scenes"]
    figures.plot_aware_vs_blind(
        arrays["aware_tips"][1:], arrays["blind_tips"][1:],
        (np.asarray(scenes.mocap_pos[1:]), np.asarray(scenes.active[1:])), side,
        out / "aware_vs_blind.png", config.grid_dims,
    )  # fmt: skip
    figures.plot_training_curves(config, history, out / "training_curves.png")
    return values


def physics_steps(config: ReacherConfig, history: list[dict]) -> int:
    """The physics steps the run's training used: one reach (``N_SUBSTEPS``) per collected
    sample, and the MJX dynamics' differentiable rollouts."""
    collected = history[-1]["dataset_size"] * RC.N_SUBSTEPS
    return int(collected + sum(h.get("proposer_physics_steps", 0) for h in history))
