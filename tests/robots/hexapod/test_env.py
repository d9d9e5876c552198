"""Hexapod: C MuJoCo parity, settling, random gaits, timestep, vmap, sensors, clock, shapes."""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_affordance import physics
from mjx_affordance.robots.hexapod import config as hexapod_config
from mjx_affordance.robots.hexapod import constants as C
from mjx_affordance.robots.hexapod import env as hexapod

BATCH = 16  # worlds per batched call; every batched test uses this size (one compile each)
N_ACTIONS = 5  # 10 gait cycles
FINE = 4  # the timestep test runs at SIM_DT / FINE


def _record(d: mjx.Data) -> jax.Array:
    return jnp.concatenate([d.qpos, d.qvel])  # [25 + 24] per substep


def _random_actions(seed: int, shape) -> jax.Array:
    rng = np.random.default_rng(seed)
    return jnp.asarray(
        rng.uniform(-C.RANDOM_ACTION_SCALE, C.RANDOM_ACTION_SCALE, shape), jnp.float32
    )


@pytest.fixture(scope="module")
def model():
    return hexapod.make_model()


@pytest.fixture(scope="module")
def settled(model):
    return jax.jit(hexapod.settled_data)(model)


@pytest.fixture(scope="module")
def act_batch(model):
    """One action for BATCH worlds, recording qpos and qvel at every substep."""
    act = functools.partial(hexapod.simulate_action, model, record=_record)
    return jax.jit(jax.vmap(act))


@pytest.fixture(scope="module")
def walks(settled, act_batch):
    """BATCH random gaits of N_ACTIONS actions from the settled state: actions, records, data."""
    actions = _random_actions(0, (BATCH, N_ACTIONS, C.ACTION_SIZE))
    data = jax.tree.map(lambda x: jnp.broadcast_to(x, (BATCH, *x.shape)), settled)
    records = []
    for t in range(N_ACTIONS):
        data, record = act_batch(data, actions[:, t])
        records.append(np.asarray(record))
    return actions, np.concatenate(records, axis=1), data  # records [BATCH, 5 * 200, 49]


@pytest.fixture(scope="module")
def env_step(model, settled):
    env = hexapod.HexapodEnv(model, start_data=settled)
    return env, jax.jit(env.step)


def test_mjcf_matches_constants():
    mj = hexapod.load_mj_model()
    names = [mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(1, mj.njnt)]
    assert names == [f"{j}{k}" for k in range(1, 7) for j in ("yaw", "pitch", "knee")]
    assert mj.nu == C.NUM_JOINTS and mj.nq == 7 + C.NUM_JOINTS
    np.testing.assert_allclose(mj.opt.timestep, C.SIM_DT)
    np.testing.assert_allclose(mj.opt.gravity, [0.0, 0.0, -10.0])
    np.testing.assert_allclose(mj.jnt_range[1:], C.JOINT_LIMIT * np.array([[-1.0, 1.0]] * 18))
    np.testing.assert_allclose(mj.actuator_forcerange, C.FORCE_LIMIT * np.array([[-1.0, 1.0]] * 18))
    np.testing.assert_allclose(mj.actuator_gainprm[:, 0], C.SERVO_KP)
    np.testing.assert_allclose(-mj.actuator_biasprm[:, 2], np.tile(C.SERVO_KV, 6))
    np.testing.assert_allclose(mj.dof_armature[6:], C.ARMATURE)
    np.testing.assert_allclose(mj.body_mass.sum(), 250.0 + 18 * 10.0)
    assert mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_BODY, C.BASE_BODY) == "base"
    # URDF inertias, not pybullet's recomputed ones (6.7e-6 for the pitch links).
    np.testing.assert_allclose(mj.body_inertia[C.BASE_BODY], [63.33, 63.33, 125.0])
    np.testing.assert_allclose(mj.body_inertia[C.BASE_BODY + 1 :], 1.0)
    # Only the disc and the feet touch anything, and only the floor (no self-collision).
    colliding = [mj.geom(i).name for i in range(mj.ngeom) if mj.geom_contype[i] == 2]
    assert colliding == ["base"] + [f"foot{k}" for k in range(1, 7)]
    assert np.all(mj.geom_conaffinity[mj.geom_contype == 2] == 1)
    np.testing.assert_allclose(mj.geom_friction[mj.geom_contype > 0, 0], 1.5)
    # Feet (the fixed URDF): six at radius 2.5 and 1.0 below the body, radius 0.2.
    data = mujoco.MjData(mj)
    mujoco.mj_forward(mj, data)
    feet = np.array([data.geom(f"foot{k}").xpos for k in range(1, 7)])
    np.testing.assert_allclose(np.linalg.norm(feet[:, :2], axis=-1), 2.5, atol=1e-5)
    np.testing.assert_allclose(feet[:, 2], C.SPAWN_HEIGHT - 1.0, atol=1e-6)
    assert mj.nmat >= 1  # mjx.ray needs a material


def test_step_force_limited_matches_c_on_a_saturated_servo():
    # 1 hinge, inertia 1, a stiff servo clamped at +-1: C MuJoCo gives qvel = dt * 1 / 1 = 0.01
    # after one step; plain mjx.step keeps the clamped kv implicit: 0.01 / (1 + dt kv) ~ 1e-4.
    xml = """<mujoco><option timestep="0.01" integrator="implicitfast" gravity="0 0 0"/>
      <worldbody><body><joint name="j" type="hinge"/>
      <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody>
      <actuator><position joint="j" kp="1e5" kv="1e4" forcerange="-1 1"/></actuator></mujoco>"""
    mj = mujoco.MjModel.from_xml_string(xml)
    mj_data = mujoco.MjData(mj)
    mj_data.ctrl[0] = 1.0
    mujoco.mj_step(mj, mj_data)
    np.testing.assert_allclose(mj_data.qvel, [0.01], rtol=1e-6)
    m = mjx.put_model(mj)
    d = mjx.make_data(m).replace(ctrl=jnp.ones(1))
    np.testing.assert_allclose(jax.jit(physics.step_force_limited)(m, d).qvel, [0.01], rtol=1e-4)
    assert jax.jit(mjx.step)(m, d).qvel[0] < 1e-3  # the discrepancy this works around


def test_mjx_agrees_with_c_mujoco(settled, walks):
    # From the settled state, the first substeps of a random action (a target jump that saturates
    # servos: the force limit and the clamp rule are exercised), C MuJoCo (float64) against MJX.
    actions, records, _ = walks
    mj = hexapod.load_mj_model()
    mj_data = mujoco.MjData(mj)
    mj_data.qpos[:] = settled.qpos
    mj_data.qvel[:] = settled.qvel
    mj_data.qacc_warmstart[:] = settled.qacc_warmstart
    targets = np.asarray(hexapod.clock_targets(actions[0, 0]))
    n_steps = 10
    saturated = 0
    for j in range(n_steps):
        mj_data.ctrl[:] = targets[j]
        mujoco.mj_step(mj, mj_data)
        saturated += np.sum(np.abs(mj_data.actuator_force) >= C.FORCE_LIMIT)
    assert saturated > 0
    np.testing.assert_allclose(records[0, n_steps - 1, : mj.nq], mj_data.qpos, atol=2e-4)
    np.testing.assert_allclose(records[0, n_steps - 1, mj.nq :], mj_data.qvel, rtol=1e-2, atol=2e-2)


def test_robot_stands_after_settling(settled):
    qpos, qvel = np.asarray(settled.qpos), np.asarray(settled.qvel)
    # Rest height 1.2 on straight legs, less the servos' sag under the weight (~0.02).
    assert 1.12 < qpos[2] < 1.21
    assert qpos[3] > 0.9999  # upright: quaternion w ~ 1
    np.testing.assert_array_less(np.abs(qpos[7:]), 0.05)
    np.testing.assert_array_less(np.abs(qvel), 0.05)  # at rest
    np.testing.assert_allclose(settled.time, C.SETTLE_DURATION, rtol=1e-5)


def test_random_gaits_stay_physical_and_move(settled, walks):
    actions, records, data = walks
    assert np.all(np.isfinite(records))
    height = records[:, :, 2]
    assert height.min() > 0.3 and height.max() < C.SPAWN_HEIGHT  # no collapse, no launch
    assert np.all(np.abs(records[:, :, 7 : 7 + C.NUM_JOINTS]) < C.JOINT_LIMIT + 0.05)
    travelled = np.linalg.norm(records[:, -1, :2] - np.asarray(settled.qpos[:2]), axis=-1)
    assert np.sum(travelled > 1.0) >= BATCH // 4  # some gaits walk (median measured ~2.3)
    assert np.all(travelled < 15.0)
    disp = jax.vmap(hexapod.displacement, in_axes=(0, None))(data, settled)
    np.testing.assert_allclose(np.linalg.norm(disp, axis=-1), travelled, atol=1e-5)


def test_timestep_refinement_changes_one_action_little(model, settled, walks):
    # One action from the settled state at SIM_DT and at SIM_DT / 4 (same servo gains: kv is a
    # fixed physical parameter). Walking is contact-rich and sensitive (perturbing the actions by
    # 1e-4 moves the outcome by a median 0.007, p90 0.03), so compare the displacement after ONE
    # action, as a median over the batch. Measured: median |d(dt) - d(dt/4)| = 0.030 for a median
    # |d| of 0.48 (6 %; C MuJoCo in float64 on 48 other actions: 9 % against dt / 16, and 19 % at
    # dt = 1/120).
    actions = walks[0][:, 0]
    data = jax.tree.map(lambda x: jnp.broadcast_to(x, (BATCH, *x.shape)), settled)
    fine_model = model.tree_replace({"opt.timestep": model.opt.timestep / FINE})
    fine = functools.partial(hexapod.simulate_action, fine_model, n_substeps=FINE * C.N_SUBSTEPS)
    fine_data, _ = jax.jit(jax.vmap(fine))(data, actions)
    coarse_xy = walks[1][:, C.N_SUBSTEPS - 1, :2]
    start = np.asarray(settled.qpos[:2])
    d_coarse = coarse_xy - start
    d_fine = np.asarray(fine_data.qpos[:, :2]) - start
    error = np.median(np.linalg.norm(d_coarse - d_fine, axis=-1))
    size = np.median(np.linalg.norm(d_fine, axis=-1))
    assert size > 0.2
    assert error < 0.15 * size, (error, size)
    assert np.all(np.isfinite(fine_data.qpos))


def _assert_worlds_agree(a, b, tight: float, loose: float):
    """Most worlds agree to ``tight``, all to ``loose`` (max abs difference per world).

    Differently compiled programs (vmapped or not, scan of scans or a Python loop) round
    differently in float32. Trajectories then agree to ~1e-5 until a discrete event (a foot's
    contact starting one step earlier, a servo crossing its force limit) flips in one of them and
    they part by up to ~0.03 within one action: measured for 1 of 3 worlds here.
    """
    per_world = np.abs(np.asarray(a) - np.asarray(b)).reshape(len(a), -1).max(axis=1)
    assert np.median(per_world) < tight, per_world
    assert np.all(per_world < loose), per_world


def test_vmap_equals_loop_and_env_step(settled, walks, env_step):
    env, step = env_step
    actions, records, _ = walks
    state = env.reset(jax.random.key(0))
    np.testing.assert_allclose(state.obs, hexapod.sensors(settled))
    np.testing.assert_allclose(state.info["displacement"], 0.0)
    outs = [step(state, actions[i, 0]) for i in range(3)]
    looped = np.stack([out.pipeline_state.qpos for out in outs])
    _assert_worlds_agree(looped, records[:3, C.N_SUBSTEPS - 1, :25], tight=1e-4, loose=0.1)
    for out in outs:
        np.testing.assert_allclose(out.obs, hexapod.sensors(out.pipeline_state))
        np.testing.assert_allclose(
            out.info["displacement"], out.pipeline_state.qpos[:2] - settled.qpos[:2], atol=1e-6
        )
    assert env.observation_size == C.SENSOR_SIZE and env.action_size == C.ACTION_SIZE
    assert env.backend == "mjx"


def test_rollout_chains_actions(model, settled, walks, env_step):
    env, step = env_step
    actions = walks[0][:3, :2]
    run = jax.jit(hexapod.rollout)
    rolled, stepped = [], []
    for i in range(3):
        final, sensors = run(model, settled, actions[i])
        assert sensors.shape == (2, C.SENSOR_SIZE)
        np.testing.assert_allclose(sensors[-1], hexapod.sensors(final))
        state = env.reset(jax.random.key(0))
        obs = []
        for t in range(2):
            state = step(state, actions[i, t])
            obs.append(state.obs)
        rolled.append(sensors)
        stepped.append(np.stack(obs))
    _assert_worlds_agree(np.stack(rolled), np.stack(stepped), tight=1e-4, loose=0.5)


def test_clock_targets_hand_computed():
    action = jnp.arange(C.ACTION_SIZE, dtype=jnp.float32) / 100.0
    targets = hexapod.clock_targets(action)
    assert targets.shape == (C.N_SUBSTEPS, C.NUM_JOINTS)
    cos, sin = action[:18], action[18:]
    # t = 0: phi = 0 -> cos part; 25 steps = P / 4: phi = pi / 2 -> sin part; 50: phi = pi.
    np.testing.assert_allclose(targets[0], cos, atol=1e-6)
    np.testing.assert_allclose(targets[25], sin, atol=1e-6)
    np.testing.assert_allclose(targets[50], -cos, atol=1e-6)
    np.testing.assert_allclose(targets[100], targets[0], atol=1e-6)  # period 100 steps
    # 12 steps: phi = 2 pi * 12 / 100.
    phi = 2 * np.pi * 0.12
    np.testing.assert_allclose(targets[12], np.cos(phi) * cos + np.sin(phi) * sin, atol=1e-6)


def test_sensors_hand_computed(model):
    qpos = jnp.concatenate(
        [jnp.array([1.0, 2.0, 1.2, 0.6, 0.0, 0.0, 0.8]), jnp.linspace(-0.5, 0.5, 18)]
    )
    data = mjx.make_data(model).replace(qpos=qpos)
    s = hexapod.sensors(data)
    assert s.shape == (C.SENSOR_SIZE,)
    np.testing.assert_allclose(s[:3], [0.1, 0.2, 0.12], rtol=1e-6)
    np.testing.assert_allclose(s[3:6], [0.0, 0.0, 8.0], rtol=1e-6)  # 10 * (x, y, z), w dropped
    np.testing.assert_allclose(s[6:], 10.0 * np.linspace(-0.5, 0.5, 18), rtol=1e-6)
    start = mjx.make_data(model)
    np.testing.assert_allclose(hexapod.displacement(data, start), [1.0, 2.0], atol=1e-6)
    # With the body's velocities: the 24, then 0.2 * (linear xyz, angular xyz) of the free joint.
    data = data.replace(qvel=jnp.arange(model.nv, dtype=jnp.float32))
    v = hexapod.sensors(data, velocity=True)
    assert v.shape == (hexapod_config.HexapodConfig(sensor_velocity=True).state_size,) == (30,)
    np.testing.assert_allclose(v[:24], s, rtol=1e-6)
    np.testing.assert_allclose(v[24:], 0.2 * np.arange(6), rtol=1e-6)
    np.testing.assert_allclose(hexapod.sensors_from_qpos(data.qpos, data.qvel), v, rtol=1e-6)


def test_bad_shapes_raise(model, settled):
    with pytest.raises(ValueError, match="shape"):
        hexapod.simulate_action(model, settled, jnp.zeros(35))
    with pytest.raises(ValueError, match="shape"):
        hexapod.clock_targets(jnp.zeros(18))
    with pytest.raises(ValueError, match="shape"):
        hexapod.rollout(model, settled, jnp.zeros(C.ACTION_SIZE))
    with pytest.raises(ValueError, match="shape"):
        hexapod.HexapodEnv(model, start_data=settled).step(
            hexapod.HexapodEnv(model, start_data=settled).reset(jax.random.key(0)), jnp.zeros(3)
        )
    fine_model = model.tree_replace({"opt.timestep": model.opt.timestep / FINE})
    with pytest.raises(ValueError, match="span one action"):
        hexapod.simulate_action(fine_model, settled, jnp.zeros(C.ACTION_SIZE))
