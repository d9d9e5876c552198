"""What a PPO run costs besides stepping: wall-clock per run of a tiny ``rl`` config, seed by seed.

At the tiny preset a run steps for well under a second, so its wall-clock is tracing, compiling
and evaluating. Each run is timed in one process with a fresh persistent compilation cache (the
first run compiles, the later ones find its programs), and the physics function's traces are
counted (a trace is a call of ``simulate_action`` while jax builds a program).

    python benchmarks/rl_overhead.py --robot reacher --sim-backend mjx --seeds 3 --out OUT.json

Prints a table and writes JSON.
"""

import argparse
import collections
import functools
import json
import os
import pathlib
import sys
import tempfile
import time

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")  # before jax starts


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--robot", choices=("reacher", "hexapod"), default="reacher")
    parser.add_argument("--sim-backend", choices=("mjx", "mujoco"), default="mjx")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", type=pathlib.Path)
    args = parser.parse_args(argv)

    from mjx_affordance import platform, rl
    from mjx_affordance.robots.hexapod import env as hexapod
    from mjx_affordance.robots.reacher import env as reacher

    cache = tempfile.mkdtemp(prefix="rl-overhead-cache-")
    platform.configure(compilation_cache=cache)
    module = reacher if args.robot == "reacher" else hexapod
    traces = collections.Counter()
    simulate = module.simulate_action

    @functools.wraps(simulate)
    def counted(*a, **k):
        traces["simulate_action"] += 1
        return simulate(*a, **k)

    module.simulate_action = counted
    config = rl.rl_config(
        args.robot, "tiny", action_spaces=("raw",), num_seeds=args.seeds,
        sim_backend=args.sim_backend,
    )  # fmt: skip
    runs, train_seed = [], rl.train_seed

    def counted_run(*a, **k):  # the run's own wall-clock (rl.train_seed), with its traces
        before = traces["simulate_action"]
        result = train_seed(*a, **k)
        runs.append({
            "seed": result["seed"], "wall_clock_s": result["wall_clock_s"],
            "traces": traces["simulate_action"] - before, "final_return": result["return"][-1],
        })  # fmt: skip
        return result

    rl.train_seed = counted_run
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as out:
        rl.run(config, pathlib.Path(out))
    import jax

    result = {
        "robot": args.robot, "sim_backend": args.sim_backend, "preset": "tiny",
        "device": jax.devices()[0].device_kind, "jax": jax.__version__,
        "env_steps_per_run": config.num_timesteps, "runs": runs,
        "total_s": time.perf_counter() - start,
    }  # fmt: skip
    print(f"| seed | wall-clock s | physics traces | final return |  ({args.robot}, "
          f"{args.sim_backend}, {result['device']})")  # fmt: skip
    print("|---:|---:|---:|---:|")
    for run in runs:
        print(f"| {run['seed']} | {run['wall_clock_s']:.1f} | {run['traces']} | "
              f"{run['final_return']:.4f} |")  # fmt: skip
    print(f"total {result['total_s']:.1f} s")
    if args.out:
        args.out.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
