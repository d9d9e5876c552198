"""Physics of the RL tasks (rl_envs.py): one reach of the arm, one time point of the hexapod.

Two backends behind one interface, each written for ONE world (vmap it):

- ``"mjx"``: MJX inside the compiled program (the GPU path).
- ``"mujoco"``: C MuJoCo's threaded ``mujoco.rollout`` on the host, called through
  ``jax.pure_callback``. Under ``jax.vmap`` the callback gets the whole batch at once
  (``vmap_method="broadcast_all"``), so one rollout call steps every world of a brax step. On a
  2-core CPU this is 15-26x MJX's throughput and compiles no physics (an MJX reach program takes
  about a minute to compile there), as the project's ``sim_backend`` rule: ``"auto"`` is C MuJoCo
  on a CPU and MJX elsewhere (``data.resolve_sim_backend``).

Each world's function is jitted once per physics object (:meth:`ReacherPhysics.reach`, ``rest``,
:meth:`HexapodPhysics.step`). brax traces the env again for every PPO run, and for several
programs within one; a jitted function called with the same input types reuses its trace, and an
MJX reach or time point takes seconds to trace.

The C backend follows ``data.MujocoReacherSimulator`` and ``hexapod_sim.MujocoHexapodSimulator``
(the same MJCF, servos held for the same substeps, tested against MJX there). A world that C
MuJoCo reset (its instability auto-reset, which MJX lacks) comes back as NaN. The hexapod's C
state is the float32 row (time, qpos, qvel) (``mjSTATE_FULLPHYSICS``): the brax state holds
float32 arrays, so a C world restarts each time point from its state rounded to float32 and
without the constraint solver's warm start (about 1e-7 relative; walking is sensitive to such
differences, so C and MJX walks agree in distribution, not world by world).
"""

import functools
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from mjx_affordance import data
from mjx_affordance.envs import hexapod, reacher
from mjx_affordance.envs import hexapod_constants as HC
from mjx_affordance.envs import reacher_constants as RC

_FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS
_ARM_CONTROL = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS  # ctrl, then mocap
_TIP = slice(RC.OUTCOME_SIZE - 3, RC.OUTCOME_SIZE)  # the tip in arm.xml's 24 sensors


def _pool(nthread: int | None) -> tuple[mj_rollout.Rollout, int]:
    n = nthread if nthread is not None else max(1, os.cpu_count() or 1)
    return mj_rollout.Rollout(nthread=n), n


def _was_reset(states: np.ndarray, start_time: np.ndarray, n_substeps: int, dt: float):
    """Worlds [n] whose final time [n] is not start + n_substeps dt: C MuJoCo reset them."""
    return np.abs(states[:, 0] - (start_time + n_substeps * dt)) > 0.5 * dt


class ReacherPhysics:
    """One reach of the arm from rest: hold 8 target angles for ``N_SUBSTEPS`` steps.

    Attributes:
      backend: "mjx" or "mujoco" (resolved from "auto").
      model: the MJX arm (depth images are always cast with ``mjx.ray``).
      rest: ``reacher.rest_data`` of a scene on ``model``, jitted.
      reach_batch: :meth:`reach` of N worlds, jitted.
    """

    def __init__(self, backend: str = "auto", nthread: int | None = None):
        self.backend = data.resolve_sim_backend(backend)
        self.model = reacher.make_model()
        self.reach = jax.jit(self.reach)  # one trace for every program (module docstring)
        self.rest = jax.jit(functools.partial(reacher.rest_data, self.model))
        self.reach_batch = jax.jit(jax.vmap(self.reach))  # scenes [N], angles [N, 8] -> [N, 3]
        if self.backend == "mujoco":
            self._mj_model = reacher.load_mj_model()
            self._pool, n = _pool(nthread)
            self._datas = [mujoco.MjData(self._mj_model) for _ in range(n)]

    def reach(self, scene: reacher.Scene, angles: jax.Array) -> jax.Array:
        """The tip [3] after holding ``angles`` [8] (clipped to [-1, 1]) from rest in ``scene``."""
        if self.backend == "mjx":
            rest = reacher.rest_data(self.model, scene)
            return reacher.tip(reacher.simulate_action(self.model, rest, angles))
        out = jax.ShapeDtypeStruct((3,), jnp.float32)
        return jax.pure_callback(
            self._host_reach, out, scene.mocap_pos, angles, vmap_method="broadcast_all"
        )

    def _host_reach(self, mocap_pos: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """C MuJoCo reaches of a batch: mocap_pos [..., 10, 3], angles [..., 8] -> tips [..., 3]."""
        lead = np.shape(angles)[:-1]
        targets = np.clip(np.asarray(angles, np.float64).reshape(-1, RC.NUM_JOINTS), -1.0, 1.0)
        n = targets.shape[0]
        mocap = np.asarray(mocap_pos, np.float64).reshape(n, -1)
        control = np.concatenate([targets, mocap], axis=1)[:, None]
        control = np.broadcast_to(control, (n, RC.N_SUBSTEPS, control.shape[-1]))
        state0 = np.zeros((n, mujoco.mj_stateSize(self._mj_model, _FULLPHYSICS)))  # rest
        states, sensordata = self._pool.rollout(
            [self._mj_model] * n, self._datas, state0, np.ascontiguousarray(control),
            control_spec=_ARM_CONTROL, nstep=RC.N_SUBSTEPS,
        )  # fmt: skip
        tips = sensordata[:, -1, _TIP].astype(np.float32)
        reset = _was_reset(states[:, -1], state0[:, 0], RC.N_SUBSTEPS, self._mj_model.opt.timestep)
        tips[reset] = np.nan
        return tips.reshape(lead + (3,))


class HexapodPhysics:
    """One time point of the hexapod's clock gait (``N_SUBSTEPS`` = 200 steps).

    A world's physics state is an ``mjx.Data`` ("mjx") or a float32 row (time, qpos, qvel)
    ("mujoco"); :meth:`qpos` and :meth:`qvel` read either.

    Attributes:
      backend: "mjx" or "mujoco" (resolved from "auto").
      start: the settled rest state (one world), computed once: dropped from the spawn height and
        settled for 400 steps with zero targets (``hexapod.settled_data``).
    """

    def __init__(self, backend: str = "auto", nthread: int | None = None):
        self.backend = data.resolve_sim_backend(backend)
        self.step = jax.jit(self.step)  # one trace for every program (module docstring)
        if self.backend == "mjx":
            self.model = hexapod.make_model()
            # The same program as tests/test_hexapod.py's and hexapod_sim's: one cache entry.
            self.start = jax.jit(hexapod.settled_data)(self.model)
            return
        self._mj_model = hexapod.load_mj_model()
        self._pool, n = _pool(nthread)
        self._datas = [mujoco.MjData(self._mj_model) for _ in range(n)]
        mj_data = mujoco.MjData(self._mj_model)  # qpos0: at the spawn height, joints at 0
        for _ in range(HC.N_SETTLE_STEPS):
            mujoco.mj_step(self._mj_model, mj_data)
        start = np.empty(mujoco.mj_stateSize(self._mj_model, _FULLPHYSICS))
        mujoco.mj_getState(self._mj_model, mj_data, start, _FULLPHYSICS)
        self.start = jnp.asarray(start, jnp.float32)
        phase = 2.0 * np.pi * np.arange(HC.N_SUBSTEPS) * HC.SIM_DT / HC.CLOCK_PERIOD
        self._cos, self._sin = np.cos(phase)[:, None], np.sin(phase)[:, None]

    def qpos(self, state) -> jax.Array:
        """The world's qpos [nq] (free joint xyz, quaternion wxyz, then the 18 hinges)."""
        if self.backend == "mjx":
            return state.qpos
        return state[1 : 1 + self._mj_model.nq]

    def qvel(self, state) -> jax.Array:
        """The world's qvel [nv] (free joint linear and angular, then the 18 hinges)."""
        if self.backend == "mjx":
            return state.qvel
        nq, nv = self._mj_model.nq, self._mj_model.nv
        return state[1 + nq : 1 + nq + nv]

    def step(self, state, action: jax.Array):
        """The state after one time point of the clock coefficients ``action`` [36]."""
        if self.backend == "mjx":
            data_t, _ = hexapod.simulate_action(self.model, state, action)
            return data_t
        out = jax.ShapeDtypeStruct(state.shape, jnp.float32)
        return jax.pure_callback(self._host_step, out, state, action, vmap_method="broadcast_all")

    def _host_step(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """C MuJoCo time points of any batch: states [..., nstate], actions [..., 36]."""
        lead = np.shape(actions)[:-1]
        states = np.asarray(states, np.float64).reshape(-1, np.shape(states)[-1])
        a = np.asarray(actions, np.float64).reshape(-1, HC.ACTION_SIZE)
        n = a.shape[0]
        control = self._cos[None] * a[:, None, : HC.NUM_JOINTS]
        control = control + self._sin[None] * a[:, None, HC.NUM_JOINTS :]  # clock_targets
        out, _ = self._pool.rollout(
            [self._mj_model] * n, self._datas, states, control, nstep=HC.N_SUBSTEPS
        )
        end = out[:, -1].astype(np.float32)
        reset = _was_reset(out[:, -1], states[:, 0], HC.N_SUBSTEPS, self._mj_model.opt.timestep)
        end[reset] = np.nan
        return end.reshape(lead + (end.shape[-1],))
