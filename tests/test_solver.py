"""solver.py: the differentiable constraint solver against mjx.step, and the true mode's physics
gradients against central finite differences through contacts, on both robots.

The reacher's is the configuration its true mode trains through (arm.xml, its solver settings,
``sim.differentiable``, ``sim.reach_outcome``, both ``solver_gradient`` settings), in float64 and
for 20 of a reach's 100 substeps: a sphere placed against the upright arm keeps contacts active
from the first step, and the servos push segment 2 into it. The hexapod's is its true mode's
time point (``dynamics.differentiable``: the force-limited step with the differentiable solver,
the default implicit gradient) from the settled pose, feet on the floor, for 20 of a time
point's 200 substeps.
"""

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_affordance import gradients, platform, solver
from mjx_affordance.robots.hexapod import constants as HC
from mjx_affordance.robots.hexapod import dynamics as hexapod_dynamics
from mjx_affordance.robots.hexapod import env as hexapod
from mjx_affordance.robots.reacher import env as reacher
from mjx_affordance.robots.reacher import sim as reacher_sim

N_SUBSTEPS = 20
# pivot2 (about y) at +0.6 tilts the arm towards +x, into the sphere.
ACTION = np.array([0.1, 0.6, -0.2, 0.3, 0.2, -0.1, 0.4, 0.2])
_FAST = platform.FAST_COMPILE_OPTIONS  # XLA's lowest optimisation effort: shorter compiles


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


def _scene() -> reacher.Scene:
    """Sphere 0 (radius 4) at x = 4.3 beside the upright arm (capsules of radius 0.5 at x = 0):
    0.2 units of penetration at rest."""
    positions = jnp.zeros((5, 3)).at[0].set(jnp.asarray([4.3, 0.0, 5.0]))
    present = jnp.zeros(5, bool).at[0].set(True)
    return reacher.scene_from_objects(positions, jnp.ones(5, bool), present)


def _start(model: mjx.Model) -> mjx.Data:
    return reacher_sim.rest_data(model, _scene(), jnp.asarray(ACTION))


@pytest.mark.slow
def test_step_matches_mjx_step_with_contacts():
    physics = reacher_sim.differentiable(gradients.GradientOptions(float64=True))
    model = physics.differentiable

    def run(step):
        body = lambda d, _: (step(model, d), (d.qpos, d._impl.contact.dist))
        return jax.lax.scan(body, _start(model), None, length=N_SUBSTEPS)[1]

    both = jax.jit(lambda: (run(solver.step), run(mjx.step)), compiler_options=_FAST)
    (qpos, dist), (expected_qpos, _) = both()
    assert np.min(dist) < 0  # in contact
    np.testing.assert_allclose(qpos, expected_qpos, atol=1e-10)


@pytest.mark.slow
def test_reach_gradients_match_finite_differences_through_contacts():
    """Both solver gradients (through the iterations, and implicit at the solution)."""
    physics = reacher_sim.differentiable(gradients.GradientOptions(float64=True))
    weights = jnp.asarray(np.random.default_rng(0).normal(size=24))

    def loss(action, solver_gradient):
        outcome = reacher_sim.reach_outcome(
            physics.differentiable, _scene(), action, N_SUBSTEPS, True, solver_gradient
        )
        return jnp.vdot(weights, outcome)

    # One program a setting: XLA compiles two small programs faster than one holding both.
    programs = {
        g: jax.jit(jax.value_and_grad(functools.partial(loss, solver_gradient=g)),
                   compiler_options=_FAST)
        for g in solver.SOLVER_GRADIENTS
    }  # fmt: skip
    eps = 1e-6
    at = lambda e: float(programs["implicit"](jnp.asarray(ACTION + e))[0])
    numeric = [(at(eps * e) - at(-eps * e)) / (2 * eps) for e in np.eye(8)]
    for program in programs.values():
        value, grad = program(jnp.asarray(ACTION))
        np.testing.assert_allclose(value, at(0.0), rtol=1e-10)
        assert np.all(np.isfinite(grad)) and np.max(np.abs(grad)) > 0
        np.testing.assert_allclose(grad, numeric, rtol=1e-4, atol=1e-6 * np.max(np.abs(numeric)))


def _settled_hexapod():
    """The hexapod's C MuJoCo model and its settled pose (C MuJoCo, zero targets), as mjx.Data."""
    mj_model = hexapod.load_mj_model()
    d = mujoco.MjData(mj_model)
    for _ in range(HC.N_SETTLE_STEPS):
        mujoco.mj_step(mj_model, d)
    data = mjx.make_data(mjx.put_model(mj_model))  # its integers as in the steps (x64)
    return mj_model, data.replace(qpos=jnp.asarray(d.qpos), qvel=jnp.asarray(d.qvel))


@pytest.mark.slow
def test_hexapod_gradient_matches_finite_differences_through_foot_contacts():
    """The default solver gradient (implicit); the unrolled one is the reacher's solver code."""
    mj_model, settled = _settled_hexapod()
    options = gradients.GradientOptions(float64=True)
    physics = hexapod_dynamics.differentiable(options, settled, mj_model, N_SUBSTEPS)
    weights = jnp.asarray(np.random.default_rng(1).normal(size=mj_model.nq))
    rng = np.random.default_rng(2)
    action = jnp.asarray(rng.uniform(-0.25, 0.25, 2 * HC.NUM_JOINTS))

    def loss(action):
        data = hexapod_dynamics._time_point(
            physics.differentiable, physics.start_data, action, N_SUBSTEPS, physics.dt,
            remat=False, differentiable=True, solver_gradient=options.solver_gradient,
        )  # fmt: skip
        return jnp.vdot(weights, data.qpos), jnp.sum(data._impl.contact.dist < 0)

    value_and_grad = jax.jit(jax.value_and_grad(loss, has_aux=True), compiler_options=_FAST)
    (_, contacts), grad = value_and_grad(action)
    assert int(contacts) > 0 and np.all(np.isfinite(grad)) and np.max(np.abs(grad)) > 0
    eps = 1e-6
    at = lambda e: float(value_and_grad(action + e)[0][0])
    for direction in rng.normal(size=(3, action.size)):  # directional derivatives
        numeric = (at(eps * direction) - at(-eps * direction)) / (2 * eps)
        np.testing.assert_allclose(np.vdot(grad, direction), numeric, rtol=1e-4)
