"""Gradient-based tuning of controller parameters (stride limits, T_min, gains) with optax.

A tune spec is a sweep spec (:mod:`capjax.sweep`) whose ``[axes]`` are the *training
pushes*, plus a ``[tune]`` table naming the parameters to tune, their box and their cost::

    [tune]
    steps = 40
    learning_rate = 0.05          # Adam, in units of each parameter's box width
    objective = "softmin"         # or "mean": of the capturability margins (m)
    temperature = 0.02            # m, of the soft minimum
    [tune.params]
    "stride_limits.forward" = {low = 0.2, high = 0.5, cost = 0.2}   # cost: m of margin per unit
    "t_min" = {low = 0.3, high = 0.8}

The loss of a parameter vector ``theta`` is ``sum_k cost_k theta_k - J(margins)``, where the
margins are the per-rollout ``Record.margin`` (minimum capturability margin over single
support, m) of every training push under ``theta``, and J is their soft minimum
``-tau log mean exp(-m / tau)`` (a smooth stand-in for the worst push) or their mean.
Costs stand for what a larger parameter costs the hardware (a longer stride, a faster
step), so the optimum trades capturability against them; with no cost a margin-increasing
parameter runs to its bound. Parameters are optimised in box-normalised coordinates
``u = (theta - low) / (high - low)`` and projected back into [0, 1] after every step.

Gradients: reverse mode on the LIPM plant, forward mode (one JVP per tuned parameter) on
the full body, whose MJX solver settings admit only forward mode (see
``capjax.robots.SolverSettings``). The training batch is sharded over every device (or the
first ``devices``), so the same spec runs on a laptop CPU and a multi-GPU host; the loss is
a mean over the batch and so does not depend on the device count beyond float rounding.
A diverged rollout (non-finite state) is left out of J; if it makes the gradient
non-finite the step is skipped (``optax.apply_if_finite``) and counted.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from capjax.errors import ConfigError
from capjax import sweep as sw
from capjax.paths import get_path, replace_path

_TUNE_KEYS = ("steps", "learning_rate", "objective", "temperature", "params")
_PARAM_KEYS = ("low", "high", "cost", "init")
OBJECTIVES = ("softmin", "mean")


@dataclasses.dataclass(frozen=True)
class TunedParam:
    """One tuned leaf of :class:`capjax.ControllerParams`: dotted ``path``, box
    [``low``, ``high``] in the parameter's units, ``init`` (default: the spec's value),
    ``cost`` (m of margin per unit of the parameter)."""

    path: str
    low: float
    high: float
    init: float
    cost: float = 0.0

    @property
    def width(self) -> float:
        return self.high - self.low


@dataclasses.dataclass(frozen=True, eq=False)
class TuneSpec:
    """A parsed tune spec: ``sweep`` holds the robot, plant, gait, base parameters and
    the training pushes (its axes); ``params`` the tuned leaves."""

    sweep: sw.SweepSpec
    params: tuple[TunedParam, ...]
    steps: int = 40
    learning_rate: float = 0.05
    objective: str = "softmin"
    temperature: float = 0.02
    raw: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.sweep.name

    def to_toml(self) -> str:
        return sw.dumps_toml(self.raw)


def _leaf(params, path: str) -> float:
    obj = get_path(params, path)
    if isinstance(obj, tuple):
        raise ConfigError(f"tune.params.{path!r} is a tuple: tune one element "
                          f"({', '.join(f'{path}.{i}' for i in range(len(obj)))})")
    return float(obj)


def load_tune_spec(source: str | Path | Mapping[str, Any]) -> TuneSpec:
    """Parse a tune spec (TOML/YAML path, TOML string or mapping; see the module doc).

    Raises:
        ConfigError: no [tune] table, an unknown key, a parameter path that is not a leaf
            of ControllerParams, an empty or inverted box, an init outside it, a bad
            objective, steps < 1, a non-positive learning rate or temperature, or training
            axes that sweep a tuned parameter.
    """
    raw = sw.read_spec(source)
    if "tune" not in raw:
        raise ConfigError("a tune spec needs a [tune] table (steps, learning_rate, objective, "
                          "temperature, params)")
    table = sw._check_keys("tune", raw["tune"], _TUNE_KEYS)
    base = sw._build_spec({k: v for k, v in raw.items() if k != "tune"})
    if not base.axes:
        raise ConfigError("a tune spec needs [axes]: the training pushes")
    steps = sw._num("tune.steps", table.get("steps", 40), integer=True)
    if steps < 1:
        raise ConfigError(f"tune.steps = {steps} must be >= 1")
    lr = sw._num("tune.learning_rate", table.get("learning_rate", 0.05))
    temp = sw._num("tune.temperature", table.get("temperature", 0.02))
    for name, v in (("learning_rate", lr), ("temperature", temp)):
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"tune.{name} = {v!r} must be finite and > 0")
    objective = table.get("objective", "softmin")
    if objective not in OBJECTIVES:
        raise ConfigError(f"tune.objective = {objective!r}: allowed values are "
                          f"{sw._fmt_allowed(OBJECTIVES)}")
    ptable = table.get("params")
    if not isinstance(ptable, Mapping) or not ptable:
        raise ConfigError("tune.params must name at least one parameter, e.g. "
                          "\"stride_limits.forward\" = {low = 0.2, high = 0.5}")
    if base.has_errors:  # (the tuner's rollouts take none: they would be silently dropped)
        raise ConfigError("a tune spec's sweep has the robot's model or sensing errors "
                          "([model], [sensing] or model.* / sensing.* axes): tuning against "
                          "them is not supported yet (capjax.perturb)")
    paths = sw.param_paths()
    swept = {a.name for a in base.axes if a.kind == "param"}
    tuned = []
    for path, d in ptable.items():
        where = f"tune.params.{path!r}"
        if path not in paths:
            raise ConfigError(f"{where} is not a parameter: allowed are {sw._fmt_allowed(paths)}")
        if path in swept or any(s.startswith(path + ".") or path.startswith(s + ".") for s in swept):
            raise ConfigError(f"{where} is also a sweep axis: a tuned parameter cannot be swept")
        d = sw._check_keys(where, d, _PARAM_KEYS)
        for k in ("low", "high"):
            if k not in d:
                raise ConfigError(f"{where} needs '{k}' (its box, in {sw.param_units(path) or 'its units'})")
        low, high = sw._num(f"{where}.low", d["low"]), sw._num(f"{where}.high", d["high"])
        if not (math.isfinite(low) and math.isfinite(high) and high > low):
            raise ConfigError(f"{where}: low = {low!r}, high = {high!r} must be finite with high > low")
        init = sw._num(f"{where}.init", d["init"]) if "init" in d else _leaf(base.params, path)
        if not low <= init <= high:
            raise ConfigError(f"{where}: init = {init:g} (the spec's value unless given) must be "
                              f"in [{low:g}, {high:g}]")
        cost = sw._num(f"{where}.cost", d.get("cost", 0.0))
        if not math.isfinite(cost):
            raise ConfigError(f"{where}.cost = {cost!r} must be finite")
        tuned.append(TunedParam(path, float(low), float(high), float(init), float(cost)))
    # every init must give valid controller parameters
    p = base.params
    for t in tuned:
        p = replace_path(p, t.path, t.init)
    p.validate(base.gait)
    return TuneSpec(sweep=base, params=tuple(tuned), steps=int(steps), learning_rate=float(lr),
                    objective=objective, temperature=float(temp), raw=raw)


# ---- the loss ---------------------------------------------------------------------------

def objective(margins, weights, kind: str = "softmin", temperature: float = 0.02):
    """J of the module doc over the rollouts with ``weights`` 1 (0: padding or diverged)."""
    import jax.numpy as jnp
    w = weights / jnp.maximum(weights.sum(), 1.0)
    m = jnp.where(weights > 0, margins, 0.0)
    if kind == "mean":
        return jnp.sum(w * m)
    # -tau log sum w exp(-m/tau), shifted by the minimum for range safety
    z = jnp.where(weights > 0, -m / temperature, -jnp.inf)
    zmax = jnp.max(z)
    return -temperature * (zmax + jnp.log(jnp.sum(w * jnp.exp(z - zmax))))


def _theta(spec: TuneSpec, u):
    import jax.numpy as jnp
    low = jnp.asarray([t.low for t in spec.params], u.dtype)
    width = jnp.asarray([t.width for t in spec.params], u.dtype)
    return low + width * u


class Problem:
    """The training batch of a tune spec, placed on ``devices``, and its jitted loss.

    ``loss_and_grad(u) -> (loss, grad_u, aux)`` with ``u`` the box-normalised parameters;
    ``aux`` holds ``objective``, ``cost``, ``margin_min``, ``margin_mean`` (m) and the counts
    ``n_fell``, ``n_diverged``, ``n_detected``.
    """

    def __init__(self, spec: TuneSpec, devices=None, mode: str | None = None):
        import jax
        import jax.numpy as jnp

        from capjax import parallel
        self.spec = spec
        s = spec.sweep
        self.mode = mode or ("rev" if s.plant == "lipm" else "fwd")
        if self.mode not in ("rev", "fwd"):
            raise ConfigError(f"mode = {self.mode!r}: allowed values are 'rev', 'fwd'")
        if s.plant == "mjx" and self.mode == "rev":
            raise ConfigError("plant 'mjx' admits forward-mode gradients only (mode = 'fwd')")
        if s.plant == "mjx" and getattr(s.config, "physics", "jax") != "jax":
            raise ConfigError(f"simulation.physics = {s.config.physics!r}: gradients need MJX's "
                              f"JAX implementation (physics = \"jax\"); MuJoCo Warp does not "
                              f"differentiate")
        self.devices = sw._devices(devices)
        grid = s.grid()
        self.n = grid.n_cells
        nb = parallel.round_up(self.n, len(self.devices))
        cells = np.arange(self.n)
        params, pushes = grid.inputs(cells)
        pad = lambda x: np.concatenate([x, np.repeat(x[-1:], nb - self.n)])
        params, pushes = jax.tree_util.tree_map(pad, (params, pushes))
        weights = (np.arange(nb) < self.n).astype(float)
        dtype = np.dtype(s.config.dtype)
        cast = lambda t: jax.tree_util.tree_map(lambda x: np.asarray(x, dtype), t)
        mesh = parallel.batch_mesh(self.devices)
        with sw._precision(s.config):
            self._batch = (parallel.shard_batch(cast(params), mesh),
                           jax.device_put(cast(s.gait)),
                           parallel.shard_batch(cast(pushes), mesh),
                           parallel.shard_batch(np.asarray(weights, dtype), mesh))
        self.dtype = dtype
        batch_fn = parallel.per_device(sw._batch_fn(s.config), mesh,
                                       (parallel.BATCHED, parallel.SHARED, parallel.BATCHED))
        costs = np.array([t.cost for t in spec.params])
        paths = [t.path.split(".") for t in spec.params]
        kind, temp = spec.objective, spec.temperature

        def loss_fn(u, params_b, gait, pushes_b, w):
            theta = _theta(spec, u)
            p = params_b
            for k, parts in enumerate(paths):
                p = replace_path(p, parts, jnp.broadcast_to(theta[k], w.shape))
            rec = batch_fn(p, gait, pushes_b)
            ok = (~rec.diverged) & jnp.isfinite(rec.margin)
            wv = jnp.where(ok, w, 0.0)
            j = objective(rec.margin, wv, kind, temp)
            cost = jnp.sum(jnp.asarray(costs, u.dtype) * theta)
            real = w > 0
            m_ok = jnp.where(ok & real, rec.margin, jnp.inf)
            aux = dict(objective=j, cost=cost, margin_min=jnp.min(m_ok),
                       margin_mean=jnp.sum(jnp.where(ok & real, rec.margin, 0.0)) / jnp.maximum(wv.sum(), 1),
                       n_fell=jnp.sum(rec.fell & real), n_diverged=jnp.sum(rec.diverged & real),
                       n_detected=jnp.sum(rec.detected & real))
            return cost - j, aux

        if self.mode == "rev":
            vg = jax.value_and_grad(loss_fn, has_aux=True)

            def both(u, *b):
                (loss, aux), g = vg(u, *b)
                return loss, g, aux
        else:
            def both(u, *b):
                # forward mode: one JVP per parameter, batched over the basis (the primal,
                # which does not depend on the tangent, is computed once)
                jvp = lambda e: jax.jvp(lambda v: loss_fn(v, *b), (u,), (e,), has_aux=True)
                basis = jnp.eye(u.shape[0], dtype=u.dtype)
                loss, g, aux = jax.vmap(jvp, out_axes=(None, 0, None))(basis)
                return loss, g, aux

        self._fn = jax.jit(both)
        if s.plant == "mjx" and self.devices[0].platform == "cpu":
            # the JVPs batch LAPACK over the basis too: check the program itself
            with sw._precision(s.config):
                lowered = self._fn.lower(self.u0(), *self._batch)
            parallel.check_cpu_lapack(lowered, nb // len(self.devices), self.devices[0],
                                      "grid")

    _cache: dict = {}

    @classmethod
    def cached(cls, spec: TuneSpec, devices=None, mode: str | None = None) -> "Problem":
        """A Problem per (spec, devices, mode), so repeated runs compile once."""
        import json
        devs = sw._devices(devices)
        key = (json.dumps(sw._canon(spec.raw), sort_keys=True), tuple(d.id for d in devs), mode)
        if key not in cls._cache:
            cls._cache[key] = cls(spec, devs, mode)
        return cls._cache[key]

    def u0(self):
        return np.array([(t.init - t.low) / t.width for t in self.spec.params], self.dtype)

    def theta(self, u) -> np.ndarray:
        return np.array([t.low + t.width * float(x) for t, x in zip(self.spec.params, u)])

    def loss_and_grad(self, u):
        import jax
        with sw._precision(self.spec.sweep.config):
            loss, g, aux = self._fn(np.asarray(u, self.dtype), *self._batch)
            return (float(loss), np.asarray(jax.device_get(g), float),
                    {k: float(v) for k, v in jax.device_get(aux).items()})


def run_tune(spec: TuneSpec, *, steps: int | None = None, devices=None, progress: bool = True,
             mode: str | None = None):
    """Adam on the box-normalised parameters, projected into the box after every step.

    Returns an xarray Dataset over ``iteration`` (0 = the initial parameters; the last
    iteration is evaluated, not stepped from): ``loss``, ``objective``, ``cost``,
    ``margin_min``, ``margin_mean`` (m), ``n_fell``, ``n_diverged``, ``n_detected``,
    ``value`` and ``grad`` over (iteration, param), ``skipped`` (non-finite gradient).
    Attributes: provenance (spec, versions, device), ``compile_time_s``, ``run_time_s``.
    """
    import jax
    import optax
    import xarray as xr
    from tqdm.auto import tqdm

    from capjax import results
    steps = spec.steps if steps is None else int(steps)
    if steps < 1:
        raise ConfigError(f"steps = {steps} must be >= 1")
    t0 = time.perf_counter()
    prob = Problem.cached(spec, devices, mode)
    opt = optax.apply_if_finite(optax.adam(spec.learning_rate), max_consecutive_errors=steps + 1)
    u = prob.u0()
    state = opt.init(u)
    hist = {k: [] for k in ("loss", "objective", "cost", "margin_min", "margin_mean", "n_fell",
                            "n_diverged", "n_detected", "value", "grad", "skipped")}
    t_compile = None
    bar = tqdm(total=steps, unit="step", desc=f"tune {spec.name}", disable=not progress,
               dynamic_ncols=True)
    try:
        for it in range(steps + 1):
            t1 = time.perf_counter()
            loss, g, aux = prob.loss_and_grad(u)
            if t_compile is None:
                t_compile = time.perf_counter() - t1  # first call: compile + one evaluation
                t_run0 = time.perf_counter()
            finite = bool(np.all(np.isfinite(g)) and np.isfinite(loss))
            for k in ("objective", "cost", "margin_min", "margin_mean"):
                hist[k].append(aux[k])
            for k in ("n_fell", "n_diverged", "n_detected"):
                hist[k].append(int(aux[k]))
            hist["loss"].append(loss)
            hist["value"].append(prob.theta(u))
            hist["grad"].append(g / np.array([t.width for t in spec.params]))  # d loss / d theta
            hist["skipped"].append(not finite and it < steps)
            if it == steps:
                break
            upd, state = opt.update(np.asarray(g, prob.dtype), state, u)
            u = np.clip(np.asarray(optax.apply_updates(u, upd)), 0.0, 1.0).astype(prob.dtype)
            bar.update(1)
            bar.set_postfix(loss=f"{loss:.4f}", worst=f"{aux['margin_min']:.3f} m")
    finally:
        bar.close()
    t_run = time.perf_counter() - t_run0
    names = [t.path for t in spec.params]
    it = np.arange(steps + 1)
    units = {"loss": "m", "objective": "m", "cost": "m", "margin_min": "m", "margin_mean": "m"}
    docs = {"loss": "cost - objective (minimised)",
            "objective": f"{spec.objective} of the training margins",
            "cost": "sum of cost x parameter", "margin_min": "worst training margin",
            "margin_mean": "mean training margin", "n_fell": "training pushes that fell",
            "n_diverged": "diverged training rollouts (left out)",
            "n_detected": "training pushes with a fall detected",
            "skipped": "step skipped: non-finite gradient"}
    vars_ = {k: xr.Variable("iteration", np.asarray(hist[k]),
                            {"units": units.get(k, "1"), "long_name": docs[k]})
             for k in docs}
    vars_["value"] = xr.Variable(("iteration", "param"), np.asarray(hist["value"]),
                                 {"long_name": "tuned parameter values (their own units)"})
    vars_["grad"] = xr.Variable(("iteration", "param"), np.asarray(hist["grad"]),
                                {"long_name": "d loss / d parameter"})
    coords = {"iteration": it, "param": np.array(names, dtype=object),
              "low": ("param", [t.low for t in spec.params]),
              "high": ("param", [t.high for t in spec.params]),
              "param_cost": ("param", [t.cost for t in spec.params]),
              "param_units": ("param", np.array([sw.param_units(n) for n in names], dtype=object))}
    timing = dict(compile_time_s=float(t_compile), run_time_s=float(t_run),
                  wall_time_s=float(time.perf_counter() - t0), n_pushes=int(prob.n),
                  n_devices=len(prob.devices))
    attrs = results.provenance(spec.sweep, timing, prob.devices)
    attrs.update(title=f"capjax tune {spec.name!r}", spec=spec.to_toml(),
                 gradient_mode=prob.mode, learning_rate=spec.learning_rate,
                 objective=spec.objective, temperature_m=spec.temperature)
    return xr.Dataset(vars_, coords=coords, attrs=attrs)


def best_params(ds) -> dict[str, float]:
    """The tuned values of the iteration with the lowest loss (of those evaluated)."""
    loss = np.asarray(ds["loss"], float)
    i = int(np.nanargmin(np.where(np.isfinite(loss), loss, np.nan)))
    return {str(p): float(v) for p, v in zip(ds["param"].values, ds["value"].values[i])}


def params_toml(values: Mapping[str, float]) -> str:
    """A ``[params]`` table of tuned values, to paste into a sweep spec."""
    nested: dict[str, Any] = {}
    for path, v in values.items():
        parts = path.split(".")
        d = nested
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = round(float(v), 6)
    return sw.dumps_toml({"params": nested})
