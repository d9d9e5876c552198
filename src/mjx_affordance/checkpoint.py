"""Training checkpoints: one Orbax step per Algorithm-1 stage, the run's history inside it.

Layout of a training run directory (``rundir`` owns the marker, the lock and ``--overwrite``)::

    run.json             the marker: package, version, kind ("train")
    config.json          the full configuration (rebuilds the networks)
    history.json         per-stage log (timings, losses): a copy of the latest checkpoint's
    checkpoints/<step>/  Orbax steps: "default" (params, optimizer states, dataset) and
                         "history" (the log of every stage up to this one)
    metrics.json, *.png  written by ``mjx-affordance evaluate``

The history is saved in the same Orbax step as the parameters, and Orbax writes a step to a
temporary directory that it renames when complete: a run killed at any moment has a history that
matches its last complete checkpoint exactly. ``history.json`` is rewritten from the checkpoint
after each save and on every resume.
"""

import errno
import json
import logging
import pathlib
import shutil

import jax
import orbax.checkpoint as ocp

from mjx_affordance import rundir

CONFIG_NAME = "config.json"
HISTORY_NAME = "history.json"
_ITEMS = ("default", "history")
_UNREADABLE = "unreadable-"  # prefix of a step moved aside by restore_latest (never deleted)
_log = logging.getLogger("mjx_affordance")


def manager(out: pathlib.Path, keep: int) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True)
    return ocp.CheckpointManager(
        pathlib.Path(out).absolute() / "checkpoints", options=options, item_names=_ITEMS
    )


def write_or_check_config(
    out: pathlib.Path, config_json: str, *, resume: bool, defaults: dict | None = None
) -> None:
    """Writes ``config.json``, or with ``resume`` checks that it holds the same configuration.

    ``defaults`` ({field: default value}): a field that the saved config lacks (one added to the
    configuration after the run was started) counts as its default, the behaviour before it.

    Raises:
      ValueError: ``resume`` with a different configuration than the one saved.
    """
    path = pathlib.Path(out) / CONFIG_NAME
    if resume and path.is_file():
        saved, config = rundir.read_json(path), json.loads(config_json)
        defaults = defaults or {}
        missing = {name: json.loads(json.dumps(defaults[name]))
                   for name in config.keys() - saved.keys() if name in defaults}  # fmt: skip
        saved = {**missing, **saved}
        if saved != config:
            differ = sorted(
                k for k in saved.keys() | config.keys() if saved.get(k) != config.get(k)
            )
            raise ValueError(
                f"{out} holds a run with a different configuration ({path}: {differ} differ); "
                "resume with the same settings, or use --overwrite"
            )
    rundir.write_atomic(path, config_json)


def save(mngr: ocp.CheckpointManager, step: int, state, history: list[dict]) -> None:
    """Saves ``state`` (a pytree of arrays) and ``history`` as ``step``, waits until on disk.

    Raises:
      OSError: ENOSPC when the disk is full (the partial step is removed; earlier steps stay).
    """
    try:
        mngr.save(
            step,
            args=ocp.args.Composite(
                default=ocp.args.StandardSave(state), history=ocp.args.JsonSave(history)
            ),
        )
        mngr.wait_until_finished()
    except Exception as err:  # Orbax reports a full disk as a ValueError from tensorstore
        text = str(err)
        if "No space left on device" not in text and "os_error_code='28'" not in text:
            raise
        for partial in pathlib.Path(mngr.directory).glob(f"{step}.orbax-checkpoint-tmp*"):
            shutil.rmtree(partial, ignore_errors=True)
        raise OSError(
            errno.ENOSPC,
            f"No space left on device while saving checkpoint {step} (the earlier checkpoints "
            "are kept; free space, then --resume)",
            str(mngr.directory),
        ) from None


def _short(err: Exception) -> str:
    """The first line of an error's message, at most 200 characters (Orbax's run to 2000)."""
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def restore(mngr: ocp.CheckpointManager, step: int, like) -> tuple[dict, list[dict]]:
    """Restores ``step`` into the structure, shapes and dtypes of ``like``; returns the state and
    the history saved with it.

    A step saved before the history moved into the checkpoint takes it from ``history.json``
    beside ``checkpoints/``, cut to the stages up to ``step``.

    Raises:
      ValueError: the checkpoint does not match ``like`` (another robot or network size), is
        unreadable, or has no history; the message names the checkpoint, in one line.
    """
    path = pathlib.Path(mngr.directory) / str(step)
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
    has_history = (path / "history").is_dir()
    items = {"default": ocp.args.StandardRestore(abstract)}
    if has_history:
        items["history"] = ocp.args.JsonRestore()
    try:
        restored = mngr.restore(step, args=ocp.args.Composite(**items))
    except Exception as err:  # Orbax raises several types for mismatched or corrupted data
        raise ValueError(f"cannot restore checkpoint {path}: {_short(err)}") from err
    if has_history:
        history = list(restored["history"])
    else:
        saved = pathlib.Path(mngr.directory).parent / HISTORY_NAME
        history = rundir.read_json(saved)[: step + 1] if saved.is_file() else []
    if len(history) != step + 1:
        raise ValueError(
            f"cannot restore checkpoint {path}: it has the history of {len(history)} stages, "
            f"not {step + 1}"
        )
    return restored["default"], history


def restore_latest(
    mngr: ocp.CheckpointManager, like, *, move_unreadable: bool = False
) -> tuple[int, dict, list[dict]] | None:
    """The latest readable step of ``mngr``: (step, state, history), or None without any step.

    A step that cannot be read (corrupted, truncated) is skipped for the one before it, with a
    warning naming both; with ``move_unreadable`` (a resume that will save that step again) it is
    renamed ``unreadable-<step>``, kept for inspection.

    Raises:
      ValueError: no step is readable (naming the latest and why).
    """
    candidates = sorted(mngr.all_steps(), reverse=True)
    first_error = None
    for i, step in enumerate(candidates):
        try:
            state, history = restore(mngr, step, like)
        except ValueError as err:
            first_error = first_error or err
            if i + 1 == len(candidates):
                raise first_error from None
            path = pathlib.Path(mngr.directory) / str(step)
            _log.warning(f"{err}; using checkpoint {candidates[i + 1]} instead")
            if move_unreadable:
                path.rename(path.with_name(f"{_UNREADABLE}{step}"))
                mngr.reload()
            continue
        return step, state, history
    return None


def steps(out: pathlib.Path) -> list[int]:
    """The complete checkpoint steps of a run directory, ascending (Orbax renames a step's
    temporary directory to its number once it is complete)."""
    root = pathlib.Path(out) / "checkpoints"
    return sorted(int(p.name) for p in root.iterdir() if p.name.isdigit()) if root.is_dir() else []


def read_history(out: pathlib.Path) -> list[dict]:
    """The run's ``history.json`` (the latest checkpoint's history; [] without one)."""
    path = pathlib.Path(out) / HISTORY_NAME
    return rundir.read_json(path) if path.is_file() else []


def write_history(out: pathlib.Path, history: list[dict]) -> None:
    """``history.json``: a readable copy of the latest checkpoint's history."""
    rundir.write_atomic(pathlib.Path(out) / HISTORY_NAME, json.dumps(history, indent=2))
