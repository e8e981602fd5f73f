"""External pushes: a constant horizontal force over an interval."""

from __future__ import annotations

import jax.numpy as jnp


def push_force(push, t, dt):
    """Mean horizontal force (N, (2,)) of ``push`` over the tick ``[t, t + dt)``.

    Averaging over the tick (instead of sampling) keeps the impulse exact and makes the
    force continuous in ``onset`` and ``duration``, so they can be differentiated.
    """
    start = push.onset
    end = push.onset + push.duration
    overlap = jnp.clip(jnp.minimum(t + dt, end) - jnp.maximum(t, start), 0.0, dt)
    mag = push.magnitude * overlap / dt
    return mag * jnp.stack([jnp.cos(push.direction), jnp.sin(push.direction)])
