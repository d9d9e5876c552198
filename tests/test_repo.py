"""The README's set-up commands and CI agree; the code passes the linter."""

import json
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```bash\n(python3 -m venv .*?)\n```", text)


def test_ci_runs_the_readme_test_command():
    commands = _readme_commands()
    assert len(commands) >= 2, commands
    install_and_run, install_and_test = commands[0], commands[1]
    assert "mjx-affordance train reacher --preset quick" in install_and_run
    assert "pytest" in install_and_test
    assert install_and_test in (ROOT / ".ci" / "run").read_text()


def test_the_code_passes_the_linter():
    """``ruff check`` and ``ruff format --check`` (pyproject.toml's settings) are clean."""
    paths = [str(ROOT / name) for name in ("src", "tests", "benchmarks", "studies", "reference")]
    for command in (["check", "--no-cache"], ["format", "--check", "--no-cache"]):
        done = subprocess.run(
            [sys.executable, "-m", "ruff", *command, *paths], capture_output=True, text=True
        )
        assert done.returncode == 0, done.stdout + done.stderr


def _gpu_results(tmp_path, env: dict, *stages: str) -> subprocess.CompletedProcess:
    """``records/gpu_results.sh tmp_path/out STAGES...`` run in ``tmp_path`` with ``env``."""
    script = str(ROOT / "records" / "gpu_results.sh")
    return subprocess.run(
        ["bash", script, str(tmp_path / "out"), *stages],
        capture_output=True, text=True, cwd=tmp_path, env=env,
    )  # fmt: skip


def test_gpu_results_script_skips_what_its_time_limit_leaves_no_room_for(tmp_path):
    """``records/gpu_results.sh`` starts no stage it has no time for; unknown stages fail."""
    env = {"PATH": "/usr/bin:/bin", "PYTHON": sys.executable, "LIMIT_S": "1"}
    done = _gpu_results(tmp_path, env, "hexapod", "rl-reacher")
    assert done.returncode == 0, done.stdout + done.stderr
    for stage in ("hexapod-train", "hexapod-export", "hexapod-walk", "rl-reacher"):
        assert f"skip {stage}:" in done.stdout
    assert not (tmp_path / "runs" / "hx").exists()
    done = _gpu_results(tmp_path, env, "nonsense")
    assert done.returncode == 2 and "unknown stage nonsense" in done.stdout


def test_gpu_results_script_does_not_evaluate_an_evaluated_run_again(tmp_path):
    """A second call of the hexapod stage resumes the run without re-evaluating it (a GPU's
    evaluation is not bitwise repeatable, and it would overwrite the run's metrics.json)."""
    fake = tmp_path / "python"
    fake.write_text('#!/bin/sh\necho "$@" >> "$CALLS"\n')
    fake.chmod(0o755)
    calls = tmp_path / "calls.log"
    env = {"PATH": "/usr/bin:/bin", "PYTHON": str(fake), "CALLS": str(calls)}

    def train_call() -> str:
        calls.write_text("")
        done = _gpu_results(tmp_path, env, "hexapod")
        assert done.returncode == 0, done.stdout + done.stderr
        (line,) = [c for c in calls.read_text().splitlines() if " train hexapod " in c]
        return line

    assert train_call().endswith("--out runs/hx --evaluate")  # no run to resume yet
    (tmp_path / "runs" / "hx").mkdir(parents=True)
    (tmp_path / "runs" / "hx" / "run.json").write_text("{}")
    assert train_call().endswith("--out runs/hx --resume --evaluate")
    (tmp_path / "runs" / "hx" / "metrics.json").write_text("{}")
    assert train_call().endswith("--resume --no-evaluate")
    # Another run directory, with config flags (a second seed, say), copied under its name.
    env.update(HEXAPOD_RUN="runs/hx-s1", HEXAPOD_ARGS="--seed 1 --fold-tolerance 0.1")
    (tmp_path / "runs" / "hx-s1").mkdir()
    (tmp_path / "runs" / "hx-s1" / "run.json").write_text("{}")
    (tmp_path / "runs" / "hx-s1" / "config.json").write_text("{}")
    line = train_call()
    assert line.endswith("--out runs/hx-s1 --resume --evaluate --seed 1 --fold-tolerance 0.1")
    assert (tmp_path / "out" / "hx-s1" / "config.json").exists()


FAKE_RL = """#!/bin/sh
# Stands in for python: "-" runs the real one; "-m mjx_affordance.cli rl ..." logs its arguments
# and writes a history.json of the action spaces named after --action-space into --out.
[ "$1" = - ] && exec "$REAL_PYTHON" "$@"
echo "$@" >> "$CALLS"
case " $* " in *" rl "*) ;; *) exit 0 ;; esac
out= spaces= prev=
for arg in "$@"; do
    [ "$prev" = --out ] && out=$arg
    [ "$prev" = --action-space ] && spaces=$arg
    prev=$arg
done
[ -n "$spaces" ] || exit 0
mkdir -p "$out"
echo "{\\"$spaces\\": [{\\"seed\\": 0}]}" > "$out/history.json"
"""


@pytest.mark.parametrize("early", [False, True])
def test_gpu_results_script_trains_the_two_action_spaces_side_by_side(tmp_path, early):
    """With RL_PARALLEL=1 an RL stage starts one process per action space, joins the raw runs'
    history to the affordance runs' and writes the metrics with a resume of both. The raw arm
    may start earlier (rl-reacher-raw), beside the training of the proposer; the RL stage's own
    raw process then waits for it and finds its runs done."""
    fake = tmp_path / "python"
    fake.write_text(FAKE_RL)
    fake.chmod(0o755)
    calls = tmp_path / "calls.log"
    env = {"PATH": "/usr/bin:/bin", "PYTHON": str(fake), "CALLS": str(calls),
           "REAL_PYTHON": sys.executable, "RL_PARALLEL": "1"}  # fmt: skip
    stages = ("rl-reacher-raw", "reacher", "rl-reacher") if early else ("rl-reacher",)
    done = _gpu_results(tmp_path, env, *stages)
    assert done.returncode == 0, done.stdout + done.stderr
    rl_calls = [c for c in calls.read_text().splitlines() if " rl reacher " in c]
    arms = [c.split("--action-space ")[-1] for c in rl_calls if "--action-space" in c]
    raw, affordance = "raw --out runs/rl-reacher-raw", "affordance --out runs/rl-reacher"
    assert sorted(arms) == [affordance] + [raw] * (2 if early else 1), rl_calls
    assert rl_calls[-1].endswith("--num-timesteps 491520 --out runs/rl-reacher")
    # --resume only where results exist (the fake writes no marker: never here)
    assert not any("--resume" in c for c in rl_calls)
    joined = json.loads((tmp_path / "out" / "rl-reacher" / "history.json").read_text())
    assert sorted(joined) == ["affordance", "raw"]
    assert (tmp_path / "out" / "rl-reacher-raw" / "history.json").exists()
