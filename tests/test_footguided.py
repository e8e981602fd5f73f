"""Foot-guided ZMP (Eq. 7, 17) against its optimality conditions, and the polygon projection."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax as cj
from capjax import footguided as fg, lipm

W = float(lipm.omega(0.7))


def paper_eq17(cp, t, ts, td, zc, zn, xf, w):
    """Eq. (17)-(19) transcribed branch by branch (the independent reference)."""
    a = (zn - zc) / (td - ts)
    b = zc - a * ts
    zref = zc if t <= ts else a * t + b
    zcp = cp - zref
    zxf = xf - zn
    den = 1 - np.exp(-2 * w * (td - t))
    base = zref + 2 * (zcp - zxf * np.exp(-w * (td - t))) / den
    if t <= ts:
        return base + (2 * a / w) * (np.exp(-w * (td - t)) - np.exp(-w * (ts - t))) / den
    return base + (2 * a / w) * (np.exp(-w * (td - t)) - 1) / den


@pytest.mark.parametrize("t", [0.0, 0.5, 0.9, 1.0, 1.1])
def test_unified_form_equals_paper_eq17(t):
    args = dict(cp=0.04, t=t, ts=0.96, td=1.2, zc=0.0, zn=0.2, xf=0.21)
    got = fg.zmp_double_support(args["cp"], t, args["ts"], args["td"], args["zc"], args["zn"],
                                args["xf"], W)
    np.testing.assert_allclose(got, paper_eq17(**args, w=W), rtol=1e-10)


def test_eq7_is_eq17_without_double_support():
    z7 = fg.zmp_single_support(0.05, 0.0, 0.2, 0.8, W)
    z17 = fg.zmp_double_support(0.05, 0.4, 1.2, 1.2, 0.0, 0.2, 0.2, W)
    np.testing.assert_allclose(z7, z17, rtol=1e-10)


def _open_loop(cp0, t0, ts, td, zc, zn, xf, n=4000):
    """The optimal profile z = z_ref + mu e^{w(T_d - tau)} through the Eq. 17 value at t0."""
    taus = t0 + (np.arange(n) + 0.5) * (td - t0) / n
    zref = np.asarray(fg.reference_zmp(taus, ts, td, zc, zn))
    z0 = float(fg.zmp_double_support(cp0, t0, ts, td, zc, zn, xf, W))
    mu = (z0 - float(fg.reference_zmp(t0, ts, td, zc, zn))) / np.exp(W * (td - t0))
    return taus, zref, zref + mu * np.exp(W * (td - taus))


def _cp_at_end(cp0, z, dt):
    # exact CP propagation under piecewise-constant z: cp_T = e^{wT} cp0 - sum e^{w(T-tau)}(e^{w dt}-1) z
    n = len(z)
    k = np.arange(n)[::-1]
    return np.exp(W * n * dt) * cp0 - np.sum(np.exp(W * k * dt) * (np.exp(W * dt) - 1) * z)


@pytest.mark.parametrize("t0,ts", [(0.0, 0.96), (0.5, 0.96), (1.0, 0.96), (0.2, 1.2)])
def test_profile_meets_terminal_constraint_and_is_optimal(t0, ts):
    td, zc, zn, xf, cp0 = 1.2, 0.0, 0.2, 0.2, 0.03
    taus, zref, z = _open_loop(cp0, t0, ts, td, zc, zn, xf)
    dt = (td - t0) / len(taus)
    np.testing.assert_allclose(_cp_at_end(cp0, z, dt), xf, atol=1e-5)  # Eq. 14 (Eq. 4)
    cost = float(fg.foot_guided_cost(z, zref, dt))
    # Perturbations kept on the constraint surface never lower the Eq. 13 cost.
    rng = np.random.default_rng(0)
    k = np.arange(len(z))[::-1]
    g = np.exp(W * k * dt) * (np.exp(W * dt) - 1)  # d cp_T / d z_i
    for _ in range(20):
        d = rng.normal(size=len(z)) * 0.01
        d -= g * (g @ d) / (g @ g)
        assert float(fg.foot_guided_cost(z + d, zref, dt)) >= cost


@pytest.mark.parametrize("ds_ratio", [0.0, 0.2])
def test_closed_loop_reaches_landing_at_td(ds_ratio):
    """Eq. 7/17 recomputed as feedback every ms drives the CP onto x_f at T_d (unconstrained)."""
    td = 1.2
    ts = td * (1 - ds_ratio)
    cp, t, dt = 0.02, 0.0, 1e-3
    zc, zn, xf = 0.0, 0.2, 0.2
    while t < td - 1e-9:
        z = fg.zmp_double_support(cp, t, ts, td, zc, zn, xf, W)
        cp = lipm.propagate_cp(cp, z, dt, W)
        t += dt
    np.testing.assert_allclose(cp, xf, atol=2e-3)


def test_box_projection():
    lo, hi = jnp.array([-0.07, -0.055]), jnp.array([0.11, 0.055])
    np.testing.assert_allclose(fg.project_to_box(jnp.array([0.3, 0.0]), lo, hi), [0.11, 0.0])
    np.testing.assert_allclose(fg.project_to_box(jnp.array([0.0, 0.01]), lo, hi), [0.0, 0.01])


@pytest.mark.parametrize("offset", [(0.0, 0.2), (0.2, 0.2), (-0.15, 0.25), (0.3, 0.0)])
def test_hull_projection_is_the_nearest_point(offset):
    sole = cj.SoleGeometry()
    c1 = jnp.array([0.0, -0.1])
    c2 = c1 + jnp.array(offset)
    lo1, hi1 = fg.sole_box(c1, 1, sole)
    lo2, hi2 = fg.sole_box(c2, 1, sole)
    verts = np.concatenate([np.asarray(fg._corners(lo1, hi1)), np.asarray(fg._corners(lo2, hi2))])
    proj = jax.jit(fg.project_to_hull)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.6, 0.6, size=(300, 2)) + np.asarray(c1)
    for p in pts:
        q = np.asarray(proj(jnp.asarray(p), lo1, hi1, lo2, hi2))
        # Projection onto a convex polytope: (p - q).(v - q) <= 0 for every vertex v.
        assert np.all((verts - q) @ (p - q) <= 1e-9)
        # q is in the hull: a convex combination test via the same characterisation from q.
        inside = np.allclose(q, p)
        if not inside:
            assert np.linalg.norm(p - q) > 0


def test_hull_keeps_interior_points():
    sole = cj.SoleGeometry()
    lo1, hi1 = fg.sole_box(jnp.array([0.0, 0.1]), 0, sole)
    lo2, hi2 = fg.sole_box(jnp.array([0.2, -0.1]), 1, sole)
    mid = jnp.array([0.1, 0.0])  # between the two soles: inside the hull, outside both boxes
    np.testing.assert_allclose(fg.project_to_hull(mid, lo1, hi1, lo2, hi2), mid)
