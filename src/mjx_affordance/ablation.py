"""``mjx-affordance ablate``: the proposer trained through learned, true and hybrid dynamics.

From ONE trained run (its predictor and config, ``pipeline.load_run``) every mode
(rollouts.MODES) trains fresh proposers for the same seeds: seed s starts every mode from the
same initial proposer (``proposer.init(fold_in(key(s), 1))``), the same start (the reacher's pool
of training scenes, the hexapod's rest state) and the same minibatch keys, for the same number of
updates, with the run's proposer optimizer. One compiled program per mode runs ``eval_every``
updates of all seeds at once (``jax.vmap`` over seeds, or ``lax.map`` on the CPU where batched
LAPACK calls must stay small). Between programs the TRUE spread of every seed's grid is probed
(reacher: the obstacle-free scene; hexapod: the grid's gaits from rest), and at the end every
proposer is evaluated with the run's true-simulator metrics (metrics.evaluate_reacher /
evaluate_hexapod).

Updates whose gradient is not finite are skipped (``optax.apply_if_finite``) and counted. This is
the host loop: NOT pure (it times, probes and writes files).

Every finished mode is kept in ``OUT/modes/<mode>.json``; ``--resume`` trains only the missing
ones. Writes ``OUT/config.json`` (the ablation's and the run's settings), ``OUT/metrics.json``
(per mode: mean and standard deviation over seeds of every metric, physics steps, wall-clock,
gradient norms; ``seeds``), ``OUT/history.json`` (per mode and seed: the training objective's
spread, gradient norm and loss after every update, and the probed true spread) and
``OUT/spread_vs_updates.png`` (the probed and training spreads and the gradient norm against
updates).
"""

import dataclasses
import json
import math
import pathlib
import time
import typing
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from mujoco import mjx

from mjx_affordance import (
    ablation_results,
    checkpoint,
    configs,
    data,
    hexapod_training,
    losses,
    metrics,
    pipeline,
    platform,
    rollouts,
    rundir,
    training,
)
from mjx_affordance.envs import hexapod, reacher

Robot = Literal["reacher", "hexapod"]
SeedBatching = Literal["auto", "vmap", "map"]
_POOL_STREAM = 777_777  # fold_in index of the reacher's training scenes
_NEVER_GIVE_UP = 2**30  # apply_if_finite: never apply a non-finite update


@dataclasses.dataclass(frozen=True)
class AblationConfig:
    """The ablation's settings (static; the trained run supplies everything else)."""

    robot: Robot = "reacher"
    modes: tuple[str, ...] = rollouts.MODES
    seeds: int = 3  # proposers per mode (seeds first_seed, first_seed + 1, ...)
    first_seed: int = 0
    steps: int = 200  # proposer updates per mode and seed
    eval_every: int = 20  # updates per compiled call; the true spread is probed after each
    grid_side: int | None = None  # None: the run's
    proposer_batch: int | None = None  # reacher scenes per update; None: the run's
    proposer_lr: float | None = None  # None: the run's
    eval_scenes: int | None = None  # reacher: obstacle scenes of each evaluation; None: the run's
    walk_targets: int | None = None  # hexapod: walk targets of each evaluation; None: the run's
    scene_pool: int = 256  # reacher training scenes, the same for every mode and seed
    seed_batching: SeedBatching = "auto"  # auto: lax.map on the CPU, vmap elsewhere
    # Compile with XLA's lowest optimisation effort: 2-3x faster compiles of the MJX gradient
    # programs on a CPU, ~3x slower execution (smoke runs, tests).
    fast_compile: bool = False
    evaluate: bool = True  # the full true-simulator metrics of every result
    gradient: rollouts.GradientOptions = rollouts.GradientOptions()

    def validate(self) -> "AblationConfig":
        """Raises ValueError naming the first bad field (before anything is compiled)."""
        if self.robot not in ("reacher", "hexapod"):
            raise ValueError(f"robot must be reacher or hexapod, got {self.robot!r}")
        if not self.modes:
            raise ValueError("modes must name at least one mode")
        for mode in self.modes:
            rollouts.check_mode(mode)
        if len(set(self.modes)) != len(self.modes):
            raise ValueError(f"modes must not repeat, got {self.modes}")
        for name, low in (("seeds", 1), ("steps", 1), ("eval_every", 1), ("scene_pool", 1),
                          ("first_seed", 0)):  # fmt: skip
            _integer(self, name, low)
        if self.steps % self.eval_every:
            raise ValueError(
                f"steps ({self.steps}) must be a multiple of eval_every ({self.eval_every})"
            )
        for name, low in (("grid_side", 2), ("proposer_batch", 1), ("eval_scenes", 1),
                          ("walk_targets", 1)):  # fmt: skip
            if getattr(self, name) is not None:
                _integer(self, name, low)
        for name, robot in (("proposer_batch", "reacher"), ("eval_scenes", "reacher"),
                            ("walk_targets", "hexapod")):  # fmt: skip
            if getattr(self, name) is not None and self.robot != robot:
                raise ValueError(f"{name} is a {robot} setting, not a {self.robot} one")
        lr = self.proposer_lr
        if lr is not None and not (isinstance(lr, int | float) and 0 < lr < math.inf):
            raise ValueError(f"proposer_lr must be > 0 and finite, got {lr}")
        if self.seed_batching not in ("auto", "vmap", "map"):
            raise ValueError(f"seed_batching must be auto, vmap or map, got {self.seed_batching!r}")
        self.gradient.validate()
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @property
    def seed_ids(self) -> list[int]:
        """The seeds: first_seed, first_seed + 1, ... (``seeds`` of them)."""
        return list(range(self.first_seed, self.first_seed + self.seeds))


def _integer(config, name: str, low: int) -> None:
    value = getattr(config, name)
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def config_with_overrides(items: tuple[str, ...] = (), **fields) -> AblationConfig:
    """An AblationConfig from keyword fields and ``FIELD=VALUE`` strings (``gradient.FIELD``
    for a GradientOptions field), validated."""
    hints = typing.get_type_hints(AblationConfig)
    grad_hints = typing.get_type_hints(rollouts.GradientOptions)
    gradient = {}
    for item in items:
        name, sep, text = item.partition("=")
        prefix, _, sub = name.partition(".")
        if sep and prefix == "gradient" and sub in grad_hints:
            gradient[sub] = configs.parse_value(item, name, grad_hints[sub], text)
        elif sep and name in hints and name != "gradient":
            fields[name] = configs.parse_value(item, name, hints[name], text)
        else:
            allowed = sorted(set(hints) - {"gradient"}) + [f"gradient.{g}" for g in grad_hints]
            raise ValueError(f"bad --set {item!r}: expected FIELD=VALUE with FIELD in {allowed}")
    base = fields.pop("gradient", rollouts.GradientOptions())
    fields["gradient"] = dataclasses.replace(base, **gradient)
    return AblationConfig(**fields).validate()


# ---- one robot's ingredients ------------------------------------------------------------------


@struct.dataclass
class SceneSet:
    """Training scenes of the reacher (``training.make_proposer_steps`` samples its rows).

    Attributes:
      images: [N, 24, 24] rest depth images.
      scenes: ``reacher.Scene`` with leaves [N, ...].
      size: [] int32, N.
    """

    images: jax.Array
    scenes: reacher.Scene
    size: jax.Array


def _stack(trees: list):
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)


def _index(tree, i: int):
    return jax.tree.map(lambda x: x[i], tree)


def _min_spacing(points: np.ndarray) -> float:
    return float(np.sqrt(losses.min_pairwise_distance(jnp.asarray(points))))


class _Reacher:
    """The reacher's rollouts, optimizer, batch, probe and evaluation for the ablation."""

    def __init__(self, run_config, predictor_params, ablation: AblationConfig):
        overrides = {
            name: getattr(ablation, name)
            for name in ("grid_side", "proposer_batch", "proposer_lr", "eval_scenes")
            if getattr(ablation, name) is not None
        }
        self.config = dataclasses.replace(run_config, **overrides).validate()
        self.model = training.make_reacher_model(self.config)
        self.predictor = predictor_params
        self.options = ablation.gradient
        self.sim = data.make_reacher_simulator(self.config)
        key = jax.random.fold_in(jax.random.key(self.config.seed), _POOL_STREAM)
        scenes = data.sample_scenes(key, ablation.scene_pool)
        images = self.sim.images(scenes)
        self.batch = SceneSet(images, scenes, jnp.asarray(ablation.scene_pool, jnp.int32))
        self.free_image = self.sim.images(jax.tree.map(lambda x: x[None], reacher.empty_scene()))
        needs_physics = any(mode != "learned" for mode in ablation.modes)
        self.physics = rollouts.make_reacher_physics(self.options) if needs_physics else None
        self.optimizer = optax.apply_if_finite(
            training.proposer_optimizer(self.config), _NEVER_GIVE_UP
        )
        g = self.model.grid.shape[0]
        self._propose = jax.jit(
            jax.vmap(
                lambda p, image: training.propose_grid(
                    self.model, {"predictor": self.predictor, "proposer": p}, image
                ),
                in_axes=(0, None),
            )
        )
        self._free_scenes = jax.tree.map(lambda x: jnp.repeat(x[None], g, 0), reacher.empty_scene())

    def init_proposer(self, key):
        return self.model.nets.proposer.init(key)

    def shared(self):
        """The arguments every seed shares: (predictor params, training scenes)."""
        return self.predictor, self.batch

    def steps(self, mode: str, n: int):
        """``one(shared, params, opt_state, extra, key)``: ``n`` updates of ONE seed."""
        rollout = rollouts.reacher_rollout(mode, self.physics, self.options)
        steps = training.make_proposer_steps(self.model, self.optimizer, self.config, n, rollout)

        def one(shared, params, opt_state, extra, key):
            predictor, batch = shared
            params, opt_state, step_metrics = steps(params, opt_state, predictor, batch, key)
            return params, opt_state, extra, step_metrics

        return one

    def initial_extra(self):
        return jnp.zeros((), bool)  # no per-seed state beyond params and optimizer

    def physics_steps_per_update(self, mode: str) -> int:
        g = self.model.grid.shape[0]
        per_scene = (
            0
            if mode == "learned"
            else rollouts.reacher_physics_steps(mode, self.physics, self.options, g)
        )
        return self.config.proposer_batch * per_scene

    def probe(self, proposer_params) -> np.ndarray:
        """True min spacing [S] of every seed's grid tips in the obstacle-free scene."""
        actions = self._propose(proposer_params, self.free_image[0])  # [S, G, 8]
        s, g = actions.shape[:2]
        scenes = jax.tree.map(lambda x: jnp.tile(x, (s,) + (1,) * (x.ndim - 1)), self._free_scenes)
        tips = np.asarray(self.sim.outcomes(scenes, actions.reshape(s * g, 8)))[:, training.TIP]
        return np.array([_min_spacing(t) for t in tips.reshape(s, g, 3)])

    def evaluate(self, proposer_params) -> dict:
        params = {"predictor": self.predictor, "proposer": proposer_params}
        values, _ = metrics.evaluate_reacher(self.config, self.model, params, self.sim)
        return values


class _Hexapod:
    """The hexapod's rollouts, optimizer, start, probe and evaluation for the ablation."""

    def __init__(self, run_config, predictor_params, ablation: AblationConfig):
        from mjx_affordance import hexapod_sim

        overrides = {
            name: getattr(ablation, name)
            for name in ("grid_side", "proposer_lr", "walk_targets")
            if getattr(ablation, name) is not None
        }
        self.config = dataclasses.replace(run_config, **overrides).validate()
        self.model = hexapod_training.make_hexapod_model(self.config)
        self.predictor = predictor_params
        self.options = ablation.gradient
        # The config's physics backend (C MuJoCo on a CPU) for the probes and the evaluation.
        self.sim = hexapod_sim.make_simulator(
            self.config, self.model.nets.proposer.apply, self.model.grid
        )
        rest = jnp.asarray(self.sim.start_state)
        self.start = hexapod.relative_sensors(rest, rest)
        needs_physics = any(mode != "learned" for mode in ablation.modes)
        self.physics = (
            rollouts.make_hexapod_physics(
                self.options, _mjx_start(self.sim), velocity=self.config.sensor_velocity
            )
            if needs_physics
            else None
        )
        _, proposer_opt = hexapod_training.make_optimizers(self.config)
        self.optimizer = optax.apply_if_finite(proposer_opt, _NEVER_GIVE_UP)

    def init_proposer(self, key):
        return self.model.nets.proposer.init(key)

    def shared(self):
        """The arguments every seed shares: (predictor params, start state [24])."""
        return self.predictor, self.start

    def steps(self, mode: str, n: int):
        """``one(shared, params, opt_state, latch, key)``: ``n`` updates of ONE seed."""
        rollout = rollouts.hexapod_rollout(mode, self.physics, self.options)
        steps = hexapod_training.make_proposer_steps(
            self.model, self.optimizer, self.config, n, rollout
        )

        def one(shared, params, opt_state, on, key):
            predictor, start = shared
            return steps(params, opt_state, predictor, start, on, key)

        return one

    def initial_extra(self):
        return jnp.zeros((), bool)  # the uncertainty regulariser's latch

    def physics_steps_per_update(self, mode: str) -> int:
        if mode == "learned":
            return 0
        g = self.model.grid.shape[0]
        return rollouts.hexapod_physics_steps(
            mode, self.physics, self.options, g, self.config.horizon
        )

    def probe(self, proposer_params) -> np.ndarray:
        """True min spacing [S] of every seed's final grid displacements from rest."""
        n = jax.tree.leaves(proposer_params)[0].shape[0]
        spacing = []
        for i in range(n):
            outcome = self.sim.grid_outcomes(_index(proposer_params, i), self.config.horizon)
            spacing.append(_min_spacing(np.asarray(outcome["displacement"])))
        return np.array(spacing)

    def evaluate(self, proposer_params) -> dict:
        params = {"predictor": self.predictor, "proposer": proposer_params}
        values, _ = metrics.evaluate_hexapod(self.config, self.model, params, self.sim)
        return values


def _mjx_start(sim) -> mjx.Data:
    """The simulator's settled rest state as ONE world's ``mjx.Data`` (the C backend keeps it as
    a (time, qpos, qvel) row: the MJX data is made from its qpos and qvel)."""
    if isinstance(sim.start_data, mjx.Data):
        return sim.start_data
    model = hexapod.make_model()
    state = np.asarray(sim.start_data, np.float64)
    nq, nv = model.nq, model.nv
    data = mjx.make_data(model)
    return data.replace(
        qpos=jnp.asarray(state[1 : 1 + nq], data.qpos.dtype),
        qvel=jnp.asarray(state[1 + nq : 1 + nq + nv], data.qvel.dtype),
    )


def _batched(one, how: str):
    """``one(shared, params, opt_state, extra, key)`` over a leading seed axis of every argument
    but ``shared``."""
    if how == "vmap":
        return jax.vmap(one, in_axes=(None, 0, 0, 0, 0))
    return lambda shared, *args: jax.lax.map(lambda a: one(shared, *a), args)


def seed_batching(ablation: AblationConfig) -> str:
    """The seed batching in effect: ``auto`` is ``map`` on the CPU, else ``vmap``."""
    if ablation.seed_batching != "auto":
        return ablation.seed_batching
    return "map" if jax.default_backend() == "cpu" else "vmap"


FAST_COMPILE_OPTIONS = {  # XLA's lowest optimisation effort (AblationConfig.fast_compile)
    "exec_time_optimization_effort": -1.0,
    "xla_backend_optimization_level": 0,
    "xla_llvm_disable_expensive_passes": True,
}


def train_modes(
    robot, ablation: AblationConfig, progress=print, modes=None, on_mode=None
) -> tuple[dict, dict, dict]:
    """Trains every mode's proposers (module docstring).

    Args:
      robot: the robot's ingredients (_Reacher or _Hexapod).
      ablation: the validated config.
      progress: called with one line of text per compiled call.
      modes: the modes to train, in this order (default: ``ablation.modes``); a mode's result
        does not depend on the others.
      on_mode: called as ``on_mode(mode, params, history, timings)`` when a mode is done.

    Returns:
      (final proposer params {mode: params with a leading seed axis}, history {mode: curves},
      timings {mode: {compile_s, train_s, probe_s, physics_steps_per_seed, skipped_updates}}).
    """
    seeds = ablation.seed_ids
    seed_keys = [jax.random.key(s) for s in seeds]
    init = [robot.init_proposer(jax.random.fold_in(k, 1)) for k in seed_keys]
    params0 = _stack(init)
    opt0 = _stack([robot.optimizer.init(p) for p in init])
    extra0 = _stack([robot.initial_extra() for _ in seeds])
    train_keys = jnp.stack([jax.random.fold_in(k, 2) for k in seed_keys])
    chunks = ablation.steps // ablation.eval_every
    chunk_keys = jax.vmap(  # [S, chunks]: the same keys for every mode
        lambda k: jax.vmap(lambda c: jax.random.fold_in(k, c))(jnp.arange(chunks))
    )(train_keys)
    how = seed_batching(ablation)
    options = FAST_COMPILE_OPTIONS if ablation.fast_compile else None
    finals, history, timings = {}, {}, {}
    for mode in ablation.modes if modes is None else modes:
        program = _batched(robot.steps(mode, ablation.eval_every), how)
        begin = time.perf_counter()
        shared = robot.shared()
        compiled = (
            jax.jit(program, compiler_options=options)
            .lower(shared, params0, opt0, extra0, train_keys)
            .compile()
        )
        compile_s = time.perf_counter() - begin
        params, opt_state, extra = params0, opt0, extra0
        begin = time.perf_counter()
        probes = [robot.probe(params)]
        probe_s = time.perf_counter() - begin
        curves = {"spread": [], "grad_norm": [], "loss": []}
        train_s = 0.0
        for chunk in range(chunks):
            keys = chunk_keys[:, chunk]
            begin = time.perf_counter()
            params, opt_state, extra, step_metrics = jax.block_until_ready(
                compiled(shared, params, opt_state, extra, keys)
            )
            train_s += time.perf_counter() - begin
            step_metrics = jax.device_get(step_metrics)
            for name in curves:
                curves[name].append(np.asarray(step_metrics[name], np.float64))  # [S, chunk]
            begin = time.perf_counter()
            probes.append(robot.probe(params))
            probe_s += time.perf_counter() - begin
            progress(
                f"{mode}: {(chunk + 1) * ablation.eval_every}/{ablation.steps} updates, true min "
                f"spacing {np.round(probes[-1], 3).tolist()}"
            )
        finals[mode] = params
        history[mode] = {name: np.concatenate(v, axis=1).tolist() for name, v in curves.items()}
        history[mode]["true_min_spacing"] = np.stack(probes, axis=1).tolist()  # [S, chunks + 1]
        timings[mode] = {
            "compile_s": compile_s,
            "train_s": train_s,
            "probe_s": probe_s,
            "physics_steps_per_seed": robot.physics_steps_per_update(mode) * ablation.steps,
            "skipped_updates": np.asarray(opt_state.total_notfinite).astype(int).tolist(),
        }
        if on_mode is not None:
            on_mode(mode, params, history[mode], timings[mode])
    return finals, history, timings


# ---- the command --------------------------------------------------------------------------------


def check_run(run_dir: pathlib.Path, robot: str):
    """The run's config (ValueError if it is another robot's run; read before any compile)."""
    rundir.check_trained(run_dir)
    path = pathlib.Path(run_dir) / checkpoint.CONFIG_NAME
    config = configs.config_from_json(path.read_text())
    if config.robot != robot:
        raise ValueError(f"{run_dir} holds a {config.robot} run, not a {robot} run")
    return config


MODES_DIR = "modes"  # OUT/modes/<mode>.json: one finished mode (run --resume keeps it)


def _comparable(ablation: AblationConfig) -> dict:
    """The settings a finished mode must share with a resumed ablation (all but the modes)."""
    return {k: v for k, v in ablation.to_dict().items() if k != "modes"}


def finished_modes(out: pathlib.Path, ablation: AblationConfig, run_dir) -> dict:
    """{mode: record} of the modes already in ``out`` (``OUT/modes``) for a resumed ablation.

    Raises ValueError naming the first setting that differs from the finished modes' (their
    results would not be comparable) and FileExistsError for an ``out`` holding other files.
    """
    records = {}
    for path in sorted((pathlib.Path(out) / MODES_DIR).glob("*.json")):
        record = json.loads(path.read_text())
        before, now = record["ablation"], _comparable(ablation)
        for name in sorted(set(before) | set(now)):
            if before.get(name) != now.get(name):
                raise ValueError(
                    f"cannot resume {out}: its finished modes have {name}={before.get(name)!r}, "
                    f"this ablation has {name}={now.get(name)!r} (use a new --out or --overwrite)"
                )
        if record["run"] != str(run_dir):
            raise ValueError(
                f"cannot resume {out}: its finished modes come from the run {record['run']}, "
                f"not {run_dir} (use a new --out or --overwrite)"
            )
        records[record["mode"]] = record
    return records


def check_out(
    out: pathlib.Path, run_dir=None, resume: bool = False, overwrite: bool = False
) -> None:
    """Refuses, before anything is compiled, an ``out`` that cannot take these ablation results
    (``rundir.check_writable``), or that is ``run_dir`` or inside it."""
    if run_dir is not None:
        rundir.check_not_inside(out, run_dir)
    rundir.check_writable(out, "ablation", resume=resume, overwrite=overwrite)


def run(
    ablation: AblationConfig,
    out: pathlib.Path,
    run_dir: pathlib.Path | None = None,
    preset: str = "tiny",
    progress=print,
    *,
    resume: bool = False,
    overwrite: bool = False,
) -> dict:
    """The ablation: trains (or loads) the run, every mode's proposers, evaluates, writes ``out``.

    Every finished mode (trained and evaluated) is written to ``OUT/modes/<mode>.json`` and
    ``metrics.json``, ``history.json`` and the plot are rewritten with the modes done so far, so a
    killed ablation keeps its finished modes; ``resume`` trains only the missing ones.

    Args:
      ablation: the ablation's config (validated here, before anything is compiled).
      out: the output directory (metrics.json, history.json, spread_vs_updates.png, modes/).
      run_dir: a trained run of ``ablation.robot``; None trains one with ``preset`` into
        ``out / "run"`` first (resumed if it is already there).
      preset: the preset of that run.
      resume: keep the modes already finished in ``out`` (same settings, same run).
      overwrite: replace the ablation results in ``out``.

    Returns:
      The metrics.json content.
    """
    ablation = ablation.validate()
    out = pathlib.Path(out)
    check_out(out, run_dir, resume=resume, overwrite=overwrite)
    if run_dir is None:
        make = {"reacher": configs.reacher_config, "hexapod": configs.hexapod_config}
        run_config = make[ablation.robot](preset)
        run_dir = out / "run"
    else:
        check_run(run_dir, ablation.robot)
    with rundir.lock(out):
        records = finished_modes(out, ablation, run_dir) if resume else {}
        rundir.prepare(out, "ablation", resume=resume, overwrite=overwrite)
        if run_dir == out / "run":
            existing = rundir.kind(run_dir) is not None
            pipeline.train(run_config, run_dir, resume=existing, show_progress=False)
        return _run_locked(ablation, out, run_dir, progress, records)


def _run_locked(ablation, out, run_dir, progress, records) -> dict:
    """:func:`run` once ``out`` is prepared and locked."""
    run_config, _, state = pipeline.load_run(run_dir)
    robot_class = _Reacher if ablation.robot == "reacher" else _Hexapod
    robot = robot_class(run_config, state["params"]["predictor"], ablation)
    summary = None

    def finish(mode, params, history, timings):
        nonlocal summary
        begin = time.perf_counter()
        seeds = range(ablation.seeds)
        per_seed = [robot.evaluate(_index(params, i)) if ablation.evaluate else {} for i in seeds]
        timings = {**timings, "evaluate_s": time.perf_counter() - begin}
        records[mode] = {
            "mode": mode, "run": str(run_dir), "ablation": _comparable(ablation),
            "history": history, "timings": timings, "metrics": per_seed,
        }  # fmt: skip
        (out / MODES_DIR).mkdir(parents=True, exist_ok=True)
        rundir.write_atomic(out / MODES_DIR / f"{mode}.json", json.dumps(records[mode]))
        summary = _write(out, ablation, run_dir, robot, records)
        progress(f"{mode}: done; {len(records)} of {len(ablation.modes)} modes in {out}")

    todo = [mode for mode in ablation.modes if mode not in records]
    if not todo:  # a resumed ablation that had finished: only its files are written again
        return _write(out, ablation, run_dir, robot, records)
    train_modes(robot, ablation, progress, modes=todo, on_mode=finish)
    return summary  # written by the last mode's finish


def _write(out: pathlib.Path, ablation: AblationConfig, run_dir, robot, records: dict) -> dict:
    """config.json (the ablation's and the run's settings), metrics.json, history.json and the
    plot of the finished modes (in ``ablation.modes`` order); returns the metrics.json content."""
    seeds = ablation.seed_ids
    done = [mode for mode in ablation.modes if mode in records]
    history = {mode: records[mode]["history"] for mode in done}
    summary = {
        "robot": ablation.robot,
        "run": str(run_dir),
        "seeds": seeds,
        "modes": list(ablation.modes),
        "modes_finished": done,
        "proposer_updates": ablation.steps,
        "seed_batching": seed_batching(ablation),
        "ablation": ablation.to_dict(),
        "run_config": json.loads(robot.config.to_json()),
        "versions": platform.versions()
        | {"device": jax.devices()[0].device_kind, "backend": jax.default_backend()},
        "per_mode": ablation_results.summarise(
            {mode: records[mode]["metrics"] for mode in done},
            history,
            {mode: records[mode]["timings"] for mode in done},
            seeds,
        ),
    }
    curves = {
        "robot": ablation.robot,
        "seeds": seeds,
        "eval_every": ablation.eval_every,
        "probe_updates": list(range(0, ablation.steps + 1, ablation.eval_every)),
        "per_mode": history,
    }
    config = {key: summary[key] for key in ("robot", "run", "ablation", "run_config")}
    out.mkdir(parents=True, exist_ok=True)
    rundir.write_atomic(out / "config.json", json.dumps(config, indent=2))
    rundir.write_atomic(out / "metrics.json", json.dumps(summary, indent=2))
    rundir.write_atomic(out / "history.json", json.dumps(curves))
    ablation_results.plot(curves, out / "spread_vs_updates.png", ablation.eval_every)
    return summary
