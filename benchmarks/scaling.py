"""Scaling: how the cost of each training stage grows with batch and dataset size, on one device.

For each robot, on the default JAX device:

- ``collect``: the dataset's physics at each of ``--batch-sizes`` B. Hexapod:
  ``hexapod_sim.HexapodSimulator.random_playouts`` (B playouts of L time points of 200 steps from
  the settled state, U(-0.25, 0.25) actions; the pipeline's collection program). Reacher:
  ``data.ReacherSimulator.outcomes`` (MJX; B random scenes and U(-1, 1) actions, 100 steps each);
  with ``--reacher-images`` also ``ReacherSimulator.images`` (the rest depth images) as its own row.
  Physics steps/s = B * steps per item / median s per call. "paper" is the time of the paper's
  random data (10 000 hexapod playouts of 10 time points = 20 M steps, 200 000 reacher samples =
  20 M steps) EXTRAPOLATED from the steps/s.
- ``collect_10k`` (hexapod, ``--full-collection``): the paper's 10 000 random playouts MEASURED,
  at the best batch of the ``collect`` rows (split evenly: ceil(10 000 / B) calls of
  ceil(10 000 / calls) worlds; compiled apart).
- ``predictor_epoch``: one epoch of the predictor (hexapod: its ``learner.make_predictor_epoch``,
  recurrent NLL over L-step unrolls; reacher: its ``learner.make_predictor_epoch``) over a
  synthetic dataset of each of ``--dataset-sizes`` N rows
  (random values of the real shapes; the cost does not depend on them), the config's batch, no
  held-out rows. Rate: playouts (samples) per s.
- ``proposer_step``: ``--proposer-steps`` steps of the proposer (hexapod: its
  ``learner.make_proposer_steps``, G gaits imagined over ``horizon`` time points from one start;
  reacher: its ``learner.make_proposer_steps``, ``proposer_batch`` images x G grid points).
  Time per step.

Compile time (AOT ``.lower().compile()``, or the simulators' own ``compile_seconds``) is reported
apart from the run time, the median of ``--repeats`` calls after ``--warmup`` calls (physics rows
cut both to fit ``--time-budget`` s, from the run done while compiling). After each row,
``jax.devices()[0].memory_stats()``'s ``peak_bytes_in_use`` (since the process started, so rows run
smallest first; None on the CPU). A row that fails (e.g. out of memory at a batch size) is recorded
with its error and the script goes on; the JSON (``--out``) is rewritten after every row, so a
crash or a timeout keeps the rows done.

Defaults depend on the device: on a GPU, batches 81 256 1024 4096 8192 16384 32768 65536 and
datasets 1000 10000 50000; on a CPU (a smoke test), batches 43 86 and dataset 1000. On a 2-core
CPU the hexapod simulator steps worlds in groups of 43 (hexapod_sim: jaxlib's CPU LAPACK
deadlock), so it needs no ``taskset``. On a GPU each physics batch size compiles its own programs
(10-30 s each) and the largest hexapod batches take over a minute per call, so split the GPU run
into the three commands below (each meant to stay within 10 minutes; not yet run on a GPU).

Examples (from the repository root):
  python benchmarks/scaling.py --playout-length 1 --batch-sizes 43 --dataset-sizes 200 \
      --proposer-steps 2 --reacher-proposer-batch 2 --repeats 1 --warmup 0 \
      --out /tmp/scaling_cpu.json                          # CPU smoke, 3-4 min
  python benchmarks/scaling.py --robots hexapod --stages collect --full-collection \
      --time-budget 30 --out scaling_hexapod_collect_gpu.json           # GPU, 1 of 3
  python benchmarks/scaling.py --robots reacher --stages collect --reacher-images \
      --time-budget 30 --out scaling_reacher_collect_gpu.json           # GPU, 2 of 3
  python benchmarks/scaling.py --stages predictor_epoch proposer_step \
      --out scaling_training_gpu.json                                   # GPU, 3 of 3
"""

import argparse
import functools
import gc
import json
import os
import pathlib
import statistics
import sys
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp

from mjx_affordance import platform

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import env_throughput  # noqa: E402  (benchmarks/ is not a package)
from mjx_affordance import registry
from mjx_affordance.algorithm import dataset as dataset_lib
from mjx_affordance.robots.hexapod import dataset as hexapod_dataset
from mjx_affordance.robots.hexapod import learner as hexapod_learner
from mjx_affordance.robots.hexapod import sim as hexapod_sim
from mjx_affordance.robots.reacher import dataset as reacher_dataset
from mjx_affordance.robots.reacher import learner as reacher_learner
from mjx_affordance.robots.reacher import sim as reacher_sim

ROBOTS = ("hexapod", "reacher")
STAGES = ("collect", "predictor_epoch", "proposer_step")
GPU_BATCHES = (81, 256, 1024, 4096, 8192, 16384, 32768, 65536)
CPU_BATCHES = (43, 86)
GPU_DATASETS = (1000, 10_000, 50_000)
CPU_DATASETS = (1000,)
PAPER_COUNT = {"hexapod": 10_000, "reacher": 200_000}  # the paper's random playouts / samples
# Our physics steps per paper item: a hexapod playout of 10 time points x 200 steps (original LEN),
# a reacher action of 100 steps; the extrapolation holds for a shorter --playout-length too.
PAPER_STEPS_PER_ITEM = {"hexapod": 10 * 200, "reacher": 100}


def memory() -> dict:
    """Peak and current bytes on device 0 (None where the backend keeps no statistics)."""
    stats = jax.devices()[0].memory_stats() or {}
    return {
        "peak_bytes_in_use": stats.get("peak_bytes_in_use"),
        "bytes_in_use": stats.get("bytes_in_use"),
    }


def _timed(fn, call_args, args, estimate_s: float | None = None) -> dict:
    """Median s per call of ``fn(*call_args)`` (``env_throughput._time_interleaved``).

    With ``estimate_s`` (a call's expected s, e.g. from a run done while compiling), calls are cut
    to fit ``args.time_budget`` s: at least one timed call, no warm-up if one call would take more
    than a tenth of the budget (a physics call of 65 536 worlds takes over a minute on an H100).
    """
    repeats, warmup = args.repeats, args.warmup
    if estimate_s is not None:
        repeats = max(1, min(repeats, int(args.time_budget // max(estimate_s, 1e-6))))
        warmup = warmup if estimate_s <= 0.1 * args.time_budget else 0
    times = env_throughput._time_interleaved({"f": (fn, call_args)}, repeats, warmup)["f"]
    return {"times_s": times, "time_s": statistics.median(times), "warmup_calls": warmup}


def _aot(fn, *call_args):
    """(compiled ``jax.jit(fn)`` for these arguments, compile s)."""
    start = time.perf_counter()
    compiled = jax.jit(fn).lower(*call_args).compile()
    return compiled, time.perf_counter() - start


def _rates(row: dict, items: int, steps_per_item: int | None, robot: str) -> dict:
    rate = items / row["time_s"]
    row |= {"items": items, "items_per_s": rate}
    if steps_per_item is not None:
        row |= {"steps_per_item": steps_per_item, "steps_per_s": rate * steps_per_item}
        paper_steps = PAPER_COUNT[robot] * PAPER_STEPS_PER_ITEM[robot]
        row["paper_s_extrapolated"] = paper_steps / row["steps_per_s"]
    return row


# ---- hexapod ------------------------------------------------------------------------------------


class Hexapod:
    """The hexapod's measurements, sharing one config, model and parameters."""

    robot = "hexapod"

    def __init__(self, args):
        self.args = args
        overrides = {}
        if args.playout_length is not None:  # a policy's horizon must fit in a playout
            horizon = registry.config("hexapod", args.preset).horizon
            overrides = {"playout_length": args.playout_length}
            overrides["horizon"] = min(horizon, args.playout_length)
        self.config = registry.config("hexapod", args.preset, **overrides)
        self.model = hexapod_learner.make_model(self.config)
        self.params = hexapod_learner.init_params(self.model, jax.random.key(args.seed))
        self.opt = hexapod_learner.make_optimizers(self.config)

    def _simulator(self, batch: int):
        from mjx_affordance.robots.hexapod import constants as HC

        start = time.perf_counter()
        sim = hexapod_sim.HexapodSimulator(
            self.config, self.model.nets.proposer.apply, self.model.grid, batch=batch
        )
        setup_s = time.perf_counter() - start
        zeros = jnp.zeros((batch, HC.ACTION_SIZE), jnp.float32)
        start = time.perf_counter()
        jax.block_until_ready(sim.step(sim.start_batch(batch), zeros))  # compiles the physics
        compile_s = sim.compile_seconds[f"physics_W{batch}"]
        step_s = time.perf_counter() - start - compile_s  # one time point, run once
        return sim, {"setup_s": setup_s, "compile_s": compile_s, "first_step_s": step_s}

    def _steps_per_playout(self) -> int:
        from mjx_affordance.robots.hexapod import constants as HC

        return self.config.playout_length * HC.N_SUBSTEPS

    def collect(self, batch: int) -> dict:
        sim, row = self._simulator(batch)
        estimate = row["first_step_s"] * self.config.playout_length
        row |= _timed(sim.random_playouts, (jax.random.key(self.args.seed),), self.args, estimate)
        row["playout_length"] = self.config.playout_length
        return _rates(row, batch, self._steps_per_playout(), self.robot)

    def collect_10k(self, best_batch: int) -> dict:
        """The paper's 10 000 random playouts, timed end to end at (about) the best batch."""
        calls = -(-PAPER_COUNT["hexapod"] // best_batch)
        batch = -(-PAPER_COUNT["hexapod"] // calls)
        sim, row = self._simulator(batch)
        key = jax.random.key(self.args.seed)
        start = time.perf_counter()
        for i in range(calls):
            jax.block_until_ready(sim.random_playouts(jax.random.fold_in(key, i)))
        row |= {"time_s": time.perf_counter() - start, "calls": calls, "batch": batch}
        row = _rates(row, calls * batch, self._steps_per_playout(), self.robot)
        del row["paper_s_extrapolated"]
        return row | {"paper_s_measured": row["time_s"]}

    def predictor_epoch(self, size: int) -> dict:
        from mjx_affordance.robots.hexapod import constants as HC

        length, batch = self.config.playout_length, self.config.predictor_batch
        keys = jax.random.split(jax.random.key(self.args.seed), 4)
        dataset = hexapod_dataset.HexapodDataset(
            starts=0.1 * jax.random.normal(keys[0], (size, HC.SENSOR_SIZE)),
            actions=jax.random.uniform(
                keys[1], (size, length, HC.ACTION_SIZE), minval=-0.25, maxval=0.25
            ),
            states=0.1 * jax.random.normal(keys[2], (size, length, HC.SENSOR_SIZE)),
            size=jnp.asarray(size, jnp.int32),
        )
        order = hexapod_learner.split_order(keys[3], dataset)
        epoch = hexapod_learner.make_predictor_epoch(
            self.model, self.opt[0], batch, self.config.nll_form, test_size=0
        )
        params = self.params["predictor"]
        call_args = (params, self.opt[0].init(params), dataset, order, keys[3])
        compiled, compile_s = _aot(epoch, *call_args)
        row = {"compile_s": compile_s, "batch": batch, "opt_steps": size // batch}
        row |= _timed(compiled, call_args, self.args)
        return _rates(row, (size // batch) * batch, None, self.robot)

    def proposer_step(self, n_steps: int) -> dict:
        from mjx_affordance.robots.hexapod import constants as HC

        steps = hexapod_learner.make_proposer_steps(self.model, self.opt[1], self.config, n_steps)
        start = jnp.zeros(HC.SENSOR_SIZE).at[2].set(0.12)  # about the rest state (xy = 0)
        params = self.params["proposer"]
        call_args = (params, self.opt[1].init(params), self.params["predictor"], start)
        call_args += (jnp.zeros((), bool), jax.random.key(0))
        compiled, compile_s = _aot(steps, *call_args)
        row = {"compile_s": compile_s, "n_steps": n_steps, "grid_points": self.model.grid.shape[0]}
        row |= {"horizon": self.config.horizon} | _timed(compiled, call_args, self.args)
        row["s_per_step"] = row["time_s"] / n_steps
        return _rates(row, n_steps, None, self.robot)


# ---- reacher ------------------------------------------------------------------------------------


class Reacher:
    """The reacher's measurements, sharing one config, model and parameters."""

    robot = "reacher"

    def __init__(self, args):
        from mjx_affordance.robots.reacher import env as reacher

        self.args = args
        overrides = {"sim_backend": "mjx"}
        if args.reacher_proposer_batch is not None:
            overrides["proposer_batch"] = args.reacher_proposer_batch
        self.config = registry.config("reacher", args.preset, **overrides)
        self.model = reacher_learner.make_model(self.config)
        self.params = reacher_learner.init_params(self.model, jax.random.key(args.seed))
        self.opt = reacher_learner.make_optimizers(self.config)
        self.mjx_model = reacher.make_model()

    def _inputs(self, batch: int):
        scene_key, action_key = jax.random.split(jax.random.key(self.args.seed))
        scenes = jax.jit(reacher_sim.sample_scenes, static_argnums=1)(scene_key, batch)
        return scenes, reacher_sim.random_actions(action_key, batch)

    def collect(self, batch: int) -> dict:
        from mjx_affordance.robots.reacher import constants as RC

        sim = reacher_sim.make_simulator("mjx", batch)
        scenes, actions = self._inputs(batch)
        start = time.perf_counter()
        jax.block_until_ready(sim.outcomes(scenes, actions))  # compiles, then one call
        row = {"compile_s": sim.compile_seconds["outcomes"]}
        row["first_call_s"] = time.perf_counter() - start - row["compile_s"]
        row |= _timed(sim.outcomes, (scenes, actions), self.args, row["first_call_s"])
        return _rates(row, batch, RC.N_SUBSTEPS, self.robot)

    def images(self, batch: int) -> dict:
        sim = reacher_sim.make_simulator("mjx", batch)
        scenes, _ = self._inputs(batch)
        start = time.perf_counter()
        jax.block_until_ready(sim.images(scenes))
        row = {"compile_s": sim.compile_seconds["images"]}
        row["first_call_s"] = time.perf_counter() - start - row["compile_s"]
        row |= _timed(sim.images, (scenes,), self.args, row["first_call_s"])
        return _rates(row, batch, None, self.robot)

    def _dataset(self, size: int):
        from mjx_affordance.robots.reacher import constants as RC

        keys = jax.random.split(jax.random.key(self.args.seed), 3)
        side = RC.IMAGE_SIZE
        return reacher_dataset.ReacherDataset(
            images=jax.random.uniform(keys[0], (size, side, side)),
            actions=jax.random.uniform(keys[1], (size, RC.NUM_JOINTS), minval=-1.0, maxval=1.0),
            outcomes=jax.random.normal(keys[2], (size, RC.OUTCOME_SIZE)),
            size=jnp.asarray(size, jnp.int32),
        )

    def predictor_epoch(self, size: int) -> dict:
        batch = self.config.predictor_batch
        dataset = self._dataset(size)
        key = jax.random.key(self.args.seed)
        order = dataset_lib.split_order(key, dataset)
        epoch = reacher_learner.make_predictor_epoch(self.model, self.opt[0], batch, test_size=0)
        params = self.params["predictor"]
        call_args = (params, self.opt[0].init(params), dataset, order, key)
        compiled, compile_s = _aot(epoch, *call_args)
        row = {"compile_s": compile_s, "batch": batch, "opt_steps": size // batch}
        row |= _timed(compiled, call_args, self.args)
        return _rates(row, (size // batch) * batch, None, self.robot)

    def proposer_step(self, n_steps: int) -> dict:
        steps = reacher_learner.make_proposer_steps(self.model, self.opt[1], self.config, n_steps)
        dataset = self._dataset(max(self.config.proposer_batch, 1000))
        params = self.params["proposer"]
        call_args = (params, self.opt[1].init(params), self.params["predictor"], dataset)
        call_args += (jax.random.key(self.args.seed),)
        compiled, compile_s = _aot(steps, *call_args)
        row = {"compile_s": compile_s, "n_steps": n_steps, "grid_points": self.model.grid.shape[0]}
        row |= {"proposer_batch": self.config.proposer_batch} | _timed(
            compiled, call_args, self.args
        )
        row["s_per_step"] = row["time_s"] / n_steps
        return _rates(row, n_steps, None, self.robot)


# ---- driver -------------------------------------------------------------------------------------


def _print_row(row: dict) -> None:
    head = f"  {row['robot']} {row['stage']} {row['size']}"
    if "error" in row:
        print(f"{head}: ERROR {row['error'][:300]}", flush=True)
        return
    steps = f", {row['steps_per_s']:,.0f} steps/s" if "steps_per_s" in row else ""
    print(
        f"{head}: {row['time_s']:.3f} s, {row['items_per_s']:,.1f}/s{steps}, "
        f"compile {row['compile_s']:.1f} s",
        flush=True,
    )


def _mib(x) -> str:
    return "" if x is None else f"{x / 2**20:,.0f}"


def format_table(rows: list[dict]) -> str:
    """A Markdown table, one line per measurement, in the order run."""
    lines = [
        "| robot | stage | size | compile s | s / call | items/s | steps/s | paper data "
        "| peak MiB |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        head = f"| {r['robot']} | {r['stage']} | {r['size']} |"
        if "error" in r:
            lines.append(f"{head} error: {r['error'][:60]} | | | | | |")
            continue
        steps = f"{r['steps_per_s']:,.0f}" if "steps_per_s" in r else ""
        paper = r.get("paper_s_measured")
        paper = f"{paper:,.1f} s (measured)" if paper is not None else ""
        if "paper_s_extrapolated" in r:
            paper = f"{r['paper_s_extrapolated']:,.1f} s (extrap.)"
        lines.append(
            f"{head} {r['compile_s']:.1f} | {r['time_s']:.3f} | {r['items_per_s']:,.1f} | "
            f"{steps} | {paper} | {_mib(r.get('peak_bytes_in_use'))} |"
        )
    return "\n".join(lines)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--robots", nargs="+", choices=ROBOTS, default=list(ROBOTS))
    parser.add_argument("--stages", nargs="+", choices=STAGES, default=list(STAGES))
    parser.add_argument(
        "--batch-sizes", nargs="+", type=int, default=None, help="worlds per call (see above)"
    )
    parser.add_argument(
        "--dataset-sizes", nargs="+", type=int, default=None, help="rows of the epoch's dataset"
    )
    parser.add_argument("--full-collection", action="store_true", help="time 10 000 playouts")
    parser.add_argument("--reacher-images", action="store_true", help="also time depth images")
    parser.add_argument("--proposer-steps", type=int, default=10, help="proposer steps per call")
    parser.add_argument(
        "--reacher-proposer-batch", type=int, default=None, help="images per step (config: 100)"
    )
    parser.add_argument(
        "--playout-length",
        type=int,
        default=None,
        help="hexapod time points (config: 10; the proposer's horizon is cut to it)",
    )
    parser.add_argument("--preset", default="paper", help="config preset of both robots")
    parser.add_argument("--repeats", type=int, default=3, help="timed calls per measurement")
    parser.add_argument("--warmup", type=int, default=1, help="untimed calls after compiling")
    parser.add_argument(
        "--time-budget", type=float, default=60.0, help="s of timed physics calls per row (about)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="JSON file for the results")
    return parser.parse_args(argv)


def _plan(bench, args) -> list[tuple[str, int, Callable[[], dict]]]:
    """(stage, size, measurement) in the order to run them."""
    plan = []
    if "collect" in args.stages:
        plan += [("collect", b, lambda b=b: bench.collect(b)) for b in args.batch_sizes]
        if bench.robot == "reacher" and args.reacher_images:
            plan += [("images", b, lambda b=b: bench.images(b)) for b in args.batch_sizes]
    if "predictor_epoch" in args.stages:
        plan += [
            ("predictor_epoch", n, lambda n=n: bench.predictor_epoch(n)) for n in args.dataset_sizes
        ]
    if "proposer_step" in args.stages:
        plan.append(
            ("proposer_step", args.proposer_steps, lambda: bench.proposer_step(args.proposer_steps))
        )
    return plan


def main(argv: list[str] | None = None) -> dict:
    platform.configure()
    args = parse_args(argv)
    cpu = jax.default_backend() == "cpu"
    args.batch_sizes = sorted(args.batch_sizes or (CPU_BATCHES if cpu else GPU_BATCHES))
    args.dataset_sizes = sorted(args.dataset_sizes or (CPU_DATASETS if cpu else GPU_DATASETS))
    env = env_throughput.environment()
    results = {**env, "args": vars(args), "rows": [], "errors": []}
    print(f"device: {env['device']} ({env['cpu']}, {env['cpu_count']} CPUs)", flush=True)

    def record(robot: str, stage: str, size: int, measure: Callable[[], dict]) -> dict:
        print(f"{robot}: {stage} {size} ...", flush=True)
        load = os.getloadavg()[0]
        try:
            row = measure()
        except Exception as err:  # e.g. out of memory at this size: record it and go on
            row = {"error": f"{type(err).__name__}: {str(err)[:4000]}"}
        gc.collect()
        row = {"robot": robot, "stage": stage, "size": size, **row, **memory()}
        row |= {"load_before": load, "load_after": os.getloadavg()[0]}
        results["rows"].append(row)
        _print_row(row)
        results["table"] = format_table(results["rows"])
        if args.out:
            with open(args.out, "w") as f:
                json.dump(results, f, indent=2)
        return row

    for robot in args.robots:
        try:
            bench = {"hexapod": Hexapod, "reacher": Reacher}[robot](args)
        except Exception as err:
            results["errors"].append({"robot": robot, "error": f"{type(err).__name__}: {err}"})
            print(f"{robot}: FAILED {results['errors'][-1]['error']}", flush=True)
            continue
        for stage, size, measure in _plan(bench, args):
            record(robot, stage, size, measure)
            last_collect = stage == "collect" and size == args.batch_sizes[-1]
            if last_collect and robot == "hexapod" and args.full_collection:
                rows = [r for r in results["rows"] if r["robot"] == robot and r["stage"] == stage]
                rows = [r for r in rows if "error" not in r]
                if rows:
                    best = max(rows, key=lambda r: r["steps_per_s"])["size"]
                    record(robot, "collect_10k", best, functools.partial(bench.collect_10k, best))
    print(results["table"])
    if args.out:
        print(f"wrote {args.out}")
    return results


if __name__ == "__main__":
    main()
