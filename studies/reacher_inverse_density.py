"""How much of the reacher's policy reach error is the k x k lookup, and how much the map.

``policy_reach`` (robots/reacher/metrics.py) inverts targets on the actual 9 x 9 grid: the omega
it returns is exact only where the true map is bilinear between grid points. The proposer is a
continuous function of omega, so its actual outcomes can be tabulated on any grid. This study
measures the same held-out policy-reach error (the same targets: true tips of the proposer's
policies at random continuous omegas, in the free scene and the run's held-out obstacle scenes)
with the inverse map built on denser actual grids of the SAME trained proposer: if the error falls
as the lookup's spacing squared, the map is smooth and the error is the lookup's; if it stays, the
map is rough between grid points.

Per run directory (a run or an export) and per ``--sides`` value: ``policy_reach_error_median_free``
/ ``..._obstacles`` and their ratio to the measured dome radius, with the physics that runs here
(C MuJoCo on a CPU). ``--target-seed`` draws another set of target omegas than the run's own
(``fold_in(key(target_seed), 888_888)``). Writes ``OUT/metrics.json`` and prints a table.

Example:
  python studies/reacher_inverse_density.py results/reacher-inverse-density-cpu \\
      runs/reacher-0-export runs/reacher-1-export runs/reacher-2-export
"""

import argparse
import dataclasses
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import grid, platform
from mjx_affordance.algorithm import runs
from mjx_affordance.robots.reacher import constants as RC
from mjx_affordance.robots.reacher import env, learner, metrics, sim


def grid_tips(config, model, params, simulator, scenes, images, side: int) -> jax.Array:
    """The actual tips [S, side**dims, 3] of the proposer's actions on a side-point grid."""
    omegas = grid.make_control_grid(side, config.grid_dims, symmetric=config.symmetric_grid)
    encoder = jax.lax.stop_gradient(params["predictor"])
    feats = jax.jit(jax.vmap(lambda i: learner.features(model, encoder, i)))(images)
    return metrics.table_tips(model, params, simulator, scenes, feats, omegas)


def study(run_dir: pathlib.Path, sides, eval_scenes: int | None, target_seed):
    loaded = runs.load_checkpoint(run_dir)
    config = loaded.config
    k = config.grid_side
    sides = sides or [k, 2 * k - 1, 4 * k - 3]  # halving the spacing each time
    if eval_scenes is not None:
        config = dataclasses.replace(config, eval_scenes=eval_scenes)
    model, params = loaded.stages.model, loaded.state["params"]
    simulator = sim.make_simulator(config)
    # The evaluation's held-out scenes (metrics.evaluate_reacher's draw): 0 free, 1.. obstacles.
    key = jax.random.fold_in(jax.random.key(config.seed), metrics._EVAL_STREAM)
    scene_key, ref_key, _ = jax.random.split(key, 3)
    obstacle = sim.sample_scenes(scene_key, config.eval_scenes, min_obstacles=1)
    scenes = jax.tree.map(lambda e, o: jnp.concatenate([e[None], o]), env.empty_scene(), obstacle)
    images = simulator.images(scenes)
    reference = sim.random_actions(ref_key, config.eval_reference_actions)
    free = jax.tree.map(lambda x: jnp.repeat(x[:1], len(reference), axis=0), scenes)
    ref_tips = np.asarray(simulator.outcomes(free, reference)[:, learner.TIP])
    radius = float(np.median(np.linalg.norm(ref_tips - RC.FIRST_PIVOT, axis=-1)))
    seed = config.seed if target_seed is None else target_seed
    rows = []
    for side in sides:
        tips = grid_tips(config, model, params, simulator, scenes, images, side)
        probe = dataclasses.replace(config, grid_side=side, seed=seed)
        values = metrics.policy_reach(probe, model, params, simulator, scenes, images, tips)
        for name in ("free", "obstacles"):
            values[f"policy_reach_error_rel_median_{name}"] = (
                values[f"policy_reach_error_median_{name}"] / radius
            )
        rows.append({"run": str(run_dir), "side": side, "target_seed": seed, **values})
    return rows, radius


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=pathlib.Path)
    parser.add_argument("runs", type=pathlib.Path, nargs="+")
    parser.add_argument(
        "--sides", type=int, nargs="+", default=None,
        help="grid sides of the inverse map (default: the run's k, 2k - 1 and 4k - 3)",
    )  # fmt: skip
    parser.add_argument("--eval-scenes", type=int, default=None, help="default: the run's")
    parser.add_argument("--target-seed", type=int, default=None, help="default: the run's seed")
    args = parser.parse_args()
    platform.configure()
    results = []
    print(f"{'run':40s} {'side':>4s} {'free':>8s} {'rel':>7s} {'obst':>8s} {'rel':>7s}")
    for run_dir in args.runs:
        rows, radius = study(run_dir, args.sides, args.eval_scenes, args.target_seed)
        for r in rows:
            r["reach_radius_median"] = radius
            print(
                f"{str(run_dir)[-40:]:40s} {r['side']:4d}"
                f" {r['policy_reach_error_median_free']:8.4f}"
                f" {r['policy_reach_error_rel_median_free']:7.2%}"
                f" {r['policy_reach_error_median_obstacles']:8.4f}"
                f" {r['policy_reach_error_rel_median_obstacles']:7.2%}"
            )
        results += rows
    args.out.mkdir(parents=True, exist_ok=True)
    machine = platform.machine()
    (args.out / "metrics.json").write_text(
        json.dumps({"rows": results, "machine": machine}, indent=2)
    )


if __name__ == "__main__":
    main()
