"""Small numerical helpers with gradients safe for forward and reverse mode."""

from __future__ import annotations

import jax.numpy as jnp


def safe_norm(v, axis=-1):
    """Euclidean norm along ``axis`` whose derivative at the zero vector is 0, not NaN
    (``jnp.linalg.norm``'s is 0/0: one swing foot that reaches its target exactly made
    every forward-mode tangent of a full-body rollout NaN from then on)."""
    s = jnp.sum(v * v, axis=axis)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)
