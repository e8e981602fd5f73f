"""Falling detection (Sec. III-E) against the truth of the same controller on the LIPM plant."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax as cj
from capjax import falling

CFG = cj.LipmConfig(dt=0.005, duration=5.0, dtype="float32")


@pytest.mark.parametrize("t_min", [0.4, 0.6])
def test_bounds_reduce_to_paper_without_double_support(t_min):
    """With t_ds = 0 the sagittal bound is Eq. 37 and the swing-side lateral bound Eq. 39."""
    w = float(cj.omega(0.7))
    sole = cj.SoleGeometry()
    s = cj.StrideLimits()
    zlo, zhi = cj.footguided.sole_box(jnp.zeros(2), 0, sole)  # landing foot: left
    lo, hi = falling.capture_bounds(w, t_min, 0.0, 1, zlo, zhi, s)
    e = np.exp(w * t_min)
    np.testing.assert_allclose(hi[0], zhi[0] - s.forward / (1 - e), rtol=1e-6)  # Eq. 37
    y_in, y_out = -float(zlo[1]), float(zhi[1])
    eq39 = (y_in + y_out * e) / (1 + e) - (s.outward - s.inward * e) / (1 - e * e)
    np.testing.assert_allclose(hi[1], max(eq39, y_out), rtol=1e-6)


def test_two_step_bound_is_the_fixed_point_of_the_recursion():
    """At the bound, two fastest steps return the CP to the same offset (Eq. 38 equality)."""
    e1, e2, a, b, s1, s2 = 3.0, 7.0, 0.05, 0.06, 0.4, -0.16
    xi0 = float(falling.lateral_two_step_bound(e1, e2, a, b, s1, s2))
    xi1 = e1 * (xi0 - a) + a
    xi2 = e2 * (xi1 - s1 - b) + s1 + b
    np.testing.assert_allclose(xi2 - (s1 + s2), xi0, rtol=1e-6)


@pytest.fixture(scope="module")
def sweep():
    """16 directions x 12 magnitudes x 2 onsets (one in each support), detection only."""
    d, m, o = np.meshgrid(np.linspace(0, 2 * np.pi, 16, endpoint=False),
                          np.linspace(50.0, 1150.0, 12), [0.9, 2.0], indexing="ij")
    n = d.size
    push = cj.Push(magnitude=jnp.asarray(m.ravel()), direction=jnp.asarray(d.ravel()),
                   onset=jnp.asarray(o.ravel()), duration=jnp.full(n, 0.1),
                   height=jnp.ones(n))
    p = cj.ControllerParams(strategies=cj.Strategies(fall_mode=0.0))
    rec, _ = jax.jit(cj.simulate_batch, static_argnames="config")(p, cj.GaitParams(), push, config=CFG)
    return {k: np.asarray(v) for k, v in vars(rec).items()}


def test_detection_agrees_with_truth(sweep):
    """On the LIPM, where Eq. 37-39 describe the plant, every fall is detected before it
    happens and no recoverable push is flagged."""
    fell, det = sweep["fell"], sweep["detected"]
    assert 0.2 < fell.mean() < 0.8  # the sweep spans both outcomes
    assert not np.any(det & ~fell), "false detections on recoverable pushes"
    assert not np.any(fell & ~det), "missed falls"
    lead = sweep["lead_time"][fell]
    assert np.all(lead > 0.0)
    assert not sweep["diverged"].any()
    print(f"lead time before the fall: min {lead.min():.3f} s, median {np.median(lead):.3f} s, "
          f"max {lead.max():.3f} s over {fell.sum()} falls")


def test_fall_mode_stops_walking():
    p = cj.ControllerParams()
    cfg = cj.LipmConfig(dt=0.005, duration=3.0, dtype="float32", record_trajectory=True)
    rec, tr = jax.jit(cj.simulate, static_argnames="config")(
        p, cj.GaitParams(), cj.Push(magnitude=1000.0, direction=0.0, onset=0.9), config=cfg)
    assert bool(rec.detected)
    fm = np.asarray(tr["fall_mode"])
    k = np.argmax(fm)
    assert fm[k:].all()
    feet = np.asarray(tr["feet"])
    sup = np.asarray(tr["support"])
    assert np.all(feet[k:] == feet[k]) and np.all(sup[k:] == sup[k])  # no more steps
    assert np.all(np.asarray(tr["margin"])[k + 1:] == cj.controller.MARGIN_UNSET)
    assert float(rec.t_fall) > float(rec.t_detect)


# ---- Persistence of the detection (ControllerParams.detect_time) --------------------------
def test_persistence_helper():
    """A fall is detected once the armed margin has been negative for detect_time (whole
    ticks, to within half a tick); a non-negative or unarmed tick resets the timer, an
    unevaluated one (double support) pauses it; detect_time = 0 is the single-tick rule."""
    dt = 0.005
    #            negative ticks ...         reset   DS pause        negative again
    violated = [1, 1, 1, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]
    evaluated = [1, 1, 1, 1, 1, 1, 1, 0, 0, 1, 1, 1, 1, 1]

    def run(detect_time):
        timer, out = 0.0, []
        for v, e in zip(violated, evaluated):
            det, timer = falling.persistent_detection(
                jnp.asarray(timer), jnp.asarray(bool(v)), jnp.asarray(bool(e)), detect_time, dt)
            out.append(bool(det))
        return np.array(out)

    np.testing.assert_array_equal(run(0.0), np.array(violated, bool) & np.array(evaluated, bool))
    # 0.03 s = 6 ticks: the run of 3 is suppressed; the later run counts 3 ticks, pauses
    # through the two unevaluated ticks, and fires on its 6th negative tick
    expect = np.zeros(len(violated), bool)
    expect[11:] = True
    np.testing.assert_array_equal(run(0.03), expect)
    np.testing.assert_array_equal(run(0.029), expect)  # rounded to the nearest tick
    assert not run(1.0).any()


def _bad_and_good_obs(p, g):
    """A right-support state with a capture point hopelessly far forward, and a benign one."""
    s = cj.gait.initial_state(g, 0.6, jnp.float64)
    left = s.feet[0]  # the swing foot lands where it stands (walking on the spot)
    s = s.replace(support=jnp.asarray(1, jnp.int32), t=jnp.asarray(0.3), landed=jnp.asarray(False),
                  t_land=jnp.asarray(g.t_ss), t_lift=jnp.asarray(g.step_time),
                  t_lift_nominal=jnp.asarray(g.step_time), queue=s.feet, target=left)
    z = jnp.zeros(2)
    bad = cj.Observation(com=jnp.array([0.3, -0.1]), com_vel=jnp.array([2.0, 0.0]), theta=z, theta_dot=z)
    good = cj.Observation(com=jnp.array([0.0, -0.1]), com_vel=z, theta=z, theta_dot=z)
    return s, bad, good


def test_persistence_suppresses_a_single_negative_tick():
    g = cj.GaitParams()
    dt = 0.005
    p = cj.ControllerParams(detect_time=0.03)
    step = jax.jit(cj.controller_step)
    s, bad, good = _bad_and_good_obs(p, g)
    s1, c1 = step(p, g, s, bad, dt)
    assert float(c1.margin) < 0 and bool(c1.armed) and not bool(c1.detected)
    assert not bool(s1.fall_mode)
    # single-tick rule: the same tick is a detection
    _, c0 = step(p.replace(detect_time=0.0), g, s, bad, dt)
    assert bool(c0.detected)
    assert float(s1.t_negative) == pytest.approx(dt)
    # a good tick resets the timer; then the 6th bad tick in a row (0.03 s) is a detection
    # (each tick from the same gait state, carrying only the timer)
    s2, c2 = step(p, g, s.replace(t_negative=s1.t_negative), good, dt)
    assert float(c2.margin) > 0 and not bool(c2.detected) and float(s2.t_negative) == 0.0
    timer = s2.t_negative
    for k in range(6):
        st, c = step(p, g, s.replace(t_negative=timer), bad, dt)
        timer = st.t_negative
        assert bool(c.detected) == (k == 5), k
        assert bool(st.fall_mode) == (k == 5)


@pytest.mark.parametrize("detect_time", [0.0, 0.03])
def test_detect_time_zero_is_the_single_tick_rule(detect_time):
    """With detect_time = 0 a fall is detected on every tick where the margin is evaluated,
    armed and negative (the former rule); with persistence, only after such a run."""
    cfg = cj.LipmConfig(dt=0.005, duration=3.0, dtype="float32", record_trajectory=True)
    p = cj.ControllerParams(detect_time=detect_time, strategies=cj.Strategies(fall_mode=0.0))
    _, tr = jax.jit(cj.simulate, static_argnames="config")(
        p, cj.GaitParams(), cj.Push(magnitude=1000.0, direction=0.3, onset=0.9), config=cfg)
    m, armed, det = (np.asarray(tr[k]) for k in ("margin", "armed", "detected"))
    live = np.asarray(tr["live"])
    evaluated = m != cj.controller.MARGIN_UNSET
    single = (m < 0) & armed & evaluated & live
    assert single.sum() > 10
    if detect_time == 0.0:
        np.testing.assert_array_equal(det & live, single)
    else:
        run, expect = 0, np.zeros_like(single)  # 6 violated ticks in a row, DS not counted
        for k in range(len(m)):
            run = (run + 1 if single[k] else 0) if evaluated[k] else run
            expect[k] = single[k] and run >= 6
        assert expect.any()
        np.testing.assert_array_equal(det & live, expect)


def test_lead_time_with_persistence(sweep):
    """The default detect_time still detects every LIPM fall well before it happens."""
    assert float(cj.ControllerParams().detect_time) > 0.0
    lead = sweep["lead_time"][sweep["fell"]]
    assert np.all(lead > 0.1), lead.min()
    assert np.median(lead) > 0.3, np.median(lead)


def test_detect_time_is_validated():
    with pytest.raises(cj.ConfigError, match=r"ControllerParams\.detect_time = -0\.01 must be"):
        cj.ControllerParams(detect_time=-0.01).validate(cj.GaitParams())
    with pytest.raises(cj.ConfigError, match=r"ControllerParams\.detect_time"):
        cj.ControllerParams(detect_time=float("nan")).validate()
