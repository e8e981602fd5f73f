"""Sweep axes: the vocabulary (push axes, strategy sets, parameter paths), :class:`Axis`,
and the parsing and range checks of an ``[axes]`` table."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from capjax.errors import ConfigError
from capjax.params import ControllerParams, Strategies
from capjax.perturb import MODEL_UNITS, NOISE_UNITS
from capjax.paths import leaf_paths
from capjax.push import PUSH_AXES, PUSH_SHAPES
from capjax.sweep._checks import _fmt_allowed, _num

# ---- vocabulary ---------------------------------------------------------------------------

#: Axes whose values are names, not numbers.
_CATEGORICAL = ("support", "strategy_set", "shape", "point")


def push_axis(name: str) -> tuple[int, str] | None:
    """(push index from 0, setting) of a push axis: ``magnitude`` -> (0, "magnitude"),
    the second push's ``push.2.magnitude`` -> (1, "magnitude"); None for other axes.
    ConfigError for a ``push.N.KEY`` name that is not one."""
    if name in PUSH_AXES:
        return 0, name
    parts = name.split(".")
    if parts[0] != "push":
        return None
    if len(parts) != 3 or not parts[1].isdigit() or parts[2] not in PUSH_AXES:
        raise ConfigError(f"axis {name!r}: the axes of the second and later pushes are "
                          f"push.N.KEY with N = 2, 3, ... (the [push.N] table) and KEY one of "
                          f"{_fmt_allowed(PUSH_AXES)}, e.g. 'push.2.magnitude'")
    k = int(parts[1])
    if k < 2:
        raise ConfigError(f"axis {name!r}: the first push's axes are the plain names "
                          f"({parts[2]!r}); push.N.{parts[2]} is for the N-th push, N >= 2")
    return k - 1, parts[2]


def _base(name: str) -> str:
    """A push axis's setting (``push.2.step`` -> ``step``), other axes' own name."""
    pa = push_axis(name) if name.startswith("push.") else None
    return name if pa is None else pa[1]

#: Cumulative ablation sets: name -> (step_position, step_timing, angular_momentum,
#: fall_detection). ``fall_mode`` keeps the base value.
STRATEGY_SETS: dict[str, tuple[float, float, float, float]] = {
    "zmp": (0.0, 0.0, 0.0, 0.0),
    "position": (1.0, 0.0, 0.0, 0.0),
    "timing": (1.0, 1.0, 0.0, 0.0),
    "momentum": (1.0, 1.0, 1.0, 0.0),
    "full": (1.0, 1.0, 1.0, 1.0),
}
STRATEGY_LABELS = {
    "zmp": "ZMP only", "position": "ZMP + step position",
    "timing": "ZMP + position + timing", "momentum": "ZMP + position + timing + AM",
    "full": "full (+ fall detection)",
}


_PARAM_UNITS = {
    "mass": "kg", "com_height": "m", "t_min": "s", "t_mgn": "s", "t_max": "s",
    "theta_lim": "rad", "am_inertia": "kg m^2", "cmp_limit": "m", "am_return": "rad/s",
    "fall_arm_ratio": "1",
    "detect_time": "s", "am_request_time": "s", "sole": "m", "stride_limits": "m", "strategies": "1",
}


def param_paths() -> tuple[str, ...]:
    """Dotted paths of every float leaf of :class:`ControllerParams` (sweepable)."""
    return leaf_paths(ControllerParams())


def param_units(path: str) -> str:
    return _PARAM_UNITS.get(path.split(".")[0], "")


def strategies_for(name: str, base: Strategies | None = None) -> Strategies:
    """The :class:`Strategies` of an ablation set (``fall_mode`` from ``base``)."""
    if name not in STRATEGY_SETS:
        raise ConfigError(f"strategy_set {name!r} is unknown: allowed values are "
                          f"{_fmt_allowed(STRATEGY_SETS)}")
    base = base or Strategies()
    sp, st, am, fd = STRATEGY_SETS[name]
    return dataclasses.replace(base, step_position=sp, step_timing=st, angular_momentum=am,
                               fall_detection=fd)


# ---- axes ---------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True, eq=False)
class Axis:
    """One sweep axis. ``values`` are in spec-file units (deg for direction).

    kind: "push", "param" or "strategy". random: a design axis (drawn, or given point by
    point as ``{samples = [...]}``), joining the ``sample`` dimension. An axis given as
    ``{start, stop, num}`` or ``{random, num}`` is lazy: its size and bounds are known at
    once, its values are computed only where cells need them (so a spec of 10^9 cells can
    be checked and refused without building them).
    """

    name: str
    values_: tuple | None  # explicit values; None: generated from ``span``/``draw``
    kind: str
    units: str
    random: bool = False
    span: tuple | None = None  # (start, stop, num): inclusive linspace, rounded to 12 decimals
    draw: tuple | None = None  # (low, high, num, PCG64 state): uniform draws
    sampling: str = "uniform"  # random axes: "uniform", "sobol" or "lhs" (joint, in values_)

    def __len__(self) -> int:
        if self.values_ is not None:
            return len(self.values_)
        return int((self.span or self.draw)[2])

    @property
    def bounds(self) -> tuple:
        """(lowest, highest) value without computing the values (random: the declared
        ``low``/``high``, which every draw lies within)."""
        if self.span is not None:
            return tuple(sorted(self.span[:2]))
        if self.draw is not None:
            return self.draw[0], self.draw[1]
        return min(self.values_), max(self.values_)

    @functools.cached_property
    def values(self) -> tuple:
        if self.values_ is not None:
            return self.values_
        return tuple(float(x) for x in self._numeric())

    def _numeric(self) -> np.ndarray:
        if self.span is not None:
            a, b, num = self.span
            return np.round(np.linspace(a, b, num), 12)
        low, high, num, state = self.draw
        g = np.random.Generator(np.random.PCG64())
        g.bit_generator.state = state
        return g.uniform(low, high, num)

    @property
    def array(self) -> np.ndarray:
        """The values as a new array (object for categorical axes)."""
        return self._array.copy()

    @functools.cached_property
    def _array(self) -> np.ndarray:  # built once: take() reads it for every chunk
        if _base(self.name) in _CATEGORICAL:
            return np.array(self.values, dtype=object)
        if _base(self.name) == "step":
            return np.asarray(self.values, dtype=np.int64)
        if self.values_ is None:
            return self._numeric().astype(np.float64)
        return np.asarray(self.values, dtype=np.float64)

    def take(self, idx: np.ndarray) -> np.ndarray:
        """Values at indices ``idx``; a range axis computes them without the rest (the
        same numbers as ``array[idx]``: numpy's linspace is ``i * step + start``, the last
        exactly ``stop``)."""
        if self.span is not None and self.span[2] > 1:
            a, b, num = self.span
            i = np.asarray(idx, np.int64)
            v = np.where(i == num - 1, b, i.astype(np.float64) * ((b - a) / (num - 1)) + a)
            return np.round(v, 12)
        return self._array[idx]



#: Axes of the simulated robot's and its sensors' errors (full-body plant only):
#: ``model.<ModelError field>``, ``sensing.<SensorNoise field>`` (capjax.perturb).
ERROR_AXES = {**{f"model.{k}": ("model", u) for k, u in MODEL_UNITS.items()},
              **{f"sensing.{k}": ("sensing", u) for k, u in NOISE_UNITS.items()}}


def _axis_kind(name: str) -> tuple[str, str]:
    pa = push_axis(name)
    if pa is not None:
        return "push", PUSH_AXES[pa[1]]
    if name in ERROR_AXES:
        return ERROR_AXES[name]
    if name == "strategy_set":
        return "strategy", ""
    if name in param_paths():
        return "param", param_units(name)
    raise ConfigError(
        f"unknown axis {name!r}: allowed axes are the push axes {_fmt_allowed(PUSH_AXES)} "
        f"(push.N.KEY for the N-th push of a [push.N] table), "
        f"'strategy_set', the ControllerParams leaves {_fmt_allowed(param_paths())}, and "
        f"the robot's errors {_fmt_allowed(ERROR_AXES)}")


def _parse_axis(name: str, d: Any, rng: np.random.Generator, where: str) -> Axis:
    kind, units = _axis_kind(name)
    w = f"{where}.{name}"
    full, name = name, _base(name)  # (the checks below are those of the push setting)
    if not isinstance(d, Mapping):
        if isinstance(d, (list, tuple)):
            d = {"values": list(d)}
        else:
            raise ConfigError(f"{w} = {d!r} must be a table: {{values = [...]}}, "
                              f"{{start, stop, num}} or {{random = {{low, high}}, num}}")
    keys = set(d)
    forms = {"values": {"values"}, "range": {"start", "stop", "num"},
             "random": {"random", "num"}, "samples": {"samples"}}
    form = next((f for f, k in forms.items() if keys == k), None)
    if form is None:
        raise ConfigError(f"{w} has keys {sorted(keys)}: expected exactly one of "
                          f"{{values}}, {{start, stop, num}}, {{random, num}} or {{samples}}")
    categorical = name in _CATEGORICAL
    if categorical and form != "values":
        raise ConfigError(f"{w}: a {name!r} axis takes {{values = [...]}} only")
    if form == "samples":
        # A design given point by point (zipped with the other sample axes into the
        # ``sample`` dimension, as random ones are): values may repeat.
        vals = d["samples"]
        if not isinstance(vals, (list, tuple)) or len(vals) == 0:
            raise ConfigError(f"{w}: empty design (samples = {vals!r}): need at least one value")
        if name == "step":
            raise ConfigError(f"{w}: a 'step' axis takes {{values = [...]}} (integers)")
        values = tuple(_num(f"{w}.samples[{i}]", v) for i, v in enumerate(vals))
        return Axis(full, values, kind, units, random=True, sampling="given")
    if form == "values":
        vals = d["values"]
        if not isinstance(vals, (list, tuple)) or len(vals) == 0:
            raise ConfigError(f"{w}: empty range (values = {vals!r}): need at least one value")
        if name == "support":
            for v in vals:
                if v not in ("right", "left"):
                    raise ConfigError(f"{w}: support {v!r} must be 'right' or 'left'")
            values = tuple(vals)
        elif name == "shape":
            for v in vals:
                _check_shape(f"{w}.values", v)
            values = tuple(vals)
        elif name == "point":  # (the robot's names: checked by the grid, which knows it)
            for v in vals:
                if not isinstance(v, str):
                    raise ConfigError(f"{w}: push point {v!r} must be a name (a string, one "
                                      f"of the robot's [push_points])")
            values = tuple(vals)
        elif name == "strategy_set":
            for v in vals:
                if v not in STRATEGY_SETS:
                    raise ConfigError(f"{w}: strategy_set {v!r} is unknown: allowed values are "
                                      f"{_fmt_allowed(STRATEGY_SETS)}")
            values = tuple(vals)
        else:
            values = tuple(_num(f"{w}.values[{i}]", v, integer=name == "step")
                           for i, v in enumerate(vals))
        if len(set(values)) != len(values):
            raise ConfigError(f"{w}: values repeat ({list(values)})")
        return Axis(full, values, kind, units)
    num = _num(f"{w}.num", d["num"], integer=True)
    if num < 1:
        raise ConfigError(f"{w}: empty range (num = {num}): need num >= 1")
    if name == "step":
        raise ConfigError(f"{w}: a 'step' axis takes {{values = [...]}} (integers)")
    if form == "range":
        a, b = _num(f"{w}.start", d["start"]), _num(f"{w}.stop", d["stop"])
        if num > 1 and a == b:
            raise ConfigError(f"{w}: empty range (start = stop = {a:g} with num = {num})")
        # rounded to 12 decimals so that e.g. 0.15 and 0.0 are exact coordinates (lazy:
        # see Axis)
        return Axis(full, None, kind, units, span=(a, b, num))
    r = d["random"]
    if not isinstance(r, Mapping) or not {"low", "high"} <= set(r) <= {"low", "high", "method"}:
        raise ConfigError(f"{w}.random must be a table {{low, high}} or {{low, high, method}}, "
                          f"got {r!r}")
    method = r.get("method", "uniform")
    drawn = {k: v for k, v in SAMPLINGS.items() if k != "given"}
    if method not in drawn:
        raise ConfigError(f"{w}.random.method = {method!r} is unknown: allowed methods are "
                          f"{_fmt_allowed(drawn)}")
    lo, hi = _num(f"{w}.random.low", r["low"]), _num(f"{w}.random.high", r["high"])
    if not hi > lo:
        raise ConfigError(f"{w}: empty range (random.low = {lo:g} >= random.high = {hi:g})")
    # lazy: keep the generator's state and skip the num draws (one 64-bit output each),
    # so the axes after this one draw what they would have drawn
    state = rng.bit_generator.state
    rng.bit_generator.advance(num)
    return Axis(full, None, kind, units, random=True, draw=(lo, hi, num, state),
                sampling=method)


#: How a random axis is drawn: independent uniform draws, or one joint quasi-random design
#: of all the random axes of a table (scipy.stats.qmc, scrambled with the spec's seed).
SAMPLINGS = {"uniform": "uniform random", "sobol": "scrambled Sobol sequence",
             "lhs": "Latin hypercube", "given": "given samples"}
#: Most samples of a quasi-random design (its points are built at once).
MAX_QMC_SAMPLES = 10_000_000


def _quasi_random(axes: tuple[Axis, ...], seed: int, where: str) -> tuple[Axis, ...]:
    """The random axes with a ``method`` other than uniform drawn as one joint design
    (each axis a column, scaled to its [low, high))."""
    # (given samples are a design of their own: they zip with any)
    drawn = [a for a in axes if a.random and a.sampling != "given"]
    qmc_axes = [a for a in drawn if a.sampling != "uniform"]
    if not qmc_axes:
        return axes
    methods = {a.sampling for a in drawn}
    if len(methods) > 1:
        raise ConfigError(f"[{where}]: the random axes share one 'sample' dimension and one "
                          f"design: give them the same random.method, got "
                          f"{ {a.name: a.sampling for a in drawn} }")
    num = len(qmc_axes[0])
    if num > MAX_QMC_SAMPLES:
        raise ConfigError(f"[{where}]: a {qmc_axes[0].sampling} design of {num} samples is "
                          f"more than {MAX_QMC_SAMPLES} (its points are built at once)")
    import warnings

    from scipy.stats import qmc
    d = len(qmc_axes)
    eng = (qmc.Sobol(d, scramble=True, seed=seed) if qmc_axes[0].sampling == "sobol"
           else qmc.LatinHypercube(d, seed=seed))
    with warnings.catch_warnings():  # (Sobol's balance wants 2^k points: said in the docs)
        warnings.simplefilter("ignore", UserWarning)
        u = eng.random(num)
    out, j = [], 0
    for a in axes:
        if a in qmc_axes:
            lo, hi = a.draw[:2]
            vals = tuple(float(x) for x in lo + (hi - lo) * u[:, j])
            out.append(dataclasses.replace(a, values_=vals, draw=None))
            j += 1
        else:
            out.append(a)
    return tuple(out)


def _parse_axes(table: Any, rng, where: str, seed: int = 0) -> tuple[Axis, ...]:
    if table is None:
        return ()
    if not isinstance(table, Mapping):
        raise ConfigError(f"[{where}] must be a table of axes")
    # (``model.mass_scale = {...}`` unquoted in TOML is a table ``model``: flattened)
    items = []
    for n, d in table.items():
        nested = n in ("model", "sensing") and isinstance(d, Mapping)
        if n == "push" and isinstance(d, Mapping):  # push.2.magnitude unquoted: two levels
            for k, sub in d.items():
                if not isinstance(sub, Mapping) or not k.isdigit():
                    raise ConfigError(f"[{where}].push.{k}: the later pushes' axes are "
                                      f"push.N.KEY = {{...}} (N = 2, 3, ...), e.g. "
                                      f"push.2.magnitude = {{values = [50, 100]}}")
                items += [(f"push.{k}.{kk}", v) for kk, v in sub.items()]
            continue
        items += [(f"{n}.{k}", v) for k, v in d.items()] if nested else [(n, d)]
    axes = tuple(_parse_axis(str(n), d, rng, where) for n, d in items)
    names = [a.name for a in axes]
    for a, b in (("onset", "phase"), ("onset", "support"), ("onset", "step")):
        for pre in sorted({n.rsplit(".", 1)[0] + "." if n.startswith("push.") else ""
                           for n in names if push_axis(n) is not None}):
            if pre + a in names and pre + b in names:
                raise ConfigError(f"[{where}]: axes {pre + a!r} and {pre + b!r} exclude "
                                  f"each other")
    if "strategy_set" in names and any(n.startswith("strategies.") for n in names):
        raise ConfigError(f"[{where}]: axis 'strategy_set' excludes 'strategies.*' axes")
    if "am_inertia" in names and any(n.startswith("am_inertia.") for n in names):
        raise ConfigError(f"[{where}]: axis 'am_inertia' excludes 'am_inertia.N' axes")
    nums = {a.name: len(a) for a in axes if a.random}
    if len(set(nums.values())) > 1:
        raise ConfigError(f"[{where}]: random and sample axes share one 'sample' dimension "
                          f"and must have the same num (or number of samples), got {nums}")
    axes = _quasi_random(axes, seed, where)
    for a in axes:
        _check_axis_range(a, where)
    return axes


#: Spec-file range of a push direction (deg): one turn either way. Beyond it a value is
#: almost surely radians or a typo (6000 deg is 16.7 turns).
DIRECTION_RANGE = (-360.0, 360.0)


def _check_axis_range(a: Axis, where: str) -> None:
    """Each push axis within its range, from its bounds (no values are built)."""
    if a.kind != "push" or _base(a.name) in _CATEGORICAL:
        return
    lo, hi = (float(x) for x in a.bounds)
    w = f"{where}.{a.name}"
    a = dataclasses.replace(a, name=_base(a.name))  # (the setting's checks, named as given)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ConfigError(f"{w}: values must be finite")
    checks = {"magnitude": (0, "N"), "impulse": (0, "N s"), "onset": (0, "s"),
              "height": (0, "m"), "step": (0, "")}
    if a.name in checks and lo < 0:
        u = f" {checks[a.name][1]}" if checks[a.name][1] else ""
        raise ConfigError(f"{w}: {lo:g}{u} is negative: {a.name} must be >= 0{u}")
    if a.name == "duration" and lo <= 0:
        raise ConfigError(f"{w}: {lo:g} s must be > 0 s (a push of no duration never happens)")
    if a.name == "ramp" and (lo <= 0 or hi > 0.5):
        bad = lo if lo <= 0 else hi
        raise ConfigError(f"{w}: {bad:g} must be in (0, 0.5] (the trapezoid's rise time as a "
                          f"fraction of the push duration; 0.5: a triangle)")
    if a.name == "phase" and (lo < 0 or hi > 1):
        bad = lo if lo < 0 else hi
        raise ConfigError(f"{w}: {bad:g} must be in [0, 1] (fraction of the single support)")
    if a.name == "direction" and (lo < DIRECTION_RANGE[0] or hi > DIRECTION_RANGE[1]):
        bad = lo if lo < DIRECTION_RANGE[0] else hi
        raise ConfigError(f"{w}: {bad:g} deg must be in [{DIRECTION_RANGE[0]:g}, "
                          f"{DIRECTION_RANGE[1]:g}] deg (degrees, 0 = forward, 90 = left)")



def _check_shape(where: str, v) -> None:
    if not isinstance(v, str) or v not in PUSH_SHAPES:
        raise ConfigError(f"{where}: push shape {v!r} is unknown: allowed shapes are "
                          f"{_fmt_allowed(PUSH_SHAPES)}")


#: The push size: two of these three (duration alone defaults to 0.1 s).
_SIZE_KEYS = ("magnitude", "impulse", "duration")
