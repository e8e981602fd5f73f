"""Gait state machine and footstep queue (pure; one robot).

A *step* runs from one lift-off to the next: single support on ``support`` while the
other foot swings, touchdown at ``t_land`` (T_s), double support, and lift-off of the old
support foot at ``t_lift`` (T_d), when the landed foot becomes the support. Times are
step-local (s since the step began). The queue holds the next ``QUEUE_LEN`` planned
landings in world coordinates; the modifications rewrite the current target, and at
lift-off the queue is shifted by how far the landed foot ended from its plan, so the
stride pattern continues from where the robot actually stands.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from capjax._struct import pytree_dataclass

LEFT, RIGHT = 0, 1
QUEUE_LEN = 2


@pytree_dataclass
class GaitState:
    """Controller-side state of the walking pattern.

    support: int32, 0 left / 1 right stance foot. t: step-local time (s; a step's clock
    starts within half a tick of 0, see :func:`advance`).
    t_land, t_lift: touchdown T_s and lift-off T_d of this step (step-local s), possibly
    modified. t_lift_nominal: unmodified lift-off (s). landed: bool, in double support.
    feet: (2, 2) world xy of the left and right ankles (m). queue: (QUEUE_LEN, 2) planned
    landings (world m), ``queue[0]`` is this step's. target: (2,) current (modified)
    landing (world m). dcmp_hold: (2,) CMP offset of the last single-support tick (m),
    held through double support (Sec. III-D.1). fall_mode: bool, walking stopped.
    steps: int32, lift-offs so far. t_negative: s for which the armed capturability
    margin has stayed negative (the falling detector's persistence timer, see
    :func:`capjax.falling.persistent_detection`).
    """

    support: jax.Array
    t: jax.Array
    t_land: jax.Array
    t_lift: jax.Array
    t_lift_nominal: jax.Array
    landed: jax.Array
    feet: jax.Array
    queue: jax.Array
    target: jax.Array
    dcmp_hold: jax.Array
    fall_mode: jax.Array
    steps: jax.Array
    t_negative: jax.Array


def stride_offset(new_side, gait):
    """Planned landing of foot ``new_side`` relative to the previous landing (the other foot)."""
    dy = jnp.where(new_side == LEFT, gait.foot_width, -gait.foot_width)
    return jnp.stack([jnp.asarray(gait.step_length, dtype=dy.dtype), dy])


def initial_state(gait, standing_time, dtype=jnp.float32):
    """Standing on both feet at ``(0, +-w/2)``; the first lift-off (left foot) after
    ``standing_time`` s of double support, in which the capture point is brought over the
    right foot. Walking then starts with right support and a left step.
    """
    w = jnp.asarray(gait.foot_width, dtype)
    zero = jnp.zeros((), dtype)
    feet = jnp.stack([jnp.stack([zero, 0.5 * w]), jnp.stack([zero, -0.5 * w])])
    first = feet[RIGHT]
    queue = jnp.stack([first, first + stride_offset(LEFT, gait).astype(dtype)])
    st = jnp.asarray(standing_time, dtype)
    return GaitState(
        support=jnp.asarray(LEFT, jnp.int32), t=zero, t_land=zero, t_lift=st,
        t_lift_nominal=st, landed=jnp.asarray(True), feet=feet, queue=queue,
        target=first, dcmp_hold=jnp.zeros(2, dtype), fall_mode=jnp.asarray(False),
        steps=jnp.asarray(0, jnp.int32), t_negative=zero)


def advance(state, gait, dt, target, t_land, t_lift, dcmp, in_ds, fall_mode, t_negative=None):
    """Advance the clock by ``dt``: touchdown, then lift-off and the queue shift.

    Touchdown (lift-off) happens at the end of the tick that ends nearest ``t_land``
    (``t_lift``), so a tick starts at least ``dt / 2`` before the lift-off that was due
    when it began (a modification may still move it closer, down to ``t + T^mgn + T_ds``;
    Eq. 7/17 clamp what is left at ``MIN_REMAINING``). The new step's clock starts at
    ``t1 - t_lift``, in ``[-dt/2, dt/2)``, so that the gait keeps its phase when ``T_d`` is
    not a multiple of ``dt``. In fall mode the gait is frozen (no touchdown, no lift-off).
    ``t_negative``: the detector's new persistence timer (s; kept as it is when None).
    """
    sup = state.support
    swing = 1 - sup
    t1 = state.t + dt
    walking = ~fall_mode
    # An event is due at the end of this tick if it falls within half a tick of it: the
    # tick that ends nearest the event time. Comparing ``t1 >= T`` instead would let the
    # rounding of the accumulated clock (t1 = T - 1e-7) push the swap one tick late, and
    # that tick would run Eq. 7/17 with ~0 s to T_d (the ZMP thrown to the sole edge).
    half = 0.5 * dt
    land_now = (~state.landed) & (t1 >= t_land - half) & walking
    feet = state.feet.at[swing].set(jnp.where(land_now, target, state.feet[swing]))
    landed = state.landed | land_now
    lift_now = landed & (t1 >= t_lift - half) & walking
    # Shift the plan by where the foot really landed, then append one more planned step.
    delta = feet[swing] - state.queue[0]
    shifted = state.queue[1:] + delta
    last_side = jnp.where((QUEUE_LEN - 1) % 2 == 0, sup, swing)  # side of the new last entry
    appended = shifted[-1] + stride_offset(last_side, gait).astype(shifted.dtype)
    queue = jnp.where(lift_now, jnp.concatenate([shifted, appended[None]]), state.queue)
    t_ss = jnp.asarray(gait.t_ss, t1.dtype)
    t_step = jnp.asarray(gait.step_time, t1.dtype)
    return GaitState(
        support=jnp.where(lift_now, swing, sup).astype(jnp.int32),
        t=jnp.where(lift_now, t1 - t_lift, t1),
        t_land=jnp.where(lift_now, t_ss, t_land),
        t_lift=jnp.where(lift_now, t_step, t_lift),
        t_lift_nominal=jnp.where(lift_now, t_step, state.t_lift_nominal),
        landed=jnp.where(lift_now, False, landed),
        feet=feet,
        queue=queue,
        target=jnp.where(lift_now, queue[0], target),
        dcmp_hold=jnp.where(in_ds, state.dcmp_hold, dcmp),
        fall_mode=fall_mode,
        steps=state.steps + lift_now.astype(jnp.int32),
        t_negative=state.t_negative if t_negative is None else t_negative,
    )
