"""Run directories: Orbax checkpoints (one per Algorithm-1 stage) with the config JSON beside them.

Layout of a run directory::

    config.json          the full configuration (rebuilds the networks)
    history.json         per-stage log (timings, losses), rewritten atomically after each stage
    checkpoints/<step>/  Orbax CheckpointManager steps (params, optimizer states, dataset)
    metrics.json, *.png  written by ``mjx-affordance evaluate``

Orbax writes each step to a temporary directory and renames it when complete, so a run killed
during a save never leaves a half-written step that ``latest_step`` would return.
"""

import json
import os
import pathlib
import shutil

import jax
import orbax.checkpoint as ocp

CONFIG_NAME = "config.json"
HISTORY_NAME = "history.json"


def prepare_run_dir(
    out: pathlib.Path,
    config_json: str,
    *,
    resume: bool,
    overwrite: bool,
    defaults: dict | None = None,
) -> None:
    """Creates ``out`` or checks that it holds the same run.

    ``defaults`` ({field: default value}): a field that the saved config lacks (one added to the
    configuration after the run was started) counts as its default, the behaviour before it.

    Raises:
      FileExistsError: ``out`` holds a run and neither ``resume`` nor ``overwrite`` is set.
      ValueError: ``resume`` with a different configuration than the one saved.
    """
    out = pathlib.Path(out)
    config_path = out / CONFIG_NAME
    if config_path.exists():
        if overwrite:
            shutil.rmtree(out)
        elif not resume:
            raise FileExistsError(
                f"{out} already holds a run; pass --resume to continue it or --overwrite to "
                "replace it"
            )
        elif not _same_config(json.loads(config_path.read_text()), json.loads(config_json),
                              defaults or {}):  # fmt: skip
            raise ValueError(
                f"{out} holds a run with a different configuration ({config_path}); "
                "resume with the same settings, or use --overwrite"
            )
    elif out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"{out} is not empty and holds no run; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / CONFIG_NAME, config_json)


def _same_config(saved: dict, config: dict, defaults: dict) -> bool:
    missing = {name: json.loads(json.dumps(defaults[name]))
               for name in config.keys() - saved.keys() if name in defaults}  # fmt: skip
    return {**missing, **saved} == config


def write_atomic(path: pathlib.Path, text: str) -> None:
    """Writes ``text`` to ``path`` through a temporary file and a rename."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def manager(out: pathlib.Path, keep: int) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True)
    return ocp.CheckpointManager(pathlib.Path(out).absolute() / "checkpoints", options=options)


def save(mngr: ocp.CheckpointManager, step: int, state) -> None:
    """Saves ``state`` (a pytree of arrays) as ``step`` and waits until it is on disk."""
    mngr.save(step, args=ocp.args.StandardSave(state))
    mngr.wait_until_finished()


def restore(mngr: ocp.CheckpointManager, step: int, like):
    """Restores ``step`` into the structure, shapes and dtypes of ``like``.

    Raises:
      ValueError: the checkpoint does not match ``like`` (another robot or network size) or is
        unreadable; the message names the checkpoint.
    """
    abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, like)
    try:
        return mngr.restore(step, args=ocp.args.StandardRestore(abstract))
    except Exception as err:  # Orbax raises several types for mismatched or corrupted data
        path = pathlib.Path(mngr.directory) / str(step)
        raise ValueError(f"cannot restore checkpoint {path}: {err}") from err


def read_history(out: pathlib.Path) -> list[dict]:
    path = pathlib.Path(out) / HISTORY_NAME
    return json.loads(path.read_text()) if path.exists() else []


def write_history(out: pathlib.Path, history: list[dict]) -> None:
    write_atomic(pathlib.Path(out) / HISTORY_NAME, json.dumps(history, indent=2))
