"""The ablation sweep (ablation/): bad settings fail before any compile, the summaries, and a
killed sweep keeps its finished runs and resumes the others (runs stood in for by a fake; the
learned-versus-true notebook runs real ones)."""

import dataclasses
import json

import numpy as np
import pytest

from mjx_affordance import ablation, registry, rundir
from mjx_affordance.ablation import results, sweep

BASE = registry.config("reacher", "tiny")


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"modes": ("learned", "adjoint")}, "unknown mode 'adjoint'"),
        ({"modes": ()}, "at least one"),
        ({"modes": ("true", "true")}, "must not repeat"),
        ({"seeds": 0}, "seeds must be an integer >= 1"),
        ({"first_seed": -1}, "first_seed must be an integer >= 0"),
    ],
)
def test_bad_settings_fail_with_the_field_name(fields, message):
    with pytest.raises(ValueError, match=message):
        ablation.AblationConfig(BASE, **fields).validate()


def test_every_run_is_the_base_config_with_its_mode_and_seed():
    config = ablation.AblationConfig(BASE, ("learned", "hybrid"), seeds=2, first_seed=3)
    assert config.seed_ids == [3, 4]
    run = config.run_config("hybrid", 4)
    assert run == dataclasses.replace(BASE, dynamics="hybrid", seed=4)
    assert json.loads(json.dumps(config.to_dict()))["base"]["robot"] == "reacher"


def test_summaries_mean_and_sample_std():
    # Seeds 2 and 4: mean 3, sample std sqrt(((2-3)^2 + (4-3)^2) / (2 - 1)) = sqrt(2).
    np.testing.assert_allclose(results.mean_std([2.0, 4.0])["std"], np.sqrt(2.0))
    assert results.mean_std([5.0]) == {"mean": 5.0, "std": 0.0, "per_seed": [5.0]}
    per_mode = {
        "learned": [{"a": 1.0, "b": True, "c": "x", "d": 1}, {"a": 3.0, "b": False, "d": 2}],
        "true": [{"a": 5.0}, {"a": 7.0}],
    }
    summary = results.summarise(per_mode)
    assert set(summary["learned"]) == {"a", "d"}  # numbers of every run; no bools or text
    assert summary["true"]["a"]["mean"] == 6.0
    table = results.table({"summary_keys": ["a"], "per_mode": summary})
    assert table.splitlines()[0] == "| mode | a |" and "| true | 6 ± 1.4 |" in table


def _fake_runs(monkeypatch, trained: list):
    """Each (mode, seed) run "trained" instantly: its metrics are made of its seed and mode."""

    def fake(config, directory, show_progress):
        trained.append((config.dynamics, config.seed))
        directory.mkdir(parents=True, exist_ok=True)
        rundir.write_marker(directory, "train")
        spacing = config.seed + (1.0 if config.dynamics == "learned" else 0.5)
        return {"free_min_spacing": spacing, "physics_steps": 100 * (config.seed + 1),
                "wall_clock_s": 1.0}  # fmt: skip

    monkeypatch.setattr(sweep, "_train_and_evaluate", fake)


def test_a_killed_sweep_keeps_its_finished_runs_and_resumes(tmp_path, monkeypatch):
    trained = []
    _fake_runs(monkeypatch, trained)
    config = ablation.AblationConfig(BASE, ("learned", "hybrid"), seeds=2)
    out = tmp_path / "out"

    def killed(line):
        if "seed 1" in line:
            raise KeyboardInterrupt  # the kill, after the first seed's runs

    with pytest.raises(KeyboardInterrupt):
        ablation.run(config, out, progress=killed)
    assert trained == [("learned", 0), ("hybrid", 0), ("learned", 1)]
    with pytest.raises(FileExistsError, match="--resume"):
        ablation.run(config, out, progress=str)
    other = dataclasses.replace(config, base=dataclasses.replace(BASE, proposer_steps=300))
    with pytest.raises(ValueError, match=r"another base config \(\['proposer_steps'\]"):
        ablation.run(other, out, progress=str, resume=True)
    summary = ablation.run(config, out, progress=str, resume=True)
    assert summary["per_mode"]["learned"]["free_min_spacing"]["per_seed"] == [1.0, 2.0]
    assert summary["per_mode"]["hybrid"]["physics_steps"]["mean"] == 150.0
    assert summary["runs"]["hybrid"][1].endswith("runs/hybrid-seed1")
    assert (out / "spread_vs_physics_steps.png").stat().st_size > 1000
    assert json.loads((out / "config.json").read_text())["seeds"] == [0, 1]
    # --overwrite deletes the sweep's own files only.
    (out / "notes.txt").write_text("mine")
    with pytest.raises(KeyboardInterrupt):
        ablation.run(config, out, progress=killed, overwrite=True)
    assert not (out / "metrics.json").exists() and (out / "notes.txt").read_text() == "mine"
