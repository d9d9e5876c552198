"""Where a hexapod walk's error comes from: the learned planner's grids against the true ones.

Walks a trained run to random reachable targets (the true outcome grid at random omegas, key 123,
the draw of benchmarks/walk_planners.py) with the learned planner (``continue``). Before each time
point it also simulates every grid policy's continuation from a copy of each world (G worlds per
target; control.py's ``true`` planner) for the time points left and for one, and prints, as
medians over the targets:

- ``dist``: distance to the target before the time point;
- ``err_left`` / ``err_1``: predicted-vs-true distance of the grid's outcomes after the time points
  left / after one;
- ``err_exec``: the predicted-vs-true next position at the chosen omega;
- ``step_true`` / ``step_pred``: how far the grid's one-time-point continuations move the body;
- ``outside_true`` / ``outside_pred``: the fraction of targets farther than 0.2 from the true /
  predicted grid of the time points left (no constant omega reaches them);
- ``edge``: the fraction of omegas on the grid's edge (|omega| >= 0.99).

Then the physics' own sensitivity: the grid's policies from rest with every omega moved by
``delta`` (1e-4 to 3e-2, random directions, seed 0), against the unmoved ones: the median
distance between their displacements after each time point. It bounds what any plan from rest can
know of the outcome it asks for.

Writes the rows and the sensitivities as JSON. On a CPU with the C MuJoCo backend, 20 targets
take about a minute.

Example:
  python benchmarks/walk_diagnosis.py runs/hexapod walk_diagnosis.json --targets 20
"""

import argparse
import json

from mjx_affordance import platform

platform.configure()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from mjx_affordance import control, grid, hexapod_sim, hexapod_training, pipeline  # noqa: E402
from mjx_affordance.envs import hexapod  # noqa: E402

COLUMNS = ("dist", "err_left", "err_1", "err_exec", "step_true", "step_pred", "outside_true",
           "outside_pred", "edge")  # fmt: skip


def main(run_dir: str, out: str, n: int = 20) -> list[dict]:
    config, experiment, state = pipeline.load_run(run_dir)
    model, params = experiment.model, state["params"]
    sim = hexapod_sim.make_simulator(config, model.nets.proposer.apply, model.grid)
    outcome = sim.grid_outcomes(params["proposer"], config.horizon)["displacement"]
    key = jax.random.fold_in(jax.random.key(123), n)
    targets = control.random_grid_targets(key, outcome, n, config)
    plan = jax.jit(jax.vmap(control.make_planner(config, model), in_axes=(None, 0, 0, 0, None)))
    side, symmetric = model.side, model.symmetric
    interpolate = jax.jit(
        jax.vmap(lambda o, w: grid.bilinear_outcome(o, w, side, symmetric=symmetric))
    )

    @jax.jit
    def one_step_grids(states, origins):  # the imagined grids after one time point [n, G, 2]
        def one(state, origin):
            relative = hexapod.relative_sensors(state, origin)
            _, means, _ = hexapod_training.imagine_grid(model, params, relative, 1)
            zero = hexapod.relative_sensors(origin, origin)
            return hexapod_training.displacement(means[:, 0], zero)

        return jax.vmap(one)(states, origins)

    def gap(grids):  # distance from each target to its grid's surface [n]
        omegas = control._invert_grids(grids, targets, side, symmetric)
        return np.linalg.norm(np.asarray(interpolate(grids, omegas) - targets), axis=-1)

    data = sim.start_batch(n)
    start = sim.sensors(data)
    states, rows = start, []
    median = lambda x: float(np.median(x))
    distance = lambda a, b: np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)
    print(("time point", *COLUMNS))
    for t in range(config.horizon):
        left = config.horizon - t
        omega, action, predicted = plan(params, states, start, targets, left)
        predicted_1 = one_step_grids(states, start)
        true_left = control.true_grids(model, params, sim, data, left)
        true_1 = true_left if left == 1 else control.true_grids(model, params, sim, data, 1)
        position = np.asarray(hexapod_training.displacement(states, start))
        data, states = sim.step(data, action)
        reached = hexapod_training.displacement(states, start)
        row = {
            "time_point": t + 1,
            "dist": median(distance(position, targets)),
            "err_left": median(distance(predicted, true_left)),
            "err_1": median(distance(predicted_1, true_1)),
            "err_exec": median(distance(interpolate(predicted_1, omega), reached)),
            "step_true": median(distance(true_1, position[:, None])),
            "step_pred": median(distance(predicted_1, position[:, None])),
            "outside_true": float(np.mean(gap(true_left) > 0.2)),
            "outside_pred": float(np.mean(gap(predicted) > 0.2)),
            "edge": float(np.mean(np.max(np.abs(np.asarray(omega)), axis=-1) >= 0.99)),
        }
        rows.append(row)
        print((t + 1, *(round(row[c], 3) for c in COLUMNS)), flush=True)
    final = distance(np.asarray(hexapod_training.displacement(states, start)), targets)
    print("final median distance", round(median(final), 3))
    sensitivity = omega_sensitivity(config, sim, model.grid, params["proposer"])
    print("omega moved by, median displacement change after time points 1 to", config.horizon)
    for delta, changes in sensitivity.items():
        print(delta, [round(c, 3) for c in changes])
    result = {"targets": n, "rows": rows, "final_median": median(final), "sensitivity": sensitivity}
    with open(out, "w") as f:
        json.dump(result, f, indent=2)
    return rows


def omega_sensitivity(config, sim, omegas, proposer_params, deltas=(1e-4, 1e-3, 1e-2, 3e-2)):
    """{delta: [median displacement change after time point t, t = 1..horizon]} of the grid's
    policies from rest when every omega moves by ``delta`` in a random direction."""
    rng = np.random.default_rng(0)

    def displacements(w):  # [T, G, 2] after each time point, closed loop from rest
        data = sim.start_batch(w.shape[0])
        states, path = sim.sensors(data), []
        for _ in range(config.horizon):
            data, states = sim.step(data, sim.policy_actions(proposer_params, states, w))
            path.append(np.asarray(sim.body_xy(data) - sim.start_xy))
        return np.stack(path)

    base = displacements(omegas)
    result = {}
    for delta in deltas:
        direction = rng.normal(size=omegas.shape)
        moved = omegas + delta * direction / np.linalg.norm(direction, axis=1, keepdims=True)
        change = np.linalg.norm(displacements(moved) - base, axis=-1)
        result[str(delta)] = [float(c) for c in np.median(change, axis=1)]
    return result


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("out")
    parser.add_argument("--targets", type=int, default=20)
    args = parser.parse_args()
    main(args.run_dir, args.out, args.targets)
