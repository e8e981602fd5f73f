"""Closed forms of Sec. II-A/III-B against integration of Eq. (20)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from capjax import lipm


def test_omega_and_capture_point():
    w = lipm.omega(0.7)
    np.testing.assert_allclose(w, np.sqrt(9.80665 / 0.7))
    np.testing.assert_allclose(lipm.capture_point(0.1, 0.37, w), 0.1 + 0.37 / w)


@pytest.mark.parametrize("zmp", [-0.05, 0.0, 0.08])
def test_eq23_matches_integrated_eq20(zmp):
    w = lipm.omega(0.75)
    x, v = 0.02, 0.3
    dt, n = 1e-3, 700
    for _ in range(n):  # Eq. 20 stepped exactly tick by tick
        x, v = lipm.propagate_com(x, v, zmp, dt, w)
    cp0 = lipm.capture_point(0.02, 0.3, w)
    np.testing.assert_allclose(lipm.capture_point(x, v, w),
                               lipm.propagate_cp(cp0, zmp, n * dt, w), rtol=1e-10)


def test_propagate_com_against_rk4():
    """Eq. 20 closed form against a fine RK4 integration of xdd = w^2 (x - z)."""
    w = lipm.omega(0.7)
    z = 0.03

    w = float(w)

    def f(s):  # (NumPy: 20,000 eager JAX dispatches took 90 s)
        return np.array([s[1], w * w * (s[0] - z)])

    s = np.array([0.0, 0.2])
    h = 1e-4
    for _ in range(5000):
        k1 = f(s); k2 = f(s + h / 2 * k1); k3 = f(s + h / 2 * k2); k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    x, v = lipm.propagate_com(0.0, 0.2, z, 0.5, w)
    np.testing.assert_allclose([x, v], s, rtol=1e-8)


@pytest.mark.parametrize("ramp", [0.0, 0.1, 0.3])
def test_cp_ramp_closed_form_matches_integration(ramp):
    w = lipm.omega(0.7)
    cp, za, zb, D = 0.05, 0.1, 0.3, 0.6
    n = 6000
    dt = D / n
    taus = (np.arange(n) + 0.5) * dt  # piecewise-constant ZMP at each piece's midpoint
    z = np.where(taus < D - ramp, za, za + (zb - za) * (taus - (D - ramp)) / max(ramp, 1e-12))
    c = cp
    for zi in z:
        c = lipm.propagate_cp(c, zi, dt, w)
    np.testing.assert_allclose(lipm.propagate_cp_ramp(cp, za, zb, D, ramp, w), c, atol=1e-6)


def test_landing_gain_reduces_to_eq25_without_double_support():
    w = lipm.omega(0.7)
    np.testing.assert_allclose(lipm.landing_gain(0.8, 0.0, w), np.exp(w * 0.8))


def test_ramp_factor_smooth_at_zero():
    w = lipm.omega(0.7)
    check_grads(lambda r: lipm.ramp_factor(r, w), (0.0,), order=1, modes=("rev",))
    check_grads(lambda r: lipm.ramp_factor(r, w), (0.2,), order=2)
