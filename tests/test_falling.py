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
