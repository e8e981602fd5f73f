"""Closed-loop behaviour of the controller on the LIPM plant (Sec. II-III, Fig. 2, 5)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax as cj
from capjax import lipm

DT = 0.005
TRAJ = cj.LipmConfig(dt=DT, duration=6.0, dtype="float64", record_trajectory=True)
SUMMARY = cj.LipmConfig(dt=DT, duration=6.0, dtype="float64")
B = 64  # one batch size for every batched test: one compilation per config

ZMP_ONLY = cj.Strategies(step_position=0.0, step_timing=0.0, angular_momentum=0.0,
                         fall_detection=0.0)
POSITION = cj.Strategies(step_timing=0.0, angular_momentum=0.0, fall_detection=0.0)
TIMING = cj.Strategies(angular_momentum=0.0, fall_detection=0.0)
MOMENTUM = cj.Strategies(fall_detection=0.0)

run_one = jax.jit(cj.simulate, static_argnames="config")
run_batch = jax.jit(cj.simulate_batch, static_argnames=("config", "params_axes"))


def pushes(mags, dirs=0.0, onset=1.0, duration=0.1):
    mags = np.atleast_1d(np.asarray(mags, float))
    n = len(mags)
    assert n <= B
    pad = lambda v: jnp.asarray(np.concatenate([np.broadcast_to(v, (n,)), np.zeros(B - n)]))
    return cj.Push(magnitude=pad(mags), direction=pad(dirs), onset=pad(onset),
                   duration=pad(duration), height=pad(1.0)), n


def np_tree(tree):
    """Records as a dict of NumPy arrays; trajectories (dicts) likewise."""
    if hasattr(tree, "__dataclass_fields__"):
        tree = vars(tree)
    return {k: np.asarray(v) for k, v in tree.items()}


@functools.lru_cache(maxsize=None)
def nominal_traj(step_length=0.0, step_time=1.2, ds_ratio=0.2):
    g = cj.GaitParams(step_length=step_length, step_time=step_time, ds_ratio=ds_ratio)
    rec, tr = run_one(cj.ControllerParams(), g, cj.Push(), config=TRAJ)
    return np_tree(rec), np_tree(tr)


# ---- Fig. 2 ------------------------------------------------------------------------------
def test_fig2_capture_point_reaches_support_foot_at_end_of_double_support():
    """Step 0.2 m, cycle 1.5 s, 20 % double support: at every lift-off the CP is on the
    new support foot within 1 mm (the lift-off happens on the 5 ms tick ending nearest T_d);
    the ZMP never needs the polygon projection and stays in the support polygon."""
    rec, tr = nominal_traj(0.2, 1.5, 0.2)
    sup = tr["support"]
    switch = np.nonzero(np.diff(sup))[0] + 1
    assert len(switch) >= 3
    for i in switch:
        foot = tr["feet"][i][sup[i]]
        assert np.linalg.norm(tr["cp"][i] - foot) < 1e-3
    assert tr["feet"][switch[-1]][sup[switch[-1]]][0] == pytest.approx(0.2 * (len(switch) - 1), abs=1e-9)
    np.testing.assert_allclose(tr["zmp"], tr["zmp_raw"], atol=1e-9)
    sole = cj.SoleGeometry()
    for i in range(len(sup)):
        s = sup[i]
        lo, hi = cj.footguided.sole_box(tr["feet"][i][s], s, sole)
        lo2, hi2 = cj.footguided.sole_box(tr["feet"][i][1 - s], 1 - s, sole)
        z = tr["zmp"][i]
        if tr["in_ds"][i]:
            q = cj.footguided.project_to_hull(jnp.asarray(z), lo, hi, lo2, hi2)
        else:
            q = np.clip(z, lo, hi)
        assert np.allclose(q, z, atol=1e-12)
    assert not rec["fell"] and not rec["detected"]


@pytest.mark.parametrize("step_length", [0.0, 0.2])
def test_undisturbed_gait_needs_no_strategy(step_length):
    rec, tr = nominal_traj(step_length)
    assert rec["n_steps"] >= 4
    assert rec["step_shift"] < 1e-9 and rec["time_shortened"] < 1e-9
    assert rec["time_extended"] < 1e-9 and rec["cmp_offset"] < 1e-9
    assert rec["zmp_saturation"] < 1e-9 and rec["margin"] > 0.02


# ---- Recoverable boundaries (Eq. 24, 25) -------------------------------------------------
def _impulse_bound(p, g, onset, stride):
    """Largest impulse-like (one tick) forward push at ``onset`` that the ZMP (stride = 0)
    or the ZMP plus landing position (stride = s_x^max) can recover, from closed forms.

    The push adds ``F (e^{w dt} - 1)/(M w^2)`` to the CP on the next tick (Eq. 20). With the
    ZMP held at the front edge up to touchdown and, in double support, at the front edge of
    the landed foot (the hull's front), the CP relative to the landed foot at lift-off is
    xi0(F); repeated steps of the same stride at the nominal time converge iff
    ``xi0 < z_max + s e^{w T_ds} / (e^{w T} - 1)`` (Eq. 25 at the stride limit, applied
    step after step; with s = 0 it is Eq. 24's "ZMP alone": xi0 < z_max).
    """
    _, tr = nominal_traj(0.0, g.step_time, g.ds_ratio)
    k = int(round(onset / DT))
    w = float(lipm.omega(p.com_height))
    zmax = p.sole.front - p.sole.margin_front
    cp1 = tr["cp"][k + 1][0] - tr["feet"][k + 1][tr["support"][k + 1]][0]
    to_land = g.t_ss - tr["t_step"][k + 1]
    per_newton = (np.exp(w * DT) - 1) / (p.mass * w * w)
    bound = zmax + stride * np.exp(w * g.t_ds) / (np.exp(w * g.step_time) - 1)

    def xi0(f):
        c = np.exp(w * to_land) * (cp1 + f * per_newton - zmax) + zmax
        return np.exp(w * g.t_ds) * (c - stride - zmax) + zmax

    # xi0 is affine in f
    f0, f1 = 0.0, 1000.0
    a = (xi0(f1) - xi0(f0)) / (f1 - f0)
    return (bound - xi0(0.0)) / a


@pytest.mark.parametrize("ds_ratio", [0.0, 0.2])
@pytest.mark.parametrize("which,tol", [("zmp", 0.02), ("position", 0.06)])
def test_recoverable_boundary_matches_closed_form(which, tol, ds_ratio):
    """Bisected by a grid of 64 pushes around the prediction (1 % apart)."""
    g = cj.GaitParams(ds_ratio=ds_ratio)
    strat = ZMP_ONLY if which == "zmp" else POSITION
    p = cj.ControllerParams(strategies=strat)
    onset = 1.0
    stride = 0.0 if which == "zmp" else p.stride_limits.forward
    f_pred = _impulse_bound(p, g, onset, stride)
    mags = f_pred * np.linspace(0.7, 1.33, B)
    batch, n = pushes(mags, onset=onset, duration=DT)
    rec = np_tree(run_batch(p, g, batch, config=SUMMARY)[0])
    fell = rec["fell"][:n]
    assert not fell[0] and fell[-1]
    # the outcome is monotone in the magnitude: one boundary
    assert np.all(np.diff(fell.astype(int)) >= 0)
    f_sim = mags[np.argmax(fell)]
    assert f_sim == pytest.approx(f_pred, rel=tol)
    if which == "zmp":
        assert np.all(rec["step_shift"][:n] < 1e-9)


def test_each_added_strategy_never_shrinks_the_recoverable_set():
    sets = [ZMP_ONLY, POSITION, TIMING, MOMENTUM]
    stacked = jax.tree_util.tree_map(lambda *x: jnp.repeat(jnp.asarray(x), 16), *sets)
    p = cj.ControllerParams(strategies=stacked)
    # 16 pushes: 4 directions x 4 impulses, each run under the 4 strategy sets
    d, m = np.meshgrid(np.deg2rad([0, 90, 180, 270]), [150.0, 300.0, 450.0, 600.0], indexing="ij")
    batch, n = pushes(np.tile(m.ravel(), 4), np.tile(d.ravel(), 4), onset=1.0)
    axes = cj.batch_axes(p, "strategies")
    rec = np_tree(run_batch(p, cj.GaitParams(), batch, config=SUMMARY, params_axes=axes)[0])
    ok = ~rec["fell"].reshape(4, 16)
    for k in range(3):
        assert np.all(ok[k + 1] >= ok[k]), f"strategy set {k + 1} lost pushes set {k} recovered"
    assert ok[3].sum() > ok[0].sum()  # and the full set does recover more


# ---- Timing (Fig. 5) ---------------------------------------------------------------------
def test_step_time_extended_for_push_towards_stance_side_and_shortened_forward():
    p = cj.ControllerParams()
    # right support runs 0.6-1.56 s: push right (-y) at 0.9 s (17-19 N s), and forward hard
    batch, n = pushes([170.0, 190.0, 400.0, 500.0], [-np.pi / 2, -np.pi / 2, 0.0, 0.0], onset=0.9)
    rec = np_tree(run_batch(p, cj.GaitParams(), batch, config=SUMMARY)[0])
    assert rec["time_extended"][0] > 0.02 and rec["time_extended"][1] > 0.02
    assert rec["time_shortened"][0] < 1e-9
    assert rec["time_shortened"][2] > 0.05 and rec["time_shortened"][3] > 0.05
    assert not rec["fell"][:n].any()


def test_extension_respects_t_max_and_shortening_respects_t_min():
    g = cj.GaitParams()
    p = cj.ControllerParams(t_max=1.4, t_min=0.7)
    batch, n = pushes([190.0, 900.0], [-np.pi / 2, 0.0], onset=0.9)
    rec = np_tree(run_batch(p, g, batch, config=SUMMARY)[0])
    assert rec["time_extended"][0] <= 1.4 - g.step_time + 1e-9
    assert rec["time_shortened"][1] <= g.step_time - 0.7 + 1e-9


# ---- Monotone outcome (Sec. III-C: an extension must not lose the other axis) ------------
@pytest.mark.parametrize("cases", [
    [(330.0, "right", 38.0), (30.0, "left", 38.0)],    # forward, towards the stance side
    [(220.0, "right", 28.0), (140.0, "left", 28.0)],   # backward, towards the stance side
])
def test_outcome_is_monotone_in_the_impulse(cases):
    """0.1 s pushes at mid single support, impulses over 14 N s in 0.5 N s steps around each
    direction's boundary: once a push falls, every larger one falls too (one boundary, so
    that run_boundary's bisection is valid). With a lateral extension decided from the
    nominal time alone, 41.5-43.5 N s at 330 deg fell while 44-50.5 N s recovered (and
    32-33 N s fell at 220 deg while 34-39.5 N s recovered; the mirrors in left support)."""
    g = cj.GaitParams(ds_ratio=0.2)
    imp = np.arange(29) * 0.5
    mags, dirs, onsets = [], [], []
    for deg, side, lo in cases:
        k = 0 if side == "right" else 1  # walking starts with right support at 0.6 s
        mags.append((lo + imp) / 0.1)
        dirs.append(np.full(29, np.deg2rad(deg)))
        onsets.append(np.full(29, 0.6 + k * g.step_time + 0.5 * g.t_ss))
    batch, n = pushes(np.concatenate(mags), np.concatenate(dirs), np.concatenate(onsets))
    rec = np_tree(run_batch(cj.ControllerParams(strategies=MOMENTUM), g, batch, config=SUMMARY)[0])
    fell = rec["fell"][:n].reshape(len(cases), 29)
    for (deg, side, lo), f in zip(cases, fell):
        row = "".join("F" if x else "." for x in f)
        assert f[-1] and not f[0], f"{deg} deg {side}: the range misses the boundary: {row}"
        assert np.all(np.diff(f.astype(int)) >= 0), f"{deg} deg {side}, from {lo} N s: {row}"


def test_am_request_is_low_passed_over_am_request_time():
    """The filtered request follows f_k = f_(k-1) + a (raw_k - f_(k-1)), a = dt/(tau+dt),
    from the value held (0 here), with raw_k the unfiltered request of the same states;
    tau = 0 is the paper's unfiltered request."""
    from capjax import controller as ctl, gait as gl
    p, g, dt = cj.ControllerParams(), cj.GaitParams(), 0.002
    gs = gl.initial_state(g, 0.0, jnp.float64)
    still = ctl.Observation(com=gs.feet[1], com_vel=jnp.zeros(2), theta=jnp.zeros(2),
                            theta_dot=jnp.zeros(2))
    gs, _ = ctl.controller_step(p, g, gs, still, dt)  # into right single support
    assert not bool(gs.landed)
    pushed = still.replace(com_vel=jnp.asarray([1.2, 0.3]))
    step = jax.jit(ctl.controller_step, static_argnums=())
    raw, filt = [], []
    g0, g1 = gs, gs
    tau = 0.05
    pf = p.replace(am_request_time=tau)
    for _ in range(30):
        g0, c0 = step(p, g, g0, pushed, dt)
        g1, c1 = step(pf, g, g1, pushed, dt)
        raw.append(np.asarray(c0.dcmp_request))
        filt.append(np.asarray(c1.dcmp_request))
    a = dt / (tau + dt)
    f = np.zeros(2)
    for r, got in zip(raw, filt):
        f = f + a * (r - f)
        np.testing.assert_allclose(got, f, rtol=1e-9, atol=1e-12)
    assert np.abs(raw[0]).max() > 0.05  # a real request (beyond cmp_limit), not a zero


@pytest.mark.parametrize("speed", [0.5, 1.0])
def test_swing_reach_bounds_the_landing(speed):
    """With the swing foot observed (the full body), a pushed landing stays within the
    square a minimum-jerk swing at peak ``swing_speed`` covers in the time left before
    its horizontal motion ends; the shortfall turns into an angular-momentum request.
    Without it (the LIPM plant) the landing is the paper's Eq. 25 one, further away."""
    from capjax import controller as ctl, gait as gl
    p, g, dt = cj.ControllerParams(strategies=MOMENTUM), cj.GaitParams(), 0.002
    gs = gl.initial_state(g, 0.0, jnp.float64)
    still = ctl.Observation(com=gs.feet[1], com_vel=jnp.zeros(2), theta=jnp.zeros(2),
                            theta_dot=jnp.zeros(2))
    gs, _ = ctl.controller_step(p, g, gs, still, dt)  # into right single support
    pushed = still.replace(com_vel=jnp.asarray([0.9, 0.2]))
    _, free = ctl.controller_step(p, g, gs, pushed, dt)
    foot = gs.feet[0]
    lead = 0.08
    bound = pushed.replace(swing_foot=foot, swing_speed=jnp.asarray(speed),
                           swing_lead=jnp.asarray(lead))
    _, cmd = ctl.controller_step(p, g, gs, bound, dt)
    reach = speed * max(float(cmd.t_land) - float(gs.t) - lead, 0.0) / ctl.SWING_PEAK_RATIO
    d_free = np.abs(np.asarray(free.target - foot))
    d = np.abs(np.asarray(cmd.target - foot))
    assert d_free.max() > reach + 0.05  # the paper's landing is out of reach here
    assert np.all(d <= reach + 1e-9), (d, reach)
    np.testing.assert_allclose(d.max(), reach, rtol=1e-9)  # as far as it can get
    req = lambda c: float(np.linalg.norm(np.asarray(c.dcmp_request)))
    assert req(cmd) > req(free)
