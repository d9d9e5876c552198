"""Run directories never lose data: the marker, --overwrite, --resume, the lock, one-line errors.

Everything here fails before anything is compiled (pure Python and the CLI's checks)."""

import errno
import json
import math
import os
import pathlib
import subprocess
import sys
import textwrap
import time

import pytest

from mjx_affordance import checkpoint, cli, gradients, registry, rundir
from mjx_affordance.algorithm import loop, runs
from mjx_affordance.robots.hexapod import config as hexapod_config
from mjx_affordance.robots.reacher import config as reacher_config


def _files(out: pathlib.Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def _cli_error(capsys, argv: list[str]) -> str:
    """The one line ``mjx-affordance ARGV`` prints when it exits with code 2."""
    with pytest.raises(SystemExit) as exit_info:
        cli.main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mjx-affordance: error: "), err
    return err[0]


def _train(out, *flags) -> list[str]:
    return ["train", "reacher", "--preset", "tiny", "--out", str(out), "--no-cache", *flags]


def _fake_run(out: pathlib.Path, kind: str = "train") -> pathlib.Path:
    """A directory the package would have written (a marker, a config and a checkpoint folder)."""
    (out / "checkpoints" / "0").mkdir(parents=True)
    (out / "config.json").write_text(registry.config("reacher", "tiny").to_json())
    (out / "history.json").write_text("[]")
    rundir.write_marker(out, kind)
    return out


@pytest.fixture
def no_training(monkeypatch):
    """Fails the test if the CLI gets as far as compiling or training (the run directory's
    checks, its lock and its marker come first)."""

    def refuse(*args, **kwargs):
        raise AssertionError("trained")

    monkeypatch.setattr(loop, "_run_stages", refuse)


def test_overwrite_refuses_a_directory_the_package_did_not_write(tmp_path, capsys, no_training):
    thesis = tmp_path / "thesis"
    (thesis / "src").mkdir(parents=True)
    (thesis / "config.json").write_text('{"robot": "reacher"}')  # not a run: no marker
    (thesis / "src" / "thesis.tex").write_text("\\chapter{}")
    (thesis / "results.csv").write_text("a,b\n1,2\n")
    before = _files(thesis)
    line = _cli_error(capsys, _train(thesis, "--overwrite"))
    assert str(thesis) in line and "not written by mjx_affordance" in line
    assert _files(thesis) == before and sorted(p.name for p in thesis.iterdir()) == [
        "config.json", "results.csv", "src",
    ]  # fmt: skip


def test_overwrite_deletes_only_the_files_the_package_wrote(tmp_path):
    out = _fake_run(tmp_path / "run")
    (out / "metrics.json").write_text("{}")
    (out / "notes.txt").write_text("mine")
    (out / "mine").mkdir()
    (out / "mine" / "data.npy").write_bytes(b"x")
    rundir.prepare(out, "train", resume=False, overwrite=True)
    assert sorted(p.name for p in out.iterdir()) == ["mine", "notes.txt", "run.json"]
    assert (out / "notes.txt").read_text() == "mine"


def test_resume_and_overwrite_together_are_refused(tmp_path, capsys, no_training):
    out = _fake_run(tmp_path / "run")
    before = _files(out)
    line = _cli_error(capsys, _train(out, "--resume", "--overwrite"))
    assert "--resume and --overwrite" in line
    assert _files(out) == before


def test_resume_of_a_directory_without_a_run_is_refused(tmp_path, capsys, no_training):
    line = _cli_error(capsys, _train(tmp_path / "typo", "--resume"))
    assert f"{tmp_path / 'typo'} holds no training run to resume" in line
    assert not (tmp_path / "typo").exists()
    (tmp_path / "empty").mkdir()
    assert "holds no training run to resume" in _cli_error(
        capsys, _train(tmp_path / "empty", "--resume")
    )


def test_other_kinds_of_directory_are_refused(tmp_path, capsys, no_training):
    ablation = _fake_run(tmp_path / "ablation", kind="ablation")
    before = _files(ablation)
    for flags in ((), ("--resume",), ("--overwrite",)):
        line = _cli_error(capsys, _train(ablation, *flags))
        assert "holds ablation results, not a training run" in line
    assert _files(ablation) == before


def test_rl_refuses_an_out_in_its_run_and_ablate_a_run_as_out(tmp_path, capsys):
    run = _fake_run(tmp_path / "run")
    before = _files(run)
    for out in (run, run / "sub"):
        line = _cli_error(
            capsys, ["rl", "reacher", "--run", str(run), "--out", str(out), "--overwrite",
                     "--preset", "tiny", "--no-cache"],
        )  # fmt: skip
        assert f"--out {out} is" in line and f"--run {run}" in line
    for flags in ((), ("--resume",), ("--overwrite",)):
        argv = ["ablate", "reacher", "--out", str(run), "--no-cache", *flags]
        assert "holds a training run, not ablation results" in _cli_error(capsys, argv)
    assert _files(run) == before


def test_out_that_is_a_file_fails_in_one_line(tmp_path, capsys, no_training):
    path = tmp_path / "file"
    path.write_text("keep")
    assert "is a file, not a directory" in _cli_error(capsys, _train(path))
    assert path.read_text() == "keep"


def test_read_only_or_full_disk_fails_in_one_line_naming_the_path(
    tmp_path, capsys, monkeypatch, no_training
):
    for code, text in ((errno.EROFS, "Read-only file system"), (errno.ENOSPC, "No space left")):

        def fail(path, *args, code=code):
            raise OSError(code, os.strerror(code), str(path))

        monkeypatch.setattr(rundir, "write_atomic", fail)
        out = tmp_path / f"out{code}"
        line = _cli_error(capsys, _train(out))
        assert text in line and str(out) in line, line


def test_a_full_disk_in_a_checkpoint_save_is_an_oserror_and_keeps_nothing_partial(tmp_path):
    class Full:
        directory = tmp_path / "checkpoints"

        def save(self, step, args):
            (self.directory / f"{step}.orbax-checkpoint-tmp-1").mkdir(parents=True)
            raise ValueError("RESOURCE_EXHAUSTED: ... No space left on device [os_error_code='28']")

    with pytest.raises(OSError, match="No space left on device while saving checkpoint 3") as err:
        checkpoint.save(Full(), 3, {}, [])
    assert err.value.errno == errno.ENOSPC and err.value.filename == str(Full.directory)
    assert list(Full.directory.iterdir()) == []


def test_out_of_memory_and_bad_json_are_one_line(tmp_path, capsys):
    class XlaRuntimeError(RuntimeError):
        pass

    oom = XlaRuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate 9 GiB.\n" * 9)
    line = cli._error_line(oom)
    assert line.startswith("out of memory (RESOURCE_EXHAUSTED") and "\n" not in line
    assert cli._error_line(RuntimeError("a bug")) is None  # a traceback for what is not ours
    run = _fake_run(tmp_path / "run")
    (run / "config.json").write_text('{"robot": "reac')
    line = _cli_error(capsys, ["evaluate", str(run), "--no-cache"])
    assert str(run / "config.json") in line


_HOLD = textwrap.dedent(
    """
    import sys, time
    from mjx_affordance import rundir
    with rundir.lock(sys.argv[1]):
        print("held", flush=True)
        time.sleep(60)
    """
)


def test_a_second_writer_fails_at_once_naming_the_holder(tmp_path, capsys, no_training):
    out = _fake_run(tmp_path / "run")
    ablation, rl_out = tmp_path / "ablation", tmp_path / "rl"
    for directory, kind in ((ablation, "ablation"), (rl_out, "rl")):
        directory.mkdir()
        rundir.write_marker(directory, kind)
    holders = {
        path: subprocess.Popen(
            [sys.executable, "-c", _HOLD, str(path)], stdout=subprocess.PIPE, text=True
        )  # fmt: skip
        for path in (out, ablation, rl_out)
    }
    try:
        assert all(h.stdout.readline().strip() == "held" for h in holders.values())
        export = ["export", str(out), "--out", str(tmp_path / "export"), "--no-cache"]
        ablate = ["ablate", "reacher", "--out", str(ablation), "--resume", "--no-cache"]
        rl = ["rl", "reacher", "--preset", "tiny", "--out", str(rl_out), "--resume", "--no-cache"]
        for held, argv in ((out, _train(out, "--resume")), (out, _train(out, "--overwrite")),
                           (out, ["evaluate", str(out), "--no-cache"]), (out, export),
                           (ablation, ablate), (rl_out, rl)):  # fmt: skip
            start = time.monotonic()
            line = _cli_error(capsys, argv)
            pid = holders[held].pid
            assert f"{held} is in use by another mjx-affordance process (PID {pid})" in line
            assert time.monotonic() - start < 10  # at once, not after a wait
        assert (out / "config.json").exists() and not (rl_out / "proposer").exists()
    finally:
        for holder in holders.values():
            holder.kill()
            holder.wait()
    with rundir.lock(out):  # released by the kernel when its holder died
        with rundir.lock(out):  # and re-entrant within a process
            pass


def test_non_finite_numbers_are_rejected_wherever_nan_is():
    from mjx_affordance import rl

    for robot, fields in (("reacher", reacher_config.ReacherConfig),
                          ("hexapod", hexapod_config.HexapodConfig)):  # fmt: skip
        for field in dataclasses_fields(fields):
            if isinstance(getattr(registry.config(robot, "tiny"), field), float):
                for value in (float("inf"), float("-inf"), float("nan")):
                    with pytest.raises(ValueError, match=field):
                        registry.config(robot, "tiny", **{field: value})
    for field in ("learning_rate", "entropy_cost", "discounting", "success_radius"):
        with pytest.raises(ValueError, match=f"{field} must be a finite number"):
            rl.rl_config("reacher", "tiny", **{field: float("inf")})
    with pytest.raises(ValueError, match="clip_norm must be > 0 and finite"):
        gradients.GradientOptions(clip_norm=float("inf")).validate()
    with pytest.raises(ValueError, match="clip_norm must be > 0 and finite"):
        registry.config("reacher", "tiny", gradient=gradients.GradientOptions(clip_norm=math.inf))


def dataclasses_fields(cls) -> list[str]:
    import dataclasses

    return [f.name for f in dataclasses.fields(cls)]


def test_every_file_a_run_writes_is_listed_as_its_own():
    """rundir.OWNED names every file that the writers of each kind create (the evaluation's
    figures included), so that --overwrite can delete exactly those."""
    from mjx_affordance.ablation import sweep
    from mjx_affordance.algorithm import evaluate as evaluation
    from mjx_affordance.rl import results as rl_results

    assert evaluation.METRICS_NAME in rundir.OWNED["train"]
    assert runs.EXPORT_NAME in rundir.OWNED["export"]
    assert sweep.RUNS_DIR in rundir.OWNED["ablation"]
    assert "interface.json" in rundir.OWNED["rl"] and rl_results  # rl_results writes it
    assert json.loads(json.dumps(rundir.OWNED))  # plain names
