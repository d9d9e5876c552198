"""Soak: one preset trained (and evaluated) several times back to back in ONE process.

Prints a table of wall-clock seconds and resident memory after every run and writes JSON; memory
growth between the later runs is what a leak would show (the first run also pays for imports,
compiling and JAX's caches).

    python benchmarks/soak.py --robot reacher --preset quick --runs 3 --out soak.json
"""

import argparse
import json
import pathlib
import platform as host
import resource
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mjx_affordance import platform  # noqa: E402

platform.configure()

import jax  # noqa: E402

from mjx_affordance import configs  # noqa: E402
from mjx_affordance.algorithm import evaluate as evaluation  # noqa: E402
from mjx_affordance.algorithm import runs  # noqa: E402


def rss_mib() -> float:
    """Current resident set size of this process, MiB (Linux)."""
    for line in pathlib.Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", choices=sorted(configs.PRESETS), default="reacher")
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("soak.json"))
    args = parser.parse_args()
    if args.runs < 1:
        raise SystemExit(f"--runs must be >= 1, got {args.runs}")
    make = {"reacher": configs.reacher_config, "hexapod": configs.hexapod_config}[args.robot]
    config = make(args.preset)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for run in range(args.runs):
            start = time.perf_counter()
            runs.train(config, pathlib.Path(tmp) / "run", overwrite=True, show_progress=False)
            metrics = evaluation.evaluate_run(pathlib.Path(tmp) / "run")
            rows.append({
                "run": run,
                "seconds": time.perf_counter() - start,
                "rss_mib": rss_mib(),
                "max_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                "metric": metrics.get("predictor_test_mse"),
            })  # fmt: skip
            row = rows[-1]
            print(f"run {run}: {row['seconds']:.1f} s, RSS {row['rss_mib']:.0f} MiB "
                  f"(peak {row['max_rss_mib']:.0f}), predictor_test_mse {row['metric']:.4f}",
                  flush=True)  # fmt: skip
    print("| run | s | RSS MiB | peak RSS MiB | predictor_test_mse |")
    print("|---:|---:|---:|---:|---:|")
    for row in rows:
        print(f"| {row['run']} | {row['seconds']:.1f} | {row['rss_mib']:.0f} | "
              f"{row['max_rss_mib']:.0f} | {row['metric']:.4f} |")  # fmt: skip
    growth = rows[-1]["rss_mib"] - rows[min(1, len(rows) - 1)]["rss_mib"]
    print(f"RSS growth from run 1 to run {len(rows) - 1}: {growth:.0f} MiB")
    result = {
        "robot": args.robot,
        "preset": args.preset,
        "device": str(jax.devices()[0]),
        "host": host.processor() or host.machine(),
        "versions": {"jax": jax.__version__, "python": host.python_version()},
        "runs": rows,
        "rss_growth_after_first_mib": growth,
    }
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
