"""Stepping helpers shared by both robots: ``lax.scan`` loops over ``mjx.step``."""

from collections.abc import Callable

import jax
import numpy as np
from mujoco import mjx


def hold_ctrl(
    model: mjx.Model,
    data: mjx.Data,
    ctrl: jax.Array,
    n_steps: int,
    record: Callable[[mjx.Data], jax.Array] | None = None,
) -> tuple[mjx.Data, jax.Array | None]:
    """Steps ``n_steps`` times with the constant servo targets ``ctrl`` [nu]."""

    def body(d, _):
        d = mjx.step(model, d)
        return d, (record(d) if record is not None else None)

    return jax.lax.scan(body, data.replace(ctrl=ctrl), None, length=n_steps)


def step_force_limited(model: mjx.Model, data: mjx.Data) -> mjx.Data:
    """One ``mjx.step`` (implicitfast) that treats force-clamped actuators as C MuJoCo does.

    The implicitfast integrator folds an actuator's velocity gain (a position servo's ``kv``) into
    the implicit mass matrix. C MuJoCo leaves out actuators whose force is clamped by their
    ``forcerange``, since their force no longer depends on the velocity. MJX 3.17 keeps them. A
    saturated servo then acts as if its joint were heavier by ``timestep * kv``, and MJX drifts
    away from C MuJoCo (and from the physics) whenever servos saturate. This step runs
    ``mjx.forward``, zeroes the velocity gains of the clamped actuators and integrates with
    ``mjx.implicit``, which reproduces C MuJoCo's rule (checked in tests/test_hexapod.py).

    Raises:
      ValueError: the model does not use the implicitfast integrator.
    """
    if model.opt.integrator != mjx.IntegratorType.IMPLICITFAST:
        raise ValueError(
            f"step_force_limited needs integrator implicitfast, got {model.opt.integrator}"
        )
    data = mjx.forward(model, data)
    force = data.actuator_force
    low, high = model.actuator_forcerange[:, 0], model.actuator_forcerange[:, 1]
    clamped = np.asarray(model.actuator_forcelimited, bool) & ((force <= low) | (force >= high))
    free = 1.0 - clamped.astype(force.dtype)
    implicit_model = model.replace(
        actuator_gainprm=model.actuator_gainprm.at[:, 2].multiply(free),
        actuator_biasprm=model.actuator_biasprm.at[:, 2].multiply(free),
    )
    # Only the velocity derivative reads the replaced gains: forces were computed above.
    return mjx.implicit(implicit_model, data)


def run_ctrl(
    model: mjx.Model,
    data: mjx.Data,
    ctrls: jax.Array,
    record: Callable[[mjx.Data], jax.Array] | None = None,
    step: Callable[[mjx.Model, mjx.Data], mjx.Data] = mjx.step,
) -> tuple[mjx.Data, jax.Array | None]:
    """Steps once per row of ``ctrls`` [n, nu] (servo targets), recording after each step.

    Args:
      record: optional function of the data after each step; its outputs are stacked.
      step: the physics step, ``mjx.step`` or :func:`step_force_limited`.

    Returns:
      The final data and the stacked records ([n, ...]) or None.
    """

    def body(d, ctrl):
        d = step(model, d.replace(ctrl=ctrl))
        return d, (record(d) if record is not None else None)

    return jax.lax.scan(body, data, ctrls)
