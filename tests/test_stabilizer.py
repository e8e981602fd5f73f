"""Foot force difference control (capjax.wholebody.stabilizer) against its closed forms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from capjax.wholebody import ankle_damping_step, force_difference_step, left_share, sole_tilt

FEET = jnp.array([[0.0, 0.1], [0.2, -0.1]])  # left, right sole centres (m)


@pytest.mark.parametrize("zmp, ds, support, want", [
    ((0.0, 0.1), True, 0, 1.0),      # on the left sole: all on the left
    ((0.2, -0.1), True, 1, 0.0),     # on the right sole
    ((0.1, 0.0), True, 0, 0.5),      # midway
    ((0.05, 0.05), True, 1, 0.75),   # a quarter of the way
    ((0.2, 0.1), True, 0, 0.5),      # off the segment: its projection
    ((-0.3, 0.1), True, 0, 1.0),     # beyond the left sole: clipped
    ((0.1, 0.0), False, 1, 0.0),     # single support on the right: all on the right
    ((0.1, 0.0), False, 0, 1.0),
])
def test_left_share_follows_the_zmp_between_the_soles(zmp, ds, support, want):
    np.testing.assert_allclose(left_share(jnp.array(zmp), FEET, ds, support), want, atol=1e-6)


def test_force_difference_step_integrates_the_first_order_law():
    """Constant force error e (in body weights): dz(t) = g e T (1 - exp(-t/T)) (explicit
    Euler at dt = 1 ms, 0.5 s); the heavier-than-wanted left sole is raised (dz > 0)."""
    weight, gain, tau, dt = 1000.0, 0.3, 1.0, 1e-3
    force = jnp.array([700.0, 300.0])           # left carries 70 %, wanted 50 %: e = 0.4
    step = jax.jit(lambda dz: force_difference_step(dz, force, 0.5, weight, gain, tau, 1.0, dt))
    dz = jnp.float32(0.0)
    for _ in range(500):
        dz = step(dz)
    want = gain * 0.4 * tau * (1 - np.exp(-0.5 / tau))
    np.testing.assert_allclose(dz, want, rtol=2e-3)
    assert dz > 0
    # the wanted share met: only the leak acts; the bound holds
    assert abs(force_difference_step(0.01, jnp.array([500.0, 500.0]), 0.5, weight, gain, tau, 1.0, dt)
               - 0.01 * (1 - dt / tau)) < 1e-9
    assert force_difference_step(0.0, force, 0.0, weight, 1e3, tau, 0.04, dt) == pytest.approx(0.04)
    assert force_difference_step(0.0, force, 1.0, weight, 1e3, tau, 0.04, dt) == pytest.approx(-0.04)


def test_ankle_damping_tilts_the_sole_to_press_the_edge_where_the_zmp_falls_short():
    """A commanded ZMP behind and to the left of the measured one: the sole's target
    pitches toe up (its toe, +x, rises) and rolls its left edge (+y) down; the tilt follows
    phi(t) = g e T (1 - exp(-t/T)) per axis and is bounded."""
    gain, tau, dt = 3.0, 0.5, 1e-3
    zmp, meas = jnp.array([-0.10, 0.02]), jnp.array([-0.02, 0.0])   # e = (-0.08, +0.02) m
    step = jax.jit(lambda phi: ankle_damping_step(phi, zmp, meas, gain, tau, 1.0, dt))
    phi = jnp.zeros(2)
    for _ in range(300):
        phi = step(phi)
    decay = tau * (1 - np.exp(-0.3 / tau))
    np.testing.assert_allclose(phi, [gain * -0.08 * decay, -gain * 0.02 * decay], rtol=2e-3)
    rot = sole_tilt(phi)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-6)
    assert (rot @ jnp.array([1.0, 0.0, 0.0]))[2] > 0      # toe up: presses the heel
    assert (rot @ jnp.array([0.0, 1.0, 0.0]))[2] < 0      # left edge down
    np.testing.assert_allclose(ankle_damping_step(jnp.zeros(2), zmp, meas, 1e4, tau, 0.05, dt),
                               [-0.05, -0.05])
