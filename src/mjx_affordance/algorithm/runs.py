"""Runs of Algorithm 1: train any registered robot, load a run's latest checkpoint, export it.

:func:`train` builds the config's robot's stages (``registry``) and runs them
(``loop.run``); :func:`load_checkpoint` gives back the config, stages and latest readable state
(with its history) of a run directory, on one device; :func:`export_run` copies a trained model
without its dataset.
"""

import json
import pathlib
import shutil
from typing import NamedTuple

import jax

from mjx_affordance import checkpoint, registry, rundir, sharding, types
from mjx_affordance.algorithm import loop

EXPORT_NAME = "export.json"


def make_stages(config, mesh: jax.sharding.Mesh | None = None) -> types.Stages:
    """The stages of a config of any registered robot (``mesh``: default all local devices)."""
    return registry.robot_of(config).make_stages(config, mesh)


def train(config, out: pathlib.Path, **kwargs) -> dict:
    """Runs (or resumes) Algorithm 1 for a config of any registered robot (keywords as
    ``loop.run``); returns the last state."""
    return loop.run(make_stages(config.validate()), out, **kwargs)


def load_run(out: pathlib.Path) -> tuple[object, types.Stages, dict]:
    """The config, stages and latest checkpointed state of a run directory (any robot).

    On ONE device (the first local one), whatever the devices the run was trained on: evaluation
    is not split, and the batch sizes need not divide by this machine's device count.
    """
    loaded = load_checkpoint(out)
    return loaded.config, loaded.stages, loaded.state


class Loaded(NamedTuple):
    """A run's latest readable checkpoint (:func:`load_checkpoint`)."""

    config: object
    stages: types.Stages
    state: dict
    step: int
    history: list[dict]  # the log of every stage up to ``step``, saved with it


def load_checkpoint(out: pathlib.Path) -> Loaded:
    """:func:`load_run`'s config, stages and state, with the step and history of that state.

    A latest checkpoint that cannot be read is skipped for the one before it, with a warning
    naming both (nothing is moved or deleted).

    Raises:
      FileNotFoundError: ``out`` holds no run, or no complete checkpoint yet.
      ValueError: the config or every checkpoint is unreadable (naming the file).
    """
    out = pathlib.Path(out)
    config_path = out / checkpoint.CONFIG_NAME
    rundir.check_trained(out)
    try:
        config = registry.config_from_json(config_path.read_text())
    except (ValueError, TypeError) as err:
        raise ValueError(f"{config_path}: {err}") from None
    device = jax.local_devices()[0]
    stages = make_stages(config, sharding.make_mesh([device]))
    # The checkpoint's structure without computing it (an initial state takes seconds to build).
    one = jax.sharding.SingleDeviceSharding(device)
    like = jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=one),
                        jax.eval_shape(stages.initial_state))  # fmt: skip
    with checkpoint.manager(out, config.checkpoint_keep) as mngr:
        latest = checkpoint.restore_latest(mngr, like)
    if latest is None:
        raise FileNotFoundError(f"{out} has no complete checkpoint yet")
    step, state, history = latest
    return Loaded(config, stages, state, step, history)


def export_run(run_dir: pathlib.Path, out: pathlib.Path) -> dict:
    """Copies a run without its dataset and optimizer states, to share or move a trained model.

    ``out`` gets the run's files (config, history, metrics, figures) and a checkpoint of its
    latest step whose parameters are the run's, whose dataset is empty and whose optimizer states
    are fresh: a fraction of the run's size. It loads like the run (``load_run``, ``evaluate``,
    ``--run`` of ``ablate`` and ``rl``) but cannot be trained further (``run`` refuses it).
    Holds the locks of both directories.

    Returns:
      The content of ``out / EXPORT_NAME``: source, step, bytes before and after.
    """
    run_dir, out = pathlib.Path(run_dir), pathlib.Path(out)
    rundir.check_not_inside(out, run_dir, "the run")
    if out.exists() and (not out.is_dir() or any(p.name != rundir.LOCK for p in out.iterdir())):
        raise FileExistsError(f"--out {out} is not empty; choose another --out")
    rundir.check_trained(run_dir)
    with rundir.locked(run_dir, out):
        rundir.prepare(out, "export", resume=False, overwrite=False)
        loaded = load_checkpoint(run_dir)
        fresh = loaded.stages.initial_state()
        kept = {
            name: fresh[name] if name == "dataset" or name.endswith("_opt") else value
            for name, value in loaded.state.items()
        }
        for name in rundir.OWNED["train"]:
            path = run_dir / name
            if path.is_file():
                shutil.copy2(path, out / name)
        checkpoint.write_history(out, loaded.history)  # the exported step's
        with checkpoint.manager(out, 1) as mngr:
            checkpoint.save(mngr, loaded.step, kept, loaded.history)
        info = {
            "source": str(run_dir),
            "step": loaded.step,
            "checkpoint_bytes_source": _tree_bytes(run_dir / "checkpoints"),
            "checkpoint_bytes": _tree_bytes(out / "checkpoints"),
            "dataset": "empty",
            "optimizer_states": "fresh",
        }
        rundir.write_atomic(out / EXPORT_NAME, json.dumps(info, indent=2))
    return info


def _tree_bytes(root: pathlib.Path) -> int:
    return sum(f.stat().st_size for f in root.rglob("*") if f.is_file())
