"""What a rollout records: the record fields of each plant with their units and descriptions."""

from __future__ import annotations

#: Record fields: (units, description).
RECORD_FIELDS: dict[str, tuple[str, str]] = {
    "fell": ("", "fall (capture point beyond fall_distance from the soles)"),
    "t_fall": ("s", "time of the fall (NaN: no fall)"),
    "detected": ("", "fall detected by the controller (Sec. III-E)"),
    "t_detect": ("s", "time of the detection (NaN: none)"),
    "lead_time": ("s", "t_fall - t_detect (NaN unless both happened)"),
    "margin": ("m", "minimum capturability margin over single support"),
    "zmp_saturation": ("m", "largest ZMP projection distance in single support"),
    "step_shift": ("m", "largest landing shift from the plan"),
    "time_shortened": ("s", "largest step-time shortening"),
    "time_extended": ("s", "largest step-time extension"),
    "cmp_offset": ("m", "largest CMP offset (angular momentum)"),
    "theta_max": ("rad", "largest root posture angle"),
    "n_steps": ("", "lift-offs"),
    "diverged": ("", "non-finite state: rollout invalid, excluded from aggregates"),
}

#: Extra record fields of the full-body plant (``plant = "mjx"``): (units, description).
MJX_RECORD_FIELDS: dict[str, tuple[str, str]] = {
    "t_touch": ("s", "first time a non-foot geom touched the floor (NaN: never)"),
    "detect_to_touch": ("s", "t_touch - t_detect (NaN unless both happened)"),
    "zmp_error": ("m", "RMS distance of the measured from the generated ZMP in single support"),
    "slip": ("m", "largest horizontal drift of a support sole's least-moving contact point while it supports"),
    "forward_distance": ("m", "final COG x"),
    "fall_posture_error": ("rad", "largest |joint - fall posture| at the end"),
    "ang_mom_max": ("N m s", "largest horizontal measured centroidal angular momentum"),
    "am_gain": ("", "least-squares gain of measured dL/dt on the commanded torque M g dcmp "
                    "(ticks of AM use; NaN: too few)"),
    "am_corr": ("", "correlation of measured dL/dt with the commanded torque (ticks of AM use)"),
    "touchdown_error": ("s", "largest-magnitude error of a measured touchdown against the "
                             "planned one (> 0: late)"),
    "liftoff_delay": ("s", "largest delay from the planned lift-off to the unloading of the "
                           "old support sole"),
}
_MJX_DOCS = {
    "fell": "fall (a non-foot geom touched the floor, the COG sank below fall_com_ratio "
            "of its nominal height, or the torso tilted past fall_tilt)",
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
