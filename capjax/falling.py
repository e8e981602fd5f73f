"""Falling detection from multi-step capturability (Sec. III-E, Eq. 36-41).

The detector predicts the capture point at lift-off ``T_d`` with the ZMP held at the most
favourable edge of the support sole (Eq. 23) and compares it, relative to the landing
foot, with the bounds inside which repeated fastest steps (``T^min``) at the stride limits
bring it back. The signed distance to those bounds is the *capturability margin* (m):
positive means capturable, and it is continuous in the state and the parameters.

Departures from the paper's detector (its rule: the posture close to ``theta_lim`` arms
it, then Eq. 37/39 decide):

- Arming (in :func:`capjax.controller.controller_step`): besides the posture limit
  (``fall_arm_ratio`` of ``theta_lim``, or the limiter braking), the detector is also armed
  when even the largest capture-point shift the angular momentum could still make before
  lift-off (:func:`capjax.momentum.cp_shift_capacity`, the whole posture range used
  bang-bang from rest, whatever the current posture) cannot make up a negative margin on
  some axis. The bound is generous (over a horizon to lift-off, longer than the margin's
  to touchdown), so this seldom arms while the strategy could still help, and it detects
  falls that the posture would reveal only later. Without the angular-momentum
  strategy the detector is always armed. The posture may be a model (the LIPM plant) or the
  measured root tilt and rate (full body): only the limiter's saturation flag is read.
- Persistence (:func:`persistent_detection`): a fall is detected once the armed margin has
  stayed negative for ``ControllerParams.detect_time``, not on a single tick; double
  support (margin not evaluated) pauses the timer.
- The margins are per axis and checked at the support sole's most favourable edge, with
  the double-support time of the gait included in the bounds (:func:`capture_bounds`).
"""

from __future__ import annotations

import jax.numpy as jnp

from capjax import lipm


def sagittal_bounds(e, zlo, zhi, forward, backward):
    """Eq. (37) and its backward mirror: ``(lo, hi)`` for ``x_cp(T_d) - x_f`` (m).

    e: ``exp(omega T^min)``; zlo/zhi: ZMP bounds of the landing sole (relative to it).
    Forward: ``x_cp(T_d) - x_f < z_max + s_x^max / (e - 1)``.
    """
    return zlo - backward / (e - 1.0), zhi + forward / (e - 1.0)


def lateral_two_step_bound(e1, e2, edge_first, edge_second, stride_first, stride_second):
    """Eq. (38) solved for the capture point ``xi0``, in push-direction coordinates.

    The ZMP is held at ``edge_first`` of the landed foot for ``ln(e1)/omega`` s; the other
    foot, ``stride_first`` further along the push, then holds it at its own
    ``edge_second`` for ``ln(e2)/omega`` s; then the first foot lands ``stride_second``
    beyond that. Requiring ``xi2 - (s1 + s2) < xi0`` gives

        xi0 < (a e2 (e1 - 1) + b (e2 - 1) + e2 s1 + s2) / (e1 e2 - 1),

    which with ``e1 = e2 = e^{w T_min}`` (no double support) reads
    ``(e a + b)/(e + 1) + (e s1 + s2)/(e^2 - 1)``. A capture point inside the landed sole
    (``xi0 <= a``) can always be held by the ZMP, so the bound is never below ``a``.
    """
    a, b, s1, s2 = edge_first, edge_second, stride_first, stride_second
    two = (a * e2 * (e1 - 1.0) + b * (e2 - 1.0) + e2 * s1 + s2) / (e1 * e2 - 1.0)
    return jnp.maximum(two, a)


def capture_bounds(omega_, t_min, t_ds, support_side, zlo_land, zhi_land, stride):
    """Bounds ``(lo, hi)``, each (2,), on the predicted capture point relative to the landing foot.

    zlo_land/zhi_land: ZMP bounds of the landing (swing) sole relative to its centre.
    Every step lasts T^min, of which ``t_ds`` is double support, where the ZMP may sit on
    whichever foot is further along the push.

    Sagittal (Eq. 37 and its backward mirror): the landed foot is the one further along
    the push from touchdown on, so the recursion runs touchdown to touchdown.
    Lateral, pushed towards the stance side (e.g. right in right support): the landed foot
    holds its ZMP at its inner edge through its single support, the stance foot steps out
    by s_y^max and holds the outer edge from its touchdown to the next lift-off, then the
    landed foot steps in by s_y^min (Eq. 38 as the paper states it).
    Pushed towards the swing side: the landed foot's outer edge from touchdown to the
    next lift-off, then the other foot's inward-limited step (-s_y^min) and its inner edge,
    then s_y^max; with no double support this is the form printed as Eq. (39).
    With ``t_ds = 0`` all reduce to the paper's single-support forms.
    """
    e = jnp.exp(omega_ * t_min)
    x_lo, x_hi = sagittal_bounds(e, zlo_land[0], zhi_land[0], stride.forward, stride.backward)
    e_short = jnp.exp(omega_ * jnp.maximum(t_min - t_ds, 0.0))
    e_long = jnp.exp(omega_ * (t_min + t_ds))
    right = support_side == 1  # landing foot is the left one: its inner edge is zlo (y<0)
    y_in = jnp.where(right, -zlo_land[1], zhi_land[1])
    y_out = jnp.where(right, zhi_land[1], -zlo_land[1])
    b_stance = lateral_two_step_bound(e_short, e_long, y_in, y_out, stride.outward, -stride.inward)
    b_swing = lateral_two_step_bound(e_long, e_short, y_out, y_in, -stride.inward, stride.outward)
    y_lo = jnp.where(right, -b_stance, -b_swing)
    y_hi = jnp.where(right, b_swing, b_stance)
    return jnp.stack([x_lo, y_lo]), jnp.stack([x_hi, y_hi])


def capturability_margin(cp, x_land, to_touchdown, to_liftoff, support_side, omega_, zlo, zhi,
                         bound_lo, bound_hi):
    """Signed margin (m) of the predicted capture point to the bounds of :func:`capture_bounds`.

    cp, x_land, zlo, zhi: support-foot frame; to_touchdown/to_liftoff: s to T_s and T_d.
    Each bound is checked with the ZMP at the support sole's edge towards it (Eq. 23 with
    the most favourable edge), up to touchdown, or for a lateral push towards the stance
    side up to lift-off (the stance sole stays the outermost through double support).
    Returns the per-axis margin ``(2,)``; capturable iff both are positive.
    """
    rs = jnp.maximum(to_touchdown, 0.0)
    rd = jnp.maximum(to_liftoff, 0.0)
    right = support_side == 1
    r_hi = jnp.stack([rs, jnp.where(right, rs, rd)])
    r_lo = jnp.stack([rs, jnp.where(right, rd, rs)])
    xi_hi = lipm.propagate_cp(cp, zhi, r_hi, omega_) - x_land
    xi_lo = lipm.propagate_cp(cp, zlo, r_lo, omega_) - x_land
    return jnp.minimum(bound_hi - xi_hi, xi_lo - bound_lo)


def persistent_detection(t_negative, violated, evaluated, detect_time, dt):
    """Detection with persistence: ``(detected, t_negative')``.

    t_negative: s for which the armed margin has been negative so far (whole ticks).
    violated: this tick's margin is armed and negative. evaluated: the margin was
    evaluated this tick (single support, not in fall mode).
    An evaluated tick adds ``dt`` while violated and resets the timer otherwise; a tick
    that is not evaluated (double support) leaves it as it is: it carries no evidence
    either way, and a reset there would, for a fall that shows at the end of a single
    support, postpone the detection by the whole double support plus ``detect_time``. A
    fall is detected on a violated tick once the timer, this tick included, reaches
    ``detect_time`` to within half a tick (immune to the rounding of the sum); with
    ``detect_time = 0`` that is every violated tick, the single-tick rule.
    """
    timer = jnp.where(evaluated, jnp.where(violated, t_negative + dt, 0.0), t_negative)
    detected = evaluated & violated & (timer >= detect_time - 0.5 * dt)
    return detected, timer
