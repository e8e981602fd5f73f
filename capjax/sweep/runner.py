"""The compiled batch: chunk sizes, the jitted sharded rollout of a plant config and the
:class:`Runner` that feeds it fixed-size chunks of cells."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from capjax.errors import ConfigError
from capjax.params import ControllerParams, GaitParams, Push
from capjax.records import record_fields
from capjax.sweep.grid import _broadcast_params
from capjax.sweep.mjx_setup import MjxSweepConfig, cpu_mjx_max_per_device, mjx_plant, plant_of

if TYPE_CHECKING:
    from capjax.sweep.spec import SweepSpec

#: Cells per compiled batch when none is given, per plant (MJX rollouts are ~10^3 times
#: dearer than LIPM ones; 32 full-body rollouts keep both CPU cores busy).
DEFAULT_CHUNKS = {"lipm": 1024, "mjx": 32}
#: Largest chunk tried on an accelerator (GPU/TPU) when none is given; shrunk to fit the
#: device memory (see :func:`choose_chunk`).
ACCEL_CHUNKS = {"lipm": 262144, "mjx": 16384}
#: Fraction of a device's memory a chunk may take.
MEMORY_FRACTION = 0.75
DEFAULT_CHUNK = DEFAULT_CHUNKS["lipm"]


# ---- the compiled batch -------------------------------------------------------------------

_COMPILED: dict[tuple, Any] = {}
#: (finished at, setup s, compile s) of every batch compiled in this process: a sweep counts
#: the compiles made since it started, including those of its chunk choice (which on an
#: accelerator compiles the batch to measure its memory), not only its own Runner's.
_COMPILE_LOG: list[tuple[float, float, float]] = []


def _compile_times_since(t0: float) -> tuple[float, float]:
    """(setup s, compile s) of the batches compiled since ``time.perf_counter()`` was t0."""
    done = [(su, co) for t, su, co in _COMPILE_LOG if t >= t0]
    return sum(su for su, _ in done), sum(co for _, co in done)


def _devices(devices):
    import jax
    devs = jax.devices()
    if devices is None:
        return devs
    if isinstance(devices, int):
        if not 1 <= devices <= len(devs):
            raise ConfigError(f"--devices {devices}: this machine has {len(devs)} device(s)")
        return devs[:devices]
    return list(devices)


def effective_chunk(n_cells: int, chunk: int | None, n_dev: int, plant: str = "lipm") -> int:
    """Chunk size: at most ``chunk`` (default :data:`DEFAULT_CHUNKS` of ``plant``: 1024
    LIPM, 32 MJX) cells, balanced so the chunks needed for ``n_cells`` are equal in size
    (little padding), rounded up to a multiple of the device count."""
    from capjax.parallel import round_up
    chunk = DEFAULT_CHUNKS[plant] if chunk is None else int(chunk)
    if chunk < 1:
        raise ConfigError(f"chunk = {chunk} must be >= 1")
    n = max(int(n_cells), 1)
    n_chunks = -(-n // chunk)
    return round_up(-(-n // n_chunks), n_dev)


def device_memory(device) -> int | None:
    """Bytes of memory JAX may use on ``device`` (None where unknown, e.g. on a CPU)."""
    try:
        stats = device.memory_stats()
    except Exception:  # noqa: BLE001 - backends without memory stats
        return None
    return int(stats["bytes_limit"]) if stats and "bytes_limit" in stats else None


def choose_chunk(config, n_cells: int, devices=None, *, max_chunk: int | None = None,
                 memory_limit: int | None = None, fraction: float = MEMORY_FRACTION,
                 errors: bool = False):
    """Chunk size for a sweep with no ``--chunk``: ``(chunk, note)``.

    On a CPU (unless ``max_chunk`` or ``memory_limit`` is given): :func:`effective_chunk`'s
    default (1024 LIPM, 32 MJX: a bigger batch is no faster there). On an accelerator: all
    cells up to ``max_chunk`` (default :data:`ACCEL_CHUNKS`), compiled and measured
    (``memory_analysis`` of the sharded program, per device); if that takes more than
    ``fraction`` of ``memory_limit`` (default: the device's memory), the chunk is scaled
    down to fit and compiled again. The compiled executable is cached, so the sweep reuses
    it. ``note`` says what was chosen and why. ``errors``: the batch takes the robot's
    errors (:class:`Runner`'s).
    """
    devs = _devices(devices)
    plant, n_dev = plant_of(config), len(devs)
    if devs[0].platform == "cpu" and max_chunk is None and memory_limit is None:
        c = effective_chunk(n_cells, None, n_dev, plant)
        cap = cpu_mjx_max_per_device(config.robot) if plant == "mjx" else None
        if cap is not None and c // n_dev > cap:
            c = effective_chunk(n_cells, cap * n_dev, n_dev, plant)
            return c, (f"chunk {c} cells (CPU default for the {plant} plant, kept within "
                       f"what CPU LAPACK runs safely for {config.robot})")
        return c, f"chunk {c} cells (CPU default for the {plant} plant)"
    limit = memory_limit if memory_limit is not None else device_memory(devs[0])
    c = effective_chunk(n_cells, max_chunk or ACCEL_CHUNKS[plant], n_dev, plant)
    for _ in range(8):
        need = Runner(config, c, devs, errors=errors).device_bytes
        if limit is None or need is None or need <= fraction * limit or c <= n_dev:
            break
        c = effective_chunk(n_cells, max(n_dev, int(0.95 * c * fraction * limit / need)), n_dev,
                            plant)
    if need is None or limit is None:
        return c, f"chunk {c} cells (device memory unknown)"
    return c, (f"chunk {c} cells: {need / 2**20:.1f} MiB per device of {limit / 2**20:.0f} MiB "
               f"({need / (c // n_dev) / 1024:.1f} KiB per rollout; limit {fraction:.0%})")


def _rollouts(params, gait, pushes, config):
    import jax
    from capjax.plants.lipm import simulate_batch
    axes = jax.tree_util.tree_map(lambda _: 0, params)
    return simulate_batch(params, gait, pushes, config, params_axes=axes)[0]


def _batch_fn(config, errors: bool = False):
    """The batched rollout ``(params, gait, pushes[, model, noise]) -> Record`` of a plant
    config (every params, push and error leaf batched, the gait shared; ``errors``: the
    full-body rollout takes the robot's ModelError and SensorNoise batches)."""
    import jax
    if not isinstance(config, MjxSweepConfig):
        return lambda p, g, q: _rollouts(p, g, q, config)
    roll = mjx_plant(config.robot, config.solver, config.physics,
                     config.terrain).rollout_fn(config.mjx)
    if not errors:  # (the loop without them: about 12 % faster on a CPU than identity errors)
        def fn(p, g, q):
            axes = jax.tree_util.tree_map(lambda _: 0, p)
            return jax.vmap(lambda a, b: roll(a, g, b)[0], in_axes=(axes, 0))(p, q)
        return fn

    def fn_errors(p, g, q, model, noise):
        # (batched like the parameters: one executable for any values)
        return jax.vmap(lambda a, b, c, e: roll(a, g, b, c, e)[0])(p, q, model, noise)

    return fn_errors


def _precision(config):
    """MJX rollouts run with x64 off (a float64 session would make them float64); a float64
    LIPM sweep turns x64 on for itself, so that the spec's dtype is honoured without
    JAX_ENABLE_X64 (JAX would otherwise truncate to float32, with a warning per array)."""
    import contextlib

    import jax
    if isinstance(config, MjxSweepConfig):
        return jax.enable_x64(False)
    if getattr(config, "dtype", "float32") == "float64":
        return jax.enable_x64(True)
    return contextlib.nullcontext()



class Runner:
    """Runs fixed-size sharded chunks of cells through one compiled executable.

    ``compile_time`` (s) is the time spent compiling in this runner (0 on a cache hit);
    ``setup_time`` (s) the time spent building the plant (MJX: loading the robot model and
    its first forward pass; 0 for the LIPM or when cached). ``push_layout``: the pushes a
    chunk takes, one bool per push (whether it has a ``Push.point`` leaf;
    :attr:`Grid.push_layout`); ``(False,)``, one Push without a point, is the program of a
    lone push; more entries take a tuple of Push.
    """

    def __init__(self, config, chunk: int, devices=None, announce: bool = False,
                 errors: bool = False, push_layout: tuple = (False,)):
        import jax
        from jax.sharding import NamedSharding, PartitionSpec

        from capjax import parallel
        self.config, self.chunk = config, int(chunk)
        self.plant = plant_of(config)
        if errors and self.plant != "mjx":
            raise ConfigError("model and sensing errors need the full-body (mjx) plant")
        #: whether chunks take the robot's errors (capjax.perturb; full body only)
        self.errors = bool(errors)
        self.fields = tuple(record_fields(self.plant))
        self.devices = _devices(devices)
        if getattr(config, "physics", "jax") != "jax" and len(self.devices) > 1:
            # (MuJoCo Warp's FFI call under shard_map over several GPUs is untested here)
            raise ConfigError(f"simulation.physics = {config.physics!r} runs on one device; "
                              f"{len(self.devices)} were given: pass --devices 1")
        if self.chunk % len(self.devices):
            raise ConfigError(f"chunk {chunk} is not a multiple of the device count "
                              f"{len(self.devices)}")
        self.mesh = parallel.batch_mesh(self.devices)
        self._replicated = NamedSharding(self.mesh, PartitionSpec())
        self.dtype = np.dtype(config.dtype)
        self.push_layout = tuple(bool(x) for x in push_layout)
        if not self.push_layout:
            raise ConfigError("Runner(push_layout=()): a rollout takes at least one push")
        key = (config, self.chunk, tuple(d.id for d in self.devices), self.errors,
               self.push_layout)
        self.compile_time = self.setup_time = 0.0
        if key not in _COMPILED:
            with _precision(config):
                t0 = time.perf_counter()
                specs = (parallel.BATCHED, parallel.SHARED, parallel.BATCHED)
                if self.errors:
                    specs += (parallel.BATCHED, parallel.BATCHED)
                fn = jax.jit(parallel.per_device(_batch_fn(config, self.errors), self.mesh,
                                                 specs))
                if self.plant == "mjx":
                    self.setup_time = time.perf_counter() - t0
                p0 = _broadcast_params(ControllerParams(), self.chunk)
                lone = (0.0, 0.0, 1.0, 0.1, 1.0, 0.0, 0.25)  # (every leaf but point)
                q0 = tuple(Push(*(np.full(self.chunk, v) for v in lone),
                                point=np.zeros(self.chunk) if pt else None)
                           for pt in self.push_layout)
                q0 = q0[0] if len(q0) == 1 else q0
                args = self._put(p0, GaitParams(), q0, self._errors(None))
                if announce:  # (a full-body compile is silent for 30 s to minutes)
                    print(f"compiling the {self.chunk}-cell batch"
                          + (" of the full-body closed loop (30-120 s on a CPU; a cached "
                             "executable is reused)" if self.plant == "mjx" else "") + " ...",
                          flush=True)
                t0 = time.perf_counter()
                lowered = fn.lower(*args)
                parallel.check_cpu_lapack(lowered, self.chunk // len(self.devices),
                                          self.devices[0], "chunk")
                _COMPILED[key] = lowered.compile()
                self.compile_time = time.perf_counter() - t0
                _COMPILE_LOG.append((time.perf_counter(), self.setup_time, self.compile_time))
        self.compiled = _COMPILED[key]

    @property
    def device_bytes(self) -> int | None:
        """Memory per device of one chunk (arguments, outputs and temporaries of the
        compiled sharded program; None where the backend does not say)."""
        try:
            m = self.compiled.memory_analysis()
        except Exception:  # noqa: BLE001
            return None
        if m is None:
            return None
        return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
                   - m.alias_size_in_bytes)

    def _errors(self, errors):
        """The (ModelError, SensorNoise) batch of a chunk: identity where None."""
        if not self.errors:
            return None
        if errors is None:
            from capjax.perturb import ModelError, SensorNoise
            errors = tuple(_broadcast_params(e, self.chunk) for e in (ModelError(), SensorNoise()))
        return errors

    def _put(self, params, gait, pushes, errors=None):
        import jax
        from capjax import parallel
        cast = lambda t: jax.tree_util.tree_map(lambda x: np.asarray(x, self.dtype), t)
        # (the executable takes every push with its profile leaves: a Push built without
        # them, e.g. by the API or the benchmark, is the constant profile)
        def profiled(q):
            n = np.shape(q.magnitude)
            if q.shape is None:
                q = q.replace(shape=np.zeros(n))
            if q.ramp is None:
                q = q.replace(ramp=np.full(n, 0.25))
            return q

        pushes = (tuple(map(profiled, pushes)) if isinstance(pushes, (tuple, list))
                  else profiled(pushes))
        out = (parallel.shard_batch(cast(params), self.mesh),
               jax.device_put(cast(gait), self._replicated),
               parallel.shard_batch(cast(pushes), self.mesh))
        if errors is not None:
            out += tuple(parallel.shard_batch(cast(e), self.mesh) for e in errors)
        return out

    def dispatch(self, params, gait, pushes, errors=None):
        """Start one chunk (inputs of length <= chunk are padded by repeating the last
        cell); returns a handle for :meth:`fetch`. ``errors``: the chunk's (ModelError,
        SensorNoise) of the full-body plant (:meth:`Grid.errors`; None: none)."""
        import jax
        from capjax.params import as_pushes, first_push
        layout = tuple(q.point is not None for q in as_pushes(pushes, "pushes"))
        if layout != self.push_layout:
            raise ConfigError(f"these pushes (one per entry, whether it has a point: {layout}) "
                              f"are not the ones this Runner was compiled for "
                              f"(push_layout = {self.push_layout})")
        n = len(first_push(pushes).magnitude)
        if not 0 < n <= self.chunk:
            raise ValueError(f"{n} cells do not fit a chunk of {self.chunk}")
        if errors is not None and not self.errors:
            raise ConfigError("this Runner was built without the robot's errors "
                              "(Runner(..., errors=True))")
        pad = lambda x: np.concatenate([x, np.repeat(x[-1:], self.chunk - n)])
        params, pushes = jax.tree_util.tree_map(pad, (params, pushes))
        if errors is not None:
            errors = jax.tree_util.tree_map(pad, tuple(errors))
        with _precision(self.config):
            return n, self.compiled(*self._put(params, gait, pushes, self._errors(errors)))

    def fetch(self, handle) -> dict[str, np.ndarray]:
        """Wait for a dispatched chunk: record fields of the plant (:func:`record_fields`)
        as NumPy arrays (padding cut)."""
        import jax
        n, rec = handle
        from capjax import parallel
        with _precision(self.config):
            host = parallel.gather(rec)
        return {k: np.asarray(getattr(host, k))[:n] for k in self.fields}



def _report_compile(runner: "Runner", spec: SweepSpec, t_setup: float, t_compile: float) -> None:
    if t_setup:
        print(f"built the {spec.robot} MJX plant in {t_setup:.1f} s", flush=True)
    if t_compile:
        print(f"compiled {runner.chunk}-cell batch in {t_compile:.1f} s", flush=True)
