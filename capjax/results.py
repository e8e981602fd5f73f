"""Sweep results as xarray Datasets: assembly, netCDF I/O, aggregates, derived maps.

A sweep Dataset has one dimension per sweep axis (random axes share ``sample``), the axis
values as coordinates (with ``units``), one data variable per :class:`capjax.Record` field
(full-body sweeps also the :class:`capjax.records.MjxRecord` fields t_touch,
detect_to_touch, zmp_error, slip, forward_distance, fall_posture_error) and the resolved
push inputs (``push_magnitude`` N, ``push_impulse`` N s, ``push_onset`` s).
Attributes: the spec (TOML text), package versions, git revision, device, seed, compile
and run time (s). NaN means "did not happen" (``t_fall``, ``t_detect``, ``lead_time``).

On disk (netCDF-4 via h5netcdf) booleans are int8 with the attribute
``capjax_dtype = "bool"``; :func:`load_results` turns them back, so a saved Dataset
round-trips exactly.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
import platform
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import xarray as xr

from capjax._version import __version__
from capjax.build import _version, build_info, study_hash
from capjax.errors import ResultsFileError
from capjax.push import PUSH_AXES
from capjax.records import RECORD_FIELDS, record_fields

__all__ = [
    "OUTCOMES", "STRATEGY_CATEGORIES", "aggregate", "boundary_from_grid", "build_dataset",
    "build_boundary_dataset", "check_result", "load_results", "outcome", "provenance",
    "same_closed_loop", "save_results", "strategy_used", "thresholds_note",
    "unpushed_baseline",
]

#: Codes of :func:`strategy_used` (-1: diverged): the paper's strategies in the order the
#: controller engages them (Sec. III, Fig. 9), then a fall the detector missed.
STRATEGY_CATEGORIES = ("ZMP only", "landing position", "position + timing",
                       "+ angular momentum", "fall detected", "fell (not detected)")
#: Codes of :func:`outcome` (-1: diverged).
OUTCOMES = ("recovered", "recovered, fall detected", "fell, detected", "fell, undetected",
            "fall motion completed")

_BOOL_ATTR = "capjax_dtype"
_INPUTS = {"push_magnitude": ("N", "peak push force"),
           "push_impulse": ("N s", "push impulse"),
           "push_onset": ("s", "push onset from the rollout start")}


# ---- provenance ---------------------------------------------------------------------------

def _device_string(devices) -> str:
    if not devices:
        return "unknown"
    d = devices[0]
    kind = getattr(d, "device_kind", "")
    return f"{d.platform} {kind} x{len(devices)}".replace("  ", " ")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} x{os.cpu_count()}"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} x{os.cpu_count()}"


def _robot_hash(robot: str) -> str:
    """sha256 of the robot's spec.toml and every file of its MJCF directory (the model a
    full-body result was computed on)."""
    try:
        from capjax import robots
        spec = robots.resolve_robot(robot)
    except Exception:  # noqa: BLE001 - provenance must not fail a finished sweep
        return "unknown"
    h = hashlib.sha256()
    for f in sorted(p for p in Path(spec).parent.rglob("*") if p.is_file()):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def provenance(spec, timing: Mapping, devices=None) -> dict:
    """netCDF-safe attributes: spec text, versions, git revision, device, seed, timing."""
    build = build_info(spec.plant)
    attrs = {
        "title": f"capjax sweep {spec.name!r}",
        "description": spec.description,
        "spec": spec.to_toml(),
        "robot": spec.robot,
        "plant": spec.plant,
        "seed": int(spec.seed),
        "dt_s": float(spec.config.dt),  # control tick
        **({"physics_dt_s": float(spec.config.timestep), "physics": spec.config.physics}
           if spec.plant == "mjx" else {}),
        "duration_s": float(spec.config.duration),
        "standing_time_s": float(spec.config.standing_time),
        "step_time_s": float(spec.gait.step_time),
        "t_ss_s": float(spec.gait.t_ss),
        "capjax_version": __version__,
        "jax_version": _version("jax"),
        "jaxlib_version": _version("jaxlib"),
        "numpy_version": _version("numpy"),
        "mujoco_version": _version("mujoco"),
        "xarray_version": _version("xarray"),
        "h5netcdf_version": _version("h5netcdf"),
        "mujoco_mjx_version": _version("mujoco-mjx"),
        "python_version": platform.python_version(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "host_cpu": _cpu_model(),
        **({"robot_model_sha256": _robot_hash(spec.robot)} if spec.plant == "mjx" else {}),
        "git_revision": build["revision"],
        # the study and the package sources: what a rerun compares before reusing a file
        "study": study_hash(spec),
        "capjax_code": build["code"],
        "device": _device_string(devices),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    for k, v in timing.items():
        attrs[k] = float(v) if isinstance(v, float) else int(v)
    return attrs


# ---- assembly -----------------------------------------------------------------------------

def _coords(grid):
    return {k: xr.Variable(d, v, attrs) for k, (d, v, attrs) in grid.coords().items()}


def _inputs(grid, size=None):
    """Each cell's push as run: push_magnitude, push_impulse, push_onset of the first push
    (the one the records count from), push2_magnitude, ... of the later ones."""
    from capjax.params import as_pushes
    cells = np.arange(grid.n_cells)
    params, push = grid.inputs(cells, size)
    out = {}
    for k, q in enumerate(as_pushes(push)):
        pre = "push" if k == 0 else f"push{k + 1}"
        out.update({f"{pre}_magnitude": np.asarray(q.magnitude, float),
                    f"{pre}_impulse": np.asarray(q.impulse, float),
                    f"{pre}_onset": np.asarray(q.onset, float)})
    return out


def _input_doc(k: str) -> tuple[str, str]:
    """(units, long name) of an input variable (push2_onset: the second push's onset)."""
    head, tail = k.split("_", 1)
    units, doc = _INPUTS[f"push_{tail}"]
    return (units, doc) if head == "push" else (units, f"{doc} (push {head[4:]})")


def build_dataset(spec, grid, data: Mapping[str, np.ndarray], timing: Mapping,
                  devices=None) -> xr.Dataset:
    """The Dataset of a sweep: ``data`` maps Record fields to arrays of ``grid.shape``."""
    dims = grid.dims
    vars_ = {}
    for k, (units, doc) in record_fields(spec.plant).items():
        if k not in data and k not in RECORD_FIELDS:
            continue
        v = np.asarray(data[k])
        vars_[k] = xr.Variable(dims, v, {"units": units, "long_name": doc} if units else
                               {"long_name": doc})
    for k, v in _inputs(grid).items():
        units, doc = _input_doc(k)
        vars_[k] = xr.Variable(dims, v.reshape(grid.shape),
                               {"units": units, "long_name": doc, "role": "input"})
    ds = xr.Dataset(vars_, coords=_coords(grid), attrs=provenance(spec, timing, devices))
    ds.attrs["kind"] = "sweep"
    ds.attrs["n_diverged"] = int(np.sum(data["diverged"]))
    return ds


def build_boundary_dataset(spec, grid, data: Mapping[str, np.ndarray], timing: Mapping,
                           devices=None) -> xr.Dataset:
    """The Dataset of a bisection (:func:`capjax.sweep.run_boundary`)."""
    b = spec.boundary
    u = PUSH_AXES[b.over]
    docs = {f"max_{b.over}": (u, f"largest recoverable push {b.over} (true boundary in "
                                 f"[value, value + tol))"),
            "bracket": (u, f"smallest push {b.over} seen to fail"),
            "recovers_at_high": ("", f"recovered even at {b.over} = high"),
            "falls_at_low": ("", f"fell already at {b.over} = low"),
            "diverged": ("", "some bisection rollout diverged (counted as not recovered)")}
    vars_ = {}
    for k, v in data.items():
        units, doc = docs[k]
        vars_[k] = xr.Variable(grid.dims, np.asarray(v), {"units": units, "long_name": doc}
                               if units else {"long_name": doc})
    inp = _inputs(grid, np.zeros(grid.n_cells))
    vars_["push_onset"] = xr.Variable(grid.dims, inp["push_onset"].reshape(grid.shape),
                                      {"units": "s", "long_name": _INPUTS["push_onset"][1],
                                       "role": "input"})
    ds = xr.Dataset(vars_, coords=_coords(grid), attrs=provenance(spec, timing, devices))
    ds.attrs.update(kind="boundary", over=b.over, low=float(b.low), high=float(b.high),
                    tol=float(b.tol), n_iter=int(b.n_iter), units=u)
    return ds


# ---- netCDF -------------------------------------------------------------------------------

def save_results(ds: xr.Dataset, path: str | Path) -> Path:
    """Write ``ds`` to netCDF-4 (engine h5netcdf) atomically (temp file + rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = ds.copy()
    for k, v in list(out.variables.items()):
        if v.dtype == bool:
            out[k] = v.copy(data=v.values.astype(np.int8))
            out[k].attrs[_BOOL_ATTR] = "bool"
        elif v.dtype.kind == "U":
            out[k] = v.copy(data=v.values.astype(object))
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        out.to_netcdf(tmp, engine="h5netcdf")
        os.replace(tmp, path)
    except BaseException:  # (disk full, Ctrl-C): no half-written temp file left behind
        tmp.unlink(missing_ok=True)
        raise
    return path


def load_results(path: str | Path) -> xr.Dataset:
    """Read a Dataset written by :func:`save_results` (booleans restored), into memory.

    Raises:
        FileNotFoundError: no such file.
        ResultsFileError: the file is not readable netCDF-4 (truncated, damaged, another
            format); the message names it.
    """
    path = Path(path)
    if path.is_dir():
        raise ResultsFileError(f"{path} is a directory: pass its results.nc or boundary.nc")
    try:
        with xr.open_dataset(path, engine="h5netcdf") as f:
            ds = f.load()
    except FileNotFoundError:
        raise
    except Exception as e:  # noqa: BLE001 - h5py OSError, ValueError, KeyError, ...
        raise ResultsFileError(
            f"{path} is not a readable netCDF results file ({type(e).__name__}: {e}); a "
            f"sweep's results.nc is written again from its chunks by running the same "
            f"`capjax sweep` with the same --out") from e
    for k, v in list(ds.variables.items()):
        if v.attrs.get(_BOOL_ATTR) == "bool":
            attrs = {a: x for a, x in v.attrs.items() if a != _BOOL_ATTR}
            new = xr.Variable(v.dims, v.values.astype(bool), attrs)
            if k in ds.coords:
                ds = ds.assign_coords({k: new})
            else:
                ds[k] = new
    for k, v in ds.variables.items():
        v.encoding = {}
    return ds


def check_result(ds: xr.Dataset, path, kind: str | None = None) -> xr.Dataset:
    """``ds`` if it is a capjax result (``kind`` "sweep" or "boundary", or the given one),
    else :class:`ResultsFileError` naming ``path``."""
    got = ds.attrs.get("kind")
    allowed = (kind,) if kind else ("sweep", "boundary")
    if got not in allowed or "spec" not in ds.attrs:
        what = f"a capjax {' or '.join(allowed)} result"
        found = (f"its 'kind' attribute is {got!r}" if got is not None
                 else "it has no 'kind' and 'spec' attributes")
        raise ResultsFileError(f"{path} is not {what} ({found}): pass the results.nc or "
                               f"boundary.nc that `capjax sweep` or `capjax boundary` wrote")
    return ds


def same_closed_loop(a: xr.Dataset, b: xr.Dataset) -> list[str]:
    """What differs between the closed loops of two results (robot, plant, simulation,
    gait, controller parameters; [] if none): a boundary drawn over a grid must come from
    the same loop (its axes and pushes may differ)."""
    from capjax.sweep.spec import load_spec  # (the sweep builds results: import it late)
    try:
        sa, sb = load_spec(a.attrs["spec"]), load_spec(b.attrs["spec"])
    except (KeyError, ValueError) as e:
        return [f"spec unreadable ({e})"]
    out = [k for k in ("robot", "plant", "config", "gait", "params")
           if getattr(sa, k) != getattr(sb, k)]
    return ["simulation" if k == "config" else k for k in out]


# ---- aggregates ---------------------------------------------------------------------------

def _as_dataset(data) -> xr.Dataset:
    if isinstance(data, xr.Dataset):
        return data
    if hasattr(data, "__dataclass_fields__"):
        data = {k: getattr(data, k) for k in data.__dataclass_fields__}
    arrs = {k: np.asarray(v) for k, v in dict(data).items()}
    shape = next(iter(arrs.values())).shape
    dims = tuple(f"dim_{i}" for i in range(len(shape))) if len(shape) != 1 else ("cell",)
    return xr.Dataset({k: (dims, v) for k, v in arrs.items()})


def aggregate(data, dims=None) -> xr.Dataset:
    """Rates and means over ``dims`` (default all), leaving diverged rollouts out.

    ``data``: a sweep Dataset, a Record (batched) or a mapping of Record-like arrays.
    Returns ``n_valid``, ``n_diverged``, ``recovery_rate`` (share not fallen),
    ``detection_rate``, ``false_alarm_rate`` (detections among recovered rollouts),
    ``missed_fall_rate`` (undetected among falls), ``mean_lead_time`` (s, over detected
    falls), and ``mean_<field>`` for margin, step_shift, time_shortened, time_extended,
    cmp_offset, zmp_saturation, theta_max (units of the field) over the *recovered*
    rollouts: after a fall these fields grow without bound (a runaway capture point's
    margin reaches kilometres), so a mean that took falls in would say nothing.
    """
    ds = _as_dataset(data)
    valid = ~ds["diverged"].astype(bool)
    fell = ds["fell"].astype(bool)
    det = ds["detected"].astype(bool)
    vf = valid.astype(float)
    n_valid = valid.sum(dims)

    def rate(num, den):
        d = den.sum(dims)
        return (num.sum(dims) / d).where(d > 0)

    out = {
        "n_valid": n_valid,
        "n_diverged": (~valid).sum(dims),
        "recovery_rate": rate(vf * ~fell, vf),
        "detection_rate": rate(vf * det, vf),
        "false_alarm_rate": rate(vf * (det & ~fell), vf * ~fell),
        "missed_fall_rate": rate(vf * (fell & ~det), vf * fell),
    }
    if "lead_time" in ds:
        out["mean_lead_time"] = ds["lead_time"].where(valid).mean(dims, skipna=True)
    for k in ("margin", "step_shift", "time_shortened", "time_extended", "cmp_offset",
              "zmp_saturation", "theta_max"):
        if k in ds:
            out[f"mean_{k}"] = ds[k].where(valid & ~fell).mean(dims, skipna=True)
    agg = xr.Dataset(out)
    for k, v in agg.items():
        src = k.removeprefix("mean_")
        if src in ds and "units" in ds[src].attrs:
            v.attrs["units"] = ds[src].attrs["units"]
    agg.attrs["note"] = ("diverged rollouts excluded; mean_<field> over recovered rollouts "
                         "(mean_lead_time over detected falls)")
    return agg


def size_dim(ds: xr.Dataset) -> str | None:
    """The push-size dimension of a sweep ("impulse" or "magnitude"), if any."""
    return next((d for d in ("impulse", "magnitude") if d in ds.dims), None)


def boundary_from_grid(ds: xr.Dataset, over: str | None = None) -> xr.DataArray:
    """Largest recoverable push along the ``over`` grid dimension (default: impulse or
    magnitude): the largest grid value below the first fall, diverged cells skipped; 0 when
    the smallest value already fails. Units of ``over``."""
    over = over or size_dim(ds)
    if over is None:
        raise ValueError("the Dataset has no impulse or magnitude dimension")
    fell = ds["fell"].astype(bool)
    valid = ~ds["diverged"].astype(bool)
    order = np.argsort(ds[over].values)
    fell = fell.isel({over: order}).transpose(..., over)
    valid = valid.isel({over: order}).transpose(..., over)
    x = ds[over].values[order]
    f, v = fell.values, valid.values
    failing = f & v
    first = np.where(failing.any(-1), failing.argmax(-1), f.shape[-1])
    ok = (~f) & v & (np.arange(f.shape[-1]) < first[..., None])
    best = np.where(ok.any(-1), x[np.where(ok, np.arange(f.shape[-1]), -1).max(-1)], 0.0)
    da = xr.DataArray(best, dims=fell.dims[:-1],
                      coords={k: c for k, c in fell.coords.items() if over not in c.dims})
    da.name = f"max_{over}"
    da.attrs = {"units": ds[over].attrs.get("units", ""),
                "long_name": f"largest recoverable push {over} (grid)"}
    return da


def unpushed_baseline(ds: xr.Dataset, name: str) -> float:
    """Largest ``name`` among the unpushed cells (push size 0) of a sweep, 0 if it has
    none. The full-body loop moves the CMP by a few cm even when nobody pushes (the
    measured capture point is not the LIPM's); a strategy counts as engaged beyond that."""
    size = size_dim(ds)
    if size is None or name not in ds or not np.any(ds[size].values == 0):
        return 0.0
    v = ds[name].sel({size: 0.0}).where(~ds["diverged"].sel({size: 0.0}).astype(bool))
    m = float(v.max(skipna=True)) if np.isfinite(v.values).any() else 0.0
    return max(m, 0.0)


#: Default engagement thresholds above the unpushed cells (m): a landing shift of 1 mm;
#: an angular-momentum *request* (``am_request``, Eq. 33 before the limiter) of 5 mm of CMP
#: offset, the full-body loop's own threshold for engaging the momentum task
#: (``MjxConfig.am_request_min``): the realised offset (``cmp_offset``) also holds the
#: limiter's return to the reference posture, ~3 cm on the full body unpushed.
SHIFT_TOL, AM_TOL = 1e-3, 5e-3


def am_measure(ds: xr.Dataset) -> str:
    """The record that says the angular momentum was used: ``am_request`` (results
    written before it: ``cmp_offset``)."""
    return "am_request" if "am_request" in ds else "cmp_offset"


def engagement_thresholds(ds: xr.Dataset, dt: float | None = None, shift_tol: float = SHIFT_TOL,
                          cmp_tol: float = AM_TOL) -> dict[str, float]:
    """The thresholds :func:`strategy_used` applies (units of the fields): the tolerance
    plus the largest value among the unpushed cells."""
    dt = float(ds.attrs.get("dt_s", 0.005)) if dt is None else dt
    base = lambda k: unpushed_baseline(ds, k)  # noqa: E731
    am = am_measure(ds)
    return {"step_shift": shift_tol + base("step_shift"),
            "time_shortened": dt + base("time_shortened"),
            "time_extended": dt + base("time_extended"), am: cmp_tol + base(am)}


def _engaged(ds, dt, shift_tol, cmp_tol):
    th = engagement_thresholds(ds, dt, shift_tol, cmp_tol)
    am = am_measure(ds)
    pos = ds["step_shift"] > th["step_shift"]
    tim = (ds["time_shortened"] > th["time_shortened"]) | (ds["time_extended"] > th["time_extended"])
    return pos, tim, ds[am] > th[am]


def strategy_used(ds: xr.Dataset, dt: float | None = None, shift_tol: float = SHIFT_TOL,
                  cmp_tol: float = AM_TOL) -> xr.DataArray:
    """The paper's strategy each rollout reached, coded as :data:`STRATEGY_CATEGORIES`
    (the highest applies):

    - 0 ZMP only: none of the below.
    - 1 landing position: the landing shifted (``step_shift`` > ``shift_tol`` = 1 mm), no
      step time changed and no angular momentum was requested.
    - 2 position + timing: a step time changed by more than one tick ``dt`` (s; default
      the sweep's dt; shortened or extended), with or without a shift (the controller
      changes the timing first and the position after it, Sec. III-C), no angular momentum.
    - 3 + angular momentum: the request (``am_request`` > ``cmp_tol`` = 5 mm of CMP
      offset; :func:`am_measure`), whatever the shift and timing.
    - 4 fall detected: the detector fired (whether the robot then fell or, with the fall
      motion off, recovered).
    - 5 fell (not detected): the robot fell and the detector never fired -- a miss, which
      is not one of the controller's strategies.

    -1: diverged. Each threshold applies above the largest value among the sweep's
    unpushed cells (size 0; :func:`unpushed_baseline`; 0 for the LIPM, a few mm of request
    on the full body): :func:`engagement_thresholds` gives the values used."""
    pos, tim, am = _engaged(ds, dt, shift_tol, cmp_tol)
    cat = xr.zeros_like(ds["margin"], dtype=np.int8)
    cat = xr.where(pos, 1, cat)
    cat = xr.where(tim, 2, cat)
    cat = xr.where(am, 3, cat)
    det = ds["detected"].astype(bool)
    cat = xr.where(det, 4, cat)
    cat = xr.where(ds["fell"].astype(bool) & ~det, 5, cat)
    cat = xr.where(ds["diverged"].astype(bool), -1, cat).astype(np.int8)
    cat.name = "strategy"
    cat.attrs = {"flag_values": list(range(len(STRATEGY_CATEGORIES))),
                 "flag_meanings": " | ".join(STRATEGY_CATEGORIES)}
    return cat


def thresholds_note(ds: xr.Dataset, dt: float | None = None, sep: str = ", ") -> str:
    """The thresholds of :func:`strategy_used` in words, for figures, e.g. 'thresholds
    above the unpushed cells' largest value: landing shift > 1.0 mm, step time change >
    5 ms, AM request > 6.3 mm' (``sep`` between the items, e.g. a newline)."""
    th = engagement_thresholds(ds, dt)
    am = am_measure(ds)
    ts, te = 1e3 * th["time_shortened"], 1e3 * th["time_extended"]
    tim = (f"{ts:.0f} ms" if round(ts) == round(te)
           else f"{ts:.0f} ms (shortened) / {te:.0f} ms (extended)")
    size = size_dim(ds)
    head = ("thresholds above the unpushed cells' largest value" if size is not None
            and np.any(ds[size].values == 0) else "thresholds (no unpushed cells to take "
            "as the baseline)")
    items = [f"landing shift > {1e3 * th['step_shift']:.1f} mm",
             f"step time change > {tim}",
             f"{'AM request' if am == 'am_request' else 'CMP offset'} > {1e3 * th[am]:.1f} mm"]
    return f"{head}:{' ' if sep == ', ' else sep}{sep.join(items)}"


#: Labels of :func:`strategy_combination` codes 0-8.
COMBINATIONS = ("ZMP only", "position", "timing", "position + timing", "AM",
                "position + AM", "timing + AM", "position + timing + AM", "fall detected")


def strategy_combination(ds: xr.Dataset, dt: float | None = None, shift_tol: float = SHIFT_TOL,
                         cmp_tol: float = AM_TOL) -> xr.DataArray:
    """Which strategies engaged together (thresholds as :func:`strategy_used`):
    bit 0 step position, bit 1 step timing, bit 2 angular momentum (AM); 8 fall
    detected; -1 diverged. Labels: :data:`COMBINATIONS`."""
    pos, tim, am = _engaged(ds, dt, shift_tol, cmp_tol)
    code = pos.astype(np.int8) + 2 * tim.astype(np.int8) + 4 * am.astype(np.int8)
    code = xr.where(ds["detected"].astype(bool), 8, code)
    code = xr.where(ds["diverged"].astype(bool), -1, code).astype(np.int8)
    code.name = "strategy_combination"
    return code


def outcome(ds: xr.Dataset) -> xr.DataArray:
    """Outcome codes (:data:`OUTCOMES`): 0 recovered, 1 recovered but a fall was detected,
    2 fell and detected, 3 fell undetected, 4 the fall motion completed (full body: a
    detection, then a controlled crouch into the fall posture, ``fall_motion_completed``);
    -1 diverged."""
    fell = ds["fell"].astype(bool)
    det = ds["detected"].astype(bool)
    code = xr.where(fell, xr.where(det, 2, 3), xr.where(det, 1, 0))
    if "fall_motion_completed" in ds:
        code = xr.where(ds["fall_motion_completed"].astype(bool), 4, code)
    code = xr.where(ds["diverged"].astype(bool), -1, code).astype(np.int8)
    code.name = "outcome"
    return code
