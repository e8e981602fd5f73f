"""Robot models: MJCF + TOML spec -> a frozen :class:`Robot` with resolved indices.

Each robot lives in ``robots/<name>/`` at the repository root: an MJCF file (primitive
geoms only) and a ``spec.toml`` that names the joints, bodies, sites and sensors the
controller needs, the sole rectangle, the nominal and fall postures and a few targets
(mass, height, COM height, ``theta_lim``). ``robots/README.md`` documents every field.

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
import tomllib
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from capjax.errors import ConfigError, RobotModelError

__all__ = [
    "LEG_JOINT_ORDER",
    "ROBOTS_DIR",
    "Robot",
    "SoleGeometry",
    "SolverSettings",
    "available_robots",
    "load_robot",
    "mjx_model",
]

#: Directory holding one sub-directory per robot (``<name>/spec.toml`` + MJCF).
ROBOTS_DIR: Path = Path(__file__).resolve().parent.parent / "robots"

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
        if not self.timestep > 0.0:
            raise ConfigError(f"SolverSettings.timestep = {self.timestep} s must be > 0")
        if self.iterations < 1:
            raise ConfigError(f"SolverSettings.iterations = {self.iterations} must be >= 1")
        if self.ls_iterations < 1:
            raise ConfigError(
                f"SolverSettings.ls_iterations = {self.ls_iterations} must be >= 1")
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
class SoleGeometry:
    """Sole rectangle in the sole-site frame (m); ``inner`` points to the other foot."""

    front: float
    back: float
    inner: float
    outer: float
    ankle_x: float = 0.0        # ankle axis x in the sole-site frame (m)
    ankle_height: float = 0.0   # ankle axis height above the sole bottom (m)

    def rect(self, side: str) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the sole of ``side`` ("left"/"right")."""
        if side == "left":
            return (-self.back, self.front, -self.inner, self.outer)
        if side == "right":
            return (-self.back, self.front, -self.outer, self.inner)
        raise ConfigError(f"side = {side!r} must be 'left' or 'right'")

    @property
    def length(self) -> float:
        return self.front + self.back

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


def mjx_model(robot: Robot) -> Any:
    """Return ``mujoco.mjx.put_model(robot.mj_model)`` (solver settings already applied).

    MJX is imported lazily: importing it is slow and prints harmless "Failed to import
    warp" lines when warp-lang is absent.
    """
    from mujoco import mjx

    return mjx.put_model(robot.mj_model)


# --------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------
def available_robots() -> tuple[str, ...]:
    """Names of the robots under :data:`ROBOTS_DIR` (sub-directories with a spec.toml)."""
    if not ROBOTS_DIR.is_dir():
        return ()
    return tuple(sorted(p.parent.name for p in ROBOTS_DIR.glob("*/spec.toml")))


def _resolve_spec_path(name_or_path: str | Path) -> Path:
    s = str(name_or_path)
    if s in available_robots():
        return ROBOTS_DIR / s / "spec.toml"
    p = Path(name_or_path)
    if p.is_dir() and (p / "spec.toml").is_file():
        return p / "spec.toml"
    if p.suffix == ".toml" and p.is_file():
        return p
    raise RobotModelError(
        f"unknown robot {s!r}: available robots are {', '.join(available_robots()) or '(none)'}"
        f" (in {ROBOTS_DIR}); or pass a path to a spec.toml or a directory holding one")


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
        if not v > 0.0:
            raise ConfigError(f"{self.path}: {key} = {v} must be > 0")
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
LOOP_KEYS = ("zmp_feedback", "zmp_feedback_limit", "force_diff_gain", "ankle_damping_gain")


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
        if not v >= 0.0:
            raise ConfigError(f"{spec_path}: loop.{k} = {v} must be >= 0")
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
    spec_path = _resolve_spec_path(name_or_path)
    try:
        with open(spec_path, "rb") as f:
            spec = _Spec(tomllib.load(f), spec_path)
    except tomllib.TOMLDecodeError as e:
        raise RobotModelError(f"{spec_path}: not valid TOML ({e})") from e
    solver = SolverSettings() if solver is None else solver

    mjcf_path = (spec_path.parent / spec.get("mjcf", str)).resolve()
    if not mjcf_path.is_file():
        raise RobotModelError(f"{spec_path}: MJCF file {mjcf_path} does not exist")
    try:
        m = mujoco.MjModel.from_xml_path(str(mjcf_path))
    except ValueError as e:
        raise RobotModelError(f"{mjcf_path}: MuJoCo could not compile it: {e}") from e
    solver.apply(m)

    def nid(obj, name, what, field):
        return _name2id(m, obj, name, what, field, mjcf_path)

    J, B, S = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_SITE

    # ---- joints ----------------------------------------------------------------------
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
            j = nid(J, n, "joint", f"joints.{k}")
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
    rj = nid(J, root_joint, "joint", "joints.root")
    if m.jnt_type[rj] != mujoco.mjtJoint.mjJNT_FREE:
        raise RobotModelError(f"{mjcf_path}: root joint {root_joint!r} must be a free joint")

    # ---- bodies, sites, sensors ------------------------------------------------------
    body_fields = {"bodies.root": spec.get("bodies.root", str),
                   "bodies.torso": spec.get("bodies.torso", str),
                   "bodies.sole_left": spec.get("bodies.sole_left", str),
                   "bodies.sole_right": spec.get("bodies.sole_right", str)}
    fall_bodies = spec.names("bodies.fall")
    body_id = {n: nid(B, n, "body", f) for f, n in body_fields.items()}
    body_id.update({n: nid(B, n, "body", "bodies.fall") for n in fall_bodies})
    sole_bodies = (body_fields["bodies.sole_left"], body_fields["bodies.sole_right"])
    if int(m.jnt_bodyid[rj]) != body_id[body_fields["bodies.root"]]:
        raise RobotModelError(f"{mjcf_path}: root joint {root_joint!r} is not on body "
                              f"{body_fields['bodies.root']!r}")

    site_fields = {f"sites.{k}": spec.get(f"sites.{k}", str)
                   for k in ("sole_left", "sole_right", "push", "imu")}
    site_id = {n: nid(S, n, "site", f) for f, n in site_fields.items()}
    sole_sites = (site_fields["sites.sole_left"], site_fields["sites.sole_right"])

    sensors, sensor_adr, sensor_dim = {}, {}, {}
    for role in ("gyro", "accelerometer", "framequat"):
        n = spec.get(f"sensors.{role}", str)
        s = nid(mujoco.mjtObj.mjOBJ_SENSOR, n, "sensor", f"sensors.{role}")
        sensors[role], sensor_adr[role], sensor_dim[role] = n, int(m.sensor_adr[s]), \
            int(m.sensor_dim[s])

    floor_name = spec.get("bodies.floor_geom", str)
    floor = nid(mujoco.mjtObj.mjOBJ_GEOM, floor_name, "geom", "bodies.floor_geom")

    # ---- contact filtering -----------------------------------------------------------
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

    # ---- postures --------------------------------------------------------------------
    def check_posture(table: str, posture: dict[str, float], complete: bool) -> None:
        for n, v in posture.items():
            if n not in joint_names:
                if mujoco.mj_name2id(m, J, n) < 0:
                    raise RobotModelError(
                        f"spec field {table}.{n} names joint {n!r}, which {mjcf_path} lacks")
                raise RobotModelError(f"{spec_path}: {table}.{n}: joint {n!r} is not listed "
                                      f"in [joints]")
            lo, hi = jrange[joint_names.index(n)]
            if not lo <= v <= hi:
                raise ConfigError(f"{spec_path}: {table}.{n} = {v} rad must be in the joint "
                                  f"range [{lo}, {hi}] of {mjcf_path.name}")
        if complete:
            missing = [n for n in joint_names if n not in posture]
            if missing:
                raise RobotModelError(f"{spec_path}: [{table}] lacks joints {missing}")

    nominal = spec.posture("nominal")
    check_posture("nominal", nominal, complete=True)
    fall = spec.posture("fall")
    check_posture("fall", fall, complete=False)
    fall = {**nominal, **fall}

    # ---- targets ---------------------------------------------------------------------
    theta_lim = spec.positive("theta_lim")
    for n in groups["waist"]:
        lo, hi = jrange[joint_names.index(n)]
        if not (lo <= -theta_lim and theta_lim <= hi):
            raise ConfigError(f"{spec_path}: theta_lim = {theta_lim} rad must lie inside the "
                              f"range [{lo}, {hi}] of waist joint {n!r}")
    sole = SoleGeometry(front=spec.positive("sole.front"), back=spec.positive("sole.back"),
                        inner=spec.positive("sole.inner"), outer=spec.positive("sole.outer"),
                        ankle_x=spec.get("sole.ankle_x", float, 0.0),
                        ankle_height=spec.get("sole.ankle_height", float, 0.0))

    controller, loop = _tuning_tables(spec, spec_path)

    # ---- nominal state ---------------------------------------------------------------
    root_adr = int(m.jnt_qposadr[rj])
    sole_site_ids = (site_id[sole_sites[0]], site_id[sole_sites[1]])
    q = np.array(m.qpos0, dtype=float)
    for n, v in nominal.items():
        q[qadr[joint_names.index(n)]] = v
    qpos0 = _place_on_floor(m, q, root_adr, sole_site_ids)

    ctrl0 = np.zeros(m.nu)
    ctrl_fall = np.zeros(m.nu)
    for i, n in enumerate(joint_names):
        ctrl0[aid[i]] = nominal[n]
        ctrl_fall[aid[i]] = fall[n]

    d = mujoco.MjData(m)
    d.qpos[:] = qpos0
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    root_b = body_id[body_fields["bodies.root"]]
    model_com_height = float(d.subtree_com[root_b, 2])
    model_am_inertia = _inertia_about_com(m, d)
    # height: straight legs (every named joint at 0), soles on the floor
    d.qpos[:] = _place_on_floor(m, np.array(m.qpos0, dtype=float), root_adr, sole_site_ids)
    mujoco.mj_kinematics(m, d)
    model_height = max(_geom_top_z(m, d, g) for g in robot_geoms)

    # The spec's mass is the robot's published figure; a model far from it is a wrong
    # MJCF (or spec), and the controller would plan with the wrong weight.
    mass, model_mass = spec.positive("mass"), float(m.body_mass.sum())
    if abs(mass - model_mass) > MASS_TOLERANCE * model_mass:
        raise RobotModelError(
            f"{spec_path}: mass = {mass:g} kg, but the bodies of {mjcf_path.name} weigh "
            f"{model_mass:.4g} kg: they must agree within {MASS_TOLERANCE:.0%} (fix the "
            f"spec's mass or the MJCF's body masses)")

    return Robot(
        name=spec.get("name", str), description=spec.get("description", str, ""),
        spec_path=spec_path, mjcf_path=mjcf_path,
        mass=mass, height=spec.positive("height"),
        com_height=spec.positive("com_height"), foot_width=spec.positive("foot_width"),
        theta_lim=theta_lim,
        root_body=body_fields["bodies.root"], torso_body=body_fields["bodies.torso"],
        root_joint=root_joint, floor_geom=floor_name,
        sole_bodies=sole_bodies, fall_bodies=fall_bodies, sole_sites=sole_sites,
        push_site=site_fields["sites.push"], imu_site=site_fields["sites.imu"],
        sensors=types.MappingProxyType(sensors),
        left_leg=groups["left_leg"], right_leg=groups["right_leg"], waist=groups["waist"],
        left_arm=groups["left_arm"], right_arm=groups["right_arm"],
        sole=sole,
        nominal_posture=types.MappingProxyType(nominal),
        fall_posture=types.MappingProxyType(fall),
        solver=solver, controller=types.MappingProxyType(controller),
        loop=types.MappingProxyType(loop), mj_model=m,
        joint_names=joint_names, joint_id=_ro(jid), qpos_adr=_ro(qadr), dof_adr=_ro(dadr),
        actuator_id=_ro(aid), jnt_range=_ro(jrange, float),
        root_qpos_adr=root_adr, root_dof_adr=int(m.jnt_dofadr[rj]),
        body_id=types.MappingProxyType(body_id), site_id=types.MappingProxyType(site_id),
        sensor_adr=types.MappingProxyType(sensor_adr),
        sensor_dim=types.MappingProxyType(sensor_dim),
        floor_geom_id=floor,
        sole_geom_ids=(_ro(sole_ids[0]), _ro(sole_ids[1])), fall_geom_ids=_ro(fall_ids),
        qpos0=_ro(qpos0, float), ctrl0=_ro(ctrl0, float), ctrl_fall=_ro(ctrl_fall, float),
        model_mass=model_mass, model_height=model_height,
        model_com_height=model_com_height, model_am_inertia=model_am_inertia,
    )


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
