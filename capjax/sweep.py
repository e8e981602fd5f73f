"""Push-recovery parameter sweeps: spec files, chunked resumable execution, bisection.

A sweep is described by a :class:`SweepSpec` (TOML or YAML; see ``studies/README.md``)::

    name = "forward"
    robot = "chidori"          # any of robots.available_robots(), or a robot directory's
                               # path (relative: from the spec file's directory)
    plant = "lipm"             # or "mjx" (full body; see below)
    seed = 0                   # for random axes

    [simulation]               # capjax.LipmConfig fields (s); MjxConfig fields for "mjx"
    dt = 0.005
    duration = 5.0

    [gait]                     # capjax.GaitParams fields
    step_time = 1.2

    [params]                   # capjax.ControllerParams overrides (nested tables)
    t_min = 0.5
    [params.stride_limits]
    forward = 0.35

    [push]                     # fixed push settings that no axis overrides
    direction = 0.0            # deg
    duration = 0.1             # s
    support = "right"          # with phase: onset inside a single support
    step = 0

    [axes]                     # one dimension each, in this order
    impulse = {start = 0.0, stop = 60.0, num = 61}     # N s (peak magnitude = impulse/duration)
    phase = {values = [0.25, 0.5, 0.75]}              # fraction of single support
    "stride_limits.forward" = {random = {low = 0.2, high = 0.4}, num = 8}

    [boundary]                 # optional: bisection of the largest recoverable push
    over = "impulse"           # or "magnitude"
    low = 0.0
    high = 80.0
    tol = 0.5                  # N s (N for magnitude)
    [boundary.axes]
    direction = {start = -180.0, stop = 165.0, num = 24}
    strategy_set = {values = ["zmp", "position", "full"]}

Axes are grids (``values`` or ``start/stop/num``, inclusive) or random samples
(``random = {low, high}, num``, uniform, drawn with ``seed``). All random axes share one
``sample`` dimension (Monte-Carlo: ``num`` joint draws, so they must agree on ``num``).

Push axes: ``magnitude`` (the peak force, N), ``impulse`` (N s), ``duration`` (s): two of
the three give the push size (one of magnitude/impulse alone: duration 0.1 s), the third
follows from the profile ``shape`` ("constant", "half_sine", "trapezoid", with ``ramp``,
see :class:`capjax.Push`); ``direction`` (deg, 0 = forward, 90 = left), ``onset`` (s from
the rollout start) or ``phase`` (0-1 inside the single support given by ``support`` =
"right"/"left" and ``step``, the occurrence of that support side, 0 = first), ``height``
(m). ``support``, ``step``, ``shape`` and ``ramp`` may be axes too.
With a phase, ``onset = standing_time + k step_time + phase t_ss`` where
``k = 2 step + (support == "left")`` (walking starts on right support).

Parameter axes: any float leaf of :class:`capjax.ControllerParams` by dotted path
(``"t_min"``, ``"stride_limits.forward"``, ``"strategies.angular_momentum"``,
``"am_inertia"`` (both entries) or ``"am_inertia.0"``). ``strategy_set`` takes values
among :data:`STRATEGY_SETS` (cumulative ablation: zmp < position < timing < momentum < full).

Plants: ``"lipm"`` (default) runs :func:`capjax.simulate_batch`; ``robot`` is only a label
there (the parameters are :class:`ControllerParams`' defaults). ``"mjx"`` runs the
full-body closed loop of :mod:`capjax.plants.mjx` on ``robot``'s MJCF model: the
parameters and gait start from the robot's (``MjxPlant.default_params/default_gait``: its
mass, COG height, sole, posture limit, ``t_min = 0.8`` s, foot width) with the spec's
``[params]``/``[gait]`` on top; ``[simulation]`` takes ``duration``, ``standing_time`` and
the other :class:`capjax.plants.mjx.MjxConfig` fields; ``dt``, if given, must equal the
robot's physics step (2 ms); it always runs in float32. Each robot's stabiliser settings
come from its spec's ``[loop]`` table (robots/README.md).

Execution (:func:`run_sweep`): the grid is flattened to cells and cut into fixed-size
chunks (a multiple of the device count), every chunk runs the same jitted, sharded batch
(all ControllerParams leaves are batched, so one compilation serves every sweep with the
same :class:`capjax.LipmConfig`, or robot and MjxConfig, and chunk size), and each
finished chunk is written at once to ``<out>/chunks/chunk_NNNNN.npz`` (atomic rename).
Running again with the same out dir and spec resumes where it stopped. Host I/O stays
outside jitted code. An MJX compilation costs about a minute on a 2-core CPU, so keep one
chunk size per study (the CLI runs the bisection on the sweep's executable).

Checks before anything runs: :func:`load_spec` checks every value against its range (a
push that starts after the rollout ends, a ``dt`` longer than the rollout, a direction
outside [-360, 360] deg, ... are errors naming the key), from the axes' bounds (a range or
random axis is never built to be checked; see :meth:`Grid.validate`). :func:`run_sweep`
and :func:`run_boundary` refuse more than :data:`MAX_CELLS` cells (10^7 LIPM, 10^5 MJX)
unless ``max_cells`` (CLI ``--max-cells``) confirms them, with the cell count and the
memory and time they need (:func:`check_size`).

Chunk size: ``--chunk``, else on a CPU 1024 LIPM / 32 MJX cells, and on an accelerator
every cell up to 262,144 LIPM / 16,384 MJX, shrunk until the compiled program takes at
most 75 % of the device memory (:func:`choose_chunk`, which says what it chose).

Devices and hosts: a chunk is sharded over every visible device (``devices`` restricts).
Several hosts run the same command with ``--coordinator host0:port --num-processes N
--process-id i`` (or ``CAPJAX_COORDINATOR``/``CAPJAX_NUM_PROCESSES``/``CAPJAX_PROCESS_ID``;
``--coordinator auto`` on SLURM/Open MPI): :func:`capjax.parallel.initialize_distributed`
joins them with ``jax.distributed``, ``jax.devices()`` spans every host and each chunk is
sharded over all of them (SPMD: every process runs every chunk, each on its own devices).
Process 0 alone reads and writes ``out`` (spec, manifest, chunk files, results, figures)
and broadcasts which chunks are finished, so only its disk needs the directory. Hosts
that come and go: stop the job (a finished chunk is never lost; an unfinished one is run
again) and start it with the new set of hosts, the same spec and ``out``: it resumes from
process 0's chunks at the stored chunk size (padded to a multiple of the new device
count). Results equal the single-device run's outcomes; continuous records agree to float
rounding (in float32 a push on the recoverable boundary can flip; see tests/test_devices.py).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import math
import os
import re
import shutil
import time
import tomllib
import warnings
from collections.abc import Callable, Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from capjax import _sigint
from capjax.errors import ArgumentError, ConfigError, ConfigWarning, OutDirError
from capjax.params import ControllerParams, GaitParams, Push, Strategies
from capjax.push import PUSH_SHAPES, area_factor

__all__ = [
    "Axis", "BoundarySpec", "DEFAULT_SPECS", "Grid", "MJX_RECORD_FIELDS", "MjxSweepConfig",
    "MAX_CELLS", "PUSH_AXES", "RECORD_FIELDS", "STRATEGY_SETS", "SweepSpec",
    "SweepInterrupted", "build_info", "check_size", "default_spec", "estimate",
    "find_boundary", "load_spec", "out_dir_lock", "param_paths", "record_fields",
    "run_boundary", "run_sweep", "strategies_for", "study_hash",
]

# ---- vocabulary ---------------------------------------------------------------------------

#: Push axes and their units in spec files.
PUSH_AXES: dict[str, str] = {
    "magnitude": "N", "impulse": "N s", "direction": "deg", "onset": "s", "phase": "1",
    "support": "", "step": "", "duration": "s", "height": "m", "shape": "", "ramp": "1",
}
_PUSH_DOC = {
    "magnitude": "peak push force", "impulse": "push impulse (integral of the force)",
    "direction": "push direction (0 = forward, 90 = left)",
    "onset": "push onset from the rollout start",
    "phase": "push onset as a fraction of the single support",
    "support": "support foot during the push", "step": "occurrence of that support side",
    "duration": "push duration", "height": "push height above the soles",
    "shape": "push force profile", "ramp": "trapezoid rise time / push duration",
}
#: Axes whose values are names, not numbers.
_CATEGORICAL = ("support", "strategy_set", "shape")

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
    "cp_outside": ("m", "measured capture point's distance outside the box around both soles "
                        "at the last tick before a fall or the end (0: inside)"),
    "unsettled": ("", "ended upright but with cp_outside above settle_distance: still falling "
                      "when the rollout stopped (counted in fell)"),
}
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


_PARAM_UNITS = {
    "mass": "kg", "com_height": "m", "t_min": "s", "t_mgn": "s", "t_max": "s",
    "theta_lim": "rad", "am_inertia": "kg m^2", "cmp_limit": "m", "am_return": "rad/s",
    "fall_arm_ratio": "1",
    "detect_time": "s", "am_request_time": "s", "sole": "m", "stride_limits": "m", "strategies": "1",
}

_TOP_KEYS = ("name", "description", "robot", "plant", "seed", "simulation", "gait",
             "params", "push", "axes", "boundary")
_SIM_KEYS = ("dt", "duration", "standing_time", "fall_distance", "dtype")
_GAIT_KEYS = tuple(f.name for f in dataclasses.fields(GaitParams))
_PLANTS = ("lipm", "mjx")
#: Embedded default studies per plant (``capjax sweep [--plant P]`` with no SPEC).
DEFAULT_SPECS = {"mjx": "data/default.toml", "lipm": "data/default_lipm.toml"}
#: Cells per compiled batch when none is given, per plant (MJX rollouts are ~10^3 times
#: dearer than LIPM ones; 32 full-body rollouts keep both CPU cores busy).
DEFAULT_CHUNKS = {"lipm": 1024, "mjx": 32}
#: Largest chunk tried on an accelerator (GPU/TPU) when none is given; shrunk to fit the
#: device memory (see :func:`choose_chunk`).
ACCEL_CHUNKS = {"lipm": 262144, "mjx": 16384}
#: Fraction of a device's memory a chunk may take.
MEMORY_FRACTION = 0.75
DEFAULT_CHUNK = DEFAULT_CHUNKS["lipm"]
#: Most cells a sweep (or bisection) runs unless confirmed with ``max_cells=N`` (CLI
#: ``--max-cells N``): on 2 CPU cores about 40 min of 4 s LIPM rollouts, or 6 h of
#: full-body ones (an accelerator is ~100x faster). Above it the run is refused with the
#: cell count and the memory and time it would take.
MAX_CELLS = {"lipm": 10_000_000, "mjx": 100_000}
#: Rough throughput per device (LIPM controller ticks/s, full-body physics steps/s) from
#: the project's benchmarks (README "Speed", studies/README.md), for the time estimate.
STEP_RATES = {("lipm", "cpu"): 1.5e6, ("lipm", "accel"): 1e8,
              ("mjx", "cpu"): 4e3, ("mjx", "accel"): 1.5e6}
#: A sweep or bisection this big (cells) or slow (estimated s) prints its estimate first.
ESTIMATE_CELLS, ESTIMATE_SECONDS = 100_000, 60.0


def _fmt_allowed(names) -> str:
    return ", ".join(repr(n) for n in names)


def param_paths() -> tuple[str, ...]:
    """Dotted paths of every float leaf of :class:`ControllerParams` (sweepable)."""
    out = []

    def walk(obj, prefix):
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            p = prefix + f.name
            if dataclasses.is_dataclass(v):
                walk(v, p + ".")
            elif isinstance(v, tuple):
                out.append(p)
                out.extend(f"{p}.{i}" for i in range(len(v)))
            else:
                out.append(p)

    walk(ControllerParams(), "")
    return tuple(out)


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

    kind: "push", "param" or "strategy". random: drawn uniformly (joins the ``sample``
    dimension). An axis given as ``{start, stop, num}`` or ``{random, num}`` is lazy: its
    size and bounds are known at once, its values are computed only where cells need
    them (so a spec of 10^9 cells can be checked and refused without building them).
    """

    name: str
    values_: tuple | None  # explicit values; None: generated from ``span``/``draw``
    kind: str
    units: str
    random: bool = False
    span: tuple | None = None  # (start, stop, num): inclusive linspace, rounded to 12 decimals
    draw: tuple | None = None  # (low, high, num, PCG64 state): uniform draws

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
        if self.name in _CATEGORICAL:
            return np.array(self.values, dtype=object)
        if self.name == "step":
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


def _num(where: str, v, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where} = {v!r} must be a number")
    if not math.isfinite(v):  # TOML and YAML accept nan/inf; no spec value means them
        raise ConfigError(f"{where} = {v!r} must be a finite number")
    if integer:
        if int(v) != v:
            raise ConfigError(f"{where} = {v!r} must be an integer")
        return int(v)
    return float(v)


def _axis_kind(name: str) -> tuple[str, str]:
    if name in PUSH_AXES:
        return "push", PUSH_AXES[name]
    if name == "strategy_set":
        return "strategy", ""
    if name in param_paths():
        return "param", param_units(name)
    raise ConfigError(
        f"unknown axis {name!r}: allowed axes are the push axes {_fmt_allowed(PUSH_AXES)}, "
        f"'strategy_set', and the ControllerParams leaves {_fmt_allowed(param_paths())}")


def _parse_axis(name: str, d: Any, rng: np.random.Generator, where: str) -> Axis:
    kind, units = _axis_kind(name)
    w = f"{where}.{name}"
    if not isinstance(d, Mapping):
        if isinstance(d, (list, tuple)):
            d = {"values": list(d)}
        else:
            raise ConfigError(f"{w} = {d!r} must be a table: {{values = [...]}}, "
                              f"{{start, stop, num}} or {{random = {{low, high}}, num}}")
    keys = set(d)
    forms = {"values": {"values"}, "range": {"start", "stop", "num"},
             "random": {"random", "num"}}
    form = next((f for f, k in forms.items() if keys == k), None)
    if form is None:
        raise ConfigError(f"{w} has keys {sorted(keys)}: expected exactly one of "
                          f"{{values}}, {{start, stop, num}} or {{random, num}}")
    categorical = name in _CATEGORICAL
    if categorical and form != "values":
        raise ConfigError(f"{w}: a {name!r} axis takes {{values = [...]}} only")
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
        return Axis(name, values, kind, units)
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
        return Axis(name, None, kind, units, span=(a, b, num))
    r = d["random"]
    if not isinstance(r, Mapping) or set(r) != {"low", "high"}:
        raise ConfigError(f"{w}.random must be a table {{low, high}}, got {r!r}")
    lo, hi = _num(f"{w}.random.low", r["low"]), _num(f"{w}.random.high", r["high"])
    if not hi > lo:
        raise ConfigError(f"{w}: empty range (random.low = {lo:g} >= random.high = {hi:g})")
    # lazy: keep the generator's state and skip the num draws (one 64-bit output each),
    # so the axes after this one draw what they would have drawn
    state = rng.bit_generator.state
    rng.bit_generator.advance(num)
    return Axis(name, None, kind, units, random=True, draw=(lo, hi, num, state))


def _parse_axes(table: Any, rng, where: str) -> tuple[Axis, ...]:
    if table is None:
        return ()
    if not isinstance(table, Mapping):
        raise ConfigError(f"[{where}] must be a table of axes")
    axes = tuple(_parse_axis(str(n), d, rng, where) for n, d in table.items())
    names = [a.name for a in axes]
    for a, b in (("onset", "phase"), ("onset", "support"), ("onset", "step")):
        if a in names and b in names:
            raise ConfigError(f"[{where}]: axes {a!r} and {b!r} exclude each other")
    if "strategy_set" in names and any(n.startswith("strategies.") for n in names):
        raise ConfigError(f"[{where}]: axis 'strategy_set' excludes 'strategies.*' axes")
    if "am_inertia" in names and any(n.startswith("am_inertia.") for n in names):
        raise ConfigError(f"[{where}]: axis 'am_inertia' excludes 'am_inertia.N' axes")
    nums = {a.name: len(a) for a in axes if a.random}
    if len(set(nums.values())) > 1:
        raise ConfigError(f"[{where}]: random axes share one 'sample' dimension and must "
                          f"have the same num, got {nums}")
    for a in axes:
        _check_axis_range(a, where)
    return axes


#: Spec-file range of a push direction (deg): one turn either way. Beyond it a value is
#: almost surely radians or a typo (6000 deg is 16.7 turns).
DIRECTION_RANGE = (-360.0, 360.0)


def _check_axis_range(a: Axis, where: str) -> None:
    """Each push axis within its range, from its bounds (no values are built)."""
    if a.kind != "push" or a.name in _CATEGORICAL:
        return
    lo, hi = (float(x) for x in a.bounds)
    w = f"{where}.{a.name}"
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


# ---- the spec -----------------------------------------------------------------------------

#: Most bisection steps a boundary may ask for (``boundary.tol``'s lower bound).
MAX_BISECTIONS = 24


@dataclasses.dataclass(frozen=True)
class BoundarySpec:
    """Bisection of the largest recoverable ``over`` ("impulse", N s, or "magnitude", N)
    in ``[low, high]`` to ``tol`` for every cell of ``axes``."""

    over: str = "impulse"
    low: float = 0.0
    high: float = 80.0
    tol: float = 0.5
    axes: tuple[Axis, ...] = ()

    @property
    def units(self) -> str:
        return PUSH_AXES[self.over]

    @property
    def n_iter(self) -> int:
        return max(0, math.ceil(math.log2((self.high - self.low) / self.tol)))


@dataclasses.dataclass(frozen=True, eq=False)
class SweepSpec:
    """A parsed, validated sweep. Build with :func:`load_spec`; ``raw`` is the source
    mapping (dumped as ``spec.toml`` by :meth:`to_toml`)."""

    name: str
    description: str
    robot: str
    plant: str
    seed: int
    config: Any  # capjax.LipmConfig
    gait: GaitParams
    params: ControllerParams
    push: Mapping[str, Any]
    axes: tuple[Axis, ...]
    boundary: BoundarySpec | None
    raw: Mapping[str, Any]

    def __eq__(self, other):
        return isinstance(other, SweepSpec) and _canon(self.raw) == _canon(other.raw)

    def to_toml(self) -> str:
        return dumps_toml(self.raw)

    def to_json(self) -> str:
        return json.dumps(_canon(self.raw), sort_keys=True)

    def grid(self) -> "Grid":
        return Grid(self, self.axes)

    def boundary_grid(self) -> "Grid":
        if self.boundary is None:
            raise ConfigError(f"spec {self.name!r} has no [boundary] table")
        return Grid(self, self.boundary.axes, over=self.boundary.over)


def _canon(x):
    """JSON-able canonical form: numbers as floats where they are floats, keys sorted."""
    if isinstance(x, Mapping):
        return {str(k): _canon(v) for k, v in sorted(x.items())}
    if isinstance(x, (list, tuple)):
        return [_canon(v) for v in x]
    return x


def _check_keys(where: str, table: Any, allowed: Sequence[str]) -> Mapping:
    if table is None:
        return {}
    if not isinstance(table, Mapping):
        raise ConfigError(f"[{where}] must be a table, got {table!r}")
    for k in table:
        if k not in allowed:
            raise ConfigError(f"unknown key {where}.{k}: allowed keys are {_fmt_allowed(allowed)}")
    return table


def _override(obj, table: Mapping, where: str):
    """Apply a nested mapping of overrides to a (nested) frozen dataclass."""
    names = [f.name for f in dataclasses.fields(obj)]
    _check_keys(where, table, names)
    changes = {}
    for k, v in table.items():
        cur = getattr(obj, k)
        if dataclasses.is_dataclass(cur):
            if not isinstance(v, Mapping):
                raise ConfigError(f"{where}.{k} must be a table of {_fmt_allowed(f.name for f in dataclasses.fields(cur))}")
            changes[k] = _override(cur, v, f"{where}.{k}")
        elif isinstance(cur, tuple):
            if not isinstance(v, (list, tuple)) or len(v) != len(cur):
                raise ConfigError(f"{where}.{k} = {v!r} must be a list of {len(cur)} numbers")
            changes[k] = tuple(_num(f"{where}.{k}[{i}]", x) for i, x in enumerate(v))
        else:
            changes[k] = _num(f"{where}.{k}", v)
    return dataclasses.replace(obj, **changes)


def _check_shape(where: str, v) -> None:
    if not isinstance(v, str) or v not in PUSH_SHAPES:
        raise ConfigError(f"{where}: push shape {v!r} is unknown: allowed shapes are "
                          f"{_fmt_allowed(PUSH_SHAPES)}")


#: The push size: two of these three (duration alone defaults to 0.1 s).
_SIZE_KEYS = ("magnitude", "impulse", "duration")


def _parse_push(table: Mapping) -> dict[str, Any]:
    allowed = tuple(PUSH_AXES)
    table = dict(_check_keys("push", table, allowed))
    if "onset" in table and "phase" in table:
        raise ConfigError("push.onset and push.phase exclude each other")
    if all(k in table for k in _SIZE_KEYS):
        raise ConfigError("push.magnitude, push.impulse and push.duration are all given: give "
                          "two of them (peak and impulse, peak and duration, or impulse and "
                          "duration); the third follows from the push shape")
    out: dict[str, Any] = {}
    for k, v in table.items():
        if k == "support":
            if v not in ("right", "left"):
                raise ConfigError(f"push.support = {v!r} must be 'right' or 'left'")
            out[k] = v
        elif k == "shape":
            _check_shape("push.shape", v)
            out[k] = v
        else:
            out[k] = _num(f"push.{k}", v, integer=k == "step")
            _check_axis_range(Axis(k, (out[k],), "push", PUSH_AXES[k]), "push")
    return out


def read_spec(source: str | Path | Mapping[str, Any]) -> dict:
    """The raw table of a spec: a ``.toml``/``.yaml``/``.yml`` path (safe loaders only), a
    TOML string or a mapping. Raises :class:`ConfigError` for a missing or malformed file."""
    if not isinstance(source, (str, os.PathLike, Mapping)):
        raise ArgumentError(f"load_spec(source={source!r}): a spec source is a .toml/.yaml "
                            f"path, a TOML string or a mapping (got {type(source).__name__})")
    p = None
    if isinstance(source, Mapping):
        raw = dict(source)
    else:
        p = Path(source) if not (isinstance(source, str) and "\n" in source) else None
        if p is not None and p.suffix in (".yaml", ".yml"):
            try:
                import yaml
            except ImportError as e:  # optional: TOML needs nothing beyond the stdlib
                raise ConfigError(f"{p}: reading YAML specs needs PyYAML "
                                  f"(pip install pyyaml), or write the spec as TOML") from e
            if not p.is_file():
                raise ConfigError(f"spec file {p} does not exist")
            try:
                raw = yaml.safe_load(p.read_text())
            except yaml.YAMLError as e:
                raise ConfigError(f"{p}: not valid YAML ({e})") from e
        elif p is not None:
            if not p.is_file():
                raise ConfigError(f"spec file {p} does not exist")
            try:
                raw = tomllib.loads(p.read_text())
            except tomllib.TOMLDecodeError as e:
                raise ConfigError(f"{p}: not valid TOML ({e})") from e
        else:
            try:
                raw = tomllib.loads(source)
            except tomllib.TOMLDecodeError as e:
                raise ConfigError(f"spec: not valid TOML ({e})") from e
    if not isinstance(raw, Mapping):
        raise ConfigError(f"a spec must be a table of {_fmt_allowed(_TOP_KEYS)}")
    raw = _plain(raw)
    if p is not None and isinstance(raw.get("robot"), str):
        from capjax.robots import spec_robot  # a robot path: from the spec file's directory
        raw["robot"] = spec_robot(raw["robot"], p.resolve().parent)
    return raw


def load_spec(source: str | Path | Mapping[str, Any]) -> SweepSpec:
    """Parse a spec from a ``.toml``/``.yaml``/``.yml`` path, a TOML string or a mapping.

    Raises:
        ConfigError: unknown key, axis, robot or plant; empty range; a value out of range
            (the message names it and what is allowed).
    """
    return _build_spec(read_spec(source))


def _plain(x):
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


def _build_spec(raw: dict) -> SweepSpec:
    from capjax.plants.lipm import LipmConfig
    from capjax.errors import RobotModelError
    from capjax.robots import available_robots, resolve_robot

    _check_keys("spec", raw, _TOP_KEYS)
    robot = raw.get("robot", "chidori")
    if not isinstance(robot, str):
        raise ConfigError(f"robot = {robot!r} must be a robot name "
                          f"({_fmt_allowed(available_robots())}) or a path to a robot "
                          f"directory or its spec.toml")
    try:
        resolve_robot(robot)  # a name on the search path, or a path (made absolute on reading)
    except RobotModelError as e:
        raise ConfigError(f"robot: {e}") from None
    plant = raw.get("plant", "lipm")
    if plant not in _PLANTS:
        raise ConfigError(f"unknown plant {plant!r}: allowed plants are 'lipm' (reduced-"
                          f"order LIPM) and 'mjx' (full-body MJX)")
    seed = _num("seed", raw.get("seed", 0), integer=True)
    name = str(raw.get("name", "sweep"))

    if plant == "mjx":
        config, base_params, base_gait = _mjx_setup(robot, raw.get("simulation"))
    else:
        sim = dict(_check_keys("simulation", raw.get("simulation"), _SIM_KEYS))
        for k in ("dt", "duration", "standing_time", "fall_distance"):
            if k in sim:
                sim[k] = _num(f"simulation.{k}", sim[k])
                if not sim[k] > 0:
                    u = "m" if k == "fall_distance" else "s"
                    raise ConfigError(f"simulation.{k} = {sim[k]:g} {u} must be > 0")
        with _spec_names("LipmConfig."):
            config = LipmConfig(**sim)
        base_params, base_gait = ControllerParams(), GaitParams()

    gait = _override(base_gait, _check_keys("gait", raw.get("gait"), _GAIT_KEYS), "gait")
    gait.validate()
    params = _override(base_params, raw.get("params") or {}, "params")
    params.validate(gait)
    push = _parse_push(raw.get("push") or {})

    rng = np.random.default_rng(seed)
    axes = _parse_axes(raw.get("axes"), rng, "axes")
    boundary = None
    if raw.get("boundary") is not None:
        b = _check_keys("boundary", raw["boundary"], ("over", "low", "high", "tol", "axes"))
        over = b.get("over", "impulse")
        if over not in ("impulse", "magnitude"):
            raise ConfigError(f"boundary.over = {over!r} must be 'impulse' or 'magnitude'")
        low = _num("boundary.low", b.get("low", 0.0))
        high = _num("boundary.high", b.get("high", 80.0 if over == "impulse" else 800.0))
        tol = _num("boundary.tol", b.get("tol", 0.5 if over == "impulse" else 5.0))
        if low < 0 or not high > low:
            raise ConfigError(f"boundary: empty range [low = {low:g}, high = {high:g}] "
                              f"{PUSH_AXES[over]}: need 0 <= low < high")
        # Finer than 2^-MAX_BISECTIONS of the range is below float32 resolution of the
        # push: more halvings only rerun the same rollouts (1e-300 asked for ~1,000).
        tol_min = (high - low) * 2.0 ** -MAX_BISECTIONS
        if not tol_min <= tol <= high - low:
            raise ConfigError(
                f"boundary.tol = {tol:g} {PUSH_AXES[over]} must be in [{tol_min:.3g}, "
                f"{high - low:g}] (from (high - low) / 2^{MAX_BISECTIONS} to high - low: at "
                f"most {MAX_BISECTIONS} bisection steps)")
        baxes = _parse_axes(b.get("axes"), rng, "boundary.axes")
        for a in baxes:
            if a.name == over:
                raise ConfigError(f"boundary.axes.{a.name}: the boundary bisects over "
                                  f"{over!r}; it cannot also be an axis")
        if over == "magnitude" and ("impulse" in push or any(a.name == "impulse" for a in baxes)):
            # at a fixed impulse a lower peak is a longer push: the outcome is not monotone
            # in the peak, which the bisection needs
            raise ConfigError("boundary.over = 'magnitude' takes the push duration, not an "
                              "impulse (push.impulse or boundary.axes.impulse): bisect over "
                              "'impulse' at a fixed magnitude instead")
        boundary = BoundarySpec(over, low, high, tol, baxes)
    if not axes and boundary is None:
        raise ConfigError("a spec needs an [axes] table, a [boundary] table or both")
    spec = SweepSpec(name=name, description=str(raw.get("description", "")), robot=robot,
                     plant=plant, seed=seed, config=config, gait=gait, params=params,
                     push=push, axes=axes, boundary=boundary, raw=raw)
    # resolve the push of every cell once now, so errors show before any compilation
    if axes:
        spec.grid().validate()
    if boundary is not None:
        spec.boundary_grid().validate()
    return spec


def default_spec(plant: str | None = None) -> SweepSpec:
    """The embedded default study: ``capjax/data/default.toml`` (full body, MJX, chidori)
    or, with ``plant = "lipm"``, ``capjax/data/default_lipm.toml``."""
    return load_spec(default_spec_text(plant))


def default_spec_text(plant: str | None = None) -> str:
    plant = plant or "mjx"
    if plant not in DEFAULT_SPECS:
        raise ConfigError(f"unknown plant {plant!r}: allowed plants are "
                          f"{_fmt_allowed(DEFAULT_SPECS)}")
    return resources.files("capjax").joinpath(DEFAULT_SPECS[plant]).read_text()


# ---- the full-body plant ------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class MjxSweepConfig:
    """Static settings of full-body sweep rollouts (hashable: the compile cache key).

    robot: robot name. mjx: the :class:`capjax.plants.mjx.MjxConfig`. timestep: the
    robot's physics step (s). ``dt`` is the control period (timestep x decimation), the
    tick of the records; rollouts run in float32.
    """

    robot: str
    mjx: Any
    timestep: float
    solver: Any = None  # capjax.robots.SolverSettings; None: the robot's defaults

    def __post_init__(self):
        # Settings left to the robot (None) are filled in here, so that equal settings
        # are one cache key however they were given, and results record the values used.
        object.__setattr__(self, "mjx", self.mjx.for_robot(_robot_model(self.robot)))
        from capjax.plants.lipm import MAX_QUIET_DT
        dt, dec = self.dt, self.mjx.decimation
        if round(self.duration / dt) < 1:  # the rollout's scan would have no tick
            raise ConfigError(
                f"MjxConfig.decimation = {dec}: the control period timestep x decimation = "
                f"{dt:g} s is longer than MjxConfig.duration = {self.duration:g} s (no control "
                f"tick); decimation must be at most {max(1, int(self.duration / self.timestep))}")
        if dt > MAX_QUIET_DT:
            import warnings

            from capjax.errors import ConfigWarning
            warnings.warn(f"MjxConfig.decimation = {dec}: the control period {dt:g} s is "
                          f"coarser than {MAX_QUIET_DT:g} s (the stabiliser, IK and swing run "
                          f"once per period)", ConfigWarning, stacklevel=3)

    @property
    def dt(self) -> float:
        return self.timestep * self.mjx.decimation

    @property
    def duration(self) -> float:
        return float(self.mjx.duration)

    @property
    def standing_time(self) -> float:
        return float(self.mjx.standing_time)

    @property
    def dtype(self) -> str:
        return "float32"


_ROBOTS: dict[str, Any] = {}
_MJX_PLANTS: dict[str, Any] = {}


def _robot_model(name: str):
    if name not in _ROBOTS:
        from capjax.robots import load_robot
        _ROBOTS[name] = load_robot(name)
    return _ROBOTS[name]


def mjx_plant(name: str, solver=None):
    """The (cached) :class:`capjax.plants.mjx.MjxPlant` of robot ``name`` (float32), with
    ``solver`` settings (default: :class:`capjax.robots.SolverSettings`)."""
    key = name if solver is None else (name, solver)
    if key not in _MJX_PLANTS:
        import contextlib
        import io
        import sys

        import jax

        from capjax.plants.mjx import MjxPlant
        if "mujoco.mjx" not in sys.modules:
            # (its optional Warp backend prints "Failed to import warp" when absent)
            with contextlib.redirect_stdout(io.StringIO()):
                import capjax._mjx  # noqa: F401
        with jax.enable_x64(False):
            _MJX_PLANTS[key] = MjxPlant(name, solver=solver)
    return _MJX_PLANTS[key]


def _mjx_setup(robot: str, table):
    """MjxSweepConfig, base ControllerParams and GaitParams of a full-body spec."""
    from capjax.plants.mjx import MjxConfig, controller_params_for, gait_params_for
    cfg_fields = {f.name: f for f in dataclasses.fields(MjxConfig)
                  if f.name not in ("record_trajectory", "am_probe")}
    allowed = ("dt", "dtype", "fall_distance") + tuple(cfg_fields)
    sim = dict(_check_keys("simulation", table, allowed))
    r = _robot_model(robot)
    ts = float(r.mj_model.opt.timestep)
    if "fall_distance" in sim:
        raise ConfigError("simulation.fall_distance is a setting of plant 'lipm': with plant "
                          "'mjx' a fall is a non-foot geom touching the floor or the COG "
                          "below simulation.fall_com_ratio (default 0.3) of its height or the "
                          "torso tilted past simulation.fall_tilt (default 1 rad), or a "
                          "rollout that ends with its capture point more than "
                          "simulation.settle_distance (default 0.1 m) outside the soles")
    if sim.pop("dtype", "float32") != "float32":
        raise ConfigError("simulation.dtype: plant 'mjx' runs in float32 only; drop the key")
    if "dt" in sim:
        dt = _num("simulation.dt", sim.pop("dt"))
        if not math.isclose(dt, ts, rel_tol=1e-9, abs_tol=1e-12):
            raise ConfigError(
                f"simulation.dt = {dt:g} s: plant 'mjx' steps at the robot's physics timestep "
                f"({robot!r}: {ts:g} s); drop dt or set dt = {ts:g} (the control period is "
                f"dt x simulation.decimation)")
    kw = {}
    for k, v in sim.items():
        if cfg_fields[k].type in ("str", str):
            if not isinstance(v, str):
                raise ConfigError(f"simulation.{k} = {v!r} must be a string")
            kw[k] = v
            continue
        integer = cfg_fields[k].type in ("int", int)
        kw[k] = _num(f"simulation.{k}", v, integer=integer)
        if k in ("duration", "standing_time") and not kw[k] > 0:
            raise ConfigError(f"simulation.{k} = {kw[k]:g} s must be > 0")
    with _spec_names("MjxConfig."):
        config = MjxSweepConfig(robot=robot, mjx=MjxConfig(**kw), timestep=ts)
    return config, controller_params_for(r), gait_params_for(r)


@contextlib.contextmanager
def _spec_names(prefix: str):
    """Errors and warnings of a config class built from ``[simulation]`` name the spec's
    key (``simulation.dt``), not the class field (``LipmConfig.dt``)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        except ConfigError as e:
            raise ConfigError(str(e).replace(prefix, "simulation.")) from None
    for w in caught:
        msg = str(w.message).replace(prefix, "simulation.")
        warnings.warn(msg, w.category, stacklevel=4)


# ---- TOML output --------------------------------------------------------------------------

def _toml_key(k: str) -> str:
    import re
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise ConfigError(f"cannot write {v!r} ({type(v).__name__}) to TOML")


def dumps_toml(d: Mapping[str, Any]) -> str:
    """A small TOML writer for spec mappings (tables; entries of ``axes`` tables inline)."""
    lines: list[str] = []

    def table(prefix: list[str], t: Mapping, inline_children: bool):
        scalars = [(k, v) for k, v in t.items() if not isinstance(v, Mapping) or inline_children]
        subs = [(k, v) for k, v in t.items() if isinstance(v, Mapping) and not inline_children]
        if prefix and (scalars or not subs):
            if lines:
                lines.append("")
            lines.append("[" + ".".join(_toml_key(p) for p in prefix) + "]")
        for k, v in scalars:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in subs:
            table(prefix + [k], v, inline_children=(k == "axes"))

    table([], d, inline_children=False)
    return "\n".join(lines) + "\n"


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
                params = _set_path(params, a.name.split("."), vals[a.name].astype(float))
            elif a.kind == "strategy":
                sets = vals[a.name]
                table = np.array([STRATEGY_SETS[s] for s in sets], float).reshape(n, 4)
                strat = dataclasses.replace(
                    params.strategies, step_position=table[:, 0], step_timing=table[:, 1],
                    angular_momentum=table[:, 2], fall_detection=table[:, 3])
                params = dataclasses.replace(params, strategies=strat)
        return params, push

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
                attrs = {"units": a.units, "long_name": _PUSH_DOC.get(a.name, a.name)}
                if a.random:
                    attrs["sampling"] = "uniform random"
                out[a.name] = (d, a.array, attrs)
            if d == "sample":
                out["sample"] = ("sample", np.arange(self.shape[self.dims.index("sample")]),
                                 {"long_name": "random sample index"})
        return out


def _broadcast_params(params: ControllerParams, n: int) -> ControllerParams:
    import jax
    return jax.tree_util.tree_map(lambda x: np.full(n, float(x)), params)


def _set_path(obj, parts, value):
    if isinstance(obj, tuple):
        if len(parts) == 0:
            return tuple(value for _ in obj)
        i = int(parts[0])
        return tuple(value if j == i else x for j, x in enumerate(obj))
    child = getattr(obj, parts[0])
    if len(parts) == 1 and not isinstance(child, tuple):
        return dataclasses.replace(obj, **{parts[0]: value})
    return dataclasses.replace(obj, **{parts[0]: _set_path(child, parts[1:], value)})


# ---- the compiled batch -------------------------------------------------------------------

_COMPILED: dict[tuple, Any] = {}
#: (finished at, setup s, compile s) of every batch compiled in this process: a sweep counts
#: the compiles made since it started, including those of its chunk choice (which on an
#: accelerator compiles the batch to measure its memory), not only its own Runner's.
_COMPILE_LOG: list[tuple[float, float, float]] = []


def _compile_times_since(t0: float) -> tuple[float, float]:
    """(setup s, compile s) of the batches compiled since ``time.perf_counter()`` was t0."""
    done = [(su, co) for t, su, co in _COMPILE_LOG if t >= t0]
    return sum(su for su, _ in done), sum(co for _, co in done)


def _devices(devices):
    import jax
    devs = jax.devices()
    if devices is None:
        return devs
    if isinstance(devices, int):
        if not 1 <= devices <= len(devs):
            raise ConfigError(f"--devices {devices}: this machine has {len(devs)} device(s)")
        return devs[:devices]
    return list(devices)


def effective_chunk(n_cells: int, chunk: int | None, n_dev: int, plant: str = "lipm") -> int:
    """Chunk size: at most ``chunk`` (default :data:`DEFAULT_CHUNKS` of ``plant``: 1024
    LIPM, 32 MJX) cells, balanced so the chunks needed for ``n_cells`` are equal in size
    (little padding), rounded up to a multiple of the device count."""
    from capjax.parallel import round_up
    chunk = DEFAULT_CHUNKS[plant] if chunk is None else int(chunk)
    if chunk < 1:
        raise ConfigError(f"chunk = {chunk} must be >= 1")
    n = max(int(n_cells), 1)
    n_chunks = -(-n // chunk)
    return round_up(-(-n // n_chunks), n_dev)


def device_memory(device) -> int | None:
    """Bytes of memory JAX may use on ``device`` (None where unknown, e.g. on a CPU)."""
    try:
        stats = device.memory_stats()
    except Exception:  # noqa: BLE001 - backends without memory stats
        return None
    return int(stats["bytes_limit"]) if stats and "bytes_limit" in stats else None


def choose_chunk(config, n_cells: int, devices=None, *, max_chunk: int | None = None,
                 memory_limit: int | None = None, fraction: float = MEMORY_FRACTION):
    """Chunk size for a sweep with no ``--chunk``: ``(chunk, note)``.

    On a CPU (unless ``max_chunk`` or ``memory_limit`` is given): :func:`effective_chunk`'s
    default (1024 LIPM, 32 MJX: a bigger batch is no faster there). On an accelerator: all
    cells up to ``max_chunk`` (default :data:`ACCEL_CHUNKS`), compiled and measured
    (``memory_analysis`` of the sharded program, per device); if that takes more than
    ``fraction`` of ``memory_limit`` (default: the device's memory), the chunk is scaled
    down to fit and compiled again. The compiled executable is cached, so the sweep reuses
    it. ``note`` says what was chosen and why.
    """
    devs = _devices(devices)
    plant, n_dev = plant_of(config), len(devs)
    if devs[0].platform == "cpu" and max_chunk is None and memory_limit is None:
        c = effective_chunk(n_cells, None, n_dev, plant)
        cap = cpu_mjx_max_per_device(config.robot) if plant == "mjx" else None
        if cap is not None and c // n_dev > cap:
            c = effective_chunk(n_cells, cap * n_dev, n_dev, plant)
            return c, (f"chunk {c} cells (CPU default for the {plant} plant, kept within "
                       f"what CPU LAPACK runs safely for {config.robot})")
        return c, f"chunk {c} cells (CPU default for the {plant} plant)"
    limit = memory_limit if memory_limit is not None else device_memory(devs[0])
    c = effective_chunk(n_cells, max_chunk or ACCEL_CHUNKS[plant], n_dev, plant)
    for _ in range(8):
        need = Runner(config, c, devs).device_bytes
        if limit is None or need is None or need <= fraction * limit or c <= n_dev:
            break
        c = effective_chunk(n_cells, max(n_dev, int(0.95 * c * fraction * limit / need)), n_dev,
                            plant)
    if need is None or limit is None:
        return c, f"chunk {c} cells (device memory unknown)"
    return c, (f"chunk {c} cells: {need / 2**20:.1f} MiB per device of {limit / 2**20:.0f} MiB "
               f"({need / (c // n_dev) / 1024:.1f} KiB per rollout; limit {fraction:.0%})")


def _rollouts(params, gait, pushes, config):
    import jax
    from capjax.plants.lipm import simulate_batch
    axes = jax.tree_util.tree_map(lambda _: 0, params)
    return simulate_batch(params, gait, pushes, config, params_axes=axes)[0]


def _batch_fn(config):
    """The batched rollout ``(params, gait, pushes) -> Record`` of a plant config (every
    params leaf and every push leaf batched, the gait shared)."""
    import jax
    if not isinstance(config, MjxSweepConfig):
        return lambda p, g, q: _rollouts(p, g, q, config)
    roll = mjx_plant(config.robot, config.solver).rollout_fn(config.mjx)

    def fn(p, g, q):
        axes = jax.tree_util.tree_map(lambda _: 0, p)
        return jax.vmap(lambda a, b: roll(a, g, b)[0], in_axes=(axes, 0))(p, q)

    return fn


def _precision(config):
    """MJX rollouts run with x64 off (a float64 session would make them float64); a float64
    LIPM sweep turns x64 on for itself, so that the spec's dtype is honoured without
    JAX_ENABLE_X64 (JAX would otherwise truncate to float32, with a warning per array)."""
    import contextlib

    import jax
    if isinstance(config, MjxSweepConfig):
        return jax.enable_x64(False)
    if getattr(config, "dtype", "float32") == "float64":
        return jax.enable_x64(True)
    return contextlib.nullcontext()


def cpu_mjx_max_per_device(robot: str) -> int:
    """The most full-body rollouts of ``robot`` per CPU device whose Hessian factorisations
    (``nv x nv``, in MJX's step and in the IK) stay below the work at which jaxlib's CPU
    LAPACK kernels go parallel (:data:`capjax.parallel.LAPACK_PARALLEL_WORK`: beyond it XLA
    can deadlock). chidori (nv 20): 75; JAXON (nv 29): 24. The chunk a CPU sweep picks by
    itself stays within it; the Runner checks the program itself."""
    from capjax import parallel
    nv = _robot_model(robot).mj_model.nv
    return max(1, parallel.max_inline_batch(parallel.lapack_work("lapack_spotrf", [(nv, nv)])))


def plant_of(config) -> str:
    return "mjx" if isinstance(config, MjxSweepConfig) else "lipm"


class Runner:
    """Runs fixed-size sharded chunks of cells through one compiled executable.

    ``compile_time`` (s) is the time spent compiling in this runner (0 on a cache hit);
    ``setup_time`` (s) the time spent building the plant (MJX: loading the robot model and
    its first forward pass; 0 for the LIPM or when cached).
    """

    def __init__(self, config, chunk: int, devices=None, announce: bool = False):
        import jax
        from jax.sharding import NamedSharding, PartitionSpec

        from capjax import parallel
        self.config, self.chunk = config, int(chunk)
        self.plant = plant_of(config)
        self.fields = tuple(record_fields(self.plant))
        self.devices = _devices(devices)
        if self.chunk % len(self.devices):
            raise ConfigError(f"chunk {chunk} is not a multiple of the device count "
                              f"{len(self.devices)}")
        self.mesh = parallel.batch_mesh(self.devices)
        self._replicated = NamedSharding(self.mesh, PartitionSpec())
        self.dtype = np.dtype(config.dtype)
        key = (config, self.chunk, tuple(d.id for d in self.devices))
        self.compile_time = self.setup_time = 0.0
        if key not in _COMPILED:
            with _precision(config):
                t0 = time.perf_counter()
                fn = jax.jit(parallel.per_device(
                    _batch_fn(config), self.mesh,
                    (parallel.BATCHED, parallel.SHARED, parallel.BATCHED)))
                if self.plant == "mjx":
                    self.setup_time = time.perf_counter() - t0
                p0 = _broadcast_params(ControllerParams(), self.chunk)
                q0 = Push(*(np.full(self.chunk, v) for v in (0.0, 0.0, 1.0, 0.1, 1.0, 0.0, 0.25)))
                args = self._put(p0, GaitParams(), q0)
                if announce:  # (a full-body compile is silent for 30 s to minutes)
                    print(f"compiling the {self.chunk}-cell batch"
                          + (" of the full-body closed loop (30-120 s on a CPU; a cached "
                             "executable is reused)" if self.plant == "mjx" else "") + " ...",
                          flush=True)
                t0 = time.perf_counter()
                lowered = fn.lower(*args)
                parallel.check_cpu_lapack(lowered, self.chunk // len(self.devices),
                                          self.devices[0], "chunk")
                _COMPILED[key] = lowered.compile()
                self.compile_time = time.perf_counter() - t0
                _COMPILE_LOG.append((time.perf_counter(), self.setup_time, self.compile_time))
        self.compiled = _COMPILED[key]

    @property
    def device_bytes(self) -> int | None:
        """Memory per device of one chunk (arguments, outputs and temporaries of the
        compiled sharded program; None where the backend does not say)."""
        try:
            m = self.compiled.memory_analysis()
        except Exception:  # noqa: BLE001
            return None
        if m is None:
            return None
        return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
                   - m.alias_size_in_bytes)

    def _put(self, params, gait, pushes):
        import jax
        from capjax import parallel
        cast = lambda t: jax.tree_util.tree_map(lambda x: np.asarray(x, self.dtype), t)
        # (the executable takes every push with its profile leaves: a Push built without
        # them, e.g. by the API or the benchmark, is the constant profile)
        n = np.shape(pushes.magnitude)
        if pushes.shape is None:
            pushes = pushes.replace(shape=np.zeros(n))
        if pushes.ramp is None:
            pushes = pushes.replace(ramp=np.full(n, 0.25))
        return (parallel.shard_batch(cast(params), self.mesh),
                jax.device_put(cast(gait), self._replicated),
                parallel.shard_batch(cast(pushes), self.mesh))

    def dispatch(self, params, gait, pushes):
        """Start one chunk (inputs of length <= chunk are padded by repeating the last
        cell); returns a handle for :meth:`fetch`."""
        import jax
        n = len(pushes.magnitude)
        if not 0 < n <= self.chunk:
            raise ValueError(f"{n} cells do not fit a chunk of {self.chunk}")
        pad = lambda x: np.concatenate([x, np.repeat(x[-1:], self.chunk - n)])
        params, pushes = jax.tree_util.tree_map(pad, (params, pushes))
        with _precision(self.config):
            return n, self.compiled(*self._put(params, gait, pushes))

    def fetch(self, handle) -> dict[str, np.ndarray]:
        """Wait for a dispatched chunk: record fields of the plant (:func:`record_fields`)
        as NumPy arrays (padding cut)."""
        import jax
        n, rec = handle
        from capjax import parallel
        with _precision(self.config):
            host = parallel.gather(rec)
        return {k: np.asarray(getattr(host, k))[:n] for k in self.fields}


# ---- sweep execution ----------------------------------------------------------------------

class SweepInterrupted(RuntimeError):
    """Raised by :func:`run_sweep` when ``max_chunks`` stopped it before the end."""


# ---- out directories ----------------------------------------------------------------------
#
# An out dir holds one study run by one capjax build. ``sweep.json`` (the manifest) and every
# chunk file carry the study hash (of the canonical spec) and the build (capjax version, a
# hash of the package's sources, JAX versions; the git revision is recorded, not compared):
# a resume refuses chunks of another study or build instead of mixing them (``force``
# discards them). The chunks are the record: a missing, unreadable or edited manifest is
# rebuilt from them, and a damaged chunk is named and run again. One process writes at a
# time (``<out>/.lock``).

#: Layout version of ``sweep.json`` and of the chunk files' ``meta`` entry.
OUT_FORMAT = 2
#: Files of an out dir that ``force`` discards (nothing else in it is touched).
_OWNED_FILES = ("spec.toml", "sweep.json", "results.nc", "boundary.nc")
#: Room kept free beyond the chunks and results.nc (the figures: a few MB).
SPACE_MARGIN = 16 * 2**20
_BUILD_INFO: dict[str, dict] = {}
_LOCKS: dict[str, Any] = {}


def _warn(msg: str) -> None:
    import warnings

    from capjax.errors import CapjaxWarning
    warnings.warn(msg, CapjaxWarning, stacklevel=3)


def study_hash(spec: SweepSpec) -> str:
    """The identity of a study: a hash of its canonical spec (key order and layout of the
    file do not matter, every value does)."""
    return hashlib.sha256(spec.to_json().encode()).hexdigest()[:16]


def _code_hash() -> str:
    # the sources as imported, so that an edited (dirty) tree is not taken for its commit
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*")):
        if f.suffix in (".py", ".toml") and "__pycache__" not in f.parts and f.is_file():
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def build_info(plant: str = "lipm") -> dict[str, str]:
    """What produced a chunk: capjax version, ``code`` (hash of the package's sources), JAX
    (and for ``plant = "mjx"`` MuJoCo) versions, and the git ``revision`` (recorded only)."""
    if plant not in _BUILD_INFO:
        import capjax
        from capjax import results
        info = {"capjax": capjax.__version__, "code": _code_hash(),
                "jax": results._version("jax"), "jaxlib": results._version("jaxlib")}
        if plant == "mjx":
            info.update(mujoco=results._version("mujoco"),
                        mujoco_mjx=results._version("mujoco-mjx"))
        info["revision"] = results._git_revision()
        _BUILD_INFO[plant] = info
    return dict(_BUILD_INFO[plant])


def _build_diff(old: Mapping, new: Mapping) -> list[str]:
    """What differs between two builds, as 'key old -> new' (the revision is informative:
    a commit that changes no package source is the same build)."""
    return [f"{k} {old.get(k, 'unknown')} -> {new.get(k, 'unknown')}"
            for k in sorted(set(old) | set(new)) if k != "revision" and old.get(k) != new.get(k)]


def _revisions(old: Mapping, new: Mapping) -> str:
    return f"revision {old.get('revision', 'unknown')}, this one {new.get('revision', 'unknown')}"


def _prepare_dir(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise OutDirError(f"the out directory {out} is an existing file: pass a directory "
                          f"(--out DIR)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutDirError(f"cannot create the out directory {out}: {e.strerror or e}") from e


@contextlib.contextmanager
def out_dir_lock(out: str | Path):
    """Hold ``<out>/.lock`` while writing into ``out`` (re-entrant in one process). Another
    process holding it is an :class:`OutDirError`; the OS releases it when its holder
    dies, even by SIGKILL, so a killed sweep never leaves the directory locked."""
    from filelock import FileLock, Timeout
    out = Path(out)
    _prepare_dir(out)
    key = str(out.resolve())
    lock = _LOCKS.get(key)
    if lock is None:
        lock = _LOCKS[key] = FileLock(str(out / ".lock"), timeout=0)
    owner = out / ".lock.owner"
    try:
        lock.acquire(timeout=0)
    except Timeout:
        try:
            who = f" ({owner.read_text().strip()})"
        except OSError:
            who = ""
        raise OutDirError(f"{out} is in use: another capjax process{who} is writing into it; "
                          f"wait for it to finish, or pass another --out") from None
    except OSError as e:
        raise OutDirError(f"cannot write into the out directory {out}: {e.strerror or e}") from e
    try:
        if lock.lock_counter == 1:
            import socket
            try:
                owner.write_text(f"pid {os.getpid()} on {socket.gethostname()}\n")
            except OSError:
                pass  # the lock itself holds; the note only helps the message
        yield
    finally:
        lock.release()


def _check_writable(d: Path) -> None:
    probe = d / f".write-probe-{os.getpid()}"
    try:
        with open(probe, "wb") as f:
            f.write(b"capjax")
        probe.unlink()
    except OSError as e:
        raise OutDirError(f"cannot write into {d}: {e.strerror or e} (checked before "
                          f"compiling; pass a writable --out)") from e


def _check_space(out: Path, todo_cells: int, n_cells: int, n_fields: int) -> None:
    """Enough free space for the chunks still to run, results.nc and the figures (8 bytes a
    field a cell: the records are at most 8-byte values)."""
    need = 8 * (n_fields + 1) * todo_cells + 8 * (n_fields + 4) * n_cells + SPACE_MARGIN
    free = shutil.disk_usage(out).free
    if free < need:
        raise OutDirError(f"{out} has {free / 2**20:.1f} MiB free; this sweep needs about "
                          f"{need / 2**20:.1f} MiB (chunks, results.nc, figures): free some "
                          f"space or pass another --out")


def _discard(out: Path) -> int:
    """``force``: remove what a sweep wrote into ``out``; returns the chunks removed."""
    n = 0
    for f in _OWNED_FILES:
        (out / f).unlink(missing_ok=True)
    chunks = out / "chunks"
    if chunks.is_dir():
        for p in chunks.iterdir():
            if p.name.startswith("chunk_") and (p.suffix == ".npz" or ".tmp-" in p.name):
                n += p.suffix == ".npz"
                p.unlink()
    return n


class _Damaged(Exception):
    """A chunk file that cannot be used as it is (the reason): it is run again."""


def _read_chunk(path: Path, fields: Sequence[str]) -> tuple[dict | None, np.ndarray, dict]:
    """(meta, cells, record) of a chunk file (meta None: written by capjax before the
    format carried one). Anything unreadable is :class:`_Damaged`."""
    import zipfile
    try:
        size = path.stat().st_size
        if size == 0:
            raise _Damaged("empty file")
        if not zipfile.is_zipfile(path):
            raise _Damaged(f"not an npz archive ({size} bytes; truncated or overwritten)")
        with np.load(path, allow_pickle=False) as z:
            names = set(z.files)
            missing = [f for f in ("cells", *fields) if f not in names]
            if missing:
                raise _Damaged(f"no field {missing[0]!r}")
            meta = json.loads(str(z["meta"][()])) if "meta" in names else None
            cells = np.asarray(z["cells"])
            rec = {f: np.asarray(z[f]) for f in fields}
    except _Damaged:
        raise
    except Exception as e:  # noqa: BLE001 - BadZipFile, EOFError, ValueError, zlib.error...
        raise _Damaged(f"{type(e).__name__}: {e}" if str(e) else type(e).__name__) from None
    if meta is not None and not (isinstance(meta, dict) and isinstance(meta.get("build"), dict)
                                 and all(k in meta for k in ("study", "chunk", "chunk_size",
                                                             "n_cells"))):
        raise _Damaged("its meta entry lacks study, build or layout")
    return meta, cells, rec


def _chunk_index(p: Path) -> int | None:
    m = re.fullmatch(r"chunk_(\d+)\.npz", p.name)
    return int(m.group(1)) if m else None


def _open_out_dir(out: Path, spec: SweepSpec, chunk: int | None, n_dev: int, n_cells: int,
                  fields: Sequence[str], auto: Callable[[], int] | None = None,
                  force: bool = False):
    """Open ``out`` for ``spec`` (the lock held): check it, load its finished chunks.

    Returns ``(chunk, loaded, manifest)``: the chunk size (the stored one when chunks
    exist; else ``chunk``, or ``auto()``), ``{k: (cells, record, meta)}`` of the valid
    chunks, and the stored manifest (None if absent or unreadable)."""
    study, build = study_hash(spec), build_info(spec.plant)
    if force:
        n = _discard(out)
        if n:
            _warn(f"--force: discarded {n} chunk(s) of the previous sweep in {out}")
    chunks_dir = out / "chunks"
    try:
        chunks_dir.mkdir(exist_ok=True)
    except OSError as e:
        raise OutDirError(f"cannot create {chunks_dir}: {e.strerror or e}") from e
    _check_writable(out)
    _check_writable(chunks_dir)
    for d in (out, chunks_dir):  # left by a killed writer (we hold the lock)
        for t in d.glob("*.tmp-*"):
            t.unlink(missing_ok=True)
    again = "resume with the same spec, pass another --out, or --force to start over"

    spec_path, manifest_path = out / "spec.toml", out / "sweep.json"
    if spec_path.exists():
        try:
            old = tomllib.loads(spec_path.read_text())
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
            old = None
            _warn(f"{spec_path} is unreadable ({e}): written again from the spec")
        if old is not None and _canon(old) != _canon(spec.raw):
            diff = sorted(k for k in set(old) | set(spec.raw)
                          if _canon(old.get(k)) != _canon(spec.raw.get(k)))
            raise OutDirError(f"{out} holds a different sweep (spec.toml differs in {diff}): "
                              f"{again} (or delete {out})")

    manifest, unreadable = None, False
    if manifest_path.exists():
        try:
            manifest = json.loads(manifest_path.read_text())
            if not isinstance(manifest, dict):
                raise ValueError("not a JSON object")
            if manifest.get("format") == OUT_FORMAT:
                for k, t in (("study", str), ("build", dict), ("chunk", int),
                             ("n_cells", int)):
                    if not isinstance(manifest.get(k), t):
                        raise ValueError(f"no valid {k!r} entry")
        except (ValueError, UnicodeDecodeError) as e:
            _warn(f"{manifest_path} is unreadable ({e}): rebuilt from the chunks")
            manifest, unreadable = None, True
        if manifest is not None and manifest.get("format") != OUT_FORMAT:
            manifest = None  # an older capjax's: its chunks, if any, are refused below
        if manifest is not None and manifest["study"] != study:
            raise OutDirError(f"{out} holds another study (sweep.json: study "
                              f"{manifest['study']}, this spec {study}"
                              f"{'; its spec.toml is gone' if not spec_path.exists() else ''}"
                              f"): {again}")

    n_chunks_max = None
    found: list[tuple[int, Path, dict, np.ndarray, dict]] = []
    foreign: list[str] = []
    for p in sorted(chunks_dir.glob("chunk_*.npz")):
        k = _chunk_index(p)
        if k is None:
            continue
        try:
            meta, cells, rec = _read_chunk(p, fields)
        except _Damaged as e:
            _warn(f"{p} is damaged ({e}): running chunk {k} again")
            continue
        if meta is None:
            foreign.append(f"{p.name} (written by an older capjax, without a study hash)")
        elif meta["study"] != study:
            foreign.append(f"{p.name} (study {meta['study']}, this spec {study})")
        elif _build_diff(meta["build"], build):
            foreign.append(f"{p.name} (another capjax build: "
                           f"{'; '.join(_build_diff(meta['build'], build))}; "
                           f"{_revisions(meta['build'], build)})")
        else:
            found.append((k, p, meta, cells, rec))
    if foreign:
        more = f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        raise OutDirError(f"{out} holds chunks this sweep must not mix with its own: "
                          f"{', '.join(foreign[:3])}{more}. Pass another --out, resume with "
                          f"the study and capjax build that wrote them, or --force to "
                          f"discard them and start over")
    if found and manifest is not None and _build_diff(manifest["build"], build):
        raise OutDirError(f"{out} was started by another capjax build "
                          f"({'; '.join(_build_diff(manifest['build'], build))}; "
                          f"{_revisions(manifest['build'], build)}): {again}")

    stored = None
    if found:
        sizes = [int(m["chunk_size"]) for _, _, m, _, _ in found]
        stored = max(set(sizes), key=sizes.count)
        if manifest is None and not unreadable:
            _warn(f"{manifest_path} is missing: rebuilt from the {len(found)} chunk(s) "
                  f"(chunk size {stored})")
        elif manifest is not None and manifest["chunk"] != stored:
            _warn(f"{manifest_path} gives chunk size {manifest['chunk']} but its chunks were "
                  f"run with {stored}: using {stored} (sweep.json rewritten)")
        if chunk is not None and effective_chunk(n_cells, chunk, n_dev, spec.plant) != stored:
            raise OutDirError(f"{out} was started with chunk size {stored}: resume with "
                              f"--chunk {stored} (or omit --chunk), use another --out, or "
                              f"--force to start over")
        c = stored
    elif auto is not None and chunk is None:
        c = auto()
    else:
        c = effective_chunk(n_cells, chunk, n_dev, spec.plant)
    n_chunks_max = -(-n_cells // c)
    loaded = {}
    for k, p, meta, cells, rec in found:
        want = np.arange(k * c, min((k + 1) * c, n_cells))
        if k >= n_chunks_max or int(meta["chunk"]) != k or int(meta["chunk_size"]) != c \
                or int(meta["n_cells"]) != n_cells:
            why = (f"it is chunk {meta['chunk']} of {meta['chunk_size']} cells, here chunk "
                   f"{k} of {c} (of {n_cells} cells) belongs")
        elif not (cells.shape == want.shape and np.array_equal(cells, want)):
            why = "its cells are not the chunk's"
        elif any(v.shape != want.shape for v in rec.values()):
            why = "a field has the wrong length"
        else:
            loaded[k] = (cells, rec, meta)
            continue
        if k >= n_chunks_max:
            _warn(f"{p} is not a chunk of this sweep ({why}): ignored")
        else:
            _warn(f"{p} is damaged ({why}): running chunk {k} again")
    return c, loaded, manifest


def _write_manifest(out: Path, spec: SweepSpec, chunk: int, n_cells: int,
                    manifest: dict | None, session: dict | None = None) -> dict:
    keep = manifest if manifest is not None and manifest.get("study") == study_hash(spec) \
        else {}
    info = {"format": OUT_FORMAT, "study": study_hash(spec), "name": spec.name,
            "build": build_info(spec.plant), "chunk": int(chunk), "n_cells": int(n_cells),
            "created": keep.get("created") or _now(),
            "sessions": list(keep.get("sessions", [])) + ([session] if session else [])}
    _atomic_write(out / "sweep.json", lambda f: f.write(json.dumps(info, indent=1)), "w")
    return info


def _now() -> str:
    import datetime
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _atomic_write(path: Path, write: Callable[[Any], None], mode="wb") -> None:
    """Write to a temp file beside ``path`` and rename it over ``path``: a killed process
    leaves either the old file or the complete new one (no fsync: process kills, not
    power loss, are what resume guards against). A failed write (disk full) removes the
    temp file and is an :class:`OutDirError` naming ``path``."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, mode) as f:
            write(f)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise OutDirError(f"cannot write {path}: {e.strerror or e}; the finished chunks are "
                          f"kept: free space (or make it writable) and run again") from e


def _report_compile(runner: "Runner", spec: SweepSpec, t_setup: float, t_compile: float) -> None:
    if t_setup:
        print(f"built the {spec.robot} MJX plant in {t_setup:.1f} s", flush=True)
    if t_compile:
        print(f"compiled {runner.chunk}-cell batch in {t_compile:.1f} s", flush=True)


def _fmt_bytes(b: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if b < 1024 or unit == "TiB":
            return f"{b:.3g} {unit}"
        b /= 1024


def _fmt_seconds(t: float) -> str:
    if t < 120:
        return f"{t:.3g} s"
    if t < 7200:
        return f"{t / 60:.3g} min"
    if t < 2 * 86400:
        return f"{t / 3600:.3g} h"
    return f"{t / 86400:.3g} days"


def estimate(spec: SweepSpec, n_cells: int, rollouts: int | None = None,
             n_devices: int = 1, platform: str = "cpu") -> dict[str, float]:
    """Rough cost of running ``n_cells`` cells of ``spec`` (``rollouts`` in all, default
    one per cell) on ``n_devices`` devices of ``platform``: ``cells``, ``rollouts``,
    ``steps`` (LIPM ticks or physics steps), ``seconds`` (from :data:`STEP_RATES`) and
    ``host_bytes`` (the records kept in memory, 8 bytes per field and cell)."""
    rollouts = n_cells if rollouts is None else rollouts
    cfg = spec.config
    per = (cfg.duration / cfg.timestep) if spec.plant == "mjx" else cfg.n_steps
    rate = STEP_RATES[(spec.plant, "cpu" if platform == "cpu" else "accel")] * n_devices
    steps = float(rollouts) * per
    return dict(cells=n_cells, rollouts=rollouts, steps=steps, seconds=steps / rate,
                host_bytes=8.0 * n_cells * (len(record_fields(spec.plant)) + len(spec.axes) + 1))


def _physical_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def check_size(spec: SweepSpec, grid: "Grid", what: str, *, rollouts: int | None = None,
               max_cells: int | None = None, devices=None, progress: bool = False) -> str:
    """Refuse a sweep larger than ``max_cells`` (default :data:`MAX_CELLS` of the plant) or
    than this machine's memory, with its cell count and the memory and time it needs;
    returns that estimate as a line (printed first when ``progress`` and it is large)."""
    devs = _devices(devices)
    n = grid.n_cells
    e = estimate(spec, n, rollouts, len(devs), devs[0].platform)
    line = (f"{what}: {n:,} cells ({' x '.join(f'{s:,}' for s in grid.shape) or '1'} over "
            f"{', '.join(grid.dims) or 'no axes'}), {e['rollouts']:,} rollouts, about "
            f"{_fmt_bytes(e['host_bytes'])} of records in memory and roughly "
            f"{_fmt_seconds(e['seconds'])} on {len(devs)} {devs[0].platform} device(s)")
    limit = MAX_CELLS[spec.plant] if max_cells is None else int(max_cells)
    mem = _physical_memory()
    if mem is not None and e["host_bytes"] > 0.8 * mem:
        raise ConfigError(f"{line}: more than this machine's memory ({_fmt_bytes(mem)}) "
                          f"holds; split the sweep over smaller specs (fewer axis values)")
    if n > limit:
        raise ConfigError(
            f"{line}: above the {limit:,}-cell limit for unconfirmed {spec.plant} sweeps; "
            f"to run it anyway pass max_cells={n} (CLI: --max-cells {n}), or shrink the axes")
    if progress and (n >= ESTIMATE_CELLS or e["seconds"] >= ESTIMATE_SECONDS):
        print(f"estimate: {line}", flush=True)
    return line


def _chunk_path(out: Path, k: int) -> Path:
    return out / "chunks" / f"chunk_{k:05d}.npz"


def _deferring_interrupts(fn):
    """Run ``fn`` with Ctrl-C acted on only at ``_sigint.check()`` (between chunks)."""
    import functools

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with _sigint.Deferred():
            return fn(*args, **kwargs)
    return wrapped


def run_sweep(spec: SweepSpec, out: str | Path | None = None, *, chunk: int | None = None,
              devices=None, max_chunks: int | None = None,
              on_chunk: Callable[[int, np.ndarray], None] | None = None,
              progress: bool = True, force: bool = False, max_cells: int | None = None):
    """Run every cell of ``spec``'s axes and return the results as an xarray Dataset.

    Args:
        spec: the sweep.
        out: directory for ``spec.toml``, ``sweep.json`` and ``chunks/``; None keeps
            everything in memory (no resume).
        chunk: cells per compiled batch (default 1024 for the LIPM, 32 for MJX, rounded
            up to a multiple of the device count, capped at the cell count). On resume the
            stored size is used.
        devices: number of devices or a list (default all).
        max_chunks: stop after running this many chunks (raises SweepInterrupted).
        on_chunk: called as ``on_chunk(k, cells)`` after chunk ``k`` is on disk.
        progress: show a tqdm bar (cells done, cells/s, time left) on stderr.
        max_cells: run a sweep of more cells than :data:`MAX_CELLS` (10^7 LIPM, 10^5
            MJX) allows unconfirmed; larger ones are refused with an estimate
            (:func:`check_size`) before anything is built.
        force: discard what ``out`` holds of an earlier sweep (spec.toml, sweep.json,
            chunks, results.nc, boundary.nc) and start over.

    Resume: ``out`` is locked against a second writer (:class:`OutDirError`), checked
    for write access and free space before compiling, and its chunks are used only if
    they belong to this study and capjax build (else :class:`OutDirError`: mixing is
    refused); a damaged chunk is named in a :class:`capjax.errors.CapjaxWarning` and run
    again. A Ctrl-C stops after the chunk in flight (KeyboardInterrupt).

    Several hosts (after :func:`capjax.parallel.initialize_distributed`): every process
    calls this with the same spec and ``out``; each chunk is sharded over the devices of
    all hosts; process 0 decides which chunks are finished (its ``out``), writes every file
    and returns the Dataset; the other processes return None.

    The Dataset's attributes hold ``setup_time_s`` (building the MJX plant),
    ``compile_time_s`` and ``run_time_s`` (with ``out``: summed over every session that
    ran its chunks), ``cells_per_s``, ``cells_run`` (this call), ``study`` and the build;
    diverged rollouts are kept (``diverged``) and left out of
    :func:`capjax.results.aggregate`.
    """
    if max_chunks is not None and int(max_chunks) < 0:
        raise ConfigError(f"max_chunks = {max_chunks} must be >= 0 (--max-chunks N)")
    if not isinstance(spec, SweepSpec):
        raise ArgumentError(f"run_sweep(spec=...) takes a SweepSpec, got {type(spec).__name__} "
                            f"{spec!r}: load it first with capjax.load_spec(...)")
    if not spec.axes:
        raise ConfigError(f"spec {spec.name!r} has no [axes]: nothing to sweep")
    # (before the out directory is made or locked: a refused sweep leaves nothing behind)
    check_size(spec, spec.grid(), f"sweep {spec.name!r}", max_cells=max_cells, devices=devices,
               progress=progress and _is_writer())
    writer_out = out is not None and _is_writer()
    lock = out_dir_lock(out) if writer_out else contextlib.nullcontext()
    with lock, _sigint.Deferred():
        return _run_sweep(spec, out, chunk, devices, max_chunks, on_chunk, progress, force)


def _is_writer() -> bool:
    from capjax import parallel
    return parallel.is_writer()


def _run_sweep(spec, out, chunk, devices, max_chunks, on_chunk, progress, force):
    t_call = time.perf_counter()
    from tqdm.auto import tqdm

    from capjax import parallel, results
    from capjax.parallel import round_up
    grid = spec.grid()
    devs = _devices(devices)
    n = grid.n_cells
    fields = tuple(record_fields(spec.plant))
    out = None if out is None else Path(out)
    notes = []
    writer = parallel.is_writer()  # multi-host: process 0 owns the files (see module doc)
    progress = progress and writer

    def auto():
        c, note = choose_chunk(spec.config, n, devs)
        notes.append(note)
        return c

    loaded, manifest = {}, None
    if out is not None and writer:
        chunk, loaded, manifest = _open_out_dir(out, spec, chunk, len(devs), n, fields, auto,
                                                force)
    elif out is None:
        chunk = auto() if chunk is None else effective_chunk(n, chunk, len(devs), spec.plant)
    chunk = int(parallel.broadcast(np.asarray(chunk if writer else 0, np.int64)))
    if progress and notes:
        print(notes[0], flush=True)
    n_chunks = -(-n // chunk)
    store: dict[str, np.ndarray] = {}
    done = np.zeros(n, bool)
    chunk_times: dict[int, float] = {}

    def put(cells, rec):
        for k, v in rec.items():
            if k not in store:
                store[k] = np.zeros(n, v.dtype)
            store[k][cells] = v
        done[cells] = True  # (cells of disjoint chunks: checked against the layout on load)

    finished = np.zeros(n_chunks, bool)
    for k, (cells, rec, meta) in loaded.items():
        put(cells, rec)
        finished[k] = True
        chunk_times[k] = float(meta.get("run_time_s", float("nan")))
    finished = np.asarray(parallel.broadcast(finished), bool)
    todo = [k for k in range(n_chunks) if not finished[k]]
    if not writer:  # the other hosts run the same chunks but hold no finished ones
        for k in np.nonzero(finished)[0]:
            done[k * chunk:min((k + 1) * chunk, n)] = True
    if out is not None and writer and todo:
        todo_cells = sum(min((k + 1) * chunk, n) - k * chunk for k in todo)
        _check_space(out, todo_cells, n, len(fields))

    # (the compile lines print with or without the progress bar: minutes of silence
    # otherwise)
    runner = (Runner(spec.config, round_up(chunk, len(devs)), devs, announce=writer)
              if todo else None)
    t_setup, t_compile = _compile_times_since(t_call)
    _sigint.check()  # a Ctrl-C during the compilation
    if runner and writer:
        _report_compile(runner, spec, t_setup, t_compile)
    if out is not None and writer:
        # written once the chunk size is accepted (compiled), so a refused --chunk leaves
        # nothing behind; chunks written before it are found by their files alone
        if not _spec_ok(out, spec):
            _atomic_write(out / "spec.toml", lambda f: f.write(spec.to_toml()), "w")
        session = (dict(started=_now(), compile_time_s=float(t_compile),
                        setup_time_s=float(t_setup), devices=len(devs)) if todo else None)
        if session or manifest is None or manifest.get("chunk") != chunk:
            manifest = _write_manifest(out, spec, chunk, n, manifest, session)
    t_run0 = last = time.perf_counter()
    ran = 0
    bar = tqdm(total=n, initial=int(done.sum()), unit="cell", desc=spec.name,
               disable=not progress or not todo, dynamic_ncols=True, smoothing=0.1)
    study, build = study_hash(spec), build_info(spec.plant)

    def finish(k, cells, handle):
        nonlocal ran, last
        rec = runner.fetch(handle)
        now = time.perf_counter()
        chunk_times[k] = now - last
        last = now
        if out is not None and writer:
            meta = dict(format=OUT_FORMAT, study=study, build=build, chunk=int(k),
                        chunk_size=int(chunk), n_cells=int(n), run_time_s=chunk_times[k])
            _atomic_write(_chunk_path(out, k), lambda f: np.savez(
                f, cells=cells, meta=np.array(json.dumps(meta)), **rec))
        put(cells, rec)
        ran += 1
        bar.update(len(cells))
        if on_chunk is not None:
            on_chunk(k, cells)

    try:
        pending = None
        for i, k in enumerate(todo):
            if max_chunks is not None and i >= max_chunks:
                break
            _sigint.check()
            cells = np.arange(k * chunk, min((k + 1) * chunk, n))
            params, pushes = grid.inputs(cells)
            handle = runner.dispatch(params, spec.gait, pushes)
            if pending is not None:
                finish(*pending)
            pending = (k, cells, handle)
        if pending is not None:
            finish(*pending)
    finally:
        bar.close()
    _sigint.check()
    t_run = time.perf_counter() - t_run0
    if not done.all():
        raise SweepInterrupted(f"stopped after {ran} chunk(s): {int(done.sum())}/{n} cells "
                               f"done; run again with the same spec and out dir to resume")
    if not writer:
        return None
    cells_run = min(ran * chunk, n)
    timing = dict(compile_time_s=float(t_compile), setup_time_s=float(t_setup),
                  run_time_s=float(t_run), cells=int(n), cells_run=int(cells_run),
                  cells_per_s=float(cells_run / t_run) if ran and t_run > 0 else float("nan"),
                  chunk=int(chunk), n_devices=len(devs),
                  wall_time_s=time.perf_counter() - t_call)
    if out is not None:
        # the study's own times, whatever sessions ran it: a rerun of a finished sweep does
        # not report zeros; a chunk from before times were recorded (NaN) makes them NaN
        sessions = manifest.get("sessions", []) if manifest else []
        total = float(sum(chunk_times.values()))
        timing.update(compile_time_s=float(sum(s.get("compile_time_s", 0.0) for s in sessions)),
                      setup_time_s=float(sum(s.get("setup_time_s", 0.0) for s in sessions)),
                      run_time_s=total, sessions=len(sessions),
                      cells_per_s=float(n / total) if total > 0 else float("nan"))
    ds = results.build_dataset(spec, grid, {k: v.reshape(grid.shape) for k, v in store.items()},
                               timing, devices=devs)
    if out is not None and manifest:
        ds.attrs["started"] = manifest.get("created", ds.attrs["created"])
    return ds


def _spec_ok(out: Path, spec: SweepSpec) -> bool:
    """Whether ``out/spec.toml`` holds ``spec`` (readable and equal)."""
    try:
        return _canon(tomllib.loads((out / "spec.toml").read_text())) == _canon(spec.raw)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


# ---- boundary (bisection) -----------------------------------------------------------------

@_deferring_interrupts
def run_boundary(spec: SweepSpec, *, chunk: int | None = None, devices=None,
                 progress: bool = True, exact_chunk: bool = False,
                 max_cells: int | None = None):
    """Largest recoverable push of every cell of ``spec.boundary.axes`` by bisection.

    Every iteration runs all cells at once (the same compiled chunk shape every time):
    first at ``high`` and at ``low``, then ``n_iter = ceil(log2((high - low)/tol))``
    halvings of ``[recovered, fell]``. A rollout that diverged counts as not recovered
    (and is flagged). Assumes the outcome is monotone in the push size.

    Returns a Dataset with ``max_<over>`` (largest size known recoverable; the true
    boundary lies in ``[max, max + tol)``; ``high`` if even ``high`` was recovered; NaN if
    ``low`` was not), ``bracket`` (smallest size known to fall), ``recovers_at_high``,
    ``falls_at_low``, ``diverged``, and the timing attributes. ``exact_chunk``: use
    ``chunk`` as given (padding) instead of capping it at the cell count, e.g. to reuse
    the executable a sweep of the same config (LipmConfig, or robot and MjxConfig) compiled.
    ``max_cells``: as :func:`run_sweep`'s (the limit counts cells, not rollouts).
    """
    t_call = time.perf_counter()
    from tqdm.auto import tqdm

    from capjax import results
    if not isinstance(spec, SweepSpec):
        raise ArgumentError(f"run_boundary(spec=...) takes a SweepSpec, got {type(spec).__name__} "
                        f"{spec!r}: load it first with capjax.load_spec(...)")
    b = spec.boundary
    if b is None:
        raise ConfigError(f"spec {spec.name!r} has no [boundary] table")
    grid = spec.boundary_grid()
    check_size(spec, grid, f"boundary {spec.name!r}", rollouts=grid.n_cells * (b.n_iter + 2),
               max_cells=max_cells, devices=devices, progress=progress)
    devs = _devices(devices)
    n = grid.n_cells
    if exact_chunk and chunk is not None:
        from capjax.parallel import round_up
        chunk = round_up(int(chunk), len(devs))
    elif chunk is None:
        chunk, note = choose_chunk(spec.config, n, devs)
        if progress:
            print(f"boundary: {note}", flush=True)
    else:
        chunk = effective_chunk(n, chunk, len(devs), spec.plant)
    runner = Runner(spec.config, chunk, devs, announce=_is_writer())
    t_setup, t_compile = _compile_times_since(t_call)
    if _is_writer():
        _report_compile(runner, spec, t_setup, t_compile)
    t_run0 = time.perf_counter()

    def evaluate(size):
        ok = np.zeros(n, bool)
        div = np.zeros(n, bool)
        handles = []
        for s in range(0, n, chunk):
            cells = np.arange(s, min(s + chunk, n))
            params, pushes = grid.inputs(cells, size[cells])
            handles.append((cells, runner.dispatch(params, spec.gait, pushes)))
        for cells, h in handles:
            rec = runner.fetch(h)
            ok[cells] = ~rec["fell"] & ~rec["diverged"]
            div[cells] = rec["diverged"]
        return ok, div

    bar = tqdm(total=b.n_iter + 2, unit="iter", desc=f"{spec.name} boundary",
               disable=not progress, dynamic_ncols=True)
    try:  # (a Ctrl-C stops after the iteration in flight: capjax._sigint)
        ok_hi, div = evaluate(np.full(n, b.high))
        bar.update()
        _sigint.check()
        ok_lo, d = evaluate(np.full(n, b.low))
        div |= d
        bar.update()
        lo, hi = np.full(n, b.low), np.full(n, b.high)
        for _ in range(b.n_iter):
            _sigint.check()
            mid = 0.5 * (lo + hi)
            ok, d = evaluate(mid)
            div |= d
            active = ~ok_hi & ok_lo
            lo = np.where(active & ok, mid, lo)
            hi = np.where(active & ~ok, mid, hi)
            bar.update()
            bar.set_postfix(bracket=f"{np.max(hi - lo, initial=0.0):.3g} {b.units}")
    finally:
        bar.close()
    t_run = time.perf_counter() - t_run0
    best = np.where(ok_hi, b.high, np.where(ok_lo, lo, np.nan))
    bracket = np.where(ok_hi, np.nan, np.where(ok_lo, hi, b.low))
    evals = (b.n_iter + 2) * n
    timing = dict(compile_time_s=float(t_compile), setup_time_s=float(t_setup),
                  run_time_s=float(t_run), cells=int(n), rollouts=int(evals), cells_per_s=float(evals / t_run) if t_run > 0 else float("nan"),
                  chunk=int(chunk), n_devices=len(devs),
                  wall_time_s=time.perf_counter() - t_call)
    data = {f"max_{b.over}": best, "bracket": bracket, "recovers_at_high": ok_hi,
            "falls_at_low": ~ok_lo, "diverged": div}
    return results.build_boundary_dataset(
        spec, grid, {k: np.asarray(v).reshape(grid.shape) for k, v in data.items()},
        timing, devices=devs)


def find_boundary(directions: Sequence[float] = tuple(range(-180, 180, 15)),
                  phases: Sequence[float] = (0.5,), *, tol: float = 0.5, low: float = 0.0,
                  high: float = 80.0, over: str = "impulse",
                  supports: Sequence[str] = ("right",), step: int = 0,
                  strategy_sets: Sequence[str] | None = None, duration: float = 0.1,
                  height: float = 1.0, params: Mapping | None = None,
                  gait: Mapping | None = None, simulation: Mapping | None = None,
                  robot: str = "chidori", plant: str = "lipm", chunk: int | None = None,
                  devices=None, progress: bool = False, exact_chunk: bool = False,
                  max_cells: int | None = None):
    """Largest recoverable impulse (N s; or magnitude, N) per direction (deg) x phase
    (fraction of single support) x support side [x strategy set], to ``tol``.

    ``params``/``gait``/``simulation`` are spec-style override tables (e.g.
    ``{"stride_limits": {"forward": 0.3}}``); ``plant = "mjx"`` runs the full body (the
    ``simulation`` table then holds MjxConfig fields). See :func:`run_boundary`.
    """
    axes: dict[str, Any] = {"direction": {"values": [float(d) for d in directions]},
                            "phase": {"values": [float(p) for p in phases]},
                            "support": {"values": list(supports)}}
    if strategy_sets is not None:
        axes["strategy_set"] = {"values": list(strategy_sets)}
    raw = {"name": "boundary", "robot": robot, "plant": plant,
           "simulation": dict(simulation or {}), "gait": dict(gait or {}),
           "params": dict(params or {}),
           "push": {"duration": float(duration), "height": float(height), "step": int(step)},
           "boundary": {"over": over, "low": float(low), "high": float(high),
                        "tol": float(tol), "axes": axes}}
    return run_boundary(load_spec(raw), chunk=chunk, devices=devices, progress=progress,
                        exact_chunk=exact_chunk, max_cells=max_cells)
