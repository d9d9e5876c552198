"""``mjx-affordance seeds RUN...``: the seeds of a robot side by side, goals judged on the median
and on every run (synthetic run directories: nothing is trained)."""

import json

import pytest

from mjx_affordance import cli, registry


def _run(tmp_path, name, seed, **metrics):
    run = tmp_path / name
    run.mkdir()
    (run / "config.json").write_text(registry.config("hexapod", "tiny", seed=seed).to_json())
    (run / "metrics.json").write_text(json.dumps({"checkpoint_step": 3, **metrics}))
    return run


def test_median_spread_and_goals_on_every_run(tmp_path, capsys):
    runs = [
        _run(tmp_path, f"hx-{seed}", seed, max_displacement=d, fold_fraction=0.0, only_here=1.0)
        for seed, d in [(0, 20.0), (1, 14.0), (2, 16.0)]
    ]  # fmt: skip
    runs[0].joinpath("metrics.json").write_text(
        json.dumps({"max_displacement": 20.0, "fold_fraction": 0.0, "note": "text"})
    )
    cli.main(["seeds", *map(str, runs), "--out", str(tmp_path / "out/seeds.json")])
    summary = json.loads((tmp_path / "out/seeds.json").read_text())
    assert summary["runs"] == 3 and summary["robot"] == "hexapod"
    assert summary["median"]["max_displacement"] == 16.0
    assert summary["spread"]["max_displacement"] == 6.0
    assert "only_here" not in summary["median"] and "note" not in summary["median"]
    assert [summary["seeds"][f"hx-{s}"]["seed"] for s in range(3)] == [0, 1, 2]
    text = capsys.readouterr().out
    assert "max_displacement" in text and "not met (2 of 3 runs, the median meets it)" in text
    assert "fold_fraction" in text and "met on the median and every run" in text


def test_a_run_without_metrics_or_of_another_robot_is_refused(tmp_path, capsys):
    good = _run(tmp_path, "a", 0, max_displacement=1.0)
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit):
        cli.main(["seeds", str(good), str(tmp_path / "empty")])
    assert "empty has no metrics.json" in capsys.readouterr().err
    other = tmp_path / "r"
    other.mkdir()
    (other / "config.json").write_text(registry.config("reacher", "tiny").to_json())
    (other / "metrics.json").write_text("{}")
    with pytest.raises(SystemExit):
        cli.main(["seeds", str(good), str(other)])
    assert "runs of several robots" in capsys.readouterr().err
