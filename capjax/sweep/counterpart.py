"""The LIPM counterpart of a full-body study: what the reduced model promises for the same
closed-loop parameters (:func:`lipm_counterpart`, :func:`lipm_region`).

A ``plant = "lipm"`` spec starts from :class:`capjax.ControllerParams`' defaults (67 kg,
0.70 m, the default sole and stride limits), not the robot's, so flipping ``plant`` on a
full-body spec would compare two different controllers. :func:`lipm_counterpart` writes
the full-body spec's *resolved* parameters and gait into the LIPM spec instead (the
robot's mass, COM height, sole, stride limits, ``t_min`` ... with the spec's ``[params]``
on top), and the full-body control period, duration and standing time as its
``[simulation]``; pushes, axes, seed and boundary stay as they are.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import xarray as xr

from capjax.build import build_info, study_hash
from capjax.errors import ConfigError
from capjax.push import PUSH_AXES
from capjax.sweep.boundary import run_boundary
from capjax.sweep.run import run_sweep
from capjax.sweep.spec import SweepSpec, _plain, load_spec

__all__ = ["lipm_counterpart", "lipm_region", "params_note"]


def lipm_counterpart(spec: SweepSpec) -> SweepSpec:
    """The ``plant = "lipm"`` spec of full-body ``spec`` with its resolved controller
    parameters and gait (see the module docstring). ConfigError if ``spec`` is not a
    full-body (``plant = "mjx"``) spec."""
    if not isinstance(spec, SweepSpec) or spec.plant != "mjx":
        got = getattr(spec, "plant", type(spec).__name__)
        raise ConfigError(f"lipm_counterpart: spec.plant = {got!r}; the LIPM counterpart is "
                          f"of a full-body (plant = 'mjx') spec")
    raw = copy.deepcopy(dict(spec.raw))
    raw["plant"] = "lipm"
    raw["name"] = f"{spec.name}_lipm"
    raw["description"] = (f"LIPM counterpart of {spec.name!r}: the same controller "
                          f"parameters ({spec.robot}'s, resolved), gait and pushes on the "
                          f"LIPM plant")
    cfg = spec.config
    # the full-body control tick: step times and detections resolve to the same ticks
    raw["simulation"] = {"dt": float(cfg.dt), "duration": float(cfg.duration),
                         "standing_time": float(cfg.standing_time)}
    raw["gait"] = _plain(dataclasses.asdict(spec.gait))
    raw["params"] = _plain(dataclasses.asdict(spec.params))
    return load_spec(raw)


def params_note(params) -> str:
    """One line of the LIPM parameters that matter for its region (for the figure)."""
    s, sl = params.sole, params.stride_limits
    return (f"mass {params.mass:.1f} kg, COM {params.com_height:.2f} m, sole "
            f"{s.front:g}/{s.rear:g}/{s.inner:g}/{s.outer:g} m (front/rear/in/out), stride "
            f"{sl.forward:g}/{sl.backward:g}/{sl.outward:g}/{sl.inward:g} m "
            f"(fwd/back/out/in), T_min {params.t_min:g} s")


def lipm_region(spec: SweepSpec, source: str = "grid", progress: bool = False) -> xr.Dataset:
    """The LIPM's largest recoverable push for full-body ``spec``'s parameters
    (:func:`lipm_counterpart`), run on the LIPM plant (seconds).

    ``source``: ``"grid"`` runs the spec's ``[axes]`` and takes
    :func:`capjax.results.boundary_from_grid` (as the full-body region from results.nc);
    ``"boundary"`` bisects its ``[boundary]`` (as from boundary.nc).

    Returns a Dataset (``kind = "lipm_region"``) with ``lipm_largest`` (the region's
    dimensions, units of the push size) and ``lipm_topped_out`` (every LIPM push up to
    the grid's largest, or the bisection's ``high``, recovered: the true value is at least
    that), attributes ``spec`` (the LIPM spec), ``source_study`` (the full-body spec's
    :func:`capjax.sweep.study_hash`), ``over``, ``size_max`` and ``params_note``.
    """
    from capjax import results
    lspec = lipm_counterpart(spec)
    if source == "grid":
        if not lspec.axes:
            raise ConfigError(f"lipm_region(source='grid'): spec {spec.name!r} has no [axes]")
        raw = {k: v for k, v in lspec.raw.items() if k != "boundary"}
        grid_spec = load_spec(raw)
        ds = run_sweep(grid_spec, None, progress=progress)
        over = results.size_dim(ds)
        if over is None:
            raise ConfigError(f"lipm_region(source='grid'): spec {spec.name!r} has no impulse "
                              f"or magnitude axis to take the largest recoverable push along")
        largest = results.boundary_from_grid(ds, over)
        size_max = float(np.max(ds[over].values))
        topped = largest >= size_max
        # the region's other dims keep their coordinates (e.g. strategy_set)
    elif source == "boundary":
        if lspec.boundary is None:
            raise ConfigError(f"lipm_region(source='boundary'): spec {spec.name!r} has no "
                              f"[boundary] table")
        bd = run_boundary(lspec, progress=progress)
        over = lspec.boundary.over
        largest = bd[f"max_{over}"]
        size_max = float(lspec.boundary.high)
        topped = bd["recovers_at_high"].astype(bool)
    else:
        raise ConfigError(f"lipm_region(source={source!r}): source is 'grid' or 'boundary'")
    units = PUSH_AXES[over]
    out = xr.Dataset({
        "lipm_largest": largest.assign_attrs(
            units=units, long_name=f"largest push {over} the LIPM recovers with the full-body "
            f"study's controller parameters ({'grid: below the first fall' if source == 'grid' else 'bisection'})"),
        "lipm_topped_out": topped.assign_attrs(
            long_name=f"every LIPM push up to {size_max:g} {units} recovered: the LIPM's "
            f"boundary is at least lipm_largest")})
    out.attrs = {"kind": "lipm_region", "source": source, "over": over, "size_max": size_max,
                 "units": units, "spec": lspec.to_toml(), "plant": "lipm",
                 "robot": spec.robot, "source_study": study_hash(spec),
                 "capjax_code": build_info("lipm")["code"],
                 "params_note": f"{spec.robot}'s controller parameters: "
                                f"{params_note(lspec.params)}",
                 "description": "the LIPM model's recoverable region for the same controller "
                                "parameters, gait and pushes as the full-body study"}
    return out
