"""Robot models: MJCF + TOML spec -> a frozen :class:`Robot` with resolved indices.

Each robot lives in a directory ``<name>/``: an MJCF file (primitive geoms) and a
``spec.toml`` that names the joints, bodies, sites and sensors the
controller needs, the sole rectangle, the nominal and fall postures and a few targets
(mass, height, COM height, ``theta_lim``). ``robots/README.md`` documents every field.
Robots are found by name in ``$CAPJAX_ROBOT_PATH`` (directories separated by
``os.pathsep``), then among the robots shipped with capjax (the repository's ``robots/``,
carried inside the wheel), or by path (:func:`resolve_robot`). :func:`check_robot`
(``capjax robot check``) lists what a model has and lacks.

The loader checks the spec against the MJCF (every name must exist, postures must lie in
the joint ranges, only sole and fall bodies may touch the floor, no self-collision) and
resolves everything to integer indices once, so jitted code never looks names up.

Solver settings live in one place, :class:`SolverSettings`; the loader writes them into
``mj_model.opt`` and so overrides whatever ``<option>`` the MJCF carries.

Example::

    from capjax import robots
    robot = robots.load_robot("chidori")
    m = robot.mj_model                      # mujoco.MjModel, opt set from robot.solver
    d = mujoco.MjData(m); d.qpos[:] = robot.qpos0; d.ctrl[:] = robot.ctrl0
    mjx_m = robots.mjx_model(robot)         # mjx.put_model(robot.mj_model)
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np

from capjax import params
from capjax._check import check_range
from capjax.errors import ConfigError, RobotModelError

__all__ = [
    "LEG_JOINT_ORDER",
    "ROBOTS_DIR",
    "ROBOT_PATH_ENV",
    "Robot",
    "SoleGeometry",
    "SolverSettings",
    "CheckItem",
    "available_robots",
    "check_robot",
    "format_check",
    "load_robot",
    "mjx_model",
    "resolve_robot",
    "robot_search_path",
    "spec_robot",
]


def _packaged_robots_dir() -> Path:
    here = Path(__file__).resolve().parent
    # A wheel ships the repository's robots/ as the data package capjax/_robots
    # (pyproject.toml); a checkout (PYTHONPATH or an editable install) has robots/ beside
    # capjax/.
    inside = here / "_robots"
    return inside if inside.is_dir() else here.parent / "robots"


#: Directory of the robots shipped with capjax, one sub-directory per robot
#: (``<name>/spec.toml`` + MJCF).
ROBOTS_DIR: Path = _packaged_robots_dir()

#: Environment variable: directories (``os.pathsep``-separated) searched for
#: ``<name>/spec.toml`` before :data:`ROBOTS_DIR`.
ROBOT_PATH_ENV = "CAPJAX_ROBOT_PATH"

#: Order of the six leg joints in ``joints.left_leg`` / ``joints.right_leg``.
LEG_JOINT_ORDER: tuple[str, ...] = (
    "hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll",
)

_SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG,
            "pgs": mujoco.mjtSolver.mjSOL_PGS}
_INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER,
                "rk4": mujoco.mjtIntegrator.mjINT_RK4,
                "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
                "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}


# --------------------------------------------------------------------------------------
# Solver settings
# --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SolverSettings:
    """Physics solver options, the single place where they are set.

    :func:`load_robot` writes these into ``mj_model.opt`` (overriding the MJCF's
    ``<option>``), so C MuJoCo and ``mjx.put_model`` see the same values.

    Attributes:
        timestep: integration step (s).
        iterations: constraint-solver iterations. Reverse-mode differentiation
            (``jax.grad``) through ``mjx.step`` works only with ``iterations == 1``: with
            more, the solver's ``lax.while_loop`` makes ``jax.grad`` fail. Forward mode
            (``jax.jvp``/``jax.jacfwd``) works at any count. Under ``vmap`` the loop runs
            until every world converges.
        ls_iterations: line-search iterations (a fixed cost per solver iteration in MJX).
        solver: ``"newton"`` (default), ``"cg"`` or ``"pgs"`` (PGS is C-only).
        integrator: ``"implicitfast"`` (default; needed for stiff position servos with
            high ``kv``, which are unstable under Euler when ``kv*dt/M_ii >= 2``),
            ``"euler"``, ``"rk4"`` or ``"implicit"`` (C-only).
        sensors: evaluate the MJCF's sensors (the IMU). Off by default: nothing in capjax
            reads ``sensordata`` (the estimator uses contact forces and kinematics), and the
            accelerometer costs MJX a post-constraint RNE pass every step (``capjax bench
            --plant profile`` shows its share). Off sets ``mjDSBL_SENSOR``, so C MuJoCo
            and MJX skip the same work and ``sensordata`` stays zero.
    """

    timestep: float = 0.002
    iterations: int = 4
    ls_iterations: int = 8
    solver: str = "newton"
    integrator: str = "implicitfast"
    sensors: bool = False

    def __post_init__(self) -> None:
        for k, lo, lo_open, unit in (("timestep", 0.0, True, "s"), ("iterations", 1, False, ""),
                                     ("ls_iterations", 1, False, "")):
            check_range("SolverSettings", k, getattr(self, k), lo, lo_open=lo_open, unit=unit,
                        what="", relation=True, as_written=True)
        if self.solver.lower() not in _SOLVERS:
            raise ConfigError(
                f"SolverSettings.solver = {self.solver!r} must be one of {sorted(_SOLVERS)}")
        if self.integrator.lower() not in _INTEGRATORS:
            raise ConfigError(f"SolverSettings.integrator = {self.integrator!r} must be one "
                              f"of {sorted(_INTEGRATORS)}")

    def apply(self, m: mujoco.MjModel) -> None:
        """Write these settings into ``m.opt`` in place."""
        m.opt.timestep = self.timestep
        m.opt.iterations = self.iterations
        m.opt.ls_iterations = self.ls_iterations
        m.opt.solver = int(_SOLVERS[self.solver.lower()])
        m.opt.integrator = int(_INTEGRATORS[self.integrator.lower()])
        bit = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        m.opt.disableflags = (int(m.opt.disableflags) & ~bit) | (0 if self.sensors else bit)


# --------------------------------------------------------------------------------------
# Robot
# --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SoleGeometry(params.SoleGeometry):
    """A robot's sole: the controller's :class:`capjax.params.SoleGeometry` (the rectangle
    in the sole-site frame, m; ``inner`` points to the other foot; ``rear`` is the robot
    spec file's ``sole.back``; the ZMP margins are the controller's defaults) plus where
    the ankle axis is. Not a pytree: :meth:`controller_sole` is the controller's part."""

    # (keyword-only: positional arguments stay the base class's)
    ankle_x: float = dataclasses.field(default=0.0, kw_only=True)  # m, in the sole-site frame
    ankle_height: float = dataclasses.field(default=0.0, kw_only=True)  # m, above the sole bottom

    def controller_sole(self) -> params.SoleGeometry:
        """The controller's sole (every :class:`capjax.params.SoleGeometry` field, as floats)."""
        return params.SoleGeometry(**{f.name: float(getattr(self, f.name))
                                      for f in dataclasses.fields(params.SoleGeometry)})

    def rect(self, side: str) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the sole of ``side`` ("left"/"right")."""
        if side == "left":
            return (-self.rear, self.front, -self.inner, self.outer)
        if side == "right":
            return (-self.rear, self.front, -self.outer, self.inner)
        raise ConfigError(f"side = {side!r} must be 'left' or 'right'")

    @property
    def length(self) -> float:
        return self.front + self.rear

    @property
    def back(self) -> float:
        """``rear`` under the robot spec file's name (read-only, for older callers)."""
        return self.rear

    @property
    def width(self) -> float:
        return self.inner + self.outer


def _ro(a: Any, dtype: Any = np.int32) -> np.ndarray:
    arr = np.array(a, dtype=dtype)
    arr.setflags(write=False)
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class Robot:
    """A loaded robot: spec fields, the MjModel and every index resolved once.

    Joint-indexed arrays (``qpos_adr``, ``dof_adr``, ``actuator_id``, ``joint_id``,
    ``jnt_range``) follow :attr:`joint_names`: left leg, right leg (each in
    :data:`LEG_JOINT_ORDER`), waist, left arm, right arm. ``mj_model`` is mutable
    (MuJoCo's type); copy it before changing it.
    """

    # --- spec ---
    name: str
    description: str
    spec_path: Path
    mjcf_path: Path
    mass: float              # kg, expected total (spec)
    height: float            # m, expected standing height, straight legs (spec)
    com_height: float        # m, COM height target in the nominal posture (spec)
    foot_width: float        # m, lateral distance between the sole centres (spec)
    theta_lim: float         # rad, upper-body rotation limit for angular momentum
    root_body: str
    torso_body: str
    root_joint: str
    floor_geom: str
    sole_bodies: tuple[str, str]          # (left, right)
    fall_bodies: tuple[str, ...]
    sole_sites: tuple[str, str]           # (left, right)
    push_site: str
    imu_site: str
    sensors: Mapping[str, str]            # role ("gyro", ...) -> sensor name
    #: named push points (``[push_points]``: name -> site, in order; Push.point indexes
    #: them); without the table one point, "push", at ``sites.push``
    push_points: Mapping[str, str]
    left_leg: tuple[str, ...]
    right_leg: tuple[str, ...]
    waist: tuple[str, ...]
    left_arm: tuple[str, ...]
    right_arm: tuple[str, ...]
    sole: SoleGeometry
    nominal_posture: Mapping[str, float]  # rad, every named joint
    fall_posture: Mapping[str, float]     # rad, every named joint (nominal where unset)
    solver: SolverSettings
    controller: Mapping[str, Any]   # ControllerParams defaults of this robot ([controller])
    loop: Mapping[str, float]       # MjxConfig defaults of this robot ([loop])
    # --- model ---
    mj_model: mujoco.MjModel
    # --- indices (all resolved by the loader) ---
    joint_names: tuple[str, ...]
    joint_id: np.ndarray       # (n_joints,)
    qpos_adr: np.ndarray       # (n_joints,)
    dof_adr: np.ndarray        # (n_joints,)
    actuator_id: np.ndarray    # (n_joints,)
    jnt_range: np.ndarray      # (n_joints, 2) rad
    root_qpos_adr: int         # 7 entries: pos (3), quat wxyz (4)
    root_dof_adr: int          # 6 entries: linear (3, world), angular (3, local)
    body_id: Mapping[str, int]     # root, torso, sole and fall bodies by name
    site_id: Mapping[str, int]     # sole sites, push, imu by name
    sensor_adr: Mapping[str, int]  # role -> address in sensordata
    sensor_dim: Mapping[str, int]  # role -> dimension
    floor_geom_id: int
    sole_geom_ids: tuple[np.ndarray, np.ndarray]  # (left, right) geoms touching the floor
    fall_geom_ids: np.ndarray                     # geoms whose floor contact is a fall
    # --- derived states ---
    qpos0: np.ndarray          # (nq,) nominal posture, soles on z = 0, sole midpoint at xy 0
    ctrl0: np.ndarray          # (nu,) position targets of the nominal posture
    ctrl_fall: np.ndarray      # (nu,) position targets of the fall posture
    model_mass: float          # kg, sum of body masses in the MJCF
    model_height: float        # m, top of the highest geom, straight legs, soles at z = 0
    model_com_height: float    # m, COM height at qpos0
    model_am_inertia: tuple    # kg m^2, whole-body rotational inertia about the COM at qpos0:
                               # (pitch, roll) = (I_yy, I_xx), the ControllerParams.am_inertia order
    # --- terrain ---
    step_geom_id: int = -1     # the terrain step's box geom (:func:`with_step`); -1: none

    # convenience ---------------------------------------------------------------------
    def joint_index(self, name: str) -> int:
        """Position of joint ``name`` in :attr:`joint_names` (RobotModelError if absent)."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise RobotModelError(
                f"robot {self.name!r} has no named joint {name!r}; named joints: "
                f"{', '.join(self.joint_names)}") from None

    def leg_joints(self, side: str) -> tuple[str, ...]:
        return {"left": self.left_leg, "right": self.right_leg}[side]

    def _adr(self, names: tuple[str, ...], table: np.ndarray) -> np.ndarray:
        return _ro([table[self.joint_index(n)] for n in names])

    def leg_qpos_adr(self, side: str) -> np.ndarray:
        """(6,) qpos addresses of a leg in :data:`LEG_JOINT_ORDER`."""
        return self._adr(self.leg_joints(side), self.qpos_adr)

    def leg_dof_adr(self, side: str) -> np.ndarray:
        """(6,) dof addresses of a leg in :data:`LEG_JOINT_ORDER`."""
        return self._adr(self.leg_joints(side), self.dof_adr)

    def posture_qpos(self, posture: Mapping[str, float]) -> np.ndarray:
        """qpos0 with the named joint angles of ``posture`` written in (root unchanged)."""
        q = np.array(self.qpos0)
        for n, v in posture.items():
            q[self.qpos_adr[self.joint_index(n)]] = v
        return q

    def mjx_model(self) -> Any:
        """``mjx.put_model(self.mj_model)``; see :func:`mjx_model`."""
        return mjx_model(self)


#: Name of the terrain step's static body and box geom (:func:`with_step`).
STEP_BODY = "capjax_terrain_step"
#: m, half-thickness of the step's box (its top is the step's height; the rest is below
#: the floor plane, with which a world geom does not collide).
STEP_HALF_THICKNESS = 0.1
#: m, depth of the box's top below the floor while the step is out of the way.
STEP_AWAY_DEPTH = 1.0


def with_step(robot: Robot) -> Robot:
    """``robot`` with a terrain step in its model: a box geom on a static body appended
    after every other body (so every body, geom and contact index of the robot is
    unchanged), colliding with what the floor collides with (its contype, conaffinity,
    condim, friction and solver parameters), massless, and out of the way (top
    :data:`STEP_AWAY_DEPTH` below the floor). :mod:`capjax.perturb` places it per rollout
    (``ModelError.step_height``) through ``geom_pos`` / ``geom_size``; nothing else of the
    model differs. A world geom never collides with another world geom, so the box and
    the floor plane do not touch."""
    if robot.step_geom_id >= 0:
        return robot
    m0 = robot.mj_model
    fl = robot.floor_geom_id
    sp = mujoco.MjSpec.from_file(str(robot.mjcf_path))
    body = sp.worldbody.add_body(name=STEP_BODY)
    hz = STEP_HALF_THICKNESS
    body.add_geom(name=STEP_BODY, type=mujoco.mjtGeom.mjGEOM_BOX,
                  size=[0.1, 0.1, hz], pos=[0.0, 0.0, -STEP_AWAY_DEPTH - hz],
                  contype=int(m0.geom_contype[fl]), conaffinity=int(m0.geom_conaffinity[fl]),
                  condim=int(m0.geom_condim[fl]), friction=np.array(m0.geom_friction[fl]),
                  solref=np.array(m0.geom_solref[fl]), solimp=np.array(m0.geom_solimp[fl]),
                  margin=float(m0.geom_margin[fl]), gap=float(m0.geom_gap[fl]),
                  priority=int(m0.geom_priority[fl]), mass=0.0, rgba=[0.6, 0.5, 0.4, 1.0])
    try:
        m = sp.compile()
    except ValueError as e:
        raise RobotModelError(f"{robot.mjcf_path}: the terrain step could not be added: "
                              f"{e}") from e
    robot.solver.apply(m)
    g = m.ngeom - 1
    if (m.nbody != m0.nbody + 1 or m.ngeom != m0.ngeom + 1 or m.nq != m0.nq
            or int(m.geom_bodyid[g]) != m.nbody - 1):
        raise RobotModelError(f"{robot.mjcf_path}: adding the terrain step moved the "
                              f"robot's bodies or geoms")
    return dataclasses.replace(robot, mj_model=m, step_geom_id=int(g))


def mjx_model(robot: Robot) -> Any:
    """Return ``mujoco.mjx.put_model(robot.mj_model)`` (solver settings already applied).

    MJX is imported lazily (importing it is slow), through :mod:`capjax._mjx`, which keeps
    its "Failed to import warp" lines (warp-lang absent) from the user.
    """
    from capjax._mjx import mjx

    return mjx.put_model(robot.mj_model)


# --------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------
def robot_search_path() -> tuple[Path, ...]:
    """Directories searched for robots by name: those of ``$CAPJAX_ROBOT_PATH``
    (``os.pathsep``-separated, in order), then :data:`ROBOTS_DIR`."""
    extra = [Path(p).expanduser() for p in os.environ.get(ROBOT_PATH_ENV, "").split(os.pathsep)
             if p.strip()]
    return (*extra, ROBOTS_DIR)


def available_robots() -> tuple[str, ...]:
    """Names of the robots on :func:`robot_search_path` (sub-directories with a spec.toml)."""
    names = {p.parent.name for d in robot_search_path() if d.is_dir()
             for p in d.glob("*/spec.toml")}
    return tuple(sorted(names))


def is_robot_path(name_or_path: str | Path) -> bool:
    """Whether a robot argument is a path (has a directory separator, starts with ``.`` or
    ``~``, or ends in ``.toml``) rather than a name to look up."""
    s = str(name_or_path)
    return "/" in s or os.sep in s or s.startswith(("~", ".")) or s.endswith(".toml")


def _where_looked() -> str:
    dirs = robot_search_path()
    env = [str(d) for d in dirs[:-1]]
    return (f"{ROBOT_PATH_ENV}: {', '.join(env) if env else '(unset)'}; packaged robots: "
            f"{dirs[-1]}")


def resolve_robot(name_or_path: str | Path, base_dir: str | Path | None = None) -> Path:
    """The ``spec.toml`` of a robot given by name or by path.

    A name is looked up as ``<dir>/<name>/spec.toml`` in each directory of
    :func:`robot_search_path` (``$CAPJAX_ROBOT_PATH`` first, then the packaged robots). A
    path is a robot directory holding a ``spec.toml`` or the ``spec.toml`` itself; a
    relative one is taken from ``base_dir`` (default: the working directory).

    Raises:
        RobotModelError: nothing found; the message lists where it looked.
    """
    s = str(name_or_path)
    if not s.strip():
        raise RobotModelError("robot: empty name; give a robot name "
                              f"({', '.join(available_robots()) or 'none available'}) or a path")
    if not is_robot_path(name_or_path):
        for d in robot_search_path():
            if (d / s / "spec.toml").is_file():
                return (d / s / "spec.toml").resolve()
        if not Path(s).is_dir():  # a bare directory name in the working dir still works
            raise RobotModelError(
                f"unknown robot {s!r}: no {s}/spec.toml in {_where_looked()}. Available "
                f"robots are {', '.join(available_robots()) or '(none)'}; or give a path to "
                f"a robot directory or its spec.toml (e.g. ./{s})")
    p = Path(s).expanduser()
    if not p.is_absolute() and base_dir is not None:
        p = Path(base_dir) / p
    p = p.resolve()
    if p.is_dir():
        if (p / "spec.toml").is_file():
            return p / "spec.toml"
        raise RobotModelError(f"robot path {s!r}: directory {p} holds no spec.toml (see "
                              f"robots/README.md; `capjax robot check {p}` lists what is "
                              f"needed)")
    if p.is_file():
        if p.suffix == ".toml":
            return p
        raise RobotModelError(
            f"robot path {s!r}: {p} is not a spec.toml; capjax needs a spec.toml naming the "
            f"MJCF's joints, sites and sensors (robots/README.md; `capjax robot check {p}` "
            f"lists what the MJCF has and lacks)")
    raise RobotModelError(f"robot path {s!r}: {p} does not exist"
                          + (f" (relative paths are taken from {base_dir})" if base_dir else ""))


def spec_robot(robot: str, spec_dir: str | Path) -> str:
    """A sweep spec file's ``robot`` as capjax stores it: a name found on
    :func:`robot_search_path` stays a name; a path, or a robot directory beside the spec
    file, becomes an absolute path (relative ones are taken from ``spec_dir``)."""
    if not is_robot_path(robot):
        if any((d / robot / "spec.toml").is_file() for d in robot_search_path()) \
                or not (Path(spec_dir) / robot).is_dir():
            return robot
    return str((Path(spec_dir) / Path(robot).expanduser()).resolve())


def _resolve_spec_path(name_or_path: str | Path) -> Path:
    return resolve_robot(name_or_path)


class _Spec:
    """Typed access to the TOML tables with errors that name the field and the file."""

    def __init__(self, data: dict[str, Any], path: Path):
        self.data, self.path = data, path

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
        node: Any = self.data
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                if default is not ...:
                    return default
                raise RobotModelError(f"{self.path}: missing field {key!r}")
            node = node[part]
        if kind is float and isinstance(node, int) and not isinstance(node, bool):
            node = float(node)
        if not isinstance(node, kind):
            raise RobotModelError(f"{self.path}: field {key!r} = {node!r} must be of type "
                                  f"{getattr(kind, '__name__', kind)}")
        return node

    def positive(self, key: str) -> float:
        v = self.get(key, float)
        check_range(None, f"{self.path}: {key}", v, 0.0, lo_open=True, what="", relation=True,
                    as_written=True)
        return v

    def names(self, key: str, default: Any = ...) -> tuple[str, ...]:
        v = self.get(key, list, default)
        if not all(isinstance(x, str) for x in v):
            raise RobotModelError(f"{self.path}: field {key!r} must be a list of names")
        return tuple(v)

    def posture(self, key: str) -> dict[str, float]:
        table = self.get(key, dict, {})
        out = {}
        for n, v in table.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise RobotModelError(f"{self.path}: {key}.{n} = {v!r} must be a number (rad)")
            out[n] = float(v)
        return out


# Robot-specific defaults a spec may set: [controller] keys are ControllerParams fields
# (tables for its nested dataclasses, e.g. [controller.stride_limits]); [loop] keys are the
# full-body loop settings that depend on the robot's servos and inertia.
LOOP_KEYS = ("zmp_feedback", "zmp_feedback_limit", "force_diff_gain", "ankle_damping_gain",
             "swing_reach_speed", "ik_com_weight", "am_blend_out")


def _tuning_tables(spec: "_Spec", spec_path: Path) -> tuple[dict, dict]:
    import dataclasses as dc

    from capjax import params as prm
    ctl = spec.get("controller", dict, {})
    fields = {f.name: f for f in dc.fields(prm.ControllerParams)}
    managed = ("mass", "com_height", "sole", "theta_lim", "strategies")
    out: dict[str, Any] = {}
    for k, v in ctl.items():
        if k not in fields or k in managed:
            allowed = sorted(set(fields) - set(managed))
            raise RobotModelError(f"{spec_path}: [controller].{k} is not a controller "
                                  f"parameter a robot may set (allowed: {allowed})")
        if isinstance(v, dict):
            sub = {f.name for f in dc.fields(getattr(prm.ControllerParams(), k))}
            bad = sorted(set(v) - sub)
            if bad:
                raise RobotModelError(f"{spec_path}: [controller.{k}] has unknown keys {bad} "
                                      f"(allowed: {sorted(sub)})")
            out[k] = {kk: _number(spec_path, f"controller.{k}.{kk}", vv) for kk, vv in v.items()}
        elif isinstance(v, list):
            out[k] = tuple(_number(spec_path, f"controller.{k}", x) for x in v)
        else:
            out[k] = _number(spec_path, f"controller.{k}", v)
    loop = spec.get("loop", dict, {})
    for k in loop:
        if k not in LOOP_KEYS:
            raise RobotModelError(f"{spec_path}: [loop].{k} is unknown (allowed: {list(LOOP_KEYS)})")
    loop = {k: _number(spec_path, f"loop.{k}", v) for k, v in loop.items()}
    for k, v in loop.items():
        check_range(None, f"{spec_path}: loop.{k}", v, 0.0, what="", relation=True,
                    as_written=True)
    return out, loop


def _number(spec_path: Path, key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RobotModelError(f"{spec_path}: {key} = {v!r} must be a number")
    return float(v)


def _name2id(m: mujoco.MjModel, obj: mujoco.mjtObj, name: str, what: str, field: str,
             mjcf: Path) -> int:
    i = mujoco.mj_name2id(m, obj, name)
    if i < 0:
        raise RobotModelError(
            f"spec field {field!r} names {what} {name!r}, which {mjcf} lacks")
    return int(i)


def _can_collide(m: mujoco.MjModel, g1: int, g2: int) -> bool:
    return bool((m.geom_contype[g1] & m.geom_conaffinity[g2])
                or (m.geom_contype[g2] & m.geom_conaffinity[g1]))


def _geom_top_z(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> float:
    """Highest world z of geom ``g``'s bounding box (exact for axis-aligned primitives)."""
    c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
    rz = d.geom_xmat[g].reshape(3, 3)[2]
    return float(d.geom_xpos[g, 2] + rz @ c + np.abs(rz) @ h)


def _place_on_floor(m: mujoco.MjModel, q: np.ndarray, root_adr: int,
                    sole_sites: tuple[int, int]) -> np.ndarray:
    """Shift the root so the sole sites' midpoint is at (0, 0) and their mean z is 0."""
    d = mujoco.MjData(m)
    q = np.array(q, dtype=float)
    q[root_adr:root_adr + 3] = 0.0
    q[root_adr + 3:root_adr + 7] = (1.0, 0.0, 0.0, 0.0)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    mid = d.site_xpos[list(sole_sites)].mean(axis=0)
    q[root_adr:root_adr + 3] = -mid
    return q


#: Largest relative difference between a spec's ``mass`` and its MJCF's total body mass.
MASS_TOLERANCE = 0.02


def load_robot(name_or_path: str | Path, solver: SolverSettings | None = None) -> Robot:
    """Load a robot by name (see :func:`available_robots`) or by spec path.

    Args:
        name_or_path: a robot name, a ``spec.toml`` path or a directory holding one.
        solver: solver settings written into ``mj_model.opt``; defaults to
            ``SolverSettings()``.

    Raises:
        RobotModelError: unknown robot; a spec naming a joint/body/site/sensor the MJCF
            lacks; a geom outside the sole/fall bodies that can touch the floor; robot
            geoms that can collide with each other.
        ConfigError: a posture outside a joint range; a non-positive target.
    """
    spec_path, spec = _read_spec(name_or_path)
    solver = SolverSettings() if solver is None else solver
    mjcf_path, m = _build_model(spec, spec_path, solver)
    joints = _joints(m, spec, spec_path, mjcf_path)
    frames = _frames(m, spec, joints, spec_path, mjcf_path)
    contacts = _contact_geoms(m, frames, spec_path, mjcf_path)
    nominal, fall = _postures(m, spec, joints, spec_path, mjcf_path)
    theta_lim = _theta_lim(spec, joints, spec_path)
    sole = _sole(spec)
    controller, loop = _tuning_tables(spec, spec_path)
    state = _nominal_state(m, joints, frames, contacts, nominal, fall)
    mass, model_mass = _mass(spec, m, spec_path, mjcf_path)
    groups = joints.groups
    return Robot(
        name=spec.get("name", str), description=spec.get("description", str, ""),
        spec_path=spec_path, mjcf_path=mjcf_path,
        mass=mass, height=spec.positive("height"),
        com_height=spec.positive("com_height"), foot_width=spec.positive("foot_width"),
        theta_lim=theta_lim,
        root_body=frames.root_body, torso_body=frames.torso_body,
        root_joint=joints.root_joint, floor_geom=frames.floor_name,
        sole_bodies=frames.sole_bodies, fall_bodies=frames.fall_bodies,
        sole_sites=frames.sole_sites, push_site=frames.push_site, imu_site=frames.imu_site,
        sensors=types.MappingProxyType(frames.sensors),
        push_points=types.MappingProxyType(frames.push_points),
        left_leg=groups["left_leg"], right_leg=groups["right_leg"], waist=groups["waist"],
        left_arm=groups["left_arm"], right_arm=groups["right_arm"],
        sole=sole,
        nominal_posture=types.MappingProxyType(nominal),
        fall_posture=types.MappingProxyType(fall),
        solver=solver, controller=types.MappingProxyType(controller),
        loop=types.MappingProxyType(loop), mj_model=m,
        joint_names=joints.names, joint_id=_ro(joints.jid), qpos_adr=_ro(joints.qadr),
        dof_adr=_ro(joints.dadr), actuator_id=_ro(joints.aid),
        jnt_range=_ro(joints.jrange, float),
        root_qpos_adr=state.root_adr, root_dof_adr=int(m.jnt_dofadr[joints.rj]),
        body_id=types.MappingProxyType(frames.body_id),
        site_id=types.MappingProxyType(frames.site_id),
        sensor_adr=types.MappingProxyType(frames.sensor_adr),
        sensor_dim=types.MappingProxyType(frames.sensor_dim),
        floor_geom_id=frames.floor,
        sole_geom_ids=(_ro(contacts.sole_ids[0]), _ro(contacts.sole_ids[1])),
        fall_geom_ids=_ro(contacts.fall_ids),
        qpos0=_ro(state.qpos0, float), ctrl0=_ro(state.ctrl0, float),
        ctrl_fall=_ro(state.ctrl_fall, float),
        model_mass=model_mass, model_height=state.model_height,
        model_com_height=state.model_com_height, model_am_inertia=state.model_am_inertia,
    )


# load_robot's steps, in its order (each raises as load_robot's docstring says).

def _read_spec(name_or_path) -> tuple[Path, "_Spec"]:
    """The spec file's path and its parsed TOML."""
    spec_path = _resolve_spec_path(name_or_path)
    try:
        with open(spec_path, "rb") as f:
            return spec_path, _Spec(tomllib.load(f), spec_path)
    except tomllib.TOMLDecodeError as e:
        raise RobotModelError(f"{spec_path}: not valid TOML ({e})") from e


def _build_model(spec: "_Spec", spec_path: Path, solver: SolverSettings):
    """``(mjcf_path, MjModel)``: the spec's MJCF compiled, ``solver`` written into it."""
    mjcf_path = (spec_path.parent / spec.get("mjcf", str)).resolve()
    if not mjcf_path.is_file():
        raise RobotModelError(f"{spec_path}: MJCF file {mjcf_path} does not exist")
    try:
        m = mujoco.MjModel.from_xml_path(str(mjcf_path))
    except ValueError as e:
        raise RobotModelError(f"{mjcf_path}: MuJoCo could not compile it: {e}") from e
    solver.apply(m)
    return mjcf_path, m


class _Joints(NamedTuple):
    """The spec's [joints] resolved in the model: groups (name -> joint names), names (all,
    in group order) and per joint its id, qpos/dof address, actuator id and range (rad);
    the root (free) joint's name and id."""

    groups: dict
    names: tuple
    jid: list
    qadr: list
    dadr: list
    aid: list
    jrange: list
    root_joint: str
    rj: int


def _joints(m, spec: "_Spec", spec_path: Path, mjcf_path: Path) -> _Joints:
    """Every named joint a limited hinge with an actuator, every actuator on a named joint,
    the root a free joint."""
    J = mujoco.mjtObj.mjOBJ_JOINT
    groups = {k: spec.names(f"joints.{k}", ()) for k in
              ("left_leg", "right_leg", "waist", "left_arm", "right_arm")}
    for side in ("left_leg", "right_leg"):
        if len(groups[side]) != 6:
            raise RobotModelError(f"{spec_path}: joints.{side} must list 6 joints in the order "
                                  f"{list(LEG_JOINT_ORDER)}, got {list(groups[side])}")
    joint_names = tuple(n for k in groups for n in groups[k])
    if len(set(joint_names)) != len(joint_names):
        raise RobotModelError(f"{spec_path}: a joint is named twice in [joints]")
    jid, qadr, dadr, aid, jrange = [], [], [], [], []
    act_of_joint = {int(m.actuator_trnid[a, 0]): a for a in range(m.nu)
                    if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
    for k, names in groups.items():
        for n in names:
            j = _name2id(m, J, n, "joint", f"joints.{k}", mjcf_path)
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise RobotModelError(f"{mjcf_path}: joint {n!r} must be a hinge")
            if not m.jnt_limited[j]:
                raise RobotModelError(f"{mjcf_path}: joint {n!r} has no range")
            if j not in act_of_joint:
                raise RobotModelError(f"{mjcf_path}: joint {n!r} has no actuator")
            jid.append(j); qadr.append(m.jnt_qposadr[j]); dadr.append(m.jnt_dofadr[j])
            aid.append(act_of_joint[j]); jrange.append(m.jnt_range[j])
    for a in range(m.nu):
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT or \
                int(m.actuator_trnid[a, 0]) not in jid:
            raise RobotModelError(f"{mjcf_path}: actuator {m.actuator(a).name!r} drives a "
                                  f"joint that the spec's [joints] does not name")
    root_joint = spec.get("joints.root", str)
    rj = _name2id(m, J, root_joint, "joint", "joints.root", mjcf_path)
    if m.jnt_type[rj] != mujoco.mjtJoint.mjJNT_FREE:
        raise RobotModelError(f"{mjcf_path}: root joint {root_joint!r} must be a free joint")
    return _Joints(groups=groups, names=joint_names, jid=jid, qadr=qadr, dadr=dadr, aid=aid,
                   jrange=jrange, root_joint=root_joint, rj=rj)


class _Frames(NamedTuple):
    """The spec's bodies, sites, sensors and floor geom, by name and id."""

    root_body: str
    torso_body: str
    sole_bodies: tuple
    fall_bodies: tuple
    body_id: dict
    sole_sites: tuple
    push_site: str
    imu_site: str
    push_points: dict
    site_id: dict
    sensors: dict
    sensor_adr: dict
    sensor_dim: dict
    floor_name: str
    floor: int


def _frames(m, spec: "_Spec", joints: _Joints, spec_path: Path, mjcf_path: Path) -> _Frames:
    """The spec's [bodies], [sites] and [sensors] resolved in the model (the root joint on
    the root body)."""
    B, S = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_SITE

    def nid(obj, name, what, field):
        return _name2id(m, obj, name, what, field, mjcf_path)

    body_fields = {"bodies.root": spec.get("bodies.root", str),
                   "bodies.torso": spec.get("bodies.torso", str),
                   "bodies.sole_left": spec.get("bodies.sole_left", str),
                   "bodies.sole_right": spec.get("bodies.sole_right", str)}
    fall_bodies = spec.names("bodies.fall")
    body_id = {n: nid(B, n, "body", f) for f, n in body_fields.items()}
    body_id.update({n: nid(B, n, "body", "bodies.fall") for n in fall_bodies})
    sole_bodies = (body_fields["bodies.sole_left"], body_fields["bodies.sole_right"])
    if int(m.jnt_bodyid[joints.rj]) != body_id[body_fields["bodies.root"]]:
        raise RobotModelError(f"{mjcf_path}: root joint {joints.root_joint!r} is not on body "
                              f"{body_fields['bodies.root']!r}")

    site_fields = {f"sites.{k}": spec.get(f"sites.{k}", str)
                   for k in ("sole_left", "sole_right", "push", "imu")}
    site_id = {n: nid(S, n, "site", f) for f, n in site_fields.items()}
    push_points = _push_points(spec, site_fields["sites.push"])
    site_id.update({n: nid(S, n, "site", f"push_points.{k}") for k, n in push_points.items()})
    sole_sites = (site_fields["sites.sole_left"], site_fields["sites.sole_right"])

    sensors, sensor_adr, sensor_dim = {}, {}, {}
    for role in ("gyro", "accelerometer", "framequat"):
        n = spec.get(f"sensors.{role}", str)
        s = nid(mujoco.mjtObj.mjOBJ_SENSOR, n, "sensor", f"sensors.{role}")
        sensors[role], sensor_adr[role], sensor_dim[role] = n, int(m.sensor_adr[s]), \
            int(m.sensor_dim[s])

    floor_name = spec.get("bodies.floor_geom", str)
    floor = nid(mujoco.mjtObj.mjOBJ_GEOM, floor_name, "geom", "bodies.floor_geom")
    return _Frames(root_body=body_fields["bodies.root"], torso_body=body_fields["bodies.torso"],
                   sole_bodies=sole_bodies, fall_bodies=fall_bodies, body_id=body_id,
                   sole_sites=sole_sites, push_site=site_fields["sites.push"],
                   imu_site=site_fields["sites.imu"], push_points=push_points,
                   site_id=site_id, sensors=sensors,
                   sensor_adr=sensor_adr, sensor_dim=sensor_dim, floor_name=floor_name,
                   floor=floor)


def _push_points(spec: "_Spec", push_site: str) -> dict:
    """The spec's ``[push_points]`` (name -> site name, in order), or one point "push" at
    ``sites.push``."""
    table = spec.get("push_points", dict, None)
    if table is None:
        return {"push": push_site}
    if not table:
        raise RobotModelError(f"{spec.path}: [push_points] is empty: name at least one site "
                              f"(e.g. torso = {push_site!r}) or leave the table out")
    for k, v in table.items():
        if not isinstance(v, str):
            raise RobotModelError(f"{spec.path}: push_points.{k} = {v!r} must be a site name")
    return dict(table)


def push_point_names(name_or_path: str | Path) -> tuple[str, ...]:
    """The names of a robot's push points (``Push.point`` indexes them in this order), from
    its spec alone (no model is built)."""
    _, spec = _read_spec(name_or_path)
    return tuple(_push_points(spec, spec.get("sites.push", str)))


class _Contacts(NamedTuple):
    """Geom ids: the robot's (not the world body's), each sole's and the fall bodies' that
    can touch the floor."""

    robot_geoms: list
    sole_ids: tuple
    fall_ids: list


def _contact_geoms(m, frames: _Frames, spec_path: Path, mjcf_path: Path) -> _Contacts:
    """Contact filtering: only sole and fall bodies touch the floor (each sole with some
    geom), no robot geom pair can collide."""
    floor, sole_bodies, fall_bodies = frames.floor, frames.sole_bodies, frames.fall_bodies
    pairs = {(int(m.pair_geom1[i]), int(m.pair_geom2[i])) for i in range(m.npair)}
    robot_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    touches_floor = [g for g in robot_geoms
                     if _can_collide(m, g, floor) or (g, floor) in pairs or (floor, g) in pairs]
    sole_ids: tuple[list[int], list[int]] = ([], [])
    fall_ids = []
    for g in touches_floor:
        b = int(m.geom_bodyid[g])
        bname = m.body(b).name
        if bname in sole_bodies:
            sole_ids[sole_bodies.index(bname)].append(g)
        elif bname in fall_bodies:
            fall_ids.append(g)
        else:
            raise RobotModelError(
                f"{mjcf_path}: geom {m.geom(g).name or g!r} of body {bname!r} can touch the "
                f"floor, but {bname!r} is in neither bodies.sole nor bodies.fall of {spec_path}")
    for side, ids in zip(("left", "right"), sole_ids):
        if not ids:
            raise RobotModelError(f"{mjcf_path}: the {side} sole body has no geom that "
                                  f"collides with the floor")
    for a_i, g1 in enumerate(robot_geoms):
        for g2 in robot_geoms[a_i + 1:]:
            if _can_collide(m, g1, g2) or (g1, g2) in pairs or (g2, g1) in pairs:
                raise RobotModelError(
                    f"{mjcf_path}: robot geoms {m.geom(g1).name or g1!r} and "
                    f"{m.geom(g2).name or g2!r} can collide (self-collision must be off)")
    return _Contacts(robot_geoms=robot_geoms, sole_ids=sole_ids, fall_ids=fall_ids)


def _postures(m, spec: "_Spec", joints: _Joints, spec_path: Path, mjcf_path: Path):
    """``(nominal, fall)`` postures (joint name -> rad) within the joint ranges; the
    nominal one complete, the fall one the nominal where it names no joint."""
    def check_posture(table: str, posture: dict[str, float], complete: bool) -> None:
        for n, v in posture.items():
            if n not in joints.names:
                if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) < 0:
                    raise RobotModelError(
                        f"spec field {table}.{n} names joint {n!r}, which {mjcf_path} lacks")
                raise RobotModelError(f"{spec_path}: {table}.{n}: joint {n!r} is not listed "
                                      f"in [joints]")
            lo, hi = joints.jrange[joints.names.index(n)]
            check_range(None, f"{spec_path}: {table}.{n}", v, float(lo), float(hi), unit="rad",
                        what="", as_written=True, hint=f" (the joint range of {mjcf_path.name})")
        if complete:
            missing = [n for n in joints.names if n not in posture]
            if missing:
                raise RobotModelError(f"{spec_path}: [{table}] lacks joints {missing}")

    nominal = spec.posture("nominal")
    check_posture("nominal", nominal, complete=True)
    fall = spec.posture("fall")
    check_posture("fall", fall, complete=False)
    return nominal, {**nominal, **fall}


def _theta_lim(spec: "_Spec", joints: _Joints, spec_path: Path) -> float:
    """The root tilt limit (rad), inside every waist joint's range."""
    theta_lim = spec.positive("theta_lim")
    for n in joints.groups["waist"]:
        lo, hi = joints.jrange[joints.names.index(n)]
        if not (lo <= -theta_lim and theta_lim <= hi):
            raise ConfigError(f"{spec_path}: theta_lim = {theta_lim} rad must lie inside the "
                              f"range [{lo}, {hi}] of waist joint {n!r}")
    return theta_lim


def _sole(spec: "_Spec") -> SoleGeometry:
    """The spec's [sole] (m; ``back`` is :class:`SoleGeometry`'s ``rear``)."""
    return SoleGeometry(front=spec.positive("sole.front"), rear=spec.positive("sole.back"),
                        inner=spec.positive("sole.inner"), outer=spec.positive("sole.outer"),
                        ankle_x=spec.get("sole.ankle_x", float, 0.0),
                        ankle_height=spec.get("sole.ankle_height", float, 0.0))


class _NominalState(NamedTuple):
    """The nominal posture on the floor: root qpos address, qpos0, servo targets (nominal
    and fall), COG height (m), rotational inertia about the COM (kg m^2) and the height of
    the straight-legged robot (m)."""

    root_adr: int
    qpos0: np.ndarray
    ctrl0: np.ndarray
    ctrl_fall: np.ndarray
    model_com_height: float
    model_am_inertia: tuple
    model_height: float


def _nominal_state(m, joints: _Joints, frames: _Frames, contacts: _Contacts, nominal,
                   fall) -> _NominalState:
    """The start state: the nominal posture with its soles on the floor, and what the model
    says of it."""
    root_adr = int(m.jnt_qposadr[joints.rj])
    site_id, sole_sites = frames.site_id, frames.sole_sites
    sole_site_ids = (site_id[sole_sites[0]], site_id[sole_sites[1]])
    q = np.array(m.qpos0, dtype=float)
    for n, v in nominal.items():
        q[joints.qadr[joints.names.index(n)]] = v
    qpos0 = _place_on_floor(m, q, root_adr, sole_site_ids)

    ctrl0 = np.zeros(m.nu)
    ctrl_fall = np.zeros(m.nu)
    for i, n in enumerate(joints.names):
        ctrl0[joints.aid[i]] = nominal[n]
        ctrl_fall[joints.aid[i]] = fall[n]

    d = mujoco.MjData(m)
    d.qpos[:] = qpos0
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    root_b = frames.body_id[frames.root_body]
    model_com_height = float(d.subtree_com[root_b, 2])
    model_am_inertia = _inertia_about_com(m, d)
    # height: straight legs (every named joint at 0), soles on the floor
    d.qpos[:] = _place_on_floor(m, np.array(m.qpos0, dtype=float), root_adr, sole_site_ids)
    mujoco.mj_kinematics(m, d)
    model_height = max(_geom_top_z(m, d, g) for g in contacts.robot_geoms)
    return _NominalState(root_adr=root_adr, qpos0=qpos0, ctrl0=ctrl0, ctrl_fall=ctrl_fall,
                         model_com_height=model_com_height, model_am_inertia=model_am_inertia,
                         model_height=model_height)


def _mass(spec: "_Spec", m, spec_path: Path, mjcf_path: Path) -> tuple[float, float]:
    """``(spec mass, model mass)`` in kg. The spec's mass is the robot's published figure;
    a model far from it is a wrong MJCF (or spec), and the controller would plan with the
    wrong weight."""
    mass, model_mass = spec.positive("mass"), float(m.body_mass.sum())
    if abs(mass - model_mass) > MASS_TOLERANCE * model_mass:
        raise RobotModelError(
            f"{spec_path}: mass = {mass:g} kg, but the bodies of {mjcf_path.name} weigh "
            f"{model_mass:.4g} kg: they must agree within {MASS_TOLERANCE:.0%} (fix the "
            f"spec's mass or the MJCF's body masses)")
    return mass, model_mass


def _inertia_about_com(m, d) -> tuple:
    """(I_yy, I_xx) of the whole body about its COM (kg m^2), from the bodies' inertias
    and positions in ``d`` (after mj_kinematics + mj_comPos)."""
    com = np.asarray(d.subtree_com[0])
    inertia = np.zeros((3, 3))
    for b in range(1, m.nbody):
        rot = np.asarray(d.ximat[b]).reshape(3, 3)
        r = np.asarray(d.xipos[b]) - com
        inertia += (rot @ np.diag(m.body_inertia[b]) @ rot.T
                    + m.body_mass[b] * (r @ r * np.eye(3) - np.outer(r, r)))
    return (float(inertia[1, 1]), float(inertia[0, 0]))


# --------------------------------------------------------------------------------------
# Checking a model: what capjax needs, what is present, what is missing
# --------------------------------------------------------------------------------------
#: (axis, sign) of each leg joint role in LEG_JOINT_ORDER (robots/README.md, Conventions).
_LEG_AXES = ("z", "x", "y", "y", "y", "x")
_SENSOR_TYPES = {"gyro": mujoco.mjtSensor.mjSENS_GYRO,
                 "accelerometer": mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                 "framequat": mujoco.mjtSensor.mjSENS_FRAMEQUAT}
_REQUIRED_FIELDS = (
    "name", "mjcf", "mass", "height", "com_height", "foot_width", "theta_lim",
    "bodies.root", "bodies.torso", "bodies.sole_left", "bodies.sole_right", "bodies.fall",
    "bodies.floor_geom", "joints.root", "joints.left_leg", "joints.right_leg",
    "sites.sole_left", "sites.sole_right", "sites.push", "sites.imu",
    "sensors.gyro", "sensors.accelerometer", "sensors.framequat",
    "sole.front", "sole.back", "sole.inner", "sole.outer", "nominal")


@dataclasses.dataclass(frozen=True)
class CheckItem:
    """One line of :func:`check_robot`'s report.

    ``status``: ``"pass"``, ``"fail"`` (capjax cannot use the model as it is) or
    ``"warn"`` (it loads, but departs from robots/README.md's rules). ``hint``: what to
    change, often an MJCF snippet.
    """

    item: str
    status: str
    detail: str
    hint: str = ""

    @property
    def ok(self) -> bool:
        return self.status != "fail"


def _get(data: dict, key: str) -> Any:
    node: Any = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _axis_name(v: np.ndarray) -> str:
    """'+y', '-x', ... for a unit vector near a world axis (:func:`_axis_dir`), else the
    vector."""
    ad = _axis_dir(v)
    if ad is None:
        return "(" + ", ".join(f"{x:.2f}" for x in v) + ")"
    return ("+" if ad[1] > 0 else "-") + ad[0]


def _body_geoms_box(m: mujoco.MjModel, b: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Bounding box (lo, hi) in body ``b``'s frame of all its geoms (visual ones too)."""
    pts = []
    for g in range(m.ngeom):
        if m.geom_bodyid[g] != b or m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            continue
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.geom_quat[g])
        rot = rot.reshape(3, 3)
        c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    pts.append(m.geom_pos[g] + rot @ (c + h * np.array([sx, sy, sz])))
    if not pts:
        return None
    pts = np.array(pts)
    return pts.min(axis=0), pts.max(axis=0)


def _axis_dir(v: np.ndarray, tol_deg: float = 20.0) -> tuple[str, int] | None:
    """('x'|'y'|'z', +1|-1) of a unit vector within ``tol_deg`` of a world axis, else None
    (a 10-degree tilted hip roll axis, as on some commercial robots, still counts)."""
    i = int(np.argmax(np.abs(v)))
    if abs(v[i]) < np.cos(np.deg2rad(tol_deg)):
        return None
    return "xyz"[i], (1 if v[i] > 0 else -1)


def _leg_roles(m: mujoco.MjModel, d: mujoco.MjData, chain: list[int]) -> list[int] | None:
    """The chain's 6 hinges in LEG_JOINT_ORDER, told apart by their axes (hip: one each
    about z, x, y in any order; then knee y, ankle pitch y, ankle roll x), or None."""
    if len(chain) != 6 or any(m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in chain):
        return None
    dirs = [_axis_dir(d.xaxis[j]) for j in chain]
    if any(x is None for x in dirs):
        return None
    hip = {dirs[k][0]: chain[k] for k in range(3)}
    if set(hip) != {"x", "y", "z"} or [x[0] for x in dirs[3:]] != ["y", "y", "x"]:
        return None
    return [hip["z"], hip["x"], hip["y"], *chain[3:]]


def sole_snippet(m: mujoco.MjModel, foot: str, radius: float = 0.01) -> str:
    """MJCF lines for the 4 sole spheres and the sole site of body ``foot``, from the
    bounding box of its geoms (in the foot frame; assumes the foot's x axis points forward
    and z up with the joints at zero, as robots/README.md's conventions)."""
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, foot)
    box = _body_geoms_box(m, b) if b >= 0 else None
    if box is None:
        return f"<!-- body {foot!r} has no geoms to size a sole from -->"
    lo, hi = box
    z = lo[2] + radius
    pre = foot.removesuffix("_link").removesuffix("_foot") or foot
    lines = [f"<!-- in body {foot!r}: sole {hi[0] - lo[0]:.3f} x {hi[1] - lo[1]:.3f} m from "
             f"its geoms' bounding box; set the mesh geoms to contype=\"0\" "
             f"conaffinity=\"0\" -->"]
    for tag, x, y in (("fl", hi[0], hi[1]), ("fr", hi[0], lo[1]),
                      ("bl", lo[0], hi[1]), ("br", lo[0], lo[1])):
        lines.append(f'<geom name="{pre}_sole_{tag}" type="sphere" size="{radius:g}" '
                     f'pos="{x:.4f} {y:.4f} {z:.4f}" contype="0" conaffinity="1" '
                     f'condim="3" mass="0"/>')
    lines.append(f'<site name="{pre}_sole" pos="{(lo[0] + hi[0]) / 2:.4f} '
                 f'{(lo[1] + hi[1]) / 2:.4f} {lo[2]:.4f}" size="0.01"/>')
    return "\n".join(lines)


def position_snippet(m: mujoco.MjModel, joints: list[int], kp: float = 1000.0) -> str:
    """``<position>`` servo lines for ``joints`` (ids), ``ctrlrange`` = the joint range and
    ``forcerange`` from an existing actuator of the joint where there is one. ``kp``
    (Nm/rad) is a placeholder; kv = kp / 50 as the shipped robots (robots/README.md)."""
    lines = []
    for j in joints:
        n = m.joint(j).name
        fr = ""
        for a in range(m.nu):
            if m.actuator_trnid[a, 0] == j and m.actuator_forcelimited[a]:
                lo, hi = m.actuator_forcerange[a]
                fr = f' forcerange="{lo:g} {hi:g}"'
            elif m.actuator_trnid[a, 0] == j and m.actuator_ctrllimited[a] and \
                    m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE:
                g = m.actuator_gainprm[a, 0] or 1.0  # a motor's ctrlrange x gear is its torque
                lim = np.abs(m.actuator_ctrlrange[a] * g * m.actuator_gear[a, 0]).max()
                fr = f' forcerange="{-lim:g} {lim:g}"'
        lines.append(f'<position name="{n}" joint="{n}" kp="{kp:g}" kv="{kp / 50:g}" '
                     f'inheritrange="1"{fr}/>')
    return "\n".join(lines)


def _actuator_kind(m: mujoco.MjModel, a: int) -> str:
    """'position' for a <position> servo (fixed gain kp, affine bias -kp q - kv qdot)."""
    if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
        return "non-joint"
    gt, bt = m.actuator_gaintype[a], m.actuator_biastype[a]
    kp, b = m.actuator_gainprm[a, 0], m.actuator_biasprm[a]
    if gt == mujoco.mjtGain.mjGAIN_FIXED and bt == mujoco.mjtBias.mjBIAS_AFFINE and kp > 0 \
            and abs(b[0]) < 1e-12 and np.isclose(b[1], -kp):
        return "position"
    if gt == mujoco.mjtGain.mjGAIN_FIXED and bt == mujoco.mjtBias.mjBIAS_NONE:
        return "motor (torque)"
    if bt == mujoco.mjtBias.mjBIAS_AFFINE and abs(b[1]) < 1e-12:
        return "velocity"
    return "other"


def _find_inputs(path: str | Path) -> tuple[Path | None, Path | None, list[CheckItem]]:
    """(spec path, MJCF path, items) for a robot name, directory, spec.toml or MJCF."""
    s = str(path)
    p = Path(s).expanduser()
    if not p.exists() and not is_robot_path(s):
        try:
            p = resolve_robot(s)
        except RobotModelError as e:
            return None, None, [CheckItem("input", "fail", str(e))]
    if not p.exists():
        return None, None, [CheckItem("input", "fail", f"{p} does not exist")]
    p = p.resolve()
    if p.is_dir():
        if (p / "spec.toml").is_file():
            p = p / "spec.toml"
        else:
            xmls = sorted(p.glob("*.xml"))
            if len(xmls) != 1:
                return None, None, [CheckItem(
                    "input", "fail", f"{p} holds no spec.toml and {len(xmls)} MJCF files "
                    f"({', '.join(x.name for x in xmls) or 'none'}); pass the MJCF itself")]
            p = xmls[0]
    if p.suffix == ".toml":
        try:
            data = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as e:
            return p, None, [CheckItem("spec.toml", "fail", f"{p}: not valid TOML ({e})")]
        mj = data.get("mjcf")
        if not isinstance(mj, str):
            return p, None, [CheckItem("spec.toml", "fail", f"{p}: no 'mjcf' field naming "
                                       f"the MJCF file")]
        x = (p.parent / mj).resolve()
        if not x.is_file():
            return p, None, [CheckItem("spec.toml", "fail", f"{p}: mjcf = {mj!r}: {x} does "
                                       f"not exist")]
        return p, x, []
    # an MJCF: use the spec.toml beside it if that spec names this file
    sp = p.parent / "spec.toml"
    if sp.is_file():
        try:
            mj = tomllib.loads(sp.read_text()).get("mjcf")
        except tomllib.TOMLDecodeError:
            mj = None
        if isinstance(mj, str) and (sp.parent / mj).resolve() == p:
            return sp, p, []
    return None, p, []


def check_robot(path: str | Path) -> list[CheckItem]:
    """Check a robot model against what capjax needs (robots/README.md) and report each
    requirement as present or missing.

    ``path``: a robot name, a robot directory, its ``spec.toml`` or a bare MJCF file.
    With a spec the names it gives are checked against the MJCF and the model must load
    (:func:`load_robot` is the last item). A bare MJCF (no spec.toml beside it naming it)
    gets the model-level checks, with the feet found as the lowest bodies on either side
    of the root, and fails the spec item: capjax needs a spec.toml to sweep it. Failing
    items carry a hint, e.g. the MJCF lines of sole spheres or ``<position>`` servos.
    """
    spec_path, mjcf_path, items = _find_inputs(path)
    if mjcf_path is None:
        return items
    data: dict[str, Any] = {}
    if spec_path is not None:
        data = tomllib.loads(spec_path.read_text())
        missing = [k for k in _REQUIRED_FIELDS if _get(data, k) is None]
        items.append(CheckItem(
            "spec.toml fields", "fail" if missing else "pass",
            f"{spec_path}: missing {', '.join(missing)}" if missing
            else f"{spec_path}: every required field is present",
            "robots/README.md, 'spec.toml fields', says what each means" if missing else ""))
    else:
        items.append(CheckItem(
            "spec.toml", "fail", f"no spec.toml naming {mjcf_path.name} beside it: capjax "
            "needs one to load or sweep the robot (the items below check the MJCF alone)",
            "copy robots/chidori/spec.toml next to the MJCF and fill in the names this "
            "report finds (robots/README.md, 'Bringing your own robot')"))
    try:
        m = mujoco.MjModel.from_xml_path(str(mjcf_path))
    except ValueError as e:
        items.append(CheckItem("MJCF", "fail", f"{mjcf_path}: MuJoCo cannot compile it: {e}"))
        return items
    items.append(CheckItem("MJCF", "pass", f"{mjcf_path} compiles: {m.nbody - 1} bodies, "
                           f"{m.njnt} joints, {m.nu} actuators, {m.ngeom} geoms"))
    items += _check_model(m, data, spec_path is not None)
    if spec_path is not None and all(i.ok for i in items):
        try:
            load_robot(spec_path)
            items.append(CheckItem("load_robot", "pass", "capjax.robots.load_robot loads it"))
        except (RobotModelError, ConfigError) as e:
            items.append(CheckItem("load_robot", "fail", str(e)))
    return items


class _ModelCheck:
    """What :func:`_check_model`'s steps share: the model, its data at qpos0 (joint axes in
    the world frame), the spec's data and the items so far."""

    def __init__(self, m: mujoco.MjModel, data: dict, has_spec: bool):
        self.m, self.data, self.has_spec = m, data, has_spec
        self.items: list[CheckItem] = []
        self.add = self.items.append
        self.d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, self.d)  # joints at zero (qpos0): axes in the world frame

    def named(self, obj, key: str, what: str) -> int:
        """id of the object the spec's ``key`` names; a fail item if absent (-1)."""
        n = _get(self.data, key)
        if not isinstance(n, str):
            return -1
        i = mujoco.mj_name2id(self.m, obj, n)
        if i < 0:
            self.add(CheckItem(key, "fail", f"{what} {n!r} is not in the MJCF"))
        return i


def _check_model(m: mujoco.MjModel, data: dict, has_spec: bool) -> list[CheckItem]:
    """The check items of a model (and its spec's ``data`` where ``has_spec``), in order:
    floor, root, legs, joints, actuators, contacts, sites and sensors, postures and mass."""
    c = _ModelCheck(m, data, has_spec)
    floor = _check_floor(c)
    root_b = _check_root(c)
    if root_b < 0:
        return c.items
    feet, all_named = _check_legs(c, root_b)
    all_named = _check_joints(c, all_named)
    _check_actuators(c, all_named)
    _check_contacts(c, floor, feet)
    _check_sites_sensors(c)
    _check_postures_mass(c, all_named)
    return c.items


def _check_floor(c: _ModelCheck) -> int:
    """The floor: a plane on the world body. Returns its geom id (-1: none)."""
    m, has_spec, add, named = c.m, c.has_spec, c.add, c.named
    G = mujoco.mjtObj.mjOBJ_GEOM
    planes = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0
              and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE]
    floor = named(G, "bodies.floor_geom", "floor geom") if has_spec else \
        (planes[0] if planes else -1)
    if floor >= 0:
        ok = floor in planes
        add(CheckItem("floor", "pass" if ok else "fail",
                      f"geom {m.geom(floor).name or floor!r} is "
                      + ("a plane on the world body" if ok else "not a plane on the world body")))
    elif not has_spec:
        add(CheckItem("floor", "fail", "no plane geom on the world body",
                      '<geom name="floor" type="plane" size="0 0 0.05" contype="1" '
                      'conaffinity="0"/>  (in <worldbody>)'))
    return floor


def _check_root(c: _ModelCheck) -> int:
    """The root: a free joint on the root body. Returns the root body's id (-1: none)."""
    m, has_spec, add, named = c.m, c.has_spec, c.add, c.named
    B = mujoco.mjtObj.mjOBJ_BODY
    J = mujoco.mjtObj.mjOBJ_JOINT
    free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    root_j = named(J, "joints.root", "joint") if has_spec else (free[0] if free else -1)
    root_b = named(B, "bodies.root", "body") if has_spec else \
        (int(m.jnt_bodyid[root_j]) if root_j >= 0 else -1)
    if root_j >= 0:
        ok = root_j in free and (root_b < 0 or int(m.jnt_bodyid[root_j]) == root_b)
        add(CheckItem("root joint", "pass" if ok else "fail",
                      f"joint {m.joint(root_j).name!r} is "
                      + ("a free joint" if root_j in free else "not a free joint")
                      + f" on body {m.body(int(m.jnt_bodyid[root_j])).name!r}"))
    elif not has_spec:
        add(CheckItem("root joint", "fail", "no free joint: the robot must float",
                      '<freejoint name="root"/>  (in the pelvis body)'))
    return root_b


def _check_legs(c: _ModelCheck, root_b: int) -> tuple[dict, list[int]]:
    """Feet and legs: each foot below the root through the 6 leg hinges, by role and
    axis. Returns the feet's body ids by side and the legs' joint ids."""
    m, d, data, has_spec, add, named = c.m, c.d, c.data, c.has_spec, c.add, c.named
    B = mujoco.mjtObj.mjOBJ_BODY
    J = mujoco.mjtObj.mjOBJ_JOINT
    def lowest_body(side: int) -> int:
        best, z_best = -1, np.inf
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if b == 0 or (d.xpos[b, 1] - d.xpos[root_b, 1]) * side <= 0:
                continue
            z = d.geom_xpos[g, 2] - np.abs(d.geom_xmat[g].reshape(3, 3)[2]) @ m.geom_aabb[g, 3:] \
                + d.geom_xmat[g].reshape(3, 3)[2] @ m.geom_aabb[g, :3]
            if z < z_best:
                best, z_best = b, z
        return best

    feet = {}
    for side, key, sgn in (("left", "bodies.sole_left", 1), ("right", "bodies.sole_right", -1)):
        if has_spec:
            feet[side] = named(B, key, "body")
        else:
            feet[side] = lowest_body(sgn)
            if feet[side] >= 0:
                add(CheckItem(f"{side} foot", "pass", f"body {m.body(feet[side]).name!r} "
                              "(the lowest body on that side; set bodies.sole_"
                              f"{side} to it)"))
            else:
                add(CheckItem(f"{side} foot", "fail", "no body on that side of the root"))

    all_named: list[int] = []
    for side in ("left", "right"):
        foot = feet[side]
        if foot < 0:
            continue
        chain, b = [], foot
        while b not in (0, root_b):
            chain += [j for j in range(m.njnt) if m.jnt_bodyid[j] == b][::-1]
            b = int(m.body_parentid[b])
        chain = chain[::-1]
        if b != root_b:
            add(CheckItem(f"{side} leg joints", "fail", f"foot {m.body(foot).name!r} does not "
                          f"hang below the root body {m.body(root_b).name!r}"))
            continue
        desc = " ".join(f"{m.joint(j).name}({_axis_name(d.xaxis[j])})" for j in chain)
        by_axes = _leg_roles(m, d, chain)
        suggest = ("" if by_axes is None else f"joints.{side}_leg = ["
                   + ", ".join(f'"{m.joint(j).name}"' for j in by_axes) + "]")
        item = f"{side} leg joints"
        names = _get(data, f"joints.{side}_leg") if has_spec else None
        if has_spec and isinstance(names, list):
            ids = [mujoco.mj_name2id(m, J, str(n)) for n in names]
            absent = [n for n, i in zip(names, ids) if i < 0]
            if len(names) != 6 or absent or sorted(ids) != sorted(chain):
                add(CheckItem(item, "fail",
                              f"joints.{side}_leg lists {names}"
                              + (f"; not in the MJCF: {absent}" if absent else "")
                              + f"; the chain {m.body(root_b).name} -> {m.body(foot).name} "
                              f"is: {desc}",
                              suggest or f"list the 6 hinge joints of the chain in the order "
                              f"{', '.join(LEG_JOINT_ORDER)}"))
                continue
            order = ids
        elif by_axes is None:
            add(CheckItem(item, "fail",
                          f"the chain {m.body(root_b).name} -> {m.body(foot).name} has "
                          f"{len(chain)} joints ({desc}); capjax needs 6 hinges: 3 at the hip "
                          "(yaw, roll, pitch about z, x, y), knee and ankle pitch (y), ankle "
                          "roll (x)"))
            continue
        else:
            order = by_axes
        all_named += order
        axes = [_axis_name(d.xaxis[j]) for j in order]
        want = [f"+{a}" for a in _LEG_AXES]
        roles = ", ".join(f"{r}={m.joint(j).name}({a})" for r, j, a in
                          zip(LEG_JOINT_ORDER, order, axes))
        bad = [f"{r} is {a}, expected {w}" for r, a, w in zip(LEG_JOINT_ORDER, axes, want)
               if a != w]
        hint = ""
        if bad:
            hint = ("robots/README.md, Conventions: pitch about +y, roll about +x, yaw about "
                    "+z; a flipped axis flips the sign of that joint's postures"
                    + (f"; by their axes: {suggest}" if suggest and by_axes != order else ""))
        if order != [j for j in chain if j in order]:
            bad.append("the kinematic order from the pelvis is "
                       + ", ".join(m.joint(j).name for j in chain) + " (capjax's models: hip "
                       "yaw, roll, pitch; load_robot accepts another hip order, the "
                       "whole-body IK being numeric)")
        if not bad:
            add(CheckItem(item, "pass", roles))
        else:
            add(CheckItem(item, "warn", f"{roles}: {'; '.join(bad)}",
                          hint or (suggest if not has_spec else "")))
    return feet, all_named


def _check_joints(c: _ModelCheck, all_named: list[int]) -> list[int]:
    """The other named joints (without a spec: every hinge) limited hinges; theta_lim
    inside the waist's ranges. Returns every named joint's id."""
    m, data, has_spec, add, named = c.m, c.data, c.has_spec, c.add, c.named
    J = mujoco.mjtObj.mjOBJ_JOINT
    if has_spec:
        for k in ("waist", "left_arm", "right_arm"):
            names = _get(data, f"joints.{k}") or []
            ids = [mujoco.mj_name2id(m, J, str(n)) for n in names]
            absent = [n for n, i in zip(names, ids) if i < 0]
            if absent:
                add(CheckItem(f"joints.{k}", "fail", f"not in the MJCF: {absent}"))
            all_named += [i for i in ids if i >= 0]
    else:
        all_named = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    bad = [m.joint(j).name for j in all_named if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE
           or not m.jnt_limited[j]]
    add(CheckItem("joint types and ranges", "fail" if bad else "pass",
                  f"not a limited hinge: {bad}" if bad
                  else f"{len(all_named)} {'named ' if has_spec else ''}joints are limited hinges",
                  'hinges need range="lo hi" (rad)' if bad else ""))
    waist = [mujoco.mj_name2id(m, J, str(n)) for n in (_get(data, "joints.waist") or [])]
    tl = _get(data, "theta_lim")
    if has_spec and isinstance(tl, (int, float)) and waist:
        out = [m.joint(j).name for j in waist if j >= 0 and m.jnt_limited[j]
               and not (m.jnt_range[j, 0] <= -tl and tl <= m.jnt_range[j, 1])]
        add(CheckItem("theta_lim", "fail" if out else "pass",
                      f"theta_lim = {tl} rad lies outside the range of {out}" if out
                      else f"theta_lim = {tl} rad lies inside every waist range"))
    return all_named


def _check_actuators(c: _ModelCheck, all_named: list[int]) -> None:
    """One position servo per named joint, no other actuator, ctrlrange = joint range."""
    m, has_spec, add, named = c.m, c.has_spec, c.add, c.named
    servo, others = {}, []
    for a in range(m.nu):
        kind = _actuator_kind(m, a)
        j = int(m.actuator_trnid[a, 0]) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT \
            else -1
        if kind == "position" and j in all_named and j not in servo:
            servo[j] = a
        else:
            others.append((a, kind, j))
    lacking = [j for j in all_named if j not in servo]
    if lacking:
        kinds = {}
        for a, kind, j in others:
            if j in lacking:
                kinds.setdefault(kind, []).append(m.joint(j).name)
        det = "; ".join(f"{k}: {', '.join(v)}" for k, v in kinds.items())
        bare = [m.joint(j).name for j in lacking if not any(jj == j for _, _, jj in others)]
        if bare:
            det += ("; " if det else "") + f"no actuator: {', '.join(bare)}"
        add(CheckItem("position servos", "fail",
                      f"{len(lacking)} of {len(all_named)} joints lack a <position> servo ({det})",
                      "replace them (kp/kv are placeholders; the shipped robots' gains are in "
                      "robots/README.md):\n" + position_snippet(m, lacking)))
    else:
        kp = [m.actuator_gainprm[a, 0] for a in servo.values()]
        add(CheckItem("position servos", "pass", f"every {'named ' if has_spec else ''}joint "
                      f"has one <position> servo (kp {min(kp):g}-{max(kp):g} Nm/rad)"))
    extra = [m.actuator(a).name or str(a) for a, _, j in others if j not in lacking]
    if extra:
        add(CheckItem("other actuators", "fail", f"{extra} drive no named joint or are a "
                      "second actuator of one (capjax drives every actuator from its joint "
                      "targets)", "remove them"))
    nolim = [m.joint(j).name for j, a in servo.items() if not m.actuator_ctrllimited[a]
             or not np.allclose(m.actuator_ctrlrange[a], m.jnt_range[j], atol=1e-6)]
    if servo and nolim:
        add(CheckItem("servo ctrlrange", "warn", f"ctrlrange differs from the joint range: "
                      f"{nolim}", 'inheritrange="1" on the <position> servos'))


def _check_contacts(c: _ModelCheck, floor: int, feet: dict) -> None:
    """Contacts: 4 coplanar corner spheres per sole matching the spec's [sole], only sole
    and fall bodies on the floor, no mesh collisions, no self-collision."""
    m, d, data, has_spec, add, named = c.m, c.d, c.data, c.has_spec, c.add, c.named
    B = mujoco.mjtObj.mjOBJ_BODY
    S = mujoco.mjtObj.mjOBJ_SITE
    pairs = {(int(m.pair_geom1[i]), int(m.pair_geom2[i])) for i in range(m.npair)}
    robot_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]

    def collides(g1: int, g2: int) -> bool:
        return _can_collide(m, g1, g2) or (g1, g2) in pairs or (g2, g1) in pairs

    touching = [g for g in robot_geoms if floor >= 0 and collides(g, floor)]
    fall_names = _get(data, "bodies.fall") or []
    fall_ids = [mujoco.mj_name2id(m, B, str(n)) for n in fall_names]
    absent = [n for n, i in zip(fall_names, fall_ids) if i < 0]
    if absent:
        add(CheckItem("bodies.fall", "fail", f"not in the MJCF: {absent}"))
    site_key = {"left": "sites.sole_left", "right": "sites.sole_right"}
    sole_sites = {}
    for side in ("left", "right"):
        foot = feet[side]
        if foot < 0:
            continue
        fname = m.body(foot).name
        gs = [g for g in touching if m.geom_bodyid[g] == foot]
        site = named(S, site_key[side], "site") if has_spec else -1
        sole_sites[side] = site
        hint = "4 corner spheres:\n" + sole_snippet(m, fname)
        if not gs:
            add(CheckItem(f"{side} sole contacts", "fail", f"no geom of {fname!r} collides "
                          "with the floor", hint))
            continue
        types = [mujoco.mjtGeom(int(m.geom_type[g])).name.removeprefix("mjGEOM_").lower()
                 for g in gs]
        spheres = [g for g in gs if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
        if len(spheres) != 4 or len(gs) != 4:
            add(CheckItem(f"{side} sole contacts", "warn", f"{fname!r} touches the floor "
                          f"through {len(gs)} geoms ({', '.join(types)}); robots/README.md "
                          "asks for 4 corner spheres (MJX's sphere-plane contact is the "
                          "cheapest, and the contact polygon is then the sole rectangle)",
                          hint))
            continue
        bottoms = np.array([d.geom_xpos[g, 2] - m.geom_size[g, 0] for g in gs])
        status = "pass" if np.ptp(bottoms) < 1e-3 else "warn"
        msg = (f"{fname!r}: 4 spheres (radius {m.geom_size[gs[0], 0]:g} m), bottoms "
               + ("coplanar" if status == "pass" else
                  f"{np.ptp(bottoms) * 1000:.1f} mm apart (want coplanar within 1 mm)"))
        if site >= 0:
            # sphere centres in the sole-site frame vs the spec's sole rectangle
            rot = d.site_xmat[site].reshape(3, 3)
            loc = np.array([rot.T @ (d.geom_xpos[g] - d.site_xpos[site]) for g in gs])
            dz = float(bottoms.mean() - d.site_xpos[site, 2])
            msg += f"; sole site {m.site(site).name!r} {dz * 1000:+.1f} mm from their bottoms"
            if abs(dz) > 1e-3:
                status = "warn"
            sole = {k: _get(data, f"sole.{k}") for k in ("front", "back", "inner", "outer")}
            if all(isinstance(v, (int, float)) for v in sole.values()):
                sgn = 1.0 if side == "left" else -1.0
                y_in, y_out = (-sole["inner"], sole["outer"])
                got = (loc[:, 0].max(), -loc[:, 0].min(),
                       -(sgn * loc[:, 1]).min(), (sgn * loc[:, 1]).max())
                want = (sole["front"], sole["back"], -y_in, y_out)
                msg += (f"; corners front/back/inner/outer {got[0]:.3f}/{got[1]:.3f}/"
                        f"{got[2]:.3f}/{got[3]:.3f} m (spec [sole] {want[0]:g}/{want[1]:g}/"
                        f"{want[2]:g}/{want[3]:g})")
                if np.max(np.abs(np.subtract(got, want))) > 5e-3:
                    status = "warn"
                    msg += ": differ by more than 5 mm"
            if int(m.site_bodyid[site]) != foot:
                status = "warn"
                msg += f"; the site is not on {fname!r}"
        add(CheckItem(f"{side} sole contacts", status, msg,
                      "" if status == "pass" else hint))
    allowed = set(feet.values()) | set(fall_ids)
    stray = [g for g in touching if int(m.geom_bodyid[g]) not in allowed]
    if floor >= 0:
        if stray:
            desc = ", ".join(f"{m.geom(g).name or '#' + str(g)} "
                             f"({m.body(int(m.geom_bodyid[g])).name})"
                             for g in stray[:12]) + (" ..." if len(stray) > 12 else "")
            # without a spec the fall bodies are unknown: these are candidates for them
            add(CheckItem("floor-touching geoms", "fail" if has_spec else "warn",
                          f"{len(stray)} geoms outside the sole "
                          + ("and fall bodies" if has_spec else "bodies") + f" can touch the "
                          f"floor: {desc}",
                          'set contype="0" conaffinity="0" on them (visual/mass geoms), or '
                          "list their bodies in bodies.fall (massless primitives there: a "
                          "floor contact is a fall)"))
        else:
            add(CheckItem("floor-touching geoms", "pass", "only sole"
                          + (" and fall" if has_spec else "") + " bodies can touch the floor"))
    meshes = [g for g in touching if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    if meshes:
        add(CheckItem("mesh collisions", "warn", f"{len(meshes)} mesh geoms collide with the "
                      "floor: MJX's convex-mesh path is far costlier than sphere/capsule-plane",
                      "collide through primitives; keep meshes visual (contype=conaffinity=0)"))
    if has_spec and not absent:
        fall_g = [g for g in touching if int(m.geom_bodyid[g]) in fall_ids]
        add(CheckItem("fall contacts", "pass" if fall_g else "warn",
                      f"{len(fall_g)} geoms on bodies.fall can touch the floor" if fall_g else
                      "no geom of bodies.fall can touch the floor: falls are detected by the "
                      "COM height only", "" if fall_g else
                      "add massless capsules/spheres (contype 0, conaffinity 1) on the pelvis, "
                      "torso, head"))
    selfc = [(g1, g2) for i, g1 in enumerate(robot_geoms) for g2 in robot_geoms[i + 1:]
             if collides(g1, g2)]
    if selfc:
        ex = ", ".join(f"{m.geom(a).name or a}/{m.geom(b).name or b}" for a, b in selfc[:6])
        add(CheckItem("self-collision", "fail", f"{len(selfc)} robot geom pairs can collide "
                      f"({ex}{' ...' if len(selfc) > 6 else ''})",
                      "robot geoms: contype=\"0\"; only the floor has contype=\"1\" "
                      "conaffinity=\"0\""))
    else:
        add(CheckItem("self-collision", "pass", "no two robot geoms can collide"))


def _check_sites_sensors(c: _ModelCheck) -> None:
    """The push and IMU sites, the IMU's sensors on its site."""
    m, data, has_spec, add, named = c.m, c.data, c.has_spec, c.add, c.named
    S = mujoco.mjtObj.mjOBJ_SITE
    if has_spec:
        for k in ("push", "imu"):
            i = named(S, f"sites.{k}", "site")
            if i >= 0:
                add(CheckItem(f"sites.{k}", "pass", f"site {m.site(i).name!r} on body "
                              f"{m.body(int(m.site_bodyid[i])).name!r}"))
        imu = mujoco.mj_name2id(m, S, str(_get(data, "sites.imu")))
        for role, typ in _SENSOR_TYPES.items():
            i = named(mujoco.mjtObj.mjOBJ_SENSOR, f"sensors.{role}", "sensor")
            if i < 0:
                continue
            okt = m.sensor_type[i] == typ
            on = int(m.sensor_objid[i]) == imu and m.sensor_objtype[i] == mujoco.mjtObj.mjOBJ_SITE
            add(CheckItem(f"sensors.{role}", "pass" if okt and on else ("fail" if not okt
                                                                         else "warn"),
                          f"sensor {m.sensor(i).name!r} is "
                          + ("" if okt else "not ") + ("an " if role[0] == "a" else "a ") + role
                          + (" on sites.imu" if on else " not on sites.imu")))
    else:
        sites = [m.site(i).name for i in range(m.nsite)]
        add(CheckItem("sites", "fail" if not sites else "warn",
                      f"named sites: {', '.join(sites) or 'none'}; capjax needs a sole site "
                      "per foot (centre of the sole's bottom face), a push site on the torso "
                      "and an IMU site on the pelvis",
                      "sole sites: see the sole contacts item; <site name=\"imu\"/> in the pelvis, "
                      "<site name=\"push_point\" pos=\"...\"/> in the torso"))
        have = {r: [m.sensor(i).name for i in range(m.nsensor) if m.sensor_type[i] == t]
                for r, t in _SENSOR_TYPES.items()}
        miss = [r for r, v in have.items() if not v]
        add(CheckItem("IMU sensors", "fail" if miss else "pass",
                      (f"missing: {', '.join(miss)}; " if miss else "")
                      + "; ".join(f"{r}: {', '.join(v)}" for r, v in have.items() if v),
                      '<sensor><gyro name="imu_gyro" site="imu"/><accelerometer '
                      'name="imu_acc" site="imu"/><framequat name="imu_quat" objtype="site" '
                      'objname="imu"/></sensor>' if miss else ""))


def _check_postures_mass(c: _ModelCheck, all_named: list[int]) -> None:
    """The [nominal] (complete) and [fall] postures within the joint ranges; the spec's
    mass against the MJCF's."""
    m, data, has_spec, add, named = c.m, c.data, c.has_spec, c.add, c.named
    if has_spec:
        jn = {m.joint(j).name: j for j in all_named}
        for table, complete in (("nominal", True), ("fall", False)):
            post = _get(data, table) or {}
            bad = []
            for n, v in post.items():
                j = jn.get(n)
                if j is None:
                    bad.append(f"{n} is not a named joint")
                elif not isinstance(v, (int, float)) or m.jnt_limited[j] and \
                        not m.jnt_range[j, 0] <= v <= m.jnt_range[j, 1]:
                    bad.append(f"{n} = {v} outside [{m.jnt_range[j, 0]:g}, "
                               f"{m.jnt_range[j, 1]:g}]")
            if complete:
                bad += [f"{n} missing" for n in jn if n not in post]
            add(CheckItem(f"[{table}] posture", "fail" if bad else "pass",
                          "; ".join(bad[:8]) + (" ..." if len(bad) > 8 else "") if bad
                          else f"{len(post)} joints, all in range"))
    mass = float(m.body_mass.sum())
    want = _get(data, "mass")
    if has_spec and isinstance(want, (int, float)) and want > 0:
        ok = abs(mass - want) <= 0.02 * want
        add(CheckItem("mass", "pass" if ok else "fail",
                      f"MJCF {mass:.2f} kg, spec {want:g} kg"
                      + ("" if ok else " (differ by more than 2 %)"),
                      "" if ok else "the controller's LIPM uses the spec's mass; make them agree"))
    else:
        add(CheckItem("mass", "pass", f"MJCF {mass:.2f} kg (spec mass = {mass:.1f})"))


def format_check(items: list[CheckItem]) -> str:
    """The report of :func:`check_robot` as text, one line per item, hints indented."""
    w = max(len(i.item) for i in items)
    lines = []
    for i in items:
        lines.append(f"{i.status.upper():4}  {i.item:<{w}}  {i.detail}")
        if i.hint and i.status != "pass":
            pad = " " * (w + 6)
            lines += [pad + ("  -> " if k == 0 else "     ") + h
                      for k, h in enumerate(i.hint.splitlines())]
    nf = sum(i.status == "fail" for i in items)
    nw = sum(i.status == "warn" for i in items)
    lines.append(f"{'FAIL' if nf else 'PASS'}: {nf} missing or wrong, {nw} warnings, "
                 f"{len(items) - nf - nw} satisfied")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------
# Converting a model (a first draft for the user to refine)
# --------------------------------------------------------------------------------------
#: Servo stiffness per kg of robot mass (Nm/rad/kg) of the shipped robots' main joints
#: (chidori 10000 at 67 kg, jaxon 20000 at 127 kg), and each role's share of it.
KP_PER_KG = 150.0
_KP_SHARE = {"hip_yaw": 0.3, "hip_roll": 1.0, "hip_pitch": 1.0, "knee": 1.0,
             "ankle_pitch": 0.8, "ankle_roll": 0.8, "waist": 1.0, "other": 0.25}


def convert_robot(mjcf: str | Path, out_dir: str | Path, *, name: str | None = None,
                  kp_per_kg: float = KP_PER_KG) -> Path:
    """Write a capjax robot directory (MJCF + spec.toml) converted from ``mjcf``.

    A first draft to check and refine (robots/README.md, 'Bringing your own robot'),
    made for a mujoco_menagerie-style humanoid: every robot geom stops colliding (meshes
    stay as visuals); a floor plane is added if there is none; each foot (the lowest body
    on either side of the root) gets 4 sole spheres at the corners of its geoms' bounding
    box and a sole site; massless fall spheres go on the root and on the torso; every
    actuator is replaced by a ``<position>`` servo on every hinge (kp = ``kp_per_kg`` x
    mass x the role's share, kv = kp / 50, the force limit of the joint's old motor or its
    ``actuatorfrcrange``; joints without armature get 0.05 kg m^2); an IMU site and
    sensors go on the root. The spec names all this, sorts the hinges into legs (by
    their axes), waist (between root and torso) and arms (the rest, by side), and takes
    mass, height, COM height and the sole from the converted model. Returns the spec path.

    Raises:
        RobotModelError: the model has no free joint, or a leg is not 6 hinges of the
            kinds capjax needs.
    """
    src = Path(mjcf).resolve()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    name = name or out.name
    try:
        m = mujoco.MjModel.from_xml_path(str(src))
        sp = mujoco.MjSpec.from_file(str(src))
    except ValueError as e:
        raise RobotModelError(f"{src}: MuJoCo could not compile it: {e}") from e
    lay = _humanoid_layout(m, src)
    edits = _convert_spec(sp, m, src, lay, kp_per_kg)
    try:
        m2 = sp.compile()
    except ValueError as e:
        raise RobotModelError(f"{src}: the converted model does not compile: {e}") from e
    xml_path = out / f"{name}.xml"
    xml_path.write_text(sp.to_xml())
    text = _converted_spec_text(m, m2, src, out, name, xml_path, lay, edits)
    spec_path = out / "spec.toml"
    spec_path.write_text(text)
    # (the heights are the converted model's, which load_robot measures)
    rob = load_robot(spec_path)
    text = text.replace("height = 1.0             # m, replaced below by the model's value",
                        f"height = {rob.model_height:.3f}   # m, the model's (straight legs)")
    text = text.replace("com_height = 0.5         # m, replaced below by the model's value",
                        f"com_height = {rob.model_com_height:.3f}   # m, the model's, nominal")
    spec_path.write_text(text)
    return spec_path


# convert_robot's steps: the humanoid's layout found on the compiled model, the edits on
# its MjSpec, the spec.toml of the converted model.

class _Layout(NamedTuple):
    """A humanoid's parts (ids in the source model): root joint and body, the feet (the
    lowest body on either side), each leg's 6 hinges in LEG_JOINT_ORDER, the torso, the
    waist and arm hinges, the total mass (kg)."""

    root_j: int
    root_b: int
    feet: dict
    legs: dict
    torso: int
    waist: list
    arms: dict
    mass: float


def _humanoid_layout(m, src: Path) -> _Layout:
    """Analysis on the compiled model: feet, legs (by their axes), torso, waist, arms."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if not free:
        raise RobotModelError(f"{src}: no free joint (the robot must float)")
    root_j = free[0]
    root_b = int(m.jnt_bodyid[root_j])

    def lowest(side: int) -> int:
        best, zb = -1, np.inf
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if b == 0 or (d.xpos[b, 1] - d.xpos[root_b, 1]) * side <= 0:
                continue
            r = d.geom_xmat[g].reshape(3, 3)[2]
            z = d.geom_xpos[g, 2] + r @ m.geom_aabb[g, :3] - np.abs(r) @ m.geom_aabb[g, 3:]
            if z < zb:
                best, zb = b, z
        if best < 0:
            raise RobotModelError(f"{src}: no body on the {'left' if side > 0 else 'right'}")
        return best

    def chain_of(b: int) -> list[int]:
        ch = []
        while b not in (0, root_b):
            ch += [j for j in range(m.njnt) if m.jnt_bodyid[j] == b][::-1]
            b = int(m.body_parentid[b])
        return ch[::-1]

    feet = {"left": lowest(1), "right": lowest(-1)}
    legs = {}
    for side, f in feet.items():
        roles = _leg_roles(m, d, chain_of(f))
        if roles is None:
            raise RobotModelError(
                f"{src}: the {side} leg ({m.body(root_b).name} -> {m.body(f).name}) is not "
                f"6 hinges (hip yaw/roll/pitch, knee, ankle pitch, ankle roll); `capjax "
                f"robot check {src}` shows its joints")
        legs[side] = roles
    leg_joints = {j for v in legs.values() for j in v}
    leg_bodies = {int(m.jnt_bodyid[j]) for j in leg_joints} | set(feet.values())
    # torso: the heaviest subtree hanging off the root outside the legs
    kids = [b for b in range(1, m.nbody) if int(m.body_parentid[b]) == root_b
            and b not in leg_bodies]
    sub = np.zeros(m.nbody)
    for b in range(m.nbody - 1, 0, -1):
        sub[b] += m.body_mass[b]
        sub[int(m.body_parentid[b])] += sub[b]
    torso = root_b
    if kids:
        top = max(kids, key=lambda b: sub[b])
        torso = top  # descend through light waist links to the body carrying the mass
        while True:
            ch = [b for b in range(1, m.nbody) if int(m.body_parentid[b]) == torso]
            if not ch:
                break
            heavy = max(ch, key=lambda b: sub[b])
            if m.body_mass[torso] >= 0.5 * sub[torso] or sub[heavy] < 0.5 * sub[torso]:
                break
            torso = heavy
    waist = [j for j in chain_of(torso) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE] \
        if torso != root_b else []
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    rest = [j for j in hinges if j not in leg_joints and j not in waist]
    arms = {"left": [j for j in rest if d.xanchor[j, 1] - d.xpos[root_b, 1] > 0.01],
            "right": [j for j in rest if d.xanchor[j, 1] - d.xpos[root_b, 1] < -0.01]}
    waist += [j for j in rest if j not in arms["left"] and j not in arms["right"]]
    return _Layout(root_j=root_j, root_b=root_b, feet=feet, legs=legs, torso=torso,
                   waist=waist, arms=arms, mass=float(m.body_mass.sum()))


def _force_limit(m, j: int, mass: float) -> float:
    """N m: the largest torque of joint ``j``'s old actuators, else its actuatorfrcrange."""
    lim = 0.0
    for a in range(m.nu):
        if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a, 0] == j:
            if m.actuator_forcelimited[a]:
                lim = max(lim, float(np.abs(m.actuator_forcerange[a]).max()))
            elif m.actuator_ctrllimited[a]:
                g = m.actuator_gainprm[a, 0] or 1.0
                lim = max(lim, float(np.abs(m.actuator_ctrlrange[a] * g
                                            * m.actuator_gear[a, 0]).max()))
    if m.jnt_actfrclimited[j]:
        lim = lim or float(np.abs(m.jnt_actfrcrange[j]).max())
    return lim or 2.0 * mass * 9.81 * 0.2  # nothing given: twice the body weight x 0.2 m


def _role(lay: _Layout, j: int) -> str:
    """Joint ``j``'s role: a LEG_JOINT_ORDER name, "waist" or "other"."""
    for v in lay.legs.values():
        if j in v:
            return LEG_JOINT_ORDER[v.index(j)]
    return "waist" if j in lay.waist else "other"


class _Edits(NamedTuple):
    """What the conversion named: the root joint, the floor geom, each sole site, the fall
    bodies and the servo-driven joints (ids in the source model, spec order)."""

    root_name: str
    floor_name: str
    sole_sites: dict
    fall: list
    named: list


def _convert_spec(sp, m, src: Path, lay: _Layout, kp_per_kg: float) -> _Edits:
    """The edits on the source's MjSpec (in place): asset paths, contacts, floor, sole
    spheres and sites, fall spheres, position servos, the IMU and push sites, sensors."""
    root_b, torso, feet, mass = lay.root_b, lay.torso, lay.feet, lay.mass
    for attr in ("meshdir", "texturedir"):  # the converted file lives elsewhere
        v = getattr(sp, attr)
        setattr(sp, attr, str((src.parent / v).resolve()) if v else str(src.parent))
    root_name = m.joint(lay.root_j).name
    if not root_name:  # the spec must name it
        root_name = "root"
        (fj,) = [j for j in sp.joints if j.type == mujoco.mjtJoint.mjJNT_FREE and not j.name][:1]
        fj.name = root_name
    world_planes = [g for g in sp.worldbody.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]
    for g in sp.geoms:
        if g.parent.name != sp.worldbody.name:
            g.contype, g.conaffinity = 0, 0
    if world_planes:
        floor = world_planes[0]
        if not floor.name:
            floor.name = "floor"
    else:
        floor = sp.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                      size=[0, 0, 0.05])
    floor.contype, floor.conaffinity = 1, 0
    body = {b.name: b for b in sp.bodies}
    r = 0.01
    sole_sites = {}
    for side, f in feet.items():
        lo, hi = _body_geoms_box(m, f)
        fb = body[m.body(f).name]
        for tag, x, y in (("fl", hi[0], hi[1]), ("fr", hi[0], lo[1]), ("bl", lo[0], hi[1]),
                          ("br", lo[0], lo[1])):
            fb.add_geom(name=f"{side[0]}_sole_{tag}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                        size=[r, 0, 0], pos=[x, y, lo[2] + r], contype=0, conaffinity=1,
                        condim=3, density=0.0, group=3)
        sole_sites[side] = f"{side[0]}_sole"
        fb.add_site(name=sole_sites[side], pos=[(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]],
                    size=[0.01, 0, 0])
    fall = [m.body(root_b).name] + ([m.body(torso).name] if torso != root_b else [])
    for bname in fall:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, bname)
        box = _body_geoms_box(m, b)
        c = np.zeros(3) if box is None else (box[0] + box[1]) / 2
        rad = 0.05 if box is None else float(max(0.03, 0.5 * np.min(box[1] - box[0])))
        body[bname].add_geom(name=f"{bname}_fall", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                             size=[rad, 0, 0], pos=list(c), contype=0, conaffinity=1,
                             density=0.0, group=3)
    for a in list(sp.actuators):
        sp.delete(a)
    named = [*lay.legs["left"], *lay.legs["right"], *lay.waist, *lay.arms["left"],
             *lay.arms["right"]]
    jspec = {j.name: j for j in sp.joints}
    for j in named:
        jn = m.joint(j).name
        kp = float(round(kp_per_kg * mass * _KP_SHARE[_role(lay, j)]))
        fl = _force_limit(m, j, mass)
        a = sp.add_actuator(name=jn, target=jn, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_position(kp=kp, kv=kp / 50.0)
        a.inheritrange = 1.0
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-fl, fl]
        if m.dof_armature[m.jnt_dofadr[j]] <= 0.0:
            jspec[jn].armature = 0.05
    rb = body[m.body(root_b).name]
    rb.add_site(name="imu", pos=[0, 0, 0], size=[0.01, 0, 0])
    tb = body[m.body(torso).name]
    tb.add_site(name="push_point", pos=list(m.body_ipos[torso]), size=[0.015, 0, 0])
    S = mujoco.mjtSensor
    for sname, typ in (("imu_gyro", S.mjSENS_GYRO), ("imu_acc", S.mjSENS_ACCELEROMETER),
                       ("imu_quat", S.mjSENS_FRAMEQUAT)):
        sp.add_sensor(name=sname, type=typ, objtype=mujoco.mjtObj.mjOBJ_SITE, objname="imu")
    sp.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    return _Edits(root_name=root_name, floor_name=floor.name, sole_sites=sole_sites,
                  fall=fall, named=named)


def _converted_spec_text(m, m2, src: Path, out: Path, name: str, xml_path: Path,
                         lay: _Layout, edits: _Edits) -> str:
    """spec.toml of the converted model ``m2`` (the heights placeholders, which
    convert_robot replaces by what load_robot measures)."""
    feet, legs, waist, arms = lay.feet, lay.legs, lay.waist, lay.arms
    sole_sites, fall = edits.sole_sites, edits.fall
    d2 = mujoco.MjData(m2)
    mujoco.mj_kinematics(m2, d2)
    sid = [mujoco.mj_name2id(m2, mujoco.mjtObj.mjOBJ_SITE, sole_sites[s]) for s in feet]
    lo, hi = _body_geoms_box(m, feet["left"])
    half_l, half_w = (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2
    ankle = legs["left"][5]
    rel = d2.site_xmat[sid[0]].reshape(3, 3).T @ (d2.xanchor[ankle] - d2.site_xpos[sid[0]])

    def posture() -> dict[str, float]:
        post = {}
        for j in edits.named:
            v = {"hip_pitch": -0.25, "knee": 0.5, "ankle_pitch": -0.25}.get(_role(lay, j), 0.0)
            lo_, hi_ = m.jnt_range[j] if m.jnt_limited[j] else (-np.inf, np.inf)
            post[m.joint(j).name] = float(np.clip(v, lo_, hi_))
        return post

    wr = [m.jnt_range[j] for j in waist if m.jnt_limited[j]]
    theta = 0.3 if not wr else float(min(0.3, 0.8 * min(min(-a, b) for a, b in wr)))
    q = lambda names: "[" + ", ".join(f'"{m.joint(j).name}"' for j in names) + "]"  # noqa: E731
    nominal = posture()
    return f'''# Converted by capjax.robots.convert_robot from {src}: a first draft.
# Check it with `capjax robot check {out}`, then review the servo gains, the nominal
# posture and the fall bodies (robots/README.md, 'Bringing your own robot').
name = "{name}"
mjcf = "{xml_path.name}"
description = "converted from {src.name}"
mass = {lay.mass:.3f}          # kg, the MJCF's total
height = 1.0             # m, replaced below by the model's value
com_height = 0.5         # m, replaced below by the model's value
foot_width = {abs(d2.site_xpos[sid[0], 1] - d2.site_xpos[sid[1], 1]):.4f}
theta_lim = {max(theta, 0.01):.3f}       # rad, inside every waist range

[bodies]
root = "{m.body(lay.root_b).name}"
torso = "{m.body(lay.torso).name}"
sole_left = "{m.body(feet['left']).name}"
sole_right = "{m.body(feet['right']).name}"
floor_geom = "{edits.floor_name}"
fall = [{", ".join(f'"{b}"' for b in fall)}]

[joints]
root = "{edits.root_name}"
left_leg = {q(legs["left"])}
right_leg = {q(legs["right"])}
waist = {q(waist)}
left_arm = {q(arms["left"])}
right_arm = {q(arms["right"])}

[sites]
sole_left = "{sole_sites['left']}"
sole_right = "{sole_sites['right']}"
push = "push_point"
imu = "imu"

[sensors]
gyro = "imu_gyro"
accelerometer = "imu_acc"
framequat = "imu_quat"

[sole]
front = {half_l:.4f}
back = {half_l:.4f}
inner = {half_w:.4f}
outer = {half_w:.4f}
ankle_x = {rel[0]:.4f}
ankle_height = {rel[2]:.4f}

[nominal]  # rad: knees bent, hip and ankle pitch half of it (+y axes); check and adjust
''' + "".join(f"{k} = {v:g}\n" for k, v in nominal.items())
