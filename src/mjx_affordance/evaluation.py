"""``mjx-affordance evaluate RUN_DIR``: metrics.json and figures of a trained run."""

import json
import pathlib
import time

import numpy as np

from mjx_affordance import data, metrics, pipeline, rundir, viz

METRICS_NAME = "metrics.json"


def evaluate_run(out: pathlib.Path) -> dict:
    """Evaluates the latest checkpoint of a run (either robot): figures, then ``metrics.json``.

    Holds the run's lock. ``metrics.json`` is written last, atomically, with the step it
    evaluated (``checkpoint_step``): a run killed in its evaluation has no new metrics.json, and
    ``train --resume`` evaluates it.
    """
    out = pathlib.Path(out)
    with rundir.lock(out):
        loaded = pipeline.load_checkpoint(out)
        evaluate = _evaluate_hexapod if loaded.config.robot == "hexapod" else _evaluate_reacher
        values = evaluate(out, loaded.config, loaded.experiment, loaded.state, loaded.history)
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


def _evaluate_reacher(out: pathlib.Path, config, experiment, state, history) -> dict:
    model = experiment.model
    sim = data.make_reacher_simulator(config)
    start = time.perf_counter()
    values, arrays = metrics.evaluate_reacher(config, model, state["params"], sim)
    eval_s = time.perf_counter() - start
    values["predictor_test_mse"] = history[-1]["predictor_test_mse"]
    values["final_proposer_spread"] = history[-1]["proposer_spread"][-1]
    _add_wall_clock(values, history, ("collect_s", "predictor_s", "proposer_s"), eval_s, sim)
    values["evaluation_sim"] = type(sim).__name__  # which physics backend measured the outcomes
    side = config.grid_side
    viz.plot_outcome_grid(
        arrays["aware_tips"][0], side, out / "outcome_grid_free.png",
        predicted=arrays["predicted_tips"][0], title="obstacle-free scene: tips, top view",
    )  # fmt: skip
    scenes = arrays["scenes"]
    viz.plot_aware_vs_blind(
        arrays["aware_tips"][1:], arrays["blind_tips"][1:],
        (np.asarray(scenes.mocap_pos[1:]), np.asarray(scenes.active[1:])), side,
        out / "aware_vs_blind.png",
    )  # fmt: skip
    curves = {"proposer spread": [], "predictor train MSE": []}
    for h in history:
        curves["proposer spread"] += h["proposer_spread"]
        curves["predictor train MSE"] += h["predictor_train_mse"]
    viz.plot_curves(curves, out / "training_curves.png", xlabel="proposer chunks / epochs")
    return values


def _add_wall_clock(values: dict, history: list[dict], stages, eval_s: float, sim) -> None:
    """Stage counts and per-stage wall-clock seconds, summed over the run's history."""
    values["stages_completed"] = len(history)
    for stage in stages:
        values[f"wall_clock_{stage}"] = float(sum(h[stage] for h in history))
    values["wall_clock_compile_s"] = float(
        sum(sum(h["compile_s"].values()) for h in history if h["compile_s"])
    )
    values["wall_clock_evaluate_s"] = eval_s - sum(sim.compile_seconds.values())
    values["wall_clock_evaluate_compile_s"] = sum(sim.compile_seconds.values())


def _evaluate_hexapod(out: pathlib.Path, config, experiment, state, history) -> dict:
    from mjx_affordance import hexapod_sim

    model = experiment.model
    sim = hexapod_sim.make_simulator(config, model.nets.proposer.apply, model.grid)
    start = time.perf_counter()
    values, arrays = metrics.evaluate_hexapod(config, model, state["params"], sim)
    eval_s = time.perf_counter() - start
    last = history[-1]
    for name in ("predictor_test_mse", "agreement", "regulariser_on"):
        values[name] = last.get(name)
    values["final_predicted_min_spacing"] = last["proposer_min_spacing"][-1]
    values["cycles"] = len(history)
    values["agreed"] = config.agreed(last)
    stages = ("collect_s", "predictor_s", "proposer_s", "agreement_s")
    _add_wall_clock(values, history, stages, eval_s, sim)
    side = config.grid_side
    viz.plot_hexapod_grid(
        arrays["actual"], arrays["predicted"], side, arrays["trajectory"], out / "outcome_grid.png",
        title=f"{side} x {side} gaits, {config.horizon} time points",
    )  # fmt: skip
    viz.plot_walks(
        arrays["walk_path"], arrays["targets"], arrays["actual"], side, out / "walks.png"
    )
    viz.hexapod_gaits_video(arrays["qpos"], out / "gaits.gif")
    curves = {"predicted min spacing": [], "predictor train MSE": []}
    for h in history:
        curves["predicted min spacing"] += h["proposer_min_spacing"]
        curves["predictor train MSE"] += h["predictor_train_mse"]
    viz.plot_curves(curves, out / "training_curves.png", xlabel="proposer chunks / epochs")
    return values
