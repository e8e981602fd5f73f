"""Angular momentum through the CMP (Sec. III-D.1, Eq. 30-34) and the posture limit.

The full body realises the CMP shift by whole-body IK with a root-posture limit
``theta_lim``; here that limit is a per-axis rigid-body posture ``theta`` driven by the
torque about the COG, ``J theta_ddot = M g dcmp``: the CMP offset is allowed while the
posture can still be stopped inside ``theta_lim`` with the largest torque, braked
otherwise, and returned to zero (PD at ``am_return`` rad/s) when no torque is asked for.
Index 0 of every ``(2,)`` is the x-axis CMP offset (pitch), index 1 the y-axis one (roll).
"""

from __future__ import annotations

import jax.numpy as jnp

from capjax.footguided import MIN_REMAINING
from capjax.lipm import GRAVITY


def cmp_offset_for_shortage(shortage, remaining, omega_):
    """Eq. (33): CMP shift that makes up the landing shortage ``dx_f`` (m) by ``T_d``."""
    r = jnp.maximum(remaining, MIN_REMAINING)
    return shortage / (1.0 - jnp.exp(omega_ * r))


def torque_about_com(dcmp, mass, gravity=GRAVITY):
    """Eq. (34)/(31): ``tau = M g dcmp`` as (tau_y from dcmp_x, tau_x from dcmp_y), N m."""
    return jnp.stack([-mass * gravity * dcmp[1], mass * gravity * dcmp[0]])


def limit_cmp_offset(dcmp_cmd, theta, theta_dot, params, dt, gravity=GRAVITY):
    """Posture-limited CMP offset: returns ``(dcmp, saturated)``, both ``(2,)``.

    dcmp_cmd: requested offset (m); zero means "return to the reference posture".
    theta, theta_dot: posture (rad, rad/s) in the CMP's sense (theta_ddot = M g dcmp / J).
    saturated: the posture limit is binding (braking) or abs(theta) is within
    ``fall_arm_ratio`` of ``theta_lim``: the strategy cannot give more.
    """
    inertia = jnp.asarray(params.am_inertia)
    u_max = params.cmp_limit
    gain = params.mass * gravity / inertia  # rad/s^2 per m of CMP offset
    a_max = jnp.maximum(gain * u_max, 1e-9)
    active = jnp.abs(dcmp_cmd) > 0.0
    w = params.am_return
    u_ret = -(w * w * theta + 2.0 * w * theta_dot) / gain
    u = jnp.clip(jnp.where(active, dcmp_cmd, u_ret), -u_max, u_max)
    # Would one more tick of u leave a stopping distance beyond the limit?
    acc = gain * u
    th1 = theta + theta_dot * dt + 0.5 * acc * dt * dt
    om1 = theta_dot + acc * dt
    stop = th1 + om1 * jnp.abs(om1) / (2.0 * a_max)
    brake = (jnp.abs(stop) >= params.theta_lim) & (om1 * stop > 0.0)
    u = jnp.where(brake, -jnp.sign(om1) * u_max, u)
    saturated = brake | (jnp.abs(theta) >= params.fall_arm_ratio * params.theta_lim)
    return u, saturated


def integrate_posture(theta, theta_dot, dcmp, params, dt, gravity=GRAVITY):
    """Exact integration of ``J theta_ddot = M g dcmp`` over ``dt`` (constant dcmp)."""
    acc = params.mass * gravity / jnp.asarray(params.am_inertia) * dcmp
    return theta + theta_dot * dt + 0.5 * acc * dt * dt, theta_dot + acc * dt


def cp_shift_capacity(remaining, omega_, params, gravity=GRAVITY):
    """Upper bound (m, (2,)) on how far the CMP strategy can move the capture point in ``remaining`` s.

    Bang-bang use of the whole posture range (-theta_lim to theta_lim): full CMP offset
    for ``t1 = sqrt(2 theta_lim / a_max)``, then full braking for ``t1``; braking that
    would fall after ``remaining`` still has to happen, so it counts against the shift.
    Used to arm the fall detector as soon as even this cannot make up the margin.
    """
    inertia = jnp.asarray(params.am_inertia)
    u_max = params.cmp_limit
    a_max = jnp.maximum(params.mass * gravity / inertia * u_max, 1e-9)
    t1 = jnp.sqrt(2.0 * params.theta_lim / a_max)
    d = jnp.maximum(remaining, 0.0)
    ta = jnp.minimum(t1, d)  # accelerating part inside the horizon
    tb = jnp.clip(d - t1, 0.0, t1)  # braking part inside the horizon
    e = lambda x: jnp.exp(omega_ * x)
    # shift = int_0^d e^{w(d - tau)} w u(tau) dtau
    accel = e(d) - e(d - ta)
    brake = e(d - ta) - e(d - ta - tb)
    return u_max * (accel - brake)
