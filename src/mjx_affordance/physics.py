"""Physics plumbing shared by every robot: MJCF loading, ``lax.scan`` loops over ``mjx.step``,
the force-limited step, the simulator backend rule and C MuJoCo's threaded rollout.

Backends: ``"mjx"`` (MJX, jit-compiled, the GPU path) and ``"mujoco"`` (C MuJoCo's multithreaded
``mujoco.rollout`` on the host, float64; several times MJX's throughput on a CPU, with no physics
to compile); ``"auto"`` is C MuJoCo on a CPU and MJX elsewhere (:func:`resolve_backend`). Each
robot's ``sim.py`` builds its simulator on these.

The MJCF files of the package's own robots are in the top-level ``assets/`` folder, installed as
the ``mjx_affordance.assets`` package data (:func:`load_mj_model`).
"""

import functools
import importlib.resources
import os
import pathlib
from collections.abc import Callable
from typing import Literal

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco import rollout as mj_rollout

Backend = Literal["mjx", "mujoco"]
BACKENDS = ("auto", "mjx", "mujoco")


def asset_path(xml_name: str):
    """The installed path of a packaged MJCF (``arm.xml``, ``hexapod.xml``).

    Raises:
      FileNotFoundError: the name is not one of the packaged assets.
    """
    try:
        folder = importlib.resources.files("mjx_affordance.assets")
    except ModuleNotFoundError:  # a source checkout on the path (PYTHONPATH=src), not installed
        folder = pathlib.Path(__file__).resolve().parents[2] / "assets"
    path = folder / xml_name
    if not path.is_file():
        known = sorted(p.name for p in folder.iterdir() if p.name.endswith(".xml"))
        raise FileNotFoundError(f"no packaged MJCF named {xml_name!r}; known: {known}")
    return path


@functools.cache
def load_mj_model(xml_name: str) -> mujoco.MjModel:
    """Loads a packaged MJCF (:func:`asset_path`) as a C MuJoCo model (cached).

    Raises:
      FileNotFoundError: the name is not one of the packaged assets.
      ValueError: MuJoCo cannot compile the file.
    """
    return load_mj_model_from_path(str(asset_path(xml_name)))


def load_mj_model_from_path(path: str) -> mujoco.MjModel:
    """Compiles an MJCF file, turning MuJoCo's errors into a ValueError that names the file."""
    try:
        return mujoco.MjModel.from_xml_path(path)
    except ValueError as err:  # mujoco raises ValueError with the parser's message
        raise ValueError(f"cannot compile MJCF {path}: {err}") from err


def resolve_backend(backend: str) -> Backend:
    """``"auto"`` is ``"mujoco"`` on a CPU (C MuJoCo is faster there), else ``"mjx"``."""
    if backend == "auto":
        return "mujoco" if jax.default_backend() == "cpu" else "mjx"
    if backend not in ("mjx", "mujoco"):
        raise ValueError(f"sim_backend must be one of auto, mjx, mujoco; got {backend!r}")
    return backend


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


def step_force_limited(
    model: mjx.Model, data: mjx.Data, forward: Callable = mjx.forward
) -> mjx.Data:
    """One ``mjx.step`` (implicitfast) that treats force-clamped actuators as C MuJoCo does.

    The implicitfast integrator folds an actuator's velocity gain (a position servo's ``kv``) into
    the implicit mass matrix. C MuJoCo leaves out actuators whose force is clamped by their
    ``forcerange``, since their force no longer depends on the velocity. MJX 3.17 keeps them. A
    saturated servo then acts as if its joint were heavier by ``timestep * kv``, and MJX drifts
    away from C MuJoCo (and from the physics) whenever servos saturate. This step runs
    ``mjx.forward``, zeroes the velocity gains of the clamped actuators and integrates with
    ``mjx.implicit``, which reproduces C MuJoCo's rule (checked in
    tests/robots/hexapod/test_env.py).

    Args:
      forward: ``mjx.forward``, or ``solver.forward`` (differentiable for any solver iterations).

    Raises:
      ValueError: the model does not use the implicitfast integrator.
    """
    if model.opt.integrator != mjx.IntegratorType.IMPLICITFAST:
        raise ValueError(
            f"step_force_limited needs integrator implicitfast, got {model.opt.integrator}"
        )
    data = forward(model, data)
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


# jaxlib 0.10's CPU LAPACK kernels (jaxlib/cpu/lapack_kernels.cc: GetLapackBatchChunkSize,
# ParallelBatchMap) split a batched factorisation into pieces on XLA's intra-op thread pool once
# batch * n^3 / 3 >= 2e5 flops, and block the calling pool thread until the pieces are done. Each
# MJX step of the hexapod runs two batched nv x nv Cholesky factorisations (lapack_spotrf_ffi)
# that do not depend on each other (e.g. implicitfast's M - dt D and the constraint solver's), so
# XLA's thunk executor may run them at the same time: on a 2-thread pool both threads then wait
# for pieces that no free thread is left to run. Measured on a 2-core CPU, jaxlib 0.10.2, one
# plain vmap over 100 worlds: 3 of 4 fresh processes hung (gdb: both tf_XLAEigen threads in
# lapack_spotrf_ffi -> ParallelBatchMap -> BlockingCounter::Wait). Below the threshold the kernel
# runs the whole batch on the calling thread, so on the CPU the physics program steps groups of at
# most serial_lapack_worlds(nv) worlds (43 for nv = 24) one after another (lax.map over vmapped
# groups; as fast as one vmap on 2 cores, measured) and never takes the parallel path; XLA's own
# kernels keep both threads.
_LAPACK_PARALLEL_FLOPS = 200_000


def serial_lapack_worlds(nv: int) -> int:
    """Most worlds whose batched nv x nv Cholesky jaxlib's CPU kernel runs on one thread."""
    return max(1, (_LAPACK_PARALLEL_FLOPS - 1) // max(1, nv**3 // 3))


def grouped_vmap(fn, group: int | None):
    """``jax.vmap(fn)`` over W worlds, or over groups of ``group`` worlds one after another.

    The groups are padded with copies of world 0 (at most ceil(W / group) - 1 extra worlds) and
    the padding is cut from the results.
    """
    batched = jax.vmap(fn)

    def run(*args):
        worlds = jax.tree.leaves(args)[0].shape[0]
        if group is None or worlds <= group:
            return batched(*args)
        n_groups = -(-worlds // group)
        size = -(-worlds // n_groups)  # even groups: less padding than groups of `group`
        pad = n_groups * size - worlds

        def split(x):
            x = jnp.concatenate([x, jnp.repeat(x[:1], pad, axis=0)]) if pad else x
            return x.reshape(n_groups, size, *x.shape[1:])

        out = jax.lax.map(lambda a: batched(*a), jax.tree.map(split, args))
        return jax.tree.map(lambda x: x.reshape(n_groups * size, *x.shape[2:])[:worlds], out)

    return run


def cpu_world_group(nv: int) -> int | None:
    """Worlds a physics program steps at once: on the CPU the LAPACK rule above, else all."""
    return serial_lapack_worlds(nv) if jax.default_backend() == "cpu" else None


class RolloutPool:
    """C MuJoCo's threaded ``mujoco.rollout`` with one ``MjData`` per thread, made once.

    Attributes:
      nthread: the threads (default ``os.cpu_count()``).
    """

    def __init__(self, mj_model: mujoco.MjModel, nthread: int | None = None):
        self.mj_model = mj_model
        self.nthread = nthread if nthread is not None else max(1, os.cpu_count() or 1)
        self.pool = mj_rollout.Rollout(nthread=self.nthread)
        self.datas = [mujoco.MjData(mj_model) for _ in range(self.nthread)]

    def rollout(self, state0: np.ndarray, control: np.ndarray, nstep: int, **kwargs):
        """``mujoco.rollout`` of ``state0`` [n, nstate] under ``control`` [n, nstep, ncontrol]:
        (states [n, nstep, nstate], sensordata [n, nstep, nsensordata])."""
        n = state0.shape[0]
        return self.pool.rollout(
            [self.mj_model] * n, self.datas, state0, control, nstep=nstep, **kwargs
        )


def was_reset(final_time: np.ndarray, start_time: np.ndarray, n_substeps: int, dt: float):
    """Worlds [n] whose final time [n] is not start + n_substeps dt: C MuJoCo reset them (its
    instability auto-reset, which MJX does not have; mj_resetData sets time to 0)."""
    return np.abs(final_time - (start_time + n_substeps * dt)) > 0.5 * dt


def cast(tree, dtype):
    """Floating leaves of ``tree`` in ``dtype`` (ints and bools unchanged)."""
    convert = lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x
    return jax.tree.map(convert, tree)
