"""MJX's forward dynamics with a constraint solver that reverse mode can differentiate.

MJX 3.17's ``solver.solve`` runs ONE Newton/CG iteration when ``opt.iterations == 1`` and a
``lax.while_loop`` otherwise, which reverse mode cannot differentiate. With one iteration the
solver does not converge on stiff contacts: the arm's servos (kp up to 44 800) push a capsule
1-3 units into an obstacle within 11-95 steps and the state blows up
(``results/true-gradients-cpu/``). :func:`solve` runs the same iterations (MJX's own body,
convergence test and warmstart) as a ``lax.scan`` of ``opt.iterations`` steps that turn into
no-ops once converged: MJX's ``_while_loop_scan``, which its line search already uses. Its values
are the accurate solver's and reverse mode follows them (``gradient="unrolled"``).

:func:`solve_implicit` (``gradient="implicit"``) instead takes the values of MJX's own solver (its
``while_loop``, under ``stop_gradient``) and its gradients from the implicit function theorem at
the solution: the constraint solver minimises a convex cost over ``qacc``, so at the optimum
``grad(qacc*, inputs) = 0`` and ``d qacc* / d inputs = -H^-1 d grad / d inputs``, with ``H`` the
Newton Hessian (``M + J^T D J`` over the active constraints). Differentiating the iterations
instead also differentiates the line search and the active-set changes between them.

Built on MJX's private solver functions (``mujoco.mjx._src.solver``), pinned with mujoco-mjx;
``tests/test_solver.py`` checks :func:`step` against ``mjx.step``.
"""

from typing import Literal

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx
from mujoco.mjx._src import math as mjx_math
from mujoco.mjx._src import sensor as mjx_sensor
from mujoco.mjx._src import solver as mjx_solver

SolverGradient = Literal["unrolled", "implicit"]
SOLVER_GRADIENTS: tuple[str, ...] = ("unrolled", "implicit")


def solve(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """``mujoco.mjx._src.solver.solve`` with its ``while_loop`` as a differentiable scan."""
    s = mjx_solver

    def cond(ctx) -> jax.Array:
        improvement = s._rescale(m, d, ctx.prev_cost - ctx.cost)
        gradient = s._rescale(m, d, mjx_math.norm(ctx.grad))
        done = ctx.solver_niter >= m.opt.iterations
        done |= improvement < m.opt.tolerance
        done |= gradient < m.opt.tolerance
        return ~done

    def body(ctx):
        ctx = s._linesearch(m, d, ctx)
        prev_grad, prev_mgrad = ctx.grad, ctx.Mgrad
        ctx = s._update_constraint(m, d, ctx)
        ctx = s._update_gradient(m, d, ctx)
        if m.opt.solver == mjx.SolverType.NEWTON:
            search = -ctx.Mgrad
        else:  # Polak-Ribiere
            beta = jnp.dot(ctx.grad, ctx.Mgrad - prev_mgrad)
            beta = beta / jnp.maximum(mujoco.mjMINVAL, jnp.dot(prev_grad, prev_mgrad))
            search = -ctx.Mgrad + jnp.maximum(0, beta) * ctx.search
        return ctx.replace(search=search, solver_niter=ctx.solver_niter + 1)

    qacc = d.qacc_smooth
    if not m.opt.disableflags & mjx.DisableBit.WARMSTART:
        warm = s.Context.create(m, d.replace(qacc=d.qacc_warmstart), grad=False)
        smooth = s.Context.create(m, d.replace(qacc=d.qacc_smooth), grad=False)
        qacc = jnp.where(warm.cost < smooth.cost, d.qacc_warmstart, d.qacc_smooth)
    d = d.replace(qacc=qacc)
    ctx = s.Context.create(m, d)
    if m.opt.iterations == 1:  # MJX's own rule: one iteration, unconditionally
        ctx = body(ctx)
    else:
        ctx = s._while_loop_scan(cond, body, ctx, m.opt.iterations)
    return d.tree_replace(
        {"qfrc_constraint": ctx.qfrc_constraint, "qacc": ctx.qacc, "_impl.efc_force": ctx.efc_force}
    )


def solve_implicit(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """MJX's ``solve`` (its values) with implicit-function gradients (module docstring); needs
    the Newton solver (the MJCFs' default), whose ``Mgrad`` is ``H^-1 grad``."""
    if m.opt.solver != mjx.SolverType.NEWTON:
        raise ValueError(f"implicit solver gradients need the Newton solver, got {m.opt.solver}")
    stop = jax.lax.stop_gradient
    qacc_star = stop(mjx_solver.solve(m, stop(d)).qacc)
    # At the solution grad ~ 0: qacc keeps its value and gets -d(H^-1 grad) = -H^-1 d grad (the
    # H-derivative term is multiplied by grad ~ 0).
    ctx = mjx_solver.Context.create(m, d.replace(qacc=qacc_star))
    qacc = qacc_star - (ctx.Mgrad - stop(ctx.Mgrad))
    out = mjx_solver.Context.create(m, d.replace(qacc=qacc), grad=False)
    return d.tree_replace(
        {"qfrc_constraint": out.qfrc_constraint, "qacc": qacc, "_impl.efc_force": out.efc_force}
    )


def forward(m: mjx.Model, d: mjx.Data, gradient: SolverGradient = "unrolled") -> mjx.Data:
    """``mjx.forward`` with :func:`solve` (``gradient="unrolled"``) or :func:`solve_implicit`
    (MJX 3.17's ``forward.forward``, JAX backend)."""
    d = mjx.fwd_position(m, d)
    d = mjx_sensor.sensor_pos(m, d)
    d = mjx.fwd_velocity(m, d)
    d = mjx_sensor.sensor_vel(m, d)
    d = mjx.fwd_actuation(m, d)
    d = mjx.fwd_acceleration(m, d)
    if d._impl.efc_J.size == 0:
        return d.replace(qacc=d.qacc_smooth)
    d = solve_implicit(m, d) if gradient == "implicit" else solve(m, d)
    return mjx_sensor.sensor_acc(m, d)


def step(m: mjx.Model, d: mjx.Data, gradient: SolverGradient = "unrolled") -> mjx.Data:
    """``mjx.step`` with :func:`forward`: the values of ``mjx.step``, differentiable in reverse
    mode for any ``opt.iterations``."""
    d = forward(m, d, gradient)
    if m.opt.integrator == mjx.IntegratorType.EULER:
        return mjx.euler(m, d)
    if m.opt.integrator == mjx.IntegratorType.RK4:
        return mjx.rungekutta4(m, d)
    if m.opt.integrator == mjx.IntegratorType.IMPLICITFAST:
        return mjx.implicit(m, d)
    raise NotImplementedError(f"integrator {m.opt.integrator} not implemented")
