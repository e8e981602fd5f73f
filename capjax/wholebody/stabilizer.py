"""The stabiliser's contact-level parts: ankle damping and foot force difference control.

Below the pattern generator the paper's robot runs a stabiliser that realises the generated
ZMP on its contacts. On a position-controlled robot standing on two feet, how the weight is
shared between the soles is set by millimetres of their height difference, not by the COG:
without control, the foot that must take the load can stay light (it then slides, and a
foot lifted while it still carries the weight drags the body). Foot force difference
control (as in Kajita et al., IROS 2010) moves the soles' height difference until the
measured left-minus-right normal force equals the share that the generated ZMP asks for.
Within one sole, the ZMP is moved by the ankle torque: a position-controlled ankle presses
the sole's edge when its orientation target is tilted (damping control, same source), so
the measured ZMP reaches a heel or toe ZMP that the COG motion alone realises late.
"""

from __future__ import annotations

import jax.numpy as jnp


def left_share(zmp, sole_xy, double_support, support):
    """Fraction of the weight the left sole should carry.

    zmp: (2,) m, the generated ZMP (world). sole_xy: (2, 2) m, left and right sole centres.
    double_support: bool. support: int, the support side in single support (0 left).
    In double support the ZMP's position along the segment from the left to the right sole
    (0 at the left sole, 1 at the right, clipped); in single support all on the support sole.
    """
    seg = sole_xy[1] - sole_xy[0]
    a_right = jnp.clip(jnp.dot(zmp - sole_xy[0], seg) / jnp.maximum(jnp.dot(seg, seg), 1e-6),
                       0.0, 1.0)
    return jnp.where(double_support, 1.0 - a_right, jnp.where(support == 0, 1.0, 0.0))


def force_difference_step(dz, sole_force, share_left, weight, gain, time_constant, limit, dt):
    """One tick of ``d dz/dt = gain (dF - dF_ref) / weight - dz / time_constant``.

    dz: m, left sole height minus right sole height added to the IK's sole targets (the left
    target is raised by dz/2, the right lowered by dz/2). sole_force: (2,) N, measured normal
    forces (left, right). share_left: the left sole's wanted fraction of their sum.
    weight: N (normalises the gain: m/s per body weight of force error). A left sole heavier
    than wanted raises it. Returns the new dz, bounded by ``limit`` (m).
    """
    total = sole_force[0] + sole_force[1]
    err = (sole_force[0] - sole_force[1] - (2.0 * share_left - 1.0) * total) / weight
    dz = dz + dt * (gain * err - dz / time_constant)
    return jnp.clip(dz, -limit, limit)


def ankle_damping_step(phi, zmp, zmp_measured, gain, time_constant, limit, dt):
    """One tick of ZMP (damping) control at the support ankle, single support.

    phi: (2,) rad, tilt of the support sole's orientation target: (pitch about y, roll
    about x). ``d phi/dt = gain (e_x, -e_y) - phi / time_constant`` with e = zmp -
    zmp_measured (m, world): a ZMP that falls short towards the toe tilts the target toe
    down (positive pitch), towards the left edge rolls it left edge down (negative roll), so
    the stiff ankle servo presses that edge. Bounded by ``limit`` (rad).
    """
    e = zmp - zmp_measured
    phi = phi + dt * (gain * jnp.stack([e[0], -e[1]]) - phi / time_constant)
    return jnp.clip(phi, -limit, limit)


def sole_tilt(phi):
    """(3, 3) rotation ``R_y(phi[0]) R_x(phi[1])`` of a sole tilted by ``phi`` (rad)."""
    cy, sy, cx, sx = jnp.cos(phi[0]), jnp.sin(phi[0]), jnp.cos(phi[1]), jnp.sin(phi[1])
    rot_y = jnp.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    rot_x = jnp.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    return rot_y @ rot_x
