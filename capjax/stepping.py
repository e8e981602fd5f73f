"""Landing position and timing modification (Sec. III-B, III-C; Fig. 4-5).

Everything here is in the support-foot frame (world axes, origin at the support ankle):
``cp`` is the capture point relative to the support foot, ``zlo``/``zhi`` the ZMP bounds
of the support sole (Eq. 21), ``rlo``/``rhi`` the reachable landing region (Fig. 4). All
vectors are ``(2,)`` = (x, y) and the formulas act per axis.
"""

from __future__ import annotations

import jax.numpy as jnp

from capjax import lipm
from capjax.footguided import MIN_REMAINING

# Stand-ins for "no request" / "as soon as possible" in timing requests: finite, so that
# gradients through jnp.minimum/where never meet inf * 0.
NO_REQUEST = 1e6  # s
ASAP = -1e6  # s


def reachable_region(support_side, stride):
    """Fig. 4: landing region ``(rlo, hi)`` of the swing foot relative to the support foot.

    support_side: 0 left, 1 right. With right support the (left) swing foot lands in
    ``y in [inward, outward]``; mirrored for left support. ``x in [-backward, forward]``.
    """
    right = support_side == 1
    y_lo = jnp.where(right, stride.inward, -stride.outward)
    y_hi = jnp.where(right, stride.outward, -stride.inward)
    return jnp.stack([-stride.backward, y_lo]), jnp.stack([stride.forward, y_hi])


def modify_landing_position(cp, x_f, remaining, ramp, omega_, zlo, zhi):
    """Eq. (24)-(25): the landing position reachable with the ZMP inside ``[zlo, zhi]``.

    If the ZMP that brings ``cp`` onto ``x_f`` at ``T_d`` (Eq. 24) is inside the sole, ``x_f``
    is returned unchanged; otherwise the ZMP is held at the violated bound and the landing
    moves to where that makes the capture point go (Eq. 25).

    remaining: ``T_d - t`` (s). ramp: the part of it spent in double support (s), during
    which the reference ZMP moves onto the landing foot (Eq. 16). The paper's Eq. 24-25
    hold the ZMP on the support sole up to ``T_d``, which is ``ramp = 0``; with the ramp
    the prediction agrees with the foot-guided ZMP of Eq. 17, so an undisturbed gait
    with double support needs no modification.
    """
    r = jnp.maximum(remaining, MIN_REMAINING)
    gain = lipm.landing_gain(r, jnp.minimum(ramp, r), omega_)
    z = jnp.clip(lipm.required_zmp(cp, x_f, gain), zlo, zhi)
    return z + gain * (cp - z)


def _time_to_reach(target, z, cp, t, omega_, phi_ds):
    """Eq. (27)/(29): ``t + ln(phi (target - z)/(cp - z))/omega``, or ASAP if unreachable.

    ``phi_ds`` is :func:`capjax.lipm.ramp_factor` of the double-support time (1 without
    double support, which is the paper's form).
    """
    den = cp - z
    den = jnp.where(jnp.abs(den) < 1e-9, 1e-9, den)
    ratio = phi_ds * (target - z) / den
    ok = ratio > 0.0
    return jnp.where(ok, t + jnp.log(jnp.where(ok, ratio, 1.0)) / omega_, ASAP)


def landing_time_request(cp, x_f_temp, t, omega_, zlo, zhi, rlo, rhi, t_ds=0.0):
    """Eq. (26)-(29): per-axis requested lift-off time ``T_d`` (s, step-local), ``(2,)``.

    ``x_f_temp`` is the temporary modified landing (Eq. 25 at the nominal time). If it lies
    beyond ``rhi`` the request is the time at which the capture point, diverging from the
    ZMP at ``zhi``, reaches ``rhi`` (Eq. 27, shortening for a forward push); symmetric for
    ``rlo``. For the lateral inward limit (Eq. 28-29) the same expression gives the
    *extension* when the push is towards the stance side and the capture point is still
    inside the sole edge, and "as soon as possible" when it is beyond it (the paper's note
    after Eq. 29). Axes needing no change return NO_REQUEST. ``t_ds``: double-support time
    after touchdown (s), as in :func:`modify_landing_position`.
    """
    phi = lipm.ramp_factor(t_ds, omega_)
    t_hi = _time_to_reach(rhi, zhi, cp, t, omega_, phi)
    t_lo = _time_to_reach(rlo, zlo, cp, t, omega_, phi)
    return jnp.where(x_f_temp > rhi, t_hi, jnp.where(x_f_temp < rlo, t_lo, NO_REQUEST))


def modify_landing_time(requests, t_nominal, t, t_min, t_mgn, t_max, t_ds):
    """Sec. III-C: the lower of the axis requests, limited to the allowed step times.

    Returns the modified lift-off time ``T_d`` (step-local s). Limits: step time >= T^min,
    remaining time to touchdown (``T_d - t_ds - t``) >= T^mgn >= 0, step time <= t_max.
    """
    req = jnp.min(requests)
    td = jnp.where(req >= NO_REQUEST, t_nominal, req)
    lo = jnp.maximum(t_min, t + jnp.maximum(t_mgn, 0.0) + t_ds)
    hi = jnp.maximum(t_max, lo)
    return jnp.clip(td, lo, hi)


def decide_landing_time(cp, x_f, t_desired, t, t_ds, omega_, zlo, zhi, rlo, rhi, t_min, t_mgn,
                        t_max):
    """Sec. III-C: the modified lift-off time ``T_d`` (step-local s) for the planned landing ``x_f``.

    The temporary landing (Eq. 25) at the desired time ``t_desired`` gives each axis'
    request (Eq. 26-29); the lower one is used, within the limits of
    :func:`modify_landing_time`. An extension (Eq. 28-29, lateral) moves the landing time
    later, where the *other* axis' temporary landing can leave the reachable region although
    it was inside at the desired time ("landing time modification influences the state in
    the other axis"). So after an extension the temporary landing is evaluated again at the
    extended time, and an axis that is outside there contributes its Eq. 27 time (the latest
    time at which it still reaches the region's edge) to the same "lower value": the
    extension stops where the other axis can still be reached, and never goes below the
    desired time. Without this, an extension decided from the desired time alone could
    carry the capture point beyond ``s_x^max`` (a fall), while a slightly larger push, whose
    forward landing already left the region at the desired time, was shortened and
    recovered: the outcome was not monotone in the push.
    """
    remaining = t_desired - t
    xf_temp = modify_landing_position(cp, x_f, remaining, t_ds, omega_, zlo, zhi)
    req = landing_time_request(cp, xf_temp, t, omega_, zlo, zhi, rlo, rhi, t_ds)
    td = modify_landing_time(req, t_desired, t, t_min, t_mgn, t_max, t_ds)
    # Second look at the extended time (a no-op unless td > t_desired).
    xf_ext = modify_landing_position(cp, x_f, td - t, t_ds, omega_, zlo, zhi)
    req_ext = landing_time_request(cp, xf_ext, t, omega_, zlo, zhi, rlo, rhi, t_ds)
    lo = jnp.maximum(t_min, t + jnp.maximum(t_mgn, 0.0) + t_ds)
    reduced = jnp.maximum(jnp.minimum(td, jnp.min(req_ext)), jnp.maximum(t_desired, lo))
    return jnp.where(td > t_desired, reduced, td)


def project_landing(x_f, rlo, rhi):
    """Projection into the reachable region (Fig. 4) and its shortage ``dx_f = proj - x_f``."""
    p = jnp.clip(x_f, rlo, rhi)
    return p, p - x_f
