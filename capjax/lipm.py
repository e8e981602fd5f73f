"""Linear inverted pendulum: omega, capture point, exact propagation (Sec. II-A, III-B).

All functions act on one axis or on ``(2,)`` horizontal vectors alike (they broadcast);
positions in m, velocities in m/s, times in s.
"""

from __future__ import annotations

import jax.numpy as jnp

GRAVITY = 9.80665  # m/s^2


def omega(com_height, zmp_height=0.0, gravity=GRAVITY):
    """Eq. (2): ``omega = sqrt(g / (z_G - z_Z))`` in 1/s."""
    return jnp.sqrt(gravity / (com_height - zmp_height))


def capture_point(com, com_vel, omega_):
    """Eq. (15): ``x_cp = x_G + xdot_G / omega`` (m)."""
    return com + com_vel / omega_


def propagate_com(com, com_vel, zmp, dt, omega_):
    """Eq. (20) solved exactly over ``dt`` for a constant ZMP (or CMP).

    Returns ``(com, com_vel)`` after ``dt``.
    """
    c = jnp.cosh(omega_ * dt)
    s = jnp.sinh(omega_ * dt)
    rel = com - zmp
    return zmp + rel * c + com_vel * (s / omega_), rel * (omega_ * s) + com_vel * c


def propagate_cp(cp, zmp, dt, omega_):
    """Eq. (23): capture point after ``dt`` under a constant ZMP (from Eq. 22)."""
    return jnp.exp(omega_ * dt) * (cp - zmp) + zmp


def required_zmp(cp, x_f, gain):
    """Eq. (24), middle term: the ZMP that brings ``cp`` onto ``x_f`` at ``T_d``.

    gain: ``e^{w(T_d - t)}`` for a constant ZMP (the paper), or :func:`landing_gain` when
    the double-support ramp is included. Needs ``gain > 1`` (0/0 at 1).
    """
    return (x_f - gain * cp) / (1.0 - gain)


def ramp_factor(ramp, omega_):
    """``phi = (exp(w r) - 1) / (w r)`` for a ZMP ramp of ``r`` s (1 at r = 0), smooth at 0."""
    x = omega_ * ramp
    small = jnp.abs(x) < 1e-6
    xs = jnp.where(small, 1.0, x)
    return jnp.where(small, 1.0 + 0.5 * x, jnp.expm1(xs) / xs)


def propagate_cp_ramp(cp, z_a, z_b, remaining, ramp, omega_):
    """Eq. (23) with the double-support reference of Eq. (16) appended.

    The ZMP is held at ``z_a`` until ``remaining - ramp`` s from now, then moves linearly to
    ``z_b`` over the last ``ramp`` s (the double support before lift-off). Closed form:
    ``e^{wD}(cp - z_a) + z_a - (z_b - z_a)(phi - 1)``; with ``ramp = 0`` it is Eq. (23).
    """
    phi = ramp_factor(ramp, omega_)
    return jnp.exp(omega_ * remaining) * (cp - z_a) + z_a - (z_b - z_a) * (phi - 1.0)


def landing_gain(remaining, ramp, omega_):
    """``E = e^{wD} / phi(ramp)``: the landing that the ZMP held at ``z`` until the double
    support (then ramped onto the landing, Eq. 16) makes the capture point meet at ``T_d``
    is ``x_f = z + E (cp - z)``. With no double support ``E = e^{wD}`` (Eq. 25)."""
    return jnp.exp(omega_ * remaining) / ramp_factor(ramp, omega_)
