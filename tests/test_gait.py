"""Gait clock (gait.advance): touchdown and lift-off happen on the tick that ends nearest
their event time, whatever the rounding of the accumulated float clock."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax as cj
from capjax import gait as gait_lib


def _single_support(t, dtype=jnp.float32):
    """A right-support state of the nominal gait at step-local time ``t``."""
    g = cj.GaitParams()
    s = gait_lib.initial_state(g, 0.6, dtype)
    return g, s.replace(support=jnp.asarray(gait_lib.RIGHT, jnp.int32), t=jnp.asarray(t, dtype),
                        t_land=jnp.asarray(g.t_ss, dtype), t_lift=jnp.asarray(g.step_time, dtype),
                        t_lift_nominal=jnp.asarray(g.step_time, dtype), landed=jnp.asarray(False))


def _advance(s, g, dt, landed=None):
    s = s if landed is None else s.replace(landed=jnp.asarray(landed))
    return gait_lib.advance(s, g, jnp.asarray(dt, s.t.dtype), s.target, s.t_land, s.t_lift,
                            jnp.zeros(2, s.t.dtype), s.landed, jnp.asarray(False))


@pytest.mark.parametrize("err", [-3e-6, 0.0, 3e-6])
def test_lift_off_on_the_tick_ending_at_T_d(err):
    """A clock a few ulps short of ``T_d - dt`` still lifts off at the end of this tick
    (not one tick late, where the step would run with ~0 s remaining)."""
    dt = 0.005
    g, s = _single_support(1.2 - dt + err)
    s1 = _advance(s, g, dt, landed=True)
    assert int(s1.support) == gait_lib.LEFT and int(s1.steps) == 1
    assert abs(float(s1.t)) < 1e-5  # the new step starts at its own t = 0
    # half a tick earlier it is not yet time
    s2 = _advance(s.replace(t=jnp.asarray(1.2 - 1.6 * dt, s.t.dtype)), g, dt, landed=True)
    assert int(s2.support) == gait_lib.RIGHT


@pytest.mark.parametrize("err", [-3e-6, 0.0, 3e-6])
def test_touchdown_on_the_tick_ending_at_T_s(err):
    dt = 0.005
    t_ss = cj.GaitParams().t_ss
    g, s = _single_support(t_ss - dt + err)
    s1 = _advance(s, g, dt)
    assert bool(s1.landed) and int(s1.support) == gait_lib.RIGHT
    assert float(s1.t) == pytest.approx(t_ss + err, abs=1e-5)
    s2 = _advance(s.replace(t=jnp.asarray(g.t_ss - 1.6 * dt, s.t.dtype)), g, dt)
    assert not bool(s2.landed)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("ds_ratio", [0.0, 0.2])
@pytest.mark.parametrize("dt", [0.005, 0.002, 0.001])
def test_unpushed_gait_never_saturates_the_zmp(dt, ds_ratio, dtype):
    """Walking on the spot with no push: the Eq. 17 ZMP never leaves the sole, no step is
    modified, and every tick before a lift-off still has at least half a tick to go."""
    cfg = cj.LipmConfig(dt=dt, duration=4.0, dtype=dtype, record_trajectory=True)
    rec, tr = jax.jit(cj.simulate, static_argnames="config")(
        cj.ControllerParams(), cj.GaitParams(ds_ratio=ds_ratio), cj.Push(), config=cfg)
    assert int(rec.n_steps) >= 3 and not bool(rec.fell) and not bool(rec.detected)
    assert float(rec.zmp_saturation) < 1e-6, float(rec.zmp_saturation)
    assert float(rec.time_shortened) < 1e-6 and float(rec.time_extended) < 1e-6
    assert float(rec.step_shift) < 1e-6 and float(rec.cmp_offset) < 1e-6
    sup = np.asarray(tr["support"])
    last = np.nonzero(np.diff(sup))[0]  # last tick of each step
    remaining = np.asarray(tr["t_lift"])[last] - np.asarray(tr["t_step"])[last]
    assert np.all(remaining > 0.5 * dt - 1e-5) and np.all(remaining < 1.5 * dt + 1e-5)
