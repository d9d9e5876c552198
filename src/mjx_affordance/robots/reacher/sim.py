"""The arm's physics: ONE simulator with the backend (MJX or C MuJoCo) as an argument.

:class:`Simulator` serves every part of the package:

- batches of worlds for collection and evaluation (``images``, ``outcomes``): compiled once for
  ``batch`` worlds and run ``batch`` at a time, or (``backend="mujoco"``) the outcomes from C
  MuJoCo's threaded ``mujoco.rollout``, about 15x MJX's throughput on a CPU;
- ONE world inside a jitted program (``rest``, ``reach``): the RL envs' step, MJX inline or C
  MuJoCo through ``jax.pure_callback`` (under ``vmap`` the callback gets the whole batch);
- the differentiable MJX models the proposer trains through (:func:`differentiable`).

Depth images always come from MJX (``mjx.ray``). C MuJoCo's outcomes are arm.xml's framepos
sensors, which are :func:`env.outcome` (tested against MJX); as in MJX, sensors are computed at
the start of a step, so both report the positions before the last integration. A world that C
MuJoCo reset (its instability auto-reset, which MJX lacks) gets a NaN outcome, so that it fails
the pipeline's finiteness check as an MJX blow-up does.
"""

import functools
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_affordance import gradients, physics, sharding, solver
from mjx_affordance.robots.reacher import constants as RC
from mjx_affordance.robots.reacher import env

# Worlds per rollout call: bounds the host buffers (about 60 kB a world: 100 steps of controls,
# states and sensors) however large ``batch`` is.
_MAX_ROLLOUT_WORLDS = 1024
_CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS  # ctrl, mocap
_FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS


class Simulator:
    """The arm's physics (module docstring).

    Attributes:
      backend: "mjx" or "mujoco" (resolved from "auto": C MuJoCo on a CPU).
      model: the MJX arm (images, and everything with ``backend="mjx"``).
      batch: worlds per compiled MJX call of ``images`` and ``outcomes``.
      compile_seconds: {program name: seconds} of the batched programs compiled so far.
    """

    def __init__(
        self,
        backend: str = "auto",
        batch: int = _MAX_ROLLOUT_WORLDS,
        mesh: jax.sharding.Mesh | None = None,
        nthread: int | None = None,
        mj_model: mujoco.MjModel | None = None,
    ):
        """
        Args:
          backend: "auto", "mjx" or "mujoco".
          batch: worlds per MJX call; the C rollout runs ``min(batch, 1024)`` worlds per call.
          mesh: devices to split the MJX programs' worlds over (``batch`` must divide by their
            number); the C rollout runs on the host whatever the mesh.
          nthread: rollout threads (one MjData each); default ``os.cpu_count()``.
          mj_model: the arm in C MuJoCo; default arm.xml (``env.load_mj_model``).
        """
        sharding.check_divisible(mesh, batch=batch)
        self.backend = physics.resolve_backend(backend)
        self.model = env.make_model()
        self.batch = batch
        self.mesh = mesh
        self.compile_seconds: dict[str, float] = {}
        self._compiled: dict[str, object] = {}
        self._images = jax.jit(jax.vmap(lambda s: env.scene_image(self.model, s)))
        self._outcomes = jax.jit(jax.vmap(lambda s, a: env.act_from_rest(self.model, s, a)))
        # One trace of the one-world functions for every program that calls them: brax traces an
        # RL env again for every PPO run, and an MJX reach takes seconds to trace.
        self.reach = jax.jit(self.reach)
        self.reach_batch = jax.jit(jax.vmap(self.reach))  # scenes [N], angles [N, 8] -> [N, 3]
        self.rest = jax.jit(functools.partial(env.rest_data, self.model))
        if self.backend == "mujoco":
            self._init_host(env.load_mj_model() if mj_model is None else mj_model, nthread)

    def _init_host(self, mj_model: mujoco.MjModel, nthread: int | None) -> None:
        """C MuJoCo's pool and the rollout's input and output buffers, made once."""
        if mj_model.nsensordata != RC.OUTCOME_SIZE:
            raise ValueError(
                f"the C model must have the {RC.OUTCOME_SIZE} outcome sensors of arm.xml, got "
                f"nsensordata={mj_model.nsensordata}"
            )
        self.mj_model = mj_model
        self._pool = physics.RolloutPool(mj_model, nthread)
        self.nthread = self._pool.nthread
        worlds = min(self.batch, _MAX_ROLLOUT_WORLDS)
        nstate = mujoco.mj_stateSize(mj_model, _FULLPHYSICS)
        ncontrol = mujoco.mj_stateSize(mj_model, _CONTROL_SPEC)
        self._state0 = np.zeros((worlds, nstate))  # time 0, qpos 0, qvel 0
        self._control = np.zeros((worlds, RC.N_SUBSTEPS, ncontrol))
        self._state = np.zeros((worlds, RC.N_SUBSTEPS, nstate))
        self._sensordata = np.zeros((worlds, RC.N_SUBSTEPS, mj_model.nsensordata))

    # ---- batches of worlds -------------------------------------------------------------------

    def _run(self, name: str, fn, *args):
        n = args[0].active.shape[0]
        pad = -n % self.batch
        padded = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]), args)
        chunk = lambda i: sharding.shard_batch(
            jax.tree.map(lambda x: x[i : i + self.batch], padded), self.mesh, "batch"
        )
        if name not in self._compiled:
            start = time.perf_counter()
            self._compiled[name] = fn.lower(*chunk(0)).compile()
            self.compile_seconds[name] = time.perf_counter() - start
        outs = [self._compiled[name](*chunk(i)) for i in range(0, n + pad, self.batch)]
        return jnp.concatenate(outs)[:n]

    def images(self, scenes: env.Scene) -> jax.Array:
        """Rest depth images [N, 24, 24] of N scenes."""
        return self._run("images", self._images, scenes)

    def outcomes(self, scenes: env.Scene, actions: jax.Array) -> jax.Array:
        """Outcomes [N, 24] (float32) of actions [N, 8] from rest in N scenes."""
        if self.backend == "mjx":
            return self._run("outcomes", self._outcomes, scenes, actions)
        mocap = np.asarray(scenes.mocap_pos, np.float64)
        return jnp.asarray(self._host_outcomes(mocap, np.asarray(actions)))

    def _host_outcomes(self, mocap_pos: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """C MuJoCo outcomes [n, 24] float32 of angles [n, 8] from rest among mocap_pos [n, 10,
        3]: servo targets (the clipped angles) and obstacle positions held for ``N_SUBSTEPS``."""
        targets = np.clip(np.asarray(actions, np.float64), -1.0, 1.0)
        mocap = np.asarray(mocap_pos, np.float64).reshape(targets.shape[0], -1)
        out = np.empty((targets.shape[0], RC.OUTCOME_SIZE), np.float32)
        worlds = self._control.shape[0]
        for start in range(0, targets.shape[0], worlds):
            n = min(worlds, targets.shape[0] - start)
            self._control[:n, :, : RC.NUM_JOINTS] = targets[start : start + n, None]
            self._control[:n, :, RC.NUM_JOINTS :] = mocap[start : start + n, None]
            self._pool.rollout(
                self._state0[:n],
                self._control[:n],
                RC.N_SUBSTEPS,
                control_spec=_CONTROL_SPEC,
                skip_checks=True,
                state=self._state[:n],
                sensordata=self._sensordata[:n],
            )
            final = self._sensordata[:n, -1].astype(np.float32)
            dt = self.mj_model.opt.timestep
            final[physics.was_reset(self._state[:n, -1, 0], 0.0, RC.N_SUBSTEPS, dt)] = np.nan
            out[start : start + n] = final
        return out

    # ---- one world, inside a jitted program ----------------------------------------------------

    def reach(self, scene: env.Scene, angles: jax.Array) -> jax.Array:
        """The tip [3] after holding ``angles`` [8] (clipped to [-1, 1]) from rest in ``scene``."""
        if self.backend == "mjx":
            rest = env.rest_data(self.model, scene)
            return env.tip(env.simulate_action(self.model, rest, angles))
        host = lambda mocap, a: self._host_tips(mocap, a)
        out = jax.ShapeDtypeStruct((3,), jnp.float32)
        return jax.pure_callback(host, out, scene.mocap_pos, angles, vmap_method="broadcast_all")

    def _host_tips(self, mocap_pos: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """C MuJoCo tips of a batch: mocap_pos [..., 10, 3], angles [..., 8] -> [..., 3]."""
        lead = np.shape(angles)[:-1]
        angles = np.asarray(angles).reshape(-1, RC.NUM_JOINTS)
        mocap = np.broadcast_to(mocap_pos, lead + np.shape(mocap_pos)[-2:]).reshape(
            angles.shape[0], -1, 3
        )
        return self._host_outcomes(mocap, angles)[:, -3:].reshape(lead + (3,))


def make_simulator(config, batch: int | None = None, mesh: jax.sharding.Mesh | None = None):
    """The simulator of a config's ``sim_backend`` with ``batch`` worlds per call (default the
    config's ``collect_batch``)."""
    return Simulator(config.sim_backend, config.collect_batch if batch is None else batch, mesh)


def random_actions(key: jax.Array, n: int) -> jax.Array:
    """The original's random actions, U(-1, 1)^8. [n, 8]."""
    return jax.random.uniform(key, (n, RC.NUM_JOINTS), minval=-1.0, maxval=1.0)


def sample_scenes(key: jax.Array, n: int, min_obstacles: int = 0) -> env.Scene:
    """``n`` random scenes (leaves [n, ...])."""
    return jax.vmap(lambda k: env.sample_scene(k, min_obstacles=min_obstacles))(
        jax.random.split(key, n)
    )


# ---- the differentiable physics of the true and hybrid proposer -------------------------------


class DifferentiablePhysics(NamedTuple):
    """The arm's two MJX models: accurate (for values) and differentiable (for gradients)."""

    accurate: mjx.Model
    differentiable: mjx.Model
    n_substeps: int  # steps per reach (the action is held this long)


def differentiable(
    options: gradients.GradientOptions,
    mj_model: mujoco.MjModel | None = None,
    n_substeps: int = RC.N_SUBSTEPS,
) -> DifferentiablePhysics:
    """The arm's models for ``options`` (default: arm.xml, ``N_SUBSTEPS`` steps per reach).

    ``n_substeps`` below one action's length is for cheap gradient tests only: the servos do not
    settle.
    """
    options.validate()
    model = mjx.put_model(env.load_mj_model() if mj_model is None else mj_model)
    model = physics.cast(model, options.dtype)
    return DifferentiablePhysics(model, gradients.differentiable_copy(model, options), n_substeps)


def rest_data(model: mjx.Model, scene: env.Scene, action) -> mjx.Data:
    """ONE world at rest in ``scene`` (the model's dtype), holding ``action`` [8] (clipped)."""
    data = physics.cast(mjx.make_data(model), model.body_mass.dtype)
    data = data.replace(mocap_pos=scene.mocap_pos.astype(data.mocap_pos.dtype))
    data = mjx.kinematics(model, data)
    return data.replace(ctrl=jnp.clip(action, -1.0, 1.0).astype(data.qpos.dtype))


def reach_outcome(
    model: mjx.Model, scene: env.Scene, action, n_substeps: int, remat: bool,
    solver_gradient: solver.SolverGradient = "unrolled",
):  # fmt: skip
    """ONE world: the outcome [24] of holding ``action`` [8] from rest in ``scene`` (in the
    model's dtype, rematerialising each step with ``remat``; the solver's gradient
    ``solver_gradient``, ``solver.step``)."""
    data = rest_data(model, scene, action)
    step = functools.partial(solver.step, gradient=solver_gradient)  # mjx.step's values
    step = gradients.step_fn(step, remat)
    data, _ = jax.lax.scan(lambda d, _: (step(model, d), None), data, None, length=n_substeps)
    return env.outcome(data).astype(action.dtype)
