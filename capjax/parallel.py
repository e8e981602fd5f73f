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


#: in_specs of :func:`per_device`: an argument batched over the mesh, or shared by all.
BATCHED, SHARED = PartitionSpec(BATCH_AXIS), PartitionSpec()


def per_device(fn, mesh: Mesh, in_specs, out_specs=BATCHED):
    """``fn`` run on each device's slice of the batch by itself (``jax.shard_map``).

    Under plain SPMD partitioning of a vmapped rollout, every data-dependent loop inside
    it (MJX's constraint solver: "iterate while any world has not converged") gets its
    condition all-reduced across devices on every iteration: a cross-device sync per
    solver iteration per physics step, which on several GPUs holds every device to the
    slowest. Mapped per device, each device's loop stops when its own worlds converge and
    the program has no collective at all. ``in_specs``: one PartitionSpec per argument (a
    prefix of its pytree), :data:`BATCHED` or :data:`SHARED`."""
    return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False)


def round_up(n: int, multiple: int) -> int:
    return -(-n // multiple) * multiple


# ---- several hosts (jax.distributed) ----------------------------------------------------------

def initialize_distributed(coordinator: str | None = None, num_processes: int | None = None,
                           process_id: int | None = None) -> bool:
    """Join a multi-host run: every host runs the same command, with the same spec and
    output directory, and ``jax.devices()`` then lists the devices of all hosts, so a
    chunk is sharded over all of them (SPMD). Arguments default to the environment
    (``CAPJAX_COORDINATOR`` = ``host:port`` of process 0, ``CAPJAX_NUM_PROCESSES``,
    ``CAPJAX_PROCESS_ID``); ``coordinator="auto"`` lets JAX detect a cluster (SLURM, Open
    MPI, Cloud TPU). Returns False (single host) when no coordinator is given. Must run
    before JAX starts its backends. On CPU hosts the collectives go through Gloo."""
    import jax
    coordinator = coordinator or os.environ.get("CAPJAX_COORDINATOR")
    if not coordinator:
        return False
    if num_processes is None and "CAPJAX_NUM_PROCESSES" in os.environ:
        num_processes = int(os.environ["CAPJAX_NUM_PROCESSES"])
    if process_id is None and "CAPJAX_PROCESS_ID" in os.environ:
        process_id = int(os.environ["CAPJAX_PROCESS_ID"])
    try:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    except Exception:  # noqa: BLE001 - option absent in this jax: CPU collectives as they are
        pass
    if coordinator == "auto":
        jax.distributed.initialize()
    else:
        jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                                   process_id=process_id)
    return True


def process_count() -> int:
    return jax.process_count()


def is_writer() -> bool:
    """True on the process that writes files (process 0; the only one on a single host)."""
    return jax.process_index() == 0


def gather(tree):
    """Host NumPy copy of a (batch-sharded) result, from every host's devices."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils
        return multihost_utils.process_allgather(tree, tiled=True)
    return jax.device_get(tree)


def broadcast(x):
    """Process 0's value of ``x`` (a NumPy array or pytree) on every process."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils
        return multihost_utils.broadcast_one_to_all(x)
    return x
