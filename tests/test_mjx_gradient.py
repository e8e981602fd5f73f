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


def test_jaxon_walks_on_the_spot_and_forward_two_metres():
    """The JAXON-like humanoid (127 kg, 1.88 m), unpushed, in one batch of two 13.6 s
    rollouts: stepping on the spot, and walking forward with 0.2 m steps (>= 2 m). Same
    bounds as the CHIDORI-like robot (test_mjx_loop.py): slip < 1 cm, RMS ZMP error in single
    support < 6 cm, no step modified."""
    with jax.enable_x64(False):
        from capjax.plants import mjx as pm
        plant = pm.MjxPlant("jaxon")
        roll = plant.rollout_fn(pm.MjxConfig(duration=13.6))
        g = jax.tree_util.tree_map(lambda *x: jnp.asarray(x, jnp.float32),
                                   plant.default_gait(), plant.default_gait(step_length=0.2))
        push = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), cj.Push())
        rec = jax.jit(jax.vmap(lambda gi, qi: roll(plant.default_params(), gi, qi)[0]))(g, push)
        r = {k: np.asarray(v) for k, v in vars(rec).items()}
    print({k: np.round(v.astype(float), 3).tolist() for k, v in r.items()})
    assert not r["fell"].any() and not r["detected"].any() and not r["diverged"].any()
    assert (r["n_steps"] >= 10).all() and (r["slip"] < 0.01).all() and (r["zmp_error"] < 0.06).all()
    assert (r["step_shift"] < 1e-3).all() and (r["time_shortened"] < 1e-3).all()
    assert abs(r["forward_distance"][0]) < 0.05 and r["forward_distance"][1] >= 2.0
