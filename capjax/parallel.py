"""Spreading a batch over devices: a 1-D mesh over the batch axis (``jax.sharding``).

On a CPU-only machine XLA runs one device single-threaded; exposing one host device per
core (:func:`use_all_cpu_cores`, before JAX starts) lets a sharded batch use every core.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

BATCH_AXIS = "batch"


def use_all_cpu_cores(n: int | None = None) -> bool:
    """Ask XLA for ``n`` (default: all cores) host devices. Must run before JAX initialises
    its backends; returns False (and changes nothing) if it is too late or already set."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        return False
    try:
        initialised = bool(jax._src.xla_bridge._backends)  # noqa: SLF001
    except AttributeError:  # private layout changed: play safe
        initialised = True
    if initialised:
        return False
    n = n or os.cpu_count() or 1
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    return True


def batch_mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``"batch"`` over ``devices`` (default: all of the default backend)."""
    devs = np.asarray(jax.devices() if devices is None else devices)
    return Mesh(devs, (BATCH_AXIS,))


def shard_batch(tree, mesh: Mesh):
    """Place every leaf's leading axis across the mesh (the size must divide evenly)."""
    sharding = NamedSharding(mesh, PartitionSpec(BATCH_AXIS))
    return jax.device_put(tree, sharding)


def round_up(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple
