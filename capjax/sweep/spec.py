"""The spec format: :class:`SweepSpec` and :class:`BoundarySpec`, reading (TOML, YAML,
mappings), building and validating a spec, the embedded default studies, and the TOML
writer of ``spec.toml``."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from capjax.errors import ArgumentError, ConfigError
from capjax.params import ControllerParams, GaitParams
from capjax.sweep._checks import _check_keys, _fmt_allowed, _num, _spec_names
from capjax.sweep.axes import (_SIZE_KEYS, PUSH_AXES, Axis, _check_axis_range, _check_shape,
                               _parse_axes)
from capjax.sweep.grid import Grid
from capjax.sweep.mjx_setup import _mjx_setup

_TOP_KEYS = ("name", "description", "robot", "plant", "seed", "simulation", "gait",
             "params", "model", "sensing", "push", "axes", "boundary")
_SIM_KEYS = ("dt", "duration", "standing_time", "fall_distance", "dtype")
_GAIT_KEYS = tuple(f.name for f in dataclasses.fields(GaitParams))
_PLANTS = ("lipm", "mjx")
#: Embedded default studies per plant (``capjax sweep [--plant P]`` with no SPEC).
DEFAULT_SPECS = {"mjx": "data/default.toml", "lipm": "data/default_lipm.toml"}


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
    push: Mapping[str, Any]  # the first push's [push] keys
    axes: tuple[Axis, ...]
    boundary: BoundarySpec | None
    raw: Mapping[str, Any]
    model: Any = None    # capjax.perturb.ModelError: the [model] table (full body only)
    sensing: Any = None  # capjax.perturb.SensorNoise: the [sensing] table
    #: every push's keys: ``push``, then [push.2], [push.3], ... (() reads as (push,))
    pushes: tuple = ()

    @property
    def n_pushes(self) -> int:
        """Pushes per rollout: 1 + the numbered [push.N] tables."""
        return max(1, len(self.pushes))

    def __eq__(self, other):
        return isinstance(other, SweepSpec) and _canon(self.raw) == _canon(other.raw)

    def to_toml(self) -> str:
        return dumps_toml(self.raw)

    def to_json(self) -> str:
        return json.dumps(_canon(self.raw), sort_keys=True)

    def grid(self) -> "Grid":
        return Grid(self, self.axes)

    def _errors_in(self, axes) -> bool:
        from capjax.perturb import ModelError, SensorNoise
        return (any(a.kind in ("model", "sensing") for a in axes)
                or self.model not in (None, ModelError())
                or self.sensing not in (None, SensorNoise()))

    @property
    def has_errors(self) -> bool:
        """Whether the sweep's cells have robot errors (``[model]``, ``[sensing]`` or their
        axes): its rollouts then take them (capjax.perturb), in another executable."""
        return self._errors_in(self.axes)

    @property
    def boundary_has_errors(self) -> bool:
        return self.boundary is not None and self._errors_in(self.boundary.axes)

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




def _parse_push(table: Mapping) -> tuple[dict[str, Any], ...]:
    """The pushes of a ``[push]`` table: its own keys are the first push, each numbered
    sub-table ``[push.2]``, ``[push.3]``, ... (consecutive) one more push with the same keys
    (unset keys take a lone push's defaults, not the first push's)."""
    if table is not None and not isinstance(table, Mapping):
        raise ConfigError(f"[push] must be a table, got {table!r}")
    table = dict(table or {})
    more = {k: table.pop(k) for k in list(table) if str(k).isdigit()}
    nums = sorted(int(k) for k in more)
    if nums and nums != list(range(2, len(nums) + 2)):
        raise ConfigError(f"push: numbered push tables {[f'push.{k}' for k in nums]} must be "
                          f"push.2, push.3, ... without gaps (the [push] table itself is push 1)")
    out = [_parse_one_push(table, "push")]
    for k in nums:
        sub = more[str(k)]
        if not isinstance(sub, Mapping):
            raise ConfigError(f"push.{k} = {sub!r} must be a table ([push.{k}]) of "
                              f"{_fmt_allowed(PUSH_AXES)}")
        out.append(_parse_one_push(sub, f"push.{k}"))
    return tuple(out)


def _parse_one_push(table: Mapping, where: str) -> dict[str, Any]:
    allowed = tuple(PUSH_AXES)
    try:
        table = dict(_check_keys(where, table, allowed))
    except ConfigError as e:
        if where == "push":  # (a sub-table name that is not a number)
            bad = [k for k in table if isinstance(table[k], Mapping)]
            if bad:
                raise ConfigError(f"{e}; more pushes are numbered tables [push.2], "
                                  f"[push.3], ... (got [push.{bad[0]}])") from None
        raise
    if "onset" in table and "phase" in table:
        raise ConfigError(f"{where}.onset and {where}.phase exclude each other")
    if all(k in table for k in _SIZE_KEYS):
        raise ConfigError(f"{where}.magnitude, {where}.impulse and {where}.duration are all "
                          f"given: give two of them (peak and impulse, peak and duration, or "
                          f"impulse and duration); the third follows from the push shape")
    out: dict[str, Any] = {}
    for k, v in table.items():
        if k == "support":
            if v not in ("right", "left"):
                raise ConfigError(f"{where}.support = {v!r} must be 'right' or 'left'")
            out[k] = v
        elif k == "shape":
            _check_shape(f"{where}.shape", v)
            out[k] = v
        elif k == "point":  # (checked against the robot's push points by the grid)
            if not isinstance(v, str):
                raise ConfigError(f"{where}.point = {v!r} must be the name of one of the "
                                  f"robot's push points (its [push_points], e.g. 'pelvis')")
            out[k] = v
        else:
            out[k] = _num(f"{where}.{k}", v, integer=k == "step")
            _check_axis_range(Axis(k, (out[k],), "push", PUSH_AXES[k]), where)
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


# ---- command-line overrides (--set PATH=VALUE, --params FILE) -------------------------------

def _override_keys(path: str) -> list[str]:
    """The keys of a dotted spec path (TOML's own key syntax: ``a.b``, ``tune.params."t_min"``)."""
    try:
        t = tomllib.loads(f"{path} = 0")
    except tomllib.TOMLDecodeError:
        raise ConfigError(f"--set {path!r}: not a dotted spec path (write e.g. "
                          f"simulation.duration=6 or params.stride_limits.forward=0.35)") from None
    keys = []
    while isinstance(t, dict):
        (k, t), = t.items()
        keys.append(k)
    return keys


def _set_value(text: str):
    """A TOML literal (number, boolean, string, array, inline table); anything that is not
    one is taken as a bare string (``--set push.support=left``)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def _merge(dst: dict, src: Mapping, where: str) -> None:
    for k, v in src.items():
        if isinstance(v, Mapping) and isinstance(dst.get(k), Mapping):
            dst[k] = dict(dst[k])
            _merge(dst[k], v, f"{where}.{k}")
        else:
            dst[k] = _plain(v)


def read_params_file(path: str | Path) -> dict:
    """The ``[params]`` table of a TOML file (``tuned.toml`` as ``capjax tune`` writes it, or
    any spec). ConfigError if the file is missing, not TOML or has no ``[params]`` table."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"--params {p}: no such file")
    try:
        t = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"--params {p}: not valid TOML ({e})") from e
    if not isinstance(t.get("params"), Mapping):
        raise ConfigError(f"--params {p}: no [params] table (capjax tune writes one to "
                          f"tuned.toml; allowed keys: {_fmt_allowed(_TOP_KEYS)} with params)")
    return _plain(t["params"])


def apply_overrides(raw: Mapping[str, Any], sets=(), params: Mapping | None = None) -> dict:
    """``raw`` (a spec's source mapping, not changed) with ``params`` merged over its
    ``[params]`` table, then each ``sets`` item ``"dotted.path=value"`` (value a TOML
    literal) set, in order. The result is parsed as any spec, so each range and key check
    applies, and it is the spec's ``raw`` (written to spec.toml, compared on resume).
    ConfigError for an item without ``=`` or a path through a value."""
    out = json.loads(json.dumps(_plain(dict(raw))))  # a deep copy (spec tables are JSON-able)
    if params:
        out["params"] = dict(out.get("params") or {})
        _merge(out["params"], params, "params")
    for item in sets:
        path, keys, value = _parse_set(item)
        d = out
        for i, k in enumerate(keys[:-1]):
            nxt = d.get(k)
            if nxt is None:
                nxt = {}
            elif not isinstance(nxt, Mapping):
                _through_value(path, keys[: i + 1], nxt)
            d[k] = dict(nxt)
            d = d[k]
        d[keys[-1]] = _plain(value)
    return out


def _parse_set(item: str):
    """(path, keys, value) of one ``--set PATH=VALUE`` item."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: write PATH=VALUE, e.g. simulation.duration=6")
    path, text = item.split("=", 1)
    return path.strip(), _override_keys(path.strip()), _set_value(text)


def _through_value(path: str, keys, value):
    raise ConfigError(f"--set {path}: {'.'.join(keys)} = {value!r} is a value, not a table")


def _leaf_paths(t: Mapping, prefix=()):
    for k, v in t.items():
        if isinstance(v, Mapping):
            yield from _leaf_paths(v, (*prefix, k))
        else:
            yield (*prefix, k), v


def edit_spec_text(text: str, sets=(), params: Mapping | None = None,
                   top: Mapping[str, Any] | None = None) -> str:
    """The TOML spec ``text`` with the changes :func:`apply_overrides` makes (``params``
    merged into ``[params]``, then each ``sets`` item), and each ``top`` key set, written
    back with its comments, key order and layout kept (tomlkit edits the document in place;
    new tables go at the end). What it parses to is ``apply_overrides`` of the text's table:
    ``capjax spec SPEC --set ...`` prints what ``capjax sweep SPEC --set ...`` runs.
    Values are not checked here: load the result (or the overridden mapping) for that."""
    import tomlkit
    import tomlkit.exceptions
    try:
        doc = tomlkit.parse(text)
    except tomlkit.exceptions.ParseError as e:
        raise ConfigError(f"spec: not valid TOML ({e})") from e

    def put(path: str, keys, value):
        d = doc
        for i, k in enumerate(keys[:-1]):
            nxt = d.get(k)
            if nxt is None:
                d[k] = nxt = tomlkit.table()
            elif not isinstance(nxt, Mapping):
                _through_value(path, keys[: i + 1], nxt)
            d = d[k]
        d[keys[-1]] = value

    for keys, v in _leaf_paths(params or {}, ("params",)):
        put(".".join(keys), keys, _plain(v))
    for item in sets:
        put(*_parse_set(item))
    for k, v in (top or {}).items():
        doc[k] = v
    return tomlkit.dumps(doc)


def _plain(x):
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    return x


def _lipm_base(robot: str):
    """Base (ControllerParams, GaitParams) of a LIPM spec. The default robot, CHIDORI, is
    the paper's CHIDORI-F: ControllerParams' defaults (67 kg, COG at 0.7 m, T_min 0.5 s),
    as the paper's LIPM experiments use. Any other robot is its own point mass: the
    parameters its full-body sweep uses (mass, COG height, sole, theta_lim, AM inertia,
    T_min, its spec's ``[controller]`` table, foot width), so that ``plant = "lipm"`` and
    ``plant = "mjx"`` of one robot compare the same controller."""
    if robot == "chidori":
        return ControllerParams(), GaitParams()
    from capjax.plants.mjx import controller_params_for, gait_params_for
    from capjax.sweep.mjx_setup import _robot_model
    r = _robot_model(robot)
    return controller_params_for(r), gait_params_for(r)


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
        base_params, base_gait = _lipm_base(robot)

    gait = _override(base_gait, _check_keys("gait", raw.get("gait"), _GAIT_KEYS), "gait")
    gait.validate()
    params = _override(base_params, raw.get("params") or {}, "params")
    params.validate(gait)
    pushes = _parse_push(raw.get("push") or {})
    push = pushes[0]
    from capjax.perturb import MAX_DELAY, ModelError, SensorNoise
    model = _override(ModelError(), raw.get("model") or {}, "model")
    sensing = _override(SensorNoise(), raw.get("sensing") or {}, "sensing")
    model.validate()
    sensing.validate()

    rng = np.random.default_rng(seed)
    axes = _parse_axes(raw.get("axes"), rng, "axes", seed)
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
        baxes = _parse_axes(b.get("axes"), rng, "boundary.axes", seed + 1)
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
    errs = [f"axes.{a.name}" for a in (*axes, *(boundary.axes if boundary else ()))
            if a.kind in ("model", "sensing")]
    errs += [f"[{k}]" for k in ("model", "sensing") if raw.get(k)]
    if errs and plant != "mjx":
        raise ConfigError(f"{', '.join(errs)}: the robot's model and sensing errors "
                          f"(capjax.perturb) need plant = 'mjx' (the full-body robot); the "
                          f"LIPM plant has no multibody model or sensors")
    # A terrain step is a box in the model (its contact slots cost every physics step),
    # so the plant carries it only for specs that ask for one.
    if plant == "mjx" and (float(model.step_height) != 0.0 or any(
            a.name == "model.step_height"
            for a in (*axes, *(boundary.axes if boundary else ())))):
        config = dataclasses.replace(config, terrain=True)
    if plant == "mjx":
        # The batched delays' lines are as long as the largest delay asked for (one
        # program for every delay up to it).
        delays = [(f"sensing.{k}", float(getattr(sensing, k)))
                  for k in ("delay", "actuation_delay")]
        for where, ax in (("axes", axes), ("boundary.axes", boundary.axes if boundary else ())):
            delays += [(f"{where}.{a.name}", a.bounds[1]) for a in ax
                       if a.name in ("sensing.delay", "sensing.actuation_delay")]
        where, cap = max(delays, key=lambda x: x[1])
        if cap > config.mjx.delay_capacity:
            if not 0 <= cap <= MAX_DELAY or cap != round(cap):
                raise ConfigError(f"{where} = {cap:g} must be an integer number of control "
                                  f"ticks in [0, {MAX_DELAY}]")
            config = dataclasses.replace(config, mjx=dataclasses.replace(
                config.mjx, delay_capacity=int(round(cap))))
    if plant == "mjx" and config.physics == "auto":
        # (the backend is fixed here, so that results name the one that ran)
        from capjax import physics as physics_lib
        config = dataclasses.replace(config, physics=physics_lib.resolve(
            "auto", errors=bool(errs), terrain=config.terrain))
    spec = SweepSpec(name=name, description=str(raw.get("description", "")), robot=robot,
                     plant=plant, seed=seed, config=config, gait=gait, params=params,
                     push=push, axes=axes, boundary=boundary, raw=raw, model=model,
                     sensing=sensing, pushes=pushes)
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
