"""Reacher: C MuJoCo parity, servos, obstacles, depth image, timestep, vmap, shapes."""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_affordance import physics
from mjx_affordance.robots.reacher import constants as C
from mjx_affordance.robots.reacher import env as reacher

BATCH = 4  # worlds per compiled call; every batched test uses this size (one compile each)


def _scene_with_sphere(centre) -> reacher.Scene:
    positions = jnp.zeros((5, 3)).at[0].set(jnp.asarray(centre, jnp.float32))
    present = jnp.arange(5) == 0
    return reacher.scene_from_objects(positions, jnp.ones(5, bool), present)


def _stack(items):
    return jax.tree.map(lambda *x: jnp.stack(x), *items)


@pytest.fixture(scope="module")
def batched(reacher_model):
    """Compiled batched functions shared by the tests below."""
    model = reacher_model
    rest = jax.jit(jax.vmap(functools.partial(reacher.rest_data, model)))
    act = jax.jit(jax.vmap(lambda d, a: reacher.simulate_action(model, d, a)))
    image = jax.jit(jax.vmap(functools.partial(reacher.depth_image, model)))
    return rest, act, image


def test_body_ids_match_the_mjcf():
    mj = reacher.load_mj_model()
    names = [mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(mj.nbody)]
    assert names[3:10] == [f"segment{k}" for k in range(2, 9)]
    assert mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_SITE, 0) == "tip"
    assert mj.nu == C.NUM_JOINTS and mj.nmocap == C.NUM_MOCAP
    np.testing.assert_allclose(mj.opt.timestep, C.SIM_DT)
    np.testing.assert_allclose(mj.opt.gravity, 0.0)


def test_mjx_agrees_with_c_mujoco(reacher_model):
    mj = reacher.load_mj_model()
    action = np.array([0.5, -0.7, 0.3, 1.0, -1.0, 0.2, 0.9, -0.4])
    n_steps = 10
    mj_data = mujoco.MjData(mj)
    mj_data.ctrl[:] = action
    for _ in range(n_steps):
        mujoco.mj_step(mj, mj_data)
    data = mjx.make_data(reacher_model)
    data, _ = jax.jit(lambda d: reacher.physics.hold_ctrl(reacher_model, d, action, n_steps))(data)
    np.testing.assert_allclose(data.qpos, mj_data.qpos, atol=2e-4)
    np.testing.assert_allclose(data.qvel, mj_data.qvel, rtol=2e-3, atol=2e-3)


def test_free_space_reaches_targets_and_obstacles_block(batched):
    rest, act, _ = batched
    rng = np.random.default_rng(0)
    actions = jnp.asarray(rng.uniform(-1, 1, (BATCH, 8)), jnp.float32)
    # World 3: the same action as world 2, but a sphere sits where the straight arm's top half is.
    actions = actions.at[3].set(jnp.zeros(8).at[1].set(0.6))
    actions = actions.at[2].set(actions[3])
    scenes = [reacher.empty_scene()] * 3 + [_scene_with_sphere([5.0, 0.0, 6.0])]
    data = act(rest(_stack(scenes)), actions)
    # Free space: joints within 0.01 rad of the targets inside one action (0.8333 s).
    np.testing.assert_array_less(np.abs(data.qpos[:3] - actions[:3]), 0.01)
    # The obstacle stops the tip short of where free space puts it.
    tips = np.asarray(jax.vmap(reacher.tip)(data))
    assert np.linalg.norm(tips[3] - tips[2]) > 1.0
    assert np.abs(data.qpos[3, 1] - 0.6) > 0.1
    # The arm rests against the sphere (radius 4) instead of passing through it.
    ends = np.asarray(jax.vmap(reacher.segment_ends)(data))[3]
    assert np.min(np.linalg.norm(ends - np.array([5.0, 0.0, 6.0]), axis=-1)) > 4.0 + 0.5 - 0.2


def _expected_sphere_image(centre, radius):
    """Numpy ray caster: floor plus one sphere, same pixel rays and depth mapping."""
    dirs, cosine = reacher._camera_rays()
    origin = np.array([0.0, 0.0, C.CAMERA_HEIGHT])
    oc = origin - np.asarray(centre)
    b = dirs @ oc
    disc = b**2 - (oc @ oc - radius**2)
    t_sphere = np.where(disc > 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    t_floor = C.CAMERA_HEIGHT / -dirs[:, 2]
    z_eye = np.minimum(t_sphere, t_floor) * cosine
    depth = (C.DEPTH_FAR - z_eye) / (C.DEPTH_FAR - C.DEPTH_NEAR)
    return np.clip(depth, 0, 1).reshape(C.IMAGE_SIZE, C.IMAGE_SIZE)


def test_depth_image_shows_obstacle_and_floor(batched, reacher_model):
    rest, _, image = batched
    centre = (6.0, -3.0, 3.0)  # right of the arm (+x) and towards the bottom rows (-y)
    scenes = [_scene_with_sphere(centre), reacher.empty_scene()] * 2
    data = rest(_stack(scenes))
    images = np.asarray(image(data))
    assert images.shape == (BATCH, C.IMAGE_SIZE, C.IMAGE_SIZE)
    expected = _expected_sphere_image(centre, C.SPHERE_RADIUS)
    np.testing.assert_allclose(images[0], expected, atol=1e-4)
    top_row, top_col = np.unravel_index(np.argmax(images[0]), images[0].shape)
    assert top_col > 12 and top_row > 12  # +x to the right, -y downwards
    assert images[0].max() == pytest.approx(7.0 / 24.5, abs=0.01)  # sphere top at height 7
    # No obstacles: the floor (0) everywhere; the straight arm is thinner than the pixel spacing
    # at the pixel centres, but a ray down the axis hits the tip sphere's top at height 9.
    np.testing.assert_allclose(images[1], 0.0, atol=1e-6)
    single = jax.tree.map(lambda x: x[1], data)
    dist, geom = mjx.ray(
        reacher_model, single, jnp.array([0.0, 0.0, 25.0]), jnp.array([0, 0, -1.0])
    )
    assert float(dist) == pytest.approx(16.0, abs=1e-4)


def test_timestep_against_four_times_finer():
    """Outcomes at SIM_DT and SIM_DT / 4 agree, free and against an obstacle (C MuJoCo)."""

    def outcome(dt, action, sphere):
        mj = mujoco.MjModel.from_xml_path(str(_asset_path()))
        mj.opt.timestep = dt
        # The stable-PD term of the servo damping is kv = ... + dt kp: keep it consistent.
        mj.actuator_biasprm[:, 2] += (dt - C.SIM_DT) * mj.actuator_gainprm[:, 0]
        data = mujoco.MjData(mj)
        if sphere is not None:
            data.mocap_pos[0] = sphere
        data.ctrl[:] = action
        for _ in range(round(C.ACTION_DURATION / dt)):
            mujoco.mj_step(mj, data)
        return np.concatenate([data.xpos[3:10].ravel(), data.site_xpos[0]])

    rng = np.random.default_rng(1)
    for action, sphere in [
        (rng.uniform(-1, 1, 8), None),
        (np.zeros(8) + np.eye(8)[1] * 0.6, (5.0, 0.0, 6.0)),
    ]:
        coarse = outcome(C.SIM_DT, action, sphere)
        fine = outcome(C.SIM_DT / 4, action, sphere)
        np.testing.assert_allclose(coarse, fine, atol=0.01)


def _asset_path():
    return physics.asset_path(C.XML_NAME)


def test_vmap_equals_loop_and_env_shapes(reacher_model):
    env = reacher.ReacherEnv(reacher_model)
    keys = jax.random.split(jax.random.key(3), 2)
    batched = jax.jit(jax.vmap(env.reset))(keys)
    single = jax.jit(env.reset)
    looped = _stack([single(k) for k in keys])
    np.testing.assert_allclose(batched.obs, looped.obs, atol=1e-5)  # float32 ray sums
    np.testing.assert_allclose(batched.pipeline_state.mocap_pos, looped.pipeline_state.mocap_pos)
    assert batched.obs.shape == (2, env.observation_size) == (2, 576)
    assert batched.info["outcome"].shape == (2, C.OUTCOME_SIZE)
    assert env.action_size == 8 and env.backend == "mjx"


def test_scene_sampling_distribution():
    scenes = jax.jit(jax.vmap(reacher.sample_scene))(jax.random.split(jax.random.key(0), 2000))
    active = np.asarray(scenes.active)
    counts = active.sum(-1)
    assert counts.min() == 0 and counts.max() == 5
    assert abs(counts.mean() - 2.5) < 0.15  # uniform on 0..5
    pos = np.asarray(scenes.mocap_pos)[active]
    assert np.all(pos[:, 0] ** 2 + pos[:, 1] ** 2 >= C.OBSTACLE_EXCLUSION_RADIUS**2)
    assert np.all((pos >= np.array(C.OBSTACLE_LOW)) & (pos <= np.array(C.OBSTACLE_HIGH)))
    assert abs(active[:, :5].sum() / active.sum() - 0.5) < 0.05  # spheres vs cubes
    parked = np.asarray(scenes.mocap_pos)[~active]
    assert np.all(parked[:, 2] == C.PARK_Z)


def test_bad_inputs_raise_clear_errors(reacher_model):
    data = mjx.make_data(reacher_model)
    with pytest.raises(ValueError, match=r"shape \(8,\)"):
        reacher.simulate_action(reacher_model, data, jnp.zeros(7))
    with pytest.raises(ValueError, match="max_obstacles=6"):
        reacher.sample_scene(jax.random.key(0), max_obstacles=6)

    with pytest.raises(FileNotFoundError, match="no packaged MJCF"):
        physics.load_mj_model("nope.xml")
