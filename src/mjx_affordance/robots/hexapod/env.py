"""The hexapod: an 18-joint walker whose servos follow clock-modulated targets (MJX).

Everything here is a pure function of an ``mjx.Model`` and arrays, written for ONE world; batch with
``jax.vmap`` over worlds and grid points. :class:`HexapodEnv` wraps the functions in brax's ``Env``
interface.

Shapes: action [36] (cos then sin coefficients of the 18 joint targets, one time point = 2 gait
cycles), actions [T, 36], sensors [24] (0.1 * body xyz, 10 * body quaternion xyz, 10 * joint
angles; with ``velocity``, [30]: then 0.2 * the body's linear and angular velocity), displacement
[2] (in-plane, physical units).
"""

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs import base as brax_base
from mujoco import mjx

from mjx_affordance import physics
from mjx_affordance.robots.hexapod import constants as C

# qpos layout of hexapod.xml: the free joint (body xyz, quaternion w x y z), then the 18 hinges.
_XYZ = slice(0, 3)
_QUAT_XYZ = slice(4, 7)
_JOINTS_START = 7
_SCALES = (C.POSITION_SCALE, C.QUATERNION_SCALE, C.ANGLE_SCALE, C.VELOCITY_SCALE)


def load_mj_model() -> mujoco.MjModel:
    """The hexapod as a C MuJoCo model (cached)."""
    return physics.load_mj_model(C.XML_NAME)


@functools.cache
def make_model() -> mjx.Model:
    """The hexapod as an MJX model (cached; forward simulation with the MJCF's solver settings)."""
    return mjx.put_model(load_mj_model())


def check_action(action: jax.Array, size: int = C.ACTION_SIZE, robot: str = "hexapod") -> None:
    """Raises ValueError unless ``action`` is ONE action, [size] (the robot's name in the
    message)."""
    if action.shape != (size,):
        raise ValueError(f"{robot} action must have shape ({size},), got {action.shape}")


def _check_timestep(model: mjx.Model, n_substeps: int) -> None:
    """Checks that n_substeps steps of the model's timestep span one action (when not traced)."""
    timestep = model.opt.timestep
    if isinstance(timestep, jax.core.Tracer):
        return
    if not np.isclose(float(timestep) * n_substeps, C.ACTION_DURATION, rtol=1e-5):
        raise ValueError(
            f"{n_substeps} steps of {float(timestep):.6g} s do not span one action "
            f"({C.ACTION_DURATION:.6g} s)"
        )


def settled_data(model: mjx.Model, n_steps: int = C.N_SETTLE_STEPS) -> mjx.Data:
    """The robot dropped from z = 2.5 and left to settle with zero targets (deterministic).

    As the original, which ran 400 pybullet steps (SETTLE_DURATION) after loading the robot.

    Args:
      n_steps: settling steps at the model's timestep.
    """
    data = mjx.make_data(model)  # qpos0: body at SPAWN_HEIGHT, upright, joints at 0
    zero_targets = jnp.zeros((n_steps, C.NUM_JOINTS), data.qpos.dtype)
    data, _ = physics.run_ctrl(model, data, zero_targets, step=physics.step_force_limited)
    return data


def clock_basis(n_substeps: int = C.N_SUBSTEPS, dt: float = C.SIM_DT) -> tuple:
    """(cos(phi), sin(phi)) at each substep of one action, numpy [n_substeps, 1] each (float64).

    ``phi = 2 pi t / CLOCK_PERIOD`` with ``t = j * dt`` the time since the start of the action at
    substep j (:func:`clock_targets`).
    """
    phase = 2.0 * np.pi * np.arange(n_substeps) * dt / C.CLOCK_PERIOD
    return np.cos(phase)[:, None], np.sin(phase)[:, None]


def clock_targets(
    action: jax.Array, n_substeps: int = C.N_SUBSTEPS, dt: float = C.SIM_DT
) -> jax.Array:
    """Servo targets of one action at each substep, [n_substeps, 18].

    ``target_k(t) = cos(phi) a[k] + sin(phi) a[k + 18]`` with ``phi = 2 pi t / CLOCK_PERIOD`` and
    ``t = j * dt`` the time since the start of the action at substep j. The original used
    3.1415 for pi (a phase drift of 3.7e-4 rad per action, a bug); this uses the exact value, so
    the clock runs on seamlessly across actions (each spans exactly 2 periods).

    Args:
      action: [36] cos coefficients of the 18 joints, then sin coefficients.
      n_substeps: steps per action (static).
      dt: the timestep (static), s.
    """
    check_action(action)
    cos, sin = (jnp.asarray(b, action.dtype) for b in clock_basis(n_substeps, dt))
    return cos * action[: C.NUM_JOINTS] + sin * action[C.NUM_JOINTS :]


def simulate_action(
    model: mjx.Model,
    data: mjx.Data,
    action: jax.Array,
    record: Callable[[mjx.Data], jax.Array] | None = None,
    n_substeps: int = C.N_SUBSTEPS,
) -> tuple[mjx.Data, jax.Array | None]:
    """Runs one time point (2 gait cycles, ACTION_DURATION) of the clock gait ``action`` [36].

    Args:
      record: optional function of the data after each substep (e.g. ``lambda d: d.qpos[:3]``
        for the body trajectory); its outputs are stacked.
      n_substeps: steps per action (static); must match the model's timestep, e.g.
        ``4 * N_SUBSTEPS`` for a model with timestep ``SIM_DT / 4``.

    Returns:
      The data after the action and the records ([n_substeps, ...]) or None.

    Raises:
      ValueError: the action is not [36], or n_substeps steps do not span one action.
    """
    check_action(action)
    _check_timestep(model, n_substeps)
    targets = clock_targets(action, n_substeps, C.ACTION_DURATION / n_substeps)
    return physics.run_ctrl(
        model, data, targets.astype(data.qpos.dtype), record, step=physics.step_force_limited
    )


def sensors(data: mjx.Data, velocity: bool = False) -> jax.Array:
    """The original's 24 sensors: [0.1 * body xyz, 10 * quaternion xyz, 10 * joint angles].

    MuJoCo quaternions are (w, x, y, z); pybullet's were (x, y, z, w): both drop w. With
    ``velocity``, 30: the body's velocity (``C.VELOCITY_SIZE``) follows.
    """
    return sensors_from_qpos(data.qpos, data.qvel if velocity else None)


def sensors_from_qpos(
    qpos: jax.Array,
    qvel: jax.Array | None = None,
    *,
    scales: tuple[float, float, float, float] = _SCALES,
    num_joints: int = C.NUM_JOINTS,
) -> jax.Array:
    """:func:`sensors` of one world's qpos [nq] and, for the velocity sensors, qvel [nv] (any
    backend's).

    Args:
      scales: the (position, quaternion, joint angle, velocity) scales; default the hexapod's (a
        free-joint robot of another body, the Ant, passes its own).
      num_joints: the hinges after the free joint.
    """
    position, quaternion, angle, velocity = scales
    parts = [
        position * qpos[_XYZ],
        quaternion * qpos[_QUAT_XYZ],
        angle * qpos[_JOINTS_START : _JOINTS_START + num_joints],
    ]
    if qvel is not None:
        parts.append(velocity * qvel[: C.VELOCITY_SIZE])
    return jnp.concatenate(parts)


def relative_sensors(state: jax.Array, origin: jax.Array) -> jax.Array:
    """Sensor vectors [..., S] with the body's xy taken relative to ``origin``'s [..., S]
    (S = 24, or 30 with the velocities: only the first two numbers change).

    The networks see states in this form (translation invariant in the plane): a playout's states
    relative to its start, a plan's relative to the state it starts from.
    """
    return jnp.concatenate([state[..., :2] - origin[..., :2], state[..., 2:]], axis=-1)


def body_xy(data: mjx.Data) -> jax.Array:
    """The body's in-plane position, [2]."""
    return data.qpos[:2]


def displacement(data: mjx.Data, start_data: mjx.Data) -> jax.Array:
    """The target space: in-plane displacement of the body since ``start_data``, [2]."""
    return body_xy(data) - body_xy(start_data)


def rollout(
    model: mjx.Model,
    data: mjx.Data,
    actions: jax.Array,
    n_substeps: int = C.N_SUBSTEPS,
) -> tuple[mjx.Data, jax.Array]:
    """Runs the time points ``actions`` [T, 36] open loop, one after another.

    Returns:
      The final data and the sensors after each time point, [T, 24] (the start is not included,
      as the original's ``simulateActions``).

    Raises:
      ValueError: actions is not [T, 36].
    """
    if actions.ndim != 2 or actions.shape[1] != C.ACTION_SIZE:
        raise ValueError(
            f"hexapod actions must have shape (T, {C.ACTION_SIZE}), got {actions.shape}"
        )

    def body(d, action):
        d, _ = simulate_action(model, d, action, n_substeps=n_substeps)
        return d, sensors(d)

    return jax.lax.scan(body, data, actions)


class HexapodEnv(brax_base.Env):
    """brax ``Env`` over the pure functions above: one step is one time point (one action).

    ``reset`` returns the settled robot (deterministic, as the original; ``rng`` is unused) with
    its sensors ([24]) as observation; ``step`` runs one action ([36]) and reports the body's
    displacement since the reset ([2]) in ``info``. Reward is 0: tasks define their own.
    """

    # The body: the pure functions above and its sizes (a robot on the same machinery, the Ant,
    # subclasses with its own).
    make_model = staticmethod(make_model)
    settled_data = staticmethod(settled_data)
    simulate_action = staticmethod(simulate_action)
    sensors = staticmethod(sensors)
    sizes = (C.SENSOR_SIZE, C.ACTION_SIZE)  # observation_size, action_size

    def __init__(self, model: mjx.Model | None = None, start_data: mjx.Data | None = None):
        """
        Args:
          model: the MJX model (default: :func:`make_model`).
          start_data: the state ``reset`` returns, e.g. ``jax.jit(settled_data)(model)`` computed
            once; None settles the robot inside every ``reset`` (400 extra steps).
        """
        self.model = self.make_model() if model is None else model
        self.start_data = start_data

    def reset(self, rng: jax.Array) -> brax_base.State:
        data = self.settled_data(self.model) if self.start_data is None else self.start_data
        zero = jnp.zeros(())
        info = {"start_xy": body_xy(data), "displacement": jnp.zeros_like(body_xy(data))}
        return brax_base.State(data, self.sensors(data), zero, zero, {}, info)

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        data, _ = self.simulate_action(self.model, state.pipeline_state, action)
        info = {**state.info, "displacement": body_xy(data) - state.info["start_xy"]}
        return state.replace(pipeline_state=data, obs=self.sensors(data), info=info)

    @property
    def observation_size(self) -> int:
        return self.sizes[0]

    @property
    def action_size(self) -> int:
        return self.sizes[1]

    @property
    def backend(self) -> str:
        return "mjx"
