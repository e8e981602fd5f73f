"""Swing-foot trajectories: minimum-jerk re-targeting and the Eq. 42 correction."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from capjax.wholebody import swing


def _run(targets, t_lands, dt=0.002, t_end=None, height=0.05):
    st = swing.SwingState(pos=jnp.zeros(3), vel=jnp.zeros(3), acc=jnp.zeros(3), correction=jnp.zeros(3))
    step = jax.jit(swing.swing_step)
    out = []
    t = 0.0
    n = int(round((t_end or t_lands) / dt))
    for k in range(n):
        tgt, tl = targets(t), t_lands(t) if callable(t_lands) else t_lands
        st = step(st, jnp.asarray(tgt), t, tl, height, dt)
        t += dt
        out.append(np.concatenate([np.asarray(st.pos), np.asarray(st.vel)]))
    return np.array(out)


def test_lands_on_target_at_touchdown_with_zero_velocity():
    tr = _run(lambda t: [0.3, 0.2], 0.96)
    np.testing.assert_allclose(tr[-1, :3], [0.3, 0.2, 0.0], atol=1e-9)
    np.testing.assert_allclose(tr[-1, 3:], 0.0, atol=1e-9)
    assert tr[:, 2].max() == pytest.approx(0.05, abs=1e-3)  # apex at mid-swing


def test_retargeting_mid_swing_is_smooth():
    """Target and touchdown time change at 0.4 s: position and velocity stay continuous."""
    dt = 0.002
    tr = _run(lambda t: [0.1, 0.2] if t < 0.4 else [0.35, 0.16],
              lambda t: 0.96 if t < 0.4 else 0.7, dt=dt, t_end=0.7)
    np.testing.assert_allclose(tr[-1, :3], [0.35, 0.16, 0.0], atol=1e-9)
    dv = np.abs(np.diff(tr[:, 3:], axis=0)).max()
    dp = np.abs(np.diff(tr[:, :3], axis=0)).max()
    assert dp < 3.0 * dt  # no position jump (speed < 3 m/s)
    assert dv < 40.0 * dt  # no velocity jump (acceleration < 40 m/s^2)


def test_correction_is_rate_and_magnitude_limited():
    c = jnp.zeros(3)
    for _ in range(2000):
        c = swing.swing_correction(c, jnp.array([0.2, 0.0, 0.0]), jnp.zeros(3), 10.0, 0.002)
    np.testing.assert_allclose(c, [0.05, 0.0, 0.0])
    c1 = swing.swing_correction(jnp.zeros(3), jnp.array([0.2, 0, 0]), jnp.zeros(3), 10.0, 0.002)
    np.testing.assert_allclose(c1[0], 0.05 * 0.002)


def test_minjerk_blend_endpoints():
    np.testing.assert_allclose(swing.minjerk_blend(jnp.array([-1.0, 0.0, 0.5, 1.0, 2.0])),
                               [0.0, 0.0, 0.5, 1.0, 1.0])


@pytest.mark.parametrize("vf", [0.0, -0.15, 0.4])
def test_quintic_meets_end_velocity(vf):
    """minjerk_coeffs reaches (xf, vf, 0) at T from an arbitrary start (closed form check)."""
    x0, v0, a0, xf, T = 0.05, 0.3, -2.0, -0.01, 0.37
    c = swing.minjerk_coeffs(x0, v0, a0, xf, T, vf)
    p = np.polynomial.Polynomial(np.asarray(c, float))
    np.testing.assert_allclose([p(0), p.deriv()(0), p.deriv(2)(0)], [x0, v0, a0], atol=1e-12)
    np.testing.assert_allclose([p(T), p.deriv()(T), p.deriv(2)(T)], [xf, vf, 0.0], atol=1e-9)


def _run_landing(land_speed, xy_lead, t_land=0.96, dt=0.002):
    st = swing.SwingState(pos=jnp.zeros(3), vel=jnp.zeros(3), acc=jnp.zeros(3), correction=jnp.zeros(3))
    step = jax.jit(swing.swing_step)
    out = []
    for k in range(int(round(t_land / dt))):
        st = step(st, jnp.asarray([0.3, 0.2]), k * dt, t_land, 0.05, dt, land_speed, xy_lead, 1.0)
        out.append(np.concatenate([np.asarray(st.pos), np.asarray(st.vel)]))
    return np.array(out)


def test_landing_reaches_floor_on_time_with_landing_speed_and_xy_done_first():
    """The descent meets the floor at t_land at the landing speed, not hovering above it
    (the plain minimum-jerk is within 2 mm of the floor for its last ~85 ms); the
    horizontal motion is over xy_lead before touchdown."""
    dt, t_land = 0.002, 0.96
    plain = _run_landing(0.0, 0.0)
    fast = _run_landing(0.15, 0.08)
    half = int(round(0.5 * t_land / dt))
    hover = lambda tr: dt * np.sum(tr[half:, 2] < 0.002)  # noqa: E731
    assert hover(plain) > 0.07
    assert hover(fast) < 0.02
    np.testing.assert_allclose(fast[-1, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(fast[-1, 5], -0.15, atol=1e-9)
    k_lead = int(round((t_land - 0.08) / dt))
    np.testing.assert_allclose(fast[k_lead:, :2], [[0.3, 0.2]] * (len(fast) - k_lead), atol=1e-9)
    assert np.abs(fast[:, 3:5]).max() < 1.0  # horizontal speed bound


def test_step_shortened_mid_swing_does_not_dive_through_the_floor():
    """A touchdown brought forward during the rise (a timing modification, as on the full
    body after a forward push: 0.96 s -> 0.744 s between 0.25 and 0.39 s) moves the apex
    time towards now. The height reference stays above the floor until touchdown, at a
    vertical speed a servo follows, and still lands on time at the landing speed (before
    the fix the squeezed rise's acceleration carried into the descent and drove the
    reference 19 cm below the floor at 2.9 m/s)."""
    dt = 0.002
    t_land = lambda t: float(np.clip(0.96 - 1.5 * (t - 0.25), 0.744, 0.96))  # noqa: E731
    st = swing.SwingState(pos=jnp.zeros(3), vel=jnp.zeros(3), acc=jnp.zeros(3), correction=jnp.zeros(3))
    step = jax.jit(swing.swing_step)
    zs, vz = [], []
    for k in range(int(round(0.744 / dt))):
        st = step(st, jnp.asarray([0.3, -0.1]), k * dt, t_land(k * dt), 0.05, dt, 0.15, 0.08, 1.0)
        zs.append(float(st.pos[2]))
        vz.append(float(st.vel[2]))
    zs, vz = np.array(zs), np.array(vz)
    assert zs.min() > -1e-6
    assert np.abs(vz).max() < 0.6
    np.testing.assert_allclose([zs[-1], vz[-1]], [0.0, -0.15], atol=1e-6)
    assert zs.max() > 0.03  # it still clears the floor
