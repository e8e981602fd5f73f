"""The grid of a spec's axes: dimensions, coordinates and the batched inputs
(ControllerParams, Push) of any set of flat cells."""

from __future__ import annotations

import dataclasses
import math
import warnings
from typing import TYPE_CHECKING

import numpy as np

from capjax.errors import ConfigError, ConfigWarning
from capjax.params import ControllerParams, Push
from capjax.paths import replace_path
from capjax.params import validate_pushes
from capjax.push import PUSH_DOCS, PUSH_SHAPES, area_factor
from capjax.sweep.axes import _CATEGORICAL, _SIZE_KEYS, STRATEGY_SETS, Axis, _base, push_axis

if TYPE_CHECKING:
    from capjax.sweep.spec import SweepSpec

# ---- grid of cells ------------------------------------------------------------------------

class Grid:
    """The cells of a set of axes: dimensions (random axes joined into ``sample``), shape,
    coordinates, and the batched inputs of any subset of (flat, C-order) cells."""

    def __init__(self, spec: SweepSpec, axes: tuple[Axis, ...], over: str | None = None):
        self.spec, self.axes, self.over = spec, axes, over
        dims, sizes, self.dim_axes = [], [], []
        for a in axes:
            if a.random:
                if "sample" not in dims:
                    dims.append("sample")
                    sizes.append(len(a))
                    self.dim_axes.append([])
                self.dim_axes[dims.index("sample")].append(a)
            else:
                dims.append(a.name)
                sizes.append(len(a))
                self.dim_axes.append([a])
        self.dims, self.shape = tuple(dims), tuple(sizes)
        self.n_cells = math.prod(self.shape)  # exact (np.prod wraps around past 2^63)
        self.n_pushes = spec.n_pushes
        self.tables = tuple(spec.pushes) or (spec.push,)
        where = "axes" if over is None else "boundary.axes"
        self._where = where
        names: list[set] = [set() for _ in range(self.n_pushes)]
        for a in axes:
            pa = push_axis(a.name) if a.kind == "push" else None
            if pa is None:
                continue
            if pa[0] >= self.n_pushes:
                raise ConfigError(
                    f"{where}.{a.name}: the spec has {self.n_pushes} push"
                    f"{'es' if self.n_pushes > 1 else ''} ([push]"
                    + "".join(f", [push.{k}]" for k in range(2, self.n_pushes + 1))
                    + f"): add a [push.{pa[0] + 1}] table for a push {pa[0] + 1}")
            names[pa[0]].add(pa[1])
        #: per push: (size keys as given, the size key, "onset" or "phase")
        self.plans = tuple(self._plan(k, names[k], over if k == 0 else None)
                           for k in range(self.n_pushes))
        self.size_keys, self.size_key, self.timing = self.plans[0]
        #: per push: whether it has a point (a [push] key or an axis): a Push.point leaf
        self.has_point = tuple("point" in names[k] or "point" in self.tables[k]
                               for k in range(self.n_pushes))
        self._point_names = None

    @property
    def push_layout(self) -> tuple[bool, ...]:
        """One bool per push: whether it has a point (:class:`Runner`'s ``push_layout``)."""
        return self.has_point

    @staticmethod
    def _prefix(k: int) -> str:
        """The spec name prefix of push ``k`` (from 0): "" for the first, "push.2." ..."""
        return "" if k == 0 else f"push.{k + 1}."

    def _plan(self, k: int, names: set, over):
        """(size keys, size key, timing) of push ``k`` from its axes and its table."""
        push, where, pre = self.tables[k], self._where, self._prefix(k)
        tab = pre or "push."  # (the table's keys: push.KEY, push.2.KEY, ...)
        src = {key: (f"{where}.{pre}{key}" if key in names else "boundary.over" if key == over
                     else f"{tab}{key}") for key in _SIZE_KEYS
               if key in names or key in push or key == over}
        if not {"magnitude", "impulse"} & set(src):
            if k == 0:
                raise ConfigError(
                    "the push size needs a 'magnitude' (peak force) or an 'impulse' axis or "
                    "push.magnitude / push.impulse (with push.duration or a 'duration' axis, "
                    f"default 0.1 s), got {list(src.values()) or 'none'}")
            raise ConfigError(
                f"push {k + 1}'s size needs {tab}magnitude (peak force) or {tab}impulse in "
                f"[push.{k + 1}] or a '{pre}magnitude' / '{pre}impulse' axis (with "
                f"{tab}duration, default 0.1 s), got {list(src.values()) or 'none'}")
        if len(src) == 3:
            raise ConfigError(
                f"the push{'' if k == 0 else f' {k + 1}'} is over-determined: "
                f"{', '.join(src.values())} are all given; give two of magnitude (peak), "
                "impulse and duration: the third follows from the push shape")
        # the push size as given: ("magnitude", "impulse") derives the duration, else the
        # size key's partner is the duration (given or 0.1 s)
        size_keys = tuple(key for key in ("magnitude", "impulse") if key in src)
        size_key = over if over is not None else size_keys[-1]
        phase_axes = names & {"phase", "support", "step"}
        if "onset" in names:
            if "phase" in push:
                raise ConfigError(f"{tab}phase conflicts with the '{pre}onset' axis")
            timing = "onset"
        elif phase_axes:
            if "onset" in push:
                raise ConfigError(f"{tab}onset conflicts with the axes "
                                  f"{sorted(pre + n for n in phase_axes)}")
            timing = "phase"
        else:
            timing = "onset" if "onset" in push else "phase"
        return size_keys, size_key, timing

    def point_names(self) -> tuple[str, ...]:
        """The robot's push point names (its spec's [push_points]; read once)."""
        if self._point_names is None:
            from capjax.robots import push_point_names
            self._point_names = push_point_names(self.spec.robot)
        return self._point_names

    def _point_index(self, k: int, names: np.ndarray) -> np.ndarray:
        allowed = self.point_names()
        bad = [v for v in dict.fromkeys(names.tolist()) if v not in allowed]
        if bad:
            pre = self._prefix(k)
            src = (f"{self._where}.{pre}point" if any(a.name == pre + "point" for a in self.axes)
                   else f"{pre or 'push.'}point")
            raise ConfigError(f"{src}: {bad[0]!r} is not a push point of robot "
                              f"{self.spec.robot!r}: allowed points are "
                              f"{', '.join(map(repr, allowed))} (its [push_points])")
        return np.array([allowed.index(v) for v in names], float)

    # per-dimension index -> values of each axis, for flat cells
    def _values(self, cells: np.ndarray) -> dict[str, np.ndarray]:
        idx = np.unravel_index(cells, self.shape) if self.shape else ()
        out = {}
        for d, axes in enumerate(self.dim_axes):
            for a in axes:
                out[a.name] = a.take(idx[d])
        return out

    def _push_value(self, vals, key, default, n, k: int = 0):
        """Push ``k``'s setting ``key`` for ``n`` cells: its axis, its table, ``default``."""
        name = self._prefix(k) + key
        if name in vals:
            return vals[name]
        return np.full(n, self.tables[k].get(key, default))

    def inputs(self, cells: np.ndarray, size: np.ndarray | None = None):
        """Host-side batched inputs for ``cells``: (ControllerParams, Push) with NumPy
        float64 leaves of shape (len(cells),). ``size``: the impulse/magnitude to use
        (boundary mode), else from the axes/push table."""
        cells = np.asarray(cells, dtype=np.int64)
        return self._inputs_of(self._values(cells), len(cells), size)

    def _inputs_of(self, vals: dict[str, np.ndarray], n: int, size: np.ndarray | None = None):
        """:meth:`inputs` of ``n`` cells whose axis values are ``vals`` (name -> (n,)).
        The push: a Push, or with [push.2] ... a tuple of them (one per push)."""
        spec = self.spec
        pushes = tuple(self._push_of(k, vals, n, size if k == 0 else None)
                       for k in range(self.n_pushes))
        push = pushes[0] if self.n_pushes == 1 else pushes
        params = _broadcast_params(spec.params, n)
        for a in self.axes:
            if a.kind == "param":
                params = replace_path(params, a.name, vals[a.name].astype(float))
            elif a.kind == "strategy":
                sets = vals[a.name]
                table = np.array([STRATEGY_SETS[s] for s in sets], float).reshape(n, 4)
                strat = dataclasses.replace(
                    params.strategies, step_position=table[:, 0], step_timing=table[:, 1],
                    angular_momentum=table[:, 2], fall_detection=table[:, 3])
                params = dataclasses.replace(params, strategies=strat)
        return params, push

    def _push_of(self, k: int, vals: dict[str, np.ndarray], n: int, size=None) -> Push:
        """Push ``k`` (from 0) of ``n`` cells: host-side float64 leaves of shape (n,)."""
        spec, gait = self.spec, self.spec.gait
        size_keys, size_key, timing = self.plans[k]
        get = lambda key, default: self._push_value(vals, key, default, n, k)
        shape = get("shape", "constant")
        shape = np.array([PUSH_SHAPES[v] for v in shape], float).reshape(n)
        ramp = get("ramp", 0.25).astype(float)
        if size is None:
            size = get(size_key, 0.0).astype(float)
        size = np.asarray(size, float)
        factor = area_factor(shape, ramp)
        if len(size_keys) == 2:  # peak and impulse given: the duration follows
            other = [key for key in size_keys if key != size_key][0]
            rest = get(other, 0.0).astype(float)
            magnitude, impulse = (size, rest) if size_key == "magnitude" else (rest, size)
            with np.errstate(divide="ignore", invalid="ignore"):
                duration = np.where(impulse > 0, impulse / (magnitude * factor), 0.0)
            if not np.all(np.isfinite(duration)):
                i = int(np.argmin(np.isfinite(duration)))
                which = "" if k == 0 else f" (push {k + 1})"
                raise ConfigError(
                    f"a peak force (magnitude) of {magnitude[i]:g} N cannot give an impulse of "
                    f"{impulse[i]:g} N s{which}: with magnitude and impulse given, magnitude "
                    f"must be > 0 wherever the impulse is")
        else:
            duration = get("duration", 0.1).astype(float)
            if size_key == "impulse":
                with np.errstate(divide="ignore", invalid="ignore"):
                    magnitude = np.where(size > 0, size / (duration * factor), 0.0)
            else:
                magnitude = size
        direction = np.deg2rad(get("direction", 0.0).astype(float))
        if timing == "onset":
            onset = get("onset", 1.0).astype(float)
        else:
            phase = get("phase", 0.5).astype(float)
            support = get("support", "right")
            step = get("step", 0).astype(np.int64)
            j = 2 * step + (support == "left").astype(np.int64)
            onset = (spec.config.standing_time + j * float(gait.step_time)
                     + phase * float(gait.t_ss))
        height = get("height", 1.0).astype(float)
        point = self._point_index(k, get("point", "")) if self.has_point[k] else None
        return Push(magnitude=magnitude, direction=direction, onset=onset,
                    duration=duration, height=height, shape=shape, ramp=ramp, point=point)

    def errors(self, cells: np.ndarray):

        """Host-side batched (ModelError, SensorNoise) of ``cells`` (the spec's [model] and
        [sensing] tables, then the ``model.*`` / ``sensing.*`` axes)."""
        cells = np.asarray(cells, dtype=np.int64)
        return self._errors_of(self._values(cells), len(cells))

    def _errors_of(self, vals: dict[str, np.ndarray], n: int):
        from capjax.perturb import ModelError, SensorNoise
        out = []
        for kind, base in (("model", self.spec.model or ModelError()),
                           ("sensing", self.spec.sensing or SensorNoise())):
            b = _broadcast_params(base, n)
            b = b.replace(**{a.name.split(".", 1)[1]: vals[a.name].astype(float)
                             for a in self.axes if a.kind == kind})
            out.append(b)
        return tuple(out)

    def validate(self, block: int = 65536) -> None:
        """Check every cell's push and parameters (ConfigError naming the field).

        Up to ``block`` cells every cell is built and checked. A larger grid is checked at
        its corners (the lowest and highest value of every numeric axis, every value of a
        categorical one), without building its cells: every constraint is a bound on one
        value or an order between two (``t_min <= t_max``, the peak, impulse or
        duration that follows from the other two and the shape), the onset from phase, support and step), each monotone in every axis,
        so a corner breaks it whenever any cell does.
        """
        self._check_timing()
        if self.n_cells <= block:
            vals, n = self._values(np.arange(self.n_cells)), self.n_cells
        else:
            vals, n = self._corners()
        params, push = self._inputs_of(vals, n, None if self.over is None else
                                       np.full(n, self.spec.boundary.high))
        validate_pushes(push)
        params.validate(self.spec.gait)
        for e in self._errors_of(vals, n):
            e.validate()

    def _corners(self) -> tuple[dict[str, np.ndarray], int]:
        cands = []
        for a in self.axes:
            if _base(a.name) in _CATEGORICAL:
                cands.append(np.array(a.values, dtype=object))
            else:
                lo, hi = a.bounds
                cands.append(np.array(sorted({lo, hi}),
                                      dtype=np.int64 if _base(a.name) == "step" else np.float64))
        shape = [len(c) for c in cands]
        n = math.prod(shape)
        idx = np.unravel_index(np.arange(n), shape)
        return {a.name: c[i] for a, c, i in zip(self.axes, cands, idx)}, n

    def _highest(self, key: str, default, k: int = 0):
        """(highest value, its spec path) of push ``k``'s setting ``key`` over the grid."""
        name = self._prefix(k) + key
        for a in self.axes:
            if a.name == name:
                where = "boundary.axes" if self.over is not None else "axes"
                hi = ("left" if "left" in a.values else "right") if key == "support" \
                    else a.bounds[1]
                return hi, f"{where}.{name}"
        return self.tables[k].get(key, default), (f"push.{name}" if k == 0 else name)

    def _longest(self, k: int = 0) -> float:
        """The longest derived duration of push ``k`` (peak and impulse given), from the
        corners of the grid (it is monotone in every axis)."""
        vals, n = self._corners()
        size = None if self.over is None or k else np.full(n, self.spec.boundary.high)
        return float(np.max(self._push_of(k, vals, n, size).duration))

    def _check_timing(self) -> None:
        """Every push's latest onset is before the rollout ends (else no cell is pushed:
        each would be "recovered"); a push cut short by the end is warned about."""
        for k in range(self.n_pushes):
            self._check_push_timing(k)

    def _check_push_timing(self, k: int) -> None:
        cfg, gait = self.spec.config, self.spec.gait
        end = float(cfg.duration)
        size_keys, _, timing = self.plans[k]
        which = "push" if k == 0 else f"push {k + 1}"
        if timing == "onset":
            onset, src = self._highest("onset", 1.0, k)
            how = f"{src} = {onset:g} s"
        else:
            phase, p_src = self._highest("phase", 0.5, k)
            step, s_src = self._highest("step", 0, k)
            side, side_src = self._highest("support", "right", k)
            j = 2 * int(step) + (side == "left")
            onset = (float(cfg.standing_time) + j * float(gait.step_time)
                     + float(phase) * float(gait.t_ss))
            how = (f"simulation.standing_time {float(cfg.standing_time):g} s + (2 x {s_src} "
                   f"{int(step)} + {int(side == 'left')} for {side_src} {side!r}) x "
                   f"gait.step_time {float(gait.step_time):g} s + {p_src} {float(phase):g} x "
                   f"single support {float(gait.t_ss):g} s")
        if not onset < end:
            raise ConfigError(
                f"{which} onset {onset:g} s ({how}) is not before the end of the rollout "
                f"(simulation.duration = {end:g} s): a push must start before the rollout ends "
                f"(lengthen simulation.duration or push earlier)")
        if len(size_keys) == 2:  # the duration follows from peak and impulse
            dur = self._longest(k)
            d_src = "the duration impulse / (magnitude x the shape's area factor)"
        else:
            dur, d_src = self._highest("duration", 0.1, k)
        if onset + float(dur) > end + 1e-9:
            warnings.warn(f"the {which} ({d_src} = {float(dur):g} s from onset {onset:g} s) "
                          f"ends after the rollout (simulation.duration = {end:g} s): its "
                          f"impulse is cut short", ConfigWarning, stacklevel=5)

    def coords(self) -> dict[str, tuple]:
        """xarray coordinates: name -> (dims, values, attrs)."""
        out = {}
        for d, axes in zip(self.dims, self.dim_axes):
            for a in axes:
                pa = push_axis(a.name) if a.kind == "push" else None
                doc = a.name if pa is None else PUSH_DOCS[pa[1]] + (
                    f" (push {pa[0] + 1})" if pa[0] else "")
                attrs = {"units": a.units, "long_name": doc}
                if a.random:
                    from capjax.sweep.axes import SAMPLINGS
                    attrs["sampling"] = SAMPLINGS[a.sampling]
                out[a.name] = (d, a.array, attrs)
            if d == "sample":
                out["sample"] = ("sample", np.arange(self.shape[self.dims.index("sample")]),
                                 {"long_name": "random sample index"})
        return out


def _broadcast_params(params: ControllerParams, n: int) -> ControllerParams:
    import jax
    return jax.tree_util.tree_map(lambda x: np.full(n, float(x)), params)
