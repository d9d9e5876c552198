"""The Ant's body: its MJCF comes from the installed brax package, the clock's torques, the
sensors, and C MuJoCo's worlds against MJX."""

import pathlib

import brax
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_affordance import physics
from mjx_affordance.robots.ant import constants as AC
from mjx_affordance.robots.ant import env as ant
from mjx_affordance.robots.ant import worlds

ROOT = pathlib.Path(__file__).resolve().parents[3]


def test_the_model_loads_from_brax_and_is_not_copied():
    path = pathlib.Path(str(ant.xml_path()))
    assert path.is_relative_to(pathlib.Path(brax.__file__).parent) and path.name == "ant.xml"
    model = ant.load_mj_model()
    assert (model.nq, model.nv, model.nu) == (15, 14, 8)
    assert model.opt.timestep == pytest.approx(AC.SIM_DT)
    assert np.all(model.actuator_gear[:, 0] == 150) and np.all(model.actuator_ctrlrange == [-1, 1])
    assert not list((ROOT / "assets").glob("ant*.xml"))  # never copied into our assets
    with pytest.raises(FileNotFoundError):
        physics.asset_path("ant.xml")
    np.testing.assert_allclose(ant.init_qpos()[:3], [0, 0, 0.55])


def test_clock_torques_by_hand():
    # offsets 0.1, cos coefficients 0.2, sin coefficients 0.3 (every motor): at substep 0,
    # phi = 0: 0.1 + 0.2 = 0.3; at a quarter period (0.125 s = 12.5 substeps: take dt so that
    # substep 1 is a quarter period), phi = pi / 2: 0.1 + 0.3 = 0.4; clipped at 1.
    action = jnp.concatenate([jnp.full(8, 0.1), jnp.full(8, 0.2), jnp.full(8, 0.3)])
    torques = ant.clock_torques(action, n_substeps=2, dt=AC.CLOCK_PERIOD / 4)
    np.testing.assert_allclose(torques, [[0.3] * 8, [0.4] * 8], atol=1e-6)
    assert float(ant.clock_torques(3 * action)[0, 0]) == pytest.approx(0.9)
    assert float(ant.clock_torques(5 * action)[0, 0]) == 1.0  # ctrlrange
    with pytest.raises(ValueError, match="shape"):
        ant.clock_torques(jnp.zeros(36))


def test_the_settled_ant_rests_and_c_mujoco_agrees_with_mjx():
    """The rest state, and the first 20 substeps of a torque pattern in C MuJoCo against MJX
    (over a whole time point contacts part float32 MJX from float64 C MuJoCo by a few cm: the
    gait is chaotic, as the hexapod's; design.md)."""
    host = worlds.Worlds("mujoco", velocity=True)
    start = np.asarray(host.start_data)
    assert abs(start[1 + 2] - 0.55) < 0.05  # the torso rests near brax's start height
    assert np.max(np.abs(start[1 + 15 :])) < 0.1  # at rest
    model = ant.make_model()
    action = jax.random.uniform(jax.random.key(0), (AC.ACTION_SIZE,), minval=-0.3, maxval=0.3)
    ctrl = ant.clock_torques(action)[:20]

    @jax.jit
    def run(ctrl):
        settled = ant.settled_data(model)
        data, _ = physics.run_ctrl(model, settled, ctrl)
        return settled.qpos, data.qpos, ant.sensors(data, velocity=True)

    settled, qpos, sensors = run(ctrl)
    assert sensors.shape == (AC.SENSOR_SIZE + AC.VELOCITY_SIZE,)
    mj_model = ant.load_mj_model()
    data = mujoco.MjData(mj_model)
    mujoco.mj_setState(mj_model, data, start, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    for row in np.asarray(ctrl, np.float64):
        data.ctrl[:] = row
        mujoco.mj_step(mj_model, data)
    np.testing.assert_allclose(data.qpos, qpos, atol=2e-3)
    np.testing.assert_allclose(start[1:16], settled, atol=2e-3)
    end, host_sensors, trajectory = host.time_point(host.start_batch(2), jnp.stack([action] * 2))
    assert np.all(np.isfinite(host_sensors)) and trajectory.shape == (2, AC.N_SUBSTEPS, 15)
    np.testing.assert_array_equal(end[0], end[1])  # C MuJoCo is deterministic


def test_the_brax_env_steps_a_time_point():
    env = ant.AntEnv(start_data=jax.jit(ant.settled_data)(ant.make_model()))
    state = jax.jit(env.reset)(jax.random.key(0))
    assert state.obs.shape == (env.observation_size,) == (AC.SENSOR_SIZE,)
    state = jax.jit(env.step)(state, jnp.full((env.action_size,), 0.2))
    assert np.all(np.isfinite(state.obs)) and state.info["displacement"].shape == (2,)
    assert isinstance(state.pipeline_state, mjx.Data)


def test_the_demo_draws_random_torque_patterns(tmp_path):
    from mjx_affordance import registry

    values = registry.get("ant").demo(jax.random.key(0), tmp_path, samples=4)
    assert (tmp_path / "ant_trajectories.png").is_file()
    assert 0 < values["ant_displacement_median"] <= values["ant_displacement_max"] < 10
