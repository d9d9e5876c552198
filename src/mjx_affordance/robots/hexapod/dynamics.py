"""The hexapod's grid rollout through learned, true (MJX) or hybrid dynamics: ONE signature.

``rollout(model, params, start) -> types.GridRollout`` for every mode: every grid point's policy
closed loop over the run's ``horizon`` time points from ONE start state [S] (relative to itself:
xy = 0); the outcomes (and the outputs smoothness acts on) are the final in-plane displacements
[G, 2], the raw sigmas [G, S] the predictor's final uncertainty (learned mode only: the true and
hybrid outcomes are the simulator's). The MJX modes start the physics from the differentiable
physics' ``start_data`` (its sensors must be ``start``'s up to xy). gradients.py has the modes.

:func:`imagine_grid` is the predictor's grid (the original's ``generate``), which the stages'
agreement check, the evaluation and the walking controller read too.
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from mjx_affordance import gradients, solver, types
from mjx_affordance import physics as physics_lib
from mjx_affordance.robots.hexapod import constants as HC
from mjx_affordance.robots.hexapod import env, learner, networks


def _imagine_one(model: learner.HexapodModel, params: dict, start, raw_sigma, omega, horizon: int):
    """One grid point's closed-loop imagined rollout: [T, 36], [T, 24], [T, 24]."""

    def step(carry, _):
        state, raw_sigma = carry
        action = model.nets.proposer.apply(params["proposer"], state, omega)
        state, raw_sigma = model.nets.predictor.apply(params["predictor"], state, raw_sigma, action)
        return (state, raw_sigma), (action, state, raw_sigma)

    _, outputs = jax.lax.scan(step, (start, raw_sigma), None, length=horizon)
    return outputs


def imagine_grid(
    model: learner.HexapodModel,
    params: dict,
    start: jax.Array,
    horizon: int,
    raw_sigma: jax.Array | None = None,
    omegas: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Every grid point's imagined policy from ONE start (the original's ``generate``).

    Closed loop on the predicted mean: at each time point the proposer reads the current predicted
    state (relative to ``start``, as the networks' inputs always are) and omega, and one noise-free
    predictor step follows. The raw sigma is not fed to the proposer.

    Args:
      model: the run's networks and grid.
      params: {'predictor', 'proposer'} params.
      start: [24] the plan's start, relative to itself (xy = 0) or, for a policy continued
        mid-walk, to the walk's start.
      horizon: T, time points (static).
      raw_sigma: [24] the predictor's raw sigma at ``start``; default
        ``networks.INITIAL_RAW_SIGMA``, where every training unroll starts (the rest state).
      omegas: [G, 2] the control points to imagine; default the model's grid.

    Returns:
      (actions [G, T, 36], means [G, T, 24], raw_sigmas [G, T, 24]).
    """
    if raw_sigma is None:
        raw_sigma = jnp.full_like(start, networks.INITIAL_RAW_SIGMA)
    if omegas is None:
        omegas = model.grid
    return jax.vmap(_imagine_one, in_axes=(None, None, None, None, 0, None))(
        model, params, start, raw_sigma, omegas, horizon
    )


def make_learned(horizon: int) -> types.Rollout:
    """The learned rollout over ``horizon`` time points: the predictor's imagined grid."""

    def rollout(model, params: dict, start: jax.Array) -> types.GridRollout:
        _, means, raw_sigmas = imagine_grid(model, params, start, horizon)
        final = learner.displacement(means[:, -1], start)  # [G, 2]
        return types.GridRollout(final, final, raw_sigmas[:, -1])

    return rollout


class DifferentiablePhysics(NamedTuple):
    """The walker's two MJX models, the start state and the clock's timestep."""

    accurate: mjx.Model
    differentiable: mjx.Model
    start_data: mjx.Data  # ONE world, absolute
    start_state: jax.Array  # [S] its sensors, absolute (S = 24, or 30 with velocities)
    n_substeps: int  # steps per time point
    dt: float  # the models' timestep, s (static: the clock's phases are constants)
    world_group: int | None  # on the CPU, worlds stepped at once (hexapod_sim's LAPACK note)


def differentiable(
    options: gradients.GradientOptions,
    start_data: mjx.Data,
    mj_model: mujoco.MjModel | None = None,
    n_substeps: int = HC.N_SUBSTEPS,
    velocity: bool = False,
) -> DifferentiablePhysics:
    """The walker's models for ``options`` from ``start_data`` (e.g. the simulator's settled one).

    ``n_substeps`` below ``ACTION_DURATION / timestep`` runs the first part of every time point
    (the clock keeps the model's timestep): for cheap gradient tests only. ``velocity``: the
    sensors hold the body's velocities (HexapodConfig.sensor_velocity).
    """
    options.validate()
    mj_model = env.load_mj_model() if mj_model is None else mj_model
    model = physics_lib.cast(mjx.put_model(mj_model), options.dtype)
    start_data = physics_lib.cast(start_data, options.dtype)
    group = None
    if jax.default_backend() == "cpu":
        group = physics_lib.serial_lapack_worlds(mj_model.nv)  # the simulator's CPU rule
    return DifferentiablePhysics(
        accurate=model,
        differentiable=gradients.differentiable_copy(model, options),
        start_data=start_data,
        start_state=env.sensors(start_data, velocity),
        n_substeps=n_substeps,
        dt=float(mj_model.opt.timestep),
        world_group=group,
    )


def _time_point(
    model: mjx.Model, data: mjx.Data, action, n_substeps: int, dt: float, remat, differentiable,
    solver_gradient: solver.SolverGradient = "unrolled",
):  # fmt: skip
    """ONE world, one time point of the clock gait ``action`` [36] (env.simulate_action with
    a free number of substeps and an optionally rematerialised step; ``differentiable``: with
    the constraint solver reverse mode can follow, ``solver.forward``, its gradient
    ``solver_gradient``)."""
    targets = env.clock_targets(action, n_substeps, dt).astype(data.qpos.dtype)
    forward = mjx.forward
    if differentiable:
        forward = functools.partial(solver.forward, gradient=solver_gradient)
    step = gradients.step_fn(lambda m, d: physics_lib.step_force_limited(m, d, forward), remat)
    data, _ = physics_lib.run_ctrl(model, data, targets, step=step)
    return data


def physics_steps(
    mode: str, physics: DifferentiablePhysics, options: gradients.GradientOptions, g, t
):
    """MJX steps of ONE hexapod rollout call (``g`` grid points, ``t`` time points)."""
    if gradients.check_mode(mode) == "learned":
        return 0
    extra = mode == "true" and options.true_forward == "accurate"
    return g * t * physics.n_substeps * (2 if extra else 1)


def _cuts(t, horizon: int, options: gradients.GradientOptions):
    """(physics cut, full cut) before time point ``t`` (traced) for segment / truncate."""
    segment_cut = jnp.asarray(False)
    if options.segment is not None:
        segment_cut = (t > 0) & (t % options.segment == 0)
    full_cut = jnp.asarray(False)
    if options.truncate is not None and options.truncate < horizon:
        full_cut = t == horizon - options.truncate
    return segment_cut | full_cut, full_cut


def _sensors(model, data: mjx.Data, dtype) -> jax.Array:
    """ONE world's absolute sensors as the model's states hold them (velocities or not)."""
    return env.sensors(data, model.sensor_velocity).astype(dtype)


def _true_walk(
    model, params, start, omega, horizon: int, physics: DifferentiablePhysics, options, step
):
    """ONE grid point, true mode: (actions [T, 36], states [T, S]) relative to the start.

    The state the proposer reads is the sensors with xy = offset + (xy - anchor): equal to the
    xy relative to the start, but at a cut the physics state and the anchor are stopped while
    the offset (the displacement so far) keeps its gradient (gradients.GradientOptions.segment).
    """
    anchor0 = physics.start_state[:2].astype(start.dtype)

    def body(carry, t):
        data, state, offset, anchor = carry
        physics_cut, full_cut = _cuts(t, horizon, options)
        offset = jnp.where(physics_cut, state[:2], offset)  # the displacement so far
        data = gradients.gate(data, physics_cut)
        sensors = _sensors(model, data, start.dtype)  # no gradient at a cut
        anchor = jnp.where(physics_cut, jax.lax.stop_gradient(sensors[:2]), anchor)
        state = jnp.where(physics_cut, jnp.concatenate([offset, sensors[2:]]), state)
        offset, state = gradients.gate((offset, state), full_cut)
        action = model.nets.proposer.apply(params["proposer"], state, omega)
        data = step(data, action)
        sensors = _sensors(model, data, start.dtype)
        state = jnp.concatenate([offset + sensors[:2] - anchor, sensors[2:]])
        return (data, state, offset, anchor), (action, state)

    carry = (physics.start_data, start, jnp.zeros_like(start[:2]), anchor0)
    _, (actions, states) = jax.lax.scan(body, carry, jnp.arange(horizon))
    return actions, states


def _hybrid_walk(model, params, start, omega, horizon: int, physics: DifferentiablePhysics, step):
    """ONE grid point, hybrid mode: the true states forward, the predictor's Jacobians back."""
    start_state = physics.start_state.astype(start.dtype)
    stop = jax.lax.stop_gradient

    def body(carry, _):
        data, state, raw_sigma = carry
        action = model.nets.proposer.apply(params["proposer"], state, omega)
        data = step(stop(data), stop(action))
        true = env.relative_sensors(_sensors(model, data, start.dtype), start_state)
        predicted, raw_sigma = model.nets.predictor.apply(
            params["predictor"], state, raw_sigma, action
        )
        state = gradients.straight_through(true, predicted)
        return (data, state, raw_sigma), (action, state)

    carry = (physics.start_data, start, jnp.full_like(start, networks.INITIAL_RAW_SIGMA))
    _, (actions, states) = jax.lax.scan(body, carry, None, length=horizon)
    return actions, states


def make_rollout(
    mode: str,
    horizon: int,
    physics: DifferentiablePhysics | None = None,
    options: gradients.GradientOptions | None = None,
) -> types.Rollout:
    """The rollout of ``mode`` over ``horizon`` time points (module docstring); ``physics``
    (:func:`differentiable`) for the true and hybrid modes."""
    options = gradients.GradientOptions() if options is None else options.validate()
    if gradients.check_mode(mode) == "learned":
        return make_learned(horizon)
    if physics is None:
        raise ValueError(f"the {mode} mode needs the physics (dynamics.differentiable)")
    n, dt, remat = physics.n_substeps, physics.dt, options.remat
    accurate = lambda d, a: _time_point(physics.accurate, d, a, n, dt, False, False)
    differentiable_step = gradients.guard_gradient(
        lambda d, a: _time_point(
            physics.differentiable, d, a, n, dt, remat, True, options.solver_gradient
        ),
        options,
    )
    dtype = physics.accurate.body_mass.dtype

    def true_step(data, action):
        value = differentiable_step(data, action.astype(dtype))  # the cast: as the reacher's
        if options.true_forward == "accurate":
            stop = jax.lax.stop_gradient
            value = gradients.straight_through(accurate(stop(data), stop(action)), value)
        return value

    def rollout(model, params, start) -> types.GridRollout:
        if mode == "true":
            one = lambda omega: _true_walk(
                model, params, start, omega, horizon, physics, options, true_step
            )
        else:
            one = lambda omega: _hybrid_walk(model, params, start, omega, horizon, physics,
                                             accurate)  # fmt: skip
        # Grouped on the CPU as the simulator's physics (physics.py's LAPACK note).
        _, states = physics_lib.grouped_vmap(one, physics.world_group)(model.grid)
        final = learner.displacement(states[:, -1], start)
        return types.GridRollout(final, final)

    return rollout
