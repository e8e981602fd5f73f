"""Process-wide settings: one entry, :func:`configure`, used alike by ``import capjax`` and
the ``capjax`` command.

Two settings decide how fast capjax runs on a machine and neither can be a function
argument, because JAX reads them once per process:

- ``cpu_devices``: XLA runs a CPU as one device on one thread; capjax asks for one XLA
  host device per core (``--xla_force_host_platform_device_count``) so a batch sharded
  over the devices (sweeps, tuning) uses every core. XLA reads the flag when JAX
  initialises its backends (the first ``jax.devices()``, array or compile), so it must be
  set before that.
- ``compile_cache``: JAX's persistent compilation cache keeps compiled programs on disk,
  so a new Python process does not compile the same rollout again (the default full-body
  sweep on a 2-core CPU: compile 41 -> 14 s on its second run).
- ``deterministic``: XLA's deterministic GPU ops (``--xla_gpu_deterministic_ops``). Without
  them a GPU sums scattered contributions (MJX's contact and constraint accumulations) in
  whatever order its atomics land, so the same full-body sweep run twice differs in the
  last bits of every cell, and the chaotic cells near the boundary change outcome: 8 of
  1,296 on an H100, with one direction's region moving 4 N s. With them two runs are
  identical, at 2.2x the run time (studies/README.md, "Reproducible on a GPU"). CPUs are
  deterministic either way. Read by XLA when JAX starts its backends, like the device
  count.

``import capjax`` applies the defaults (:func:`configure_defaults`): every core, and the
cache in ``$CAPJAX_COMPILE_CACHE``, else ``$JAX_COMPILATION_CACHE_DIR``, else
``~/.cache/capjax/xla``. Opt out by environment before the import --
``CAPJAX_COMPILE_CACHE=off``, ``CAPJAX_CPU_DEVICES=1`` (or a count), or opt in with
``CAPJAX_DETERMINISTIC=1`` -- or call
:func:`configure` first thing in the process. An ``XLA_FLAGS`` that already sets the host
device count is left as it is by the defaults.
"""

from __future__ import annotations

import os
import re
import warnings

#: The environment variable that sets the default CPU device count ("all" or an integer).
CPU_DEVICES_ENV = "CAPJAX_CPU_DEVICES"
_FLAG = "xla_force_host_platform_device_count"
_FLAG_RE = re.compile(r"--?" + _FLAG + r"=(\d+)")

#: The environment variable that turns on deterministic GPU ops by default ("1" / "0").
DETERMINISTIC_ENV = "CAPJAX_DETERMINISTIC"
_DET_FLAG = "xla_gpu_deterministic_ops"
_DET_RE = re.compile(r"--?" + _DET_FLAG + r"=(\w+)")

#: What the process runs with, as last set by :func:`configure` (see :func:`current`).
_state: dict = {"compile_cache": None, "cpu_devices": None, "deterministic": False}

_UNCHANGED = object()


def backends_initialized() -> bool:
    """Whether JAX has started its backends (after which the CPU device count is fixed)."""
    try:
        from jax._src import xla_bridge
        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # private layout changed: play safe
        return True


def _flag_count() -> int | None:
    m = _FLAG_RE.search(os.environ.get("XLA_FLAGS", ""))
    return int(m.group(1)) if m else None


def _cpu_count(value, source: str) -> int:
    from capjax.errors import ConfigError
    if value is None or (isinstance(value, str) and value.strip().lower() in ("all", "")):
        return os.cpu_count() or 1
    try:
        n = int(value)
    except (TypeError, ValueError):
        n = 0
    if isinstance(value, bool) or n < 1 or str(n) != str(value).strip():
        raise ConfigError(f"{source} = {value!r}: allowed 'all' or an integer >= 1 (CPU "
                          f"host devices; {os.cpu_count()} cores here)")
    return n


def _current_cpu_devices() -> int | None:
    import jax
    try:
        return len(jax.devices("cpu"))
    except RuntimeError:
        return None


def _set_cpu_devices(n: int, explicit: bool, source: str) -> int | None:
    """Set XLA's host device count to ``n`` if JAX has not started; returns the count in
    effect (None: unknown). Late: an explicit request that differs raises, a default one
    changes nothing."""
    if backends_initialized():
        have = _current_cpu_devices()
        if explicit and have is not None and have != n:
            from capjax.errors import ConfigError
            raise ConfigError(
                f"{source} = {n}: JAX's backends are already initialised with {have} CPU "
                f"device(s), and XLA reads the device count only once per process. Call "
                f"capjax.configure(cpu_devices=...) before the first JAX computation (right "
                f"after `import capjax`), or start Python with "
                f"XLA_FLAGS=--{_FLAG}={n} or {CPU_DEVICES_ENV}={n}")
        return have
    have = _flag_count()
    if have is not None and not explicit:
        return have  # the user's own XLA_FLAGS wins over the default
    if n > 1 or have is not None:
        _set_xla_flag(_FLAG_RE, f"--{_FLAG}={n}")
    return n


def _set_xla_flag(pattern: re.Pattern, flag: str | None) -> None:
    """XLA_FLAGS with every match of ``pattern`` replaced by ``flag`` (None: removed)."""
    flags = pattern.sub("", os.environ.get("XLA_FLAGS", "")).strip()
    os.environ["XLA_FLAGS"] = f"{flags} {flag or ''}".strip()


def _flag_deterministic() -> bool:
    m = _DET_RE.search(os.environ.get("XLA_FLAGS", ""))
    return bool(m) and m.group(1).lower() in ("true", "1")


def _bool(value, source: str) -> bool:
    from capjax.errors import ConfigError
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("1", "true", "on", "yes"):
        return True
    if text in ("0", "false", "off", "no", ""):
        return False
    raise ConfigError(f"{source} = {value!r}: allowed true or false (1 / 0)")


def _set_deterministic(on: bool, source: str) -> bool:
    """Deterministic GPU ops in XLA_FLAGS if JAX has not started; returns what is in
    effect. After the start a request other than what the backends read raises."""
    if backends_initialized():
        have = _flag_deterministic()
        if have != on:
            from capjax.errors import ConfigError
            raise ConfigError(
                f"{source} = {on}: JAX's backends are already initialised "
                f"{'with' if have else 'without'} deterministic GPU ops, and XLA reads "
                f"them only once per process. Call capjax.configure(deterministic=...) "
                f"before the first JAX computation (right after `import capjax`), or start "
                f"Python with {DETERMINISTIC_ENV}={int(on)}")
        return have
    _set_xla_flag(_DET_RE, f"--{_DET_FLAG}=true" if on else None)
    return on


def configure(*, compile_cache=_UNCHANGED, cpu_devices=_UNCHANGED, deterministic=_UNCHANGED,
              _name: str = "compile_cache") -> dict:
    """Set capjax's process-wide settings; returns them (as :func:`current`).

    Every argument left out keeps its current value.

    compile_cache:
        a directory for JAX's persistent compilation cache, ``True`` (the default
        directory: ``$CAPJAX_COMPILE_CACHE``, else ``$JAX_COMPILATION_CACHE_DIR``, else
        ``~/.cache/capjax/xla``), or ``False`` / ``"off"`` (compile afresh in every
        process). Takes effect for the programs compiled after the call.
    cpu_devices:
        XLA host devices on a CPU (sharded batches run one device per thread): an integer
        >= 1 or ``"all"`` (one per core, the default). XLA reads this once, when JAX
        initialises its backends (the first ``jax.devices()``, array or compiled call):
        after that a count other than the one in effect raises :class:`ConfigError`
        naming what to do (call this first in the process, or start Python with
        ``CAPJAX_CPU_DEVICES=n`` / ``XLA_FLAGS=--xla_force_host_platform_device_count=n``).
        On an accelerator it changes only the CPU platform's devices, not the
        accelerators used.
    deterministic:
        ``True``: XLA's deterministic GPU ops, so that the same sweep on a GPU gives the
        same results, bit for bit, at about twice the run time (the default ``False``:
        runs differ in the last bits, and chaotic cells near a boundary change outcome;
        see the module docstring). No effect on a CPU. Read once, like ``cpu_devices``,
        with the same error when it comes too late.

    Raises ConfigError for a value out of range or a cache directory that cannot be
    created.
    """
    from capjax import parallel
    if cpu_devices is not _UNCHANGED:
        n = _cpu_count(cpu_devices, "cpu_devices")
        _state["cpu_devices"] = _set_cpu_devices(n, True, "cpu_devices")
    if deterministic is not _UNCHANGED:
        _state["deterministic"] = _set_deterministic(_bool(deterministic, "deterministic"),
                                                     "deterministic")
    if compile_cache is not _UNCHANGED:
        if compile_cache is True or compile_cache is None:
            setting = None
        elif compile_cache is False:
            setting = "off"
        else:
            setting = os.fspath(compile_cache)
        _state["compile_cache"] = _apply_cache(parallel.use_compile_cache(setting, _name))
    return current()


def _apply_cache(path: str | None) -> str | None:
    # JAX fixes its cache object at the first compile; a change afterwards needs a reset to
    # take effect (the in-memory executables stay as they are)
    try:
        from jax._src import compilation_cache as cc
        if cc.is_initialized():
            cc.reset_cache()
    except (ImportError, AttributeError):
        pass
    return path


def configure_defaults(compile_cache: str | None = None) -> dict:
    """The defaults of ``import capjax`` and the ``capjax`` command: every CPU core as a
    device (``$CAPJAX_CPU_DEVICES``, an ``XLA_FLAGS`` device count or a JAX already
    started win; never an error), the compile cache (``compile_cache``: a directory or
    ``"off"``; None: from the environment, see :func:`configure`) and, with
    ``$CAPJAX_DETERMINISTIC=1``, deterministic GPU ops."""
    from capjax import parallel
    n = _cpu_count(os.environ.get(CPU_DEVICES_ENV), CPU_DEVICES_ENV)
    explicit = bool(os.environ.get(CPU_DEVICES_ENV))
    if backends_initialized():
        _state["cpu_devices"] = _current_cpu_devices()
    else:
        _state["cpu_devices"] = _set_cpu_devices(n, explicit, CPU_DEVICES_ENV)
    from capjax.errors import ConfigError, ConfigWarning
    try:
        det = _bool(os.environ.get(DETERMINISTIC_ENV, ""), DETERMINISTIC_ENV)
    except ConfigError as e:  # (a default: a bad value is named, not raised on import)
        warnings.warn(f"{e}; ignored", ConfigWarning, stacklevel=2)
        det = False
    if backends_initialized() or not det:
        _state["deterministic"] = _flag_deterministic()  # (the user's XLA_FLAGS, if any)
    else:
        _state["deterministic"] = _set_deterministic(True, DETERMINISTIC_ENV)
    _state["compile_cache"] = _apply_cache(parallel.use_compile_cache(compile_cache))
    return current()


def current() -> dict:
    """``{"compile_cache": directory or None (off), "cpu_devices": the CPU device count
    asked for or in effect (None: not known yet), "deterministic": whether XLA runs
    deterministic GPU ops}``."""
    return dict(_state)


def warn_if_late_on_import() -> None:
    """A ConfigWarning when ``import capjax`` comes after JAX started on a CPU with one
    device of several cores (batches would run on one core)."""
    if not backends_initialized() or os.environ.get(CPU_DEVICES_ENV):
        return
    import jax
    try:
        if jax.default_backend() != "cpu" or _flag_count() is not None:
            return
    except RuntimeError:
        return
    have, cores = _current_cpu_devices(), os.cpu_count() or 1
    if have is not None and have < cores:
        from capjax.errors import ConfigWarning
        warnings.warn(
            f"cpu_devices: JAX started before `import capjax`, with {have} CPU device(s) on "
            f"{cores} cores, so sharded batches use {have} core(s). Import capjax before "
            f"the first JAX computation, or set {CPU_DEVICES_ENV}={have} to silence this",
            ConfigWarning, stacklevel=3)
