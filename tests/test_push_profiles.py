"""Push profiles (constant, half-sine, trapezoid): exact tick means, impulses, gradients,
spec parsing (two of peak / impulse / duration) and a tiny LIPM sweep with a shape axis.

The sweep uses test_sweep's LipmConfig and chunk size, so in one pytest process it shares
that file's compiled batch.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import capjax as cj
from capjax import sweep
from capjax.errors import ConfigError, ConfigWarning
from capjax.push import PUSH_SHAPES, push_force

DT = 0.005
T = np.arange(0.0, 1.0, DT)
# (shape code, ramp): every profile, the trapezoid at two ramps and as a triangle
PROFILES = [(0.0, 0.25), (1.0, 0.25), (2.0, 0.25), (2.0, 0.1), (2.0, 0.5)]


def _push(shape, ramp, onset=0.1234, duration=0.3, peak=100.0):
    return cj.Push(magnitude=peak, direction=0.3, onset=onset, duration=duration,
                   shape=shape, ramp=ramp)


def _profile(shape, ramp, u, d):
    """Reference unit-peak profile at local times u (independent of capjax.push)."""
    inside = (u >= 0) & (u < d)
    if shape == 0:
        f = np.ones_like(u)
    elif shape == 1:
        f = np.sin(np.pi * u / d)
    else:
        r = ramp * d
        f = np.minimum(1.0, np.minimum(u / r, (d - u) / r))
    return np.where(inside, f, 0.0)


def _forces(push, t=T, dt=DT):
    return np.asarray(jax.vmap(lambda tt: push_force(push, tt, dt))(jnp.asarray(t)))


@pytest.mark.parametrize("shape,ramp", PROFILES)
@pytest.mark.parametrize("onset", [0.1234, 0.5001])
def test_ticks_sum_to_the_exact_impulse(shape, ramp, onset):
    p = _push(shape, ramp, onset=onset)
    f = _forces(p)
    expect = 100.0 * 0.3 * {0.0: 1.0, 1.0: 2 / math.pi, 2.0: 1.0 - ramp}[shape]
    assert float(p.impulse) == pytest.approx(expect, rel=1e-14)
    np.testing.assert_allclose(f.sum(axis=0) * DT,
                               expect * np.array([math.cos(0.3), math.sin(0.3)]), atol=1e-10)


@pytest.mark.parametrize("shape,ramp", PROFILES)
def test_tick_mean_is_the_integral_of_the_profile(shape, ramp):
    p = _push(shape, ramp)
    fx = _forces(p)[:, 0] / math.cos(0.3)
    k = 4000  # midpoint rule inside every tick
    u = (T[:, None] + (np.arange(k) + 0.5) / k * DT) - 0.1234
    ref = 100.0 * _profile(shape, ramp, u, 0.3).mean(axis=1)
    np.testing.assert_allclose(fx, ref, atol=2e-3)  # the kinks at onset/end bound the rule
    assert np.abs(fx - ref).max() < 2e-3 and fx.max() > 1.0


@pytest.mark.parametrize("shape,ramp", PROFILES)
def test_sampled_peak_is_the_magnitude(shape, ramp):
    dt = 1e-4
    p = _push(shape, ramp)
    fx = _forces(p, np.arange(0.0, 0.6, dt), dt)[:, 0] / math.cos(0.3)
    assert fx.max() == pytest.approx(100.0, rel=1e-3)
    assert fx.max() <= 100.0 + 1e-9
    if shape == 2.0 and ramp < 0.5:  # the flat top: the peak over whole ticks
        assert np.sum(np.abs(fx - 100.0) < 1e-9) > 0.5 * (1 - 2 * ramp) * 0.3 / dt


@pytest.mark.parametrize("shape", [1.0, 2.0])
def test_total_impulse_gradients(shape):
    def total(onset, duration):
        p = _push(shape, 0.25, onset=onset, duration=duration)
        return jnp.sum(jax.vmap(lambda tt: push_force(p, tt, DT))(jnp.asarray(T))[:, 0]) * DT

    x = (0.1234, 0.3)  # onset and end away from tick edges: the total is smooth there
    check_grads(total, x, order=1, modes=("fwd", "rev"), eps=1e-5)
    g = jax.grad(total, argnums=(0, 1))(*x)
    factor = 2 / math.pi if shape == 1.0 else 0.75
    assert float(g[0]) == pytest.approx(0.0, abs=1e-9)
    assert float(g[1]) == pytest.approx(100.0 * factor * math.cos(0.3), rel=1e-9)


def test_lipm_margin_gradient_of_a_half_sine_push():
    cfg = cj.LipmConfig(dt=0.01, duration=2.0, dtype="float64")

    def margin(onset, duration):
        push = cj.Push(magnitude=80.0, direction=0.0, onset=onset, duration=duration,
                       shape=1.0, ramp=0.25)
        return cj.simulate(cj.ControllerParams(), cj.GaitParams(), push, cfg)[0].margin

    # one compiled forward-mode program gives the values (for the differences) and the
    # directional derivatives (cheaper to compile than reverse mode and a separate value)
    fn = jax.jit(lambda v, e: jax.jvp(lambda w: margin(w[0], w[1]), (v,), (e,)))
    x, eps = np.array([1.0034, 0.2]), 1e-6
    g, fd = [], []
    for e in np.eye(2):
        g.append(float(fn(x, e)[1]))
        fd.append((float(fn(x + eps * e, e)[0]) - float(fn(x - eps * e, e)[0])) / (2 * eps))
    np.testing.assert_allclose(g, np.asarray(fd), rtol=1e-4, atol=1e-7)
    assert np.all(np.isfinite(g)) and abs(g[1]) > 1e-3  # a longer push lowers the margin


def test_push_validate_names_shape_and_ramp():
    with pytest.raises(ConfigError, match=r"Push\.shape = 3"):
        cj.Push(shape=3.0).validate()
    with pytest.raises(ConfigError, match=r"Push\.ramp = 0 must be finite and in \(0, 0\.5\]"):
        cj.Push(shape=2.0, ramp=0.0).validate()
    with pytest.raises(ConfigError, match=r"Push\.ramp = 0\.6"):
        cj.Push(shape=2.0, ramp=0.6).validate()
    cj.Push(shape=np.array([0.0, 1.0, 2.0]), ramp=np.array([0.5, 0.25, 0.01])).validate()


def test_default_push_is_constant_and_batches_without_profile_leaves():
    p = cj.Push(magnitude=50.0, duration=0.2)
    assert p.shape is None and float(p.impulse) == pytest.approx(10.0)
    assert len(jax.tree_util.tree_leaves(p)) == 5  # old batches map every leaf over axis 0


# ---- specs --------------------------------------------------------------------------------

SIM = {"dt": 0.01, "duration": 3.0}


def raw(push, axes=None, **over):
    r = {"name": "prof", "robot": "chidori", "plant": "lipm", "seed": 1,
         "simulation": dict(SIM), "push": {"phase": 0.5, "step": 0, **push},
         "axes": axes or {"direction": {"values": [0.0, 90.0]}}}
    r.update(over)
    return r


def _inputs(r):
    g = sweep.load_spec(r).grid()
    return g, g.inputs(np.arange(g.n_cells))[1]


@pytest.mark.parametrize("shape,factor", [("constant", 1.0), ("half_sine", 2 / math.pi),
                                          ("trapezoid", 0.8)])
def test_the_three_ways_to_give_a_push(shape, factor):
    common = {"shape": shape, "ramp": 0.2}
    # peak and duration
    _, q = _inputs(raw({**common, "magnitude": 200.0, "duration": 0.15}))
    np.testing.assert_allclose(q.magnitude, 200.0)
    np.testing.assert_allclose(q.impulse, 200.0 * 0.15 * factor, rtol=1e-12)
    # impulse and duration
    _, q = _inputs(raw({**common, "impulse": 24.0, "duration": 0.15}))
    np.testing.assert_allclose(q.duration, 0.15)
    np.testing.assert_allclose(q.magnitude, 24.0 / (0.15 * factor), rtol=1e-12)
    np.testing.assert_allclose(q.impulse, 24.0, rtol=1e-12)
    # peak and impulse (one as an axis): the duration follows
    _, q = _inputs(raw({**common, "magnitude": 120.0},
                       {"impulse": {"values": [0.0, 12.0, 24.0]}}))
    np.testing.assert_allclose(q.magnitude, 120.0)
    np.testing.assert_allclose(q.impulse, [0.0, 12.0, 24.0], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(q.duration, np.array([0.0, 12.0, 24.0]) / (120.0 * factor))
    assert set(np.asarray(q.shape)) == {PUSH_SHAPES[shape]}


def test_old_specs_keep_a_0_1_s_constant_push():
    _, q = _inputs(raw({"impulse": 10.0}))
    np.testing.assert_allclose(q.duration, 0.1)
    np.testing.assert_allclose(q.magnitude, 100.0)
    np.testing.assert_array_equal(q.shape, 0.0)
    _, q = _inputs(raw({"magnitude": 300.0}))
    np.testing.assert_allclose(q.impulse, 30.0)


@pytest.mark.parametrize("push,axes,needle", [
    ({"magnitude": 100.0, "impulse": 10.0, "duration": 0.1}, None,
     r"push\.magnitude, push\.impulse and push\.duration are all given"),
    ({"magnitude": 100.0, "impulse": 10.0}, {"duration": {"values": [0.1, 0.2]}},
     r"over-determined: .*axes\.duration"),
    ({"duration": 0.2}, None, r"needs a 'magnitude' \(peak force\) or an 'impulse'"),
    ({"magnitude": 100.0, "shape": "square"}, None, r"push\.shape: push shape 'square' is unknown"),
    ({"magnitude": 100.0}, {"shape": {"values": ["half_sine", "gauss"]}},
     r"axes\.shape\.values: push shape 'gauss'.*'half_sine'"),
    ({"magnitude": 100.0, "shape": "trapezoid", "ramp": 0.0}, None, r"push\.ramp: 0 must be in \(0, 0\.5\]"),
    ({"magnitude": 100.0}, {"ramp": {"values": [0.25, 0.7]}}, r"axes\.ramp: 0\.7 must be in \(0, 0\.5\]"),
    ({"impulse": 10.0}, {"magnitude": {"values": [0.0, 100.0]}},
     r"peak force \(magnitude\) of 0 N cannot give an impulse of 10 N s"),
    ({"shape": 1.0, "impulse": 10.0}, None, r"push shape 1\.0 is unknown"),
])
def test_bad_push_sizes_and_shapes_are_config_errors(push, axes, needle):
    with pytest.raises(ConfigError, match=needle):
        sweep.load_spec(raw(push, axes))


def test_boundary_over_magnitude_refuses_an_impulse():
    b = {"over": "magnitude", "low": 0.0, "high": 500.0, "tol": 10.0,
         "axes": {"direction": {"values": [0.0]}}}
    with pytest.raises(ConfigError, match=r"boundary\.over = 'magnitude' takes the push duration"):
        sweep.load_spec(raw({"impulse": 10.0}, boundary=b))
    # bisecting the impulse at a fixed peak lengthens the push
    s = sweep.load_spec(raw({"magnitude": 100.0, "shape": "half_sine"},
                            boundary={**b, "over": "impulse", "high": 40.0, "tol": 1.0}))
    g = s.boundary_grid()
    q = g.inputs(np.arange(g.n_cells), np.array([20.0]))[1]
    np.testing.assert_allclose(q.impulse, 20.0)
    np.testing.assert_allclose(q.duration, 20.0 / (100.0 * 2 / math.pi))


def test_a_derived_duration_past_the_rollout_end_warns():
    with pytest.warns(ConfigWarning, match=r"impulse / \(magnitude"):
        sweep.load_spec(raw({"magnitude": 10.0}, {"impulse": {"values": [1.0, 40.0]}}))


def test_tiny_lipm_sweep_with_a_shape_axis(tmp_path):
    r = raw({"duration": 0.1}, {"shape": {"values": ["constant", "half_sine", "trapezoid"]},
                                "impulse": {"values": [10.0, 60.0]}})
    spec = sweep.load_spec(r)
    ds = sweep.run_sweep(spec, None, chunk=32, progress=False)
    assert list(ds["shape"].values) == ["constant", "half_sine", "trapezoid"]
    np.testing.assert_allclose(ds["push_impulse"].values, [[10.0, 60.0]] * 3, rtol=1e-12)
    peak = ds["push_magnitude"].values
    np.testing.assert_allclose(peak[:, 1], [600.0, 600.0 * math.pi / 2, 800.0], rtol=1e-12)
    # a cell equals a single rollout of the same push
    g = spec.grid()
    params, q = g.inputs(np.array([3]))  # half_sine, 60 N s
    one = jax.tree_util.tree_map(lambda x: x[0], (params, q))
    rec, _ = cj.simulate(one[0], spec.gait, one[1], spec.config)
    assert float(rec.margin) == pytest.approx(float(ds["margin"].values[1, 1]), abs=1e-5)
    # the same impulse with a higher peak is not the same push
    assert not np.allclose(ds["margin"].values[:, 1], ds["margin"].values[0, 1])
    # the figures take a shape dimension as curves, not as a numeric heat-map axis
    from capjax import plot
    paths = plot.plot_all(ds, tmp_path, formats=("png",))
    assert any(p.name.startswith("regimes") for p in paths)
