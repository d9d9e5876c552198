"""``mjx-affordance evaluate RUN_DIR``: metrics.json and figures of a trained run (any robot).

The robot's ``evaluate`` (``robots/<name>/metrics.py``) measures its metrics on the TRUE
simulator and draws its figures; here the run is locked and loaded, and ``metrics.json`` written
last, atomically, with the checkpoint step it evaluated.
"""

import json
import pathlib

from mjx_affordance import registry, rundir
from mjx_affordance.algorithm import runs

METRICS_NAME = "metrics.json"


def evaluate_run(out: pathlib.Path) -> dict:
    """Evaluates the latest checkpoint of a run: figures, then ``metrics.json``.

    Holds the run's lock. ``metrics.json`` is written last, atomically, with the step it
    evaluated (``checkpoint_step``): a run killed in its evaluation has no new metrics.json, and
    ``train --resume`` evaluates it.
    """
    out = pathlib.Path(out)
    with rundir.lock(out):
        loaded = runs.load_checkpoint(out)
        robot = registry.robot_of(loaded.config)
        values = robot.evaluate(out, loaded.config, loaded.stages, loaded.state, loaded.history)
        values["checkpoint_step"] = loaded.step
        rundir.write_atomic(out / METRICS_NAME, json.dumps(values, indent=2, sort_keys=True))
    return values


def evaluated_step(out: pathlib.Path) -> int | None:
    """The checkpoint step that ``out/metrics.json`` evaluated: None without one, -1 for one
    written before the step was recorded."""
    path = pathlib.Path(out) / METRICS_NAME
    if not path.is_file():
        return None
    return rundir.read_json(path).get("checkpoint_step", -1)


def add_wall_clock(values: dict, history: list[dict], stages, eval_s: float, sim) -> None:
    """Stage counts and per-stage wall-clock seconds, summed over the run's history."""
    values["stages_completed"] = len(history)
    for stage in stages:
        values[f"wall_clock_{stage}"] = float(sum(h[stage] for h in history))
    values["wall_clock_compile_s"] = float(
        sum(sum(h["compile_s"].values()) for h in history if h["compile_s"])
    )
    values["wall_clock_evaluate_s"] = eval_s - sum(sim.compile_seconds.values())
    values["wall_clock_evaluate_compile_s"] = sum(sim.compile_seconds.values())
