"""Algorithm 1 for any robot: the host loop (NOT pure: it logs, times, checkpoints).

:func:`run` drives a robot's :class:`types.Stages`: it prepares and locks the run directory,
restores the last complete checkpoint to resume from, compiles, then runs the stages with a
progress bar. A stage is collect -> train the predictor -> train the proposer -> check
(:func:`run_stage`); every phase is timed (programs compiled on first use are reported apart),
non-finite numbers stop the run loudly, and a checkpoint (parameters, optimizer states, dataset
and the history so far, in one atomic Orbax step) follows every stage, until the robot's stop
rule (``Stages.finished``) says the run is complete. Every random draw of a phase comes from
``fold_in(fold_in(key(seed), stage), phase)``, so a resumed run repeats an uninterrupted one.

The run logs (logger ``mjx_affordance``, level INFO) its phases with their seconds ("compiling N
programs", one line per finished stage with its numbers) to ``out/train.log`` and to any handler
the caller added (the CLI: stderr); the live progress bar is drawn on a terminal only.
"""

import contextlib
import dataclasses
import logging
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from mjx_affordance import checkpoint, rundir, types

_log = logging.getLogger("mjx_affordance")
# The phases of a stage: (method, fold_in index of its key, timing key, what a message calls it).
_PHASES = (
    ("collect", 1, "collect_s", "collection"),
    ("train_predictor", 2, "predictor_s", "predictor training"),
    ("train_proposer", 3, "proposer_s", "proposer training"),
)
LOG_NAME = "train.log"
# Per-step or per-epoch lists of a stage's log whose last value its log line gives.
_LAST_OF = ("predictor_train_mse", "proposer_spread")


def raise_if_not_finite(values: dict, stage: int, what: str, where: str = "") -> None:
    """FloatingPointError naming the first non-finite entry (numbers, lists or arrays).

    The message names the entry, with the index of its first non-finite element for lists and
    arrays (e.g. ``predictor_train_mse[2]``: epoch 2), ``what`` (the part of the stage), the stage
    and ``where`` (e.g. ", epoch 3").
    """
    for name, value in values.items():
        if isinstance(value, dict):
            raise_if_not_finite(value, stage, what, where)
        elif isinstance(value, str | bool) or value is None:
            continue
        else:
            if isinstance(value, list):  # None stands for no value (a chunk of skipped updates)
                value = [v for v in value if v is not None]
            array = np.asarray(value, dtype=np.float64)
            bad = ~np.isfinite(array)
            if np.any(bad):
                index = ", ".join(str(int(i)) for i in np.argwhere(bad)[0])
                label = f"{name}[{index}]" if array.ndim else name
                raise FloatingPointError(
                    f"non-finite {label} in {what} at stage {stage}{where}; the last good "
                    "checkpoint is kept"
                )


def raise_if_steps_not_finite(
    metrics: dict, names, stage: int, chunk: int, chunk_size: int, what: str = "proposer training"
) -> None:
    """FloatingPointError naming the stage, chunk and step of the first non-finite per-step metric
    (``metrics[name]`` [chunk_size] from one compiled chunk of steps)."""
    for name in names:
        bad = ~np.isfinite(np.asarray(metrics[name], np.float64)).reshape(-1)
        if np.any(bad):
            step = chunk * chunk_size + int(np.argmax(bad))
            raise FloatingPointError(
                f"non-finite proposer {name} in {what} at stage {stage}, chunk {chunk}, step "
                f"{step}; the last good checkpoint is kept"
            )


def raise_if_state_not_finite(state: dict, stage: int) -> None:
    """FloatingPointError if a parameter or optimizer state of ``state`` is NaN or Inf.

    The dataset is left out (its outcomes are checked when collected); checked on the device, one
    boolean per array comes back.
    """
    flat = jax.tree_util.tree_flatten_with_path({k: v for k, v in state.items() if k != "dataset"})
    for path, leaf in flat[0]:
        if jnp.issubdtype(jnp.asarray(leaf).dtype, jnp.inexact) and not bool(
            jnp.all(jnp.isfinite(leaf))
        ):
            raise FloatingPointError(
                f"non-finite {jax.tree_util.keystr(path)} in the state after stage {stage}; the "
                "last good checkpoint is kept"
            )


def run(
    stages: types.Stages,
    out: pathlib.Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    show_progress: bool = True,
    max_stages: int | None = None,
) -> dict:
    """Runs (or resumes) a robot's stages (``stages``); returns the last state. Writes
    ``out``.

    Holds ``out``'s lock (``rundir.lock``) throughout.

    Args:
      resume: continue from the last complete checkpoint of the run in ``out`` (there must be
        one; with no complete checkpoint yet it starts from the first stage, and says so).
      overwrite: delete the run in ``out`` first (only the files a run writes, ``rundir.OWNED``).
      show_progress: a tqdm progress bar (on a terminal; a log gets one line per stage).
      max_stages: stop after this many stages of this call (resume later to finish).

    Raises:
      ValueError, FileExistsError, FileNotFoundError: ``out`` cannot take this run
        (``rundir.check_writable``; before anything is built or compiled).
      rundir.InUseError: another process holds ``out``.
    """
    config = stages.config.validate()
    out = pathlib.Path(out)
    if out.is_dir() and rundir.kind(out) == "export":
        raise ValueError(
            f"{out} is an exported run (parameters only: no dataset, fresh optimizer states); it "
            "loads and evaluates but cannot be trained further: choose another --out"
        )
    rundir.check_writable(out, "train", resume=resume, overwrite=overwrite)
    with rundir.lock(out):
        rundir.prepare(out, "train", resume=resume, overwrite=overwrite)
        defaults = {field.name: field.default for field in dataclasses.fields(config)}
        checkpoint.write_or_check_config(out, config.to_json(), resume=resume, defaults=defaults)
        with log_to(out / LOG_NAME):
            _log.info(f"{'resuming' if resume else 'training'} {config.robot} into {out}")
            return _run_stages(stages, out, resume, show_progress, max_stages)


@contextlib.contextmanager
def log_to(path: pathlib.Path):
    """The package's INFO records also go to ``path`` (appended, timestamped) while inside."""
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    level = _log.level
    if _log.getEffectiveLevel() > logging.INFO:
        _log.setLevel(logging.INFO)
    _log.addHandler(handler)
    try:
        yield
    finally:
        _log.removeHandler(handler)
        _log.setLevel(level)
        handler.close()


def stage_line(log: dict, stage: int, stages: int) -> str:
    """One plain line for a finished stage: its phases' seconds and its numbers."""
    seconds = {k: v for k, v in log.items() if k.endswith("_s") and isinstance(v, float)}
    total = sum(seconds.values()) + sum(log.get("compile_s", {}).values())
    compiled = sum(log.get("compile_s", {}).values())
    phases = [f"{k.removesuffix('_s')} {v:.1f} s" for k, v in seconds.items()]
    phases = ", ".join(phases + ([f"compiling {compiled:.1f} s"] if compiled else []))
    number = lambda v: isinstance(v, int | float) and not isinstance(v, bool)
    values = [f"{k} {_round(v)}" for k, v in log.items()
              if k not in seconds and k != "stage" and number(v)]  # fmt: skip
    values += [f"{k} {_round(log[k][-1])} (last)" for k in _LAST_OF if log.get(k)]
    return f"stage {stage + 1}/{stages} done in {total:.1f} s ({phases}): {', '.join(values)}"


def _round(value) -> str:
    return str(value) if isinstance(value, int) or value is None else f"{value:.4g}"


def _run_stages(stages, out, resume, show_progress, max_stages) -> dict:
    """:func:`run`'s loop over the stages, in a prepared and locked ``out``."""
    config = stages.config
    state = stages.initial_state()
    history, first = [], 0
    # The manager closes on every way out (its background threads otherwise outlive an error).
    with checkpoint.manager(out, config.checkpoint_keep) as mngr:
        latest = checkpoint.restore_latest(mngr, state, move_unreadable=True) if resume else None
        if latest is not None:
            step, state, history = latest
            first = step + 1
        elif resume:
            _log.warning(f"{out} has no complete checkpoint yet: training starts at stage 0")
        checkpoint.write_history(out, history)  # the checkpoint's, whatever history.json held
        if stages.finished(history) or first >= stages.max_stages:
            return state
        _log.info("compiling the run's programs")
        begin = time.perf_counter()
        compile_seconds = stages.compile(state)
        _log.info(
            f"compiled {len(compile_seconds)} programs in {time.perf_counter() - begin:.1f} s"
        )
        root = jax.random.key(config.seed)
        last = (
            stages.max_stages if max_stages is None else min(stages.max_stages, first + max_stages)
        )
        bar = show_progress and sys.stderr.isatty()
        # On a terminal, the log's console lines are written above the live bar.
        with logging_redirect_tqdm(loggers=[_log]) if bar else contextlib.nullcontext():
            progress = tqdm(range(first, last), desc="stages", disable=not bar)
            args = (state, history, first, root, progress, compile_seconds, mngr)
            state = _run_loop(stages, out, *args)
    return state


def _run_loop(stages, out, state, history, first, root, progress, compile_seconds, mngr):
    """The stages from ``first``: train, check, checkpoint, log; returns the last state. The bar
    ends at what ran."""
    for stage in progress:
        state, log = run_stage(stages, stage, state, jax.random.fold_in(root, stage), progress)
        log = {"stage": stage, **log}
        if stage == first:
            log["compile_s"] = {**compile_seconds, **log.get("compile_s", {})}
        raise_if_not_finite(log, stage, "the stage's results")
        raise_if_state_not_finite(state, stage)
        history = [*history, log]
        checkpoint.save(mngr, stage, state, history)  # parameters and history: one step
        checkpoint.write_history(out, history)
        _log.info(stage_line(log, stage, stages.max_stages))
        if stages.finished(history):
            if len(history) < stages.max_stages:
                _log.info(f"the run is complete after {len(history)} stages (its stop rule)")
            break
    progress.total = progress.n  # a run its stop rule ended early: N/N, not N/max
    progress.close()
    return state


def run_stage(stages: types.Stages, stage: int, state: dict, key, progress) -> tuple[dict, dict]:
    """One stage of Algorithm 1: its phases in order, each timed and checked for non-finite
    numbers; returns the new state and the stage's log."""
    log = {"compile_s": {}}

    def timed(name: str, phase, *args):
        before = dict(stages.lazy_compile_seconds())
        begin = time.perf_counter()
        new_state, phase_log = phase(*args)
        compiled = {k: s for k, s in stages.lazy_compile_seconds().items() if k not in before}
        log[name] = time.perf_counter() - begin - sum(compiled.values())
        log["compile_s"].update(compiled)
        return new_state, phase_log

    for method, index, name, what in _PHASES:
        args = (stage, state, jax.random.fold_in(key, index))
        if method != "collect":
            args += (progress,)
        state, phase_log = timed(name, getattr(stages, method), *args)
        raise_if_not_finite(phase_log, stage, what)
        log.update(phase_log)
    if stages.check_timing is not None:
        _, check_log = timed(stages.check_timing, lambda: (state, stages.check(stage, state)))
        log.update(check_log)
    return state, log
