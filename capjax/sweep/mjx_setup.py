"""The full-body plant of a sweep: :class:`MjxSweepConfig`, the cached robot models and
MJX plants, the ``[simulation]`` table of a ``plant = "mjx"`` spec, and the CPU batch cap."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from capjax.errors import ConfigError
from capjax.sweep._checks import _check_keys, _num, _spec_names

# ---- the full-body plant ------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class MjxSweepConfig:
    """Static settings of full-body sweep rollouts (hashable: the compile cache key).

    robot: robot name. mjx: the :class:`capjax.plants.mjx.MjxConfig`. timestep: the
    robot's physics step (s). ``dt`` is the control period (timestep x decimation), the
    tick of the records; rollouts run in float32. terrain: the model carries the terrain
    step (``model.step_height``; set by the spec when it asks for one).
    """

    robot: str
    mjx: Any
    timestep: float
    solver: Any = None  # capjax.robots.SolverSettings; None: the robot's defaults
    physics: str = "jax"  # capjax.physics.BACKENDS (a spec's "auto": capjax.physics.resolve)
    terrain: bool = False  # the terrain step in the model (capjax.robots.with_step)

    def __post_init__(self):
        from capjax import physics as physics_lib
        # (whether it runs here: mjx_plant; "auto" until load_spec resolves it)
        if self.physics not in (*physics_lib.BACKENDS, "auto"):
            raise ConfigError(f"simulation.physics = {self.physics!r} must be one of "
                              f"{[*physics_lib.BACKENDS, 'auto']}")
        # Settings left to the robot (None) are filled in here, so that equal settings
        # are one cache key however they were given, and results record the values used.
        object.__setattr__(self, "mjx", self.mjx.for_robot(_robot_model(self.robot)))
        from capjax.plants.lipm import MAX_QUIET_DT
        dt, dec = self.dt, self.mjx.decimation
        if round(self.duration / dt) < 1:  # the rollout's scan would have no tick
            raise ConfigError(
                f"MjxConfig.decimation = {dec}: the control period timestep x decimation = "
                f"{dt:g} s is longer than MjxConfig.duration = {self.duration:g} s (no control "
                f"tick); decimation must be at most {max(1, int(self.duration / self.timestep))}")
        if dt > MAX_QUIET_DT:
            import warnings

            from capjax.errors import ConfigWarning
            warnings.warn(f"MjxConfig.decimation = {dec}: the control period {dt:g} s is "
                          f"coarser than {MAX_QUIET_DT:g} s (the stabiliser, IK and swing run "
                          f"once per period)", ConfigWarning, stacklevel=3)

    @property
    def dt(self) -> float:
        return self.timestep * self.mjx.decimation

    @property
    def duration(self) -> float:
        return float(self.mjx.duration)

    @property
    def standing_time(self) -> float:
        return float(self.mjx.standing_time)

    @property
    def dtype(self) -> str:
        return "float32"


_ROBOTS: dict[str, Any] = {}
_MJX_PLANTS: dict[str, Any] = {}


def _robot_model(name: str):
    if name not in _ROBOTS:
        from capjax.robots import load_robot
        _ROBOTS[name] = load_robot(name)
    return _ROBOTS[name]


def mjx_plant(name: str, solver=None, physics: str = "jax", terrain: bool = False):
    """The (cached) :class:`capjax.plants.mjx.MjxPlant` of robot ``name`` (float32), with
    ``solver`` settings (default: :class:`capjax.robots.SolverSettings`) and ``physics``
    backend (``simulation.physics``: :mod:`capjax.physics`; an error naming the field
    where it cannot run here); ``terrain``: with the terrain step in its model."""
    from capjax import physics as physics_lib
    physics_lib.check(physics, "simulation.physics")
    key = name if solver is None else (name, solver)
    key = key if physics == "jax" else (key, physics)
    key = (key, "terrain") if terrain else key
    if key not in _MJX_PLANTS:
        import contextlib
        import io
        import sys

        import jax

        from capjax.plants.mjx import MjxPlant
        if "mujoco.mjx" not in sys.modules:
            # (its optional Warp backend prints "Failed to import warp" when absent)
            with contextlib.redirect_stdout(io.StringIO()):
                import capjax._mjx  # noqa: F401
        with jax.enable_x64(False):
            _MJX_PLANTS[key] = MjxPlant(name, solver=solver, physics=physics, terrain=terrain)
    return _MJX_PLANTS[key]


def _mjx_setup(robot: str, table):
    """MjxSweepConfig, base ControllerParams and GaitParams of a full-body spec."""
    from capjax.plants.mjx import MjxConfig, controller_params_for, gait_params_for
    cfg_fields = {f.name: f for f in dataclasses.fields(MjxConfig)
                  if f.name not in ("record_trajectory", "am_probe")}
    allowed = ("dt", "dtype", "fall_distance", "physics") + tuple(cfg_fields)
    sim = dict(_check_keys("simulation", table, allowed))
    from capjax import physics as physics_lib
    physics = sim.pop("physics", physics_lib.SPEC_DEFAULT)
    if not isinstance(physics, str):
        raise ConfigError(f"simulation.physics = {physics!r} must be a string: \"auto\" "
                          f"(default), \"jax\" or \"warp\"")
    r = _robot_model(robot)
    ts = float(r.mj_model.opt.timestep)
    if "fall_distance" in sim:
        raise ConfigError("simulation.fall_distance is a setting of plant 'lipm': with plant "
                          "'mjx' a fall is a non-foot geom touching the floor or the COG "
                          "below simulation.fall_com_ratio (default 0.3) of its height or the "
                          "torso tilted past simulation.fall_tilt (default 1 rad), or a "
                          "rollout that ends with its capture point more than "
                          "simulation.settle_distance (default 0.1 m) outside the soles")
    if sim.pop("dtype", "float32") != "float32":
        raise ConfigError("simulation.dtype: plant 'mjx' runs in float32 only; drop the key")
    if "dt" in sim:
        dt = _num("simulation.dt", sim.pop("dt"))
        if not math.isclose(dt, ts, rel_tol=1e-9, abs_tol=1e-12):
            raise ConfigError(
                f"simulation.dt = {dt:g} s: plant 'mjx' steps at the robot's physics timestep "
                f"({robot!r}: {ts:g} s); drop dt or set dt = {ts:g} (the control period is "
                f"dt x simulation.decimation)")
    kw = {}
    for k, v in sim.items():
        if cfg_fields[k].type in ("str", str):
            if not isinstance(v, str):
                raise ConfigError(f"simulation.{k} = {v!r} must be a string")
            kw[k] = v
            continue
        integer = cfg_fields[k].type in ("int", int)
        kw[k] = _num(f"simulation.{k}", v, integer=integer)
        if k in ("duration", "standing_time") and not kw[k] > 0:
            raise ConfigError(f"simulation.{k} = {kw[k]:g} s must be > 0")
    with _spec_names("MjxConfig."):
        config = MjxSweepConfig(robot=robot, mjx=MjxConfig(**kw), timestep=ts, physics=physics)
    return config, controller_params_for(r), gait_params_for(r)



def cpu_mjx_max_per_device(robot: str) -> int:
    """The most full-body rollouts of ``robot`` per CPU device whose Hessian factorisations
    (``nv x nv``, in MJX's step and in the IK) stay below the work at which jaxlib's CPU
    LAPACK kernels go parallel (:data:`capjax.parallel.LAPACK_PARALLEL_WORK`: beyond it XLA
    can deadlock). chidori (nv 20): 75; JAXON (nv 29): 24. The chunk a CPU sweep picks by
    itself stays within it; the Runner checks the program itself."""
    from capjax import parallel
    nv = _robot_model(robot).mj_model.nv
    return max(1, parallel.max_inline_batch(parallel.lapack_work("lapack_spotrf", [(nv, nv)])))


def plant_of(config) -> str:
    return "mjx" if isinstance(config, MjxSweepConfig) else "lipm"
