"""RL on the affordance space: brax PPO with raw actions against omega (the host loop).

``mjx-affordance rl reacher|hexapod`` runs :func:`run`: for each action space ("raw",
"affordance") and each of ``num_seeds`` PPO seeds, brax's ``ppo.train`` on the task of
``rl_envs`` (goal reaching among obstacles; walking to a goal), with the SAME number of env steps
for both action spaces. One env step is one high-level step of the same physics in both (a reach
of ``N_SUBSTEPS`` = 100 physics steps; a time point of 200), so the physics steps match too; the
metrics report both counts. Learning curves are PPO's evaluations: ``num_eval_envs`` fresh
episodes on held-out tasks with the deterministic policy, ``num_evals`` times per run.

NOT pure: it trains, times and writes ``OUT/config.json``, ``OUT/history.json`` (per action space,
per seed: success rate and return against env and physics steps), ``OUT/metrics.json`` (per action
space: final success rate and return, mean and std over seeds, steps to ``target_success_rate``;
and the affordance interface's own controller, :func:`interface_reference`, computed before the
PPO runs and kept in ``OUT/interface.json``) and ``OUT/learning_curves.png`` (rl_results.py).
``resume`` continues an interrupted run.

The task bank (reacher scenes and goals) comes from ``config.seed`` and is the same for every PPO
seed and both action spaces: seeds vary PPO's initialisation and sampling, not the tasks. (It also
keeps every seed's programs identical: with MJX physics later seeds load them from the persistent
compilation cache; programs with C MuJoCo's host callback are never cached.)
"""

import contextlib
import dataclasses
import functools
import json
import math
import pathlib
import time
from typing import Literal, NamedTuple
from unittest import mock

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import (
    configs,
    data,
    hexapod_sim,
    platform,
    rl_envs,
    rl_physics,
    rl_results,
    rundir,
)
from mjx_affordance.envs import hexapod
from mjx_affordance.envs import hexapod_constants as HC
from mjx_affordance.envs import reacher_constants as RC

Robot = Literal["reacher", "hexapod"]
ROBOTS = ("reacher", "hexapod")


@dataclasses.dataclass(frozen=True)
class RLConfig:
    """PPO on a goal-reaching task, raw against affordance actions (every field static)."""

    robot: Robot = "reacher"
    seed: int = 0  # the task bank's seed; PPO seeds are seed, seed + 1, ...
    num_seeds: int = 3
    action_spaces: tuple[str, ...] = ("raw", "affordance")
    # Physics: "mjx", "mujoco" (C MuJoCo through a host callback; no physics compile) or "auto"
    # (mujoco on a CPU, mjx elsewhere). Reacher depth images always come from MJX.
    sim_backend: Literal["auto", "mjx", "mujoco"] = "auto"
    # Task (rl_envs). Reacher: reaches from rest per episode, success radius 0.5 = 6 % of the
    # reach (8). Hexapod: 5 time points (the proposer's horizon), success within 1 unit (the
    # robot's radius is 2).
    episode_length: int = 3
    success_radius: float = 0.5
    goal_source: str = "random_action"  # reacher: random_action, proposer; hexapod: disc, grid
    goal_radius: float = 8.0  # hexapod "disc" goals: uniform by area within this radius
    max_obstacles: int = RC.MAX_OBSTACLES  # reacher scenes: 0..max_obstacles obstacles
    task_bank: int = 4096  # reacher training tasks (scene, goal), sampled once
    eval_task_bank: int = 1024  # reacher held-out tasks for the evaluations
    observe_image: bool = True  # reacher: the depth image [576] in the observation
    observe_grid: bool = False  # the predicted outcome grid in the affordance arm's observation
    raw_action_scale: float = 0.3  # hexapod raw coefficient = scale * action (proposer's bound)
    target_success_rate: float = 0.5  # report the physics steps needed to reach it
    # Episodes of the interface's own controller on the evaluation tasks (no learning; 0: none):
    # the affordance space's reference in metrics.json (interface_reference; computed first,
    # kept in interface.json, again only if this number or the proposer changes).
    interface_episodes: int = 256
    # PPO (brax.training.agents.ppo.train). Env steps per training step: batch_size *
    # num_minibatches * unroll_length, collected by num_envs envs.
    num_timesteps: int = 737_280  # 10 epochs x 3 training steps x 24 576 env steps (74 M physics)
    num_envs: int = 4096  # MJX on a GPU needs thousands of worlds (benchmarks/RESULTS.md)
    batch_size: int = 1024
    num_minibatches: int = 8
    unroll_length: int = 3
    num_updates_per_batch: int = 4
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-3
    discounting: float = 0.97
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    max_grad_norm: float = 1.0
    reward_scaling: float = 1.0
    normalize_observations: bool = True
    num_evals: int = 11  # evaluation points of a curve, the first before training
    num_eval_envs: int = 1024
    policy_hidden: tuple[int, ...] = (256, 256)
    value_hidden: tuple[int, ...] = (256, 256)

    def validate(self) -> "RLConfig":
        """Raises ValueError naming the first bad field and its allowed values."""
        _one_of(self, "robot", ROBOTS)
        _one_of(self, "sim_backend", ("auto", "mjx", "mujoco"))
        goals = rl_envs.REACHER_GOALS if self.robot == "reacher" else rl_envs.HEXAPOD_GOALS
        _one_of(self, "goal_source", goals)
        spaces = self.action_spaces
        if (not isinstance(spaces, tuple) or not spaces or len(set(spaces)) != len(spaces)
                or not set(spaces) <= set(rl_envs.ACTION_SPACES)):  # fmt: skip
            raise ValueError(
                f"action_spaces must be distinct names among raw, affordance; got {spaces!r}"
            )
        for name in ("num_seeds", "episode_length", "task_bank", "eval_task_bank",
                     "num_timesteps", "num_envs", "batch_size", "num_minibatches",
                     "unroll_length", "num_updates_per_batch", "num_eval_envs"):  # fmt: skip
            _integer(self, name, 1)
        _integer(self, "seed", 0)
        _integer(self, "interface_episodes", 0)
        _integer(self, "num_evals", 2)
        _integer(self, "max_obstacles", 0)
        if self.max_obstacles > RC.MAX_OBSTACLES:
            raise ValueError(
                f"max_obstacles must be <= {RC.MAX_OBSTACLES}, got {self.max_obstacles}"
            )
        for name in ("success_radius", "goal_radius", "raw_action_scale", "learning_rate",
                     "clipping_epsilon", "max_grad_norm", "reward_scaling"):  # fmt: skip
            _real(self, name, lambda v: v > 0, "> 0")
        _real(self, "entropy_cost", lambda v: v >= 0, ">= 0")
        for name in ("discounting", "target_success_rate"):
            _real(self, name, lambda v: 0 < v <= 1, "in (0, 1]")
        _real(self, "gae_lambda", lambda v: 0 <= v <= 1, "in [0, 1]")
        for name in ("policy_hidden", "value_hidden"):
            value = getattr(self, name)
            if not isinstance(value, tuple) or not all(
                isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value
            ):
                raise ValueError(f"{name} must be a tuple of integers >= 1, got {value!r}")
        for name in ("observe_image", "observe_grid", "normalize_observations"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.robot == "hexapod" and self.observe_image:
            raise ValueError("observe_image is for the reacher (the hexapod has no camera)")
        if (self.batch_size * self.num_minibatches) % self.num_envs:
            raise ValueError(
                f"batch_size * num_minibatches ({self.batch_size * self.num_minibatches}) must be "
                f"a multiple of num_envs ({self.num_envs}) (brax PPO)"
            )
        return self

    @property
    def physics_steps_per_env_step(self) -> int:
        """Physics steps of one env step: a reach (100) or a hexapod time point (200)."""
        return RC.N_SUBSTEPS if self.robot == "reacher" else HC.N_SUBSTEPS

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)


def _one_of(config, name: str, allowed) -> None:
    if getattr(config, name) not in allowed:
        raise ValueError(
            f"{name} must be one of {', '.join(allowed)}; got {getattr(config, name)!r}"
        )


def _integer(config, name: str, low: int) -> None:
    value = getattr(config, name)
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def _real(config, name: str, ok, text: str) -> None:
    value = getattr(config, name)
    if (not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(value)
            or not ok(value)):  # fmt: skip
        raise ValueError(f"{name} must be a finite number {text}, got {value!r}")


# The paper presets are sized for one GPU (README, "RL on the affordance space"; on one H100 a
# reacher run of a third of the preset's env steps took 78-249 s, 50-190 s of it tracing,
# compiling and evaluating: results/rl-reacher); quick takes a few minutes on a
# 2-core CPU (C MuJoCo physics); tiny is a smoke test (the tests and the notebook's tiny setting).
_HEXAPOD = dict(
    robot="hexapod", episode_length=HC.NUM_TIME_POINTS, success_radius=1.0, goal_source="disc",
    observe_image=False, unroll_length=HC.NUM_TIME_POINTS,
    # 10 epochs x 4 training steps x 10 240 env steps = 409 600 env steps (82 M physics steps).
    num_timesteps=409_600, num_envs=2048, batch_size=512, num_minibatches=4, num_eval_envs=512,
)  # fmt: skip
_QUICK = dict(
    num_seeds=2, task_bank=512, eval_task_bank=128, num_envs=32, batch_size=32,
    num_minibatches=4, num_evals=6, num_eval_envs=64, policy_hidden=(64, 64),
    value_hidden=(64, 64),
)  # fmt: skip
_TINY = dict(
    num_seeds=1, task_bank=8, eval_task_bank=8, num_envs=4, batch_size=4, num_minibatches=1,
    num_updates_per_batch=1, num_evals=3, num_eval_envs=4, policy_hidden=(16,),
    value_hidden=(16,), interface_episodes=4,
)  # fmt: skip
RL_PRESETS = {
    "reacher": {
        "paper": RLConfig(),
        "quick": RLConfig(num_timesteps=30_000, **_QUICK),
        "tiny": RLConfig(num_timesteps=24, **_TINY),
    },
    "hexapod": {
        "paper": RLConfig(**_HEXAPOD),
        "quick": RLConfig(**{**_HEXAPOD, **_QUICK, "num_timesteps": 12_000}),
        "tiny": RLConfig(**{**_HEXAPOD, **_TINY, "num_timesteps": 40}),
    },
}


def rl_config(robot: str, preset: str = "paper", **overrides) -> RLConfig:
    """A validated preset of ``robot`` with field overrides."""
    if robot not in RL_PRESETS:
        raise ValueError(f"robot must be one of {', '.join(ROBOTS)}; got {robot!r}")
    if preset not in RL_PRESETS[robot]:
        raise ValueError(f"unknown preset {preset!r}; allowed: {sorted(RL_PRESETS[robot])}")
    unknown = set(overrides) - {f.name for f in dataclasses.fields(RLConfig)}
    if unknown:
        raise ValueError(f"unknown RLConfig fields: {sorted(unknown)}")
    return dataclasses.replace(RL_PRESETS[robot][preset], **overrides).validate()


def parse_overrides(items: tuple[str, ...]) -> dict:
    """``FIELD=VALUE`` strings (the CLI's ``--set``) as RLConfig overrides of the right types.

    Tuples are comma-separated (``policy_hidden=64,64``, ``action_spaces=raw``).
    """
    return configs.parse_overrides(items, RLConfig)


# ---- the proposer -------------------------------------------------------------------------------


def needs_proposer(config: RLConfig) -> bool:
    """Whether a run needs a proposer: the affordance arm, proposer goals or the predicted grid."""
    return (
        "affordance" in config.action_spaces
        or config.goal_source in ("proposer", "grid")
        or config.observe_grid
    )


def _proposer(robot: str, algorithm_config, experiment_model, params) -> rl_envs.Proposer:
    if robot == "reacher":
        return rl_envs.Proposer(experiment_model, params)
    horizon, sigma = algorithm_config.horizon, algorithm_config.walk_sigma
    return rl_envs.Proposer(experiment_model, params, horizon, sigma)


def untrained_proposer(
    robot: str, preset: str = "tiny", seed: int = 0, **overrides
) -> rl_envs.Proposer:
    """A random, untrained proposer (and predictor) of an Algorithm-1 preset with config field
    overrides: for smoke tests."""
    from mjx_affordance import hexapod_training, training

    if robot == "reacher":
        config = configs.reacher_config(preset, **overrides)
        model, init = training.make_reacher_model(config), training.init_params
    else:
        config = configs.hexapod_config(preset, **overrides)
        model, init = hexapod_training.make_hexapod_model(config), hexapod_training.init_params
    # Not the networks' own initialisers: on a CPU their init compiles for 10-20 s.
    shapes = jax.eval_shape(lambda key: init(model, key), jax.random.key(seed))
    return _proposer(robot, config, model, _random_like(shapes, jax.random.key(seed)))


def _random_like(shapes, key: jax.Array):
    """Parameters of ``shapes`` (a pytree of ShapeDtypeStructs) from ONE draw (one small
    compile): N(0, 1 / fan_in) for every matrix [fan_in, fan_out], zeros for the rest."""
    leaves, treedef = jax.tree.flatten(shapes)
    sizes = [int(np.prod(leaf.shape)) for leaf in leaves]
    draw = np.asarray(jax.random.normal(key, (sum(sizes),)))
    values = []
    for leaf, chunk in zip(leaves, np.split(draw, np.cumsum(sizes)[:-1]), strict=True):
        matrix = len(leaf.shape) == 2
        value = chunk.reshape(leaf.shape) / np.sqrt(leaf.shape[0]) if matrix else 0.0 * chunk
        values.append(jnp.asarray(value.reshape(leaf.shape), leaf.dtype))
    return jax.tree.unflatten(treedef, values)


def load_proposer(run_dir: pathlib.Path, robot: str) -> rl_envs.Proposer:
    """The latest proposer and predictor of an Algorithm-1 run directory (pipeline.load_run)."""
    from mjx_affordance import pipeline

    config, experiment, state = pipeline.load_run(run_dir)
    if config.robot != robot:
        raise ValueError(f"{run_dir} holds a {config.robot} run, not a {robot} run")
    return _proposer(robot, config, experiment.model, state["params"])


def obtain_proposer(
    config: RLConfig, run: pathlib.Path | None, preset: str, out: pathlib.Path
) -> rl_envs.Proposer | None:
    """The run's proposer: None if not needed, else loaded from ``run``, else trained first.

    Without ``run``, Algorithm 1 trains one with the ``preset`` into ``out`` (resumed if it is
    there already, so a repeated command reuses it).
    """
    if not needs_proposer(config):
        return None
    if run is None:
        from mjx_affordance import configs, pipeline

        make = {"reacher": configs.reacher_config, "hexapod": configs.hexapod_config}
        pipeline.train(make[config.robot](preset), out, resume=rundir.kind(out) is not None)
        run = out
    return load_proposer(run, config.robot)


# ---- tasks and envs -----------------------------------------------------------------------------


class Task(NamedTuple):
    """What every action space of a run shares: physics, tasks, and their physics cost."""

    physics: rl_physics.ReacherPhysics | rl_physics.HexapodPhysics
    train_tasks: rl_envs.ReacherTasks | None
    eval_tasks: rl_envs.ReacherTasks | None
    grid_outcomes: jax.Array | None  # hexapod "grid" goals: the true outcome grid [G, 2]
    task_physics_steps: int  # physics steps spent making the tasks (not the agents')


def make_task(config: RLConfig, proposer: rl_envs.Proposer | None) -> Task:
    """The run's physics and task bank (from ``config.seed``; the same for every PPO seed)."""
    key = jax.random.fold_in(jax.random.key(config.seed), 17)
    if config.robot == "reacher":
        physics = rl_physics.ReacherPhysics(config.sim_backend)
        sample = functools.partial(
            rl_envs.sample_reacher_tasks, physics=physics, goal_source=config.goal_source,
            max_obstacles=config.max_obstacles, proposer=proposer,
        )  # fmt: skip
        train_tasks = sample(jax.random.fold_in(key, 0), config.task_bank)
        eval_tasks = sample(jax.random.fold_in(key, 1), config.eval_task_bank)
        steps = (config.task_bank + config.eval_task_bank) * RC.N_SUBSTEPS
        return Task(physics, train_tasks, eval_tasks, None, steps)
    physics = rl_physics.HexapodPhysics(config.sim_backend)
    if config.goal_source != "grid":
        return Task(physics, None, None, None, 0)
    outcomes = rl_envs.hexapod_grid_outcomes(physics, proposer, config.episode_length)
    return Task(physics, None, None, outcomes, _grid_outcome_steps(config, proposer))


def _grid_outcome_steps(config: RLConfig, proposer: rl_envs.Proposer) -> int:
    """Physics steps of the hexapod's true outcome grid (rl_envs.hexapod_grid_outcomes)."""
    return proposer.model.grid.shape[0] * config.episode_length * config.physics_steps_per_env_step


def make_envs(
    config: RLConfig, task: Task, action_space: str, proposer: rl_envs.Proposer | None
) -> tuple:
    """(training env, evaluation env) of one action space; the reacher's evaluate on held-out
    tasks, the hexapod's on fresh goals of the same distribution.

    Only the affordance envs get the proposer (and ``observe_grid``), and the hexapod's raw env
    for "grid" goals: a raw env never runs the networks.
    """
    affordance = action_space == "affordance"
    needed = affordance or (config.robot == "hexapod" and config.goal_source == "grid")
    common = dict(
        proposer=proposer if needed else None, episode_length=config.episode_length,
        success_radius=config.success_radius, observe_grid=config.observe_grid and affordance,
    )  # fmt: skip
    if config.robot == "reacher":
        make = lambda tasks: rl_envs.ReacherGoalEnv(
            tasks, action_space, task.physics, observe_image=config.observe_image, **common
        )
        return make(task.train_tasks), make(task.eval_tasks)
    env = rl_envs.HexapodGoalEnv(
        action_space, task.physics, goal_source=config.goal_source,
        goal_radius=config.goal_radius, grid_outcomes=task.grid_outcomes,
        raw_action_scale=config.raw_action_scale, **common,
    )  # fmt: skip
    return env, env


def interface_reference(
    config: RLConfig, task: Task, proposer: rl_envs.Proposer
) -> dict[str, dict] | None:
    """The affordance interface's own controller on the evaluation tasks, no learning
    (rl_envs.interface_episodes): the affordance agents' reference, what inverting the grid
    gets without any learning (an agent may do better: it can correct from what it sees). Per
    grid ("predicted_grid": the predictor's, as the interface is used; "measured_grid": the
    true one): success rate and mean final distance over ``interface_episodes`` episodes (from
    ``config.seed``; the reacher's from the held-out bank). None with ``interface_episodes`` 0.

    The hexapod's predicted grid starts each re-plan from the raw sigma its run's ``walk_sigma``
    says, as control.py's walk.
    """
    if config.interface_episodes == 0:
        return None
    # Physics steps of the episodes' env steps; the reacher's measured grid adds G reaches per
    # step, the hexapod's is measured once (here for "disc" goals; "grid" goals' is the task's).
    steps = config.interface_episodes * config.episode_length * config.physics_steps_per_env_step
    measure_steps = steps * proposer.model.grid.shape[0] if config.robot == "reacher" else 0
    if config.robot == "hexapod" and task.grid_outcomes is None:  # the measured grid, from rest
        outcomes = rl_envs.hexapod_grid_outcomes(task.physics, proposer, config.episode_length)
        task = task._replace(grid_outcomes=outcomes)
        measure_steps = _grid_outcome_steps(config, proposer)
    _, env = make_envs(config, task, "affordance", proposer)
    key = jax.random.fold_in(jax.random.key(config.seed), 23)
    keys = jax.random.split(key, config.interface_episodes)
    reference, machine = {}, _machine(task)
    for name, measured in (("predicted_grid", False), ("measured_grid", True)):
        episodes = rl_envs.interface_episodes(env, keys, measured)
        reference[name] = {
            "success_rate": float(np.mean(episodes["success"])),
            "final_distance_mean": float(np.mean(episodes["final_distance"])),
            "episodes": config.interface_episodes,
            "physics_steps": steps + (measure_steps if measured else 0),
            **machine,
        }
    return reference


def _machine(task: Task) -> dict:
    """Where a result is computed: this machine's device and package versions, and the task's
    physics backend."""
    return {
        "device": jax.devices()[0].device_kind, "sim_backend": task.physics.backend,
        "versions": platform.versions(),
    }  # fmt: skip


# ---- PPO ----------------------------------------------------------------------------------------


@contextlib.contextmanager
def _brax_on_this_jax():
    """brax 0.14.2's PPO on this jax, while PPO runs; nothing else changes.

    - It calls ``jax.device_put_replicated``, which jax 0.10 removed (only a deprecation stub that
      raises is left). This provides the drop-in of JAX's pmap migration guide (jax.device_put of
      the stacked copies, one per device).
    - Its evaluator's program was traced and compiled twice in every run: the first evaluation
      gets the initial PPO parameters, whose normaliser holds a weakly typed ``std_eps``, and a
      state from a plain reset; the later ones get trained parameters (strongly typed) and the
      previous evaluation's final state (committed to its device, where the reset's was not).
      Here every evaluation gets strongly typed parameters and a state, both committed to one
      device, so the program is traced and compiled once a run.
    """
    from brax.training import acting

    def device_put_replicated(tree, devices):
        stack = lambda x: jnp.stack([jnp.asarray(x)] * len(devices))
        return jax.pmap(lambda x: x, axis_name="i", devices=devices)(jax.tree.map(stack, tree))

    run_evaluation = acting.Evaluator.run_evaluation

    def run_evaluation_once_compiled(self, policy_params, *args, **kwargs):
        device = jax.devices()[0]
        one_device = lambda x: jax.device_put(jnp.astype(x, x.dtype), device)
        self._eval_state_to_donate = jax.device_put(self._eval_state_to_donate, device)
        return run_evaluation(self, jax.tree.map(one_device, policy_params), *args, **kwargs)

    with contextlib.ExitStack() as patches:
        if "device_put_replicated" not in vars(jax):
            patches.enter_context(
                mock.patch.object(jax, "device_put_replicated", device_put_replicated, create=True)
            )
        patches.enter_context(
            mock.patch.object(acting.Evaluator, "run_evaluation", run_evaluation_once_compiled)
        )
        yield


def ppo_arguments(config: RLConfig) -> dict:
    """brax ``ppo.train``'s arguments from the config (all but the envs, seed and callback)."""
    from brax.training.agents.ppo import networks as ppo_networks

    network_factory = functools.partial(
        ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=config.policy_hidden,
        value_hidden_layer_sizes=config.value_hidden,
    )  # fmt: skip
    names = (
        "num_timesteps", "num_envs", "episode_length", "learning_rate", "entropy_cost",
        "discounting", "unroll_length", "batch_size", "num_minibatches", "num_updates_per_batch",
        "normalize_observations", "reward_scaling", "clipping_epsilon", "gae_lambda",
        "max_grad_norm", "num_evals", "num_eval_envs",
    )  # fmt: skip
    return {
        **{name: getattr(config, name) for name in names},
        "wrap_env": True,
        "wrap_env_fn": rl_envs.wrap_for_training,
        "network_factory": network_factory,
        "deterministic_eval": True,  # curves of the policy's mean action
    }


def train_seed(config: RLConfig, env, eval_env, seed: int) -> dict:
    """One PPO run; returns its curve (lists over the evaluation points) and wall-clock.

    Keys: env_steps, physics_steps, success_rate, return, return_std, final_distance (lists),
    wall_clock_s (the whole run, compiling included), env_steps_per_s (PPO's last training
    throughput, compile excluded).
    """
    from brax.training.agents.ppo import train as ppo

    curve = {k: [] for k in ("env_steps", "success_rate", "return", "return_std", "final_distance")}
    sps = []

    def progress(step: int, metrics: dict) -> None:
        curve["env_steps"].append(int(step))
        curve["success_rate"].append(float(metrics["eval/episode_success"]))
        curve["return"].append(float(metrics["eval/episode_reward"]))
        curve["return_std"].append(float(metrics["eval/episode_reward_std"]))
        curve["final_distance"].append(float(metrics["eval/episode_final_distance"]))
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))

    start = time.perf_counter()
    with _brax_on_this_jax():
        ppo.train(
            environment=env, eval_env=eval_env, seed=seed, progress_fn=progress,
            **ppo_arguments(config),
        )  # fmt: skip
    curve["physics_steps"] = [s * config.physics_steps_per_env_step for s in curve["env_steps"]]
    return {
        "seed": seed, **curve, "wall_clock_s": time.perf_counter() - start,
        "env_steps_per_s": sps[-1] if sps else None,
    }  # fmt: skip


def check_devices(config: RLConfig) -> None:
    """ValueError before compiling if the batches do not suit this machine's devices."""
    devices = jax.local_device_count()
    if config.num_envs % devices:
        raise ValueError(f"num_envs ({config.num_envs}) must divide by the {devices} local devices")
    # jaxlib's CPU LAPACK can deadlock on batched Cholesky over many worlds (hexapod_sim.py);
    # on a CPU the hexapod's MJX physics must keep to its safe world count.
    backend = data.resolve_sim_backend(config.sim_backend)
    if config.robot == "hexapod" and backend == "mjx" and jax.default_backend() == "cpu":
        safe = hexapod_sim._serial_lapack_worlds(hexapod.load_mj_model().nv)
        for name in ("num_envs", "num_eval_envs"):
            if getattr(config, name) > safe:
                raise ValueError(
                    f"{name} ({getattr(config, name)}) must be <= {safe} for the hexapod in MJX "
                    "on a CPU (jaxlib's LAPACK deadlock, hexapod_sim.py); or sim_backend=mujoco"
                )


# ---- the host loop ------------------------------------------------------------------------------


def run(
    config: RLConfig,
    out: pathlib.Path,
    proposer: rl_envs.Proposer | None = None,
    proposer_source: str = "",
    *,
    resume: bool = False,
    overwrite: bool = False,
) -> dict:
    """Trains every action space x seed and writes OUT/{config,history,metrics}.json and the
    learning curves (module docstring); returns the metrics.

    Args:
      proposer: the trained proposer (:func:`obtain_proposer`); needed unless every arm is raw
        and the goals need none (:func:`needs_proposer`).
      proposer_source: where the proposer came from, recorded in metrics.json.
      resume: keep the (action space, seed) runs already in OUT/history.json (same experiment;
        action spaces and seeds may be added) and train only the missing ones.
      overwrite: replace RL results in ``out``.
    """
    config = config.validate()
    check_devices(config)
    if needs_proposer(config) and proposer is None:
        raise ValueError("this run needs a proposer (affordance actions, proposer goals or grid)")
    out = pathlib.Path(out)
    rl_results.check_out(out, config, resume=resume, overwrite=overwrite)
    with rundir.lock(out):
        history = rl_results.prepare_out(out, config, resume=resume, overwrite=overwrite)
        return _run_locked(config, out, proposer, proposer_source, history)


def _run_locked(config, out, proposer, proposer_source, history) -> dict:
    """:func:`run` once ``out`` is prepared and locked."""
    task = make_task(config, proposer)
    seeds = [config.seed + i for i in range(config.num_seeds)]
    machine = _machine(task)
    # Before the PPO runs, and kept: a run stopped in its PPO runs resumes with it done.
    interface = None
    if proposer is not None:
        interface = rl_results.load_interface(out, config.interface_episodes, proposer_source)
        if interface is None:
            interface = interface_reference(config, task, proposer)
            rl_results.write_interface(out, config.interface_episodes, proposer_source, interface)
    # Seed by seed, every action space in turn: a run stopped early keeps the arms balanced.
    envs = {}
    for seed in seeds:
        for space in config.action_spaces:
            done = {r["seed"]: r for r in history.get(space, [])}
            if seed not in done:
                if space not in envs:
                    envs[space] = make_envs(config, task, space, proposer)
                done[seed] = {**train_seed(config, *envs[space], seed), **machine}
                history[space] = [done[s] for s in sorted(done)]
                rl_results.write_history(out, history)
    runs = {space: [{r["seed"]: r for r in history[space]}[s] for s in seeds]
            for space in config.action_spaces}  # fmt: skip
    metrics = {
        "robot": config.robot,
        "episode_length": config.episode_length,
        "success_radius": config.success_radius,
        "goal_source": config.goal_source,
        "target_success_rate": config.target_success_rate,
        "physics_steps_per_env_step": config.physics_steps_per_env_step,
        "task_physics_steps": task.task_physics_steps,
        # Where the PPO runs trained (a resumed run may have trained elsewhere, :func:`_machine`).
        "sim_backend": rl_results.shared(runs, "sim_backend"),
        "device": rl_results.shared(runs, "device"),
        "versions": rl_results.shared(runs, "versions"),
        "proposer": proposer_source,
        "action_spaces": {
            space: rl_results.summarise(r, config.target_success_rate) for space, r in runs.items()
        },
        "interface": interface,
    }
    rl_results.plot_learning_curves(runs, out / "learning_curves.png", config.target_success_rate)
    rundir.write_atomic(out / "metrics.json", json.dumps(metrics, indent=2))
    return metrics
