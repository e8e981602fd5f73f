"""External pushes: a horizontal force of a given profile over an interval.

Profiles (``Push.shape``, a float code so that a sweep can batch it): 0 constant, 1 half-sine
(``peak sin(pi u / duration)``), 2 trapezoid (linear rise over ``ramp x duration``, flat,
linear fall over the same time). ``Push.magnitude`` is the peak force in every case.

Several pushes per rollout: the plants take a ``Push`` or a tuple of them
(:func:`capjax.params.as_pushes`; the number of pushes is the tuple's length, so it is part
of the program's shape). Their forces add (:func:`push_force`); the records counted "from
the push" (``margin_after_push``, the per-step records) start at the FIRST push's onset
(:func:`capjax.params.first_push`).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

#: Profile names (spec files) -> ``Push.shape`` codes.
PUSH_SHAPES: dict[str, float] = {"constant": 0.0, "half_sine": 1.0, "trapezoid": 2.0}

#: Push settings (sweep axes, ``[push]`` keys) and their units in spec files.
PUSH_AXES: dict[str, str] = {
    "magnitude": "N", "impulse": "N s", "direction": "deg", "onset": "s", "phase": "1",
    "support": "", "step": "", "duration": "s", "height": "m", "shape": "", "ramp": "1",
    "point": "",
}
#: Their descriptions (coordinate long names of results).
PUSH_DOCS: dict[str, str] = {
    "magnitude": "peak push force", "impulse": "push impulse (integral of the force)",
    "direction": "push direction (0 = forward, 90 = left)",
    "onset": "push onset from the rollout start",
    "phase": "push onset as a fraction of the single support",
    "support": "support foot during the push", "step": "occurrence of that support side",
    "duration": "push duration", "height": "push height above the soles",
    "shape": "push force profile", "ramp": "trapezoid rise time / push duration",
    "point": "where the push acts (one of the robot's push points)",
}


def profile_of(push):
    """(shape code, ramp) of ``push``, None read as the defaults (constant, 0.25)."""
    return (0.0 if push.shape is None else push.shape,
            0.25 if push.ramp is None else push.ramp)


def _which(shape):
    """(constant, half-sine, trapezoid) masks of a shape code. Plain comparisons, so the
    same code serves floats, NumPy arrays (host-side records) and traced JAX arrays."""
    return shape < 0.5, (shape >= 0.5) & (shape < 1.5), shape >= 1.5


def area_factor(shape, ramp):
    """Impulse / (peak x duration) of a profile: 1, 2/pi, 1 - ramp."""
    c, s, tr = _which(shape)
    return c * 1.0 + s * (2.0 / math.pi) + tr * (1.0 - ramp)


def _overlap(push, t, dt):
    """Length of ``[t, t + dt) & [onset, onset + duration)`` (the constant profile's
    integral, written as before the profiles came, so its numbers are unchanged)."""
    end = push.onset + push.duration
    return jnp.clip(jnp.minimum(t + dt, end) - jnp.maximum(t, push.onset), 0.0, dt)


def profile_integral(push, t, dt):
    """Integral of the unit-peak profile over the tick ``[t, t + dt)``; closed forms, so
    differentiable in onset and duration."""
    const = _overlap(push, t, dt)
    if push.shape is None:
        return const
    d = push.duration
    a = jnp.clip(t - push.onset, 0.0, d)  # the tick in local time, clipped to the push
    b = jnp.clip(t + dt - push.onset, 0.0, d)
    live = d > 0
    d_safe = jnp.where(live, d, 1.0)  # a push of no duration: no NaN in the unused branches
    # cos(pi a/d) - cos(pi b/d) as a product of sines: no cancellation for short ticks
    w = math.pi / (2.0 * d_safe)
    sine = (2.0 * d_safe / math.pi) * jnp.sin(w * (a + b)) * jnp.sin(w * (b - a))
    shape, ramp = profile_of(push)
    r = jnp.where(live, ramp * d_safe, 1.0)

    def trap_F(u):  # antiderivative: quadratic rise, linear top, quadratic fall
        u1 = jnp.clip(u, 0.0, r)
        u2 = jnp.clip(u, r, d_safe - r) - r
        u3 = jnp.clip(u, d_safe - r, d_safe) - (d_safe - r)
        return u1 * u1 / (2.0 * r) + u2 + u3 - u3 * u3 / (2.0 * r)

    c, s, _ = _which(shape)
    shaped = jnp.where(s, sine, trap_F(b) - trap_F(a))
    return jnp.where(c, const, jnp.where(live, shaped, 0.0))


def push_force(push, t, dt):
    """Mean horizontal force (N, (2,)) of ``push`` (a Push or a tuple of them: the sum)
    over the tick ``[t, t + dt)``.

    Averaging over the tick (instead of sampling) keeps the impulse exact for every
    profile and makes the force continuous in ``onset`` and ``duration``, so they can be
    differentiated.
    """
    if isinstance(push, (tuple, list)):  # (checked by capjax.params.as_pushes upstream)
        total = one_push_force(push[0], t, dt)
        for p in push[1:]:
            total = total + one_push_force(p, t, dt)
        return total
    return one_push_force(push, t, dt)


def one_push_force(push, t, dt):
    """:func:`push_force` of one :class:`capjax.Push`."""
    mag = push.magnitude * profile_integral(push, t, dt) / dt
    return mag * jnp.stack([jnp.cos(push.direction), jnp.sin(push.direction)])
