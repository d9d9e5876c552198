"""Reliability: SIGKILL and resume, config validation, bad checkpoints, NaN stops, bad inputs,
determinism (tiny reacher preset; tests/robots/reacher/test_stages.py has the basic resume and
run-dir protection tests, not repeated here)."""

import copy
import dataclasses
import hashlib
import json
import math
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mujoco import mjx

from mjx_affordance import checkpoint, physics, registry
from mjx_affordance.algorithm import loop, runs
from mjx_affordance.robots.hexapod import env as hexapod
from mjx_affordance.robots.hexapod import stages as hexapod_stages
from mjx_affordance.robots.reacher import env as reacher
from mjx_affordance.robots.reacher import stages as reacher_stages

CACHE = str(pathlib.Path.home() / ".cache/mjx_affordance/jax-tests")
TINY = registry.config("reacher", "tiny")
TIMING_KEYS = {"compile_s", "collect_s", "predictor_s", "proposer_s"}


def _leaves(state) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree.leaves(state["params"])]


def _history(out) -> list[dict]:
    return json.loads((pathlib.Path(out) / "history.json").read_text())


def _metrics(history: list[dict]) -> list[dict]:
    return [{k: v for k, v in h.items() if k not in TIMING_KEYS} for h in history]


def _files(out) -> dict[str, str]:
    """Relative path -> content hash of every file under ``out`` but the log (``train.log`` is
    appended to by every call, a refused one too: :func:`_log_grew` checks it)."""
    out = pathlib.Path(out)
    return {
        str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.name != loop.LOG_NAME
    }


def _log_grew(out, before: str) -> bool:
    """Whether ``out``'s train.log still starts with ``before`` (appended to, never rewritten)."""
    return (pathlib.Path(out) / loop.LOG_NAME).read_text().startswith(before)


@pytest.fixture(scope="module")
def compiled_experiment():
    """Tiny reacher stages compiled once; :func:`_reuse` copies them without recompiling."""
    stages = reacher_stages.ReacherStages(TINY)
    seconds = stages.compile(stages.initial_state())
    stages.compile_seconds = seconds
    return stages


def _reuse(stages, seed: int = 0, sim=None, **compiled):
    """A copy of compiled stages with another seed (the compiled programs do not depend on it),
    some compiled functions (or the simulator) replaced."""
    new = copy.copy(stages)
    new.config = dataclasses.replace(stages.config, seed=seed)
    new.compiled = {**stages.compiled, **compiled}
    new.sim = stages.sim if sim is None else sim
    # The reacher's stages train the proposer on their dataset in the learned mode: the copy's
    # compile only sets what compile would, from the compiled stages.
    new.compile = lambda state: dict(stages.compile_seconds)
    return new


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted tiny run, seed 0 (fresh stages, as runs.train makes them)."""
    out = tmp_path_factory.mktemp("reference")
    return out, runs.train(TINY, out, show_progress=False)


@pytest.fixture(scope="module")
def first_stage(tmp_path_factory, compiled_experiment):
    """Stage 0 only of a tiny run with seed 1 (the good checkpoint of the NaN tests)."""
    out = tmp_path_factory.mktemp("first_stage")
    experiment = _reuse(compiled_experiment, seed=1)
    return out, loop.run(experiment, out, show_progress=False, max_stages=1)


def _copy(run_dir, tmp_path) -> pathlib.Path:
    out = tmp_path / "run"
    shutil.copytree(run_dir, out)
    return out


# --- 1. SIGKILL inside every checkpoint save and in the evaluation, resume -------------------

_TRAIN_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys
    from mjx_affordance import platform
    platform.configure(compilation_cache=sys.argv[1])
    from mjx_affordance import cli, rundir
    kill_step = os.environ.get("KILL_IN_SAVE_OF_STEP")
    if kill_step is not None:  # SIGKILL itself after the arrays are written, before the rename
        from orbax.checkpoint._src.path import atomicity
        finalize = atomicity.AtomicRenameTemporaryPath.finalize
        async def killing_finalize(self, *args, **kwargs):
            if self.get_final().name == kill_step:
                os.kill(os.getpid(), signal.SIGKILL)
            return await finalize(self, *args, **kwargs)
        atomicity.AtomicRenameTemporaryPath.finalize = killing_finalize
    if os.environ.get("KILL_IN_EVALUATION"):  # after the metrics, among the figures
        from mjx_affordance.robots.reacher import figures
        figures.plot_aware_vs_blind = lambda *args, **kwargs: os.kill(os.getpid(), signal.SIGKILL)
    out = sys.argv[2]
    resume = ["--resume"] if rundir.kind(out) else []
    cli.main(["train", "reacher", "--preset", "tiny", "--out", out, *resume])
    """
)


def _start(out, env=None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-c", _TRAIN_SCRIPT, CACHE, str(out)],
        env={**os.environ, **(env or {})},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _complete_steps(out) -> list[int]:
    return checkpoint.steps(out)


def _without_timings(values: dict) -> dict:
    return {k: v for k, v in values.items() if "wall_clock" not in k and k not in TIMING_KEYS}


@pytest.fixture(scope="module")
def evaluated_reference(tmp_path_factory):
    """An uninterrupted tiny run, seed 0, trained and evaluated by the CLI."""
    from mjx_affordance import cli

    out = tmp_path_factory.mktemp("evaluated") / "run"
    cli.main(["train", "reacher", "--preset", "tiny", "--out", str(out), "--no-cache"])
    return out


def test_sigkill_inside_every_save_and_the_evaluation_then_resume(evaluated_reference, tmp_path):
    """Killed inside the save of stage 0, 1 and 2 (the last) and in the evaluation, each time
    resumed: the history always matches the last complete checkpoint, no complete checkpoint is
    lost, and the end result is the uninterrupted run's."""
    out = tmp_path / "killed"
    reference = _metrics(_history(evaluated_reference))
    kills = [(step, {"KILL_IN_SAVE_OF_STEP": str(step)}) for step in (0, 1, 2)]
    for kill, env in [*kills, ("eval", {"KILL_IN_EVALUATION": "1"})]:
        complete_before = _complete_steps(out)
        proc = _start(out, env)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == -signal.SIGKILL, (kill, err[-3000:])
        steps = _complete_steps(out)
        assert set(complete_before) - set(steps) <= set(range(max(steps or [0]) - 1)), steps
        if kill != "eval":  # the step being saved is not complete; the one before it is
            names = os.listdir(out / "checkpoints")
            assert any(n.startswith(f"{kill}.") and "tmp" in n for n in names), names
            assert steps[-1:] == ([kill - 1] if kill else []), (kill, steps)
        else:
            assert steps[-1] == 2 and not (out / "metrics.json").exists()
        # The history a resume starts from is the latest checkpoint's, stage for stage the
        # uninterrupted run's.
        if steps:
            loaded = runs.load_checkpoint(out)
            assert len(loaded.history) == steps[-1] + 1
            assert _metrics(loaded.history) == reference[: steps[-1] + 1]
    from mjx_affordance import cli

    cli.main(["train", "reacher", "--preset", "tiny", "--out", str(out), "--resume", "--no-cache"])
    assert [h["stage"] for h in _history(out)] == [0, 1, 2]
    assert _metrics(_history(out)) == reference
    metrics = json.loads((out / "metrics.json").read_text())
    expected = json.loads((evaluated_reference / "metrics.json").read_text())
    assert _without_timings(metrics) == _without_timings(expected)
    for name in ("outcome_grid_free.png", "aware_vs_blind.png", "training_curves.png"):
        assert (out / name).stat().st_size > 1000, name
    assert not list(out.glob("*.tmp"))


def test_resume_without_a_complete_checkpoint_says_so_and_starts_over(
    evaluated_reference, compiled_experiment, tmp_path, caplog
):
    """A run whose every checkpoint is gone (or was never complete) trains from stage 0."""
    out = _copy(evaluated_reference, tmp_path)
    shutil.rmtree(out / "checkpoints")
    with caplog.at_level("WARNING", logger="mjx_affordance"):
        loop.run(_reuse(compiled_experiment), out, resume=True, show_progress=False)
    assert "has no complete checkpoint yet: training starts at stage 0" in caplog.text
    assert _metrics(_history(out)) == _metrics(_history(evaluated_reference))


def test_a_corrupted_latest_checkpoint_falls_back_to_the_previous_one(
    evaluated_reference, compiled_experiment, tmp_path, caplog
):
    out = _copy(evaluated_reference, tmp_path)
    assert _complete_steps(out) == [1, 2]
    for path in (out / "checkpoints" / "2").rglob("*"):
        if path.is_file() and path.parent.name == "d":  # truncated array data
            path.write_bytes(path.read_bytes()[: path.stat().st_size // 3])
    with caplog.at_level("WARNING", logger="mjx_affordance"):
        loaded = runs.load_checkpoint(out)
    assert loaded.step == 1 and len(loaded.history) == 2
    (line,) = [r.getMessage() for r in caplog.records]
    assert f"cannot restore checkpoint {out}/checkpoints/2: " in line
    assert line.endswith("; using checkpoint 1 instead") and len(line) < 600
    caplog.clear()
    with caplog.at_level("WARNING", logger="mjx_affordance"):  # resume: stage 2 trained again
        loop.run(_reuse(compiled_experiment), out, resume=True, show_progress=False)
    assert "using checkpoint 1 instead" in caplog.text
    assert _complete_steps(out) == [1, 2] and (out / "checkpoints" / "unreadable-2").is_dir()
    assert _metrics(_history(out)) == _metrics(_history(evaluated_reference))


def test_a_checkpoint_without_its_history_fails_before_the_evaluation(
    evaluated_reference, tmp_path, monkeypatch
):
    from mjx_affordance.algorithm import evaluate as evaluation
    from mjx_affordance.robots.reacher import metrics

    out = _copy(evaluated_reference, tmp_path)
    for step in _complete_steps(out):  # as saved before the history moved into the checkpoint
        shutil.rmtree(out / "checkpoints" / str(step) / "history")
    (out / "history.json").unlink()
    monkeypatch.setattr(metrics, "evaluate_reacher", lambda *a: pytest.fail("evaluated"))
    with pytest.raises(ValueError, match=r"checkpoint .*checkpoints/2: it has the history of 0"):
        evaluation.evaluate_run(out)


# --- 2. Bad configuration values fail in validation (pure Python, no compiling) ---------------

_INT_MINIMUMS = {
    "reacher": {
        "grid_side": 2, "random_samples": 1, "collect_batch": 1, "test_size": 1,
        "encoder_hidden": 1, "proposer_hidden": 1, "predictor_batch": 1, "proposer_batch": 1,
        "eval_scenes": 1, "eval_reference_actions": 1, "eval_reach_targets": 1,
        "checkpoint_keep": 1, "cycles": 0, "proposer_samples_per_cycle": 0, "proposer_steps": 0,
        "predictor_epochs": 0, "final_predictor_epochs": 1,
    },
    "hexapod": {
        "grid_side": 2, "horizon": 1, "playout_length": 1, "random_playouts": 1,
        "collect_batch": 1, "predictor_hidden": 1, "proposer_hidden": 1,
        "predictor_epochs_first": 1, "predictor_batch": 1, "walk_targets": 1,
        "checkpoint_keep": 1, "max_cycles": 1, "proposer_playouts_per_cycle": 0,
        "predictor_epochs": 0, "proposer_steps": 0, "min_cycles": 0, "test_size": 1,
    },
}  # fmt: skip
_MAKERS = {"reacher": registry.get("reacher").config, "hexapod": registry.get("hexapod").config}
_LEARNING_RATES = ("predictor_lr", "predictor_lr_late", "proposer_lr")
_PRESETS = st.sampled_from(["tiny", "quick", "paper"])


@st.composite
def _int_below_minimum(draw):
    robot = draw(st.sampled_from(sorted(_INT_MINIMUMS)))
    name, low = draw(st.sampled_from(sorted(_INT_MINIMUMS[robot].items())))
    value = draw(st.integers(min_value=low - 10**6, max_value=low - 1))
    return robot, name, low, value


@settings(max_examples=50, deadline=None)
@given(_int_below_minimum(), _PRESETS)
def test_integer_fields_below_their_minimum_are_rejected(case, preset):
    robot, name, low, value = case
    with pytest.raises(ValueError, match=f"{name} must be an integer >= {low}, got {value}"):
        _MAKERS[robot](preset, **{name: value})


@settings(max_examples=50, deadline=None)
@given(
    st.sampled_from(sorted(_INT_MINIMUMS)),
    st.sampled_from(["grid_side", "test_size", "predictor_batch", "checkpoint_keep"]),
    st.one_of(st.floats(allow_nan=True), st.booleans(), st.text(max_size=5), st.none()),
)
def test_integer_fields_of_other_types_are_rejected(robot, name, value):
    with pytest.raises(ValueError, match=f"{name} must be an integer"):
        _MAKERS[robot]("tiny", **{name: value})


@settings(max_examples=50, deadline=None)
@given(
    st.sampled_from(sorted(_INT_MINIMUMS)),
    st.sampled_from(_LEARNING_RATES),
    st.one_of(st.floats(max_value=0.0), st.just(math.nan), st.integers(max_value=0)),
    _PRESETS,
)
def test_non_positive_learning_rates_are_rejected(robot, name, value, preset):
    with pytest.raises(ValueError, match=f"{name} must be > 0"):
        _MAKERS[robot](preset, **{name: value})


@settings(max_examples=50, deadline=None)
@given(st.sampled_from(sorted(_INT_MINIMUMS)), st.sampled_from(_LEARNING_RATES),
       st.one_of(st.text(max_size=5), st.none(), st.booleans()))  # fmt: skip
def test_learning_rates_that_are_not_numbers_are_rejected(robot, name, value):
    with pytest.raises(ValueError, match=f"{name} must be a number"):
        _MAKERS[robot]("tiny", **{name: value})


@settings(max_examples=50, deadline=None)
@given(st.sampled_from(sorted(_INT_MINIMUMS)), st.text(max_size=8))
def test_unknown_presets_are_rejected(robot, preset):
    if preset in registry.get(robot).presets:
        return
    with pytest.raises(ValueError, match="unknown preset"):
        _MAKERS[robot](preset)


@settings(max_examples=50, deadline=None)
@given(st.one_of(st.just("snake"), st.text(max_size=8), st.none(), st.integers(),
                 st.lists(st.integers(), max_size=2)))  # fmt: skip
def test_unknown_robots_in_json_are_rejected(robot):
    if isinstance(robot, str) and robot in registry.names():
        return
    fields = json.loads(TINY.to_json())
    with pytest.raises(ValueError, match="robot"):
        registry.config_from_json(json.dumps({**fields, "robot": robot}))


@settings(max_examples=50, deadline=None)
@given(_int_below_minimum())
def test_bad_values_and_unknown_fields_in_json_are_rejected(case):
    robot, name, low, value = case
    fields = json.loads(_MAKERS[robot]("tiny").to_json())
    with pytest.raises(ValueError, match=f"{name} must be an integer >= {low}"):
        registry.config_from_json(json.dumps({**fields, name: value}))
    with pytest.raises(ValueError, match="unknown .*Config fields: \\['colour'\\]"):
        registry.config_from_json(json.dumps({**fields, "colour": value}))


def test_bad_config_fails_before_anything_is_built(tmp_path, monkeypatch):
    def no_compile(*args, **kwargs):
        raise AssertionError("compiled a bad config")

    monkeypatch.setattr(reacher_stages.ReacherStages, "compile", no_compile)
    monkeypatch.setattr(reacher_stages.learner, "make_model", no_compile)
    bad = dataclasses.replace(TINY, proposer_lr=-1e-3)  # bypasses reacher_config's validation
    with pytest.raises(ValueError, match="proposer_lr must be > 0"):
        runs.train(bad, tmp_path / "bad", show_progress=False)
    assert not (tmp_path / "bad").exists()


# --- 3. Checkpoints of another robot or network size, corrupted checkpoints -------------------


def test_checkpoint_of_another_network_size_or_robot_is_refused(first_stage, tmp_path):

    out = _copy(first_stage[0], tmp_path)
    before = _files(out)
    mngr = checkpoint.manager(out, 2)
    others = [  # shapes and dtypes only (restore reads no values of ``like``)
        jax.eval_shape(
            reacher_stages.ReacherStages(dataclasses.replace(TINY, encoder_hidden=16)).initial_state
        ),
        jax.eval_shape(
            hexapod_stages.HexapodStages(registry.config("hexapod", "tiny")).initial_state
        ),
    ]
    for like in others:
        with pytest.raises(ValueError, match=r"cannot restore checkpoint .*checkpoints/0"):
            checkpoint.restore(mngr, 0, like)
    mngr.close()
    # The same through load_run, with the run's config.json edited to another network size.
    config = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps({**config, "proposer_hidden": 24}))
    with pytest.raises(ValueError, match=r"cannot restore checkpoint .*checkpoints/0"):
        runs.load_run(out)
    (out / "config.json").write_text(json.dumps(config, indent=2, sort_keys=True))
    assert _files(out) == before


def test_corrupted_checkpoint_is_refused_and_nothing_is_overwritten(first_stage, tmp_path):
    out = _copy(first_stage[0], tmp_path)
    step = out / "checkpoints" / "0"
    data_files = [p for p in step.rglob("*") if p.is_file() and p.parent.name == "d"]
    assert data_files
    for path in data_files:  # garbage of the same length
        path.write_bytes(np.random.default_rng(0).bytes(path.stat().st_size))
    before, log = _files(out), (out / loop.LOG_NAME).read_text()
    with pytest.raises(ValueError, match=r"cannot restore checkpoint .*checkpoints/0"):
        runs.load_run(out)
    config = dataclasses.replace(TINY, seed=1)
    with pytest.raises(ValueError, match=r"cannot restore checkpoint .*checkpoints/0"):
        runs.train(config, out, resume=True, show_progress=False)
    assert _files(out) == before and _log_grew(out, log)


def test_checkpoint_with_missing_metadata_is_refused(first_stage, tmp_path):
    out = _copy(first_stage[0], tmp_path)
    (out / "checkpoints" / "0" / "default" / "_METADATA").write_text("{not json")
    with pytest.raises(ValueError, match=r"cannot restore checkpoint .*checkpoints/0"):
        runs.load_run(out)


# --- 4. NaN / Inf stop the run, naming the stage and step; the last good checkpoint stays -----


def _nan_in_physics(stages):
    sim = copy.copy(stages.sim)
    sim.outcomes = lambda scenes, actions: (
        stages.sim.outcomes(scenes, actions).at[3, 5].set(jnp.nan)
    )
    return {"sim": sim}


def _on_call(fn, number: int, change):
    """``fn`` whose ``number``-th call's outputs go through ``change``."""
    calls = []

    def wrapped(*args):
        calls.append(None)
        out = fn(*args)
        return change(*out) if len(calls) == number else out

    return wrapped


def _nan_in_predictor_loss(stages):
    change = lambda params, opt_state, loss: (params, opt_state, jnp.inf)  # noqa: E731
    return {"predictor_epoch": _on_call(stages.compiled["predictor_epoch"], 2, change)}


def _nan_in_proposer_gradient(stages):
    def change(params, opt_state, metrics):
        return params, opt_state, {**metrics, "grad_norm": metrics["grad_norm"].at[37].set(jnp.nan)}

    return {"proposer_steps": _on_call(stages.compiled["proposer_steps"], 2, change)}


def _nan_in_parameters(stages):  # after the last proposer chunk: only the state check sees it
    def change(params, opt_state, metrics):
        return jax.tree.map(lambda x: x.at[(0,) * x.ndim].set(jnp.nan), params), opt_state, metrics

    return {"proposer_steps": _on_call(stages.compiled["proposer_steps"], 2, change)}


@pytest.mark.parametrize(
    "inject, message",
    [
        (_nan_in_physics, r"physics outcome\[3, 5\] in collection at stage 1, samples from 0"),
        (_nan_in_predictor_loss, r"predictor train loss in predictor training at stage 1, epoch 1"),
        (_nan_in_proposer_gradient,
         r"proposer grad_norm in proposer training at stage 1, chunk 1, step 137"),
        (_nan_in_parameters, r"non-finite \['params'\]\['proposer'\].* after stage 1"),
    ],
)  # fmt: skip
def test_non_finite_values_stop_the_run_and_keep_the_last_checkpoint(
    first_stage, compiled_experiment, tmp_path, inject, message
):
    good_out, good_state = first_stage
    out = _copy(good_out, tmp_path)
    experiment = _reuse(compiled_experiment, seed=1, **inject(compiled_experiment))
    with pytest.raises(FloatingPointError, match=message):
        loop.run(experiment, out, resume=True, show_progress=False)
    assert [h["stage"] for h in _history(out)] == [0]
    assert _complete_steps(out) == [0]
    _, _, state = runs.load_run(out)
    for a, b in zip(_leaves(good_state), _leaves(state), strict=True):
        np.testing.assert_array_equal(a, b)
    assert int(state["dataset"].size) == TINY.random_samples


def test_raise_if_not_finite_names_entry_stage_and_step():
    # None in a list is no value (a chunk whose MJX updates were all skipped), not a NaN.
    loop.raise_if_not_finite({"proposer_grad_norm": [None, 2.0], "n": [None]}, 0, "x")
    loop.raise_if_not_finite({"a": [1.0, 2.0], "b": {"c": 3}, "s": "x", "n": None}, 0, "x")
    with pytest.raises(FloatingPointError, match=r"non-finite loss\[2\] in training at stage 4"):
        loop.raise_if_not_finite({"nested": {"loss": [1.0, 2.0, math.inf]}}, 4, "training")
    with pytest.raises(FloatingPointError, match=r"\['proposer_opt'\]\[0\].* after stage 2"):
        loop.raise_if_state_not_finite(
            {"dataset": {"x": jnp.full(2, jnp.nan)}, "proposer_opt": (jnp.array([0.0, jnp.inf]),),
             "flag": jnp.zeros((), bool)}, 2,
        )  # fmt: skip
    loop.raise_if_state_not_finite({"dataset": jnp.full(2, jnp.nan), "p": jnp.ones(3)}, 0)


# --- 5. Bad MJCF, obstacle counts, action shapes ---------------------------------------------


def test_malformed_or_missing_mjcf_names_the_file(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='a'><geom type='sphere'/></worldbody>")
    with pytest.raises(ValueError, match=f"cannot compile MJCF {bad}"):
        physics.load_mj_model_from_path(str(bad))
    missing = tmp_path / "missing.xml"
    with pytest.raises(ValueError, match=f"cannot compile MJCF {missing}"):
        physics.load_mj_model_from_path(str(missing))


def test_obstacle_counts_outside_the_slots_are_refused():
    key = jax.random.key(0)
    for kwargs, shown in [({"min_obstacles": -1}, "min_obstacles=-1"),
                          ({"min_obstacles": 4, "max_obstacles": 3}, "min_obstacles=4"),
                          ({"max_obstacles": -1}, "max_obstacles=-1")]:  # fmt: skip
        with pytest.raises(ValueError, match=shown):
            reacher.sample_scene(key, **kwargs)
    good = (jnp.zeros((5, 3)), jnp.ones(5, bool), jnp.ones(5, bool))
    reacher.scene_from_objects(*good)
    for index, bad, name in [(0, jnp.zeros((6, 3)), "positions"), (0, jnp.zeros(5), "positions"),
                             (1, jnp.ones(4, bool), "is_sphere"),
                             (2, jnp.ones(6, bool), "present")]:  # fmt: skip
        args = list(good)
        args[index] = bad
        with pytest.raises(ValueError, match=f"{name} must have shape .*5 object slots"):
            reacher.scene_from_objects(*args)


def test_actions_of_the_wrong_shape_are_refused(reacher_model):
    arm = mjx.make_data(reacher_model)
    for shape in [(1, 8), (9,), ()]:
        with pytest.raises(ValueError, match=r"reacher action must have shape \(8,\), got"):
            reacher.simulate_action(reacher_model, arm, jnp.zeros(shape))
    walker_model = hexapod.make_model()
    walker = mjx.make_data(walker_model)
    for shape in [(1, 36), (18,)]:
        with pytest.raises(ValueError, match=r"hexapod action must have shape \(36,\), got"):
            hexapod.simulate_action(walker_model, walker, jnp.zeros(shape))


# --- 6. Determinism -------------------------------------------------------------------------


def test_same_seed_twice_is_identical_and_other_seeds_differ(reference, first_stage, tmp_path):
    ref_out, ref_state = reference
    again = runs.train(TINY, tmp_path / "again", show_progress=False)
    for a, b in zip(_leaves(ref_state), _leaves(again), strict=True):
        np.testing.assert_array_equal(a, b)
    assert _metrics(_history(ref_out)) == _metrics(_history(tmp_path / "again"))
    for a, b in zip(jax.tree.leaves(ref_state["dataset"]), jax.tree.leaves(again["dataset"]),
                    strict=True):  # fmt: skip
        np.testing.assert_array_equal(a, b)
    # Seed 1: other scenes, other outcomes, another training curve.
    other_out, other_state = first_stage
    n = TINY.random_samples
    assert not np.allclose(ref_state["dataset"].outcomes[:n], other_state["dataset"].outcomes[:n])
    ref0, other0 = _history(ref_out)[0], _history(other_out)[0]
    assert ref0["predictor_train_mse"] != other0["predictor_train_mse"]
    assert ref0["proposer_spread"] != other0["proposer_spread"]
