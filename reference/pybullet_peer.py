"""The original's pybullet simulation as a peer: random playouts per second, against ours.

The peer is the original notebooks' ``Simulation`` code (original-code.md 3.2 and 2.3; the
reference URDFs in ``shared/spec/reference-urdf``), ported call for call to pybullet 3.2.7:

- ``pybullet-fresh``: hexapod, exactly as the original's ``getData``: for each playout a new
  DIRECT client, gravity (0, 0, -10), the plane fixed by a JOINT_FIXED constraint with lateral
  friction 3, spinning 0.1, rolling 3, restitution 0.2, ``hexa.urdf`` at (0, 0, 2.5) (no flags:
  pybullet's own inertias), POSITION_CONTROL of the 18 joints (force 2500, position gain 0.2,
  velocity gain 0.2, target velocity 0), 400 settling steps with zero targets, then 10 time points
  of 200 ``stepSimulation`` calls at pybullet's default 1/240 s, the motor command re-issued every
  step with the clock targets ``cos(phi) a[k] + sin(phi) a[k + 18]``, ``phi = 2 * 3.1415 *
  (200 i + j) / 100``; the 24 sensors are read after each time point. Actions are U(-0.25, 0.25)
  per coefficient. One process, then N processes (``multiprocessing``, one client per playout in
  each, as the original's ``Pool(4)``). Deviations from the original, none of them in the physics:
  each client is disconnected after its playout (the original's pool worker leaked it), one pool
  serves all playouts (the original made a ``Pool(4)`` per 100), the workers are started before
  the clock starts, and the actions come from ``np.random.default_rng`` (same distribution).
- ``pybullet-restore``: the same playouts, but each process builds and settles ONE client once and
  rewinds it with ``saveState``/``restoreState`` before every playout: the peer without the
  original's per-playout load and settle (a faster peer than the original ran). A cost proxy
  only: ``restoreState`` does not restore everything Bullet carries between steps (its trajectories
  differ from ``pybullet-fresh``'s from the first time point on and depend on the playout run
  before; restored twice after the same history they are identical), and the JSON's ``checks``
  records the largest sensor difference to the fresh playouts.
- ``mjx``: ours, ``hexapod_sim.HexapodSimulator.random_playouts`` (the dataset collection
  program: a Python loop over time points of one AOT-compiled batched MJX program) with
  ``--mjx-batch`` worlds per call, on the default JAX device. The settled start is computed once.
- ``c-rollout``: the same MJCF in C MuJoCo, ``mujoco.rollout`` on all cores (one thread each),
  from our settled state with our clock targets for the whole playout (2000 steps per world).

Reacher (``--robots reacher``): one sample = one action (original ``simulate``: a new client with
0-5 obstacles fixed by constraints, the arm fixed at the origin, POSITION_CONTROL force 8000, gains
0.2 / 0.6, no gravity, 10 settling steps, 200 steps with the target held); ours
``data.ReacherSimulator.outcomes`` (MJX, 100 steps of 1/120 s) and ``MujocoReacherSimulator`` (C
MuJoCo, all cores). The depth image (the original renders it in a separate client, serially in
the main process) is left out of both.

Physics steps are each engine's own: pybullet 2000 per hexapod playout (its 400 settling steps
per playout in ``pybullet-fresh`` are not counted) and 200 per reacher sample; ours L * 200 per
hexapod playout (L = ``playout_length``, 10) and 100 per reacher sample. "paper data" is the time of
the paper's 10 000 random hexapod playouts (200 000 random reacher samples), EXTRAPOLATED from the
measured rate. "vs pb-fresh" ("vs pb-restore") is playouts/s over that pybullet row's on the most
processes (``max(--processes)``, default all cores). "steps/CPU-s" counts the same steps per CPU
second of the timed work (all threads of all its processes): on a shared, busy machine it is
distorted far less than the wall-clock rates. Each row records the final distance from
the start (median, max; physical units) as a sanity check of the physics each engine ran.

The JSON (``--out``) is rewritten after each row. pybullet is optional (skipped with a message if
it is not importable). No pybullet wheel exists for Python 3.12 (the GPU machines'):
``reference/pybullet_source.sh`` packs its source without the bundled data (~6 MB), which builds
there with ``python3 setup.py build_ext --inplace`` (69 s on 16 cores).

Examples (from the repository root):
  python reference/pybullet_peer.py --robots hexapod reacher --playouts 30 \
      --reacher-samples 81 --out benchmarks/results/pybullet_peer_cpu.json  # 2-core CPU, ~5 min
  python reference/pybullet_peer.py --robots hexapod reacher --playouts 160 \
      --reacher-samples 400 --processes 16 --mjx-batch 8192 \
      --out pybullet_peer_gpu.json       # GPU machine, pybullet built from source, ~2.5 min
"""

import argparse
import importlib.metadata
import json
import math
import multiprocessing
import os
import pathlib
import sys
import time

import numpy as np

from mjx_affordance import registry
from mjx_affordance.robots.hexapod import control as hexapod_control
from mjx_affordance.robots.hexapod import learner as hexapod_learner
from mjx_affordance.robots.hexapod import sim as hexapod_sim
from mjx_affordance.robots.reacher import sim as reacher_sim

# Only numpy and pybullet at import time: the worker processes (spawned) import this module.
_HERE = pathlib.Path(__file__).resolve().parent
_URDF_CANDIDATES = (
    _HERE.parent / "shared" / "spec" / "reference-urdf",
    _HERE.parent.parent / "shared" / "spec" / "reference-urdf",
)
ROBOTS = ("hexapod", "reacher")
# The paper's random data: 10 000 hexapod playouts, 200 000 reacher samples.
PAPER_COUNT = {"hexapod": 10_000, "reacher": 200_000}

# ---- the original's settings (original-code.md 1, 2.3, 3.2) ------------------------------------
PB_STEPS_PER_ACTION = 200  # stepSimulation calls per time point, at the default 1/240 s
HEX_JOINTS = 18
HEX_LENGTH = 10  # time points per random playout (original LEN)
HEX_SCALE = 0.25  # actions U(-0.25, 0.25) (np.random.rand(...) * 0.5 - 0.25)
HEX_MOTOR = {"force": 2500.0, "kp": 0.2, "kd": 0.2}
HEX_SETTLE_STEPS = 400
HEX_CLOCK_PI = 3.1415  # the original's constant (not math.pi)
HEX_CLOCK_PERIOD = 100.0  # steps
REACHER_JOINTS = 8
REACHER_MOTOR = {"force": 8000.0, "kp": 0.2, "kd": 0.6}
REACHER_SETTLE_STEPS = 10


def find_urdf_dir(given: str | None) -> pathlib.Path | None:
    """The reference URDF directory: ``given``, else shared/spec/reference-urdf beside the repo."""
    candidates = [pathlib.Path(given)] if given else list(_URDF_CANDIDATES)
    for path in candidates:
        if (path / "hexapod_hexa.urdf").is_file():
            return path
    return None


def _motor(pb, client: int, body: int, n: int, targets, motor: dict) -> None:
    """The original's per-step ``setJointMotorControlArray`` (POSITION_CONTROL)."""
    pb.setJointMotorControlArray(
        body,
        list(range(n)),
        pb.POSITION_CONTROL,
        targetPositions=list(targets),
        forces=[motor["force"]] * n,
        targetVelocities=[0.0] * n,
        positionGains=[motor["kp"]] * n,
        velocityGains=[motor["kd"]] * n,
        physicsClientId=client,
    )


def _fixed(pb, client: int, body: int, position) -> None:
    """The original's JOINT_FIXED constraint of a body's base to the world at ``position``."""
    pb.createConstraint(
        body, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 1], [0, 0, 0], list(position),
        physicsClientId=client,
    )  # fmt: skip


def hexapod_world(urdf_dir: str) -> tuple[int, int]:
    """A new DIRECT client with the original's hexapod scene, settled (``Simulation.__init__``).

    Returns (client id, robot body id).
    """
    import pybullet as pb

    client = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -10, physicsClientId=client)
    plane = pb.loadURDF(os.path.join(urdf_dir, "reacher_plane.urdf"), physicsClientId=client)
    _fixed(pb, client, plane, (0, 0, 0))
    pb.changeDynamics(
        plane, -1, lateralFriction=3, spinningFriction=0.1, rollingFriction=3, restitution=0.2,
        physicsClientId=client,
    )  # fmt: skip
    robot = pb.loadURDF(
        os.path.join(urdf_dir, "hexapod_hexa.urdf"),
        [0, 0, 2.5],
        pb.getQuaternionFromEuler([0, 0, 0]),
        physicsClientId=client,
    )
    _motor(pb, client, robot, HEX_JOINTS, [0.0] * HEX_JOINTS, HEX_MOTOR)
    for _ in range(HEX_SETTLE_STEPS):
        pb.stepSimulation(physicsClientId=client)
    return client, robot


def hexapod_sensors(pb, client: int, robot: int) -> list[float]:
    """The original's ``getState``: 0.1 * base xyz, 10 * quaternion xyz, 10 * 18 joint angles."""
    pos, quat = pb.getBasePositionAndOrientation(robot, physicsClientId=client)
    joints = [pb.getJointState(robot, i, physicsClientId=client)[0] for i in range(HEX_JOINTS)]
    return [0.1 * x for x in pos] + [10.0 * q for q in quat[:3]] + [10.0 * a for a in joints]


def hexapod_playout(client: int, robot: int, actions: np.ndarray) -> np.ndarray:
    """The original's ``simulateActions(acts)`` (ofs = 0): states [L, 24] after each time point."""
    import pybullet as pb

    states = []
    for i, action in enumerate(actions.tolist()):
        cos_part, sin_part = action[:HEX_JOINTS], action[HEX_JOINTS:]
        for j in range(PB_STEPS_PER_ACTION):
            phi = 2 * HEX_CLOCK_PI * (i * PB_STEPS_PER_ACTION + j) / HEX_CLOCK_PERIOD
            cv, sv = math.cos(phi), math.sin(phi)
            targets = [cv * c + sv * s for c, s in zip(cos_part, sin_part, strict=True)]
            _motor(pb, client, robot, HEX_JOINTS, targets, HEX_MOTOR)
            pb.stepSimulation(physicsClientId=client)
        states.append(hexapod_sensors(pb, client, robot))
    return np.asarray(states)


def reacher_world(urdf_dir: str, objects: list) -> tuple[int, int]:
    """A new DIRECT client with the original's reacher scene, settled (``Simulation.__init__``).

    Args:
      objects: [(\"cube\" or \"sphere\", [x, y, z])], each fixed to the world where it is.
    """
    import pybullet as pb

    client = pb.connect(pb.DIRECT)  # no setGravity: the original's reacher has zero gravity
    plane = pb.loadURDF(os.path.join(urdf_dir, "reacher_plane.urdf"), physicsClientId=client)
    _fixed(pb, client, plane, (0, 0, 0))
    for kind, position in objects:
        path = os.path.join(urdf_dir, f"reacher_{kind}.urdf")
        body = pb.loadURDF(path, position, physicsClientId=client)
        _fixed(pb, client, body, position)
    arm = pb.loadURDF(
        os.path.join(urdf_dir, "reacher_arm.urdf"),
        [0, 0, 0],
        pb.getQuaternionFromEuler([0, 0, 0]),
        physicsClientId=client,
    )
    _fixed(pb, client, arm, (0, 0, 0))
    _motor(pb, client, arm, REACHER_JOINTS, [0.0] * REACHER_JOINTS, REACHER_MOTOR)
    for _ in range(REACHER_SETTLE_STEPS):
        pb.stepSimulation(physicsClientId=client)
    return client, arm


def reacher_sample(urdf_dir: str, action: np.ndarray, objects: list) -> np.ndarray:
    """The original's ``simulate((acts, objs))``: the 8 link positions [24] after the action."""
    import pybullet as pb

    client, arm = reacher_world(urdf_dir, objects)
    for _ in range(PB_STEPS_PER_ACTION):
        _motor(pb, client, arm, REACHER_JOINTS, action.tolist(), REACHER_MOTOR)
        pb.stepSimulation(physicsClientId=client)
    links = [pb.getLinkState(arm, i, physicsClientId=client)[0] for i in range(REACHER_JOINTS)]
    pb.disconnect(client)
    return np.asarray(links).reshape(-1)


def random_reacher_scene(rng: np.random.Generator) -> list:
    """The original's ``getSimsStates`` scene: 0-5 cubes or spheres outside radius 4.5."""
    objects = []
    for _ in range(rng.integers(6)):
        kind = "cube" if rng.integers(2) == 0 else "sphere"
        pos = [rng.random() * 10 - 5, rng.random() * 10 - 5, rng.random() * 5 + 2]
        while pos[0] ** 2 + pos[1] ** 2 < 4.5 * 4.5:
            pos = [rng.random() * 10 - 5, rng.random() * 10 - 5, rng.random() * 5 + 2]
        objects.append((kind, pos))
    return objects


# ---- worker processes ----------------------------------------------------------------------------

_WORKER: dict = {}  # per process: urdf_dir, mode and (restore mode) the settled client


def _init_worker(urdf_dir: str, mode: str) -> None:
    _WORKER.update(urdf_dir=urdf_dir, mode=mode)
    if mode == "restore":
        import pybullet as pb

        client, robot = hexapod_world(urdf_dir)
        _WORKER.update(client=client, robot=robot, state=pb.saveState(physicsClientId=client))


def _hexapod_task(actions: np.ndarray) -> tuple[np.ndarray, float]:
    """One playout in this process: a fresh settled client (as the original) or a rewound one.

    Returns (states [L, 24], CPU s of this process for it).
    """
    import pybullet as pb

    start = time.process_time()
    if _WORKER["mode"] == "fresh":
        client, robot = hexapod_world(_WORKER["urdf_dir"])
        states = hexapod_playout(client, robot, actions)
        pb.disconnect(client)  # the original's Pool worker never disconnected (a leak)
    else:
        pb.restoreState(_WORKER["state"], physicsClientId=_WORKER["client"])
        states = hexapod_playout(_WORKER["client"], _WORKER["robot"], actions)
    return states, time.process_time() - start


def _reacher_task(job) -> tuple[np.ndarray, float]:
    start = time.process_time()
    action, objects = job
    return reacher_sample(_WORKER["urdf_dir"], action, objects), time.process_time() - start


def _ping(_) -> int:
    time.sleep(0.2)
    return os.getpid()


def run_pool(task, jobs: list, processes: int, urdf_dir: str, mode: str) -> tuple[list, float]:
    """Runs ``task`` over ``jobs`` in ``processes`` spawned workers; (results, wall s).

    Each task returns (result, its CPU s); results are those pairs.

    The workers are started (and, in restore mode, their clients settled) before the clock
    starts; with one process everything runs in this one.
    """
    if processes == 1:
        _init_worker(urdf_dir, mode)
        start = time.perf_counter()
        results = [task(job) for job in jobs]
        time_s = time.perf_counter() - start
        if "client" in _WORKER:
            import pybullet as pb

            pb.disconnect(_WORKER.pop("client"))
        return results, time_s
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that may run JAX threads
    with ctx.Pool(processes, initializer=_init_worker, initargs=(urdf_dir, mode)) as pool:
        seen: set[int] = set()
        for _ in range(10):  # until every worker has answered (so all are up and initialised)
            seen |= set(pool.map(_ping, range(processes), chunksize=1))
            if len(seen) >= processes:
                break
        start = time.perf_counter()
        results = pool.map(task, jobs, chunksize=1)
        return results, time.perf_counter() - start


# ---- rows ----------------------------------------------------------------------------------------


def _row(robot, impl, workers, count, steps_per_item, time_s, cpu_s, **extra) -> dict:
    """A result row; ``cpu_s`` is the CPU time (all threads, all processes) of the timed work."""
    rate = count / time_s
    row = {"robot": robot, "impl": impl, "workers": workers, "playouts": count}
    row |= {"time_s": time_s, "playouts_per_s": rate, "steps_per_playout": steps_per_item}
    row |= {"steps_per_s": rate * steps_per_item, "paper_count": PAPER_COUNT[robot]}
    row |= {"cpu_s": cpu_s, "steps_per_cpu_s": count * steps_per_item / cpu_s}
    return row | {"paper_s_extrapolated": PAPER_COUNT[robot] / rate} | extra


def _print_row(row: dict) -> None:
    if "error" in row:
        print(f"  {row['robot']} {row['impl']}: ERROR {row['error']}", flush=True)
        return
    print(
        f"  {row['robot']} {row['impl']} x{row['workers']}: {row['playouts']} in "
        f"{row['time_s']:.2f} s, {row['playouts_per_s']:.2f}/s, {row['steps_per_s']:,.0f} steps/s",
        flush=True,
    )


def _distance_summary(states: np.ndarray, start_xy: np.ndarray) -> dict:
    """Median and max in-plane distance from the start after the last time point (physical)."""
    dist = np.linalg.norm(states[:, -1, :2] / 0.1 - start_xy, axis=-1)
    return {"median_final_distance": float(np.median(dist)), "max_final_distance": float(max(dist))}


def bench_pybullet_hexapod(args, urdf_dir: str, record) -> None:
    """pybullet-fresh and pybullet-restore rows for each process count; a fresh/restore check."""
    import pybullet as pb

    rng = np.random.default_rng(args.seed)
    actions = rng.uniform(-HEX_SCALE, HEX_SCALE, (args.playouts, HEX_LENGTH, 2 * HEX_JOINTS))
    jobs = list(actions)
    client, robot = hexapod_world(urdf_dir)
    rest_xy = np.asarray(pb.getBasePositionAndOrientation(robot, physicsClientId=client)[0][:2])
    pb.disconnect(client)
    finals = {}
    for mode in args.pybullet_modes:
        for processes in args.processes:
            print(f"hexapod: pybullet-{mode}, {processes} process(es) ...", flush=True)
            load = os.getloadavg()[0]
            results, time_s = run_pool(_hexapod_task, jobs, processes, urdf_dir, mode)
            states = np.stack([r[0] for r in results])
            cpu_s = sum(r[1] for r in results)
            finals[mode] = states
            extra = {"load_before": load, "load_after": os.getloadavg()[0]}
            extra["settle_steps_per_playout"] = HEX_SETTLE_STEPS if mode == "fresh" else 0
            extra |= _distance_summary(states, rest_xy)
            steps = HEX_LENGTH * PB_STEPS_PER_ACTION
            row = _row("hexapod", f"pybullet-{mode}", processes, len(jobs), steps, time_s, cpu_s)
            record(row | extra)
    if len(finals) == 2:
        diff = np.abs(finals["fresh"] - finals["restore"])
        record(None, check={"fresh_vs_restore_max_abs_sensor_diff": float(diff.max())})


def bench_pybullet_reacher(args, urdf_dir: str, record) -> None:
    """pybullet rows for reacher samples (one action each, a fresh client per sample)."""
    rng = np.random.default_rng(args.seed)
    n = args.reacher_samples
    jobs = [(rng.uniform(-1, 1, REACHER_JOINTS), random_reacher_scene(rng)) for _ in range(n)]
    for processes in args.processes:
        print(f"reacher: pybullet-fresh, {processes} process(es) ...", flush=True)
        load = os.getloadavg()[0]
        results, time_s = run_pool(_reacher_task, jobs, processes, urdf_dir, "fresh")
        cpu_s = sum(r[1] for r in results)
        extra = {"load_before": load, "load_after": os.getloadavg()[0]}
        extra["settle_steps_per_playout"] = REACHER_SETTLE_STEPS
        record(
            _row(
                "reacher",
                "pybullet-fresh",
                processes,
                n,
                PB_STEPS_PER_ACTION,
                time_s,
                cpu_s,
                **extra,
            )
        )


# ---- ours ----------------------------------------------------------------------------------------


def _env_throughput():
    """benchmarks/env_throughput.py as a module (its device/version and C-rollout helpers)."""
    sys.path.insert(0, str(_HERE))
    import env_throughput

    return env_throughput


def _default_batch(cpu: int, accelerator: int) -> int:
    import jax

    return cpu if jax.default_backend() == "cpu" else accelerator


def bench_mjx_hexapod(args, record) -> None:
    """Our random playouts: HexapodSimulator.random_playouts, ``--mjx-batch`` worlds per call."""
    import jax
    import jax.numpy as jnp

    from mjx_affordance.robots.hexapod import constants as HC

    config = registry.config("hexapod", "paper")
    model = hexapod_learner.make_model(config)
    # CPU: one world group (the simulator steps groups of 43 worlds, see hexapod_sim).
    batch = args.mjx_batch or _default_batch(43, 8192)
    print(f"hexapod: mjx, batch {batch} (settle + compile) ...", flush=True)
    start = time.perf_counter()
    sim = hexapod_sim.HexapodSimulator(config, model.nets.proposer.apply, model.grid, batch=batch)
    settle_s = time.perf_counter() - start
    # Compiles the one physics program random_playouts uses (and runs one time point).
    zeros = jnp.zeros((batch, HC.ACTION_SIZE), jnp.float32)
    jax.block_until_ready(sim.step(sim.start_batch(batch), zeros))
    compile_s = sim.compile_seconds[f"physics_W{batch}"]
    calls = max(1, -(-args.playouts // batch))
    load, times, finals, cpu = os.getloadavg()[0], [], [], time.process_time()
    for i in range(calls):
        begin = time.perf_counter()
        _, _, states = jax.block_until_ready(sim.random_playouts(jax.random.key(args.seed + i)))
        times.append(time.perf_counter() - begin)
        finals.append(np.asarray(states))
    cpu = time.process_time() - cpu
    steps = config.playout_length * HC.N_SUBSTEPS
    extra = {"batch": batch, "calls": calls, "times_s": times, "compile_s": compile_s}
    extra |= {"settle_compile_s": settle_s, "load_before": load, "load_after": os.getloadavg()[0]}
    extra |= _distance_summary(np.concatenate(finals), np.zeros(2))
    record(_row("hexapod", "mjx", 1, calls * batch, steps, sum(times), cpu, **extra))


def _c_rollout(mj_model, inputs, nthread: int, chunk: int) -> tuple[np.ndarray, float, float]:
    """C MuJoCo rollouts of all worlds, ``chunk`` worlds per call; (final states, wall s, CPU s)."""
    import mujoco
    from mujoco import rollout as mj_rollout

    states0, warmstart, control, control_spec = inputs
    worlds, nstep = hexapod_control.shape[:2]
    chunk = min(chunk, worlds)
    out = np.empty((chunk, nstep, states0.shape[1]))
    finals = np.empty_like(states0)
    datas = [mujoco.MjData(mj_model) for _ in range(nthread)]
    with mj_rollout.Rollout(nthread=nthread) as pool:
        start, cpu = time.perf_counter(), time.process_time()
        for lo in range(0, worlds, chunk):
            hi = min(lo + chunk, worlds)
            pool.rollout(
                mj_model,
                datas,
                states0[lo:hi],
                control[lo:hi],
                control_spec=control_spec,
                nstep=nstep,
                initial_warmstart=warmstart[lo:hi],
                state=out[: hi - lo],
            )
            finals[lo:hi] = out[: hi - lo, -1]
        return finals, time.perf_counter() - start, time.process_time() - cpu


def bench_c_hexapod(args, record) -> None:
    """C MuJoCo (mujoco.rollout, all cores): our MJCF and clock, whole playouts from rest."""
    import jax
    import jax.numpy as jnp

    from mjx_affordance.robots.hexapod import constants as HC
    from mjx_affordance.robots.hexapod import env as hexapod

    et = _env_throughput()
    print(f"hexapod: c-rollout, {args.c_threads} threads ...", flush=True)
    model = hexapod.make_model()
    settled = jax.jit(hexapod.settled_data)(model)
    n = args.playouts
    data = jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), settled)
    shape = (n, HEX_LENGTH * HC.ACTION_SIZE)
    actions = jax.random.uniform(jax.random.key(args.seed), shape, minval=-0.25, maxval=0.25)

    def playout_targets(flat):  # [L * 36] -> servo targets of the whole playout [L * 200, 18]
        per_point = jax.vmap(hexapod.clock_targets)(flat.reshape(HEX_LENGTH, HC.ACTION_SIZE))
        return per_point.reshape(-1, HC.NUM_JOINTS)

    steps = HEX_LENGTH * HC.N_SUBSTEPS
    work = et.Workload(
        name="hexapod", mj_model=hexapod.load_mj_model(), model=model, xml_path="",
        n_substeps=steps, env_step=None, initial=None, servo_targets=playout_targets,
    )  # fmt: skip
    inputs = et._c_inputs(work, data, actions)
    load = os.getloadavg()[0]
    finals, time_s, cpu_s = _c_rollout(work.mj_model, inputs, args.c_threads, args.c_chunk)
    xy = finals[:, 1:3] - inputs[0][:, 1:3]  # FULLPHYSICS state: time, qpos (body xy first), ...
    extra = {"load_before": load, "load_after": os.getloadavg()[0]}
    extra |= {"median_final_distance": float(np.median(np.linalg.norm(xy, axis=-1)))}
    record(_row("hexapod", "c-rollout", args.c_threads, n, steps, time_s, cpu_s, **extra))


def bench_ours_reacher(args, record) -> None:
    """Our reacher outcomes: the simulator's MJX and C MuJoCo (all cores) backends."""
    import jax

    from mjx_affordance.robots.reacher import constants as RC

    batch = args.mjx_reacher_batch or _default_batch(81, 8192)
    scene_key, action_key = jax.random.split(jax.random.key(args.seed))
    for impl, sim in (
        ("mjx", reacher_sim.Simulator("mjx", batch)),
        ("c-rollout", reacher_sim.Simulator("mujoco", batch, nthread=args.c_threads)),
    ):
        n = max(1, -(-args.reacher_samples // batch)) * batch if impl == "mjx" else batch
        n = max(n, args.reacher_samples)
        print(f"reacher: {impl}, {n} samples (batch {batch}) ...", flush=True)
        scenes = reacher_sim.sample_scenes(scene_key, n)
        actions = reacher_sim.random_actions(action_key, n)
        first = jax.tree.map(lambda x: x[:batch], (scenes, actions))
        jax.block_until_ready(sim.outcomes(*first))  # compiles (MJX) / warms the pool (C)
        load = os.getloadavg()[0]
        begin, cpu = time.perf_counter(), time.process_time()
        jax.block_until_ready(sim.outcomes(scenes, actions))
        time_s, cpu_s = time.perf_counter() - begin, time.process_time() - cpu
        workers = 1 if impl == "mjx" else args.c_threads
        extra = {"batch": batch, "compile_s": sim.compile_seconds.get("outcomes")}
        extra |= {"load_before": load, "load_after": os.getloadavg()[0]}
        record(_row("reacher", impl, workers, n, RC.N_SUBSTEPS, time_s, cpu_s, **extra))


# ---- report --------------------------------------------------------------------------------------


def add_ratios(rows: list[dict], all_cores: int) -> None:
    """Sets ``vs_pybullet_fresh`` / ``vs_pybullet_restore``: playouts/s over that pybullet row's
    on ``all_cores`` processes (same robot)."""
    for mode in ("fresh", "restore"):
        best = {
            r["robot"]: r["playouts_per_s"]
            for r in rows
            if r["impl"] == f"pybullet-{mode}" and r["workers"] == all_cores
        }
        for r in rows:
            ok = r["robot"] in best and "error" not in r
            r[f"vs_pybullet_{mode}"] = r["playouts_per_s"] / best[r["robot"]] if ok else None


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 2 * 3600:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def format_table(rows: list[dict]) -> str:
    """A Markdown table: one line per (robot, implementation, workers)."""
    lines = [
        "| robot | impl | workers | playouts | s | playouts/s | steps/s | steps/CPU-s | paper data "
        "(extrapolated) | vs pb-fresh | vs pb-restore |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    ratio = lambda x: "" if x is None else f"{x:.2f}"
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['robot']} | {r['impl']} | | | error | | | | | | |")
            continue
        impl = r["impl"] + (f" (B={r['batch']})" if "batch" in r else "")
        lines.append(
            f"| {r['robot']} | {impl} | {r['workers']} | {r['playouts']} | {r['time_s']:.2f} | "
            f"{r['playouts_per_s']:.2f} | {r['steps_per_s']:,.0f} | {r['steps_per_cpu_s']:,.0f} | "
            f"{_duration(r['paper_s_extrapolated'])} | {ratio(r.get('vs_pybullet_fresh'))} | "
            f"{ratio(r.get('vs_pybullet_restore'))} |"
        )
    return "\n".join(lines)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    cores = len(os.sched_getaffinity(0))
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robots", nargs="+", choices=ROBOTS, default=["hexapod"])
    parser.add_argument("--playouts", type=int, default=100, help="hexapod playouts per row")
    parser.add_argument(
        "--processes", nargs="+", type=int, default=[1, cores], help="pybullet process counts"
    )
    parser.add_argument(
        "--pybullet-modes", nargs="+", choices=("fresh", "restore"), default=["fresh", "restore"]
    )
    parser.add_argument(
        "--mjx-batch", type=int, default=None, help="hexapod worlds per call (CPU 43, else 8192)"
    )
    parser.add_argument(
        "--reacher-samples", type=int, default=200, help="reacher samples per row (--robots)"
    )
    parser.add_argument(
        "--mjx-reacher-batch", type=int, default=None, help="reacher worlds (CPU 81, else 8192)"
    )
    parser.add_argument("--c-threads", type=int, default=cores, help="C MuJoCo rollout threads")
    parser.add_argument("--c-chunk", type=int, default=256, help="worlds per C rollout call")
    parser.add_argument(
        "--impls", nargs="+", choices=("pybullet", "mjx", "c-rollout"),
        default=["pybullet", "mjx", "c-rollout"],
    )  # fmt: skip
    parser.add_argument("--urdf-dir", default=None, help="default: shared/spec/reference-urdf")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="JSON file for the results")
    return parser.parse_args(argv)


def _pybullet_version() -> str | None:
    try:
        import pybullet  # noqa: F401
    except ImportError:
        return None
    return importlib.metadata.version("pybullet")


def main(argv: list[str] | None = None) -> dict:
    from mjx_affordance import platform

    platform.configure()
    args = parse_args(argv)
    env = _env_throughput().environment()
    pb_version = _pybullet_version()
    env["versions"]["pybullet"] = pb_version
    results = {**env, "args": vars(args), "rows": [], "checks": {}, "errors": [], "skipped": []}
    print(f"device: {env['device']} ({env['cpu']}, {env['cpu_count']} CPUs)", flush=True)

    def record(row: dict | None, check: dict | None = None) -> None:
        if row is not None:
            results["rows"].append(row)
            _print_row(row)
        results["checks"] |= check or {}
        add_ratios(results["rows"], max(args.processes))
        results["table"] = format_table(results["rows"])
        if args.out:
            with open(args.out, "w") as f:
                json.dump(results, f, indent=2)

    urdf_dir = find_urdf_dir(args.urdf_dir)
    jobs = []
    if "pybullet" in args.impls:
        why = None if pb_version else "pybullet is not importable (pip install pybullet==3.2.7)"
        why = why or (None if urdf_dir else "reference URDFs not found (--urdf-dir)")
        if why:
            print(f"skipping the pybullet peer: {why}", flush=True)
            results["skipped"].append({"impl": "pybullet", "why": why})
        else:
            jobs.append(("hexapod", lambda: bench_pybullet_hexapod(args, str(urdf_dir), record)))
            jobs.append(("reacher", lambda: bench_pybullet_reacher(args, str(urdf_dir), record)))
    if "mjx" in args.impls:
        jobs.append(("hexapod", lambda: bench_mjx_hexapod(args, record)))
    if "c-rollout" in args.impls:
        jobs.append(("hexapod", lambda: bench_c_hexapod(args, record)))
    if "mjx" in args.impls or "c-rollout" in args.impls:
        jobs.append(("reacher", lambda: bench_ours_reacher(args, record)))
    for robot, job in jobs:
        if robot not in args.robots:
            continue
        try:
            job()
        except Exception as err:  # keep the other rows
            results["errors"].append({"robot": robot, "error": f"{type(err).__name__}: {err}"})
            print(f"{robot}: FAILED {results['errors'][-1]['error']}", flush=True)
    record(None)
    print(results["table"])
    if args.out:
        print(f"wrote {args.out}")
    return results


if __name__ == "__main__":
    main()
