"""Simulator backends: C MuJoCo rollout vs MJX outcomes, the outcome sensors, backend selection."""

import copy

import jax
import mujoco
import numpy as np
import pytest

from mjx_affordance import physics, registry
from mjx_affordance.robots.reacher import constants as C
from mjx_affordance.robots.reacher import env as reacher
from mjx_affordance.robots.reacher import sim as reacher_sim

BATCH = 16  # worlds in every compiled call here (one MJX compile for the module)
# MJX (float32) vs C MuJoCo (float64): max abs difference over a world's 24 outcome numbers (length
# units; the arm is 8 long). Measured on the 16 worlds below: free space <= 1e-6; arm-obstacle
# contact (12 worlds) <= 2.6e-4, median 6e-6. The engines collide and solve contacts differently,
# and 8 solver iterations do not converge in stiff multi-contact cases (C MuJoCo alone moves by up
# to 0.1 between 8 and 100 iterations): over 64 random 3-5 obstacle worlds free space stayed
# <= 1.5e-6 but contact reached 0.13 (cube and multi-obstacle contacts), so these tolerances hold
# for these worlds, not for every contact.
FREE_ATOL = 2e-5
CONTACT_ATOL = 5e-3
CONTACT_MEDIAN_ATOL = 1e-4


@pytest.fixture(scope="module")
def cases(reacher_model):
    """16 random 3-5 obstacle scenes and random actions, outcomes of both backends."""
    scene_key, action_key = jax.random.split(jax.random.key(1))
    scenes = reacher_sim.sample_scenes(scene_key, BATCH, min_obstacles=3)
    actions = reacher_sim.random_actions(action_key, BATCH)

    def both(scene, action):  # reacher.act_from_rest, the MJX simulator's program, plus sensors
        d = reacher.simulate_action(reacher_model, reacher.rest_data(reacher_model, scene), action)
        return d.sensordata, reacher.outcome(d)

    sensordata, mjx_outcomes = jax.jit(jax.vmap(both))(scenes, actions)
    c_sim = reacher_sim.Simulator("mujoco", BATCH)
    c_outcomes = c_sim.outcomes(scenes, actions)
    return scenes, actions, np.asarray(sensordata), np.asarray(mjx_outcomes), c_sim, c_outcomes


def _step_in_c(scene_pos, action):
    """A plain mj_step loop: the outcome and whether the arm touched an obstacle."""
    m = reacher.load_mj_model()
    d = mujoco.MjData(m)
    d.mocap_pos[:] = scene_pos
    d.ctrl[:] = np.clip(action, -1.0, 1.0)
    obstacle_bodies = set(np.flatnonzero(m.body_mocapid >= 0))
    touched = False
    for _ in range(C.N_SUBSTEPS):
        mujoco.mj_step(m, d)
        bodies = {m.geom_bodyid[g] for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)}
        touched |= bool(bodies & obstacle_bodies)
    return d.sensordata.copy(), touched


def test_sensordata_is_the_outcome_in_mjx(cases):
    _, _, sensordata, mjx_outcomes, _, _ = cases
    assert sensordata.shape == (BATCH, C.OUTCOME_SIZE)
    np.testing.assert_array_equal(sensordata, mjx_outcomes)


def test_rollout_matches_a_plain_step_loop(cases):
    scenes, actions, _, _, _, c_outcomes = cases
    assert c_outcomes.shape == (BATCH, C.OUTCOME_SIZE) and c_outcomes.dtype == np.float32
    for i in range(BATCH):
        expected, _ = _step_in_c(np.asarray(scenes.mocap_pos[i]), np.asarray(actions[i]))
        np.testing.assert_allclose(c_outcomes[i], expected, rtol=1e-6, atol=1e-5)


def test_c_and_mjx_outcomes_agree(cases):
    scenes, actions, _, mjx_outcomes, _, c_outcomes = cases
    touched = np.array(
        [
            _step_in_c(np.asarray(scenes.mocap_pos[i]), np.asarray(actions[i]))[1]
            for i in range(BATCH)
        ]
    )
    assert 3 <= touched.sum() <= BATCH - 3, touched  # both kinds of case are tested
    error = np.abs(np.asarray(c_outcomes) - mjx_outcomes).max(axis=1)
    assert error[~touched].max() < FREE_ATOL, error[~touched]
    assert error[touched].max() < CONTACT_ATOL, error[touched]
    assert np.median(error[touched]) < CONTACT_MEDIAN_ATOL, error[touched]


def test_rollout_chunks_and_reuses_buffers(cases, reacher_model):
    scenes, actions, _, _, c_sim, c_outcomes = cases
    small = reacher_sim.Simulator("mujoco", 5)  # 16 worlds in chunks 5, 5, 5, 1
    np.testing.assert_array_equal(small.outcomes(scenes, actions), c_outcomes)
    np.testing.assert_array_equal(c_sim.outcomes(scenes, actions), c_outcomes)  # a second call
    half = jax.tree.map(lambda x: x[:7], (scenes, actions))
    np.testing.assert_array_equal(c_sim.outcomes(*half), c_outcomes[:7])


def test_unstable_c_world_gives_nan(reacher_model):
    m = copy.copy(reacher.load_mj_model())
    m.actuator_gainprm[:, 0] = 1e8  # absurd servo stiffness: C MuJoCo resets the simulation
    m.actuator_biasprm[:, 1] = -1e8
    sim = reacher_sim.Simulator("mujoco", 2, mj_model=m)
    out = sim.outcomes(reacher_sim.sample_scenes(jax.random.key(0), 2), np.ones((2, 8), np.float32))
    assert np.all(np.isnan(out))


def test_backend_selection(reacher_model):
    assert jax.default_backend() == "cpu"
    assert physics.resolve_backend("auto") == "mujoco"
    tiny = registry.config("reacher", "tiny")
    assert tiny.sim_backend == "auto"
    sim = reacher_sim.make_simulator(tiny, BATCH)
    assert sim.backend == "mujoco"
    assert sim.batch == BATCH
    sim = reacher_sim.make_simulator(registry.config("reacher", "tiny", sim_backend="mjx"))
    assert sim.backend == "mjx" and sim.batch == tiny.collect_batch
    assert reacher_sim.Simulator("mujoco", 3).backend == "mujoco"
    with pytest.raises(ValueError, match="sim_backend"):
        registry.config("reacher", "tiny", sim_backend="warp")
    with pytest.raises(ValueError, match="sim_backend"):
        physics.resolve_backend("gpu")
