"""Reacher Algorithm 1 end to end (tiny), checkpoints, resume, config validation, evaluation."""

import dataclasses
import json
import shutil

import jax
import numpy as np
import pytest

from mjx_affordance import checkpoint, cli, registry
from mjx_affordance.algorithm import evaluate as evaluation
from mjx_affordance.algorithm import runs
from mjx_affordance.robots.reacher import config as reacher_config
from mjx_affordance.robots.reacher import metrics as reacher_metrics
from mjx_affordance.robots.reacher import sim as reacher_sim


def tiny_config(**overrides) -> reacher_config.ReacherConfig:
    return registry.config("reacher", "tiny", **overrides)


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    state = runs.train(tiny_config(), out, show_progress=False)
    return out, state


def test_tiny_run_increases_spread(full_run):
    out, _ = full_run
    history = json.loads((out / "history.json").read_text())
    assert [h["stage"] for h in history] == [0, 1, 2]
    assert history[0]["dataset_size"] == 200 and history[1]["dataset_size"] == 300
    spread = history[0]["proposer_spread"]
    assert spread[-1] > 2 * spread[0], spread  # predicted min squared tip distance grows
    assert history[-1]["predictor_test_mse"] < history[0]["predictor_train_mse"][0]


def test_true_simulator_spread_beats_untrained_proposer(full_run):
    out, state = full_run
    config, stages, restored = runs.load_run(out)
    model = stages.model
    sim = reacher_sim.Simulator("mjx", config.collect_batch)
    trained, _ = reacher_metrics.evaluate_reacher(config, model, restored["params"], sim)
    untrained_params = {
        **restored["params"],
        "proposer": stages.initial_state()["params"]["proposer"],
    }
    untrained, _ = reacher_metrics.evaluate_reacher(config, model, untrained_params, sim)
    assert trained["free_nn_spacing"] > untrained["free_nn_spacing"]
    assert 0 <= trained["free_coverage"] <= 1 and 0 <= trained["aware_fold_fraction"] <= 1


def test_checkpoint_round_trip(full_run):
    out, state = full_run
    _, _, restored = runs.load_run(out)
    leaves = jax.tree.leaves(state["params"])
    for a, b in zip(leaves, jax.tree.leaves(restored["params"]), strict=True):
        np.testing.assert_array_equal(a, b)
    assert int(restored["dataset"].size) == 300


def test_export_keeps_the_parameters_only_and_cannot_be_trained(full_run, tmp_path):
    out, state = full_run
    info = runs.export_run(out, tmp_path / "export")
    assert info["step"] == 2 and info["checkpoint_bytes"] < info["checkpoint_bytes_source"]
    assert (tmp_path / "export" / "history.json").read_text() == (out / "history.json").read_text()
    _, _, exported = runs.load_run(tmp_path / "export")
    for a, b in zip(jax.tree.leaves(state["params"]), jax.tree.leaves(exported["params"]),
                    strict=True):  # fmt: skip
        np.testing.assert_array_equal(a, b)
    assert int(exported["dataset"].size) == 0
    fresh = jax.tree.leaves(exported["proposer_opt"])
    assert not any(np.any(np.asarray(x)) for x in fresh if np.asarray(x).dtype.kind == "f")
    with pytest.raises(ValueError, match="exported run"):
        runs.train(tiny_config(), tmp_path / "export", resume=True)
    with pytest.raises(FileExistsError, match="not empty"):
        runs.export_run(out, tmp_path / "export")


def test_resume_after_interruption_matches_uninterrupted(full_run, tmp_path):
    reference_out, reference = full_run
    out = tmp_path / "resumed"
    runs.train(tiny_config(), out, show_progress=False, max_stages=2)
    assert len(json.loads((out / "history.json").read_text())) == 2
    resumed = runs.train(tiny_config(), out, resume=True, show_progress=False)
    for a, b in zip(jax.tree.leaves(reference["params"]), jax.tree.leaves(resumed["params"]),
                    strict=True):  # fmt: skip
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert len(json.loads((out / "history.json").read_text())) == 3


def test_train_resume_of_a_finished_run_keeps_its_metrics(full_run, tmp_path, monkeypatch, capsys):
    out = tmp_path / "finished"
    shutil.copytree(full_run[0], out)
    (out / "metrics.json").write_text('{"kept": 1}')
    evaluated = []
    monkeypatch.setattr(cli, "_evaluate", lambda args: evaluated.append(args.run_dir))
    argv = ["train", "reacher", "--preset", "tiny", "--out", str(out), "--resume", "--no-cache"]
    cli.main(argv)
    assert evaluated == [] and "not evaluated again" in capsys.readouterr().out
    assert json.loads((out / "metrics.json").read_text()) == {"kept": 1}
    (out / "metrics.json").unlink()  # killed in its evaluation: the resume evaluates
    cli.main(argv)
    assert evaluated == [out]


def test_existing_run_dir_is_protected(full_run):
    out, _ = full_run
    before = (out / "history.json").read_text()
    with pytest.raises(FileExistsError, match="--resume"):
        runs.train(tiny_config(), out, show_progress=False)
    with pytest.raises(ValueError, match="different configuration"):
        runs.train(tiny_config(seed=5), out, resume=True, show_progress=False)
    assert (out / "history.json").read_text() == before


def test_resume_accepts_a_config_saved_before_a_field_was_added(tmp_path):
    config = registry.config("hexapod", "tiny")
    defaults = {f.name: f.default for f in dataclasses.fields(config)}
    saved = json.loads(config.to_json())
    del saved["omega_switch_prob"]  # a run started before the field existed
    (tmp_path / "config.json").write_text(json.dumps(saved))
    checkpoint.write_or_check_config(
        tmp_path, config.to_json(), resume=True, defaults=defaults
    )  # the field at its default: the same run
    assert json.loads((tmp_path / "config.json").read_text()) == json.loads(config.to_json())
    (tmp_path / "config.json").write_text(json.dumps(saved))
    changed = dataclasses.replace(config, omega_switch_prob=0.5)
    with pytest.raises(ValueError, match=r"different configuration .*\['omega_switch_prob'\]"):
        checkpoint.write_or_check_config(
            tmp_path, changed.to_json(), resume=True, defaults=defaults
        )


def test_evaluate_writes_metrics_and_figures(full_run):
    out, _ = full_run
    values = evaluation.evaluate_run(out)
    saved = json.loads((out / "metrics.json").read_text())
    for key in (
        "predictor_test_mse", "reach_error_rel_median_free", "aware_min_spacing",
        "blind_min_spacing", "aware_coverage", "blind_coverage", "free_fold_fraction",
        "wall_clock_collect_s", "wall_clock_predictor_s", "wall_clock_proposer_s",
        "policy_reach_error_median_free", "policy_reach_error_rel_median_obstacles",
        "policy_reach_error_median_free_lookup", "policy_reach_error_rel_median_obstacles_lookup",
    ):  # fmt: skip
        assert np.isfinite(saved[key]), key
    assert saved["lookup_side"] == 4 * tiny_config().grid_side - 3
    assert saved == json.loads(json.dumps(values))
    config, _, _ = runs.load_run(out)  # free targets, then at least one per obstacle scene
    per_scene = max(1, config.eval_policy_targets // config.eval_scenes)
    expected = config.eval_policy_targets + per_scene * config.eval_scenes
    assert saved["policy_reach_targets"] == expected
    assert 0 < saved["reach_radius_median"] < 8
    for name in ("outcome_grid_free.png", "aware_vs_blind.png", "training_curves.png"):
        assert (out / name).stat().st_size > 1000


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("grid_side", 1, "grid_side must be an integer >= 2"),
        ("random_samples", 0, "random_samples must be an integer >= 1"),
        ("predictor_lr", 0.0, "predictor_lr must be > 0"),
        ("proposer_lr", -1.0, "proposer_lr must be > 0"),
        ("cycles", -1, "cycles must be an integer >= 0"),
        ("dropout", 1.0, "dropout must be in"),
        ("spread_objective", "max", "spread_objective must be one of"),
        ("proposer_batch", 100_000, "too large for memory"),
        ("test_size", 10_000, "test_size"),
    ],
)
def test_bad_config_values_fail_with_the_field_name(field, value, message):
    with pytest.raises(ValueError, match=message):
        tiny_config(**{field: value})


def test_unknown_preset_and_field():
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        registry.config("reacher", "fast")
    with pytest.raises(ValueError, match="unknown ReacherConfig fields"):
        registry.config("reacher", "quick", grid=3)
