"""Swing-foot trajectories that re-target smoothly, and the swing-foot correction (Sec. III-F).

The swing foot follows a minimum-jerk (quintic) segment recomputed every tick from its
current position, velocity and acceleration to the current landing target and time, so a
landing modified mid-swing (position or timing) bends the path without a jump in position,
velocity or acceleration. Height: up to ``swing_height`` at mid-swing, then down to the
floor, each a quintic segment.

Touchdown on time. A descent that ends with zero velocity (the plain minimum-jerk) hovers
within 2 mm of the floor for the last ~85 ms, so millimetres of tracking error make the
foot strike that much early. The descent therefore ends at the planned touchdown with a
finite landing speed ``land_speed`` (m/s; the foot crosses the last 2 mm in ~10 ms), and
the horizontal motion is finished ``xy_lead`` s before touchdown so that the foot comes
down vertically onto its landing point instead of striking while still moving sideways
(which slid the stance foot after modified steps). The horizontal speed is bounded by
``max_speed`` (m/s; auto_stabilizer uses 1 m/s): a late modification that cannot be
reached in time is approached at that speed.
"""

from __future__ import annotations

import jax.numpy as jnp

from capjax._math import safe_norm

from capjax._struct import pytree_dataclass

#: s: the shortest rise to the apex the height reference is given (see swing_step).
RISE_MIN_TIME = 0.1
#: m/s^2: bound on the vertical acceleration a re-planned height segment starts from.
Z_ACC_MAX = 20.0
#: m: how far below the floor plane the height reference may go (a late contact).
Z_FLOOR_DEPTH = 0.02


def minjerk_coeffs(x0, v0, a0, xf, T, vf=0.0):
    """Quintic from (x0, v0, a0) to (xf, vf, 0) in ``T`` s: coefficients c0..c5."""
    T = jnp.maximum(T, 1e-6)
    d = xf - x0
    c3 = (20.0 * d - (8.0 * vf + 12.0 * v0) * T - 3.0 * a0 * T * T) / (2.0 * T ** 3)
    c4 = (-30.0 * d + (14.0 * vf + 16.0 * v0) * T + 3.0 * a0 * T * T) / (2.0 * T ** 4)
    c5 = (12.0 * d - 6.0 * (vf + v0) * T - a0 * T * T) / (2.0 * T ** 5)
    return x0, v0, 0.5 * a0, c3, c4, c5


def minjerk_advance(x0, v0, a0, xf, T, dt, vf=0.0):
    """State (x, v, a) ``dt`` s along the quintic to ``(xf, vf)`` at ``T``; once T <= dt,
    at the target moving on at ``vf``."""
    c0, c1, c2, c3, c4, c5 = minjerk_coeffs(x0, v0, a0, xf, T, vf)
    t = dt
    x = c0 + c1 * t + c2 * t ** 2 + c3 * t ** 3 + c4 * t ** 4 + c5 * t ** 5
    v = c1 + 2 * c2 * t + 3 * c3 * t ** 2 + 4 * c4 * t ** 3 + 5 * c5 * t ** 4
    a = 2 * c2 + 6 * c3 * t + 12 * c4 * t ** 2 + 20 * c5 * t ** 3
    done = T <= dt
    zero = jnp.zeros_like(x)
    vf = jnp.broadcast_to(jnp.asarray(vf, x.dtype), jnp.shape(x))
    return jnp.where(done, xf, x), jnp.where(done, vf, v), jnp.where(done, zero, a)


def minjerk_blend(tau):
    """Minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 of ``tau`` clipped to [0, 1]."""
    s = jnp.clip(tau, 0.0, 1.0)
    return s ** 3 * (10.0 - 15.0 * s + 6.0 * s * s)


@pytree_dataclass
class SwingState:
    """pos, vel, acc: (3,) world m, m/s, m/s^2 of the swing-foot reference.
    correction: (3,) m, accumulated Eq. 42 offset."""

    pos: object
    vel: object
    acc: object
    correction: object


def swing_step(state, target_xy, t, t_land, swing_height, dt, land_speed=0.0, xy_lead=0.0,
               max_speed=jnp.inf, land_z=0.0):
    """Advance the swing reference one tick. ``t``: step-local time (s); the swing runs from
    the start of the step (``t = 0``) to touchdown ``t_land``; apex at the midpoint.

    land_speed: m/s downwards at touchdown (0: the plain minimum-jerk). xy_lead: s before
    touchdown at which the horizontal motion ends. max_speed: bound on the horizontal
    speed (m/s). land_z: the ground's height at the landing (m; a known terrain step):
    the apex is ``swing_height`` above it and the foot descends to it. Defaults give the
    plain minimum-jerk swing onto z = 0.
    """
    remaining = t_land - t
    # Horizontal: to the target by t_land - xy_lead; a target further than max_speed can
    # cover in that time gets the time it needs at that speed (it still lands on time).
    t_xy = jnp.maximum(remaining - xy_lead, 0.0)
    dist = safe_norm(target_xy - state.pos[:2])
    t_xy = jnp.maximum(t_xy, jnp.minimum(1.875 * dist / max_speed, jnp.maximum(remaining, 0.0)))
    xy, vxy, axy = minjerk_advance(state.pos[:2], state.vel[:2], state.acc[:2], target_xy,
                                   t_xy, dt)
    t_mid = 0.5 * t_land
    rising = t < t_mid
    z_target = jnp.where(rising, swing_height + land_z, land_z)
    # (a shortened step moves the apex time towards now: a rise squeezed into a few ticks
    # ends with ~100 m/s^2 of downward acceleration, which the descent's quintic inherits
    # and dives through the floor with (a step shortened mid-swing drove the reference
    # 19 cm below the floor and struck 0.34 s early). The rise is given at least
    # RISE_MIN_TIME; it may then end a little below the apex.)
    z_T = jnp.where(rising, jnp.maximum(t_mid - t, RISE_MIN_TIME), remaining)
    vz_end = jnp.where(rising, 0.0, -land_speed)
    a_in = jnp.clip(state.acc[2], -Z_ACC_MAX, Z_ACC_MAX)
    z, vz, az = minjerk_advance(state.pos[2], state.vel[2], a_in, z_target, z_T, dt, vz_end)
    # Past touchdown (a late contact) the reference keeps descending at the landing speed,
    # until the foot finds the floor (the plant then holds it), at most 2 cm below; and it
    # never goes further below the floor than that before.
    late = (~rising) & (remaining <= 0.0)
    z = jnp.where(late, jnp.minimum(state.pos[2], land_z) - land_speed * dt, z)
    below = z < land_z - Z_FLOOR_DEPTH
    z = jnp.maximum(z, land_z - Z_FLOOR_DEPTH)
    vz, az = jnp.where(below, 0.0, vz), jnp.where(below, 0.0, az)
    return SwingState(pos=jnp.concatenate([xy, z[None]]), vel=jnp.concatenate([vxy, vz[None]]),
                      acc=jnp.concatenate([axy, az[None]]), correction=state.correction)


def swing_correction(correction, p_act_rel, p_ref_rel, k, dt, limit=0.05, rate_limit=0.05):
    """Eq. (42): ``d/dt dp = k (p_act - p_ref)`` on the swing foot relative to the support
    foot, as an offset *subtracted* from the reference so the actual foot is driven back
    onto the planned path; rate and magnitude limited (50 mm/s, 50 mm: facts)."""
    rate = jnp.clip(k * (p_act_rel - p_ref_rel), -rate_limit, rate_limit)
    return jnp.clip(correction + rate * dt, -limit, limit)
