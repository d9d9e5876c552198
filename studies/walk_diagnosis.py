"""Where a hexapod walk's error comes from: the learned planner's grids against the true ones.

Walks a trained run to random reachable targets (the true outcome grid at random omegas, key 123,
the draw of studies/walk_planners.py) with the learned planner (``continue``; the predictor's
raw sigma as the run's ``walk_sigma`` says, or ``--sigma``, control.py). Before each time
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

Then what the state does not show (``velocity_sensitivity``): 200 walks of the proposer's
policies at a fresh random omega every time point; after each time point but the last, the next
time point is run again with the body's velocity (the free joint's qvel) zeroed, the joints'
qvel zeroed, or every qvel scaled, and the median change of the next displacement is printed
next to the body's speed. And the predictor's one-step error on the run's own dataset
(``one_step_errors``): from every recorded state, teacher forced, the median xy error of the
next time point per time point of the playouts, random and proposer playouts apart.

Writes the rows, the sensitivities and the one-step errors as JSON. On a CPU with the C MuJoCo
backend, 20 targets take about two minutes.

Example:
  python studies/walk_diagnosis.py runs/hexapod walk_diagnosis.json --targets 20
"""

import argparse
import json

from mjx_affordance import platform

platform.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from mjx_affordance.envs import hexapod  # noqa: E402

from mjx_affordance import grid  # noqa: E402
from mjx_affordance.algorithm import runs  # noqa: E402
from mjx_affordance.robots.hexapod import control as hexapod_control  # noqa: E402
from mjx_affordance.robots.hexapod import dynamics as hexapod_dynamics  # noqa: E402
from mjx_affordance.robots.hexapod import learner as hexapod_learner  # noqa: E402
from mjx_affordance.robots.hexapod import networks as hexapod_networks  # noqa: E402
from mjx_affordance.robots.hexapod import sim as hexapod_sim  # noqa: E402

COLUMNS = ("dist", "err_left", "err_1", "err_exec", "step_true", "step_pred", "outside_true",
           "outside_pred", "edge")  # fmt: skip


def main(run_dir: str, out: str, n: int = 20, sigma=None) -> list[dict]:
    config, stages, state = runs.load_run(run_dir)
    model, params = stages.model, state["params"]
    sigma = sigma or config.walk_sigma
    sim = hexapod_sim.make_simulator(config, model.nets.proposer.apply, model.grid)
    outcome = sim.grid_outcomes(params["proposer"], config.horizon)["displacement"]
    key = jax.random.fold_in(jax.random.key(123), n)
    targets = hexapod_control.random_grid_targets(key, outcome, n, config)
    plan, carry = hexapod_control.batched_planner(config, model, sigma=sigma)
    side, symmetric = model.side, model.symmetric
    interpolate = jax.jit(
        jax.vmap(lambda o, w: grid.bilinear_outcome(o, w, side, symmetric=symmetric))
    )

    @jax.jit
    def one_step_grids(states, origins, raw_sigmas):
        """The imagined grids after one time point [n, G, 2]."""

        def one(state, origin, raw_sigma):
            relative = hexapod.relative_sensors(state, origin)
            _, means, _ = hexapod_dynamics.imagine_grid(model, params, relative, 1, raw_sigma)
            zero = hexapod.relative_sensors(origin, origin)
            return hexapod_learner.displacement(means[:, 0], zero)

        return jax.vmap(one)(states, origins, raw_sigmas)

    def gap(grids):  # distance from each target to its grid's surface [n]
        omegas = hexapod_control.invert_grids(grids, targets, side, symmetric)
        return np.linalg.norm(np.asarray(interpolate(grids, omegas) - targets), axis=-1)

    data = sim.start_batch(n)
    start = sim.sensors(data)
    states, rows = start, []
    raw_sigmas = jnp.full_like(start, hexapod_networks.INITIAL_RAW_SIGMA)
    median = lambda x: float(np.median(x))
    distance = lambda a, b: np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)
    print(("time point", *COLUMNS))
    for t in range(config.horizon):
        left = config.horizon - t
        omega, action, predicted = plan(params, states, start, targets, left, raw_sigmas)
        predicted_1 = one_step_grids(states, start, raw_sigmas)
        raw_sigmas = carry(params, states, start, raw_sigmas, action)
        true_left = hexapod_control.true_grids(model, params, sim, data, left)
        true_1 = true_left if left == 1 else hexapod_control.true_grids(model, params, sim, data, 1)
        position = np.asarray(hexapod_learner.displacement(states, start))
        data, states = sim.step(data, action)
        reached = hexapod_learner.displacement(states, start)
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
    final = distance(np.asarray(hexapod_learner.displacement(states, start)), targets)
    print("final median distance", round(median(final), 3))
    sensitivity = omega_sensitivity(config, sim, model.grid, params["proposer"])
    print("omega moved by, median displacement change after time points 1 to", config.horizon)
    for delta, changes in sensitivity.items():
        print(delta, [round(c, 3) for c in changes])
    velocity = velocity_sensitivity(config, sim, params["proposer"])
    print("mid-walk next-displacement change (median) when the velocity is changed")
    for row in velocity:
        print({k: round(v, 3) for k, v in row.items()})
    one_step = one_step_errors(config, model, params, state["dataset"])
    print("one-step xy error on the dataset (median), per time point of the playouts")
    for kind, errors in one_step.items():
        print(kind, [round(e, 3) for e in errors])
    result = {
        "targets": n, "sigma": sigma, "rows": rows, "final_median": median(final),
        "sensitivity": sensitivity, "velocity_sensitivity": velocity, "one_step_errors": one_step,
    }  # fmt: skip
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


def _qvel(sim, data_batch) -> np.ndarray:
    """W worlds' qvel [W, nv] (either backend)."""
    if isinstance(data_batch, np.ndarray):  # C MuJoCo rows (time, qpos, qvel)
        nq, nv = sim.mj_model.nq, sim.mj_model.nv
        return data_batch[:, 1 + nq : 1 + nq + nv]
    return np.asarray(data_batch.qvel)


def _change_qvel(sim, data_batch, factor: np.ndarray):
    """W worlds' data with every qvel [nv] multiplied by ``factor`` [nv] (either backend)."""
    if isinstance(data_batch, np.ndarray):
        rows, nq = data_batch.copy(), sim.mj_model.nq
        rows[:, 1 + nq : 1 + nq + factor.shape[0]] *= factor
        return rows
    return data_batch.replace(qvel=data_batch.qvel * factor)


def velocity_sensitivity(config, sim, proposer_params, n: int = 200, seed: int = 0) -> list[dict]:
    """[{time_point, speed, step, <variant>: change}] over ``n`` walks at fresh random omegas:
    the median change of the next time point's displacement (units) when its start's qvel is
    changed, next to the body's in-plane speed and the unchanged step's length."""
    rng = np.random.default_rng(seed)
    nv = hexapod.load_mj_model().nv
    body = np.r_[np.zeros(6), np.ones(nv - 6)]  # the free joint's 6 velocities zeroed
    variants = {"body_zero": body, "joints_zero": 1 - body, "all_zero": np.zeros(nv),
                "all_x0.5": np.full(nv, 0.5), "all_x0.9": np.full(nv, 0.9)}  # fmt: skip
    data = sim.start_batch(n)
    states, rows = sim.sensors(data), []
    for t in range(1, config.horizon):
        omegas = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        data, states = sim.step(data, sim.policy_actions(proposer_params, states, omegas))
        omegas = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
        action = sim.policy_actions(proposer_params, states, omegas)
        before = np.asarray(sim.body_xy(data))

        def step(d, action=action, before=before):  # the next displacement from d
            return np.asarray(sim.body_xy(sim.step(d, action)[0])) - before

        same = step(data)
        row = {
            "time_point": t,
            "speed": float(np.median(np.linalg.norm(_qvel(sim, data)[:, :2], axis=-1))),
            "step": float(np.median(np.linalg.norm(same, axis=-1))),
        }
        for name, factor in variants.items():
            moved = step(_change_qvel(sim, data, factor.astype(np.float32)))
            row[name] = float(np.median(np.linalg.norm(moved - same, axis=-1)))
        rows.append(row)
    return rows


def one_step_errors(config, model, params, dataset) -> dict:
    """{'random': [L], 'proposer': [L]}: the predictor's median one-step xy error (units) from
    every recorded state of the run's dataset (teacher forced), per time point of the playouts."""
    n = int(dataset.size)
    starts, actions, states = (np.asarray(x[:n]) for x in (dataset.starts, dataset.actions,
                                                             dataset.states))  # fmt: skip
    before = np.concatenate([starts[:, None], states[:, :-1]], axis=1)  # [n, L, S]

    def one(state, action):  # the predicted mean after one action
        means, _ = hexapod_learner.predict_rollout(model, params["predictor"], state, action[None])
        return means[0]

    predicted = np.asarray(jax.jit(jax.vmap(jax.vmap(one)))(before, actions))
    xy = lambda s: np.asarray(hexapod_learner.displacement(s, np.zeros_like(s)))
    error = np.linalg.norm(xy(predicted) - xy(states), axis=-1)  # [n, L]
    kinds = {"random": error[: config.random_playouts], "proposer": error[config.random_playouts :]}
    return {k: [float(e) for e in np.median(v, axis=0)] for k, v in kinds.items() if len(v)}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("out")
    parser.add_argument("--targets", type=int, default=20)
    parser.add_argument("--sigma", choices=hexapod_control.SIGMAS, default=None)
    args = parser.parse_args()
    main(args.run_dir, args.out, args.targets, args.sigma)
