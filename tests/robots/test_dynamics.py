"""The robots' dynamics.py (their grid rollouts): gradients through MJX against finite
differences, the three modes' forward values and gradients, one trace per mode, and the segment /
truncate options.

Everything runs in float64 (the gradient options' ``float64``) on smooth contact-free copies of
the robots (``mjDSBL_CONTACT``: collision code left out, which also shortens the compiles; the
joint-limit constraints and the solver stay): the arm for a tenth of a reach, the hexapod in zero
gravity for 10 substeps of each of 2 time points. The contact-rich programs run in the
learned-versus-true notebook (tests/test_notebooks.py). One proposer step per mode and robot is
compiled once (module fixtures) with an SGD(1) optimizer, so that one program gives the loss
before the step (metrics) and the gradient (params - new params); XLA's lowest optimisation
effort keeps those compiles short.
"""

import copy
import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import optax
import pytest
from flax import struct
from mujoco import mjx

from mjx_affordance import gradients, losses, platform, registry
from mjx_affordance.robots.hexapod import dynamics as hexapod_dynamics
from mjx_affordance.robots.hexapod import env as hexapod
from mjx_affordance.robots.hexapod import learner as hexapod_learner
from mjx_affordance.robots.reacher import dynamics as reacher_dynamics
from mjx_affordance.robots.reacher import env as reacher
from mjx_affordance.robots.reacher import learner as reacher_learner
from mjx_affordance.robots.reacher import sim as reacher_sim
from mjx_affordance.robots.reacher import stages as reacher_stages

N_SUBSTEPS = 10
OPTIONS = gradients.GradientOptions(float64=True)


@pytest.fixture(scope="module", autouse=True)
def x64():
    with jax.enable_x64(True):
        yield


def _params(net, rng: np.random.Generator, scale: float = 1.0) -> dict:
    """PyTorch-like uniform params drawn with numpy (float64), without compiling an init."""
    shapes = jax.eval_shape(net.init, jax.random.key(0))
    out = {}
    for name, layer in shapes.items():
        bound = scale / np.sqrt(layer["kernel"].shape[0])
        out[name] = {k: jnp.asarray(rng.uniform(-bound, bound, v.shape)) for k, v in layer.items()}
    return out


class _Counted:
    """A rollout that counts how often it is traced."""

    def __init__(self, rollout):
        self.rollout, self.traces = rollout, 0

    def __call__(self, *args):
        self.traces += 1
        return self.rollout(*args)


def _jit(fn):
    return jax.jit(fn, compiler_options=platform.FAST_COMPILE_OPTIONS)


def _directional(loss_at, grad, params, rng, eps=1e-6):
    """(analytic, central-difference) derivatives of the loss along a random direction."""
    direction = jax.tree.map(lambda x: jnp.asarray(rng.normal(size=x.shape)), params)
    plus = jax.tree.map(lambda x, d: x + eps * d, params, direction)
    minus = jax.tree.map(lambda x, d: x - eps * d, params, direction)
    numeric = (loss_at(plus) - loss_at(minus)) / (2 * eps)
    analytic = sum(jax.tree.leaves(jax.tree.map(jnp.vdot, grad, direction)))
    return float(analytic), float(numeric)


def _check_true_gradient(fixture, rng, directions: int = 2):
    """The true mode's gradient is finite, nonzero and matches central differences."""
    loss, grad = fixture["step"]("true", fixture["proposer"])
    assert np.isfinite(loss) and all(np.all(np.isfinite(g)) for g in jax.tree.leaves(grad))
    assert float(optax.tree.norm(grad)) > 0
    for _ in range(directions):
        analytic, numeric = _directional(
            lambda p: fixture["step"]("true", p)[0], grad, fixture["proposer"], rng
        )
        np.testing.assert_allclose(analytic, numeric, rtol=1e-5)


# ---- reacher ------------------------------------------------------------------------------------

REACHER = registry.config("reacher",
    "tiny", grid_side=2, proposer_batch=2, encoder_hidden=8, proposer_hidden=8,
    spread_objective="softmin", softmin_temperature=1.0,
)  # fmt: skip


def _contact_free(mj_model: mujoco.MjModel) -> mujoco.MjModel:
    mj_model = copy.deepcopy(mj_model)
    mj_model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return mj_model


@pytest.fixture(scope="module")
def arm():
    model = reacher_learner.make_model(REACHER)
    rng = np.random.default_rng(0)
    predictor = {
        "encoder": _params(model.nets.encoder, rng),
        "predictor": _params(model.nets.predictor, rng),
    }
    proposer = _params(model.nets.proposer, rng, scale=3.0)  # grid actions well apart
    mj_model = _contact_free(reacher.load_mj_model())
    physics = reacher_sim.differentiable(OPTIONS, mj_model, N_SUBSTEPS)
    scenes = jax.tree.map(lambda x: jnp.stack([x, x]), reacher.empty_scene())
    images = jnp.asarray(rng.uniform(0, 0.2, (2, 24, 24)))  # the learned rollout reads them
    batch = reacher_stages.SceneSet(images, scenes, jnp.asarray(2, jnp.int32))
    counted = {
        m: _Counted(reacher_dynamics.make_rollout(m, physics, OPTIONS)) for m in gradients.MODES
    }
    sgd = optax.sgd(1.0)
    steps = {
        m: _jit(reacher_learner.make_proposer_steps(model, sgd, REACHER, 1, counted[m]))
        for m in gradients.MODES
    }
    key = jax.random.key(1)

    def step(mode, params):
        """(loss at params, gradient) from one SGD(1) step."""
        new, _, metrics = steps[mode](params, sgd.init(params), predictor, batch, key)
        return metrics["loss"][0], jax.tree.map(jnp.subtract, params, new)

    return dict(model=model, predictor=predictor, proposer=proposer, physics=physics,
                mj_model=mj_model, batch=batch, step=step, counted=counted, key=key)  # fmt: skip


@pytest.mark.slow
def test_reacher_true_gradient_matches_finite_differences(arm):
    _check_true_gradient(arm, np.random.default_rng(2))


def _c_reach(mj_model: mujoco.MjModel, actions: np.ndarray) -> np.ndarray:
    """Outcomes [N, 24] of actions [N, 8] from rest in the empty scene, in C MuJoCo (float64)."""
    d = mujoco.MjData(mj_model)
    parked = np.asarray(reacher.empty_scene().mocap_pos, np.float64)
    outcomes = []
    for action in actions:
        mujoco.mj_resetData(mj_model, d)
        d.mocap_pos[:] = parked
        d.ctrl[:] = np.clip(action, -1.0, 1.0)
        for _ in range(N_SUBSTEPS):
            mujoco.mj_step(mj_model, d)
        outcomes.append(np.concatenate([d.xpos[3:10].ravel(), d.site_xpos[0]]))
    return np.stack(outcomes)


def _reacher_loss(model, outputs):
    loss, _ = losses.spread_loss(
        outputs[:, reacher_learner.TIP], outputs, model.side, objective="softmin",
        smoothness_weight=REACHER.smoothness_weight, temperature=REACHER.softmin_temperature,
    )  # fmt: skip
    return loss


@pytest.mark.slow
def test_reacher_modes_forward_values_and_hybrid_gradient(arm):
    model, batch = arm["model"], arm["batch"]
    params = {"predictor": arm["predictor"], "proposer": arm["proposer"]}
    results = {m: arm["step"](m, arm["proposer"]) for m in gradients.MODES}
    # The true outcomes, by C MuJoCo, of the scenes the step drew (split(key, 1)[0]).
    rows = np.asarray(jax.random.randint(jax.random.split(arm["key"], 1)[0], (2,), 0, 2))
    actions = jax.vmap(lambda i: reacher_learner.propose_grid(model, params, i))(batch.images[rows])
    true = _c_reach(arm["mj_model"], np.asarray(actions).reshape(-1, 8)).reshape(2, -1, 24)
    expected = np.mean([_reacher_loss(model, jnp.asarray(t)) for t in true])
    # True and hybrid values are the simulator's (no constraint is active: the accurate solver
    # of the hybrid and the differentiable copy of the true mode agree); learned ones are not.
    np.testing.assert_allclose(results["true"][0], expected, rtol=1e-6)
    np.testing.assert_allclose(results["hybrid"][0], results["true"][0], rtol=1e-10)
    assert abs(float(results["learned"][0] - results["true"][0])) > 1e-3 * abs(expected)
    # The hybrid gradient is the learned loss's with every prediction shifted onto the true
    # outcome at these params (a constant offset): the predictor's Jacobians at the true outcomes.
    predicted = jax.vmap(lambda i: reacher_learner.predicted_grid(model, params, i))(
        batch.images[rows]
    )
    offsets = jnp.asarray(true) - predicted

    def shifted_loss(proposer):
        p = {"predictor": arm["predictor"], "proposer": proposer}
        shifted = lambda image, offset: reacher_learner.predicted_grid(model, p, image) + offset
        return jnp.mean(jax.vmap(lambda i, o: _reacher_loss(model, shifted(i, o)))(
            batch.images[rows], offsets))  # fmt: skip

    by_hand = jax.grad(shifted_loss)(arm["proposer"])
    for a, b in zip(jax.tree.leaves(results["hybrid"][1]), jax.tree.leaves(by_hand),
                    strict=True):  # fmt: skip
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-9)


# ---- hexapod ------------------------------------------------------------------------------------

HEXAPOD = registry.config("hexapod",
    "tiny", grid_side=2, horizon=2, predictor_hidden=8, proposer_hidden=8,
    spread_objective="softmin", softmin_temperature=1e-4,
)  # fmt: skip


def _zero_gravity():
    """The walker floating in zero gravity at the spawn height, contacts off."""
    mj_model = _contact_free(hexapod.load_mj_model())
    mj_model.opt.gravity[:] = 0.0
    start_data = mjx.make_data(mjx.put_model(mj_model))
    physics = hexapod_dynamics.differentiable(OPTIONS, start_data, mj_model, N_SUBSTEPS)
    return mj_model, physics


@pytest.fixture(scope="module")
def walker():
    model = hexapod_learner.make_model(HEXAPOD)
    rng = np.random.default_rng(3)
    predictor = _params(model.nets.predictor, rng)
    proposer = _params(model.nets.proposer, rng, scale=3.0)
    mj_model, physics = _zero_gravity()
    start = hexapod.relative_sensors(physics.start_state, physics.start_state)
    counted = {
        m: _Counted(hexapod_dynamics.make_rollout(m, HEXAPOD.horizon, physics, OPTIONS))
        for m in gradients.MODES
    }
    sgd = optax.sgd(1.0)
    steps = {
        m: _jit(hexapod_learner.make_proposer_steps(model, sgd, HEXAPOD, 1, counted[m]))
        for m in gradients.MODES
    }

    def step(mode, params):
        new, _, _, metrics = steps[mode](
            params, sgd.init(params), predictor, start, jnp.asarray(False), jax.random.key(0)
        )
        return metrics["loss"][0], jax.tree.map(jnp.subtract, params, new)

    return dict(model=model, predictor=predictor, proposer=proposer, physics=physics,
                mj_model=mj_model, start=start, step=step, counted=counted)  # fmt: skip


@pytest.mark.slow
def test_hexapod_true_gradient_matches_finite_differences(walker):
    _check_true_gradient(walker, np.random.default_rng(4))


def _c_walk(model, proposer, mj_model, horizon: int = 2) -> np.ndarray:
    """The grid's closed-loop walks in C MuJoCo (float64): relative states [G, T, 24]."""
    d = mujoco.MjData(mj_model)
    sensors = lambda: np.asarray(hexapod.sensors(_Data(jnp.asarray(d.qpos))))
    dt = mj_model.opt.timestep
    states = []
    for omega in np.asarray(model.grid):
        mujoco.mj_resetData(mj_model, d)
        start = sensors()
        state, walk = hexapod.relative_sensors(start, start), []
        for _ in range(horizon):
            action = model.nets.proposer.apply(proposer, jnp.asarray(state), jnp.asarray(omega))
            for target in np.asarray(hexapod.clock_targets(action, N_SUBSTEPS, dt)):
                d.ctrl[:] = target
                mujoco.mj_step(mj_model, d)
            state = np.asarray(hexapod.relative_sensors(sensors(), start))
            walk.append(state)
        states.append(walk)
    return np.asarray(states)


def _hexapod_loss(model, final_states):
    final = final_states[:, :2] / 0.1
    loss, _ = losses.spread_loss(
        final, final, model.side, objective="softmin", smoothness_weight=0.0,
        temperature=HEXAPOD.softmin_temperature,
    )  # fmt: skip
    return loss


@pytest.mark.slow
def test_hexapod_modes_forward_values_and_hybrid_gradient(walker):
    model, start = walker["model"], walker["start"]
    params = {"predictor": walker["predictor"], "proposer": walker["proposer"]}
    results = {m: walker["step"](m, walker["proposer"]) for m in gradients.MODES}
    true = _c_walk(model, walker["proposer"], walker["mj_model"])  # [G, T, 24]
    np.testing.assert_allclose(
        results["true"][0], _hexapod_loss(model, jnp.asarray(true[:, -1])), rtol=1e-6
    )
    np.testing.assert_allclose(results["hybrid"][0], results["true"][0], rtol=1e-10)
    # The hybrid gradient is the learned loss's whose predictor is shifted at every time point
    # onto the true state at these params: the predictor's Jacobians at the true states, each
    # step starting from the true state.
    predict = jax.vmap(model.nets.predictor.apply, in_axes=(None, 0, 0, 0))
    propose = jax.vmap(model.nets.proposer.apply, in_axes=(None, 0, 0))
    previous, raw = jnp.broadcast_to(start, (4, 24)), jnp.full((4, 24), -4.0)
    offsets = []
    for t in range(2):
        action = propose(params["proposer"], previous, model.grid)
        mean, raw = predict(params["predictor"], previous, raw, action)
        offsets.append(jnp.asarray(true[:, t]) - mean)
        previous = jnp.asarray(true[:, t])
    offsets = jnp.stack(offsets, axis=1)  # [G, T, 24]

    def shifted_loss(proposer):
        def one(omega, offset):
            state, raw_sigma = start, jnp.full(24, -4.0)
            for t in range(2):
                action = model.nets.proposer.apply(proposer, state, omega)
                mean, raw_sigma = model.nets.predictor.apply(
                    params["predictor"], state, raw_sigma, action
                )
                state = mean + offset[t]
            return state

        return _hexapod_loss(model, jax.vmap(one)(model.grid, offsets))

    by_hand = jax.grad(shifted_loss)(walker["proposer"])
    for a, b in zip(jax.tree.leaves(results["hybrid"][1]), jax.tree.leaves(by_hand),
                    strict=True):  # fmt: skip
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-9)
    # The learned rollout's first actions read the same start.
    learned_actions, _, _ = hexapod_dynamics.imagine_grid(model, params, start, 2)
    np.testing.assert_allclose(
        learned_actions[:, 0], propose(params["proposer"], jnp.broadcast_to(start, (4, 24)),
                                       model.grid), atol=1e-12)  # fmt: skip


@pytest.mark.slow
def test_switching_modes_traces_each_mode_once(arm, walker):
    rng = np.random.default_rng(5)
    for _ in range(2):
        for mode in ("true", "learned", "hybrid"):
            for fixture in (arm, walker):
                shifted = jax.tree.map(
                    lambda x: x + 1e-3 * rng.normal(size=x.shape), fixture["proposer"]
                )
                loss, _ = fixture["step"](mode, shifted)
                assert np.isfinite(loss)
    for fixture in (arm, walker):
        assert {m: c.traces for m, c in fixture["counted"].items()} == dict.fromkeys(
            gradients.MODES, 1
        )


# ---- segment and truncate (the true walk with a stand-in smooth physics) ------------------------


@struct.dataclass
class _Data:
    qpos: jax.Array  # [25] as the hexapod's: body xyz, quaternion wxyz, 18 joints


def _toy_step(weights):
    """qpos' = qpos + 0.1 tanh(W [qpos, action]): smooth dynamics coupling every input."""

    def step(data, action):
        return _Data(data.qpos + 0.1 * jnp.tanh(weights @ jnp.concatenate([data.qpos, action])))

    return step


def _toy_walk(options, weights, proposer, model, horizon=3):
    rng = np.random.default_rng(6)
    qpos0 = jnp.asarray(rng.normal(size=25) * 0.1)
    physics = hexapod_dynamics.DifferentiablePhysics(
        None, None, _Data(qpos0), hexapod.sensors(_Data(qpos0)), N_SUBSTEPS, 0.01, None
    )
    start = hexapod.relative_sensors(physics.start_state, physics.start_state)
    params = {"proposer": proposer}
    _, states = hexapod_dynamics._true_walk(model, params, start, model.grid[0], horizon, physics,
                                    options, _toy_step(weights))  # fmt: skip
    return states


def test_segments_and_truncation_cut_the_physics_gradient_only(walker):
    """Segments and truncation of the true walk (GradientOptions) against an unrolled by-hand
    version, with a smooth stand-in for the physics (pure JAX: cheap to compile)."""
    model, proposer = walker["model"], walker["proposer"]
    weights = jnp.asarray(np.random.default_rng(7).normal(size=(25, 61)) * 0.3)
    step = _toy_step(weights)
    qpos0 = jnp.asarray(np.random.default_rng(6).normal(size=25) * 0.1)
    readout = jnp.array([1.0, -0.5])
    full = gradients.GradientOptions()
    variants = {"full": full, "segment=1": dataclasses.replace(full, segment=1),
                "segment=2": dataclasses.replace(full, segment=2),
                "truncate=1": dataclasses.replace(full, truncate=1)}  # fmt: skip

    def implemented(options):
        def loss(p):
            states = _toy_walk(options, weights, p, model)
            return jnp.sum(states[-1, :2] * readout), states

        return jax.value_and_grad(loss, has_aux=True)

    # By hand, unrolled with Python conditionals: at a cut the displacement so far (offset)
    # keeps its gradient, the physics state and the anchor of the next displacement are stopped;
    # a full cut (truncate) stops everything before it.
    stop = jax.lax.stop_gradient

    def by_hand(p, cuts=(), full=()):
        data = _Data(qpos0)
        anchor = hexapod.sensors(data)[:2]
        state, offset = hexapod.relative_sensors(hexapod.sensors(data), hexapod.sensors(data)), 0.0
        for t in range(3):
            if t in cuts or t in full:
                offset, data = state[:2], stop(data)
                anchor = hexapod.sensors(data)[:2]
                state = jnp.concatenate([offset, hexapod.sensors(data)[2:]])
            if t in full:
                offset, state = stop(offset), stop(state)
            data = step(data, model.nets.proposer.apply(p, state, model.grid[0]))
            sensors = hexapod.sensors(data)
            state = jnp.concatenate([offset + sensors[:2] - anchor, sensors[2:]])
        return jnp.sum(state[:2] * readout)

    cut_times = {"full": {}, "segment=1": {"cuts": (1, 2)}, "segment=2": {"cuts": (2,)},
                 "truncate=1": {"full": (2,)}}  # fmt: skip
    # One program for every variant (one compile).
    results, expected = _jit(lambda p: (
        {name: implemented(options)(p) for name, options in variants.items()},
        {name: jax.grad(lambda q, c=cuts: by_hand(q, **c))(p) for name, cuts in cut_times.items()},
    ))(proposer)  # fmt: skip
    # The cuts change gradients, never values.
    for name in variants:
        np.testing.assert_allclose(results[name][0][1], results["full"][0][1], atol=1e-14)
    close = lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-14)
    for name in cut_times:
        jax.tree.map(close, results[name][1], expected[name])
    # Segments really cut: their gradient differs from the full one.
    difference = jax.tree.map(jnp.subtract, results["segment=1"][1], results["full"][1])
    assert float(optax.tree.norm(difference)) > 1e-6 * float(optax.tree.norm(results["full"][1]))


def test_bad_options_and_modes_fail_before_compiling():
    with pytest.raises(ValueError, match="unknown mode 'adjoint'"):
        reacher_dynamics.make_rollout("adjoint")
    with pytest.raises(ValueError, match="needs the physics"):
        hexapod_dynamics.make_rollout("true", 2)
    with pytest.raises(ValueError, match="solver_iterations must be an integer >= 1"):
        gradients.GradientOptions(solver_iterations=0).validate()
    with pytest.raises(ValueError, match="solver_gradient must be one of unrolled, implicit"):
        gradients.GradientOptions(solver_gradient="adjoint").validate()
    with pytest.raises(ValueError, match="segment must be"):
        gradients.GradientOptions(segment=0).validate()
    with jax.enable_x64(False), pytest.raises(ValueError, match="jax_enable_x64"):
        gradients.GradientOptions(float64=True).validate()
