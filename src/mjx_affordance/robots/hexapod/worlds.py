"""The hexapod's physics: worlds stepped one time point at a time, with the backend as an argument.

:class:`Worlds` is the one physics layer the simulator's playouts (``sim.py``), the evaluation,
the walking controller and the RL envs run on. A time point is 2 gait cycles of the clock gait
(``N_SUBSTEPS`` = 200 physics steps); every world starts from the settled rest state (dropped
from the spawn height, 400 steps with zero targets), computed once.

Backends (``physics.resolve_backend``):

- ``"mjx"``: a world's state is an ``mjx.Data``; W worlds are one compiled program per W (a
  ``jax.vmap`` of ``env.simulate_action``'s ``lax.scan``, grouped on the CPU: physics.py's
  LAPACK note) and the one-world :meth:`Worlds.step` is MJX inline.
- ``"mujoco"``: a world's state is the row (time, qpos, qvel) (``mjSTATE_FULLPHYSICS``), float64
  on the host, float32 inside a jitted program (the RL envs' brax state, through
  ``jax.pure_callback``); C MuJoCo's threaded ``mujoco.rollout`` steps every world of a call. The
  actuators' force limits are MuJoCo's own (MJX steps them with ``physics.step_force_limited``,
  which agrees: tests). The constraint solver's warm start is not carried from one time point to
  the next (``mujoco.rollout`` does not return it); MJX carries it. A world that C MuJoCo reset
  (its instability auto-reset, which MJX lacks) gets NaN sensors, so that it fails the
  pipeline's finiteness check as an MJX blow-up does.

Shapes: W worlds; actions [W, 36]; sensors [W, S] (S = 24, or 30 with ``velocity``).
"""

import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_affordance import physics
from mjx_affordance.robots.hexapod import constants as C
from mjx_affordance.robots.hexapod import env

# Worlds per rollout call: bounds the host buffers (about 80 kB a world: 200 substeps of states
# and controls) however many worlds a call has.
_MAX_ROLLOUT_WORLDS = 1024
_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS  # time, qpos, qvel (the hexapod has no act)


def _time_point(body, model: mjx.Model, data: mjx.Data, action: jax.Array, velocity: bool):
    """ONE MJX world, one time point of the robot's env module ``body``: the new data, its
    absolute sensors [S] and qpos [200, nq]."""
    data, qpos = body.simulate_action(model, data, action, record=lambda d: d.qpos)
    return data, body.sensors(data, velocity), qpos


class Worlds:
    """Hexapod worlds in MJX or C MuJoCo (module docstring).

    Attributes:
      backend: "mjx" or "mujoco".
      velocity: whether sensors hold the body's velocities (``HexapodConfig.sensor_velocity``).
      start_data: the settled rest state of ONE world (``mjx.Data``, or a float64 row).
      start: the same as a jitted program's world state (the RL envs' start; a float32 row).
      world_group: on the CPU, the most MJX worlds stepped at once; None elsewhere.
      compile_seconds: {program name: seconds}: ``settle`` (with its one run), and
        ``physics_W{W}`` the MJX time-point program of W worlds.
    """

    # The body: its env module (``make_model``, ``settled_data``, ``simulate_action``,
    # ``sensors``, ``sensors_from_qpos``, ``load_mj_model``, ``clock_basis``), substeps a time
    # point, settling steps and action size (a robot on the same machinery, the Ant, subclasses
    # with its own, and its own :meth:`_host_pose` and :meth:`_host_controls`).
    env = env
    n_substeps = C.N_SUBSTEPS
    n_settle_steps = C.N_SETTLE_STEPS
    action_size = C.ACTION_SIZE

    def __init__(self, backend: str = "auto", velocity: bool = False, nthread: int | None = None):
        self.backend = physics.resolve_backend(backend)
        self.velocity = velocity
        self.compile_seconds: dict[str, float] = {}
        self._compiled: dict[str, Any] = {}
        # One trace of the one-world step for every program that calls it (the RL envs).
        self.step = jax.jit(self.step)
        start = time.perf_counter()
        if self.backend == "mjx":
            self.model = self.env.make_model()
            self.world_group = physics.cpu_world_group(self.model.nv)
            # The same program as the tests': one persistent-cache entry for both.
            self.start_data = jax.block_until_ready(jax.jit(self.env.settled_data)(self.model))
            self.start = self.start_data
        else:
            self._init_host(nthread)
        self.compile_seconds["settle"] = time.perf_counter() - start

    def _init_host(self, nthread: int | None) -> None:
        self.mj_model = self.env.load_mj_model()
        self.model, self.world_group = None, None
        self._pool = physics.RolloutPool(self.mj_model, nthread)
        self.nthread = self._pool.nthread
        self._dt = self.mj_model.opt.timestep
        nq = self.mj_model.nq
        self._qpos = slice(1, 1 + nq)
        self._qvel = slice(1 + nq, 1 + nq + self.mj_model.nv)
        self._cos, self._sin = self.env.clock_basis(self.n_substeps, self._dt)
        data = mujoco.MjData(self.mj_model)
        self._host_pose(data)
        data.ctrl[:] = 0.0
        for _ in range(self.n_settle_steps):
            mujoco.mj_step(self.mj_model, data)
        self.start_data = np.empty(mujoco.mj_stateSize(self.mj_model, _STATE_SPEC))
        mujoco.mj_getState(self.mj_model, data, self.start_data, _STATE_SPEC)
        self.start = jnp.asarray(self.start_data, jnp.float32)

    def _host_pose(self, data: mujoco.MjData) -> None:
        """The pose C MuJoCo settles from: qpos0 (body at SPAWN_HEIGHT, upright, joints at 0)."""

    def _host_controls(self, actions: np.ndarray) -> np.ndarray:
        """C MuJoCo's controls [w, 200, 18] of actions [w, 36] (float64): env.clock_targets per
        world."""
        return (
            self._cos[None] * actions[:, None, : C.NUM_JOINTS]
            + self._sin[None] * actions[:, None, C.NUM_JOINTS :]
        )

    # ---- batches of W worlds (the simulator's playouts, the controllers) ------------------------

    def start_batch(self, n: int):
        """``n`` copies of the rest state (leaves [n, ...], or rows [n, nstate])."""
        if self.backend == "mjx":
            return jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), self.start_data)
        return np.broadcast_to(self.start_data, (n, self.start_data.shape[0])).copy()

    def fork(self, data_batch, copies: int):
        """W worlds' states, each repeated ``copies`` times in a row: W * copies worlds."""
        if self.backend == "mjx":
            return jax.tree.map(lambda x: jnp.repeat(x, copies, axis=0), data_batch)
        return np.repeat(np.asarray(data_batch), copies, axis=0)

    def sensors(self, data_batch) -> jax.Array:
        """Absolute sensors [W, S] of W worlds."""
        if self.backend == "mjx":
            return jax.vmap(lambda d: self.env.sensors(d, self.velocity))(data_batch)
        rows = np.asarray(data_batch)
        qpos = jnp.asarray(rows[:, self._qpos], jnp.float32)
        qvel = jnp.asarray(rows[:, self._qvel], jnp.float32) if self.velocity else None
        return jax.vmap(self.env.sensors_from_qpos)(qpos, qvel)

    def body_xy(self, data_batch) -> jax.Array:
        """The bodies' in-plane positions [W, 2] (physical units)."""
        if self.backend == "mjx":
            return data_batch.qpos[:, :2]
        return jnp.asarray(np.asarray(data_batch)[:, self._qpos][:, :2], jnp.float32)

    def time_point(self, data_batch, actions: jax.Array, place=lambda x: x):
        """One time point of W worlds: (states, absolute sensors [W, S], qpos [W, 200, nq]).

        ``place`` puts the MJX worlds on the devices (the simulator's mesh) before the call.
        """
        if self.backend == "mujoco":
            end, qpos = self._host_time_point(np.asarray(data_batch, np.float64), actions)
            sensors = np.array(self.sensors(end))
            reset = physics.was_reset(end[:, 0], np.asarray(data_batch)[:, 0], self.n_substeps,
                                      self._dt)  # fmt: skip
            sensors[reset] = np.nan
            return end, jnp.asarray(sensors), jnp.asarray(qpos)
        data_batch, actions = place((data_batch, actions))
        name = f"physics_W{actions.shape[0]}"
        if name not in self._compiled:
            body, velocity, model = self.env, self.velocity, self.model
            run = physics.grouped_vmap(lambda d, a: _time_point(body, model, d, a, velocity),
                                       self.world_group)  # fmt: skip
            start = time.perf_counter()
            self._compiled[name] = jax.jit(run).lower(data_batch, actions).compile()
            self.compile_seconds[name] = time.perf_counter() - start
        return self._compiled[name](data_batch, actions)

    def _host_time_point(self, states: np.ndarray, actions) -> tuple[np.ndarray, np.ndarray]:
        """C MuJoCo: final states [W, nstate] (float64) and qpos [W, 200, nq] (float32)."""
        actions = np.asarray(actions, np.float64)
        n, nq = states.shape[0], self.mj_model.nq
        end = np.empty_like(states)
        qpos = np.empty((n, self.n_substeps, nq), np.float32)
        for first in range(0, n, _MAX_ROLLOUT_WORLDS):
            rows = slice(first, min(n, first + _MAX_ROLLOUT_WORLDS))
            control = self._host_controls(actions[rows])
            out, _ = self._pool.rollout(states[rows], control, self.n_substeps)
            end[rows] = out[:, -1]
            qpos[rows] = out[:, :, self._qpos]
        return end, qpos

    # ---- ONE world inside a jitted program (the RL envs) --------------------------------------

    def qpos(self, state) -> jax.Array:
        """The world's qpos [nq] (free joint xyz, quaternion wxyz, then the 18 hinges)."""
        return state.qpos if self.backend == "mjx" else state[self._qpos]

    def qvel(self, state) -> jax.Array:
        """The world's qvel [nv] (free joint linear and angular, then the 18 hinges)."""
        return state.qvel if self.backend == "mjx" else state[self._qvel]

    def step(self, state, action: jax.Array):
        """ONE world's state after one time point of the clock coefficients ``action`` [36]."""
        if self.backend == "mjx":
            data, _ = self.env.simulate_action(self.model, state, action)
            return data
        out = jax.ShapeDtypeStruct(state.shape, jnp.float32)
        return jax.pure_callback(self._host_step, out, state, action, vmap_method="broadcast_all")

    def _host_step(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """C MuJoCo time points of any batch: float32 states [..., nstate], actions [..., 36]."""
        lead = np.shape(actions)[:-1]
        states = np.asarray(states, np.float64).reshape(-1, np.shape(states)[-1])
        end, _ = self._host_time_point(states, np.reshape(actions, (-1, self.action_size)))
        reset = physics.was_reset(end[:, 0], states[:, 0], self.n_substeps, self._dt)
        end = end.astype(np.float32)
        end[reset] = np.nan
        return end.reshape(lead + (end.shape[-1],))


@functools.cache
def shared(backend: str, velocity: bool = False) -> Worlds:
    """One :class:`Worlds` per (backend, velocity) in a process (settled once, traced once)."""
    return Worlds(backend, velocity)
