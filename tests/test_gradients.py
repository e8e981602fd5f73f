"""Gradients of the controller and of a rollout's margin, against finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import capjax as cj
from capjax import falling, momentum, stepping

W = float(cj.omega(0.7))
CFG = cj.LipmConfig(dt=0.005, duration=4.0, dtype="float64")


def test_landing_modification_grads():
    zlo, zhi = jnp.array([-0.07, -0.055]), jnp.array([0.11, 0.055])

    def f(cp, xf, rem):
        return stepping.modify_landing_position(cp, xf, rem, 0.24, W, zlo, zhi)

    check_grads(f, (jnp.array([0.2, 0.03]), jnp.array([0.0, 0.2]), 0.7), order=1, modes=("fwd", "rev"))


def test_timing_request_grads():
    zlo, zhi = jnp.array([-0.07, -0.055]), jnp.array([0.11, 0.055])
    rlo, rhi = jnp.array([-0.25, 0.16]), jnp.array([0.35, 0.4])

    def f(cp):
        xt = stepping.modify_landing_position(cp, jnp.array([0.0, 0.2]), 0.7, 0.24, W, zlo, zhi)
        return stepping.landing_time_request(cp, xt, 0.3, W, zlo, zhi, rlo, rhi, 0.24)

    check_grads(f, (jnp.array([0.2, 0.03]),), order=1, modes=("rev",))


def test_capture_bound_grads():
    zlo, zhi = jnp.array([-0.07, -0.055]), jnp.array([0.11, 0.055])

    def f(fwd, out, inw, tmin):
        s = cj.StrideLimits(forward=fwd, outward=out, inward=inw)
        return jnp.concatenate(falling.capture_bounds(W, tmin, 0.24, 1, zlo, zhi, s))

    check_grads(f, (0.35, 0.4, 0.16, 0.5), order=1, modes=("fwd", "rev"))


def test_cp_capacity_grads():
    p = cj.ControllerParams()
    check_grads(lambda r, th: momentum.cp_shift_capacity(r, W, p.replace(theta_lim=th)),
                (0.6, 0.3), order=1, modes=("rev",))


def _margin(fwd, t_min, inward, push):
    p = cj.ControllerParams(stride_limits=cj.StrideLimits(forward=fwd, inward=inward), t_min=t_min)
    return cj.simulate(p, cj.GaitParams(), push, CFG)[0].margin


@pytest.mark.parametrize("mag,direction", [(450.0, 0.0), (250.0, -np.pi / 2)])
def test_rollout_margin_grad_matches_finite_differences(mag, direction):
    """d margin / d (s_x^max, T_min, s_y^min) of a 4 s pushed rollout, reverse mode."""
    push = cj.Push(magnitude=mag, direction=direction, onset=1.0, duration=0.1)
    x = (0.35, 0.5, 0.16)
    f = jax.jit(_margin)
    grad = np.asarray(jax.jit(jax.grad(_margin, argnums=(0, 1, 2)))(*x, push))
    eps = 1e-6
    fd = []
    for i in range(3):
        hi = [v + eps * (i == j) for j, v in enumerate(x)]
        lo = [v - eps * (i == j) for j, v in enumerate(x)]
        fd.append((f(*hi, push) - f(*lo, push)) / (2 * eps))
    np.testing.assert_allclose(grad, np.asarray(fd), rtol=1e-4, atol=1e-7)
    assert np.all(np.isfinite(grad)) and np.abs(grad).max() > 0.1
    assert abs(grad[1]) > 0  # T_min matters
    if direction == 0.0:
        assert abs(grad[0]) > 0  # the forward stride limit binds for a forward push
    else:
        assert abs(grad[2]) > 0  # the inward limit binds for a push towards the stance side
