"""Algorithm 1, end to end: the host loop (NOT pure: it logs, times, checkpoints).

:func:`run` is shared by both robots. An *experiment* (``ReacherExperiment`` here,
``hexapod_pipeline.HexapodExperiment``) says what a stage does; the loop prepares the run
directory, restores a checkpoint to resume from, compiles, runs the stages with a progress bar,
stops loudly on non-finite numbers, and checkpoints after every stage. Every random draw of a stage
comes from ``fold_in(key(seed), stage)``, so a resumed run repeats an uninterrupted one exactly.

Reacher stages (each ends with a checkpoint):
  0            collect ``random_samples`` random actions, train predictor, train proposer
  1..cycles    collect ``proposer_samples_per_cycle`` proposer actions + noise, train both again
  cycles + 1   train a fresh predictor on the whole dataset (paper: "from scratch"), then the
               proposer on it

Several devices (``sharding``; all local devices by default): each collection chunk's worlds,
each predictor minibatch of rows and each proposer step's batch of scenes are split over the
devices; parameters, optimizer states and the dataset are replicated, so every gradient is an
all-reduce. The three batch sizes must divide by the device count (checked before compiling).
"""

import dataclasses
import json
import logging
import pathlib
import shutil
import time
from typing import NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from mjx_affordance import checkpoint, configs, data, rundir, sharding, training

_PROPOSER_CHUNK = 100  # proposer steps per compiled call (one progress update each)
_log = logging.getLogger("mjx_affordance")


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


class Experiment(Protocol):
    """What :func:`run` needs of a robot's Algorithm 1."""

    config: object  # frozen dataclass with .validate() and .to_json()
    max_stages: int

    def initial_state(self) -> dict:
        """Parameters, optimizer states and an empty dataset (the checkpoint's structure)."""

    def compile(self, state: dict) -> dict:
        """Compiles the jitted functions ahead of time; returns {name: seconds}."""

    def run_stage(self, stage: int, state: dict, key, progress) -> tuple[dict, dict]:
        """One stage; returns the new state and its JSON-able log (seconds, losses, metrics)."""

    def finished(self, history: list[dict]) -> bool:
        """Whether the stages in ``history`` complete the run (before ``max_stages``)."""


def run(
    experiment: Experiment,
    out: pathlib.Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    show_progress: bool = True,
    max_stages: int | None = None,
) -> dict:
    """Runs (or resumes) an experiment's stages; returns the last state. Writes ``out``.

    Holds ``out``'s lock (``rundir.lock``) throughout.

    Args:
      resume: continue from the last complete checkpoint of the run in ``out`` (there must be
        one; with no complete checkpoint yet it starts from the first stage, and says so).
      overwrite: delete the run in ``out`` first (only the files a run writes, ``rundir.OWNED``).
      show_progress: a tqdm progress bar.
      max_stages: stop after this many stages of this call (resume later to finish).

    Raises:
      ValueError, FileExistsError, FileNotFoundError: ``out`` cannot take this run
        (``rundir.check_writable``; before anything is built or compiled).
      rundir.InUseError: another process holds ``out``.
    """
    config = experiment.config.validate()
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
        return _run_stages(experiment, out, resume, show_progress, max_stages)


def _run_stages(experiment, out, resume, show_progress, max_stages) -> dict:
    """:func:`run`'s loop over the stages, in a prepared and locked ``out``."""
    config = experiment.config
    state = experiment.initial_state()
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
        if experiment.finished(history) or first >= experiment.max_stages:
            return state
        compile_seconds = experiment.compile(state)
        root = jax.random.key(config.seed)
        last = (
            experiment.max_stages
            if max_stages is None
            else min(experiment.max_stages, first + max_stages)
        )
        progress = tqdm(range(first, last), desc="stages", disable=not show_progress)
        for stage in progress:
            state, log = experiment.run_stage(
                stage, state, jax.random.fold_in(root, stage), progress
            )
            log = {"stage": stage, **log}
            if stage == first:
                log["compile_s"] = {**compile_seconds, **log.get("compile_s", {})}
            raise_if_not_finite(log, stage, "the stage's results")
            raise_if_state_not_finite(state, stage)
            history = [*history, log]
            checkpoint.save(mngr, stage, state, history)  # parameters and history: one step
            checkpoint.write_history(out, history)
            if experiment.finished(history):
                break
        progress.close()
    return state


@dataclasses.dataclass
class _Compiled:
    """The run's jitted functions, compiled once ahead of time (timed apart from the work)."""

    sim: data.ReacherSimulator
    sample_scenes: object
    proposer_actions: object
    predictor_epoch: object
    test_mse: object
    split_order: object
    proposer_steps: object
    seconds: dict


def proposer_actions(model, config, params, images, key):
    """The original's proposer data: the proposer's action at a random grid point of each image,
    plus ``proposer_noise`` * U(-1, 1), clipped. images [N, 24, 24] -> actions [N, 8]."""
    n = images.shape[0]
    point_key, noise_key = jax.random.split(key)
    points = jax.random.randint(point_key, (n,), 0, model.grid.shape[0])
    noise = jax.random.uniform(noise_key, (n, 8), minval=-1.0, maxval=1.0)

    def one(image, point, eps):
        action = training.propose_grid(model, params, image)[point]
        return jnp.clip(action + config.proposer_noise * eps, -1.0, 1.0)

    return jax.vmap(one)(images, points, noise)


def _compile(
    config: configs.ReacherConfig, model: training.ReacherModel, state, opt, mesh=None
) -> _Compiled:
    """Compiles the run's programs for the shardings they will see (``mesh``: module docstring)."""
    batch = config.collect_batch
    predictor_opt, proposer_opt = opt
    epoch = training.make_predictor_epoch(
        model, predictor_opt, config.predictor_batch, config.test_size
    )
    test_mse = training.make_test_mse(model, config.test_size)
    steps = training.make_proposer_steps(model, proposer_opt, config, _PROPOSER_CHUNK)
    key = jax.random.key(0)
    dataset = state["dataset"]
    params = state["params"]
    order = sharding.replicate(jnp.zeros(dataset.capacity, jnp.int32), mesh)
    images = sharding.shard_batch(jnp.zeros((batch,) + dataset.images.shape[1:]), mesh)
    seconds = {}
    compiled = {}
    for name, fn, args in [
        ("sample_scenes", lambda k: data.sample_scenes(k, batch), (key,)),
        ("proposer_actions", lambda p, i, k: proposer_actions(model, config, p, i, k),
         (params, images, key)),
        ("split_order", training.split_order, (key, dataset)),
        ("predictor_epoch", epoch,
         (params["predictor"], state["predictor_opt"], dataset, order, key)),
        ("test_mse", test_mse, (params["predictor"], dataset, order)),
        ("proposer_steps", steps,
         (params["proposer"], state["proposer_opt"], params["predictor"], dataset, key)),
    ]:  # fmt: skip
        start = time.perf_counter()
        with sharding.use(mesh):  # constrain_batch in the epoch and the steps splits their rows
            compiled[name] = jax.jit(fn).lower(*args).compile()
        seconds[name] = time.perf_counter() - start
    sim = data.make_reacher_simulator(config, batch, mesh)
    return _Compiled(sim=sim, **compiled, seconds=seconds)


def initial_state(config: configs.ReacherConfig, model: training.ReacherModel, opt) -> dict:
    """Parameters, optimizer states and an empty dataset (padded by one collection chunk)."""
    params = training.init_params(model, jax.random.fold_in(jax.random.key(config.seed), 10**6))
    predictor_opt, proposer_opt = opt
    return {
        "params": params,
        "predictor_opt": predictor_opt.init(params["predictor"]),
        "proposer_opt": proposer_opt.init(params["proposer"]),
        "dataset": data.empty_reacher_dataset(config.capacity),
    }


def _collect(compiled: _Compiled, key, n: int, dataset, stage: int, params=None, mesh=None):
    """Adds ``n`` samples in new random scenes: random actions, or the proposer's plus noise.

    With a ``mesh``, the worlds are split over its devices and the rows replicated for the dataset.
    """
    done = 0
    while done < n:
        scene_key, act_key = jax.random.split(jax.random.fold_in(key, done))
        scenes = compiled.sample_scenes(scene_key)
        images = compiled.sim.images(scenes)
        if params is None:
            actions = data.random_actions(act_key, images.shape[0])
        else:
            actions = compiled.proposer_actions(params, images, act_key)
        outcomes = compiled.sim.outcomes(scenes, actions)
        raise_if_not_finite(
            {"physics outcome": outcomes}, stage, "collection", f", samples from {done}"
        )
        take = min(n - done, actions.shape[0])
        rows = sharding.replicate((images[:take], actions[:take], outcomes[:take]), mesh)
        dataset = data.add(dataset, *rows)
        done += take
    jax.block_until_ready(dataset.size)
    return dataset


def _train_predictor(
    config, compiled, state, key, epochs: int, progress, stage: int = -1
) -> tuple[dict, dict]:
    dataset = state["dataset"]
    order = compiled.split_order(jax.random.fold_in(key, 0), dataset)
    params, opt_state = state["params"]["predictor"], state["predictor_opt"]
    train_mse = []
    for epoch in range(epochs):
        lr = config.predictor_lr if epoch < epochs / 2 else config.predictor_lr_late
        hyperparams = {**opt_state.hyperparams, "learning_rate": jnp.asarray(lr, jnp.float32)}
        opt_state = opt_state._replace(hyperparams=hyperparams)
        params, opt_state, loss = compiled.predictor_epoch(
            params, opt_state, dataset, order, jax.random.fold_in(key, epoch + 1)
        )
        train_mse.append(float(loss))
        raise_if_not_finite(
            {"predictor train loss": train_mse[-1]}, stage, "predictor training", f", epoch {epoch}"
        )
        progress.set_postfix(stage="predictor", epoch=epoch, train_mse=f"{train_mse[-1]:.4f}")
    test = float(compiled.test_mse(params, dataset, order))
    new = {**state, "params": {**state["params"], "predictor": params}, "predictor_opt": opt_state}
    return new, {"predictor_train_mse": train_mse, "predictor_test_mse": test}


def _train_proposer(config, compiled, state, key, progress, stage: int = -1) -> tuple[dict, dict]:
    params, opt_state = state["params"]["proposer"], state["proposer_opt"]
    history = {"loss": [], "spread": [], "smoothness": [], "grad_norm": []}
    for chunk in range(-(-config.proposer_steps // _PROPOSER_CHUNK)):
        params, opt_state, metrics = compiled.proposer_steps(
            params, opt_state, state["params"]["predictor"], state["dataset"],
            jax.random.fold_in(key, chunk),
        )  # fmt: skip
        metrics = jax.device_get(metrics)
        raise_if_steps_not_finite(metrics, history, stage, chunk, _PROPOSER_CHUNK)
        for name in history:
            history[name].append(float(np.mean(metrics[name])))
        progress.set_postfix(stage="proposer", step=(chunk + 1) * _PROPOSER_CHUNK,
                             spread=f"{history['spread'][-1]:.4f}")  # fmt: skip
    new = {**state, "params": {**state["params"], "proposer": params}, "proposer_opt": opt_state}
    return new, {f"proposer_{name}": values for name, values in history.items()}


class ReacherExperiment:
    """The reacher's Algorithm 1 (module docstring) for :func:`run`."""

    def __init__(self, config: configs.ReacherConfig, mesh: jax.sharding.Mesh | None = None):
        """``mesh``: the devices to split batches over; default all local devices."""
        self.config = config.validate()
        self.mesh = sharding.make_mesh() if mesh is None else mesh
        sharding.check_divisible(
            self.mesh, collect_batch=config.collect_batch, predictor_batch=config.predictor_batch,
            proposer_batch=config.proposer_batch,
        )  # fmt: skip
        self.model = training.make_reacher_model(config)
        self.opt = training.make_optimizers(config)
        self.max_stages = config.cycles + 2
        self.compiled = None

    def initial_state(self) -> dict:
        return sharding.replicate(initial_state(self.config, self.model, self.opt), self.mesh)

    def compile(self, state: dict) -> dict:
        self.compiled = _compile(self.config, self.model, state, self.opt, self.mesh)
        return self.compiled.seconds

    def finished(self, history: list[dict]) -> bool:
        return len(history) >= self.max_stages

    def run_stage(self, stage: int, state: dict, key, progress) -> tuple[dict, dict]:
        config, compiled = self.config, self.compiled
        log = {"compile_s": {}, "sim": type(compiled.sim).__name__}
        start = time.perf_counter()
        sim_compile_before = sum(compiled.sim.compile_seconds.values())
        if stage == 0:
            state["dataset"] = _collect(
                compiled, jax.random.fold_in(key, 1), config.random_samples, state["dataset"],
                stage, mesh=self.mesh,
            )  # fmt: skip
        elif stage <= config.cycles:
            state["dataset"] = _collect(
                compiled, jax.random.fold_in(key, 1), config.proposer_samples_per_cycle,
                state["dataset"], stage, state["params"], self.mesh,
            )  # fmt: skip
        else:  # final: a fresh predictor on the whole dataset
            fresh = self.initial_state()
            state["params"] = {**state["params"], "predictor": fresh["params"]["predictor"]}
            state["predictor_opt"] = fresh["predictor_opt"]
        sim_compile = sum(compiled.sim.compile_seconds.values()) - sim_compile_before
        log["collect_s"] = time.perf_counter() - start - sim_compile
        if sim_compile:
            log["compile_s"] = dict(compiled.sim.compile_seconds)
        log["dataset_size"] = int(state["dataset"].size)
        start = time.perf_counter()
        last = stage == self.max_stages - 1
        epochs = config.final_predictor_epochs if last else config.predictor_epochs
        state, predictor_log = _train_predictor(
            config, compiled, state, jax.random.fold_in(key, 2), epochs, progress, stage
        )
        log["predictor_s"] = time.perf_counter() - start
        raise_if_not_finite(predictor_log, stage, "predictor training")
        start = time.perf_counter()
        state, proposer_log = _train_proposer(
            config, compiled, state, jax.random.fold_in(key, 3), progress, stage
        )
        log["proposer_s"] = time.perf_counter() - start
        raise_if_not_finite(proposer_log, stage, "proposer training")
        return state, {**log, **predictor_log, **proposer_log}


def train_reacher(
    config: configs.ReacherConfig,
    out: pathlib.Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    show_progress: bool = True,
    max_stages: int | None = None,
) -> dict:
    """Runs (or resumes) Algorithm 1 on the reacher; returns the last state (see :func:`run`)."""
    return run(
        ReacherExperiment(config), out, resume=resume, overwrite=overwrite,
        show_progress=show_progress, max_stages=max_stages,
    )  # fmt: skip


def make_experiment(config, mesh: jax.sharding.Mesh | None = None) -> Experiment:
    """The experiment of a config of either robot (``mesh``: default all local devices)."""
    if config.robot == "hexapod":
        from mjx_affordance import hexapod_pipeline

        return hexapod_pipeline.HexapodExperiment(config, mesh)
    return ReacherExperiment(config, mesh)


def train(config, out: pathlib.Path, **kwargs) -> dict:
    """Runs (or resumes) Algorithm 1 for a config of either robot (keywords as :func:`run`)."""
    return run(make_experiment(config), out, **kwargs)


def load_run(out: pathlib.Path) -> tuple[object, Experiment, dict]:
    """The config, experiment and latest checkpointed state of a run directory (either robot).

    On ONE device (the first local one), whatever the devices the run was trained on: evaluation
    is not split, and the batch sizes need not divide by this machine's device count.
    """
    loaded = load_checkpoint(out)
    return loaded.config, loaded.experiment, loaded.state


class Loaded(NamedTuple):
    """A run's latest readable checkpoint (:func:`load_checkpoint`)."""

    config: object
    experiment: Experiment
    state: dict
    step: int
    history: list[dict]  # the log of every stage up to ``step``, saved with it


def load_checkpoint(out: pathlib.Path) -> Loaded:
    """:func:`load_run`'s config, experiment and state, with the step and history of that state.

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
        config = configs.config_from_json(config_path.read_text())
    except (ValueError, TypeError) as err:
        raise ValueError(f"{config_path}: {err}") from None
    experiment = make_experiment(config, sharding.make_mesh(jax.local_devices()[:1]))
    with checkpoint.manager(out, config.checkpoint_keep) as mngr:
        latest = checkpoint.restore_latest(mngr, experiment.initial_state())
    if latest is None:
        raise FileNotFoundError(f"{out} has no complete checkpoint yet")
    step, state, history = latest
    return Loaded(config, experiment, state, step, history)


EXPORT_NAME = "export.json"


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
        fresh = loaded.experiment.initial_state()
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


def load_reacher_run(
    out: pathlib.Path,
) -> tuple[configs.ReacherConfig, training.ReacherModel, dict]:
    """The config, model and latest checkpointed state of a reacher run directory."""
    config, experiment, state = load_run(out)
    if config.robot != "reacher":
        raise ValueError(f"{out} holds a {config.robot} run, not a reacher run")
    return config, experiment.model, state
