"""What a rollout records: the :class:`Record` pytree (per-rollout summaries reduced inside
the scan), its per-tick reductions, and the record fields of each plant with their units
and descriptions (:data:`RECORD_FIELDS`, :func:`record_fields`; each field's units and
description are written once, beside the field).

Both plants fill a :class:`Record`: the LIPM (:mod:`capjax.plants.lipm`) and the full
body, whose :class:`MjxRecord` adds the :data:`MJX_RECORD_FIELDS` (both plants
update them with the functions here: one per-step rule, :func:`per_step`).
NaN times mean "did not happen". "The push onset" of the records counted from the push
(``margin_after_push``, ``push_step``, the per-step records) is the first push's when a
rollout has several (:func:`capjax.params.first_push`), whatever their order in time.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from capjax._struct import pytree_dataclass
from capjax.controller import MARGIN_UNSET


def _field(units: str, doc: str):
    return dataclasses.field(metadata={"units": units, "doc": doc})


@pytree_dataclass
class Record:
    """Per-rollout summary, reduced inside the scan (scalars). The fields, with units:
    :data:`RECORD_FIELDS` (a fall is defined by the plant: see its module)."""

    fell: jax.Array = _field("", "fall (capture point beyond fall_distance from the soles)")
    t_fall: jax.Array = _field("s", "time of the fall (NaN: no fall)")
    detected: jax.Array = _field("", "fall detected by the controller (Sec. III-E)")
    t_detect: jax.Array = _field("s", "time of the detection (NaN: none)")
    lead_time: jax.Array = _field("s", "t_fall - t_detect (NaN unless both happened)")
    # (< 0: the detector's condition was violated at some tick, armed or not)
    margin: jax.Array = _field("m", "minimum capturability margin over single support")
    margin_after_push: jax.Array = _field("m", "minimum capturability margin over single "
                                          "support from the push onset on (what the push "
                                          "did; margin also holds the gait before it)")
    # (in double support Eq. 17 grows without bound as T_d nears)
    zmp_saturation: jax.Array = _field("m", "largest ZMP projection distance in single support")
    step_shift: jax.Array = _field("m", "largest landing shift from the plan")
    time_shortened: jax.Array = _field("s", "largest step-time shortening")
    time_extended: jax.Array = _field("s", "largest step-time extension")
    cmp_offset: jax.Array = _field("m", "largest CMP offset (angular momentum), the posture "
                                   "limiter's return to the reference posture included")
    am_request: jax.Array = _field("m", "largest CMP offset requested for balance (Eq. 33, "
                                   "before the posture limit; no return law)")
    push_step: jax.Array = _field("", "lift-offs before the push onset (the step then in "
                                  "progress is the first step after the push)")
    shift_step1: jax.Array = _field("m", "landing shift from the plan of the first step after "
                                    "the push onset (the step in progress at the onset)")
    shift_step2: jax.Array = _field("m", "landing shift from the plan of the second step after "
                                    "the push onset")
    time_change_step1: jax.Array = _field("s", "step-time change of the first step after the "
                                          "push onset, signed (> 0 extended, < 0 shortened; "
                                          "the value of largest magnitude)")
    time_change_step2: jax.Array = _field("s", "step-time change of the second step after the "
                                          "push onset, signed as time_change_step1")
    theta_max: jax.Array = _field("rad", "largest root posture angle")
    n_steps: jax.Array = _field("", "lift-offs")
    diverged: jax.Array = _field("", "non-finite state: rollout invalid, excluded from aggregates")


#: Record fields: name -> (units, description), in :class:`Record`'s order.
RECORD_FIELDS: dict[str, tuple[str, str]] = {
    f.name: (f.metadata["units"], f.metadata["doc"]) for f in dataclasses.fields(Record)}

@pytree_dataclass
class MjxRecord(Record):
    """Per-rollout summary of the full-body plant (:mod:`capjax.plants.mjx`; scalars): the
    :class:`Record` fields plus these (units and descriptions: :data:`MJX_RECORD_FIELDS`).

    slip is the drift of the support sole's least-moving contact point since its step
    began (a sole rolling onto its edge keeps that edge's points in place: no slip).
    Angular momentum is measured as ``A_G(q) qvel`` of the MJX state, about the COM;
    am_gain and am_corr compare the measured contact torque about the COG (dL/dt less the
    push's torque) with the commanded one (Eq. 34, M g dcmp), both low-passed alike
    (``am_filter``), pooled over the x and y axes and over the ticks where the momentum
    task is engaged (its blend above one half), balancing torque is requested about that
    axis (Eq. 33's request above ``am_request_min``, or an ``am_probe`` pulse: not the
    limiter's return to the reference posture), the command is above M g x 1 cm and no
    sole's contact changed in the last ``IMPACT_WINDOW`` s (NaN with fewer than 25 such
    ticks). A touchdown is the swing sole's first measured contact (normal force above
    5 % of the weight) after it rose 5 mm off the floor, against the planned touchdown
    T_s of its step; the lift-off delay runs from the planned lift-off T_d until the old
    support sole carries no load. Per step after the push onset the step in progress at
    the onset is the first, as ``shift_step1``. unsettled: see
    ``MjxConfig.settle_distance`` and :mod:`capjax.plants.mjx`'s docstring;
    fall_motion_completed: joints within ``FALL_POSTURE_TOL`` of the fall posture at the end
    and the torso tilted less than ``fall_tilt`` (a crouch that did not topple). t_touch
    is recorded after a fall as well (a fall by tilt or COM height is declared before the
    body reaches the floor)."""

    t_touch: jax.Array = _field("s", "first time a non-foot geom touched the floor (NaN: never)")
    detect_to_touch: jax.Array = _field("s", "t_touch - t_detect (NaN unless both happened)")
    zmp_error: jax.Array = _field("m", "RMS distance of the measured from the generated ZMP "
                                  "in single support")
    slip: jax.Array = _field("m", "largest horizontal drift of a support sole's least-moving "
                             "contact point while it supports")
    forward_distance: jax.Array = _field("m", "final COG x")
    fall_posture_error: jax.Array = _field("rad", "largest |joint - fall posture| at the end")
    ang_mom_max: jax.Array = _field("N m s", "largest horizontal measured centroidal angular "
                                    "momentum")
    am_gain: jax.Array = _field("", "least-squares gain of measured dL/dt on the commanded "
                                "torque M g dcmp (ticks and axes where balancing torque is "
                                "requested; NaN: too few)")
    am_corr: jax.Array = _field("", "correlation of measured dL/dt with the commanded torque "
                                "(ticks and axes where balancing torque is requested)")
    touchdown_error: jax.Array = _field("s", "largest-magnitude error of a measured touchdown "
                                        "against the planned one (> 0: late)")
    liftoff_delay: jax.Array = _field("s", "largest delay from the planned lift-off to the "
                                      "unloading of the old support sole")
    touchdown_error_step1: jax.Array = _field(
        "s", "touchdown error (measured - planned, > 0: late) of the first step after the "
        "push onset (the step in progress at the onset; NaN: no touchdown measured)")
    touchdown_error_step2: jax.Array = _field("s", "touchdown error of the second step after "
                                              "the push onset")
    slip_step1: jax.Array = _field("m", "slip of the support sole during the first step after "
                                   "the push onset")
    slip_step2: jax.Array = _field("m", "slip of the support sole during the second step after "
                                   "the push onset")
    cp_outside: jax.Array = _field("m", "measured capture point's distance outside the box "
                                   "around both soles at the last tick before a fall or the "
                                   "end (0: inside)")
    unsettled: jax.Array = _field("", "ended upright but with cp_outside above "
                                  "settle_distance: still falling when the rollout stopped "
                                  "(counted in fell)")
    fall_motion_completed: jax.Array = _field("", "fall mode entered and ended in the fall "
                                              "posture (joints within 0.1 rad) with the torso "
                                              "below fall_tilt: a controlled crouch")


#: Extra record fields of the full-body plant (``plant = "mjx"``): (units, description),
#: in :class:`MjxRecord`'s order.
MJX_RECORD_FIELDS: dict[str, tuple[str, str]] = {
    f.name: (f.metadata["units"], f.metadata["doc"]) for f in dataclasses.fields(MjxRecord)
    if f.name not in RECORD_FIELDS}
_MJX_DOCS = {
    "fell": "fall (a non-foot geom touched the floor, the COG sank below fall_com_ratio "
            "of its nominal height, the torso tilted past fall_tilt, or the rollout ended "
            "unsettled)",
    "theta_max": "largest measured root tilt",
}


def record_fields(plant: str = "lipm") -> dict[str, tuple[str, str]]:
    """Record fields of a plant's rollouts: name -> (units, description)."""
    out = dict(RECORD_FIELDS)
    if plant == "mjx":
        for k, doc in _MJX_DOCS.items():
            out[k] = (out[k][0], doc)
        out.update(MJX_RECORD_FIELDS)
    return out


def initial_record_fields(dtype):
    """Field values of an empty :class:`Record` (both plants)."""
    nan = jnp.asarray(jnp.nan, dtype)
    zero = jnp.zeros((), dtype)
    return dict(fell=jnp.asarray(False), t_fall=nan, detected=jnp.asarray(False), t_detect=nan,
                lead_time=nan, margin=jnp.asarray(MARGIN_UNSET, dtype),
                margin_after_push=jnp.asarray(MARGIN_UNSET, dtype), zmp_saturation=zero,
                step_shift=zero, time_shortened=zero, time_extended=zero, cmp_offset=zero,
                am_request=zero, push_step=jnp.asarray(0, jnp.int32), shift_step1=zero,
                shift_step2=zero, time_change_step1=zero, time_change_step2=zero,
                theta_max=zero, n_steps=jnp.asarray(0, jnp.int32), diverged=jnp.asarray(False))


def initial_mjx_record_fields(dtype):
    """Field values of an empty :class:`MjxRecord`."""
    nan = jnp.asarray(jnp.nan, dtype)
    zero = jnp.zeros((), dtype)
    return dict(initial_record_fields(dtype), t_touch=nan, detect_to_touch=nan,
                zmp_error=zero, slip=zero, forward_distance=zero, fall_posture_error=zero,
                ang_mom_max=zero, am_gain=nan, am_corr=nan, touchdown_error=zero,
                liftoff_delay=zero, touchdown_error_step1=nan, touchdown_error_step2=nan,
                slip_step1=zero, slip_step2=zero, cp_outside=zero,
                unsettled=jnp.asarray(False), fall_motion_completed=jnp.asarray(False))


def push_steps(rec, *, time, step_index, onset):
    """Steps counted from the push (the one in progress at the onset is the first, k = 0):
    ``(pushed, push_step, k)``: the onset has passed (time, onset: s), the lift-offs
    before it (the record's ``push_step`` after this tick) and the index from the push of
    the step ``step_index`` (lift-offs before this tick)."""
    pushed = time >= onset
    push_step = jnp.where(pushed, rec.push_step, step_index).astype(jnp.int32)
    return pushed, push_step, step_index - push_step


def per_step(old, new, j, *, when, live, pushed, k):
    """The per-step record rule: ``new`` where this tick is in step ``j`` after the push
    (``pushed`` and ``k == j``, see :func:`push_steps`), ``when`` holds and the records are
    ``live``; else ``old``. ``when`` is the field's reduction (a larger magnitude, the
    first event, ...)."""
    return jnp.where(live & pushed & (k == j) & when, new, old)


def update_record_fields(rec, cmd, *, live, fell_now, diverged_now, time, theta_abs, steps,
                         step_index, onset):
    """The per-tick reductions of :class:`Record`'s fields (both plants).

    live: records still update (no fall, no divergence yet). fell_now / diverged_now: the
    events of this tick. time: s. theta_abs: (2,) abs(posture) (rad). steps: lift-offs
    after this tick; step_index: lift-offs before it (the step ``cmd`` plans). onset: the
    push onset (s).
    """
    detect_now = live & cmd.detected & ~rec.detected

    def upd(old, new):
        return jnp.where(live, new, old)

    pushed, push_step, k = push_steps(rec, time=time, step_index=step_index, onset=onset)
    shift = _norm(cmd.target - cmd.nominal)

    def largest(old, new, j):
        # (the value of largest magnitude: shifts are >= 0, time changes signed)
        return per_step(old, new, j, when=jnp.abs(new) > jnp.abs(old), live=live,
                        pushed=pushed, k=k)

    sat = jnp.where(cmd.in_ds, 0.0, _norm(cmd.zmp_raw - cmd.zmp))
    return dict(
        fell=rec.fell | fell_now,
        t_fall=jnp.where(fell_now, time, rec.t_fall),
        detected=rec.detected | detect_now,
        t_detect=jnp.where(detect_now, time, rec.t_detect),
        lead_time=rec.lead_time,
        margin=upd(rec.margin, jnp.minimum(rec.margin, cmd.margin)),
        margin_after_push=upd(rec.margin_after_push, jnp.where(
            pushed, jnp.minimum(rec.margin_after_push, cmd.margin), rec.margin_after_push)),
        zmp_saturation=upd(rec.zmp_saturation, jnp.maximum(rec.zmp_saturation, sat)),
        step_shift=upd(rec.step_shift, jnp.maximum(rec.step_shift, _norm(cmd.target - cmd.nominal))),
        time_shortened=upd(rec.time_shortened, jnp.maximum(rec.time_shortened, -cmd.time_shift)),
        time_extended=upd(rec.time_extended, jnp.maximum(rec.time_extended, cmd.time_shift)),
        cmp_offset=upd(rec.cmp_offset, jnp.maximum(rec.cmp_offset, jnp.max(jnp.abs(cmd.dcmp)))),
        am_request=upd(rec.am_request, jnp.maximum(rec.am_request,
                                                   jnp.max(jnp.abs(cmd.dcmp_request)))),
        push_step=push_step,
        shift_step1=largest(rec.shift_step1, shift, 0),
        shift_step2=largest(rec.shift_step2, shift, 1),
        time_change_step1=largest(rec.time_change_step1, cmd.time_shift, 0),
        time_change_step2=largest(rec.time_change_step2, cmd.time_shift, 1),
        theta_max=upd(rec.theta_max, jnp.maximum(rec.theta_max, jnp.max(theta_abs))),
        n_steps=steps,
        diverged=rec.diverged | diverged_now,
    )


def update_mjx_record_fields(rec, cmd, *, live, fell_now, diverged_now, time, theta_abs,
                             steps, step_index, onset, fall_contact, slip, com_x,
                             fall_posture_error, ang_mom_abs, touchdown, touchdown_error,
                             liftoff, t_step, cp_outside, upright):
    """The per-tick reductions of :class:`MjxRecord`'s fields: :func:`update_record_fields`'
    (same arguments) and the full body's, on the simulated robot.

    fall_contact: a non-foot geom touches the floor. slip: m, the support sole's slip at
    this tick (0 where it is not counted). com_x: m, the COG's x (world).
    fall_posture_error: rad, max abs(joint - fall posture) after this tick. ang_mom_abs:
    (2,) N m s, abs of the measured horizontal centroidal momentum. touchdown: the swing
    sole's first contact of its step (only while live); touchdown_error: s, the step's
    time against its planned touchdown. liftoff: the old support unloaded for the first
    time in this step (only while live); t_step: s, time since the planned lift-off.
    cp_outside: m, the capture point's distance outside the soles' box. upright: the torso
    tilt is below ``fall_tilt`` (read at the end).
    """
    base = update_record_fields(rec, cmd, live=live, fell_now=fell_now,
                                diverged_now=diverged_now, time=time, theta_abs=theta_abs,
                                steps=steps, step_index=step_index, onset=onset)
    pushed, _, k = push_steps(rec, time=time, step_index=step_index, onset=onset)

    def upd(old, new):
        return jnp.where(live, new, old)

    def first_touchdown(old, j):
        return per_step(old, touchdown_error, j, when=touchdown & jnp.isnan(old), live=live,
                        pushed=pushed, k=k)

    def slip_of(old, j):
        return per_step(old, jnp.maximum(old, slip), j, when=True, live=live, pushed=pushed,
                        k=k)

    return dict(
        base,
        # (after the fall too: a fall by tilt or COM height comes before the body reaches
        # the floor, and the impact is what the fall motion is for)
        t_touch=jnp.where(~rec.diverged & fall_contact & jnp.isnan(rec.t_touch), time,
                          rec.t_touch),
        detect_to_touch=rec.detect_to_touch,
        zmp_error=rec.zmp_error,
        slip=upd(rec.slip, jnp.maximum(rec.slip, slip)),
        forward_distance=upd(rec.forward_distance, com_x),
        fall_posture_error=fall_posture_error,
        ang_mom_max=upd(rec.ang_mom_max, jnp.maximum(rec.ang_mom_max, jnp.max(ang_mom_abs))),
        am_gain=rec.am_gain, am_corr=rec.am_corr,
        touchdown_error=jnp.where(
            touchdown & (jnp.abs(touchdown_error) > jnp.abs(rec.touchdown_error)),
            touchdown_error, rec.touchdown_error),
        liftoff_delay=jnp.where(liftoff, jnp.maximum(rec.liftoff_delay, t_step),
                                rec.liftoff_delay),
        touchdown_error_step1=first_touchdown(rec.touchdown_error_step1, 0),
        touchdown_error_step2=first_touchdown(rec.touchdown_error_step2, 1),
        slip_step1=slip_of(rec.slip_step1, 0),
        slip_step2=slip_of(rec.slip_step2, 1),
        cp_outside=upd(rec.cp_outside, cp_outside),
        unsettled=rec.unsettled,
        fall_motion_completed=upright,
    )


def _norm(v):
    # sqrt with a safe gradient at 0 (as capjax.plants.lipm's)
    s = jnp.sum(v * v, axis=-1)
    return jnp.where(s > 0, jnp.sqrt(jnp.where(s > 0, s, 1.0)), 0.0)
