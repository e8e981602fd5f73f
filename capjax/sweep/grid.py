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
from capjax.push import PUSH_DOCS, PUSH_SHAPES, area_factor
from capjax.sweep.axes import _CATEGORICAL, _SIZE_KEYS, STRATEGY_SETS, Axis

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
        names = {a.name for a in axes}
        push = spec.push
        where = "axes" if over is None else "boundary.axes"
        src = {k: (f"{where}.{k}" if k in names else "boundary.over" if k == over else
                   f"push.{k}") for k in _SIZE_KEYS
               if k in names or k in push or k == over}
        if not {"magnitude", "impulse"} & set(src):
            raise ConfigError(
                "the push size needs a 'magnitude' (peak force) or an 'impulse' axis or "
                "push.magnitude / push.impulse (with push.duration or a 'duration' axis, "
                f"default 0.1 s), got {list(src.values()) or 'none'}")
        if len(src) == 3:
            raise ConfigError(
                f"the push is over-determined: {', '.join(src.values())} are all given; give "
                "two of magnitude (peak), impulse and duration: the third follows from the "
                "push shape")
        #: the push size as given: ("magnitude", "impulse") derives the duration, else
        #: the size key's partner is the duration (given or 0.1 s)
        self.size_keys = tuple(k for k in ("magnitude", "impulse") if k in src)
        self.size_key = over if over is not None else self.size_keys[-1]
        phase_axes = names & {"phase", "support", "step"}
        if "onset" in names:
            if "phase" in push:
                raise ConfigError("push.phase conflicts with the 'onset' axis")
            self.timing = "onset"
        elif phase_axes:
            if "onset" in push:
                raise ConfigError(f"push.onset conflicts with the axes {sorted(phase_axes)}")
            self.timing = "phase"
        else:
            self.timing = "onset" if "onset" in push else "phase"

    # per-dimension index -> values of each axis, for flat cells
    def _values(self, cells: np.ndarray) -> dict[str, np.ndarray]:
        idx = np.unravel_index(cells, self.shape) if self.shape else ()
        out = {}
        for d, axes in enumerate(self.dim_axes):
            for a in axes:
                out[a.name] = a.take(idx[d])
        return out

    def _push_value(self, vals, key, default, n):
        if key in vals:
            return vals[key]
        return np.full(n, self.spec.push.get(key, default))

    def inputs(self, cells: np.ndarray, size: np.ndarray | None = None):
        """Host-side batched inputs for ``cells``: (ControllerParams, Push) with NumPy
        float64 leaves of shape (len(cells),). ``size``: the impulse/magnitude to use
        (boundary mode), else from the axes/push table."""
        cells = np.asarray(cells, dtype=np.int64)
        return self._inputs_of(self._values(cells), len(cells), size)

    def _inputs_of(self, vals: dict[str, np.ndarray], n: int, size: np.ndarray | None = None):
        """:meth:`inputs` of ``n`` cells whose axis values are ``vals`` (name -> (n,))."""
        spec, gait = self.spec, self.spec.gait
        shape = self._push_value(vals, "shape", "constant", n)
        shape = np.array([PUSH_SHAPES[v] for v in shape], float).reshape(n)
        ramp = self._push_value(vals, "ramp", 0.25, n).astype(float)
        if size is None:
            size = self._push_value(vals, self.size_key, 0.0, n).astype(float)
        size = np.asarray(size, float)
        factor = area_factor(shape, ramp)
        if len(self.size_keys) == 2:  # peak and impulse given: the duration follows
            other = [k for k in self.size_keys if k != self.size_key][0]
            rest = self._push_value(vals, other, 0.0, n).astype(float)
            magnitude, impulse = (size, rest) if self.size_key == "magnitude" else (rest, size)
            with np.errstate(divide="ignore", invalid="ignore"):
                duration = np.where(impulse > 0, impulse / (magnitude * factor), 0.0)
            if not np.all(np.isfinite(duration)):
                i = int(np.argmin(np.isfinite(duration)))
                raise ConfigError(
                    f"a peak force (magnitude) of {magnitude[i]:g} N cannot give an impulse of "
                    f"{impulse[i]:g} N s: with magnitude and impulse given, magnitude must "
                    f"be > 0 wherever the impulse is")
        else:
            duration = self._push_value(vals, "duration", 0.1, n).astype(float)
            if self.size_key == "impulse":
                with np.errstate(divide="ignore", invalid="ignore"):
                    magnitude = np.where(size > 0, size / (duration * factor), 0.0)
            else:
                magnitude = size
        direction = np.deg2rad(self._push_value(vals, "direction", 0.0, n).astype(float))
        if self.timing == "onset":
            onset = self._push_value(vals, "onset", 1.0, n).astype(float)
        else:
            phase = self._push_value(vals, "phase", 0.5, n).astype(float)
            support = self._push_value(vals, "support", "right", n)
            step = self._push_value(vals, "step", 0, n).astype(np.int64)
            k = 2 * step + (support == "left").astype(np.int64)
            onset = (spec.config.standing_time + k * float(gait.step_time)
                     + phase * float(gait.t_ss))
        height = self._push_value(vals, "height", 1.0, n).astype(float)
        push = Push(magnitude=magnitude, direction=direction, onset=onset,
                    duration=duration, height=height, shape=shape, ramp=ramp)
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
        push.validate()
        params.validate(self.spec.gait)
        for e in self._errors_of(vals, n):
            e.validate()

    def _corners(self) -> tuple[dict[str, np.ndarray], int]:
        cands = []
        for a in self.axes:
            if a.name in _CATEGORICAL:
                cands.append(np.array(a.values, dtype=object))
            else:
                lo, hi = a.bounds
                cands.append(np.array(sorted({lo, hi}),
                                      dtype=np.int64 if a.name == "step" else np.float64))
        shape = [len(c) for c in cands]
        n = math.prod(shape)
        idx = np.unravel_index(np.arange(n), shape)
        return {a.name: c[i] for a, c, i in zip(self.axes, cands, idx)}, n

    def _highest(self, key: str, default):
        """(highest value, its spec path) of push setting ``key`` over the grid."""
        for a in self.axes:
            if a.name == key:
                where = "boundary.axes" if self.over is not None else "axes"
                hi = ("left" if "left" in a.values else "right") if key == "support" \
                    else a.bounds[1]
                return hi, f"{where}.{key}"
        return self.spec.push.get(key, default), f"push.{key}"

    def _longest(self) -> float:
        """The longest derived push duration (peak and impulse given), from the corners
        of the grid (it is monotone in every axis)."""
        vals, n = self._corners()
        size = None if self.over is None else np.full(n, self.spec.boundary.high)
        _, push = self._inputs_of(vals, n, size)
        return float(np.max(push.duration))

    def _check_timing(self) -> None:
        """The latest push starts before the rollout ends (else no cell is pushed: each
        would be "recovered"); a push cut short by the end is warned about."""
        cfg, gait = self.spec.config, self.spec.gait
        end = float(cfg.duration)
        if self.timing == "onset":
            onset, src = self._highest("onset", 1.0)
            how = f"{src} = {onset:g} s"
        else:
            phase, p_src = self._highest("phase", 0.5)
            step, s_src = self._highest("step", 0)
            side, side_src = self._highest("support", "right")
            k = 2 * int(step) + (side == "left")
            onset = (float(cfg.standing_time) + k * float(gait.step_time)
                     + float(phase) * float(gait.t_ss))
            how = (f"simulation.standing_time {float(cfg.standing_time):g} s + (2 x {s_src} "
                   f"{int(step)} + {int(side == 'left')} for {side_src} {side!r}) x "
                   f"gait.step_time {float(gait.step_time):g} s + {p_src} {float(phase):g} x "
                   f"single support {float(gait.t_ss):g} s")
        if not onset < end:
            raise ConfigError(
                f"push onset {onset:g} s ({how}) is not before the end of the rollout "
                f"(simulation.duration = {end:g} s): a push must start before the rollout ends "
                f"(lengthen simulation.duration or push earlier)")
        if len(self.size_keys) == 2:  # the duration follows from peak and impulse
            dur = self._longest()
            d_src = "the duration impulse / (magnitude x the shape's area factor)"
        else:
            dur, d_src = self._highest("duration", 0.1)
        if onset + float(dur) > end + 1e-9:
            warnings.warn(f"the push ({d_src} = {float(dur):g} s from onset {onset:g} s) ends "
                          f"after the rollout (simulation.duration = {end:g} s): its impulse "
                          f"is cut short", ConfigWarning, stacklevel=4)

    def coords(self) -> dict[str, tuple]:
        """xarray coordinates: name -> (dims, values, attrs)."""
        out = {}
        for d, axes in zip(self.dims, self.dim_axes):
            for a in axes:
                attrs = {"units": a.units, "long_name": PUSH_DOCS.get(a.name, a.name)}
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
