"""capjax._math: the safe norm's derivative at the zero vector (forward and reverse)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from capjax._math import safe_norm


@pytest.mark.parametrize("v", [[0.0, 0.0], [3.0, -4.0], [1e-3, 0.0]])
def test_safe_norm_value_and_derivatives(v):
    x = jnp.asarray(v, jnp.float32)
    t = jnp.asarray([1.0, 2.0], jnp.float32)
    val, tan = jax.jvp(safe_norm, (x,), (t,))
    g = jax.grad(safe_norm)(x)
    np.testing.assert_allclose(val, np.linalg.norm(v), rtol=1e-6)
    assert np.all(np.isfinite(np.asarray(tan))) and np.all(np.isfinite(np.asarray(g)))
    if np.linalg.norm(v) > 1.0:
        np.testing.assert_allclose(g, np.asarray(v) / np.linalg.norm(v), rtol=1e-6)
    # jnp.linalg.norm's tangent at 0 is NaN (0/0): one such swing-foot distance made every
    # later forward-mode tangent of a full-body rollout NaN
    if not np.any(v):
        assert np.isnan(float(jax.jvp(jnp.linalg.norm, (x,), (t,))[1]))
        assert float(tan) == 0.0


def test_safe_norm_along_an_axis():
    pts = jnp.array([[0.0, 0.0], [0.3, 0.4]])
    np.testing.assert_allclose(safe_norm(pts), [0.0, 0.5], rtol=1e-6)
    jac = jax.jacfwd(lambda p: jnp.min(safe_norm(p)))(pts)
    assert np.all(np.isfinite(np.asarray(jac)))
