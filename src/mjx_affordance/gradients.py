"""Gradients through MJX: the named options of a differentiable rollout, and its guards.

The proposer trains through the learned predictor, the true physics or both (the *dynamics*:
``learned``, ``true``, ``hybrid``; each robot's ``dynamics.py`` builds the grid rollout of each).
The MJX modes differentiate a model copy whose constraint solver reverse mode can follow
(:func:`differentiable_copy`); the numerics are the :class:`GradientOptions`, never globals:

- ``learned``: forward and backward through the predictor (the paper).
- ``true``: forward and backward through MJX, with the differentiable model copy
  (``opt.iterations = solver_iterations``, ``ls_iterations``) stepped by ``solver.step``:
  MJX's solver is a ``while_loop``, which reverse mode cannot differentiate, so the gradient
  passes the solver by the implicit function theorem at its solution (``solver_gradient``, the
  default) or through its iterations run as a scan (``solver.py``). With ONE iteration (an
  earlier default) the solver does not converge on contacts and the rollouts blow up
  (``results/true-gradients-cpu/``).
- ``hybrid``: decoupled backpropagation (DMO, Amigo et al., CoRL 2025): the values are the TRUE
  outcomes of the accurate solver, the gradients the predictor's Jacobians at the true states:
  ``next = predicted + stop_gradient(true - predicted)`` (:func:`straight_through`).
"""

import dataclasses
import math
from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp
from mujoco import mjx

from mjx_affordance import solver

Mode = Literal["learned", "true", "hybrid"]


MODES: tuple[str, ...] = ("learned", "true", "hybrid")


TrueForward = Literal["differentiable", "accurate"]


@dataclasses.dataclass(frozen=True)
class GradientOptions:
    """How gradients flow through MJX (static structure: changing a field retraces).

    Attributes:
      solver_iterations: ``opt.iterations`` of the differentiable model copy (the MJCFs: 8),
        unrolled as a scan that stops working once the solver has converged (``solver.py``):
        the values are the accurate solver's. 1 is MJX's single unconditional iteration, cheaper
        but unconverged on contacts: the arm penetrates obstacles by 1-3 units and blows up,
        and 4 iterations gave finite gradients of norm up to 5e6 where 8 gave at most 25
        (``results/true-gradients-cpu/``).
      ls_iterations: its line-search steps (the MJCFs: 8).
      solver_gradient: how the gradient passes the constraint solver (``solver.py``):
        "implicit" (the values of MJX's own solver, the gradient from the implicit function
        theorem at its solution) or "unrolled" (through its iterations, line search included).
        On 12 worlds of a trained reacher grid (9 of them pressing into obstacles), float32, the
        implicit Jacobian was within 10 % of float64 finite differences in 11, the unrolled one
        in 8, and up to 7.5x off in the others (``results/true-gradients-cpu/``).
      float64: run the physics in float64 (outputs come back in the networks' dtype). Needs
        ``jax_enable_x64``; analytical gradients of long rollouts are much better in float64
        (MJX APG tutorial, brax APG's ``use_float64``).
      clip_norm: clip each world's cotangent to this global norm at every physics call (one
        reach, one hexapod time point) on its way back; None: off. The optimizer clips the
        parameter gradient as well (the run's ``grad_clip``).
      nan_to_zero: replace non-finite cotangents of a physics call by 0 (per world): gradients
        through contacts can be NaN (google-deepmind/mujoco#2237); the other worlds still count.
        A call whose own outputs are non-finite (a blow-up) passes NaN back instead, so that
        the update is not finite and is skipped (``optax.apply_if_finite``).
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

    solver_iterations: int = 8
    ls_iterations: int = 8
    solver_gradient: solver.SolverGradient = "implicit"
    float64: bool = False
    clip_norm: float | None = None
    nan_to_zero: bool = True
    segment: int | None = None
    truncate: int | None = None
    remat: bool = True
    true_forward: TrueForward = "differentiable"

    def validate(self) -> "GradientOptions":
        """Raises ValueError naming the first bad field."""
        if not isinstance(self.solver_iterations, int) or self.solver_iterations < 1:
            raise ValueError(
                f"solver_iterations must be an integer >= 1, got {self.solver_iterations!r}"
            )
        if not isinstance(self.ls_iterations, int) or self.ls_iterations < 1:
            raise ValueError(f"ls_iterations must be an integer >= 1, got {self.ls_iterations}")
        if self.solver_gradient not in solver.SOLVER_GRADIENTS:
            raise ValueError(
                f"solver_gradient must be one of {', '.join(solver.SOLVER_GRADIENTS)}, got "
                f"{self.solver_gradient!r}"
            )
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
                "before any computation, or `mjx-affordance train/ablate --float64`)"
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


def differentiable_copy(model: mjx.Model, options: GradientOptions) -> mjx.Model:
    """``model`` with the solver settings reverse mode can differentiate."""
    opt = model.opt.replace(
        iterations=options.solver_iterations, ls_iterations=options.ls_iterations
    )
    return model.replace(opt=opt)


def float_leaf(x) -> bool:
    return hasattr(x, "dtype") and jnp.issubdtype(x.dtype, jnp.inexact)


def _clean_cotangent(cotangent, options: GradientOptions):
    """NaN/Inf -> 0 and global-norm clipping of one world's cotangent (options)."""
    if options.nan_to_zero:
        cotangent = jax.tree.map(
            lambda g: jnp.where(jnp.isfinite(g), g, 0.0) if float_leaf(g) else g, cotangent
        )
    if options.clip_norm is not None:
        floats = [g for g in jax.tree.leaves(cotangent) if float_leaf(g)]
        norm = jnp.sqrt(sum(jnp.sum(jnp.square(g)) for g in floats))
        scale = jnp.minimum(1.0, options.clip_norm / jnp.maximum(norm, 1e-12))
        cotangent = jax.tree.map(
            lambda g: (g * scale).astype(g.dtype) if float_leaf(g) else g, cotangent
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
                                      if float_leaf(x)]))  # fmt: skip
        return out, (vjp, finite)

    def backward(residuals, cotangent):
        vjp, finite = residuals
        cleaned = _clean_cotangent(vjp(cotangent), options)
        # A call that blew up (non-finite outputs) passes NaN back: the update is then not
        # finite, and the ablation's optimizer skips it rather than step on a broken value.
        poison = lambda g: jnp.where(finite, g, jnp.nan).astype(g.dtype) if float_leaf(g) else g
        return jax.tree.map(poison, cleaned)

    guarded.defvjp(forward, backward)
    return guarded


def straight_through(values, gradient_path):
    """``values`` forward, the gradient of ``gradient_path`` backward (float leaves)."""

    def merge(v, g):
        if not float_leaf(g):
            return v
        return g + jax.lax.stop_gradient(v.astype(g.dtype) - g)

    return jax.tree.map(merge, values, gradient_path)


def step_fn(step: Callable, remat: bool) -> Callable:
    # prevent_cse=False: inside a scan CSE cannot merge the recomputation (jax.checkpoint docs).
    return jax.checkpoint(step, prevent_cse=False) if remat else step


def gate(tree, cut):
    """``tree`` with its gradient stopped where ``cut`` ([] bool, traced) is True."""
    stop = lambda x: jnp.where(cut, jax.lax.stop_gradient(x), x) if float_leaf(x) else x
    return jax.tree.map(stop, tree)
