"""The Ant's Algorithm 1 end to end (tiny, through ``runs.train``): metrics, the control space
(``mjx_affordance.Run``), and the config's checks."""

import json

import numpy as np
import pytest

from mjx_affordance import Run, registry
from mjx_affordance.algorithm import evaluate as evaluation
from mjx_affordance.algorithm import runs
from mjx_affordance.robots.ant import constants as AC
from mjx_affordance.robots.ant import metrics as ant_metrics

KEYS = (
    "max_displacement", "fold_fraction", "coverage_cells", "random_coverage_cells",
    "random10k_coverage_cells", "walk_error_median", "walk_error_p90", "physics_steps",
    "physics_steps_collection", "physics_steps_evaluation", "wall_clock_s",
)  # fmt: skip


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ant")
    config = registry.config("ant", "tiny")
    state = runs.train(config, out, show_progress=False)
    evaluation.evaluate_run(out)
    return out, config, state


def test_a_tiny_run_trains_and_reports_the_issue_metrics(tiny_run):
    out, config, _ = tiny_run
    history = json.loads((out / "history.json").read_text())
    assert history[0]["dataset_size"] == config.random_playouts
    assert history[0]["predictor_train_nll"][-1] < history[0]["predictor_train_nll"][0]
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(KEYS) <= metrics.keys()
    g = config.grid_side**2
    assert 1 <= metrics["coverage_cells"] <= g and 1 <= metrics["random_coverage_cells"] <= g
    assert metrics["random10k_coverage_cells"] >= metrics["random_coverage_cells"]
    assert metrics["reference_playouts"] == config.reference_playouts
    assert 0 <= metrics["fold_fraction"] <= 1 and metrics["max_displacement"] > 0
    assert metrics["walk_error_p90"] >= metrics["walk_error_median"] >= 0
    evaluation = (g + config.reference_playouts + config.hull_targets) * config.horizon
    assert metrics["physics_steps_evaluation"] == evaluation * AC.N_SUBSTEPS
    assert metrics["physics_steps"] == sum(
        metrics[k] for k in ("physics_steps_collection", "physics_steps_check",
                             "physics_steps_evaluation")
    )  # fmt: skip
    assert metrics["wall_clock_s"] > metrics["wall_clock_evaluate_s"] > 0
    for figure in ("outcome_grid.png", "coverage.png", "walks.png", "training_curves.png"):
        assert (out / figure).is_file()
    goals = registry.get("ant").goals
    assert {"walk_error_median", "coverage_vs_random10k"} <= goals.keys()


def test_the_control_space_through_run(tiny_run):
    out, config, _ = tiny_run
    run = Run.load(out)
    assert run.robot == "ant"
    grid = run.outcome_grid()
    g = config.grid_side**2
    assert grid.omegas.shape == (g, 2) and grid.actual.shape == grid.predicted.shape == (g, 2)
    walked = run.walk(np.asarray(grid.actual[0]))
    assert walked.path.shape == (config.horizon + 1, 2) and np.isfinite(walked.error)
    assert run.policy(grid.omegas[0]).shape == (AC.ACTION_SIZE,)
    with pytest.raises(ValueError, match="no scenes"):
        run.outcome_grid(scene=object())


def test_unique_cells_by_hand():
    # (0.5, 0.5) and (0.9, 0.1) share the cell (0, 0); (-0.1, 0) is in (-1, 0); (2, 3) alone.
    points = np.array([[0.5, 0.5], [0.9, 0.1], [-0.1, 0.0], [2.0, 3.0]])
    assert ant_metrics.unique_cells(points, 1.0) == 3


def test_the_config_refuses_what_the_ant_lacks():
    with pytest.raises(ValueError, match="dynamics must be learned for the ant"):
        registry.config("ant", "tiny", dynamics="true")
    with pytest.raises(ValueError, match="grid_dims must be 2 for the ant"):
        registry.config("ant", "tiny", grid_dims=3)
    with pytest.raises(ValueError, match="reference_playouts"):
        registry.config("ant", "tiny", reference_playouts=0)
