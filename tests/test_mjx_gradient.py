"""Full-body closed loop: the forward-mode gradient through controller + IK + MJX (split
from test_mjx_loop.py so the slowest compilations run in different pytest workers; the
JAXON-like humanoid's batches are in test_mjx_jaxon.py)."""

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
            rec = roll(p, g, push)[0]
            # the whole rollout's margin and the one after the push onset (the boundary
            # objective's): here the push's single support sets both
            return jnp.stack([rec.margin, rec.margin_after_push])

        x = (jnp.float32(0.35), jnp.float32(0.8))
        jvp = jax.jit(lambda a, b, da, db: jax.jvp(margin, (a, b), (da, db)))
        _, d_fwd = jvp(*x, jnp.float32(1.0), jnp.float32(0.0))
        _, d_tmin = jvp(*x, jnp.float32(0.0), jnp.float32(1.0))
        # the finite differences reuse the jvp's executable (its primal output): one compile
        f = lambda a, b: jvp(a, b, jnp.float32(0.0), jnp.float32(0.0))[0]
        eps = 1e-3
        fd_fwd = (f(x[0] + eps, x[1]) - f(x[0] - eps, x[1])) / (2 * eps)
        fd_tmin = (f(x[0], x[1] + eps) - f(x[0], x[1] - eps)) / (2 * eps)
    assert np.all(np.isfinite(d_fwd)) and np.all(np.isfinite(d_tmin))
    assert np.all(np.abs(np.asarray(d_fwd)) > 1e-3)
    np.testing.assert_allclose(np.stack([d_fwd, d_tmin]), np.stack([fd_fwd, fd_tmin]),
                               rtol=1e-2, atol=1e-4)
