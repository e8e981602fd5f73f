"""Full-body closed loop: the forward-mode gradient through controller + IK + MJX, and the
JAXON-like humanoid walking (split from test_mjx_loop.py so the two slowest
compilations run in different pytest workers)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax as cj

pytestmark = pytest.mark.slow


def test_margin_has_finite_forward_mode_gradient_wrt_stride_limit():
    """d margin / d s_x^max and d T_min through controller + IK + MJX (jvp: the solver's
    iterations > 1 rule out reverse mode), against central finite differences."""
    with jax.enable_x64(False):
        from capjax.plants import mjx as pm
        plant = pm.MjxPlant("chidori")
        roll = plant.rollout_fn(pm.MjxConfig(duration=1.6))
        p0, g = plant.default_params(), plant.default_gait()
        push = cj.Push(magnitude=150.0, direction=0.0, onset=1.2, duration=0.1, height=1.0)

        def margin(fwd, tmin):
            p = p0.replace(stride_limits=p0.stride_limits.replace(forward=fwd), t_min=tmin)
            return roll(p, g, push)[0].margin

        x = (jnp.float32(0.35), jnp.float32(0.8))
        jvp = jax.jit(lambda a, b, da, db: jax.jvp(margin, (a, b), (da, db)))
        _, d_fwd = jvp(*x, jnp.float32(1.0), jnp.float32(0.0))
        _, d_tmin = jvp(*x, jnp.float32(0.0), jnp.float32(1.0))
        # the finite differences reuse the jvp's executable (its primal output): one compile
        f = lambda a, b: jvp(a, b, jnp.float32(0.0), jnp.float32(0.0))[0]
        eps = 1e-3
        fd_fwd = (f(x[0] + eps, x[1]) - f(x[0] - eps, x[1])) / (2 * eps)
        fd_tmin = (f(x[0], x[1] + eps) - f(x[0], x[1] - eps)) / (2 * eps)
    assert np.isfinite(d_fwd) and np.isfinite(d_tmin) and abs(float(d_fwd)) > 1e-3
    np.testing.assert_allclose([d_fwd, d_tmin], [fd_fwd, fd_tmin], rtol=1e-2, atol=1e-4)


JAXON_CASES = [  # (step length m, push N, direction deg, onset s, angular momentum on)
    (0.0, 0.0, 0.0, 1.3, 1.0),      # 0 on the spot
    (0.2, 0.0, 0.0, 1.3, 1.0),      # 1 forward 2 m
    (0.0, 500.0, 0.0, 1.384, 1.0),  # 2, 3: 500 N x 0.1 s forward on the chest (1.2 m) at
    (0.0, 500.0, 0.0, 1.384, 0.0),  #   phase 0.4 of the first right single support
]


@pytest.fixture(scope="module")
def jaxon(run_mjx_cases):
    """The JAXON-like humanoid (127 kg, 1.88 m): one batch of four 13.6 s rollouts."""
    cases = [c[:4] for c in JAXON_CASES]
    am = [c[4] for c in JAXON_CASES]
    return run_mjx_cases("jaxon", cases, {"angular_momentum": am, "fall_mode": [0.0] * len(am)},
                         height=1.2)


def test_jaxon_walks_on_the_spot_and_forward_two_metres(jaxon):
    """Unpushed, on the spot and with 0.2 m steps (>= 2 m); the CHIDORI-like robot's bounds
    (test_mjx_loop.py): slip < 1 cm, RMS ZMP error in single support < 6 cm, no step modified."""
    r = {k: v[:2] for k, v in jaxon.items()}
    assert not r["fell"].any() and not r["detected"].any() and not r["diverged"].any()
    assert (r["n_steps"] >= 10).all() and (r["slip"] < 0.01).all() and (r["zmp_error"] < 0.06).all()
    assert (r["step_shift"] < 1e-3).all() and (r["time_shortened"] < 1e-3).all()
    assert abs(r["forward_distance"][0]) < 0.05 and r["forward_distance"][1] >= 2.0


def test_jaxon_500n_forward_recovered_by_a_modified_step(jaxon):
    """The paper's JAXON push (500 N x 0.1 s = 50 N s, forward, Sec. IV) at mid single
    support is survived for 12 s after it by a modified step, with the angular-momentum
    strategy (CMP offset used) and without it. What is not reproduced yet (issue 3 notes):
    AM on surviving where AM off falls, and the backward push."""
    r = jaxon
    assert not r["fell"][2:4].any() and not r["diverged"][2:4].any()
    assert (r["step_shift"][2:4] > 0.1).all() and (r["n_steps"][2:4] >= 10).all()
    assert r["cmp_offset"][2] > 0.01 and r["cmp_offset"][3] == 0.0
