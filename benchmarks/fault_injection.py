"""Fault injection: SIGKILL training runs at random moments, resume each, compare with a clean run.

For each robot, one uninterrupted ``mjx-affordance train ROBOT --preset PRESET`` (training and
evaluation) is the baseline. Then runs of the same command are killed over and over, each time
resumed with ``--resume``, until ``--kills`` kills have landed; a run that finishes is compared
with the baseline and the next kill starts a new run. Kills alternate between a random moment of
the process's life (uniform over the baseline's wall-clock: imports, compiling, stages, saves,
evaluation) and the moment a checkpoint save is under way (its temporary step folder exists).

After every kill the run directory is checked: the latest complete checkpoint loads, its
history is stage for stage the baseline's (timings aside), and no complete checkpoint that was
there before the kill is gone (except the one Orbax deletes when a newer step replaces it:
``checkpoint_keep``). Prints kills tried, runs identical to the baseline and checkpoints lost;
writes JSON.

    python benchmarks/fault_injection.py --robots reacher hexapod --kills 10 --out faults.json
"""

import argparse
import json
import os
import pathlib
import platform as host
import random
import signal
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from mjx_affordance import platform  # noqa: E402

platform.configure()

from mjx_affordance import checkpoint, rundir  # noqa: E402
from mjx_affordance.algorithm import runs  # noqa: E402

_TIMINGS = ("compile_s", "collect_s", "predictor_s", "proposer_s", "agreement_s")


def _comparable(values):
    """Metrics or history entries without their wall-clock numbers (which differ run to run)."""
    if isinstance(values, list):
        return [_comparable(v) for v in values]
    return {k: v for k, v in values.items() if k not in _TIMINGS and "wall_clock" not in k}


def _command(robot: str, preset: str, out: pathlib.Path) -> list[str]:
    resume = ["--resume"] if rundir.kind(out) else []
    return [sys.executable, "-m", "mjx_affordance.cli", "train", robot, "--preset", preset,
            "--out", str(out), *resume]  # fmt: skip


_ENV = {**os.environ, "PYTHONPATH": str(ROOT / "src")}


def _result(out: pathlib.Path) -> dict:
    return {
        "metrics": _comparable(rundir.read_json(out / "metrics.json")),
        "history": _comparable(checkpoint.read_history(out)),
    }


def _in_save(out: pathlib.Path) -> bool:
    root = out / "checkpoints"
    return root.is_dir() and any("orbax-checkpoint-tmp" in p.name for p in root.iterdir())


def _kill_once(proc: subprocess.Popen, out: pathlib.Path, mode: str, delay: float) -> bool:
    """Kills ``proc`` after ``delay`` s ("random") or once a save is under way ("save"); False
    if it finished first."""
    deadline = time.monotonic() + (delay if mode == "random" else 3600)
    while proc.poll() is None and time.monotonic() < deadline:
        if mode == "save" and _in_save(out):
            break
        time.sleep(0.002)
    if proc.poll() is not None:
        return False
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    return True


def _lost(before: list[int], after: list[int], keep: int) -> list[int]:
    """Complete steps of ``before`` missing from ``after`` that no rotation explains."""
    newest = sorted(after)[-keep:]
    return [s for s in before if s not in after and (not newest or s >= newest[0])]


def _check_consistent(out: pathlib.Path, baseline_history: list) -> bool:
    if not checkpoint.steps(out):
        return True
    loaded = runs.load_checkpoint(out)
    n = loaded.step + 1
    return len(loaded.history) == n and _comparable(loaded.history) == baseline_history[:n]


def fault_robot(robot: str, preset: str, kills: int, rng: random.Random, tmp: pathlib.Path):
    base = tmp / f"{robot}-baseline"
    start = time.perf_counter()
    subprocess.run(_command(robot, preset, base), env=_ENV, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    baseline_s = time.perf_counter() - start
    baseline = _result(base)
    keep = rundir.read_json(base / "config.json")["checkpoint_keep"]
    print(f"{robot}: baseline {baseline_s:.0f} s", flush=True)
    log, finished, tried, run_index = [], [], 0, 0
    out = tmp / f"{robot}-killed-{run_index}"
    while tried < kills:
        mode = ("random", "save")[tried % 2]
        delay = rng.uniform(0.0, baseline_s)
        before = checkpoint.steps(out)
        errors = tmp / "stderr.log"  # a file, not a pipe: a full pipe would stall the run
        with open(errors, "w") as stderr:
            proc = subprocess.Popen(
                _command(robot, preset, out), env=_ENV, stdout=subprocess.DEVNULL, stderr=stderr
            )
            killed = _kill_once(proc, out, mode, delay)
        if not killed:
            if proc.returncode != 0:
                raise SystemExit(f"{robot}: a resumed run failed:\n{errors.read_text()[-3000:]}")
            identical = _result(out) == baseline
            finished.append({"dir": out.name, "identical": identical})
            print(f"{robot}: run {run_index} finished, identical to the baseline: {identical}",
                  flush=True)  # fmt: skip
            run_index += 1
            out = tmp / f"{robot}-killed-{run_index}"
            continue
        tried += 1
        after = checkpoint.steps(out)
        entry = {
            "mode": mode, "delay_s": round(delay, 2) if mode == "random" else None,
            "steps_before": before, "steps_after": after, "lost": _lost(before, after, keep),
            "consistent": _check_consistent(out, baseline["history"]),
        }  # fmt: skip
        log.append(entry)
        print(f"{robot}: kill {tried} ({mode}): steps {before} -> {after}, lost {entry['lost']}, "
              f"consistent {entry['consistent']}", flush=True)  # fmt: skip
    # The last killed run, resumed to the end.
    done = subprocess.run(_command(robot, preset, out), env=_ENV,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)  # fmt: skip
    if done.returncode != 0:
        raise SystemExit(f"{robot}: the last resume failed:\n{done.stderr[-3000:]}")
    finished.append({"dir": out.name, "identical": _result(out) == baseline})
    return {"baseline_s": baseline_s, "kills": log, "runs": finished}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=["reacher", "hexapod"])
    parser.add_argument("--preset", default="quick")
    parser.add_argument("--kills", type=int, default=10, help="kills per robot")
    parser.add_argument("--seed", type=int, default=0, help="of the kill times")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("faults.json"))
    args = parser.parse_args()
    rng = random.Random(args.seed)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for robot in args.robots:
            results[robot] = fault_robot(robot, args.preset, args.kills, rng, pathlib.Path(tmp))
    print("| robot | kills tried | in a save / at random | runs identical to the baseline | "
          "checkpoints lost | histories consistent after a kill |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|")
    for robot, r in results.items():
        kills = r["kills"]
        saves = sum(k["mode"] == "save" for k in kills)
        identical = sum(run["identical"] for run in r["runs"])
        lost = sum(len(k["lost"]) for k in kills)
        consistent = sum(k["consistent"] for k in kills)
        runs = len(r["runs"])
        print(f"| {robot} | {len(kills)} | {saves} / {len(kills) - saves} | "
              f"{identical} of {runs} | {lost} | {consistent} of {len(kills)} |")  # fmt: skip
    import jax

    args.out.write_text(json.dumps({
        "preset": args.preset, "seed": args.seed, "device": str(jax.devices()[0]),
        "host": host.processor() or host.machine(), "cores": os.cpu_count(),
        "versions": platform.versions(), "robots": results,
    }, indent=2))  # fmt: skip
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
