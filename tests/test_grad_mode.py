"""Reverse mode through the full-body rollout fails at trace time with a capjax error that
names forward mode; forward mode passes the wrapper untouched (issue 20)."""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from capjax._autodiff import forward_mode_only
from capjax.errors import CapjaxError, GradientModeError

f = forward_mode_only(lambda x, y: jnp.sin(x) * y, "toy")


@pytest.mark.parametrize("reverse", [
    lambda: jax.grad(f)(1.0, 2.0),
    lambda: jax.vjp(f, 1.0, 2.0),
    lambda: jax.jacrev(f)(jnp.ones(3), 2.0),
    lambda: jax.jit(jax.grad(f, argnums=1))(1.0, 2.0),
    lambda: jax.grad(lambda x: jax.vmap(f, (0, None))(x, 2.0).sum())(jnp.ones(3)),
    lambda: jax.grad(lambda x: f(x * 2.0, 3.0))(1.0),           # a derived value
    lambda: jax.linearize(f, 1.0, 2.0),
])
def test_reverse_mode_raises_the_capjax_error(reverse):
    with pytest.raises(GradientModeError, match=r"toy: reverse-mode .*jax\.jvp.*jax\.jacfwd"):
        reverse()


def test_forward_mode_and_plain_calls_pass():
    x = jnp.array([0.1, 0.5, 1.0])
    g = lambda x: jnp.sin(x) * 2.0
    np.testing.assert_allclose(f(x, 2.0), g(x))
    np.testing.assert_allclose(jax.jvp(lambda x: f(x, 2.0), (x,), (jnp.ones(3),))[1],
                               2.0 * jnp.cos(x))
    np.testing.assert_allclose(jax.jacfwd(f)(x, 2.0), jax.jacfwd(g)(x))
    np.testing.assert_allclose(jax.jit(jax.vmap(jax.jacfwd(lambda x: f(x, 2.0))))(x),
                               2.0 * jnp.cos(x))
    # reverse mode w.r.t. something that does not reach f is none of f's business
    assert jax.grad(lambda a: a * f(1.0, 2.0))(3.0) == pytest.approx(float(g(1.0)))


@pytest.mark.slow
def test_grad_of_the_full_body_rollout_fails_fast():
    import capjax as cj
    with jax.enable_x64(False):
        plant = cj.MjxPlant("chidori")
        roll = plant.rollout_fn(cj.MjxConfig(duration=1.6))
        p, g = plant.default_params(), plant.default_gait()
        push = cj.Push(magnitude=100.0, direction=0.0, onset=1.2, duration=0.1)
        t0 = time.perf_counter()
        with pytest.raises(CapjaxError, match="forward mode: jax.jvp") as e:
            jax.make_jaxpr(jax.grad(lambda s: roll(p.replace(stride_limits=s), g, push)[0]
                                    .margin))(p.stride_limits)
        assert time.perf_counter() - t0 < 5.0  # before the rollout is traced
    assert "MjxPlant.rollout_fn" in str(e.value)
