"""Spread batched work over the local devices of one host (``jax.sharding``).

Two kinds of batch are sharded, both over a 1-D :class:`~jax.sharding.Mesh` of
the local devices (axis name :data:`AXIS`):

- **Independent runs** (the sweep's vmapped seeds): :func:`sharded_vmap` is
  ``vmap`` under ``shard_map``, so each device runs its slice of the batch and no
  device talks to another. :func:`shard_batch` pads the batch to a multiple of the
  device count (repeating its last entry; the copies are computed and ignored) and
  places it. Every run is the program it would be on one device, so the numbers
  match the single-device run up to XLA's choices for a smaller batch (in practice
  bit-identical).
- **MPPI rollouts** (one big-K controller): :func:`shard_rollouts` sets
  :attr:`MPPIConfig.rollout_sharding`, which constrains the ``(K, ...)`` noise,
  theta and cost arrays to be split along K. Each device rolls out ``K / n``
  samples; the Eq. (2) normalisation (a min and a sum over K) and the plan update
  (a sum over K) become all-reduces, so only the float reduction order differs from
  one device (``float32``: relative differences of order 1e-6 in the plan).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from amppi.control import MPPIConfig

__all__ = ["AXIS", "batch_sharding", "local_mesh", "shard_batch", "shard_rollouts", "sharded_vmap"]

#: The name of the 1-D device mesh's axis.
AXIS = "devices"

PyTree = Any


def local_mesh(num_devices: int | None = None) -> Mesh:
    """A 1-D mesh (axis :data:`AXIS`) over the first ``num_devices`` local devices.

    Args:
        num_devices: how many devices; ``None`` takes all of ``jax.local_devices()``.

    Raises:
        ValueError: if ``num_devices`` is not between 1 and the local device count.
    """
    devices = jax.local_devices()
    count = len(devices) if num_devices is None else num_devices
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= len(devices):
        raise ValueError(
            f"num_devices must be an int in 1..{len(devices)} (the local devices), "
            f"got {num_devices!r}"
        )
    return Mesh(np.asarray(devices[:count]), (AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Split the leading axis over ``mesh``'s devices; replicate the others.

    The same sharding applies to arrays of any rank >= 1 (``(B,)``, ``(B, T, A)``).
    """
    return NamedSharding(mesh, PartitionSpec(AXIS))


def shard_batch(tree: PyTree, mesh: Mesh) -> PyTree:
    """Pad the leading axis of every leaf to a multiple of ``mesh.size`` and shard it.

    Padding repeats the last entry along the leading axis, so the padded entries
    are valid inputs whose results the caller ignores (the first ``B`` results
    are those of the original batch).

    Args:
        tree: a pytree of arrays (typed PRNG keys included) sharing a leading
            batch size ``B``.
        mesh: the devices, from :func:`local_mesh`.

    Returns:
        The tree with leaves of leading size ``ceil(B / n) * n``, ``n = mesh.size``,
        placed with :func:`batch_sharding`.
    """
    sizes = {leaf.shape[0] for leaf in jax.tree.leaves(tree)}
    if len(sizes) != 1:
        raise ValueError(f"every leaf needs the same leading batch size, got {sorted(sizes)}")
    (size,) = sizes
    padded = -(-size // mesh.size) * mesh.size
    index = np.minimum(np.arange(padded), size - 1)
    return jax.device_put(jax.tree.map(lambda leaf: leaf[index], tree), batch_sharding(mesh))


def sharded_vmap(fn: Callable[..., PyTree], mesh: Mesh) -> Callable[..., PyTree]:
    """``vmap(fn)`` with the batch split over ``mesh``: each device maps its own slice.

    The batch (the leading axis of every argument and every output) must divide
    by ``mesh.size``; :func:`shard_batch` pads and places it. The outputs stay
    sharded along the batch. Wrap the result in ``jax.jit``.
    """
    spec = PartitionSpec(AXIS)
    return jax.shard_map(jax.vmap(fn), mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)


def shard_rollouts(config: MPPIConfig, mesh: Mesh | None = None) -> MPPIConfig:
    """``config`` with its K rollouts split over ``mesh`` (default: every local device).

    Raises:
        ValueError: if ``config.num_samples`` does not divide by the device count.
    """
    mesh = local_mesh() if mesh is None else mesh
    if config.num_samples % mesh.size:
        raise ValueError(
            f"MPPIConfig.num_samples = {config.num_samples} must divide by the "
            f"{mesh.size} devices it is sharded over"
        )
    return dataclasses.replace(config, rollout_sharding=batch_sharding(mesh))
