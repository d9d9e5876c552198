"""``mjx-affordance train ROBOT --dynamics true|hybrid``: the proposer trains through MJX,
checkpointed and resumable like the learned dynamics, and evaluated by ``evaluate``.

Tiny runs with 2 proposer updates a stage on small grids: the reacher through the true physics,
the hexapod through the hybrid (tracing an MJX gradient program takes 30-40 s on a CPU, so the
other two pairs, the same code with the other mode, are left to tests/robots/test_dynamics.py's
rollouts of every mode of both robots)."""

import json

import pytest

from mjx_affordance import checkpoint, cli, registry
from mjx_affordance.algorithm import runs

# The reacher's are notebook 03's tiny setting: the notebook loads these programs from the
# compilation cache (tests/conftest.py starts this file first).
SETTINGS = {
    "reacher": dict(cycles=0, grid_side=3, proposer_batch=1, scene_pool=4, proposer_steps=2),
    "hexapod": dict(grid_side=2, proposer_steps=2, min_cycles=2, max_cycles=2),
}


@pytest.mark.slow
@pytest.mark.parametrize("robot, dynamics", [("reacher", "true"), ("hexapod", "hybrid")])
def test_mjx_dynamics_train_resume_and_evaluate(robot, dynamics, tmp_path):
    out = tmp_path / "run"
    config = registry.config(robot, "tiny", dynamics=dynamics, **SETTINGS[robot])
    runs.train(config, out, show_progress=False, max_stages=1)  # stopped after its first stage
    assert checkpoint.steps(out) == [0]
    flags = [s for k, v in SETTINGS[robot].items() for s in ("--" + k.replace("_", "-"), str(v))]
    argv = ["train", robot, "--preset", "tiny", "--dynamics", dynamics, "--out", str(out),
            "--resume", "--no-cache", *flags]  # fmt: skip
    cli.main(argv)
    history = checkpoint.read_history(out)
    assert [h["stage"] for h in history] == list(range(len(history))) and len(history) >= 2
    for h in history:
        assert h["proposer_physics_steps"] > 0
        assert 0 <= h["proposer_skipped_updates_total"] <= 2 * (h["stage"] + 1)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["checkpoint_step"] == history[-1]["stage"]
    assert metrics["physics_steps"] > sum(h["proposer_physics_steps"] for h in history)
    assert json.loads((out / "config.json").read_text())["dynamics"] == dynamics
