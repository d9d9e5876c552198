"""``mjx-affordance evaluate RUN_DIR``: metrics.json and figures of a trained run."""

import json
import pathlib
import time

import numpy as np

from mjx_affordance import checkpoint, data, metrics, pipeline, viz


def evaluate_run(out: pathlib.Path) -> dict:
    """Evaluates the latest checkpoint of a reacher run; writes ``metrics.json`` and PNGs."""
    out = pathlib.Path(out)
    config, model, state = pipeline.load_reacher_run(out)
    sim = data.make_reacher_simulator(config)
    start = time.perf_counter()
    values, arrays = metrics.evaluate_reacher(config, model, state["params"], sim)
    eval_s = time.perf_counter() - start
    history = checkpoint.read_history(out)
    values["predictor_test_mse"] = history[-1]["predictor_test_mse"]
    values["final_proposer_spread"] = history[-1]["proposer_spread"][-1]
    values["stages_completed"] = len(history)
    for stage in ("collect_s", "predictor_s", "proposer_s"):
        values[f"wall_clock_{stage}"] = float(sum(h[stage] for h in history))
    values["wall_clock_compile_s"] = float(
        sum(sum(h["compile_s"].values()) for h in history if h["compile_s"])
    )
    values["wall_clock_evaluate_s"] = eval_s - sum(sim.compile_seconds.values())
    values["wall_clock_evaluate_compile_s"] = sum(sim.compile_seconds.values())
    values["evaluation_sim"] = type(sim).__name__  # which physics backend measured the outcomes
    checkpoint.write_atomic(out / "metrics.json", json.dumps(values, indent=2, sort_keys=True))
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
