"""capjax: differentiable, batched capturability-based biped balance control.

A JAX implementation of Kojio et al., "Unified Balance Control for Biped Robots Including
Modification of Footsteps with Angular Momentum and Falling Detection Based on
Capturability" (IROS 2019), for push-recovery parameter studies.

The flat API: the controller (:func:`controller_step` and its parameter pytrees), the
LIPM plant (:func:`simulate`, :func:`simulate_batch`), the full-body plant
(:class:`MjxPlant`, :class:`MjxConfig`, :func:`load_robot`), sweeps (:func:`load_spec`,
:func:`run_sweep`, :func:`run_boundary`), tuning (:func:`load_tune_spec`,
:func:`run_tune`) and results (:func:`load_results`, :func:`aggregate`). The modules named
after the paper's sections (``lipm``, ``footguided``, ``stepping``, ``momentum``,
``falling``) hold the equations.

``import capjax`` applies the same process settings as the ``capjax`` command (every CPU
core as an XLA device, the persistent compile cache in ``~/.cache/capjax/xla``):
:func:`configure` changes them, ``CAPJAX_COMPILE_CACHE=off`` / ``CAPJAX_CPU_DEVICES=1``
opt out before the import (:mod:`capjax.settings`).
"""

from capjax import _sigint  # noqa: F401  (first: Ctrl-C handling of the command)


def _configure_on_import() -> None:
    # before any other capjax module can start JAX's backends: the CPU device count is
    # read once (capjax.settings); a cache directory that cannot be made is a warning here,
    # not an import that fails
    import warnings

    from capjax import settings
    from capjax.errors import CapjaxError, ConfigWarning
    settings.warn_if_late_on_import()
    try:
        settings.configure_defaults()
    except CapjaxError as e:
        warnings.warn(f"{e} (capjax runs without it)", ConfigWarning, stacklevel=3)


_configure_on_import()

from capjax import falling, footguided, gait, lipm, momentum, stepping
from capjax._version import __version__  # noqa: F401
from capjax.controller import Command, Observation, controller_step
from capjax.errors import ArgumentError, CapjaxError, ConfigError, ConfigWarning, RobotModelError
from capjax.gait import GaitState
from capjax.lipm import capture_point, omega
from capjax.params import ControllerParams, GaitParams, Push, SoleGeometry, Strategies, StrideLimits
from capjax.plants.lipm import LipmConfig, Record, batch_axes, simulate, simulate_batch
from capjax.settings import configure
from capjax.sweep import load_spec, run_boundary, run_sweep
from capjax.tune import load_tune_spec, run_tune


# heavy imports (MuJoCo/MJX, xarray) on first use
_LAZY = {"MjxPlant": ("capjax.plants.mjx", "MjxPlant"),
         "MjxConfig": ("capjax.plants.mjx", "MjxConfig"),
         "MjxRecord": ("capjax.records", "MjxRecord"),
         "load_robot": ("capjax.robots", "load_robot"),
         "SolverSettings": ("capjax.robots", "SolverSettings"),
         "load_results": ("capjax.results", "load_results"),
         "save_results": ("capjax.results", "save_results"),
         "aggregate": ("capjax.results", "aggregate")}


def __getattr__(name):
    if name in _LAZY:
        import importlib
        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(mod), attr)
    raise AttributeError(f"module 'capjax' has no attribute {name!r}")


__all__ = [
    "ArgumentError", "CapjaxError", "Command", "ConfigError", "ConfigWarning", "ControllerParams", "GaitParams", "GaitState",
    "LipmConfig", "MjxConfig", "MjxPlant", "MjxRecord", "Observation", "Push", "Record",
    "RobotModelError", "SoleGeometry", "SolverSettings", "Strategies", "StrideLimits",
    "aggregate", "batch_axes", "capture_point", "configure", "controller_step", "falling", "footguided",
    "gait", "lipm", "load_results", "load_robot", "load_spec", "load_tune_spec", "momentum",
    "omega", "run_boundary", "run_sweep", "run_tune", "save_results", "simulate",
    "simulate_batch", "stepping",
]
