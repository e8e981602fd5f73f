"""The unified balance controller of Fig. 3, one control tick, pure JAX.

Order of the strategies as the push grows: foot-guided ZMP in the support polygon
(Sec. II), landing timing then position inside the reachable region (III-B, III-C),
angular momentum for the remaining shortage (III-D), falling detection and fall mode
(III-E). ``controller_step`` is single-robot and jit/vmap/grad-compatible: every branch
is a ``jnp.where``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from capjax import falling, footguided, gait as gait_lib, lipm, momentum, stepping
from capjax._struct import pytree_dataclass

# Margin reported on ticks where it is not evaluated (double support, fall mode), m.
MARGIN_UNSET = 10.0
#: Peak over mean speed of a rest-to-rest minimum-jerk segment (15/8): a landing the swing
#: foot can reach in time T at peak speed v lies within v T / SWING_PEAK_RATIO of it.
SWING_PEAK_RATIO = 1.875


@pytree_dataclass
class Observation:
    """What the controller measures. com, com_vel: (2,) world m, m/s (horizontal COG).
    theta, theta_dot: (2,) posture for the CMP's x and y (rad, rad/s).

    A plant whose swing foot takes time to move (the full body) also gives swing_foot:
    (2,) world m, where the swing foot is now, swing_speed: m/s, the most its horizontal
    speed may reach, and swing_lead: s before touchdown by which its horizontal motion
    ends. The landing is then also kept where the foot can get to in the time left (a
    departure from Eq. 25, see :func:`controller_step`). None (the LIPM plant): feet move
    at once, as in the paper's model.
    """

    com: jax.Array
    com_vel: jax.Array
    theta: jax.Array
    theta_dot: jax.Array
    swing_foot: jax.Array | None = None
    swing_speed: jax.Array | None = None
    swing_lead: jax.Array | None = None


@pytree_dataclass
class Command:
    """Controller output for one tick (world frame unless stated).

    zmp: (2,) m, projected into the support polygon. zmp_raw: (2,) m, Eq. 7/17 before the
    projection. dcmp: (2,) m, realised CMP offset; cmp = zmp + dcmp (Eq. 31).
    cp: (2,) m. target: (2,) m, current landing. nominal: (2,) m, planned landing.
    t_land, t_lift: step-local s. time_shift: s, modified minus nominal lift-off.
    in_ds: bool. margin: m, capturability margin (MARGIN_UNSET when not evaluated).
    armed, detected: bool (detection armed / a fall detected on this tick).
    am_saturated: bool. dcmp_request: (2,) m, the CMP offset asked for balance (Eq. 33,
    held through double support) before the posture limiter; zero when none is asked (the
    limiter's return to the reference posture is in ``dcmp`` only).
    """

    zmp: jax.Array
    zmp_raw: jax.Array
    dcmp: jax.Array
    cmp: jax.Array
    cp: jax.Array
    target: jax.Array
    nominal: jax.Array
    t_land: jax.Array
    t_lift: jax.Array
    time_shift: jax.Array
    in_ds: jax.Array
    margin: jax.Array
    armed: jax.Array
    detected: jax.Array
    am_saturated: jax.Array
    dcmp_request: jax.Array


def _on(flag):
    return jnp.asarray(flag) > 0.5


def controller_step(params, gait, state, obs, dt):
    """One tick: returns ``(new GaitState, Command)``.

    params: ControllerParams; gait: GaitParams; state: GaitState; obs: Observation;
    dt: control period (s).
    """
    st = params.strategies
    w = lipm.omega(params.com_height)
    cp = lipm.capture_point(obs.com, obs.com_vel, w)
    sup = state.support
    swing = 1 - sup
    x_sup = state.feet[sup]
    t = state.t
    in_ds = state.landed
    fall_mode = state.fall_mode
    zero2 = jnp.zeros(2, cp.dtype)

    # Support-foot frame quantities (Sec. III-B).
    zlo, zhi = footguided.sole_box(zero2, sup, params.sole)
    rlo, rhi = stepping.reachable_region(sup, params.stride_limits)
    cp_s = cp - x_sup
    nominal = state.queue[0]
    nominal_s = nominal - x_sup
    can_modify = (~in_ds) & (state.t_land - t > params.t_mgn) & (~fall_mode)

    # Timing first (Eq. 26-29), at the temporary landing of Eq. 25 with the nominal time,
    # checked again at an extended time (see stepping.decide_landing_time). Recomputed
    # from the nominal time every tick, so the decision is a function of the state alone.
    t_nom = state.t_lift_nominal
    t_ds = gait.t_ds
    td_mod = stepping.decide_landing_time(cp_s, nominal_s, t_nom, t, t_ds, w, zlo, zhi, rlo,
                                          rhi, params.t_min, params.t_mgn, params.t_max)
    td = jnp.where(_on(st.step_timing), td_mod, t_nom)
    # Then position (Eq. 25) with the modified time, projected into Fig. 4's region.
    xf_des = stepping.modify_landing_position(cp_s, nominal_s, td - t, t_ds, w, zlo, zhi)
    xf_proj, _ = stepping.project_landing(xf_des, rlo, rhi)
    land_s = jnp.where(_on(st.step_position), xf_proj, nominal_s)
    if obs.swing_foot is not None:
        # Swing reach (not in the paper, whose feet are the LIPM's): the landing, modified
        # or nominal, is kept within the square the swing foot can cover before its
        # horizontal motion ends at a minimum-jerk peak speed of swing_speed. A landing it
        # cannot reach would be struck at 2 m/s, unloading and sliding the stance foot;
        # the shortfall goes to the angular-momentum request below, as any the region leaves.
        t_xy = jnp.maximum(td - t_ds - t - obs.swing_lead, 0.0)
        reach = obs.swing_speed * t_xy / SWING_PEAK_RATIO
        sw_s = obs.swing_foot - x_sup
        land_s = jnp.clip(land_s, sw_s - reach, sw_s + reach)
    target = jnp.where(can_modify, x_sup + land_s, state.target)
    t_lift = jnp.where(can_modify, td, state.t_lift)
    t_land = jnp.where(can_modify, td - t_ds, state.t_land)

    # Angular momentum (Eq. 32-34): shortage of the current landing, held through DS.
    remaining = t_lift - t
    ramp = jnp.clip(t_lift - jnp.maximum(t, t_land), 0.0, remaining)
    desired = stepping.modify_landing_position(cp_s, target - x_sup, remaining, ramp, w, zlo, zhi)
    dcmp_ss = momentum.cmp_offset_for_shortage((target - x_sup) - desired, remaining, w)
    am_on = _on(st.angular_momentum) & (~fall_mode)
    # (low-passed over am_request_time in single support, from the value held in DS;
    # a = 1 when it is 0: the paper's unfiltered request)
    a = dt / (params.am_request_time + dt)
    dcmp_ss = state.dcmp_hold + a * (dcmp_ss - state.dcmp_hold)
    dcmp_cmd = jnp.where(am_on, jnp.where(in_ds, state.dcmp_hold, dcmp_ss), 0.0)
    dcmp, am_sat = momentum.limit_cmp_offset(dcmp_cmd, obs.theta, obs.theta_dot, params, dt)
    # With the strategy off (or in fall mode) no torque is asked for at all: a measured
    # posture (full body) would otherwise be "returned" by the limiter's return law.
    dcmp = jnp.where(am_on, dcmp, 0.0)

    # Foot-guided ZMP (Eq. 17; Eq. 7 when double support is empty), then projection.
    z_raw = footguided.zmp_double_support(cp, t, t_land, t_lift, x_sup, target, target, w)
    z_raw = jnp.where(fall_mode, cp, z_raw)
    lo_s, hi_s = footguided.sole_box(x_sup, sup, params.sole)
    lo_w, hi_w = footguided.sole_box(state.feet[swing], swing, params.sole)
    z_hull = footguided.project_to_hull(z_raw, lo_s, hi_s, lo_w, hi_w)
    zmp = jnp.where(in_ds, z_hull, footguided.project_to_box(z_raw, lo_s, hi_s))

    # Falling detection (Eq. 36-41), evaluated while the landing is still being decided.
    zlo_l, zhi_l = footguided.sole_box(zero2, swing, params.sole)
    b_lo, b_hi = falling.capture_bounds(w, params.t_min, t_ds, sup, zlo_l, zhi_l,
                                        params.stride_limits)
    m_axes = falling.capturability_margin(cp_s, target - x_sup, t_land - t, remaining, sup, w,
                                          zlo, zhi, b_lo, b_hi)
    evaluated = (~in_ds) & (~fall_mode)
    margin = jnp.where(evaluated, jnp.min(m_axes), MARGIN_UNSET)
    # Armed once the angular momentum cannot help any more (Sec. III-E): its posture limit
    # binds, or even its largest possible effect cannot make up the margin (a departure,
    # see capjax.falling). ``am_sat`` is all that is read of the posture, which may be the
    # LIPM's model or the full body's measured root tilt and rate.
    capacity = momentum.cp_shift_capacity(remaining, w, params)
    hopeless = jnp.any(m_axes + capacity < 0.0)
    armed = jnp.where(_on(st.angular_momentum), jnp.any(am_sat) | hopeless, True)
    # Detected once the armed margin has stayed negative for detect_time (paused in DS).
    persistent, t_negative = falling.persistent_detection(
        state.t_negative, armed & (margin < 0.0), evaluated, params.detect_time, dt)
    detected = persistent & _on(st.fall_detection)
    new_fall_mode = fall_mode | (detected & _on(st.fall_mode))

    new_state = gait_lib.advance(state, gait, dt, target, t_land, t_lift, dcmp_cmd, in_ds,
                                 new_fall_mode, t_negative)
    cmd = Command(
        zmp=zmp, zmp_raw=z_raw, dcmp=dcmp, cmp=zmp + dcmp, cp=cp, target=target,
        nominal=nominal, t_land=t_land, t_lift=t_lift, time_shift=t_lift - t_nom,
        in_ds=in_ds, margin=margin, armed=armed, detected=detected,
        am_saturated=jnp.any(am_sat), dcmp_request=dcmp_cmd)
    return new_state, cmd
