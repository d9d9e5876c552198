"""Two variants of the hexapod's learned walk planner, against the planners of walk_planners.py.

On walk_planners.py's draws of 20 and 100 reachable targets (key 123), median and mean walk
errors of:

- ``lattice_S``: the learned planner (``continue`` and ``restart``) inverting its predicted grid
  on an S x S lattice of omegas instead of the training grid (S = 13, 25 for a 7 x 7 grid): how
  much of its error is the interpolation between grid points;
- ``hold_K``: the ``measured_then_learned`` planner (control.py) on a 13 x 13 lattice: omega
  read once from the actual map (``measured_x2``, measured once for every K) and held for the
  first K time points, then the learned planner (``continue``) for the rest (K = 0: the learned
  planner alone; K = horizon: ``measured_x2``): whether re-planning through the predictor
  corrects the drift of a held omega or adds to it.

The learned planner starts each re-plan from the predictor's raw sigma as the run's
``walk_sigma`` says, or ``--sigma`` (control.py; carried through held time points too).
Writes {variant_targets: {median, mean, targets}} as JSON. The physics is MJX on every device,
as in walk_planners.py; on a 2-core CPU every variant takes 3-25 s.

Example:
  python studies/walk_variants.py runs/hexapod walk_variants.json
"""

import argparse
import dataclasses
import json

from mjx_affordance import platform

platform.configure()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from mjx_affordance import grid  # noqa: E402
from mjx_affordance.algorithm import runs  # noqa: E402
from mjx_affordance.robots.hexapod import control as hexapod_control  # noqa: E402
from mjx_affordance.robots.hexapod import sim as hexapod_sim  # noqa: E402
from mjx_affordance.robots.hexapod import walk as hexapod_walk  # noqa: E402


def main(run_dir: str, out: str, sizes=(20, 100), lattices=(13, 25), sigma=None) -> dict:
    config, stages, state = runs.load_run(run_dir)
    model, params = stages.model, state["params"]
    sigma = sigma or config.walk_sigma
    sim = hexapod_sim.Simulator(
        dataclasses.replace(config, sim_backend="mjx"), model.nets.proposer.apply, model.grid
    )
    outcome = sim.grid_outcomes(params["proposer"], config.horizon)
    fine = hexapod_control.refined_side(config.grid_side, 2)  # measured_x2's lattice
    measured = hexapod_control.measured_map(
        config, model, params, sim, fine
    )  # shared by every hold
    key, results = jax.random.key(123), {}

    def record(name, n, error):
        results[f"{name}_{n}"] = {
            "median": float(np.median(error)),
            "mean": float(np.mean(error)),
            "targets": n,
        }
        print(f"{name:>16} {n:>4} targets: median {np.median(error):.3f}", flush=True)
        with open(out, "w") as f:  # after every variant: a stopped run keeps its rows
            json.dump(results, f, indent=2)

    for n in sizes:
        targets = hexapod_control.random_grid_targets(
            jax.random.fold_in(key, n), outcome["displacement"], n, config
        )
        for side in lattices:
            finer = model._replace(
                grid=grid.make_control_grid(side, symmetric=model.symmetric), side=side
            )
            for replan in ("continue", "restart"):
                walk = hexapod_walk.walk_to_targets(
                    config, finer, params, sim, targets, replan=replan, sigma=sigma
                )
                record(f"lattice_{side}_{replan}", n, walk["error"])
        for hold in range(config.horizon + 1):
            walk = hexapod_walk.walk_to_targets(
                config, model, params, sim, targets, planner="measured_then_learned",
                measure_side=fine, sigma=sigma, hold=hold, measured=measured,
            )  # fmt: skip
            record(f"hold_{hold}", n, walk["error"])
    return results


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("out")
    parser.add_argument("--targets", nargs="+", type=int, default=[20, 100])
    parser.add_argument("--lattices", nargs="*", type=int, default=[13, 25])
    parser.add_argument("--sigma", choices=hexapod_control.SIGMAS, default=None)
    args = parser.parse_args()
    main(args.run_dir, args.out, tuple(args.targets), tuple(args.lattices), args.sigma)
