"""Spreading a batch over devices: a 1-D mesh over the batch axis (``jax.sharding``).

On a CPU-only machine XLA runs one device single-threaded; exposing one host device per
core (:func:`use_all_cpu_cores`, before JAX starts) lets a sharded batch use every core.
"""

from __future__ import annotations

import os
import re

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


# ---- batched LAPACK on a CPU --------------------------------------------------------------

#: Work (batch x per-matrix estimate) from which jaxlib's CPU LAPACK kernels split a batch
#: over XLA's intra-op thread pool (jaxlib 0.10.2, ``ParallelBatchMap``, read from the
#: kernels' machine code). The kernel then blocks its pool thread until the pieces are done;
#: when every pool thread is blocked so (two such calls at once on a 2-core machine: MJX
#: steps and the IK factor their Hessians with ``cho_factor``), nothing runs the pieces and
#: the program hangs for good, every thread on a futex. Below it a kernel runs its batch
#: inline, which cannot deadlock. Reproduced without MJX by
#: ``studies/xla_cpu_lapack_hang.py``.
LAPACK_PARALLEL_WORK = 200_000

_LAPACK_CALL = re.compile(r"@(lapack_\w+?)(?:_ffi)?\(")
_TENSOR = re.compile(r"tensor<([0-9x]+)x[a-z]+[0-9]*>")


def lapack_work(target: str, shapes: list[tuple[int, ...]]) -> int:
    """Per-matrix work as jaxlib estimates it: Cholesky n^3/3 (integer division),
    triangular solve m*n*k (B m x n, A k x k); any other kernel m*n*max(m, n) of its
    largest operand (no smaller than jaxlib's own estimates, so the bound stays safe)."""
    kind = target[len("lapack_") + 1:]
    if kind == "potrf":
        n = shapes[0][-1]
        return n ** 3 // 3
    if kind == "trsm" and len(shapes) >= 2:
        k = shapes[0][-1]
        m, n = shapes[1][-2], shapes[1][-1]
        return m * n * k
    m, n = max((s[-2:] for s in shapes if len(s) >= 2), key=lambda mn: mn[0] * mn[1])
    return m * n * max(m, n)


def lapack_calls(hlo_text: str) -> list[tuple[str, int, int]]:
    """``(target, batch, work per matrix)`` of every batched LAPACK custom call in a
    lowered (StableHLO) program's text, with per-device shapes inside ``shard_map``."""
    calls = []
    for line in hlo_text.splitlines():
        m = _LAPACK_CALL.search(line)
        if m is None:
            continue
        sig = line[line.rfind(" : (") + 4:].split(") ->")[0]
        shapes = [tuple(int(d) for d in t.split("x")) for t in _TENSOR.findall(sig)]
        shapes = [s for s in shapes if len(s) >= 2]
        if not shapes:
            continue
        batch = int(np.prod(shapes[0][:-2], dtype=np.int64)) if len(shapes[0]) > 2 else 1
        calls.append((m.group(1), batch, lapack_work(m.group(1), shapes)))
    return calls


def max_inline_batch(work: int) -> int:
    """The largest batch of matrices of ``work`` each (:func:`lapack_work`) that a CPU
    LAPACK kernel runs inline, below :data:`LAPACK_PARALLEL_WORK`."""
    return (LAPACK_PARALLEL_WORK - 1) // work


def cpu_lapack_max_batch(hlo_text: str, per_device: int) -> int | None:
    """The largest per-device batch at which none of the program's LAPACK calls reaches
    :data:`LAPACK_PARALLEL_WORK` (so no CPU LAPACK kernel goes parallel), for a program
    lowered at ``per_device`` rollouts per device; each call's batch is taken to scale with
    the rollouts. None if it has no LAPACK call; 0 if a call too big cannot be shrunk so."""
    limit = None
    for _, batch, work in lapack_calls(hlo_text):
        if batch % per_device:  # not batched over the rollouts: safe now or never
            lim = per_device if batch <= max_inline_batch(work) else 0
        else:
            lim = max_inline_batch(work * (batch // per_device))
        limit = lim if limit is None else min(limit, lim)
    return limit


def check_cpu_lapack(lowered, per_device: int, device, field: str) -> None:
    """ConfigError before compiling, where a CPU program of ``per_device`` rollouts per
    device would run a LAPACK kernel in parallel (and could hang: see
    :data:`LAPACK_PARALLEL_WORK`). Nothing to check on an accelerator or with one core."""
    from capjax.errors import ConfigError
    if device.platform != "cpu" or (os.cpu_count() or 1) < 2:
        return
    text = lowered if isinstance(lowered, str) else lowered.as_text()
    limit = cpu_lapack_max_batch(text, per_device)
    if limit is not None and per_device > limit:
        allowed = f"1 to {limit}" if limit >= 1 else "none"
        raise ConfigError(
            f"{field}: {per_device} full-body rollouts per CPU device; allowed {allowed} "
            f"for this robot (beyond it jaxlib's CPU LAPACK kernels split their batch over "
            f"the thread pool and can deadlock XLA): use a {field} of at most {limit} x the "
            f"device count")


# ---- persistent compilation cache -------------------------------------------------------------

def default_compile_cache_dir() -> str:
    """``$XDG_CACHE_HOME/capjax/xla`` (``~/.cache/capjax/xla`` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "capjax", "xla")


def use_compile_cache(setting: str | None = None, name: str = "--compile-cache") -> str | None:
    """Keep compiled XLA executables on disk between processes (JAX's persistent cache).

    ``setting``: a directory, or ``"off"``; None: ``$CAPJAX_COMPILE_CACHE``, else JAX's own
    ``$JAX_COMPILATION_CACHE_DIR``, else :func:`default_compile_cache_dir`. Returns the
    directory in use (None: off). Must run before the process's first compile: JAX fixes
    the cache at its first compile. A second run of the embedded default full-body sweep on
    a 2-core CPU: plant setup 11.9 -> 3.8 s, compile 41.0 -> 14.4 s (the cache holds only
    XLA's part; tracing remains); on an H100 the 10,000-push sweep 44.0 -> 29.7 s.
    ``name``: how an error names an explicit ``setting``."""
    source = name
    if setting is None:
        for var in ("CAPJAX_COMPILE_CACHE", "JAX_COMPILATION_CACHE_DIR"):
            if os.environ.get(var):
                setting, source = os.environ[var], var
                break
        else:
            setting, source = default_compile_cache_dir(), "the default compile cache"
    if str(setting).lower() in ("off", "none", "0", ""):
        jax.config.update("jax_compilation_cache_dir", None)
        return None
    path = os.path.abspath(os.path.expanduser(str(setting)))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        from capjax.errors import ConfigError
        raise ConfigError(f"{source} {setting!r}: cannot create the directory ({e}); "
                          f"give a writable directory or 'off'") from e
    jax.config.update("jax_compilation_cache_dir", path)
    return path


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
