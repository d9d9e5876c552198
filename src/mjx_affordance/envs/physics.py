"""Stepping helpers shared by both robots: ``lax.scan`` loops over ``mjx.step``."""

from collections.abc import Callable

import jax
from mujoco import mjx


def run_ctrl(
    model: mjx.Model,
    data: mjx.Data,
    ctrls: jax.Array,
    record: Callable[[mjx.Data], jax.Array] | None = None,
) -> tuple[mjx.Data, jax.Array | None]:
    """Steps once per row of ``ctrls`` [n, nu] (servo targets), recording after each step.

    Args:
      record: optional function of the data after each step; its outputs are stacked.

    Returns:
      The final data and the stacked records ([n, ...]) or None.
    """

    def body(d, ctrl):
        d = mjx.step(model, d.replace(ctrl=ctrl))
        return d, (record(d) if record is not None else None)

    return jax.lax.scan(body, data, ctrls)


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
