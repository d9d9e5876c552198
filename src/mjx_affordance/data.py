"""The experience dataset (device arrays) and batched simulation for the reacher.

The dataset is preallocated at its final capacity so that every jitted function sees one shape for
the whole run; ``size`` says how many rows are filled.

Simulation has two backends behind one interface (``images``, ``outcomes``, ``batch``,
``compile_seconds``): :class:`ReacherSimulator` runs everything in MJX;
:class:`MujocoReacherSimulator` takes the images from the same MJX program but the outcomes from
C MuJoCo's multithreaded ``mujoco.rollout`` (about 15x faster on a CPU).
:func:`make_reacher_simulator` picks one.
"""

import os
import time
from typing import Literal

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx
from mujoco import rollout as mj_rollout

from mjx_affordance import configs, sharding
from mjx_affordance.envs import hexapod_constants as HC
from mjx_affordance.envs import reacher
from mjx_affordance.envs import reacher_constants as RC

SimBackend = Literal["mjx", "mujoco"]


@struct.dataclass
class ReacherDataset:
    """Rows of (rest depth image, action, outcome), the first ``size`` of them valid.

    Attributes:
      images: [capacity, 24, 24] normalised depth at rest.
      actions: [capacity, 8] target angles.
      outcomes: [capacity, 24] segment ends after the action.
      size: [] int32.
    """

    images: jax.Array
    actions: jax.Array
    outcomes: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.actions.shape[0]


def empty_reacher_dataset(capacity: int) -> ReacherDataset:
    """An empty dataset with room for ``capacity`` rows."""
    side = RC.IMAGE_SIZE
    return ReacherDataset(
        images=jnp.zeros((capacity, side, side), jnp.float32),
        actions=jnp.zeros((capacity, RC.NUM_JOINTS), jnp.float32),
        outcomes=jnp.zeros((capacity, RC.OUTCOME_SIZE), jnp.float32),
        size=jnp.zeros((), jnp.int32),
    )


def add(dataset: ReacherDataset, images, actions, outcomes) -> ReacherDataset:
    """Appends rows ([n, ...] each). Raises ValueError if they do not fit."""
    return _append(dataset, images=images, actions=actions, outcomes=outcomes)


def _append(dataset, **rows):
    """Writes ``rows`` (name -> [n, ...]) after the dataset's ``size`` valid rows."""
    n = next(iter(rows.values())).shape[0]
    size = int(dataset.size)
    if size + n > dataset.capacity:
        raise ValueError(f"dataset full: {size} + {n} rows > capacity {dataset.capacity}")
    put = lambda buf, new: jax.lax.dynamic_update_slice_in_dim(buf, new.astype(buf.dtype), size, 0)
    updates = {name: put(getattr(dataset, name), value) for name, value in rows.items()}
    return dataset.replace(**updates, size=dataset.size + n)


@struct.dataclass
class HexapodDataset:
    """Recorded playouts, the first ``size`` of them valid.

    States are sensor vectors ([24], envs/hexapod.py) with the body's xy relative to the playout's
    start (``hexapod.relative_sensors``), so every start has xy = 0.

    Attributes:
      starts: [capacity, 24] state before the first time point (the settled rest state).
      actions: [capacity, L, 36] clock coefficients of the L time points.
      states: [capacity, L, 24] state after each time point.
      size: [] int32.
    """

    starts: jax.Array
    actions: jax.Array
    states: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.actions.shape[0]


def empty_hexapod_dataset(
    capacity: int, playout_length: int, state_size: int = HC.SENSOR_SIZE
) -> HexapodDataset:
    """An empty dataset with room for ``capacity`` playouts of ``playout_length`` time points of
    ``state_size`` numbers (HexapodConfig.state_size)."""
    return HexapodDataset(
        starts=jnp.zeros((capacity, state_size), jnp.float32),
        actions=jnp.zeros((capacity, playout_length, HC.ACTION_SIZE), jnp.float32),
        states=jnp.zeros((capacity, playout_length, state_size), jnp.float32),
        size=jnp.zeros((), jnp.int32),
    )


def add_playouts(dataset: HexapodDataset, starts, actions, states) -> HexapodDataset:
    """Appends playouts ([n, ...] each). Raises ValueError if they do not fit."""
    return _append(dataset, starts=starts, actions=actions, states=states)


class ReacherSimulator:
    """The two batched MJX programs every reacher stage uses, compiled once for ``batch`` worlds.

    ``images(scenes)`` and ``outcomes(scenes, actions)`` take any number N of worlds and run them
    ``batch`` at a time (the last chunk padded), so collection and evaluation share one compiled
    physics program. Compile times are kept in ``compile_seconds``. With a ``mesh`` of several
    devices each chunk of worlds is split over them (``batch`` must divide by the device count).
    """

    backend: SimBackend = "mjx"

    def __init__(self, model: mjx.Model, batch: int, mesh: jax.sharding.Mesh | None = None):
        sharding.check_divisible(mesh, batch=batch)
        self.model = model
        self.batch = batch
        self.mesh = mesh
        self.compile_seconds: dict[str, float] = {}
        self._images = jax.jit(jax.vmap(lambda s: reacher.scene_image(model, s)))
        self._outcomes = jax.jit(jax.vmap(lambda s, a: reacher.act_from_rest(model, s, a)))
        self._compiled: dict[str, object] = {}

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

    def images(self, scenes: reacher.Scene) -> jax.Array:
        """Rest depth images [N, 24, 24] of N scenes."""
        return self._run("images", self._images, scenes)

    def outcomes(self, scenes: reacher.Scene, actions: jax.Array) -> jax.Array:
        """Outcomes [N, 24] of actions [N, 8] from rest in N scenes."""
        return self._run("outcomes", self._outcomes, scenes, actions)


# Worlds per rollout call: bounds the host buffers (about 60 kB a world: 100 steps of controls,
# states and sensors) however large ``batch`` is.
_MAX_ROLLOUT_WORLDS = 1024
_CONTROL_SPEC = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS
_FULLPHYSICS = mujoco.mjtState.mjSTATE_FULLPHYSICS


class MujocoReacherSimulator(ReacherSimulator):
    """:class:`ReacherSimulator` with its outcomes from C MuJoCo (``mujoco.rollout``, float64).

    ``images`` is the MJX program (cheap). ``outcomes`` rolls out every world from qpos = qvel = 0
    with control = [servo targets (the clipped action), obstacle positions (mocap_pos)] held for
    ``N_SUBSTEPS`` steps, and returns the last step's sensordata: arm.xml's framepos sensors,
    which are :func:`reacher.outcome`. As in MJX, sensors are computed at the start of a step, so
    both backends report the positions before the last integration. One thread pool and one MjData
    per thread are made here and reused, and so are the input and output buffers; the model is
    shared read-only, never copied.

    A world whose simulation C MuJoCo reset (its instability auto-reset, which MJX does not have)
    gets a NaN outcome, so that it fails the pipeline's finiteness check as an MJX blow-up does.

    Args:
      model: the MJX arm (for ``images``).
      batch: worlds per MJX images call; the rollout runs ``min(batch, 1024)`` worlds per call.
      mj_model: the same arm in C MuJoCo; default :func:`reacher.load_mj_model`.
      nthread: rollout threads (one MjData each); default ``os.cpu_count()``.
      mesh: devices to split the MJX images' worlds over (the rollout runs on the host).
    """

    backend: SimBackend = "mujoco"

    def __init__(
        self,
        model: mjx.Model,
        batch: int,
        mj_model: mujoco.MjModel | None = None,
        nthread: int | None = None,
        mesh: jax.sharding.Mesh | None = None,
    ):
        super().__init__(model, batch, mesh)
        self.mj_model = reacher.load_mj_model() if mj_model is None else mj_model
        if self.mj_model.nsensordata != RC.OUTCOME_SIZE:
            raise ValueError(
                f"the C model must have the {RC.OUTCOME_SIZE} outcome sensors of arm.xml, got "
                f"nsensordata={self.mj_model.nsensordata}"
            )
        self.nthread = nthread if nthread is not None else max(1, os.cpu_count() or 1)
        self._pool = mj_rollout.Rollout(nthread=self.nthread)
        self._datas = [mujoco.MjData(self.mj_model) for _ in range(self.nthread)]
        worlds = min(batch, _MAX_ROLLOUT_WORLDS)
        nstate = mujoco.mj_stateSize(self.mj_model, _FULLPHYSICS)
        ncontrol = mujoco.mj_stateSize(self.mj_model, _CONTROL_SPEC)
        self._models = [self.mj_model] * worlds  # references, not copies
        self._state0 = np.zeros((worlds, nstate))  # time 0, qpos 0, qvel 0
        self._control = np.zeros((worlds, RC.N_SUBSTEPS, ncontrol))
        self._state = np.zeros((worlds, RC.N_SUBSTEPS, nstate))
        self._sensordata = np.zeros((worlds, RC.N_SUBSTEPS, self.mj_model.nsensordata))
        self._dt = self.mj_model.opt.timestep
        self._end_time = RC.N_SUBSTEPS * self._dt

    def outcomes(self, scenes: reacher.Scene, actions: jax.Array) -> jax.Array:
        """Outcomes [N, 24] (float32) of actions [N, 8] from rest in N scenes."""
        targets = np.clip(np.asarray(actions, np.float64), -1.0, 1.0)
        mocap = np.asarray(scenes.mocap_pos, np.float64).reshape(targets.shape[0], -1)
        out = np.empty((targets.shape[0], RC.OUTCOME_SIZE), np.float32)
        worlds = self._control.shape[0]
        for start in range(0, targets.shape[0], worlds):
            n = min(worlds, targets.shape[0] - start)
            self._control[:n, :, : RC.NUM_JOINTS] = targets[start : start + n, None]
            self._control[:n, :, RC.NUM_JOINTS :] = mocap[start : start + n, None]
            self._pool.rollout(
                self._models[:n],
                self._datas,
                self._state0[:n],
                self._control[:n],
                control_spec=_CONTROL_SPEC,
                skip_checks=True,
                nstep=RC.N_SUBSTEPS,
                state=self._state[:n],
                sensordata=self._sensordata[:n],
            )
            final = self._sensordata[:n, -1].astype(np.float32)
            # mj_resetData sets time to 0, so a reset world ends at least one step early.
            was_reset = np.abs(self._state[:n, -1, 0] - self._end_time) > 0.5 * self._dt
            final[was_reset] = np.nan
            out[start : start + n] = final
        return jnp.asarray(out)


def resolve_sim_backend(backend: str) -> SimBackend:
    """``"auto"`` is ``"mujoco"`` on a CPU (C MuJoCo is faster there), else ``"mjx"``."""
    if backend == "auto":
        return "mujoco" if jax.default_backend() == "cpu" else "mjx"
    if backend not in ("mjx", "mujoco"):
        raise ValueError(f"sim_backend must be one of auto, mjx, mujoco; got {backend!r}")
    return backend


def make_reacher_simulator(
    config_or_backend: configs.ReacherConfig | str,
    batch: int | None = None,
    mesh: jax.sharding.Mesh | None = None,
) -> ReacherSimulator:
    """The reacher simulator of a config's ``sim_backend`` (or of a backend name).

    Args:
      config_or_backend: a ReacherConfig, or one of "auto", "mjx", "mujoco".
      batch: worlds per compiled call; default the config's ``collect_batch``.
      mesh: devices to split the MJX programs' worlds over; default None (one device). The
        C MuJoCo backend's rollouts run on the host whatever the mesh.
    """
    if isinstance(config_or_backend, str):
        backend = config_or_backend
        if batch is None:
            raise ValueError("make_reacher_simulator needs a batch when given a backend name")
    else:
        backend = config_or_backend.sim_backend
        batch = config_or_backend.collect_batch if batch is None else batch
    cls = {"mjx": ReacherSimulator, "mujoco": MujocoReacherSimulator}[resolve_sim_backend(backend)]
    return cls(reacher.make_model(), batch, mesh=mesh)


def random_actions(key: jax.Array, n: int) -> jax.Array:
    """The original's random actions, U(-1, 1)^8. [n, 8]."""
    return jax.random.uniform(key, (n, RC.NUM_JOINTS), minval=-1.0, maxval=1.0)


def sample_scenes(key: jax.Array, n: int, min_obstacles: int = 0) -> reacher.Scene:
    """``n`` random scenes (leaves [n, ...])."""
    return jax.vmap(lambda k: reacher.sample_scene(k, min_obstacles=min_obstacles))(
        jax.random.split(key, n)
    )
