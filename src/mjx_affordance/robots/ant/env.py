"""The Ant: brax's four-legged MuJoCo Ant with 8 torque motors driven by a clock (MJX).

The MJCF is loaded at run time from the installed brax package (``brax/envs/assets/ant.xml``,
through ``importlib.resources``), never copied. Everything here is a pure function of an
``mjx.Model`` and arrays, written for ONE world; batch with ``jax.vmap``. :class:`AntEnv` wraps
them in brax's ``Env`` interface.

Shapes: action [24] (offsets, cos and sin coefficients of the 8 motors' torques; one time point
= 2 clock periods, constants.py), actions [T, 24], sensors [14] (0.1 * torso xyz, 2 * torso
quaternion xyz, 2 * joint angles; with ``velocity``, [20]: then 0.2 * the torso's linear and
angular velocity), displacement [2] (in-plane, physical units).
"""

import functools
import importlib.resources

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mjx_affordance import physics
from mjx_affordance.robots.ant import constants as C
from mjx_affordance.robots.hexapod import env as hexapod_env

# qpos layout of ant.xml: the free joint (torso xyz, quaternion w x y z), then the 8 hinges (the
# hexapod's layout: its sensors_from_qpos reads them, at these scales).
_SCALES = (C.POSITION_SCALE, C.QUATERNION_SCALE, C.ANGLE_SCALE, C.VELOCITY_SCALE)

# The networks' frame (xy relative to a start) is the hexapod's: the first two sensors are
# POSITION_SCALE * xy in both robots.
relative_sensors = hexapod_env.relative_sensors


def xml_path():
    """The installed brax package's ant.xml (a ``Traversable``)."""
    return importlib.resources.files(C.XML_PACKAGE).joinpath("envs", "assets", C.XML_NAME)


@functools.cache
def load_mj_model() -> mujoco.MjModel:
    """The Ant as a C MuJoCo model (cached), compiled from brax's ant.xml."""
    with importlib.resources.as_file(xml_path()) as path:
        return physics.load_mj_model_from_path(str(path))


def init_qpos(mj_model: mujoco.MjModel | None = None) -> np.ndarray:
    """brax's start pose [15] (the MJCF's ``init_qpos`` numeric): torso at z = 0.55, ankles at
    +-1 rad (the MJCF's qpos0 puts the ankles at 0, outside their limits)."""
    mj_model = load_mj_model() if mj_model is None else mj_model
    return np.asarray(mj_model.numeric("init_qpos").data, np.float64)


@functools.cache
def make_model() -> mjx.Model:
    """The Ant as an MJX model (cached; the MJCF's solver settings)."""
    return mjx.put_model(load_mj_model())


def settled_data(model: mjx.Model, n_steps: int = C.N_SETTLE_STEPS) -> mjx.Data:
    """The Ant at brax's start pose left to settle with zero torque for ``n_steps`` steps."""
    data = mjx.make_data(model)
    data = data.replace(qpos=jnp.asarray(init_qpos(), data.qpos.dtype))
    zero = jnp.zeros((n_steps, C.NUM_ACTUATORS), data.qpos.dtype)
    data, _ = physics.run_ctrl(model, data, zero)
    return data


def clock_basis(n_substeps: int = C.N_SUBSTEPS, dt: float = C.SIM_DT) -> tuple:
    """(cos(phi), sin(phi)) at each substep of one action, numpy [n_substeps, 1] each (float64);
    ``phi = 2 pi j dt / CLOCK_PERIOD`` at substep j."""
    phase = 2.0 * np.pi * np.arange(n_substeps) * dt / C.CLOCK_PERIOD
    return np.cos(phase)[:, None], np.sin(phase)[:, None]


def torques_from_basis(action, cos, sin, xp=jnp):
    """Motor controls [..., n, 8] of actions [..., 24] on a clock basis [n, 1] (constants.py),
    clipped to the ctrlrange [-1, 1]. ``xp``: jax.numpy or numpy (the C MuJoCo backend)."""
    a = action[..., None, :]
    n = C.NUM_ACTUATORS
    ctrl = a[..., :n] + cos * a[..., n : 2 * n] + sin * a[..., 2 * n :]
    return xp.clip(ctrl, -1.0, 1.0)


def clock_torques(
    action: jax.Array, n_substeps: int = C.N_SUBSTEPS, dt: float = C.SIM_DT
) -> jax.Array:
    """Motor controls of one action [24] at each substep, [n_substeps, 8] (constants.py)."""
    hexapod_env.check_action(action, C.ACTION_SIZE, "ant")
    cos, sin = (jnp.asarray(b, action.dtype) for b in clock_basis(n_substeps, dt))
    return torques_from_basis(action, cos, sin)


def simulate_action(model: mjx.Model, data: mjx.Data, action: jax.Array, record=None):
    """Runs one time point (2 clock periods) of ``action`` [24]; returns the data and the
    records of ``record(data)`` after each substep ([N_SUBSTEPS, ...]) or None."""
    ctrl = clock_torques(action).astype(data.qpos.dtype)
    return physics.run_ctrl(model, data, ctrl, record)


def sensors(data: mjx.Data, velocity: bool = False) -> jax.Array:
    """The Ant's sensors [14] (module docstring); [20] with ``velocity``."""
    return sensors_from_qpos(data.qpos, data.qvel if velocity else None)


def sensors_from_qpos(qpos: jax.Array, qvel: jax.Array | None = None) -> jax.Array:
    """:func:`sensors` of one world's qpos [15] and, for the velocity sensors, qvel [14]: the
    hexapod's layout (a free joint, then the hinges) at the Ant's scales."""
    return hexapod_env.sensors_from_qpos(qpos, qvel, scales=_SCALES, num_joints=C.NUM_JOINTS)


def torso_xy(data: mjx.Data) -> jax.Array:
    """The torso's (the centre of mass's stand-in) in-plane position, [2]."""
    return data.qpos[:2]


def displacement(data: mjx.Data, start_data: mjx.Data) -> jax.Array:
    """The target space: in-plane displacement of the torso since ``start_data``, [2]."""
    return torso_xy(data) - torso_xy(start_data)


class AntEnv(hexapod_env.HexapodEnv):
    """brax ``Env`` over the functions above: the hexapod's (one step is one time point, one
    action [24]; ``reset`` returns the settled Ant, ``step`` reports the torso's displacement
    since the reset in ``info``, its free joint's xy as the hexapod's body's; reward 0)."""

    make_model = staticmethod(make_model)
    settled_data = staticmethod(settled_data)
    simulate_action = staticmethod(simulate_action)
    sensors = staticmethod(sensors)
    sizes = (C.SENSOR_SIZE, C.ACTION_SIZE)  # observation_size, action_size
