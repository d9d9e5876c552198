"""The proposer's grid rolled through learned or true (MJX) dynamics: one signature per robot.

A *rollout* runs every grid point's policy from ONE world and returns what the proposer's loss
reads; the loss (``training.proposer_loss``, ``hexapod_training.proposer_loss``) takes it as an
argument, so the dynamics are a value, not a code path:

- reacher: ``rollout(model, params, image, scene) -> outcomes [G, 24]``. The grid's actions are
  the proposer's on the features of ``image`` [24, 24]; ``scene`` (``reacher.Scene``) is where the
  physics runs (the learned rollout ignores it).
- hexapod: ``rollout(model, params, start, horizon) -> (actions [G, T, 36], states [G, T, S],
  raw_sigmas [G, T, S] or None)``, closed loop from the start state [S] (xy = 0) over T =
  ``horizon`` time points; S is the config's ``state_size`` (24 sensors, 30 with the body's
  velocities). ``raw_sigmas`` is None where there is no predicted uncertainty.

``params`` is {'predictor', 'proposer'}. The learned rollouts are ``training.predicted_grid`` and
``hexapod_training.imagine_grid``. Modes (:func:`reacher_rollout`, :func:`hexapod_rollout`):

- ``learned``: forward and backward through the predictor (the paper).
- ``true``: forward and backward through MJX, with the differentiable model copy
  (``opt.iterations = solver_iterations``, ``ls_iterations``): MJX's accurate solver is a
  ``while_loop``, which reverse mode cannot differentiate.
- ``hybrid``: decoupled backpropagation (DMO, Amigo et al., CoRL 2025): the values are the TRUE
  outcomes of the accurate solver, the gradients the predictor's Jacobians at the true states:
  ``next = predicted + stop_gradient(true - predicted)``. For the hexapod this is done at every
  time point, so each step starts from the TRUE state (the predictor is evaluated there too).

The physics (accurate model, differentiable copy, start data) is built once by
:func:`make_reacher_physics` / :func:`make_hexapod_physics` and closed over by the rollout, as the
hexapod simulator's programs close over their model. Numerics of the gradients are the named
:class:`GradientOptions`. The depth image never carries a gradient (``stop_gradient``): ray
gradients are NaN for capsules and the proposer never trains the encoder.
"""

import dataclasses
import math
from collections.abc import Callable
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from mjx_affordance import hexapod_sim, hexapod_training, networks, training
from mjx_affordance.envs import hexapod, physics, reacher
from mjx_affordance.envs import hexapod_constants as HC
from mjx_affordance.envs import reacher_constants as RC

Mode = Literal["learned", "true", "hybrid"]
MODES: tuple[str, ...] = ("learned", "true", "hybrid")
TrueForward = Literal["differentiable", "accurate"]
ReacherRollout = Callable[..., jax.Array]
HexapodRollout = Callable[..., tuple]


@dataclasses.dataclass(frozen=True)
class GradientOptions:
    """How gradients flow through MJX (static structure: changing a field retraces).

    Attributes:
      solver_iterations: ``opt.iterations`` of the differentiable model copy. Must be 1: with more,
        MJX's solver is a ``while_loop``, which reverse mode cannot differentiate.
      ls_iterations: its line-search steps (MJCFs: 8); fewer make the backward pass cheaper.
      float64: run the physics in float64 (outputs come back in the networks' dtype). Needs
        ``jax_enable_x64``; analytical gradients of long rollouts are much better in float64
        (MJX APG tutorial, brax APG's ``use_float64``).
      clip_norm: clip each world's cotangent to this global norm at every physics call (one
        reach, one hexapod time point) on its way back; None: off. The optimizer clips the
        parameter gradient as well (the run's ``grad_clip``).
      nan_to_zero: replace non-finite cotangents of a physics call by 0 (per world): gradients
        through contacts can be NaN (google-deepmind/mujoco#2237); the other worlds still count.
        A call whose own outputs are non-finite (a blow-up) passes NaN back instead, so that
        the update is skipped (``optax.apply_if_finite`` in the ablation).
      segment: hexapod, true mode: time points per backpropagation segment, or None (one segment).
        The physics state is ``stop_gradient``-ed at segment boundaries; the displacement made in
        each segment keeps its gradient, so every segment's actions learn from their own
        displacement and the proposer still sees the full closed loop.
      truncate: hexapod, true mode: only the last ``truncate`` time points get gradients (the
        state before them, displacement included, is ``stop_gradient``-ed); None: all.
      remat: ``jax.checkpoint`` every physics step: the backward pass stores one ``mjx.Data``
        per step instead of every intermediate (memory), at the price of a second forward.
      true_forward: the true mode's values: "differentiable" (the model copy it differentiates)
        or "accurate" (the MJCF's solver; gradients still from the copy at the same inputs, as a
        straight-through estimate: one more forward per step, and each hexapod time point starts
        from the accurate state).
    """

    solver_iterations: int = 1
    ls_iterations: int = 4
    float64: bool = False
    clip_norm: float | None = None
    nan_to_zero: bool = True
    segment: int | None = None
    truncate: int | None = None
    remat: bool = True
    true_forward: TrueForward = "differentiable"

    def validate(self) -> "GradientOptions":
        """Raises ValueError naming the first bad field."""
        if self.solver_iterations != 1:
            raise ValueError(
                f"solver_iterations must be 1 (reverse mode cannot differentiate MJX's solver "
                f"while_loop), got {self.solver_iterations}"
            )
        if not isinstance(self.ls_iterations, int) or self.ls_iterations < 1:
            raise ValueError(f"ls_iterations must be an integer >= 1, got {self.ls_iterations}")
        if self.clip_norm is not None and not 0 < self.clip_norm < math.inf:
            raise ValueError(f"clip_norm must be > 0 and finite, or None, got {self.clip_norm}")
        for name in ("segment", "truncate"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise ValueError(f"{name} must be an integer >= 1 or None, got {value!r}")
        if self.true_forward not in ("differentiable", "accurate"):
            raise ValueError(
                f"true_forward must be differentiable or accurate, got {self.true_forward!r}"
            )
        if self.float64 and not jax.config.jax_enable_x64:
            raise ValueError(
                "float64 physics needs jax_enable_x64 (jax.config.update('jax_enable_x64', True) "
                "before any computation, or `mjx-affordance ablate --float64`)"
            )
        return self

    @property
    def dtype(self):
        return jnp.float64 if self.float64 else jnp.float32


def check_mode(mode: str) -> str:
    """The mode, or ValueError naming the allowed ones."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; allowed: {', '.join(MODES)}")
    return mode


# ---- physics ------------------------------------------------------------------------------------


def _cast(tree, dtype):
    """Floating leaves of ``tree`` in ``dtype`` (ints and bools unchanged)."""
    cast = lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x
    return jax.tree.map(cast, tree)


def differentiable_copy(model: mjx.Model, options: GradientOptions) -> mjx.Model:
    """``model`` with the solver settings reverse mode can differentiate."""
    opt = model.opt.replace(
        iterations=options.solver_iterations, ls_iterations=options.ls_iterations
    )
    return model.replace(opt=opt)


class ReacherPhysics(NamedTuple):
    """The arm's two MJX models (accurate for values, differentiable for gradients)."""

    accurate: mjx.Model
    differentiable: mjx.Model
    n_substeps: int  # steps per reach (the action is held this long)


class HexapodPhysics(NamedTuple):
    """The walker's two MJX models, the start state and the clock's timestep."""

    accurate: mjx.Model
    differentiable: mjx.Model
    start_data: mjx.Data  # ONE world, absolute
    start_state: jax.Array  # [S] its sensors, absolute (S = 24, or 30 with velocities)
    n_substeps: int  # steps per time point
    dt: float  # the models' timestep, s (static: the clock's phases are constants)
    world_group: int | None  # on the CPU, worlds stepped at once (hexapod_sim's LAPACK note)


def make_reacher_physics(
    options: GradientOptions,
    mj_model: mujoco.MjModel | None = None,
    n_substeps: int = RC.N_SUBSTEPS,
) -> ReacherPhysics:
    """The arm's models for ``options`` (default: arm.xml, ``N_SUBSTEPS`` steps per reach).

    ``n_substeps`` below one action's length is for cheap gradient tests only: the servos do not
    settle.
    """
    options.validate()
    model = _cast(mjx.put_model(reacher.load_mj_model() if mj_model is None else mj_model),
                  options.dtype)  # fmt: skip
    return ReacherPhysics(model, differentiable_copy(model, options), n_substeps)


def make_hexapod_physics(
    options: GradientOptions,
    start_data: mjx.Data,
    mj_model: mujoco.MjModel | None = None,
    n_substeps: int = HC.N_SUBSTEPS,
    velocity: bool = False,
) -> HexapodPhysics:
    """The walker's models for ``options`` from ``start_data`` (e.g. the simulator's settled one).

    ``n_substeps`` below ``ACTION_DURATION / timestep`` runs the first part of every time point
    (the clock keeps the model's timestep): for cheap gradient tests only. ``velocity``: the
    sensors hold the body's velocities (HexapodConfig.sensor_velocity).
    """
    options.validate()
    mj_model = hexapod.load_mj_model() if mj_model is None else mj_model
    model = _cast(mjx.put_model(mj_model), options.dtype)
    start_data = _cast(start_data, options.dtype)
    group = None
    if jax.default_backend() == "cpu":
        group = hexapod_sim._serial_lapack_worlds(mj_model.nv)  # the simulator's CPU rule
    return HexapodPhysics(
        accurate=model,
        differentiable=differentiable_copy(model, options),
        start_data=start_data,
        start_state=hexapod.sensors(start_data, velocity),
        n_substeps=n_substeps,
        dt=float(mj_model.opt.timestep),
        world_group=group,
    )


def _float_leaf(x) -> bool:
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.inexact)


def _clean_cotangent(cotangent, options: GradientOptions):
    """NaN/Inf -> 0 and global-norm clipping of one world's cotangent (options)."""
    if options.nan_to_zero:
        cotangent = jax.tree.map(
            lambda g: jnp.where(jnp.isfinite(g), g, 0.0) if _float_leaf(g) else g, cotangent
        )
    if options.clip_norm is not None:
        floats = [g for g in jax.tree.leaves(cotangent) if _float_leaf(g)]
        norm = jnp.sqrt(sum(jnp.sum(jnp.square(g)) for g in floats))
        scale = jnp.minimum(1.0, options.clip_norm / jnp.maximum(norm, 1e-12))
        cotangent = jax.tree.map(
            lambda g: (g * scale).astype(g.dtype) if _float_leaf(g) else g, cotangent
        )
    return cotangent


def guard_gradient(fn: Callable, options: GradientOptions) -> Callable:
    """``fn`` with its cotangents cleaned on the way back (nan_to_zero, clip_norm).

    ``fn`` takes and returns pytrees of arrays; the values are unchanged. Written for ONE world:
    under ``vmap`` every world's cotangent is cleaned on its own.
    """
    if not options.nan_to_zero and options.clip_norm is None:
        return fn

    @jax.custom_vjp
    def guarded(*args):
        return fn(*args)

    def forward(*args):
        out, vjp = jax.vjp(fn, *args)  # the vjp closure is a pytree: a residual
        finite = jnp.all(jnp.asarray([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(out)
                                      if _float_leaf(x)]))  # fmt: skip
        return out, (vjp, finite)

    def backward(residuals, cotangent):
        vjp, finite = residuals
        cleaned = _clean_cotangent(vjp(cotangent), options)
        # A call that blew up (non-finite outputs) passes NaN back: the update is then not
        # finite, and the ablation's optimizer skips it rather than step on a broken value.
        poison = lambda g: jnp.where(finite, g, jnp.nan).astype(g.dtype) if _float_leaf(g) else g
        return jax.tree.map(poison, cleaned)

    guarded.defvjp(forward, backward)
    return guarded


def _straight_through(values, gradient_path):
    """``values`` forward, the gradient of ``gradient_path`` backward (float leaves)."""

    def merge(v, g):
        if not _float_leaf(g):
            return v
        return g + jax.lax.stop_gradient(v.astype(g.dtype) - g)

    return jax.tree.map(merge, values, gradient_path)


def _step_fn(step: Callable, remat: bool) -> Callable:
    # prevent_cse=False: inside a scan CSE cannot merge the recomputation (jax.checkpoint docs).
    return jax.checkpoint(step, prevent_cse=False) if remat else step


# ---- reacher ------------------------------------------------------------------------------------


def _reach(model: mjx.Model, scene: reacher.Scene, action, n_substeps: int, remat: bool):
    """ONE world: the outcome [24] of holding ``action`` [8] from rest in ``scene``."""
    data = _cast(mjx.make_data(model), model.body_mass.dtype)
    data = data.replace(mocap_pos=scene.mocap_pos.astype(data.mocap_pos.dtype))
    data = mjx.kinematics(model, data)
    data = data.replace(ctrl=jnp.clip(action, -1.0, 1.0).astype(data.qpos.dtype))
    step = _step_fn(mjx.step, remat)
    data, _ = jax.lax.scan(lambda d, _: (step(model, d), None), data, None, length=n_substeps)
    return reacher.outcome(data).astype(action.dtype)


def reacher_physics_steps(mode: str, physics: ReacherPhysics, options: GradientOptions, g: int):
    """MJX steps of ONE reacher rollout call (one scene, ``g`` grid points)."""
    if check_mode(mode) == "learned":
        return 0
    extra = mode == "true" and options.true_forward == "accurate"
    return g * physics.n_substeps * (2 if extra else 1)


def reacher_rollout(
    mode: str, physics: ReacherPhysics | None = None, options: GradientOptions | None = None
) -> ReacherRollout:
    """The reacher rollout of ``mode`` (module docstring): ``(model, params, image, scene) ->
    outcomes [G, 24]``. ``physics`` is needed by the true and hybrid modes."""
    options = GradientOptions() if options is None else options.validate()
    if check_mode(mode) == "learned":
        return training.learned_rollout
    if physics is None:
        raise ValueError(f"the {mode} mode needs the physics (make_reacher_physics)")
    n, remat = physics.n_substeps, options.remat
    accurate = lambda s, a: _reach(physics.accurate, s, a, n, remat=False)
    differentiable = guard_gradient(
        lambda s, a: _reach(physics.differentiable, s, a, n, remat), options
    )
    stop = jax.lax.stop_gradient

    dtype = physics.accurate.body_mass.dtype

    def true_outcome(scene, action):
        scene = stop(scene)
        # In the physics' dtype before the guard: a float64 cotangent is cleaned and clipped
        # before it is cast to the networks' float32 (where it could overflow).
        value = differentiable(scene, action.astype(dtype)).astype(action.dtype)
        if options.true_forward == "accurate":
            value = _straight_through(accurate(scene, stop(action)), value)
        return value

    def rollout(model, params, image, scene):
        image = stop(image)
        actions = training.propose_grid(model, params, image)
        if mode == "true":
            return jax.vmap(true_outcome, in_axes=(None, 0))(scene, actions)
        true = jax.vmap(accurate, in_axes=(None, 0))(stop(scene), stop(actions))
        predicted = jax.vmap(training.predict, in_axes=(None, None, None, 0))(
            model, params["predictor"], image, actions
        )
        return _straight_through(true, predicted)

    return rollout


# ---- hexapod ------------------------------------------------------------------------------------


def _time_point(model: mjx.Model, data: mjx.Data, action, n_substeps: int, dt: float, remat):
    """ONE world, one time point of the clock gait ``action`` [36] (hexapod.simulate_action with
    a free number of substeps and an optionally rematerialised step)."""
    targets = hexapod.clock_targets(action, n_substeps, dt).astype(data.qpos.dtype)
    step = _step_fn(physics.step_force_limited, remat)
    data, _ = physics.run_ctrl(model, data, targets, step=step)
    return data


def hexapod_physics_steps(mode: str, physics: HexapodPhysics, options: GradientOptions, g, t):
    """MJX steps of ONE hexapod rollout call (``g`` grid points, ``t`` time points)."""
    if check_mode(mode) == "learned":
        return 0
    extra = mode == "true" and options.true_forward == "accurate"
    return g * t * physics.n_substeps * (2 if extra else 1)


def _gate(tree, cut):
    """``tree`` with its gradient stopped where ``cut`` ([] bool, traced) is True."""
    stop = lambda x: jnp.where(cut, jax.lax.stop_gradient(x), x) if _float_leaf(x) else x
    return jax.tree.map(stop, tree)


def _cuts(t, horizon: int, options: GradientOptions):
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
    return hexapod.sensors(data, model.sensor_velocity).astype(dtype)


def _true_walk(model, params, start, omega, horizon: int, physics: HexapodPhysics, options, step):
    """ONE grid point, true mode: (actions [T, 36], states [T, S]) relative to the start.

    The state the proposer reads is the sensors with xy = offset + (xy - anchor): equal to the
    xy relative to the start, but at a cut the physics state and the anchor are stopped while
    the offset (the displacement so far) keeps its gradient (GradientOptions.segment).
    """
    anchor0 = physics.start_state[:2].astype(start.dtype)

    def body(carry, t):
        data, state, offset, anchor = carry
        physics_cut, full_cut = _cuts(t, horizon, options)
        offset = jnp.where(physics_cut, state[:2], offset)  # the displacement so far
        data = _gate(data, physics_cut)
        sensors = _sensors(model, data, start.dtype)  # no gradient at a cut
        anchor = jnp.where(physics_cut, jax.lax.stop_gradient(sensors[:2]), anchor)
        state = jnp.where(physics_cut, jnp.concatenate([offset, sensors[2:]]), state)
        offset, state = _gate((offset, state), full_cut)
        action = model.nets.proposer.apply(params["proposer"], state, omega)
        data = step(data, action)
        sensors = _sensors(model, data, start.dtype)
        state = jnp.concatenate([offset + sensors[:2] - anchor, sensors[2:]])
        return (data, state, offset, anchor), (action, state)

    carry = (physics.start_data, start, jnp.zeros_like(start[:2]), anchor0)
    _, (actions, states) = jax.lax.scan(body, carry, jnp.arange(horizon))
    return actions, states


def _hybrid_walk(model, params, start, omega, horizon: int, physics: HexapodPhysics, step):
    """ONE grid point, hybrid mode: the true states forward, the predictor's Jacobians back."""
    start_state = physics.start_state.astype(start.dtype)
    stop = jax.lax.stop_gradient

    def body(carry, _):
        data, state, raw_sigma = carry
        action = model.nets.proposer.apply(params["proposer"], state, omega)
        data = step(stop(data), stop(action))
        true = hexapod.relative_sensors(_sensors(model, data, start.dtype), start_state)
        predicted, raw_sigma = model.nets.predictor.apply(
            params["predictor"], state, raw_sigma, action
        )
        state = _straight_through(true, predicted)
        return (data, state, raw_sigma), (action, state)

    carry = (physics.start_data, start, jnp.full_like(start, networks.INITIAL_RAW_SIGMA))
    _, (actions, states) = jax.lax.scan(body, carry, None, length=horizon)
    return actions, states


def hexapod_rollout(
    mode: str, physics: HexapodPhysics | None = None, options: GradientOptions | None = None
) -> HexapodRollout:
    """The hexapod rollout of ``mode`` (module docstring): ``(model, params, start, horizon) ->
    (actions [G, T, 36], states [G, T, S], raw_sigmas [G, T, S] or None)``.

    ``start`` [S] is the start relative to itself (xy = 0), as ``hexapod_training`` uses it; the
    MJX modes start the physics from ``physics.start_data`` (its sensors must be ``start``'s up
    to xy). Raw sigmas come only from the learned mode (the uncertainty regulariser penalises
    imagined outcomes; the true and hybrid outcomes are the simulator's).
    """
    options = GradientOptions() if options is None else options.validate()
    if check_mode(mode) == "learned":
        return hexapod_training.imagine_grid
    if physics is None:
        raise ValueError(f"the {mode} mode needs the physics (make_hexapod_physics)")
    n, dt, remat = physics.n_substeps, physics.dt, options.remat
    accurate = lambda d, a: _time_point(physics.accurate, d, a, n, dt, remat=False)
    differentiable = guard_gradient(
        lambda d, a: _time_point(physics.differentiable, d, a, n, dt, remat), options
    )

    dtype = physics.accurate.body_mass.dtype

    def true_step(data, action):
        value = differentiable(data, action.astype(dtype))  # the cast: as the reacher's
        if options.true_forward == "accurate":
            stop = jax.lax.stop_gradient
            value = _straight_through(accurate(stop(data), stop(action)), value)
        return value

    def rollout(model, params, start, horizon: int):
        if mode == "true":
            one = lambda omega: _true_walk(
                model, params, start, omega, horizon, physics, options, true_step
            )
        else:
            one = lambda omega: _hybrid_walk(model, params, start, omega, horizon, physics,
                                             accurate)  # fmt: skip
        # Grouped on the CPU as the simulator's physics (hexapod_sim's LAPACK note).
        actions, states = hexapod_sim._grouped_vmap(one, physics.world_group)(model.grid)
        return actions, states, None

    return rollout
