"""Multi-device batches: the batch axis of every planner device call split over a 1-D device mesh.

:func:`batch_mesh` builds a :class:`jax.sharding.Mesh` with one axis, ``"batch"``, over the chosen
devices (default: all of :func:`jax.devices`). The jitted, vmapped stages of :mod:`jaxplan.batch`
wrap their vmapped function in :func:`jax.shard_map` over that mesh (:func:`batch_map`): every
device runs the single-problem algorithm, vmapped, on its own slice of the batch, with no
communication between devices. Inputs are placed with ``NamedSharding(mesh, PartitionSpec("batch"))``
(batched arrays) or replicated (shared ones: the arm, a shared scene, scalars) by :func:`put`.

Why ``shard_map`` rather than letting the partitioner split a plain ``jit``: the stages are
``lax.while_loop`` s that run until every problem of the batch is done. Partitioned by GSPMD, the
loop condition becomes an all-reduce over all devices at every iteration; under ``shard_map`` each
device runs its own loop to its own end. The per-device program is the 1-device program on a
smaller batch, so results equal the 1-device run.

Multi-host: call ``jax.distributed.initialize()`` in every process before planning;
:func:`jax.devices` then lists the devices of every host and the same code shards over all of them.
Every process must make the same call with the same inputs (:func:`put` places each host's slice
from the full array); results come back to every process (:func:`host` gathers the other hosts'
shards). This path is written for multi-host but tested only on one host with several devices.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .compiling import jit
from .errors import InputError

AXIS = "batch"
Devices = Sequence[Any] | int | None


def batch_mesh(devices: Devices = None) -> Mesh | None:
    """The 1-D ``"batch"`` mesh over ``devices``, or ``None`` when that is a single device.

    Args:
      devices: ``None`` (all of :func:`jax.devices`), an int k (the first k of them) or a sequence
        of :class:`jax.Device`.

    Raises:
      InputError: an empty selection, a count outside ``1..len(jax.devices())``, or entries that are
        not devices.
    """
    avail = jax.devices()
    if devices is None:
        devs = list(avail)
    elif isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        if not 1 <= int(devices) <= len(avail):
            raise InputError(f"devices must be between 1 and {len(avail)} (the devices JAX sees), got {devices}")
        devs = list(avail[: int(devices)])
    else:
        devs = list(devices)
        if not devs or not all(isinstance(d, jax.Device) for d in devs):
            raise InputError(f"devices must be None, an int or a non-empty sequence of jax.Device, got {devices!r}")
        if len({d.id for d in devs}) != len(devs):
            raise InputError(f"devices must not repeat a device, got {[d.id for d in devs]}")
    if len(devs) == 1:
        return None
    return Mesh(np.array(devs, dtype=object), (AXIS,))


def n_devices(mesh: Mesh | None) -> int:
    """Devices of the mesh (1 for ``None``)."""
    return 1 if mesh is None else int(mesh.devices.size)


def padded_size(size: int, mesh: Mesh | None) -> int:
    """``size`` rounded up to a multiple of the device count, so every device gets equal rows."""
    k = n_devices(mesh)
    return -(-int(size) // k) * k


def put(tree: Any, mesh: Mesh | None, batched: bool = True) -> Any:
    """Places a pytree on the mesh: leading axis split over ``"batch"`` (or replicated if not ``batched``).

    With ``mesh=None`` the leaves are returned unchanged (numpy stays numpy, jit places it).
    """
    if mesh is None:
        return tree
    sharding = NamedSharding(mesh, PartitionSpec(AXIS) if batched else PartitionSpec())
    return jax.device_put(tree, sharding)


@jit
def _gather(tree: Any, idx: jax.Array) -> Any:
    return jax.tree.map(lambda x: x[idx], tree)


def take_rows(tree: Any, idx: Any) -> Any:
    """Rows ``idx`` of every leaf of a batched pytree (a scene batch, per-problem gains, a stage's state)
    as one compiled gather: indexing leaf by leaf compiles one gather per leaf and shape, which a
    planner call's many subset sizes made hundreds of small compiles (seconds on a GPU). A tree of
    numpy arrays (a CPU stage's state joined from several calls) is indexed on the host, compiling
    nothing."""
    leaves = jax.tree.leaves(tree)
    if leaves and all(isinstance(x, np.ndarray) for x in leaves):
        return jax.tree.map(lambda x: x[np.asarray(idx)], tree)
    return _gather(tree, np.asarray(idx, np.int32))


def host(tree: Any) -> Any:
    """Every leaf as a numpy array on this host; arrays split over other hosts' devices are gathered first."""

    def one(x):
        if isinstance(x, jax.Array) and not x.is_fully_addressable:  # multi-host: shards live on other processes
            from jax.experimental import multihost_utils

            return np.asarray(multihost_utils.process_allgather(x, tiled=True))
        return np.asarray(x)

    return jax.tree.map(one, tree)


def batch_map(fn: Callable, in_axes: tuple[int | None, ...], mesh: Mesh | None) -> Callable:
    """``jax.vmap(fn, in_axes)``, and with a mesh, that map run per device under :func:`jax.shard_map`.

    Args:
      fn: single-problem function of ``len(in_axes)`` positional arguments.
      in_axes: per argument, ``0`` (batched on the leading axis) or ``None`` (shared).
      mesh: :func:`batch_mesh`'s result; ``None`` for one device.

    Returns:
      The batched function; every output has the batch on its leading axis (split over the mesh).
    """
    vf = jax.vmap(fn, in_axes=in_axes)
    if mesh is None:
        return vf
    specs = tuple(PartitionSpec() if a is None else PartitionSpec(AXIS) for a in in_axes)
    # check_vma off: loop carries mix replicated inputs (arm, gains) with per-device rows.
    return jax.shard_map(vf, mesh=mesh, in_specs=specs, out_specs=PartitionSpec(AXIS), check_vma=False)
