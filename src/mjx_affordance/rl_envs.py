"""Goal-reaching brax envs whose action is raw (joint targets, clock coefficients) or omega.

The paper's future work, "RL on top of body-affordances": the learned 2-D control space as an RL
agent's action space. Each env is a pure ``reset``/``step`` pair over a task struct kept in
``State.pipeline_state`` (so brax's wrappers carry it), for ONE world; brax's ``VmapWrapper``
batches it. One env step is one high-level step of the same physics in both action spaces:

- Reacher (:class:`ReacherGoalEnv`): reach a goal point among 0-5 random obstacles. A step is ONE
  reach from rest (the paper's reach is one action: 8 target angles held for ``N_SUBSTEPS``
  physics steps), ``episode_length`` reaches an episode; each reach starts from rest, so the
  agent sees where its last one ended and may correct it. Action "raw": the 8 target angles in
  [-1, 1] rad; "affordance": omega in [-1, 1]^2, through the trained proposer of the episode's
  depth image. Reward: -(tip distance to the goal) after each reach. Success: the LAST reach ends
  within ``success_radius``. Goals come from a bank of (scene, goal) tasks sampled once
  (:func:`sample_reacher_tasks`): a reachable goal is the tip of a reach in its scene.
- Hexapod (:class:`HexapodGoalEnv`): walk from the settled rest state to a goal on the plane in
  ``episode_length`` time points (one time point = 2 gait cycles = ``N_SUBSTEPS`` = 200 physics
  steps). Action "raw": 36 clock coefficients, ``raw_action_scale`` * [-1, 1] each;
  "affordance": omega, through the proposer closed loop on the TRUE state relative to the
  episode's start (control.py's "continue" frame, the frame it was trained in). Reward: progress,
  the decrease of the body's distance to the goal. Success: within ``success_radius`` after the
  last time point.

Observations (both action spaces alike): the goal, where the agent is (tip, or body displacement
and the 24 sensors relative to the start; 30 if the proposer's states hold velocities), the goal
minus that, the fraction of the episode left; the reacher adds its depth image
(``observe_image``). ``observe_grid`` adds the predictor's outcome grid of the proposer (the
paper's "awareness of its capabilities"): the reacher's predicted grid tips of the episode's
scene, the hexapod's imagined grid displacements from its current state (from the raw sigma its
run's ``walk_sigma`` says, as control.py's walk).

Per-env metrics (brax sums them over an episode): ``success`` and ``final_distance`` are set at the
episode's last step only, so their episode sums are the final success and distance.
"""

from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs import base as brax_base
from brax.envs.wrappers import training as brax_training
from flax import struct

from mjx_affordance import configs, control, grid, hexapod_training, networks, rl_physics, training
from mjx_affordance.envs import hexapod, reacher
from mjx_affordance.envs import hexapod_constants as HC
from mjx_affordance.envs import reacher_constants as RC

ActionSpace = Literal["raw", "affordance"]
ACTION_SPACES = ("raw", "affordance")
REACHER_GOALS = ("random_action", "proposer")
HEXAPOD_GOALS = ("disc", "grid")
_METRICS = ("distance", "success", "final_distance")


class Proposer(NamedTuple):
    """A trained (or initialised) proposer: its robot's model and parameters.

    ``horizon`` is the hexapod's training horizon (time points the predicted grid looks ahead);
    the reacher's is 1 (one action). ``sigma`` is the hexapod run's ``walk_sigma``: the raw sigma
    its predicted grid imagines from mid-episode (control.py), "reset" or "carry".
    """

    model: training.ReacherModel | hexapod_training.HexapodModel
    params: dict
    horizon: int = 1
    sigma: configs.WalkSigma = "reset"


def _check(action_space: str, proposer: Proposer | None, observe_grid: bool) -> None:
    if action_space not in ACTION_SPACES:
        raise ValueError(f"action_space must be one of raw, affordance; got {action_space!r}")
    if proposer is None and (action_space == "affordance" or observe_grid):
        raise ValueError("the affordance action space and observe_grid need a proposer")


def _metrics(distance, done, radius: float) -> dict:
    success = done * (distance < radius).astype(jnp.float32)
    return {"distance": distance, "success": success, "final_distance": done * distance}


def _start_state(task, obs: jax.Array) -> brax_base.State:
    zero = jnp.zeros(())
    return brax_base.State(task, obs, zero, zero, {name: zero for name in _METRICS}, {})


# ---- reacher -------------------------------------------------------------------------------------


@struct.dataclass
class ReacherTasks:
    """A bank of N reacher tasks: scenes (leaves [N, ...]) and reachable goals [N, 3]."""

    scene: reacher.Scene
    goal: jax.Array


@struct.dataclass
class ReacherTask:
    """One reacher episode.

    Attributes:
      scene: the obstacles.
      goal: [3] the goal point.
      context: [K] the episode's fixed observations: depth image [576] and/or predicted grid tips
        [G * 3] (K = 0 for neither).
      features: [F] the predictor's encoder features of the depth image (the proposer's input),
        [0] for raw actions.
      tip: [3] the tip after the last reach (at rest before the first).
      t: [] int32 reaches done.
    """

    scene: reacher.Scene
    goal: jax.Array
    context: jax.Array
    features: jax.Array
    tip: jax.Array
    t: jax.Array


def _proposer_angles(proposer: Proposer, features: jax.Array, omega: jax.Array) -> jax.Array:
    """The reacher proposer's 8 target angles for ONE omega [2] from features [F]."""
    return proposer.model.nets.proposer.apply(proposer.params["proposer"], features, omega)


# Scenes [N] from keys [N] (compiled once per N and obstacle count, for every bank).
_sample_scenes = jax.jit(jax.vmap(reacher.sample_scene, in_axes=(0, None)), static_argnums=1)


def sample_reacher_tasks(
    key: jax.Array,
    n: int,
    physics: rl_physics.ReacherPhysics,
    *,
    goal_source: str = "random_action",
    max_obstacles: int = RC.MAX_OBSTACLES,
    proposer: Proposer | None = None,
) -> ReacherTasks:
    """``n`` random scenes (0..max_obstacles obstacles) with a reachable goal each.

    Goals (``goal_source``): "random_action", the tip of a random action U(-1, 1)^8 from rest in
    the scene (the arm's reachable set, as the evaluation's reference tips); "proposer", the tip
    of the proposer's action at a random omega U(-1, 1)^2 (inside the affordance space's span).
    Costs one reach (``N_SUBSTEPS`` physics steps) per task.
    """
    if goal_source not in REACHER_GOALS:
        raise ValueError(
            f"goal_source must be one of {', '.join(REACHER_GOALS)}; got {goal_source!r}"
        )
    if goal_source == "proposer" and proposer is None:
        raise ValueError('goal_source "proposer" needs a proposer')
    scene_key, goal_key = jax.random.split(key)
    scenes = _sample_scenes(jax.random.split(scene_key, n), max_obstacles)
    if goal_source == "random_action":
        angles = jax.random.uniform(goal_key, (n, RC.NUM_JOINTS), minval=-1.0, maxval=1.0)
    else:
        omegas = jax.random.uniform(goal_key, (n, 2), minval=-1.0, maxval=1.0)

        def propose(scene, omega):
            image = reacher.scene_image(physics.model, scene)
            feats = training.features(proposer.model, proposer.params["predictor"], image)
            return _proposer_angles(proposer, feats, omega)

        angles = jax.jit(jax.vmap(propose))(scenes, omegas)
    return ReacherTasks(scene=scenes, goal=_chunked(physics.reach_batch, scenes, angles))


def _chunked(fn, *args, chunk: int = 1024):
    """``fn`` over the leading axis of ``args`` in chunks of at most ``chunk`` (the last one
    padded): one compiled program for every bank size above ``chunk``. Chunks are cut on the
    host, so cutting compiles nothing."""
    args = jax.tree.map(np.asarray, args)
    n = jax.tree.leaves(args)[0].shape[0]
    size = min(n, chunk)
    pad = -n % size
    args = jax.tree.map(lambda x: np.concatenate([x, np.repeat(x[:1], pad, axis=0)]), args)
    outs = []
    for start in range(0, n + pad, size):
        piece = jax.tree.map(lambda x, s=start: x[s : s + size], args)
        outs.append(np.asarray(fn(*piece)))
    return jnp.asarray(np.concatenate(outs)[:n])


class ReacherGoalEnv(brax_base.Env):
    """Reach a goal among obstacles in ``episode_length`` reaches (module docstring)."""

    def __init__(
        self,
        tasks: ReacherTasks,
        action_space: ActionSpace,
        physics: rl_physics.ReacherPhysics,
        *,
        proposer: Proposer | None = None,
        episode_length: int = 3,
        success_radius: float = 0.5,
        observe_image: bool = True,
        observe_grid: bool = False,
    ):
        """
        Args:
          tasks: the bank ``reset`` draws from (uniformly).
          action_space: "raw" (8 angles) or "affordance" (omega).
          physics: the reach (MJX or C MuJoCo).
          proposer: the trained proposer (needed for "affordance" and ``observe_grid``).
        """
        _check(action_space, proposer, observe_grid)
        self.tasks, self.action_space, self.physics = tasks, action_space, physics
        self.proposer = proposer
        self.episode_length, self.success_radius = episode_length, success_radius
        self.observe_image, self.observe_grid = observe_image, observe_grid
        self._num_tasks = int(tasks.goal.shape[0])

    def reset(self, rng: jax.Array) -> brax_base.State:
        index = jax.random.randint(rng, (), 0, self._num_tasks)
        scene = jax.tree.map(lambda x: x[index], self.tasks.scene)
        rest = self.physics.rest(scene)
        context, features = [], jnp.zeros((0,))
        if self.observe_image or self.proposer is not None:
            image = reacher.depth_image(self.physics.model, rest)
        if self.observe_image:
            context.append(image.reshape(-1))
        if self.proposer is not None:
            features = training.features(
                self.proposer.model, self.proposer.params["predictor"], image
            )
        if self.observe_grid:
            predicted = training.predicted_grid(self.proposer.model, self.proposer.params, image)
            context.append(predicted[:, training.TIP].reshape(-1))
        task = ReacherTask(
            scene=scene,
            goal=self.tasks.goal[index],
            context=jnp.concatenate(context) if context else jnp.zeros((0,)),
            features=features,
            tip=reacher.tip(rest),
            t=jnp.zeros((), jnp.int32),
        )
        return _start_state(task, self._obs(task))

    def _obs(self, task: ReacherTask) -> jax.Array:
        left = 1.0 - task.t / self.episode_length
        return jnp.concatenate(
            [task.goal, task.tip, task.goal - task.tip, left[None], task.context]
        )

    def _angles(self, task: ReacherTask, action: jax.Array) -> jax.Array:
        action = jnp.clip(action, -1.0, 1.0)
        if self.action_space == "raw":
            return action
        return _proposer_angles(self.proposer, task.features, action)

    def interface_grid(self, task: ReacherTask, measured: bool = False) -> jax.Array:
        """[G, 3] the tips of the proposer's grid actions in the episode's scene: predicted by
        its predictor, or ``measured`` (G reaches of the true physics)."""
        model, params = self.proposer.model, self.proposer.params
        angles = training.grid_actions(model, params["proposer"], task.features)
        if measured:
            return jax.vmap(self.physics.reach, in_axes=(None, 0))(task.scene, angles)
        predict = jax.vmap(model.nets.predictor.apply, in_axes=(None, None, 0))
        return predict(params["predictor"]["predictor"], task.features, angles)[:, training.TIP]

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        task = state.pipeline_state
        tip = self.physics.reach(task.scene, self._angles(task, action))
        distance = jnp.linalg.norm(tip - task.goal)
        task = task.replace(tip=tip, t=task.t + 1)
        done = (task.t >= self.episode_length).astype(jnp.float32)
        return state.replace(
            pipeline_state=task, obs=self._obs(task), reward=-distance, done=done,
            metrics={**state.metrics, **_metrics(distance, done, self.success_radius)},
        )  # fmt: skip

    @property
    def observation_size(self) -> int:
        size = 10 + (RC.IMAGE_SIZE**2 if self.observe_image else 0)
        return size + (3 * self.proposer.model.grid.shape[0] if self.observe_grid else 0)

    @property
    def action_size(self) -> int:
        return RC.NUM_JOINTS if self.action_space == "raw" else 2

    @property
    def backend(self) -> str:
        return self.physics.backend


# ---- hexapod -------------------------------------------------------------------------------------


@struct.dataclass
class HexapodTask:
    """One hexapod episode.

    Attributes:
      physics: the world's physics state (``rl_physics.HexapodPhysics``).
      origin: [24] the sensors at the episode's start (absolute; [30] with the proposer's
        sensor_velocity).
      goal: [2] the goal displacement from the start (physical units).
      distance: [] the body's distance to the goal now.
      t: [] int32 time points done.
      raw_sigma: [24] (or [30]) the predictor's raw sigma the predicted grid imagines from: the
        rest state's, or with the proposer's ``sigma`` "carry" stepped once per time point from
        the true state with the coefficients executed there.
    """

    physics: object
    origin: jax.Array
    goal: jax.Array
    distance: jax.Array
    t: jax.Array
    raw_sigma: jax.Array


class HexapodGoalEnv(brax_base.Env):
    """Walk to a goal on the plane in ``episode_length`` time points (module docstring)."""

    def __init__(
        self,
        action_space: ActionSpace,
        physics: rl_physics.HexapodPhysics,
        *,
        proposer: Proposer | None = None,
        episode_length: int = HC.NUM_TIME_POINTS,
        success_radius: float = 1.0,
        goal_source: str = "disc",
        goal_radius: float = 8.0,
        grid_outcomes: jax.Array | None = None,
        raw_action_scale: float = 0.3,
        observe_grid: bool = False,
    ):
        """
        Args:
          action_space: "raw" (36 coefficients) or "affordance" (omega).
          physics: one time point (MJX or C MuJoCo) and the settled start.
          proposer: the trained proposer (needed for "affordance" and ``observe_grid``).
          goal_source: "disc", uniform (by area) in the disc of ``goal_radius`` around the start;
            "grid", the TRUE outcome grid ``grid_outcomes`` [G, 2] (final displacements of the
            proposer's grid policies) interpolated at a random omega (reachable by construction).
          raw_action_scale: raw coefficient = scale * action (default 0.3, the proposer's bound).
        """
        _check(action_space, proposer, observe_grid)
        if goal_source not in HEXAPOD_GOALS:
            raise ValueError(f"goal_source must be one of disc, grid; got {goal_source!r}")
        if goal_source == "grid" and (proposer is None or grid_outcomes is None):
            raise ValueError('goal_source "grid" needs a proposer and its grid_outcomes')
        self.action_space, self.physics, self.proposer = action_space, physics, proposer
        self.episode_length, self.success_radius = episode_length, success_radius
        self.goal_source, self.goal_radius = goal_source, goal_radius
        self.grid_outcomes = grid_outcomes
        self.raw_action_scale, self.observe_grid = raw_action_scale, observe_grid
        # The proposer's state: the 24 sensors, or 30 with the body's velocities.
        self._velocity = proposer is not None and proposer.model.sensor_velocity
        self._origin = self._sensors(physics.start)
        self._start_xy = physics.qpos(physics.start)[:2]

    def _sensors(self, world) -> jax.Array:
        """[24] or [30] absolute sensors of a world's physics state."""
        qvel = self.physics.qvel(world) if self._velocity else None
        return hexapod.sensors_from_qpos(self.physics.qpos(world), qvel)

    def _goal(self, key: jax.Array) -> jax.Array:
        if self.goal_source == "disc":
            radius_key, angle_key = jax.random.split(key)
            radius = self.goal_radius * jnp.sqrt(jax.random.uniform(radius_key))
            angle = 2.0 * jnp.pi * jax.random.uniform(angle_key)
            return radius * jnp.stack([jnp.cos(angle), jnp.sin(angle)])
        omega = jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0)
        model = self.proposer.model
        return grid.bilinear_outcome(
            self.grid_outcomes, omega, model.side, symmetric=model.symmetric
        )

    def reset(self, rng: jax.Array) -> brax_base.State:
        goal = self._goal(rng)
        task = HexapodTask(
            physics=self.physics.start, origin=self._origin, goal=goal,
            distance=jnp.linalg.norm(goal), t=jnp.zeros((), jnp.int32),
            raw_sigma=jnp.full_like(self._origin, networks.INITIAL_RAW_SIGMA),
        )  # fmt: skip
        return _start_state(task, self._obs(task))

    def _relative(self, task: HexapodTask) -> jax.Array:
        """[24] (or [30]) the sensors with xy relative to the start, as the networks see them."""
        return hexapod.relative_sensors(self._sensors(task.physics), task.origin)

    def _predicted_grid(self, task: HexapodTask, relative: jax.Array) -> jax.Array:
        """[G * 2] imagined final displacements from the start, continuing from now."""
        horizon = self.proposer.horizon
        steps_left = jnp.clip(self.episode_length - task.t, 1, horizon)
        _, means, _ = hexapod_training.imagine_grid(
            self.proposer.model, self.proposer.params, relative, horizon, task.raw_sigma
        )
        final = jnp.take(means, steps_left - 1, axis=1)  # [G, 24]
        return (final[:, :2] / HC.POSITION_SCALE).reshape(-1)

    def interface_grid(self, task: HexapodTask, measured: bool = False) -> jax.Array:
        """[G, 2] the grid policies' final displacements from the start: imagined by the
        predictor from the current state for the time points left (from the raw sigma the
        proposer's ``sigma`` says), or ``measured``, the TRUE outcome grid from rest
        (``grid_outcomes``)."""
        if measured:
            if self.grid_outcomes is None:
                raise ValueError("the measured interface grid needs the env's grid_outcomes")
            return self.grid_outcomes
        return self._predicted_grid(task, self._relative(task)).reshape(-1, 2)

    def _obs(self, task: HexapodTask) -> jax.Array:
        relative = self._relative(task)
        displacement = relative[:2] / HC.POSITION_SCALE  # from the start, physical units
        left = 1.0 - task.t / self.episode_length
        parts = [task.goal, displacement, task.goal - displacement, relative, left[None]]
        if self.observe_grid:
            parts.append(self._predicted_grid(task, relative))
        return jnp.concatenate(parts)

    def _coefficients(self, relative: jax.Array, action: jax.Array) -> jax.Array:
        action = jnp.clip(action, -1.0, 1.0)
        if self.action_space == "raw":
            return self.raw_action_scale * action
        params = self.proposer.params["proposer"]
        return self.proposer.model.nets.proposer.apply(params, relative, action)

    def _carried_sigma(self, task: HexapodTask, coefficients: jax.Array) -> jax.Array:
        """The raw sigma after ``coefficients`` from the task's true state (HexapodTask)."""
        if self.proposer is None or self.proposer.sigma == "reset":
            return task.raw_sigma
        step = control.make_sigma_step(self.proposer.model)
        sensors = self._sensors(task.physics)
        return step(self.proposer.params, sensors, task.origin, task.raw_sigma, coefficients)

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        task = state.pipeline_state
        coefficients = self._coefficients(self._relative(task), action)
        physics = self.physics.step(task.physics, coefficients)
        displacement = self.physics.qpos(physics)[:2] - self._start_xy
        distance = jnp.linalg.norm(task.goal - displacement)
        reward = task.distance - distance
        task = task.replace(
            physics=physics, distance=distance, t=task.t + 1,
            raw_sigma=self._carried_sigma(task, coefficients),
        )  # fmt: skip
        done = (task.t >= self.episode_length).astype(jnp.float32)
        return state.replace(
            pipeline_state=task, obs=self._obs(task), reward=reward, done=done,
            metrics={**state.metrics, **_metrics(distance, done, self.success_radius)},
        )  # fmt: skip

    @property
    def observation_size(self) -> int:
        size = 6 + self._origin.shape[0] + 1
        return size + (2 * self.proposer.model.grid.shape[0] if self.observe_grid else 0)

    @property
    def action_size(self) -> int:
        return HC.ACTION_SIZE if self.action_space == "raw" else 2

    @property
    def backend(self) -> str:
        return self.physics.backend


# ---- the interface's own controller -------------------------------------------------------------


def interface_episodes(
    env: "ReacherGoalEnv | HexapodGoalEnv", keys: jax.Array, measured: bool = False
) -> dict:
    """Episodes [N] (one per key) of the affordance interface's own controller, no learning:
    before every env step, omega by the inverse map of the env's ``interface_grid`` for the
    goal (grid.omega_for_target), the paper's "reach a target by interpolating the grid".

    ``measured`` False: the grid the predictor imagines from the current state (the reacher's
    from rest, the same every reach; the hexapod's re-planned each time point, control.py's
    learned planner in the walk's frame). True: the TRUE grid (the reacher's G reaches in the
    episode's scene; the hexapod's outcome grid from rest, so its omega is held): the interface
    with a perfect predictor. ``env`` is an affordance env; chunks of 256 episodes at a time.

    Returns {"success": [N], "final_distance": [N]}, as the env's episode metrics.
    """
    if env.action_space != "affordance":
        raise ValueError(f"the interface's controller acts in omega; got a {env.action_space} env")
    model = env.proposer.model

    def act(state):
        task = state.pipeline_state
        outcomes = env.interface_grid(task, measured)
        return grid.omega_for_target(outcomes, task.goal, model.side, symmetric=model.symmetric)

    def episode(key):
        state = env.reset(key)
        step = lambda s, _: (env.step(s, act(s)), None)
        state, _ = jax.lax.scan(step, state, None, length=env.episode_length)
        return {name: state.metrics[name] for name in ("success", "final_distance")}

    run = jax.jit(lambda k: jax.lax.map(episode, k, batch_size=min(256, k.shape[0])))
    return jax.tree.map(np.asarray, run(keys))


# ---- training wrapper ----------------------------------------------------------------------------


class FreshResetWrapper(brax_base.Wrapper):
    """brax's ``AutoResetWrapper``, but a finished episode restarts from a FRESH ``reset``.

    brax's wrapper restarts every env from its own first state, so each of ``num_envs`` envs would
    replay one task forever. Here finished episodes draw a new task from a per-env key kept in
    ``info["reset_key"]``. The fresh reset runs only on steps where some episode ended (a
    ``lax.cond`` over the batch): with fixed-length episodes, once per episode.

    ``env`` is the batched, episode-wrapped env; ``batched`` is the batched env under it (whose
    ``reset`` gives the fresh tasks).
    """

    def __init__(self, env: brax_base.Env, batched: brax_base.Env):
        super().__init__(env)
        self.batched = batched

    def reset(self, rng: jax.Array) -> brax_base.State:
        state = self.env.reset(rng)
        return state.replace(info={**state.info, "reset_key": rng})

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        if "steps" in state.info:
            steps = jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"])
            state = state.replace(info={**state.info, "steps": steps})
        state = self.env.step(state.replace(done=jnp.zeros_like(state.done)), action)
        keys = jax.vmap(jax.random.split)(state.info["reset_key"])  # [N, 2, key]
        done = state.done.astype(bool)

        def restart(_):
            fresh = self.batched.reset(keys[:, 1])
            pick = lambda x, y: jnp.where(done.reshape(done.shape + (1,) * (x.ndim - 1)), x, y)
            return jax.tree.map(
                pick, (fresh.pipeline_state, fresh.obs), (state.pipeline_state, state.obs)
            )

        keep = lambda _: (state.pipeline_state, state.obs)
        pipeline_state, obs = jax.lax.cond(jnp.any(done), restart, keep, None)
        info = {**state.info, "reset_key": keys[:, 0]}
        return state.replace(pipeline_state=pipeline_state, obs=obs, info=info)


def wrap_for_training(
    env: brax_base.Env, episode_length: int = 1000, action_repeat: int = 1, randomization_fn=None
) -> brax_base.Wrapper:
    """brax's ``envs.training.wrap`` with :class:`FreshResetWrapper` (PPO's ``wrap_env_fn``)."""
    if randomization_fn is not None:
        raise ValueError("the RL envs take no domain randomization")
    batched = brax_training.VmapWrapper(env)
    episodes = brax_training.EpisodeWrapper(batched, episode_length, action_repeat)
    return FreshResetWrapper(episodes, batched)


def hexapod_grid_outcomes(
    physics: rl_physics.HexapodPhysics, proposer: Proposer, time_points: int
) -> jax.Array:
    """The TRUE outcome grid [G, 2]: final displacements of the proposer's G grid policies.

    Each grid point's policy runs closed loop on the true state from rest for ``time_points``
    time points (``time_points`` * 200 physics steps per grid point).
    """
    env = HexapodGoalEnv("affordance", physics, proposer=proposer, episode_length=time_points)

    def walk(omega):
        state = env.reset(jax.random.key(0))  # the goal is unused
        step = lambda s, _: (env.step(s, omega), None)
        state, _ = jax.lax.scan(step, state, None, length=time_points)
        return physics.qpos(state.pipeline_state.physics)[:2] - env._start_xy

    return jax.jit(jax.vmap(walk))(proposer.model.grid)
