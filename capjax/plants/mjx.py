"""Closed loop of the controller with a full-body robot in MJX (JAX implementation).

Per control tick (``MjxConfig.decimation`` physics steps of the robot's timestep):

1. estimation from the MJX state (COG, capture point, soles, contacts, measured ZMP);
2. the LIPM-level controller of :mod:`capjax.controller` on the measured state;
3. references: the COG one control period ahead under the commanded CMP (the LIPM of
   Eq. 1 started from the measured state, which is how the generated ZMP is realised:
   stiff position servos track the COG motion whose ground reaction is that ZMP), the
   swing foot on a re-targeting minimum-jerk path with the Eq. 42 correction, both soles
   flat, the root upright, and the angular momentum of Eq. 35 (``L_gen + tau dt``);
   the stabiliser below the pattern generator adjusts these references so that the
   measured ZMP follows the generated one: ZMP feedback on the COG reference, ankle
   damping control (the support sole's orientation target, single support) and foot
   force difference control (the soles' height difference, load sharing in double
   support); the last two per robot (``[loop]`` in its spec; on for JAXON);
4. whole-body Levenberg-Marquardt IK (:mod:`capjax.wholebody.ik`), warm-started from the
   previous tick, whose joint angles are the position-servo targets;
5. in fall mode: walking stops and the joints go to the robot's fall posture by a
   minimum-jerk interpolation over ``fall_motion_time`` (1 s, Sec. IV-A);
6. the push, as an external force on the torso at ``Push.height``.

Each step is a module-level stage function, called in this order by :func:`tick`
(:func:`estimate`, :func:`plan`, :func:`com_reference`, :func:`foot_references`,
:func:`stabilise`, :func:`momentum_reference`, :func:`solve_ik`, :func:`fall_motion`,
:func:`push_wrench`, :func:`step_physics`, :func:`record`), each under the JAX name
scope ``capjax/<stage>`` so that a profile names it.

Angular momentum, as the robot realises it (Sec. III-D.2). The momentum task's reference
integrates the commanded torque (Eq. 35) and is pulled to the *measured* centroidal
momentum (``A_G(q) qvel`` of the MJX state; ``am_follow``); the IK target leads it by the
servos' delay (``am_lead``). While balancing torque is requested the task's weight is high
and the root-orientation task yields to it (``am_weight_on``, ``am_root_weight``, blended
in over ``am_blend_in``); the root tilt stays within ``theta_lim`` through the IK's limit.
The limiter that turns requests into feasible torque (braking, return to the reference
posture) reads the measured torso tilt and rate, and the COG reference is driven by the
CMP that was realised (the measured torque of the contact forces about the COG, i.e.
dL/dt less the push's torque, while the task is engaged), not the commanded one.
``am_probe`` commands torque pulses directly, to measure the realisation: CHIDORI's
measured dL/dt follows them with gain 0.95 and correlation 0.95, JAXON's 0.92 / 0.93.

Contacts. The swing foot reaches the floor at the planned touchdown at ``land_speed``
(its horizontal motion over ``swing_xy_lead`` before), no faster than
``swing_max_speed``; with ``swing_reach_speed`` set (CHIDORI) the controller keeps each
landing within the swing foot's reach in the time left (a 2 m/s swing to an unreachable
landing unloaded the stance foot, which hopped and slid up to 20 cm), and a foot that has
not touched by then keeps descending in double support until it does. Touchdown is measured per step
(first contact of the swing sole after it rose 5 mm) against the plan (``touchdown_error``).

A plant built with ``terrain=True`` carries a terrain step (a box,
:func:`capjax.robots.with_step`) that ``ModelError.step_height`` places under the next
footstep after the push onset (:mod:`capjax.perturb`; stage :func:`terrain_step`, then
the physics steps the model with the box where it is). It is ground like the floor: the
soles' contacts with it are support (forces, ZMP, contact, touchdown), a non-foot geom
touching it is a fall. The controller assumes flat ground at z = 0 unless told the step
(``ModelError.step_known``: then each sole's target and the swing's landing take the
step's top where the sole is over its footprint); the LIPM keeps its constant COG height
either way. Without ``terrain`` the program is the one without it, op for op.

A fall (``Record.fell``) is a non-foot geom touching the floor (or the step), the COG below
``fall_com_ratio`` of its nominal height, or the torso tilted past ``fall_tilt`` from
upright (1 rad by default: a robot tilted that far does not walk on); or a rollout that
ends *unsettled*: upright, but with its measured capture point more than
``settle_distance`` outside the box around both soles, i.e. still falling when the
rollout stops (``Record.unsettled``; its ``t_fall`` is the end of the rollout). Without
that, a horizon that ends mid-fall calls the push recovered: on the default study 11 of
13 rollouts "recovered" at 4 s with a fall detected fell between 3.8 and 6.2 s when run
for 7 s, while every rollout that stood ended with its capture point inside the soles'
box (the LIPM plant's fall, too, is its capture point out of reach).
A state no walking robot reaches (non-finite, the COG faster than ``SANE_COM_SPEED`` or
higher than ``SANE_COM_HEIGHT`` times its nominal height, a joint faster than
``SANE_QVEL``) marks the rollout ``diverged``, also after a fall, so that absurd finite
values never enter a record or an aggregate.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from capjax import controller as ctl, gait as gait_lib, lipm, momentum, params as prm
from capjax import perturb
from capjax._check import check_range
from capjax._math import safe_norm
from capjax._struct import pytree_dataclass
from capjax.errors import ConfigError
from capjax.params import as_pushes, first_push, validate_pushes
from capjax.push import one_push_force, push_force
from capjax.records import (MjxRecord, initial_mjx_record_fields,
                            update_mjx_record_fields)
from capjax.wholebody import estimation as est_lib, stabilizer as stab_lib, swing as swing_lib
from capjax.wholebody import ik as ik_lib
from capjax.wholebody.ik import LINSOLVES


#: MjxConfig fields that a robot's spec may set (its ``[loop]`` table, robots.LOOP_KEYS):
#: the value used where neither the config nor the spec gives one.
#: s after a sole's contact state changes in which the measured torque about the COG is
#: dominated by the impact (not scored for AM tracking, not used as the realised CMP).
IMPACT_WINDOW = 0.04

#: Bounds of a physical state (see the module docstring): m/s, x nominal COG height, rad/s.
SANE_COM_SPEED = 30.0
SANE_COM_HEIGHT = 4.0
SANE_QVEL = 1.0e3
#: rad: joints this close to the fall posture at the end complete the fall motion.
FALL_POSTURE_TOL = 0.1

ROBOT_LOOP_DEFAULTS = dict(zmp_feedback=1.0, zmp_feedback_limit=0.08, force_diff_gain=0.0,
                           ankle_damping_gain=0.0, swing_reach_speed=0.0, ik_com_weight=1e-2,
                           am_blend_out=1.0)


@dataclasses.dataclass(frozen=True)
class MjxConfig:
    """Static settings of a full-body rollout.

    decimation: physics steps per control tick (control period = decimation x timestep).
    ik_iterations: LM iterations per control tick. swing_height: m. swing_gain: k of
    Eq. 42-43 (1/s). land_speed: the swing foot's downward speed at the planned touchdown
    (m/s; a late contact keeps descending at it). swing_xy_lead: s before touchdown at
    which the swing foot's horizontal motion ends. swing_max_speed: bound on its
    horizontal speed (m/s). swing_reach_speed: m/s, 0 off; None: the robot's ``[loop]``
    value (CHIDORI 1.0, auto_stabilizer's bound; default 0): the controller keeps every
    landing within what a minimum-jerk swing at that peak speed reaches in the time left
    (:data:`capjax.controller.SWING_PEAK_RATIO`). On JAXON it is off: with 1 m/s both
    500 N tests of tests/test_mjx_jaxon.py failed (a 127 kg robot needs its long steps;
    retuning it is open, issue 18).
    ik_com_weight: IK weight of the COM task (None: the robot's ``[loop]`` value, default
    the IK's 1e-2). On CHIDORI, with the momentum task engaged at ``am_weight_on``, 1e-2
    let the IK give up 2.5 cm of COM height for momentum and the robot hopped off its
    stance foot; its 1e-1 (with the swing reach) made slip below 1 cm 92 % (87 % with the
    reach alone) of the default study's recovered pushes and cut its false alarms from
    3.3 % to 1.1 %.
    am_weight_on / am_weight_off: IK weight of the
    angular-momentum task when balancing torque is asked for / not; blended in over
    ``am_blend_in`` s and out over ``am_blend_out`` s (None: the robot's ``[loop]`` value,
    else 1 s) with a minimum-jerk profile, while
    the root-orientation weight goes from its default (1e-2) to ``am_root_weight``, so
    the posture task yields to the momentum task (the root tilt stays within
    ``theta_lim`` by the IK's limit). am_filter: time constant (s) of the low-pass on the
    momentum rates (the measured torque that drives the COG reference and, alike, the
    measured and commanded torques of the tracking records) and on the torso rate the
    limiter reads. am_follow: time constant (s)
    with which the momentum reference ``L_ref`` (Eq. 35: integrated from the commanded
    torque) is pulled to the measured momentum, as the COG reference is (``com_follow``).
    am_request_min: the CMP offset request (m) above which the momentum task is blended in
    (smaller shortages are left to the ZMP and stepping: on the full body the measured
    capture point strays by millimetres from the LIPM plan every step, and each such
    request would otherwise free the upper body). am_probe: a calibration input: tuples
    ``(t_start, t_end, tau_x, tau_y)`` (s, N m) of torque about the COG commanded to the
    momentum task in addition to the controller's (the task is on while one is active);
    empty (default) in every study. It measures how well a robot realises commanded
    angular momentum, independently of the controller. am_lead: s by which the IK's
    momentum target leads the reference (``L_ref + am_lead tau``, the filtered command):
    the position servos realise the IK's posture about that much later, so without it the
    measured torque lags the command by that delay. fall_motion_time: s.
    fall_com_ratio: COG height fraction of nominal below which the robot has fallen.
    fall_tilt: torso tilt from upright (rad, pitch or roll) past which it has fallen.
    settle_distance: m; a rollout that ends with its measured capture point further than
    this outside the axis-aligned box around both soles has not recovered (unsettled).
    com_follow: time constant (s) with which the COG reference is pulled to the measured.
    zmp_feedback, zmp_filter: the stabiliser below the pattern generator: the COG
    reference is driven by ``cmp + zmp_feedback * (zmp - zmp_measured)``, the error
    low-passed with time constant ``zmp_filter`` (s) and bounded by
    ``zmp_feedback_limit`` (m), so a ZMP that the multibody
    robot realises off the command (swing-leg inertia, servo lag) is compensated.
    ``zmp_feedback`` / ``zmp_feedback_limit`` left at None take the robot's values (its
    spec's ``[loop]`` table; else 1.0 and 0.08 m): a heavier robot on softer servos needs
    more gain.
    force_diff_gain, force_diff_time, force_diff_limit: foot force difference control
    (the stabiliser's load sharing between the soles): the soles' height difference dz
    follows ``d dz/dt = force_diff_gain (dF - dF_ref) / weight - dz / force_diff_time``
    with dF the left-minus-right normal force and dF_ref its share of the generated ZMP
    between the soles (all on the support foot in single support); bounded by
    ``force_diff_limit`` (m). Gain in m/s per body weight of error; 0 turns it off;
    None: the robot's ``[loop]`` value (else 0).
    ankle_damping_gain, ankle_damping_time, ankle_damping_limit: ZMP (damping) control at
    the support ankle in single support: the support sole's orientation target is tilted by
    phi with ``d phi/dt = ankle_damping_gain (zmp - zmp_measured) - phi / ankle_damping_time``
    (rad/(m s), s; bounded by ``ankle_damping_limit`` rad), pressing the sole's edge on the
    side where the measured ZMP falls short; 0 turns it off; None: the robot's ``[loop]``
    value (else 0).
    scan_unroll: control ticks unrolled per iteration of the rollout's ``lax.scan`` (a
    speed setting only: results are the same).
    ik_linsolve: how the IK solves its LM steps (``ik_step``'s ``linsolve``): ``"lapack"``
    (default) or ``"unrolled"`` (an elementwise Cholesky that XLA fuses; a speed setting,
    the same steps to rounding).
    momentum_task: False drops the realisation of angular momentum altogether (no
    centroidal momentum measured, no momentum rows in the IK, the COG reference driven by
    the ZMP alone): a speed-measurement setting, for what the momentum task costs
    (``studies/bench_am_cost.py``), not a strategy switch (``strategies`` is that).
    sensing_delay, actuation_delay: integer control ticks by which the controller's
    estimate lags the robot (every field of it) and the servo targets reach the servos
    (delay lines, filled with the start state's values; :mod:`capjax.perturb`, where
    the robot's model errors and sensor noise are, batched). Fixed delays of the loop:
    each value is a program of its own.
    delay_capacity: control ticks more in each delay line for the batched delays
    ``SensorNoise.delay`` / ``actuation_delay`` (added to the fixed ones; one program for
    every value up to it; 0: none). A sweep sets it to its largest batched delay.
    """

    duration: float = 4.0
    decimation: int = 1
    standing_time: float = 1.0
    ik_iterations: int = 2
    swing_height: float = 0.05
    swing_gain: float = 10.0
    land_speed: float = 0.15
    swing_xy_lead: float = 0.08
    swing_max_speed: float = 1.0
    swing_reach_speed: float | None = None
    ik_com_weight: float | None = None
    am_weight_on: float = 1e-1
    am_weight_off: float = 1e-7
    am_root_weight: float = 1e-5
    am_blend_in: float = 0.1
    am_blend_out: float | None = None
    am_filter: float = 0.02
    am_follow: float = 0.1
    am_request_min: float = 0.005
    am_lead: float = 0.025
    am_probe: tuple = ()
    fall_motion_time: float = 1.0
    fall_com_ratio: float = 0.3
    fall_tilt: float = 1.0
    settle_distance: float = 0.1
    com_follow: float = 0.08
    zmp_feedback: float | None = None
    zmp_filter: float = 0.05
    zmp_feedback_limit: float | None = None
    force_diff_gain: float | None = None
    force_diff_time: float = 1.0
    force_diff_limit: float = 0.04
    ankle_damping_gain: float | None = None
    ankle_damping_time: float = 0.5
    ankle_damping_limit: float = 0.05
    scan_unroll: int = 1
    ik_linsolve: str = "lapack"
    record_trajectory: bool = False
    momentum_task: bool = True
    sensing_delay: int = 0
    actuation_delay: int = 0
    delay_capacity: int = 0

    def __post_init__(self):
        import warnings

        from capjax.errors import ConfigWarning
        for f in dataclasses.fields(self):  # numbers where numbers belong (no raw TypeError)
            v = getattr(self, f.name)
            if f.type in ("float", "float | None", "int") and not (
                    v is None and f.type == "float | None") and (
                    isinstance(v, bool) or not isinstance(v, (int, float, np.number))):
                raise ConfigError(f"MjxConfig.{f.name} = {v!r} must be a number")
            if f.type == "int" and int(v) != v:
                raise ConfigError(f"MjxConfig.{f.name} = {v!r} must be an integer")
        def check(k, lo=None, hi=None, unit="", **kw):
            check_range("MjxConfig", k, getattr(self, k), lo, hi, unit=unit, relation=True,
                        as_written=True, **kw)

        for k in ("sensing_delay", "actuation_delay", "delay_capacity"):
            check(k, 0, perturb.MAX_DELAY, what="an integer number of control ticks")
        for k in ("decimation", "ik_iterations", "scan_unroll"):
            check(k, 1, what="an integer")
        check("duration", 0.0, lo_open=True, unit="s")
        check("standing_time", 0.0, unit="s")
        if self.standing_time >= self.duration:
            warnings.warn(f"MjxConfig.standing_time = {self.standing_time:g} s is not shorter "
                          f"than MjxConfig.duration = {self.duration:g} s: the robot never "
                          f"takes a step", ConfigWarning, stacklevel=3)
        # (at >= 1 the COG is "below" the threshold from the first tick: every cell falls)
        check("fall_com_ratio", 0.0, 1.0, lo_open=True, hi_open=True, what="",
              hint=" (fraction of the nominal COG height)")
        check("swing_height", 0.0, 0.5, lo_open=True, unit="m")
        check("swing_gain", 0.0, lo_open=True, unit="1/s")
        for p_ in self.am_probe:
            if len(p_) != 4 or not p_[1] > p_[0]:
                raise ConfigError(f"MjxConfig.am_probe entry {p_!r} must be (t_start, t_end, "
                                  "tau_x, tau_y) with t_end > t_start")
        if self.ik_linsolve not in LINSOLVES:
            raise ConfigError(f"MjxConfig.ik_linsolve = {self.ik_linsolve!r} must be one of "
                              f"{list(LINSOLVES)}")
        positive = ("force_diff_time", "ankle_damping_time", "am_filter", "swing_max_speed",
                    "am_follow", "am_blend_in", "am_blend_out", "fall_motion_time",
                    "com_follow", "zmp_filter", "settle_distance")
        for k in positive:
            if getattr(self, k) is None and k in ROBOT_LOOP_DEFAULTS:
                continue
            check(k, 0.0, lo_open=True)
        for k in ("force_diff_limit", "ankle_damping_limit", "am_lead", "land_speed",
                  "swing_xy_lead", "am_request_min", "am_weight_on", "am_weight_off",
                  "am_root_weight"):
            check(k, 0.0)
        check("fall_tilt", 0.0, np.pi, lo_open=True, what="", hi_text="pi", unit="rad")
        for k in ROBOT_LOOP_DEFAULTS:
            if k in positive or getattr(self, k) is None:
                continue  # (checked above; None: the robot's value)
            check(k, 0.0, what="", hint=" (or None: the robot's value)")

    def for_robot(self, robot) -> "MjxConfig":
        """This config with the fields left at None set from ``robot.loop`` (else
        :data:`ROBOT_LOOP_DEFAULTS`)."""
        return dataclasses.replace(self, **{
            k: float(robot.loop.get(k, d)) for k, d in ROBOT_LOOP_DEFAULTS.items()
            if getattr(self, k) is None})


def physical_state(com_vel, com_z, qvel, com_height):
    """Whether a (finite) state is one a walking robot can be in: COG speed below
    :data:`SANE_COM_SPEED`, COG height below :data:`SANE_COM_HEIGHT` x ``com_height``,
    every joint speed below :data:`SANE_QVEL` (m/s, m, m/s or rad/s, m)."""
    return ((jnp.linalg.norm(com_vel) < SANE_COM_SPEED) & (com_z < SANE_COM_HEIGHT * com_height)
            & (jnp.max(jnp.abs(qvel)) < SANE_QVEL))


def contact_slip(points, anchor):
    """Slip of a sole (m): the horizontal drift of its least-moving contact point.

    points, anchor: (n, 2) m, the sole's contact points now and where they were when the
    step began. A sole that rolls onto an edge keeps that edge's points in place (no slip);
    one that slides or spins moves them all.
    """
    return jnp.min(safe_norm(points - anchor))


def controller_params_for(robot, **overrides) -> prm.ControllerParams:
    """Controller parameters from a robot spec: mass, COG height, sole, theta_lim, the
    rotational inertia of the AM posture model (the whole body's about its COM at the
    nominal posture), and the spec's ``[controller]`` defaults (e.g. its stride limits);
    ``overrides`` last."""
    sole = robot.sole.controller_sole()
    # T_min 0.8 s: a full-body swing foot needs time (0.56 s of single support) to reach a
    # modified landing without making the stance foot slip; the LIPM's feet are instant.
    base = prm.ControllerParams(mass=float(robot.model_mass), com_height=float(robot.model_com_height),
                                sole=sole, theta_lim=float(robot.theta_lim), t_min=0.8,
                                am_inertia=tuple(float(i) for i in robot.model_am_inertia))
    spec = {k: (dataclasses.replace(getattr(base, k), **v) if isinstance(v, Mapping) else v)
            for k, v in robot.controller.items()}
    return dataclasses.replace(base, **{**spec, **overrides})


def gait_params_for(robot, **overrides) -> prm.GaitParams:
    return dataclasses.replace(prm.GaitParams(foot_width=float(robot.foot_width)), **overrides)


def cp_outside_soles(cp, sole_xy, sole):
    """Distance (m) of the capture point ``cp`` (2,) outside the axis-aligned box around
    both soles (centres ``sole_xy`` (2, 2), geometry ``sole``: front/rear and the larger
    of inner/outer as the half width); 0 inside."""
    half_y = jnp.maximum(sole.inner, sole.outer)
    lo = jnp.stack([jnp.min(sole_xy[:, 0]) - sole.rear, jnp.min(sole_xy[:, 1]) - half_y])
    hi = jnp.stack([jnp.max(sole_xy[:, 0]) + sole.front, jnp.max(sole_xy[:, 1]) + half_y])
    return safe_norm(jnp.maximum(jnp.maximum(lo - cp, cp - hi), 0.0))


@pytree_dataclass
class LoopState:
    """Carry of the closed loop: MJX data, IK posture, swing reference, AM state."""

    d: object
    q_ik: jax.Array
    swing: swing_lib.SwingState
    torso_rate_f: jax.Array
    am_level: jax.Array
    l_ref: jax.Array
    t_fall_mode: jax.Array
    ctrl_at_fall: jax.Array
    support_anchor: jax.Array
    com_ref: jax.Array
    com_vel_ref: jax.Array
    zmp_err_f: jax.Array
    zmp_cmd_prev: jax.Array
    zmp_err2: jax.Array
    zmp_n: jax.Array
    land_pos: jax.Array
    force_dz: jax.Array
    ankle_phi: jax.Array
    ankle_side: jax.Array
    l_meas: jax.Array
    tau_push: jax.Array
    tau_meas_f: jax.Array
    tau_cmd_f: jax.Array
    am_sums: jax.Array
    sw_lifted: jax.Array
    td_done: jax.Array
    lift_done: jax.Array
    contact_prev: jax.Array
    t_contact_change: jax.Array
    sense: perturb.SenseState  # delay lines of the estimate and the servo targets
    step: object = None        # perturb.StepState: the terrain step (None: no terrain)


def _batched_as(ref, tree):
    """``tree`` unchanged (an identity select per leaf), but batched wherever ``ref`` is.

    Under ``vmap`` the rollout's scan carry starts mostly unbatched (the start state, the
    zeros) and turns batched tick by tick; ``vmap``'s scan rule then batches the whole
    tick again for every such change until the batched leaves stop changing (each pass
    re-batching the IK's and MJX's loops inside it). A carry that enters batched takes one
    pass (65 batching passes fell to 33; the vmapped rollout traced in 13.7 s instead of
    21.6 s on a 2-core CPU)."""
    same = ref == ref  # (a batched bool; both branches are the leaf itself, NaN too)
    return jax.tree_util.tree_map(lambda x: jnp.where(same, x, x), tree)


def start_data(mx, m, d):
    """MJX Data of the C MuJoCo state ``d`` (after ``mj_forward``) with MJX's contact layout.

    ``mjx.put_data`` keeps C MuJoCo's contact order, while a rollout's state carries MJX's
    fixed contact slots, which the estimator's tick-0 reading of the sole forces indexes.
    One ``mjx.collision`` pass gives the slots (geoms, positions, frames); each C contact's
    pyramid forces (``efc_force``, 4 rows for condim 3) are copied into the rows of the slot
    holding the same geom pair at the same point. The rest of the constraint data is
    recomputed by the first ``mjx.step``. This avoids compiling an unbatched
    ``mjx.forward`` (8-10 s on a 2-core CPU, ~12 s on an H200, in every fresh process).
    States with other active constraints (joint limits, equalities), other cones or condims,
    or a contact without a matching slot fall back to that ``mjx.forward``.
    """
    from capjax._mjx import mjx
    dp = mjx.put_data(m, d)
    dc = jax.jit(mjx.collision)(mx, dp)
    force = _forces_in_slots(m, d, dc._impl.contact, dc._impl.efc_force.shape)  # noqa: SLF001
    if force is None:
        return jax.jit(mjx.forward)(mx, dp)
    return dc.replace(_impl=dc._impl.replace(efc_force=jnp.asarray(force)))  # noqa: SLF001


def _forces_in_slots(m, d, contact, shape):
    """C MuJoCo's pyramid contact forces of ``d`` in the efc rows of MJX's ``contact``
    slots, or None where the state is not pyramidal condim-3 contacts only, or a contact
    has no slot of the same geom pair within 10 um."""
    import mujoco
    contact_rows = int(mujoco.mjtConstraint.mjCNSTR_CONTACT_PYRAMIDAL)
    if (int(m.opt.cone) != int(mujoco.mjtCone.mjCONE_PYRAMIDAL) or d.nefc != 4 * d.ncon
            or not np.all(d.efc_type == contact_rows)):
        return None
    geom, pos, addr, dim = (np.asarray(x) for x in (contact.geom, contact.pos,
                                                    contact.efc_address, contact.dim))
    pairs = [sorted(int(g) for g in gj) for gj in geom]
    force = np.zeros(shape, np.float32)
    taken = set()
    for i in range(d.ncon):
        ci = d.contact[i]
        pair = sorted(int(g) for g in ci.geom)
        dist = {j: float(np.linalg.norm(pos[j] - ci.pos)) for j in range(len(geom))
                if pairs[j] == pair and j not in taken}
        j = min(dist, key=dist.get, default=None)
        if j is None or dist[j] > 1e-5 or ci.dim != 3 or dim[j] != 3 or addr[j] < 0:
            return None
        taken.add(j)
        force[addr[j]:addr[j] + 4] = d.efc_force[ci.efc_address:ci.efc_address + 4]
    return force


class MjxPlant:
    """A robot prepared for closed-loop rollouts (host object: model, indices, layout).

    ``rollout_fn(config)`` returns a pure function ``(params, gait, push) -> (MjxRecord,
    trajectory or None)`` that is jit/vmap-compatible (single robot; vmap outside).
    ``physics``: the backend of its physics step (:mod:`capjax.physics`; ``"jax"`` or, on
    an NVIDIA GPU with warp-lang, ``"warp"``); estimation and IK use MJX's JAX model
    ``mx`` either way. ``terrain``: the model carries the terrain step
    (``ModelError.step_height``, the rollout's optional ``model`` argument; its trajectory
    then has ``step_placed``, ``step_pos`` and ``step_size``, the step's box).
    """

    def __init__(self, robot_name: str = "chidori", solver=None, physics: str = "jax",
                 terrain: bool = False):
        import mujoco
        from capjax._mjx import mjx

        from capjax import physics as physics_lib, robots

        self.physics = physics_lib.check(physics, "MjxPlant.physics")
        self.robot = robots.load_robot(robot_name) if solver is None else robots.load_robot(robot_name, solver=solver)
        #: whether the model carries the terrain step (ModelError.step_height; it costs
        #: the step's contact slots in every physics step, so it is only there when asked)
        self.terrain = bool(terrain)
        if self.terrain:
            if self.physics != "jax":
                raise ConfigError(f"a terrain step (ModelError.step_height) needs physics = "
                                  f"'jax', not {self.physics!r}: MuJoCo Warp's model is not "
                                  f"batched here")
            self.robot = robots.with_step(self.robot)
        r = self.robot
        self.mx = mjx.put_model(r.mj_model)  # (JAX: estimation and IK; physics_step steps)
        self.model_index = perturb.ModelIndex.from_robot(r)
        self.est_consts = est_lib.EstimatorConsts.from_robot(r)
        self.ik_consts = ik_lib.ik_constants(r)
        m = r.mj_model
        d = mujoco.MjData(m)
        d.qpos[:] = r.qpos0
        d.ctrl[:] = r.ctrl0
        mujoco.mj_forward(m, d)
        self.d0 = start_data(self.mx, m, d)
        self.physics_step = physics_lib.loop_step(m, self.physics, self.mx, self.d0)
        self.layout = est_lib.contact_layout(r, self.mx, self.d0)
        self.qpos0 = np.asarray(r.qpos0)
        self.ctrl_qadr = np.asarray(r.qpos_adr)[np.argsort(np.asarray(r.actuator_id))]
        self.ctrl_fall = np.asarray(r.ctrl_fall)
        self.torso = int(r.body_id[r.torso_body])
        self.push_site = int(r.site_id[r.push_site])
        #: the robot's named push points (Push.point indexes them), their sites and bodies
        self.push_points = tuple(r.push_points)
        self.point_sites = np.array([r.site_id[s] for s in r.push_points.values()], np.int32)
        self.point_bodies = np.asarray(m.site_bodyid[self.point_sites], np.int32)
        self.timestep = float(m.opt.timestep)
        self.com0 = float(r.model_com_height)
        sole_site = [int(r.site_id[s]) for s in r.sole_sites]
        self.sole0 = np.array([d.site_xpos[s] for s in sole_site])
        self.com_xy0 = np.array(d.subtree_com[int(r.body_id[r.root_body])][:2])

    def default_params(self, **overrides):
        return controller_params_for(self.robot, **overrides)

    def default_gait(self, **overrides):
        return gait_params_for(self.robot, **overrides)

    def rollout_fn(self, config: MjxConfig = MjxConfig()):
        config = config.for_robot(self.robot)
        # (arrays made here, once per rollout_fn, in the precision the caller set for it)
        plant = _PlantArrays(q0=jnp.asarray(self.qpos0), ctrl_qadr=jnp.asarray(self.ctrl_qadr),
                             ctrl_fall=jnp.asarray(self.ctrl_fall), sole0=jnp.asarray(self.sole0),
                             eye3=jnp.eye(3))
        dt = self.timestep * config.decimation
        n_ticks = int(round(config.duration / dt))
        weight = float(self.est_consts.weight)

        def rollout(params, gait, push, model=None, noise=None):
            params.validate(gait)
            validate_pushes(push)
            self._check_points(push)
            if model is not None:
                model.validate()
            if noise is not None:
                noise.validate(capacity=config.delay_capacity)
            if model is not None and self.physics != "jax":
                raise ConfigError(f"model errors (ModelError) need physics = 'jax', not "
                                  f"{self.physics!r}: MuJoCo Warp's model is not batched here")
            if model is not None and not self.terrain:
                h = _concrete(model.step_height)
                if h is not None and np.any(h != 0.0):
                    h0 = float(np.ravel(h)[np.argmax(np.ravel(h) != 0.0)])
                    raise ConfigError(
                        f"ModelError.step_height = {h0:g} m "
                        f"needs the terrain step in the model: MjxPlant(..., terrain=True) (a "
                        f"sweep builds it when its spec sets model.step_height)")
            if model is None and self.terrain:
                model = perturb.ModelError()  # (the step out of the way)
            c = RolloutConsts(
                params=params, gait=gait, push=push, model=model, noise=noise, mx=self.mx,
                # (the simulated robot; the estimator and the IK keep the nominal ``mx``)
                mx_sim=self.mx if model is None else perturb.apply_model(self.mx, model,
                                                                         self.model_index),
                physics_step=self.physics_step, est=self.est_consts, layout=self.layout,
                ikc=self.ik_consts, model_index=self.model_index, plant=plant,
                torso=self.torso, push_site=self.push_site,
                point_sites=jnp.asarray(self.point_sites),
                point_bodies=jnp.asarray(self.point_bodies), dt=dt,
                omega=lipm.omega(params.com_height), com0=self.com0, weight=weight,
                # AM tracking is scored where the command exceeds M g x 1 cm of CMP (N m).
                am_track_min=0.01 * weight, dtype=self.d0.qpos.dtype)
            # Full float32 matmuls, traced into the program: on NVIDIA GPUs JAX's default
            # float32 matmul is TF32 (10-bit mantissa), and the IK's normal equations (task
            # weights from 1 to 1e-7 against a damping of 1e-6) lose the momentum and COM
            # tasks in it. On an H200 the default study then recovered 114 of 256 pushes
            # (142 diverged or fell) instead of the CPU's 202; with this, 201 (MJX physics)
            # and 202 (Warp). No effect on CPUs, which have no TF32.
            with jax.default_matmul_precision("highest"):
                carry0 = _batched_as(first_push(push).magnitude,
                                     initial_carry(config, c, self.d0, self.com_xy0))

                def step(carry, _):
                    return tick(config, c, *carry)

                (ls, _, rec), traj = jax.lax.scan(step, carry0, None, length=n_ticks,
                                                  unroll=config.scan_unroll)
                return finish_record(config, ls, rec, n_ticks * dt, c.dtype), traj

        # reverse mode fails at once, naming forward mode (not JAX's while_loop message)
        from capjax._autodiff import forward_mode_only
        return forward_mode_only(rollout, "MjxPlant.rollout_fn")

    def point_index(self, name: str) -> int:
        """``Push.point`` of the push point ``name`` (ConfigError naming the allowed ones)."""
        if name not in self.push_points:
            raise ConfigError(f"{name!r} is not a push point of robot {self.robot.name!r}: "
                              f"allowed points are {', '.join(map(repr, self.push_points))} "
                              f"([push_points] of {self.robot.spec_path})")
        return self.push_points.index(name)

    def _check_points(self, push) -> None:
        """Every concrete ``Push.point`` an index of one of the robot's push points."""
        many = isinstance(push, (tuple, list))
        for i, p in enumerate(as_pushes(push)):
            v = prm._concrete(p.point)
            if v is not None and np.any(v >= len(self.push_points)):
                raise ConfigError(
                    f"push{f'[{i}]' if many else ''}.point = {float(np.max(v)):g} must be an "
                    f"index into {self.robot.name}'s push points: 0 to "
                    f"{len(self.push_points) - 1} for "
                    + ", ".join(f"{k} {n!r}" for k, n in enumerate(self.push_points)))


# --- The control tick, stage by stage (Fig. 3) ------------------------------------------
#
# Each stage is a pure function of the static ``MjxConfig``, the rollout's constants
# (:class:`RolloutConsts`), the carry and what earlier stages of the same tick returned,
# and runs under the JAX name scope ``capjax/<stage>`` so that profiles name it.


class _PlantArrays(NamedTuple):
    """The plant's arrays a tick reads: q0 (nq,) reference posture (rad, m);
    ctrl_qadr (nu,) qpos address of each actuator's joint; ctrl_fall (nu,) the fall
    posture (rad); sole0 (2, 3) the soles' start positions (m, world); eye3 the identity
    rotation."""

    q0: jax.Array
    ctrl_qadr: jax.Array
    ctrl_fall: jax.Array
    sole0: jax.Array
    eye3: jax.Array


def _concrete(x):
    """``x`` as a NumPy array, or None while it is traced."""
    from capjax._check import concrete
    return concrete(x)


class RolloutConsts(NamedTuple):
    """What a tick reads besides the carry: this rollout's inputs (params, gait, push,
    model errors and sensor noise, None for none) and the plant's constants."""

    params: prm.ControllerParams
    gait: prm.GaitParams
    push: object          # capjax.push.Push, or a tuple of them
    model: object         # perturb.ModelError | None
    noise: object         # perturb.SensorNoise | None
    mx: object            # nominal mjx.Model: estimator, IK
    mx_sim: object        # the simulated robot's (model errors applied)
    physics_step: object  # MJX Data -> MJX Data, one physics step (capjax.physics)
    est: est_lib.EstimatorConsts
    layout: object        # est_lib.ContactLayout
    ikc: object           # ik_lib.IKConstants
    model_index: perturb.ModelIndex
    plant: _PlantArrays
    torso: int            # body id the push acts on
    push_site: int        # site id whose x, y the push is applied at
    dt: float             # s, control period
    omega: jax.Array      # 1/s, the LIPM's (Eq. 1) of params.com_height
    com0: float           # m, nominal COG height
    weight: float         # N, the robot's weight
    am_track_min: float   # N m, smallest commanded torque scored for AM tracking
    dtype: object
    point_sites: jax.Array | None = None   # (P,) site id of each named push point
    point_bodies: jax.Array | None = None  # (P,) the body each of them is on


def _stage(name):
    """Runs the decorated function under the JAX name scope ``capjax/<name>``."""
    def wrap(f):
        @functools.wraps(f)
        def scoped(*args, **kwargs):
            with jax.named_scope(f"capjax/{name}"):
                return f(*args, **kwargs)
        return scoped
    return wrap


def tick(config: MjxConfig, c: RolloutConsts, ls: LoopState, gs, rec: MjxRecord):
    """One control tick (Fig. 3): sense the robot, plan with the LIPM controller, derive and
    stabilise the references, solve the whole-body IK, step the physics, record.
    Returns ``((ls, gs, rec) of the next tick, trajectory row or None)``."""
    time = ls.d.time
    sensed = estimate(config, c, ls)
    step = None if ls.step is None else terrain_step(c, ls, gs, sensed.sim, time)
    planned = plan(config, c, ls, gs, sensed.est)
    gs, cmd = planned.gait, planned.cmd  # (gs: its feet where the robot measures them)
    com = com_reference(config, c, ls, gs, cmd, sensed.est, time)
    feet = foot_references(config, c, ls, gs, cmd, sensed.est, step)
    stab = stabilise(config, c, ls, gs, cmd, sensed.est, feet.sole_pos)
    mom = momentum_reference(config, c, ls, cmd, sensed.l_meas, time)
    q_new, ik_info = solve_ik(config, c, ls, com.com, stab.sole_pos, stab.sole_rot, mom)
    fall = fall_motion(config, c, ls, gs, planned.next, q_new, time)
    wrench = push_wrench(c, ls.d, sensed.est, time)
    phys = step_physics(config, c, ls.d, fall.ctrl, wrench.xfrc, sensed.sense, step)
    rec1, rs = record(config, c, ls, gs, planned.next, rec, cmd, sensed, mom, phys, time)
    live = rs.live
    ls1 = LoopState(d=phys.next, q_ik=q_new, swing=feet.swing, torso_rate_f=planned.torso_rate_f,
                    am_level=mom.level, l_ref=mom.l_ref, t_fall_mode=fall.t_fall_mode,
                    ctrl_at_fall=fall.ctrl_at_fall, support_anchor=rs.support_anchor,
                    com_ref=com.xy, com_vel_ref=com.vel, zmp_err_f=com.zmp_err_f,
                    zmp_cmd_prev=cmd.zmp, zmp_err2=rs.zmp_err2, zmp_n=rs.zmp_n,
                    land_pos=feet.land_pos, force_dz=stab.force_dz, ankle_phi=stab.ankle_phi,
                    ankle_side=gs.support, l_meas=sensed.l_meas,
                    tau_push=wrench.tau_push.astype(c.dtype), tau_meas_f=mom.tau_meas_f,
                    tau_cmd_f=mom.tau_cmd_f, am_sums=rs.am_sums, sw_lifted=rs.sw_lifted,
                    td_done=rs.td_done, lift_done=rs.lift_done,
                    contact_prev=sensed.sim.contact, t_contact_change=rs.t_contact_change,
                    sense=phys.sense, step=step)
    # (the controller's state stops with the records; the physics goes on)
    gs_next = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), planned.next, gs)
    out = None
    if config.record_trajectory:
        out = _trajectory_row(time, sensed, gs, cmd, com, feet, stab, mom, ik_info, fall,
                              wrench, phys, rs)
        if step is not None:
            out.update(step_placed=step.placed, step_pos=step.pos, step_size=step.size)
    return (ls1, gs_next, rec1), out


class Sensed(NamedTuple):
    """What the robot measured this tick: sim, the estimate of the simulated robot (the
    records' truth); est, the controller's (delayed, noisy: :mod:`capjax.perturb`);
    sense, the delay lines after this tick; l_meas (3,) N m s, the measured centroidal
    angular momentum (about the COM, world; zero without the momentum task)."""

    sim: est_lib.Estimate
    est: est_lib.Estimate
    sense: perturb.SenseState
    l_meas: jax.Array


@_stage("estimate")
def estimate(config: MjxConfig, c: RolloutConsts, ls: LoopState) -> Sensed:
    """Estimation from the MJX state (COG, capture point, soles, contacts, measured ZMP)."""
    d = ls.d
    e_sim = est_lib.estimate(c.mx_sim, d, c.est, c.layout, c.omega)
    e, sense = perturb.sense(e_sim, d, ls.sense, c.mx, c.model_index, c.model, c.noise,
                             jnp.round(d.time / c.dt).astype(jnp.int32), c.omega, c.weight,
                             config.delay_capacity)
    l_meas = (ik_lib.centroidal_momentum(c.mx, d, c.ikc) if config.momentum_task
              else jnp.zeros(3, c.dtype))
    return Sensed(sim=e_sim, est=e, sense=sense, l_meas=l_meas)


class Planned(NamedTuple):
    """gait: the gait state with its feet where the robot measures them; next: the gait
    state after this tick; cmd: the controller's command (``ctl.Command``);
    torso_rate_f (2,) rad/s: the low-passed torso rate it read."""

    gait: object
    next: object
    cmd: object
    torso_rate_f: jax.Array


@_stage("plan")
def plan(config: MjxConfig, c: RolloutConsts, ls: LoopState, gs, e) -> Planned:
    """The LIPM-level controller (:mod:`capjax.controller`: ZMP, stepping, angular
    momentum, fall detection) on the measured state."""
    # Feet in contact are where the robot measures them (the swing foot's landing replaces
    # the plan once it touches down).
    sup = gs.support
    feet = gs.feet.at[sup].set(e.sole_pos[sup, :2])
    feet = jnp.where(gs.landed, e.sole_pos[:, :2], feet)
    gs = gs.replace(feet=feet)
    # The posture limiter and the detector's arming read the measured posture of the upper
    # body that the momentum strategy rotates (torso tilt and rate), not a model integrated
    # from the command (Sec. III-D.2, III-E). The rate is low-passed over am_filter: the
    # torso's measured angular velocity carries the servos' vibration, which would toggle
    # the limiter's braking.
    rate_f = ls.torso_rate_f + (c.dt / config.am_filter) * (e.torso_rate - ls.torso_rate_f)
    # (the swing foot's reference, which moves at a bounded speed: the landing is kept
    # where it can get to in time)
    reach = {} if config.swing_reach_speed <= 0.0 else dict(
        swing_foot=ls.swing.pos[:2],
        swing_speed=jnp.asarray(config.swing_reach_speed, c.dtype),
        swing_lead=jnp.asarray(config.swing_xy_lead, c.dtype))
    obs = ctl.Observation(com=e.com[:2], com_vel=e.com_vel[:2], theta=e.torso_tilt,
                          theta_dot=rate_f, **reach)
    gs1, cmd = ctl.controller_step(c.params, c.gait, gs, obs, c.dt)
    return Planned(gait=gs, next=gs1, cmd=cmd, torso_rate_f=rate_f)


class ComReference(NamedTuple):
    """com (3,) m: the IK's COM target; xy, vel (2,) m, m/s: the reference's state (the
    carry's); zmp_err_f (2,) m: the low-passed ZMP error of the feedback."""

    com: jax.Array
    xy: jax.Array
    vel: jax.Array
    zmp_err_f: jax.Array


@_stage("com_reference")
def com_reference(config: MjxConfig, c: RolloutConsts, ls: LoopState, gs, cmd, e,
                  time) -> ComReference:
    """The COG one control period ahead: the LIPM (Eq. 1, 20) from the reference state
    driven by the realised CMP and the stabiliser's ZMP feedback, the reference pulled
    towards the measured COG with time constant ``com_follow`` so that pushes and modelling
    errors reach the pattern while the servos get a smooth path."""
    dt, params = c.dt, c.params
    k = dt / config.com_follow
    c_r = ls.com_ref + k * (e.com[:2] - ls.com_ref)
    v_r = ls.com_vel_ref + k * (e.com_vel[:2] - ls.com_vel_ref)
    # (bounded: touchdown impacts make the measured ZMP jump for a few ticks)
    err = jnp.clip(ls.zmp_cmd_prev - e.zmp, -config.zmp_feedback_limit, config.zmp_feedback_limit)
    err_f = ls.zmp_err_f + (dt / config.zmp_filter) * (err - ls.zmp_err_f)
    err_f = jnp.where(gs.fall_mode, 0.0, err_f)
    # The CMP that drives the reference is the one realised: the ZMP plus the measured
    # torque about the COG (low-passed) while the momentum strategy is in use, not the
    # commanded offset (a posture limit or a slow servo would otherwise move the COG
    # reference by torque the body never produced). For IMPACT_WINDOW s after a sole's
    # contact changes the measured rate is the impact's, and the previous command stands
    # in for it.
    s_prev = swing_lib.minjerk_blend(ls.am_level)
    quiet = time - ls.t_contact_change > IMPACT_WINDOW
    tau_real = jnp.where(quiet, ls.tau_meas_f, ls.tau_cmd_f)
    if not config.momentum_task:
        tau_real = jnp.zeros_like(tau_real)
    dcmp_real = s_prev * jnp.clip(
        jnp.stack([tau_real[1], -tau_real[0]]) / (params.mass * lipm.GRAVITY),
        -params.cmp_limit, params.cmp_limit)
    c_xy, v_xy = lipm.propagate_com(c_r, v_r, cmd.zmp + dcmp_real + config.zmp_feedback * err_f,
                                    dt, c.omega)
    com_ref = jnp.concatenate([c_xy, jnp.asarray(params.com_height, c.dtype)[None]])
    return ComReference(com=com_ref, xy=c_xy, vel=v_xy, zmp_err_f=err_f)


class FootReference(NamedTuple):
    """swing: the swing foot's reference state (the carry's); sole_pos (2, 3) m: the
    soles' position targets before the stabiliser; land_pos (2, 3) m: where double
    support holds them."""

    swing: swing_lib.SwingState
    sole_pos: jax.Array
    land_pos: jax.Array


@_stage("foot_references")
def foot_references(config: MjxConfig, c: RolloutConsts, ls: LoopState, gs, cmd,
                    e, step=None) -> FootReference:
    """The soles' targets (world, m): the swing foot (Sec. III-F) on a re-targeting
    minimum-jerk path with the Eq. 42 correction in single support, both held in double
    support, the late foot descending. The ground is z = 0 (the LIPM's flat floor), or,
    with a terrain ``step`` (perturb.StepState) that the controller is told
    (``ModelError.step_known``), the step's top under a foot inside its footprint."""
    dt = c.dt
    sup = gs.support
    swing_side = 1 - sup
    in_ss = (~gs.landed) & (~gs.fall_mode)
    # (the ground's height under a sole site, m; without a step no op at all, so that the
    # program is the one without terrain)
    if step is None:
        ground = lambda pos: 0.0  # noqa: E731
    else:
        ground = lambda pos: perturb.ground_height(step, pos[:2], c.model.step_known)  # noqa: E731
    sw = swing_lib.swing_step(ls.swing, cmd.target, gs.t, cmd.t_land,
                              config.swing_height, dt, config.land_speed,
                              config.swing_xy_lead, config.swing_max_speed,
                              land_z=ground(cmd.target))
    rel_act = e.sole_pos[swing_side] - e.sole_pos[sup]
    rel_ref = sw.pos - e.sole_pos[sup]
    corr = swing_lib.swing_correction(ls.swing.correction, rel_act, rel_ref,
                                      config.swing_gain, dt)
    corr = jnp.where(in_ss, corr, 0.0)
    sw = sw.replace(correction=corr)
    # In double support the reference waits on the foot that lifts off next (the current
    # support foot); in fall mode on the swing foot.
    rest_side = jnp.where(gs.landed, sup, swing_side)
    rest = e.sole_pos[rest_side]
    sw_rest = swing_lib.SwingState(pos=rest.at[2].set(ground(rest)),
                                   vel=jnp.zeros(3), acc=jnp.zeros(3),
                                   correction=jnp.zeros(3))
    sw = jax.tree_util.tree_map(lambda a, b: jnp.where(in_ss, a, b), sw, sw_rest)
    swing_target = sw.pos - corr
    if step is None:
        sole_targets = jnp.stack([e.sole_pos[0].at[2].set(0.0), e.sole_pos[1].at[2].set(0.0)])
    else:
        sole_targets = e.sole_pos.at[:, 2].set(jnp.stack([ground(e.sole_pos[0]),
                                                          ground(e.sole_pos[1])]))
    # In double support both feet are held where they were when it began (the landed foot
    # where its swing reference ended): a foot carrying little load would drift with the
    # body if targeted at its own measured position (a heavy robot slid its landed foot by
    # 10 cm that way).
    ss_targets = sole_targets.at[swing_side].set(swing_target)
    if step is None:
        land_pos = jnp.where(in_ss, ss_targets.at[:, 2].set(0.0), ls.land_pos)
        z_floor = 0.0
    else:
        z_ss = jnp.stack([ground(ss_targets[0]), ground(ss_targets[1])])
        land_pos = jnp.where(in_ss, ss_targets.at[:, 2].set(z_ss), ls.land_pos)
        z_floor = ground(land_pos[swing_side])
    # A landed foot that has not found the floor yet (late touchdown) keeps descending at
    # the landing speed, at most 2 cm below the floor plane.
    sink = gs.landed & ~gs.fall_mode & ~e.contact[swing_side]
    z_land = land_pos[swing_side, 2]
    z_sunk = jnp.maximum(z_land - config.land_speed * dt, z_floor - swing_lib.Z_FLOOR_DEPTH)
    land_pos = land_pos.at[swing_side, 2].set(jnp.where(sink, z_sunk, z_land))
    sole_targets = jnp.where(in_ss, ss_targets,
                             jnp.where(gs.fall_mode, sole_targets, land_pos))
    return FootReference(swing=sw, sole_pos=sole_targets, land_pos=land_pos)


class Stabilised(NamedTuple):
    """sole_pos (2, 3) m, sole_rot (2, 3, 3): the soles' IK targets after the stabiliser;
    force_dz m, ankle_phi (2,) rad: its states (the carry's)."""

    sole_pos: jax.Array
    sole_rot: jax.Array
    force_dz: jax.Array
    ankle_phi: jax.Array


@_stage("stabilise")
def stabilise(config: MjxConfig, c: RolloutConsts, ls: LoopState, gs, cmd, e,
              sole_pos) -> Stabilised:
    """The stabiliser below the pattern generator, on the soles' targets: foot force
    difference control (load sharing) and ankle damping control (single support)."""
    dt = c.dt
    sup = gs.support
    in_ss = (~gs.landed) & (~gs.fall_mode)
    ident = c.plant.eye3
    # Foot force difference control: each sole's share of the weight follows the generated
    # ZMP (its position between the soles in double support).
    share = stab_lib.left_share(cmd.zmp, e.sole_pos[:, :2], gs.landed, sup)
    dz = stab_lib.force_difference_step(ls.force_dz, e.sole_force, share, c.weight,
                                        config.force_diff_gain, config.force_diff_time,
                                        config.force_diff_limit, dt)
    dz = jnp.where(gs.fall_mode, 0.0, dz)
    sole_pos = sole_pos.at[:, 2].add(jnp.stack([0.5 * dz, -0.5 * dz]))
    # Ankle damping control in single support: tilt the support sole's target (pitch about
    # y, roll about x) so that its measured ZMP follows the command; in double support the
    # tilt decays, and each new support foot starts flat.
    phi0 = jnp.where(sup == ls.ankle_side, ls.ankle_phi, 0.0)
    phi = stab_lib.ankle_damping_step(phi0, cmd.zmp, e.zmp,
                                      jnp.where(in_ss, config.ankle_damping_gain, 0.0),
                                      config.ankle_damping_time,
                                      config.ankle_damping_limit, dt)
    sole_rot = jnp.stack([ident, ident]).at[sup].set(
        jnp.where(gs.fall_mode, ident, stab_lib.sole_tilt(phi)))
    return Stabilised(sole_pos=sole_pos, sole_rot=sole_rot, force_dz=dz, ankle_phi=phi)


class MomentumReference(NamedTuple):
    """tau (2,) N m: the commanded torque about the COG (Eq. 34, probes added); probing:
    an ``am_probe`` pulse is on; l_ref (3,) N m s: the momentum reference (Eq. 35); level,
    blend: the momentum task's engagement (0..1) and its minimum-jerk blend; weights: the
    IK's task weights; l_ik (3,) N m s: the IK's momentum target; tau_cmd_f, tau_meas_f
    (2,) N m: the commanded and measured torques, low-passed alike."""

    tau: jax.Array
    probing: jax.Array
    l_ref: jax.Array
    level: jax.Array
    blend: jax.Array
    weights: object
    l_ik: jax.Array
    tau_cmd_f: jax.Array
    tau_meas_f: jax.Array


@_stage("momentum_reference")
def momentum_reference(config: MjxConfig, c: RolloutConsts, ls: LoopState, cmd, l_meas,
                       time) -> MomentumReference:
    """Angular momentum (Eq. 35): the reference integrates the commanded torque and is
    pulled to the measured momentum (time constant am_follow), so what the servos did not
    realise does not pile up in it. The IK weight is high while balancing torque is asked
    for (not for the limiter's return to the reference posture: the root task does that),
    blended by minimum jerk."""
    dt, dtype = c.dt, c.dtype
    tau = momentum.torque_about_com(cmd.dcmp, c.params.mass)
    probing = jnp.asarray(False)
    for t0_, t1_, tx_, ty_ in config.am_probe:
        on_ = (time >= t0_) & (time < t1_)
        tau = tau + jnp.where(on_, jnp.asarray([tx_, ty_], tau.dtype), 0.0)
        probing = probing | on_
    l_ref = (ls.l_ref + jnp.concatenate([tau, jnp.zeros(1)]) * dt
             + (dt / config.am_follow) * (l_meas - ls.l_ref))
    want = (jnp.max(jnp.abs(cmd.dcmp_request)) > config.am_request_min) | probing
    rate = jnp.where(want, dt / config.am_blend_in, -dt / config.am_blend_out)
    level = jnp.clip(ls.am_level + rate, 0.0, 1.0)
    s = swing_lib.minjerk_blend(level)
    w_am = config.am_weight_off + (config.am_weight_on - config.am_weight_off) * s
    w0 = ik_lib.default_weights(com=config.ik_com_weight)
    w_root = w0.root + (config.am_root_weight - w0.root) * s
    l_ik = l_ref + config.am_lead * jnp.concatenate([ls.tau_cmd_f, jnp.zeros(1, dtype)])
    # Measured and commanded torques, low-passed alike (COG reference, records): the
    # measured one is the contact forces' (dL/dt less the previous tick's push torque).
    a_f = dt / config.am_filter
    tau_grf = (l_meas - ls.l_meas)[:2] / dt - ls.tau_push
    tau_meas_f = ls.tau_meas_f + a_f * (tau_grf - ls.tau_meas_f)
    tau_cmd_f = ls.tau_cmd_f + a_f * (tau - ls.tau_cmd_f)
    return MomentumReference(tau=tau, probing=probing, l_ref=l_ref, level=level, blend=s,
                             weights=w0.replace(ang_mom=w_am, root=w_root), l_ik=l_ik,
                             tau_cmd_f=tau_cmd_f, tau_meas_f=tau_meas_f)


@_stage("solve_ik")
def solve_ik(config: MjxConfig, c: RolloutConsts, ls: LoopState, com, sole_pos, sole_rot,
             mom: MomentumReference):
    """Whole-body Levenberg-Marquardt IK (:mod:`capjax.wholebody.ik`) warm-started from the
    previous tick: (q (nq,), IKInfo or None); its joint angles are the servo targets."""
    ident = c.plant.eye3
    targets = ik_lib.IKTargets(sole_pos=sole_pos, sole_rot=sole_rot, com=com, root_rot=ident,
                               ang_mom=mom.l_ik, dt=c.dt, q_ref=c.plant.q0)
    return ik_lib.ik_step(c.mx, c.ikc, ls.q_ik, targets, mom.weights, config.ik_iterations,
                          c.params.theta_lim, linsolve=config.ik_linsolve,
                          report=config.record_trajectory, momentum=config.momentum_task)


class FallMotion(NamedTuple):
    """ctrl (nu,) rad: the servo targets (the IK's, or the fall motion's in fall mode);
    t_fall_mode s (NaN: not entered), ctrl_at_fall (nu,): the fall motion's start."""

    ctrl: jax.Array
    t_fall_mode: jax.Array
    ctrl_at_fall: jax.Array


@_stage("fall_motion")
def fall_motion(config: MjxConfig, c: RolloutConsts, ls: LoopState, gs, gs1, q_new,
                time) -> FallMotion:
    """In fall mode walking stops and the joints go to the fall posture by a minimum-jerk
    interpolation over ``fall_motion_time`` (Sec. IV-A)."""
    entering = gs1.fall_mode & ~gs.fall_mode
    t_fm = jnp.where(entering, time, ls.t_fall_mode)
    ctrl_fall_start = jnp.where(entering, ls.d.ctrl, ls.ctrl_at_fall)
    blend = swing_lib.minjerk_blend((time - t_fm) / config.fall_motion_time)
    ctrl_f = ctrl_fall_start + (c.plant.ctrl_fall - ctrl_fall_start) * blend
    ctrl = jnp.where(gs1.fall_mode, ctrl_f, q_new[c.plant.ctrl_qadr])
    return FallMotion(ctrl=ctrl, t_fall_mode=t_fm, ctrl_at_fall=ctrl_fall_start)


class PushWrench(NamedTuple):
    """xfrc (nbody, 6): MJX's applied force and torque (world, N, N m); f_xy (2,) N: the
    push; tau_push (2,) N m: its torque about the whole-body COG."""

    xfrc: jax.Array
    f_xy: jax.Array
    tau_push: jax.Array


@_stage("push")
def push_wrench(c: RolloutConsts, d, e, time) -> PushWrench:
    """The push, as an external force on the torso at ``Push.height`` (world frame); with
    ``Push.point`` or several pushes, :func:`_pushes_wrench`."""
    if isinstance(c.push, (tuple, list)) or c.push.point is not None:
        return _pushes_wrench(c, d, e, time)
    f_xy = push_force(c.push, time, c.dt)
    f = jnp.concatenate([f_xy, jnp.zeros(1)])
    p_app = d.site_xpos[c.push_site].at[2].set(c.push.height)
    torque = jnp.cross(p_app - d.xipos[c.torso], f)
    # (the push's torque about the whole-body COG, which the next tick takes out of the
    # measured dL/dt: what is left is the contact forces' torque, the one the CMP commands,
    # as foot force sensors would measure it)
    tau_push = jnp.cross(p_app - e.com, f)[:2]
    xfrc = jnp.zeros_like(d.xfrc_applied).at[c.torso].set(jnp.concatenate([f, torque]))
    return PushWrench(xfrc=xfrc, f_xy=f_xy, tau_push=tau_push)


def _pushes_wrench(c: RolloutConsts, d, e, time) -> PushWrench:
    """Each push at its own point (its site's x, y, z = its height, on the site's body; no
    point: ``sites.push`` on the torso); forces, body wrenches and the torques about the
    COG add. (A lone push without a point takes :func:`push_wrench`'s own lines: the
    program and numbers of a push before points and several pushes existed.)"""
    xfrc = jnp.zeros_like(d.xfrc_applied)
    f_xy = jnp.zeros(2, d.xfrc_applied.dtype)
    tau_push = jnp.zeros(2, d.xfrc_applied.dtype)
    for p in as_pushes(c.push):
        f2 = one_push_force(p, time, c.dt)
        f = jnp.concatenate([f2, jnp.zeros(1)])
        if p.point is None:
            site, body = c.push_site, c.torso
        else:
            # (a batched index: gathered, and scattered into its body's row below)
            k = jnp.asarray(p.point).astype(jnp.int32)
            site, body = c.point_sites[k], c.point_bodies[k]
        p_app = d.site_xpos[site].at[2].set(p.height)
        torque = jnp.cross(p_app - d.xipos[body], f)
        xfrc = xfrc.at[body].add(jnp.concatenate([f, torque]).astype(xfrc.dtype))
        f_xy = f_xy + f2
        tau_push = tau_push + jnp.cross(p_app - e.com, f)[:2]
    return PushWrench(xfrc=xfrc, f_xy=f_xy, tau_push=tau_push)


class Stepped(NamedTuple):
    """applied: the tick's MJX data with the servo targets and the push set; stepped: after
    ``decimation`` physics steps; next: ``stepped`` where it is finite, else ``applied``
    (the carry's); finite: whether it was; ctrl_applied (nu,): the servo targets after the
    actuation delay; sense: the delay lines after it."""

    applied: object
    stepped: object
    next: object
    finite: jax.Array
    ctrl_applied: jax.Array
    sense: perturb.SenseState


@_stage("terrain")
def terrain_step(c: RolloutConsts, ls: LoopState, gs, e, time) -> perturb.StepState:
    """The terrain step (:mod:`capjax.perturb`): placed under the nominal landing of the
    first step after the push onset whose swing sole clears it, then kept. ``e``: the
    simulated robot's estimate (the truth, not the controller's)."""
    sup = gs.support
    dist = ls.d._impl.contact.dist  # noqa: SLF001  (sphere-floor: each sphere's height)
    clear = jnp.stack([jnp.min(dist[jnp.asarray(c.layout.left, jnp.int32)]),
                       jnp.min(dist[jnp.asarray(c.layout.right, jnp.int32)])])[1 - sup]
    swinging = ~gs.landed & ~gs.fall_mode
    return perturb.update_step(ls.step, c.model, c.model_index, time, first_push(c.push).onset,
                               swinging, 1 - sup, clear, gs.queue[0], e.sole_pos[sup, :2])


@_stage("step_physics")
def step_physics(config: MjxConfig, c: RolloutConsts, d, ctrl, xfrc, sense,
                 step=None) -> Stepped:
    """The servo targets (through the actuation delay) and the push applied, then
    ``decimation`` physics steps of the simulated robot (with the terrain ``step``, a
    perturb.StepState, where there is one)."""
    from capjax._mjx import mjx
    mx_sim = c.mx_sim if step is None else perturb.place_step(c.mx_sim, step, c.model_index)
    ctrl_act, sense = perturb.delay_ctrl(ctrl, sense, c.noise, config.delay_capacity)
    d = d.replace(ctrl=ctrl_act.astype(d.ctrl.dtype),
                  xfrc_applied=xfrc.astype(d.xfrc_applied.dtype))

    def phys(dd, _):
        # (the robot's model errors enter JAX's step; Warp's model is fixed)
        return (c.physics_step(dd) if c.model is None else mjx.step(mx_sim, dd)), None

    d1, _ = jax.lax.scan(phys, d, None, length=config.decimation)
    finite = jnp.all(jnp.isfinite(d1.qpos)) & jnp.all(jnp.isfinite(d1.qvel))
    # Unlike the LIPM, the physics goes on after a fall (the fall motion and the landing on
    # the floor are part of the result); only the records stop.
    d_next = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), d1, d)
    return Stepped(applied=d, stepped=d1, next=d_next, finite=finite, ctrl_applied=ctrl_act,
                   sense=sense)


class RecordState(NamedTuple):
    """The record stage's carry fields (see :class:`LoopState`) and this tick's events:
    live (records still update), touchdown (the swing sole's first contact of its step),
    touchdown_error s (the step's time against its planned touchdown)."""

    live: jax.Array
    support_anchor: jax.Array
    zmp_err2: jax.Array
    zmp_n: jax.Array
    am_sums: jax.Array
    sw_lifted: jax.Array
    td_done: jax.Array
    lift_done: jax.Array
    t_contact_change: jax.Array
    touchdown: jax.Array
    touchdown_error: jax.Array


@_stage("record")
def record(config: MjxConfig, c: RolloutConsts, ls: LoopState, gs, gs1, rec: MjxRecord, cmd,
           sensed: Sensed, mom: MomentumReference, phys: Stepped, time):
    """The per-tick reductions of :class:`MjxRecord`, on the simulated robot (not what was
    sensed): falls, divergence, slip, ZMP and AM tracking, contact timing. Returns
    ``(record after this tick, RecordState)``."""
    e = sensed.sim
    sup, swing_side = gs.support, 1 - gs.support
    live = ~(rec.fell | rec.diverged)
    tilted = jnp.max(jnp.abs(e.torso_tilt)) > config.fall_tilt
    fell_now = live & (e.fall_contact | (e.com[2] < config.fall_com_ratio * c.com0) | tilted)
    sane = phys.finite & physical_state(e.com_vel, e.com[2], phys.stepped.qvel, c.com0)
    # (after a fall as well: the physics goes on, and its records must stay true)
    diverged_now = ~rec.diverged & ~sane
    in_ss_meas = (~gs.landed) & (~gs.fall_mode)
    zerr = jnp.sum((e.zmp - cmd.zmp) ** 2)
    anchor = jnp.where(gs1.steps != gs.steps, e.sole_points, ls.support_anchor)
    slip_now = contact_slip(e.sole_points[sup], ls.support_anchor[sup])
    slip_now = jnp.where(in_ss_meas & (time > config.standing_time), slip_now, 0.0)
    # AM tracking sums (pooled x/y): ticks where the command is in use, away from contact
    # changes (touchdown impacts are not the momentum control's torque).
    changed = jnp.any(e.contact != ls.contact_prev)
    t_change = jnp.where(changed, time, ls.t_contact_change)
    # Per axis, only where balancing torque is requested on that axis (Eq. 33) or probed:
    # the limiter's return law on the other axis is posture regulation, not the momentum
    # strategy (tau_y comes from the x request, tau_x from y).
    tau_cmd_f, tau_meas_f = mom.tau_cmd_f, mom.tau_meas_f
    requested = (jnp.abs(cmd.dcmp_request[::-1]) > config.am_request_min) | mom.probing
    use = ((jnp.abs(tau_cmd_f) > c.am_track_min) & requested & live & ~gs.fall_mode
           & (mom.blend > 0.5) & (time - t_change > IMPACT_WINDOW))
    c_, m_ = jnp.where(use, tau_cmd_f, 0.0), jnp.where(use, tau_meas_f, 0.0)
    am_sums = ls.am_sums + jnp.stack([c_ @ c_, c_ @ m_, m_ @ m_, jnp.sum(c_),
                                      jnp.sum(m_), jnp.sum(use.astype(c.dtype))])
    # Contact timing: the swing sole's first contact after it left the floor against the
    # planned touchdown; the old support's unloading after T_d.
    walking = live & ~gs.fall_mode & (time > config.standing_time)
    c_sw = e.contact[swing_side]
    # (lifted: the sole rose 5 mm; a sole unloading for a tick at lift-off is not a swing
    # and its reloading no touchdown)
    lifted = ls.sw_lifted | (~c_sw & (e.sole_pos[swing_side, 2] > 0.005))
    td_now = walking & lifted & ~ls.td_done & c_sw
    td_err = gs.t - cmd.t_land
    lift_now = walking & ~ls.lift_done & ~c_sw
    new_step = gs1.steps != gs.steps

    rec1 = MjxRecord(**update_mjx_record_fields(
        rec, cmd, live=live, fell_now=fell_now, diverged_now=diverged_now, time=time,
        theta_abs=jnp.abs(e.root_tilt), steps=gs1.steps, step_index=gs.steps,
        onset=first_push(c.push).onset, fall_contact=e.fall_contact, slip=slip_now, com_x=e.com[0],
        fall_posture_error=jnp.max(jnp.abs(phys.next.qpos[c.plant.ctrl_qadr]
                                           - c.plant.ctrl_fall)),
        ang_mom_abs=jnp.abs(sensed.l_meas[:2]), touchdown=td_now, touchdown_error=td_err,
        liftoff=lift_now, t_step=gs.t,
        cp_outside=cp_outside_soles(e.cp, e.sole_pos[:, :2], c.params.sole),
        # (the torso tilt at this tick; read at the end)
        upright=jnp.max(jnp.abs(e.torso_tilt)) < config.fall_tilt))
    counted = in_ss_meas & live
    rs = RecordState(live=live, support_anchor=anchor,
                     zmp_err2=ls.zmp_err2 + jnp.where(counted, zerr, 0.0),
                     zmp_n=ls.zmp_n + jnp.where(counted, 1.0, 0.0), am_sums=am_sums,
                     sw_lifted=lifted & ~new_step, td_done=(ls.td_done | td_now) & ~new_step,
                     lift_done=(ls.lift_done | lift_now) & ~new_step,
                     t_contact_change=t_change, touchdown=td_now, touchdown_error=td_err)
    return rec1, rs


def _trajectory_row(time, sensed: Sensed, gs, cmd, com: ComReference, feet: FootReference,
                    stab: Stabilised, mom: MomentumReference, ik_info, fall: FallMotion,
                    wrench: PushWrench, phys: Stepped, rs: RecordState) -> dict:
    """One tick of ``MjxConfig.record_trajectory``'s output (the simulated robot's
    estimate; ``com_sensed`` the controller's)."""
    e = sensed.sim
    return dict(time=time, com=e.com, com_ref=com.com, cp=e.cp, zmp=cmd.zmp,
                zmp_meas=e.zmp, zmp_raw=cmd.zmp_raw, cmp=cmd.cmp, dcmp=cmd.dcmp,
                target=cmd.target, nominal=cmd.nominal, push_force=wrench.f_xy,
                sole_pos=e.sole_pos, sole_force=e.sole_force, support=gs.support,
                in_ds=cmd.in_ds, fall_mode=gs.fall_mode, detected=cmd.detected,
                margin=cmd.margin, dcmp_request=cmd.dcmp_request, qpos=phys.applied.qpos,
                ctrl=fall.ctrl, swing_ref=feet.swing.pos, root_tilt=e.root_tilt,
                ik_com_err=ik_info.com_err, ik_sole_err=ik_info.sole_pos_err,
                t_lift=cmd.t_lift, time_shift=cmd.time_shift, force_dz=stab.force_dz,
                ankle_phi=stab.ankle_phi, ang_mom=sensed.l_meas, tau_cmd=mom.tau,
                tau_cmd_f=mom.tau_cmd_f, tau_meas_f=mom.tau_meas_f, l_ref=mom.l_ref,
                am_level=mom.level, t_step=gs.t, t_land=cmd.t_land, landed=gs.landed,
                contact=e.contact, touchdown=rs.touchdown, touchdown_error=rs.touchdown_error,
                com_sensed=sensed.est.com, ctrl_applied=phys.ctrl_applied)


def initial_carry(config: MjxConfig, c: RolloutConsts, d0, com_xy0):
    """The scan's carry at t = 0: (LoopState, gait state, MjxRecord). d0: the start state's
    MJX data; com_xy0 (2,) m: its COG (world)."""
    dtype, sole0 = c.dtype, c.plant.sole0
    # Controller starts with its feet where the robot's soles are.
    gs0 = gait_lib.initial_state(c.gait, config.standing_time, dtype)
    gs0 = gs0.replace(feet=sole0[:, :2].astype(dtype),
                      queue=gs0.queue - gs0.feet[1] + sole0[1, :2],
                      target=sole0[1, :2].astype(dtype))
    nan = jnp.asarray(jnp.nan, dtype)
    zero = jnp.zeros((), dtype)
    rec0 = MjxRecord(**initial_mjx_record_fields(dtype))
    pts0 = est_lib.estimate(c.mx, d0, c.est, c.layout, c.omega).sole_points
    sw0 = swing_lib.SwingState(pos=sole0[0], vel=jnp.zeros(3), acc=jnp.zeros(3),
                               correction=jnp.zeros(3))
    no = jnp.asarray(False)
    ls0 = LoopState(d=d0, q_ik=c.plant.q0, swing=sw0, torso_rate_f=jnp.zeros(2, dtype),
                    am_level=zero, l_ref=jnp.zeros(3, dtype), t_fall_mode=nan,
                    ctrl_at_fall=d0.ctrl, support_anchor=pts0,
                    com_ref=jnp.asarray(com_xy0, dtype), com_vel_ref=jnp.zeros(2, dtype),
                    zmp_err_f=jnp.zeros(2, dtype), zmp_cmd_prev=jnp.asarray(com_xy0, dtype),
                    zmp_err2=zero, zmp_n=zero, land_pos=sole0.at[:, 2].set(0.0),
                    force_dz=zero, ankle_phi=jnp.zeros(2, dtype),
                    ankle_side=gs0.support,
                    l_meas=jnp.zeros(3, dtype), tau_push=jnp.zeros(2, dtype),
                    tau_meas_f=jnp.zeros(2, dtype),
                    tau_cmd_f=jnp.zeros(2, dtype), am_sums=jnp.zeros(6, dtype),
                    sw_lifted=no, td_done=~no, lift_done=~no,
                    contact_prev=jnp.ones(2, bool), t_contact_change=zero,
                    sense=perturb.init_sense(est_lib.estimate(c.mx, d0, c.est, c.layout, c.omega),
                                             d0.ctrl, config.sensing_delay,
                                             config.actuation_delay, config.delay_capacity),
                    step=perturb.step_away(dtype) if c.model_index.step_geom >= 0 else None)
    return ls0, gs0, rec0


def finish_record(config: MjxConfig, ls: LoopState, rec: MjxRecord, t_end, dtype) -> MjxRecord:
    """The record after the last tick: unsettled ends, the fall motion's completion, the AM
    tracking's gain and correlation, the ZMP error's RMS, the lead times. t_end: s."""
    scc, scm, smm, sc, sm, n = ls.am_sums
    enough = n >= 25
    var_c = n * scc - sc * sc
    var_m = n * smm - sm * sm
    corr = (n * scm - sc * sm) / jnp.sqrt(jnp.maximum(var_c * var_m, 1e-30))
    # (an upright rollout whose capture point is out of reach at the end is falling)
    unsettled = ~rec.fell & ~rec.diverged & (rec.cp_outside > config.settle_distance)
    crouched = (~jnp.isnan(ls.t_fall_mode) & rec.fall_motion_completed & ~rec.diverged
                & (rec.fall_posture_error < FALL_POSTURE_TOL))
    rec = rec.replace(unsettled=unsettled, fell=rec.fell | unsettled,
                      fall_motion_completed=crouched,
                      t_fall=jnp.where(unsettled, jnp.asarray(t_end, dtype), rec.t_fall))
    return rec.replace(
        am_gain=jnp.where(enough, scm / jnp.maximum(scc, 1e-30), jnp.nan),
        am_corr=jnp.where(enough, corr, jnp.nan),
        lead_time=jnp.where(rec.fell & rec.detected, rec.t_fall - rec.t_detect, jnp.nan),
        detect_to_touch=jnp.where(rec.detected, rec.t_touch - rec.t_detect, jnp.nan),
        zmp_error=jnp.sqrt(ls.zmp_err2 / jnp.maximum(ls.zmp_n, 1.0)))
