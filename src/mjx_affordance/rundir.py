"""Directories the package writes: the marker that names them, the files they own, their lock.

Every directory that ``train``, ``export``, ``ablate`` or ``rl`` writes holds ``run.json`` (the
package's name and version, and the directory's kind). Only a directory with that marker is ever
resumed into or overwritten, and ``--overwrite`` deletes only the files of :data:`OWNED` for its
kind: anything else a user put there stays. A writer holds the directory's lock (``.lock``, an
OS file lock released by the kernel when its process dies, so a killed run never leaves a stale
lock); a second writer fails at once, naming the holder's PID.

Runs made before the marker existed (``config.json`` beside ``checkpoints/``) still load,
evaluate and resume (the marker is added); they are never overwritten.
"""

import contextlib
import json
import os
import pathlib
import shutil

import filelock

from mjx_affordance._version import __version__

MARKER = "run.json"
LOCK = ".lock"
PACKAGE = "mjx_affordance"
KINDS = ("train", "export", "ablation", "rl")

_TRAIN = (
    "config.json", "history.json", "metrics.json", "checkpoints", "train.log",
    # evaluation.py's figures (reacher; hexapod)
    "outcome_grid_free.png", "aware_vs_blind.png", "training_curves.png",
    "outcome_grid.png", "walks.png", "gaits.gif",
)  # fmt: skip
# What each kind's writers create (``--overwrite`` deletes these, and their ``.tmp`` files, only).
OWNED = {
    "train": _TRAIN,
    "export": (*_TRAIN, "export.json"),
    "ablation": ("config.json", "metrics.json", "spread_vs_physics_steps.png", "runs"),
    "rl": ("config.json", "history.json", "interface.json", "metrics.json", "learning_curves.png"),
}
_NOUNS = {"train": "training run", "export": "exported run", "ablation": "ablation results",
          "rl": "RL results"}  # fmt: skip
_DESCRIBED = {"train": "a training run", "export": "an exported run",
              "ablation": "ablation results", "rl": "RL results"}  # fmt: skip


class InUseError(RuntimeError):
    """Another process holds the directory's lock."""


def read_json(path: pathlib.Path):
    """The JSON content of ``path``; ValueError naming the file if it is not JSON."""
    path = pathlib.Path(path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(
            f"{path} is not valid JSON ({err}); it was not written completely"
        ) from None


def marker(out: pathlib.Path) -> dict | None:
    """The content of ``out``'s marker, or None if it has none.

    Raises:
      ValueError: the marker is unreadable or was not written by this package.
    """
    path = pathlib.Path(out) / MARKER
    if not path.is_file():
        return None
    content = read_json(path)
    if not isinstance(content, dict) or content.get("package") != PACKAGE:
        raise ValueError(f"{path} was not written by {PACKAGE}; choose another directory")
    if content.get("kind") not in KINDS:
        raise ValueError(f"{path} names an unknown kind {content.get('kind')!r}")
    return content


def kind(out: pathlib.Path) -> str | None:
    """The kind of directory ``out`` is: a marker's kind, "train" for a run saved before the
    marker existed (``config.json`` and ``checkpoints/``), or None."""
    out = pathlib.Path(out)
    found = marker(out)
    if found is not None:
        return found["kind"]
    legacy_train = (out / "config.json").is_file() and (out / "checkpoints").is_dir()
    if legacy_train:
        return "export" if (out / "export.json").is_file() else "train"
    return None


def check_trained(path: pathlib.Path) -> None:
    """FileNotFoundError unless ``path`` holds a training run or an exported one (what
    ``evaluate``, ``export`` and ``--run`` read)."""
    path = pathlib.Path(path)
    if kind(path) not in ("train", "export") or not (path / "config.json").is_file():
        raise FileNotFoundError(f"{path} holds no run (no {MARKER} of a training or exported run)")


def write_marker(out: pathlib.Path, kind_: str) -> None:
    """Writes ``out/run.json`` for a directory of ``kind_``."""
    content = {"package": PACKAGE, "version": __version__, "kind": kind_}
    write_atomic(pathlib.Path(out) / MARKER, json.dumps(content, indent=2))


def write_atomic(path: pathlib.Path, text: str) -> None:
    """Writes ``text`` to ``path`` through a temporary file and a rename (a kill leaves either the
    old file or the new one, never a part)."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as file:
        file.write(text)
        file.flush()
        os.fsync(file.fileno())
    os.replace(tmp, path)


def check_not_inside(out: pathlib.Path, source: pathlib.Path, what: str = "--run") -> None:
    """ValueError if ``out`` is ``source`` or inside it (results must not land in the run they
    read)."""
    out_path, source_path = pathlib.Path(out).resolve(), pathlib.Path(source).resolve()
    if out_path == source_path or source_path in out_path.parents:
        raise ValueError(
            f"--out {out} is {'' if out_path == source_path else 'inside '}{what} {source}: "
            "choose an --out outside it"
        )


def check_writable(out: pathlib.Path, kind_: str, *, resume: bool, overwrite: bool) -> None:
    """Refuses, before anything is written or compiled, what :func:`prepare` would refuse.

    Raises:
      ValueError: ``resume`` with ``overwrite``; ``out`` holds another kind of directory.
      FileExistsError: ``out`` is a file; holds results and neither flag is given; is not empty
        and was not written by the package (never deleted, even with ``overwrite``).
      FileNotFoundError: ``resume`` and ``out`` holds nothing to resume.
    """
    out = pathlib.Path(out)
    if resume and overwrite:
        raise ValueError("--resume and --overwrite exclude each other: choose one")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} is a file, not a directory")
    found = kind(out) if out.is_dir() else None
    described = _DESCRIBED[kind_]
    if found is not None and found != kind_:
        raise ValueError(f"{out} holds {_DESCRIBED[found]}, not {described}: choose another --out")
    if found is None:
        if resume:
            raise FileNotFoundError(
                f"{out} holds no {_NOUNS[kind_]} to resume (no {MARKER}); drop --resume to "
                "start one"
            )
        if out.is_dir() and any(not _ours(p) for p in out.iterdir()):
            raise FileExistsError(
                f"{out} is not empty and was not written by {PACKAGE} (no {MARKER}); nothing in "
                "it is deleted: choose another --out"
            )
        return
    if marker(out) is None and overwrite:
        raise FileExistsError(
            f"{out} holds {described} saved without a {MARKER} marker; --overwrite deletes only "
            "what the package marked as its own: delete it yourself or choose another --out"
        )
    if not (resume or overwrite):
        raise FileExistsError(
            f"{out} already holds {described}; pass --resume to continue it or --overwrite to "
            "replace it"
        )


def _ours(path: pathlib.Path) -> bool:
    """Whether ``path`` inside a directory is the package's own: the lock, or a directory with a
    marker (the run that ``ablate`` or ``rl`` trains into ``OUT/run`` or ``OUT/proposer``)."""
    if path.name == LOCK:
        return True
    return path.is_dir() and (path / MARKER).is_file()


def prepare(out: pathlib.Path, kind_: str, *, resume: bool, overwrite: bool) -> None:
    """Makes ``out`` ready for a writer of ``kind_`` (the caller holds its :func:`lock`):
    :func:`check_writable`, then ``overwrite`` deletes the files of ``OWNED[kind_]``, and the
    marker is written."""
    check_writable(out, kind_, resume=resume, overwrite=overwrite)
    out = pathlib.Path(out)
    if overwrite:
        delete_owned(out, kind_)
    out.mkdir(parents=True, exist_ok=True)
    write_marker(out, kind_)


def delete_owned(out: pathlib.Path, kind_: str) -> None:
    """Deletes the files and folders of ``OWNED[kind_]`` (and their ``.tmp`` files) in ``out``,
    then its marker; nothing else."""
    out = pathlib.Path(out)
    for name in OWNED[kind_]:
        stem, dot, suffix = name.rpartition(".")
        partial = f"{stem}.tmp.{suffix}" if dot else f"{name}.tmp"  # video.py's videos
        for path in (out / name, out / f"{name}.tmp", out / partial):
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            elif path.exists() or path.is_symlink():
                path.unlink()
    (out / MARKER).unlink(missing_ok=True)


_held: dict[pathlib.Path, int] = {}  # the locks this process holds: path -> depth


@contextlib.contextmanager
def lock(out: pathlib.Path):
    """Holds ``out``'s lock (creating ``out``) while the block runs; re-entrant within a process
    (a command that locks a directory may call a function that locks it again).

    Raises:
      InUseError: another process holds it; the message names its PID.
    """
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = (out / LOCK).resolve()
    if path in _held:
        _held[path] += 1
        try:
            yield
        finally:
            _held[path] -= 1
        return

    def record_pid(fd: int) -> None:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)

    held = filelock.FileLock(path, timeout=0, on_acquired=record_pid, preserve_lock_file=True)
    try:
        held.acquire()
    except filelock.Timeout:
        pid = path.read_text().strip() or "unknown"
        raise InUseError(
            f"{out} is in use by another mjx-affordance process (PID {pid}); wait for it to end "
            "or stop it"
        ) from None
    _held[path] = 1
    try:
        yield
    finally:
        del _held[path]
        held.release()


@contextlib.contextmanager
def locked(*dirs: pathlib.Path):
    """Holds the locks of every directory of ``dirs`` (in order) while the block runs."""
    with contextlib.ExitStack() as stack:
        for out in dirs:
            stack.enter_context(lock(out))
        yield
