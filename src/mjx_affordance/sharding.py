"""Data parallelism over a 1-D device mesh: batches split across devices, the rest replicated.

One mesh axis, ``"batch"``, over all local devices by default. Batches of worlds, rows or scenes
are placed split along their leading axis (:func:`shard_batch`); parameters, optimizer states and
the experience dataset are replicated (:func:`replicate`); jit propagates the placement, and
:func:`constrain_batch` splits a batch that is formed inside jit (rows gathered from the
replicated dataset). A gradient over a split batch then needs an all-reduce, which GSPMD inserts.

With ONE device (or ``mesh=None``) every helper returns its input unchanged and :func:`use` is
a no-op: the programs, and so the numbers and the compilation cache entries, are those of code
that never heard of a mesh. No padding anywhere: a batch must divide by the device count, and
:func:`check_divisible` says so, naming the field, before anything compiles.
"""

import contextlib
from collections.abc import Sequence

import jax
import numpy as np
from jax.sharding import AxisType, Mesh, NamedSharding, PartitionSpec

BATCH_AXIS = "batch"


def make_mesh(devices: Sequence[jax.Device] | None = None) -> Mesh:
    """A 1-D mesh with axis ``"batch"`` over ``devices`` (default: all local devices).

    The axis is ``AxisType.Auto``: shardings propagate through jit as in GSPMD (no explicit
    sharding in types), so pure code runs unchanged on it.
    """
    devices = jax.local_devices() if devices is None else list(devices)
    if not devices:
        raise ValueError("make_mesh needs at least one device")
    return Mesh(np.asarray(devices), (BATCH_AXIS,), axis_types=(AxisType.Auto,))


def num_devices(mesh: Mesh | None) -> int:
    """Devices of ``mesh`` (1 for None)."""
    return 1 if mesh is None else mesh.size


def is_trivial(mesh: Mesh | None) -> bool:
    """Whether ``mesh`` places nothing: None or one device."""
    return num_devices(mesh) == 1


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Leading axis split over the mesh's devices, other axes whole."""
    return NamedSharding(mesh, PartitionSpec(BATCH_AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    """A full copy on every device of the mesh."""
    return NamedSharding(mesh, PartitionSpec())


def _divisibility_error(what: str, size: int, devices: int) -> ValueError:
    return ValueError(
        f"{what} ({size}) must be divisible by the number of devices ({devices}); choose a "
        f"multiple of {devices}, or use fewer devices (e.g. CUDA_VISIBLE_DEVICES)"
    )


def check_divisible(mesh: Mesh | None, **sizes: int) -> None:
    """ValueError naming the first of ``sizes`` (field name -> batch size) that the mesh's
    device count does not divide. Call it before compiling anything."""
    devices = num_devices(mesh)
    for name, size in sizes.items():
        if size % devices:
            raise _divisibility_error(name, size, devices)


def _leading_size(tree) -> int:
    leaves = jax.tree.leaves(tree)
    if not leaves or np.ndim(leaves[0]) == 0:
        raise ValueError("a batch needs array leaves with a leading (batch) axis")
    return leaves[0].shape[0]


def shard_batch(tree, mesh: Mesh | None, what: str = "batch"):
    """``tree``'s arrays, whose leading axis is a batch, split along it over the mesh.

    Args:
      tree: a pytree of arrays [N, ...] (one N for all).
      mesh: the mesh; None or one device returns ``tree`` unchanged.
      what: the batch's name for the error message.

    Raises:
      ValueError: N is not divisible by the device count (the message names N and the count).
    """
    if is_trivial(mesh):
        return tree
    size = _leading_size(tree)
    if size % mesh.size:
        raise _divisibility_error(what, size, mesh.size)
    return jax.device_put(tree, batch_sharding(mesh))


def replicate(tree, mesh: Mesh | None):
    """``tree``'s arrays copied to every device of the mesh (unchanged for None or one device)."""
    if is_trivial(mesh):
        return tree
    return jax.device_put(tree, replicated(mesh))


def use(mesh: Mesh | None):
    """Context in which jit traces against ``mesh`` (``jax.set_mesh``), so that
    :func:`constrain_batch` inside a traced function knows it. A no-op context for one device."""
    return contextlib.nullcontext() if is_trivial(mesh) else jax.set_mesh(mesh)


def constrain_batch(tree, what: str = "batch"):
    """Inside jit: ``tree``'s arrays [N, ...] split along N over the mesh in context (:func:`use`).

    ``jax.lax.with_sharding_constraint`` on every leaf. Without a mesh in context, or with one
    device, ``tree`` is returned unchanged, so pure code may call this unconditionally.

    Raises:
      ValueError: N is not divisible by the device count.
    """
    mesh = jax.sharding.get_abstract_mesh()
    if mesh.empty or BATCH_AXIS not in mesh.axis_names or mesh.shape[BATCH_AXIS] == 1:
        return tree
    devices = mesh.shape[BATCH_AXIS]
    size = _leading_size(tree)
    if size % devices:
        raise _divisibility_error(what, size, devices)
    return jax.lax.with_sharding_constraint(tree, PartitionSpec(BATCH_AXIS))
