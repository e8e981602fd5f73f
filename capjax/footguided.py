"""Foot-guided ZMP (Sec. II-A, II-B) and its projection into the support polygon.

Sugihara's foot-guided control picks the ZMP profile closest to a reference that brings
the capture point onto the landing target at the lift-off time ``T_d`` (Eq. 13-14).
"""

from __future__ import annotations

import jax.numpy as jnp

from capjax.lipm import ramp_factor

# Remaining times below this are clamped: Eq. 7/17 are 0/0 at T_d = t, and a ZMP commanded
# in the last millisecond is projected onto the polygon anyway.
MIN_REMAINING = 1e-3  # s


def zmp_single_support(cp, x_sup, x_f, remaining, omega_):
    """Eq. (7): ZMP that drives ``cp`` to ``x_f`` in ``remaining`` s, reference ``x_sup``."""
    r = jnp.maximum(remaining, MIN_REMAINING)
    e1 = jnp.exp(-omega_ * r)
    return x_sup + 2.0 * ((cp - x_sup) - (x_f - x_sup) * e1) / (1.0 - e1 * e1)


def reference_zmp(t, t_land, t_lift, z_cur, z_next):
    """Eq. (10)-(12), (16): constant ``z_cur`` until ``T_s``, then linear to ``z_next`` at ``T_d``."""
    dd = jnp.maximum(t_lift - t_land, 1e-9)
    frac = jnp.clip((t - t_land) / dd, 0.0, 1.0)
    return z_cur + (z_next - z_cur) * frac


def zmp_double_support(cp, t, t_land, t_lift, z_cur, z_next, x_f, omega_):
    """Eq. (17)-(19): foot-guided ZMP with the double-support linear reference.

    Valid before (``t <= T_s``) and during (``t > T_s``) double support. The two branches of
    Eq. (17) are evaluated as one expression: with ``D = T_d - t`` and the remaining
    reference integral written in closed form,

        z = z_ref(t) + 2 (Zcp - e^{-wD} Zx_f - (z_next - z_ref(t)) e^{-wD} phi) / (1 - e^{-2wD})

    where ``phi = (e^{w D'} - 1)/(w D')`` over the remaining ramp ``D' = T_d - max(t, T_s)``;
    this equals the paper's ``(2a/w)(e^{-wD} - e^{-w(T_s - t)})`` term, stays finite for a
    zero-length double support (``phi -> 1``: Eq. 7 with ``T = T_d``) and needs no division
    by ``T_d - T_s``.
    """
    d = jnp.maximum(t_lift - t, MIN_REMAINING)
    z_ref = reference_zmp(t, t_land, t_lift, z_cur, z_next)
    ramp = jnp.minimum(jnp.maximum(t_lift - jnp.maximum(t, t_land), 0.0), d)
    e1 = jnp.exp(-omega_ * d)
    phi = ramp_factor(ramp, omega_)
    zcp = cp - z_ref          # Eq. (18)
    zxf = x_f - z_next        # Eq. (19)
    num = zcp - e1 * zxf - (z_next - z_ref) * e1 * phi
    return z_ref + 2.0 * num / (1.0 - e1 * e1)


def foot_guided_cost(zmp_profile, z_ref_profile, dt):
    """Eq. (13) cost ``1/2 int (z - z_ref)^2`` for sampled profiles (for tests and studies)."""
    return 0.5 * jnp.sum((zmp_profile - z_ref_profile) ** 2, axis=0) * dt


# --- Support polygon -------------------------------------------------------------------

def sole_box(center, side, sole, safe=True):
    """Axis-aligned sole rectangle ``(lo, hi)``, each ``(2,)`` m, of the foot at ``center``.

    side: 0 left, 1 right (the y extents are mirrored). ``safe`` applies the ZMP margins.
    """
    m = jnp.asarray(1.0 if safe else 0.0)
    front = sole.front - m * sole.margin_front
    rear = sole.rear - m * sole.margin_rear
    inner = sole.inner - m * sole.margin_inner
    outer = sole.outer - m * sole.margin_outer
    is_left = side == 0
    y_lo = jnp.where(is_left, -inner, -outer)
    y_hi = jnp.where(is_left, outer, inner)
    lo = center + jnp.stack([-rear, y_lo])
    hi = center + jnp.stack([front, y_hi])
    return lo, hi


def _project_segment(p, a, b):
    ab = b - a
    den = jnp.sum(ab * ab, axis=-1, keepdims=True)
    lam = jnp.clip(jnp.sum((p - a) * ab, axis=-1, keepdims=True) / jnp.maximum(den, 1e-12), 0.0, 1.0)
    return a + lam * ab


def _corners(lo, hi):
    return jnp.stack([lo, jnp.stack([hi[0], lo[1]]), hi, jnp.stack([lo[0], hi[1]])])


def project_to_box(p, lo, hi):
    """Nearest point of the rectangle ``[lo, hi]`` (single support)."""
    return jnp.clip(p, lo, hi)


def project_to_hull(p, lo1, hi1, lo2, hi2):
    """Nearest point of the convex hull of two equal-size axis-aligned rectangles.

    The hull is the Minkowski sum of one rectangle with the segment joining their centres;
    its boundary lies on the 8 rectangle edges and the 4 segments joining corresponding
    corners, all inside the hull, so the nearest of the 12 segment projections is the
    nearest hull point when ``p`` is outside. Inside is decided by a slab test of that
    segment against the rectangle centred at ``p``.
    """
    c1 = 0.5 * (lo1 + hi1)
    c2 = 0.5 * (lo2 + hi2)
    h = 0.5 * (hi1 - lo1)
    d = c2 - c1
    # Inside test: is there lam in [0,1] with |c1 + lam d - p| <= h (per axis)?
    small = jnp.abs(d) < 1e-12
    ds = jnp.where(small, 1.0, d)
    t1 = (p - h - c1) / ds
    t2 = (p + h - c1) / ds
    lam_lo = jnp.where(small, jnp.where(jnp.abs(c1 - p) <= h, -jnp.inf, jnp.inf), jnp.minimum(t1, t2))
    lam_hi = jnp.where(small, jnp.where(jnp.abs(c1 - p) <= h, jnp.inf, -jnp.inf), jnp.maximum(t1, t2))
    inside = jnp.maximum(jnp.max(lam_lo), 0.0) <= jnp.minimum(jnp.min(lam_hi), 1.0)
    k1 = _corners(lo1, hi1)
    k2 = _corners(lo2, hi2)
    a = jnp.concatenate([k1, k2, k1])
    b = jnp.concatenate([jnp.roll(k1, -1, axis=0), jnp.roll(k2, -1, axis=0), k2])
    q = _project_segment(p[None, :], a, b)
    dist2 = jnp.sum((q - p[None, :]) ** 2, axis=-1)
    nearest = q[jnp.argmin(dist2)]
    return jnp.where(inside, p, nearest)
