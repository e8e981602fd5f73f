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
With ``margin = "after_push"`` each rollout's margin is ``Record.margin_after_push`` (from
the push onset on) instead.

``objective = "boundary"`` tunes the recoverable region itself. The training axes then
name no push size: for every training cell (a direction, a phase, ...) the impulse is the
unknown, and J*(theta) is where the margin after the push crosses zero, found by bisection
over ``[tune.boundary]`` ``low``..``high`` N s (``iterations`` halvings, then one secant
step inside the last bracket). Its gradient is implicit (the implicit function theorem at
the crossing, m(J*, theta) = 0)::

    dJ*/dtheta = -(dm/dtheta) / (dm/dJ)

with dm/dtheta one forward-mode JVP per tuned parameter at J* and dm/dJ the secant slope
of the last bracket (on the full body the pointwise dm/dJ is dominated by contact chatter
at small scales; the bracket's slope is the one the bisection saw). J is the mean of J*
over the cells (``reduce = "mean"``) or their soft minimum (``"softmin"``, ``temperature``
in N s), and the costs are in N s per unit. A cell whose bracket holds no crossing, or
whose slope is not negative, keeps J* but contributes no gradient (counted). A rollout
counts as a margin <= 0 when it diverged. ``margin = "fall"`` (full body) bisects the
physical outcome instead of the controller's margin: m = ``settle_distance - cp_outside``
if the rollout recovered, ``-max(cp_outside, 1 cm)`` if it fell, so J* is the fall boundary
an ordinary sweep measures (the controller's margin can be inflated by the very parameters
that define it, t_min and the stride limits, without the robot recovering from more).

Gradient-free baseline (``method = "cmaes"``, CMA-ES through the ``cma`` package): the
same loss, one generation of the population evaluated in one batch, stopped at a budget
of rollouts (``budget``, default: what the Adam run of ``steps`` steps costs, counting a
forward-mode tangent as one rollout), so the two can be compared at equal rollouts.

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

_TUNE_KEYS = ("steps", "learning_rate", "objective", "temperature", "params", "margin",
              "boundary", "method", "budget", "popsize", "sigma")
_PARAM_KEYS = ("low", "high", "cost", "init")
_BOUNDARY_KEYS = ("low", "high", "iterations", "reduce", "temperature")
OBJECTIVES = ("softmin", "mean", "boundary")
MARGINS = ("rollout", "after_push", "fall")
METHODS = ("adam", "cmaes")
REDUCES = ("mean", "softmin")


@dataclasses.dataclass(frozen=True)
class BoundarySettings:
    """``objective = "boundary"``: the bisection bracket [``low``, ``high``] (N s) of the
    impulse, ``iterations`` halvings, and how the cells' J* are reduced (``reduce``:
    "mean" or "softmin" with ``temperature`` in N s)."""

    low: float = 0.0
    high: float = 60.0
    iterations: int = 6
    reduce: str = "mean"
    temperature: float = 2.0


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
    margin: str = "rollout"
    boundary: BoundarySettings | None = None
    method: str = "adam"
    budget: int | None = None
    popsize: int | None = None
    sigma: float = 0.25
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
    objective = table.get("objective", "softmin")
    if objective not in OBJECTIVES:
        raise ConfigError(f"tune.objective = {objective!r}: allowed values are "
                          f"{sw._fmt_allowed(OBJECTIVES)}")
    if objective != "boundary" and "boundary" in table:
        raise ConfigError("tune.boundary is read only with tune.objective = \"boundary\"")
    rest = {k: v for k, v in raw.items() if k != "tune"}
    more = [f"[push.{k}]" for k in (rest.get("push") or {}) if str(k).isdigit()]
    if more:  # (the objectives size and count one push; several are a sweep's for now)
        raise ConfigError(f"{', '.join(more)}: capjax tune trains on one push per rollout; "
                          f"several pushes ([push.2], ...) are for capjax sweep")
    if objective == "boundary":
        if "boundary" in rest:
            raise ConfigError("a tune spec with tune.objective = \"boundary\" takes its "
                              "bracket from [tune.boundary], not a sweep [boundary] table")
        sized = {"impulse", "magnitude"} & (set(rest.get("axes") or {}) | set(rest.get("push") or {}))
        if sized:
            raise ConfigError(f"tune.objective = \"boundary\" bisects the impulse: the "
                              f"training pushes must not give it ({', '.join(sorted(sized))} "
                              f"given in [axes] or [push]; push.duration sets the push length)")
        # the training cells are the axes of a sweep boundary over the impulse
        rest["boundary"] = {"over": "impulse", "axes": rest.pop("axes", None)}
    base = sw._build_spec(rest)
    train_axes = base.boundary.axes if objective == "boundary" else base.axes
    if not train_axes:
        raise ConfigError("a tune spec needs [axes]: the training pushes")
    margin = table.get("margin", "after_push" if objective == "boundary" else "rollout")
    if margin not in MARGINS:
        raise ConfigError(f"tune.margin = {margin!r}: allowed values are {sw._fmt_allowed(MARGINS)}")
    if margin == "fall" and (objective != "boundary" or raw.get("plant") != "mjx"):
        raise ConfigError("tune.margin = \"fall\" (the physical outcome) needs tune.objective = "
                          "\"boundary\" and plant = \"mjx\"")
    if objective == "boundary" and margin == "rollout":
        raise ConfigError("tune.margin = \"rollout\" holds the gait before the push: the "
                          "boundary objective reads \"after_push\" or \"fall\"")
    bnd = None
    if objective == "boundary":
        bnd = _boundary_settings(table.get("boundary", {}))
    method = table.get("method", "adam")
    if method not in METHODS:
        raise ConfigError(f"tune.method = {method!r}: allowed values are {sw._fmt_allowed(METHODS)}")
    budget = table.get("budget")
    if budget is not None:
        budget = sw._num("tune.budget", budget, integer=True)
        if budget < 1:
            raise ConfigError(f"tune.budget = {budget} must be >= 1 (rollouts)")
    popsize = table.get("popsize")
    if popsize is not None:
        popsize = sw._num("tune.popsize", popsize, integer=True)
        if popsize < 2:
            raise ConfigError(f"tune.popsize = {popsize} must be >= 2")
    sigma = sw._num("tune.sigma", table.get("sigma", 0.25))
    if not (math.isfinite(sigma) and 0 < sigma <= 1):
        raise ConfigError(f"tune.sigma = {sigma!r} must be in (0, 1] (box widths)")
    steps = sw._num("tune.steps", table.get("steps", 40), integer=True)
    if steps < 1:
        raise ConfigError(f"tune.steps = {steps} must be >= 1")
    lr = sw._num("tune.learning_rate", table.get("learning_rate", 0.05))
    temp = sw._num("tune.temperature", table.get("temperature", 0.02))
    for name, v in (("learning_rate", lr), ("temperature", temp)):
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"tune.{name} = {v!r} must be finite and > 0")
    ptable = table.get("params")
    if not isinstance(ptable, Mapping) or not ptable:
        raise ConfigError("tune.params must name at least one parameter, e.g. "
                          "\"stride_limits.forward\" = {low = 0.2, high = 0.5}")
    if base.has_errors:  # (the tuner's rollouts take none: they would be silently dropped)
        raise ConfigError("a tune spec's sweep has the robot's model or sensing errors "
                          "([model], [sensing] or model.* / sensing.* axes): tuning against "
                          "them is not supported yet (capjax.perturb)")
    paths = sw.param_paths()
    swept = {a.name for a in train_axes if a.kind == "param"}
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
                    objective=objective, temperature=float(temp), margin=margin, boundary=bnd,
                    method=method, budget=None if budget is None else int(budget),
                    popsize=None if popsize is None else int(popsize), sigma=float(sigma),
                    raw=raw)


def _boundary_settings(d) -> BoundarySettings:
    d = sw._check_keys("tune.boundary", d, _BOUNDARY_KEYS)
    low = sw._num("tune.boundary.low", d.get("low", 0.0))
    high = sw._num("tune.boundary.high", d.get("high", 60.0))
    if not (math.isfinite(low) and math.isfinite(high) and 0 <= low < high):
        raise ConfigError(f"tune.boundary: low = {low!r}, high = {high!r} N s must be finite "
                          f"with 0 <= low < high")
    it = sw._num("tune.boundary.iterations", d.get("iterations", 6), integer=True)
    if not 1 <= it <= 40:
        raise ConfigError(f"tune.boundary.iterations = {it} must be in [1, 40]")
    reduce = d.get("reduce", "mean")
    if reduce not in REDUCES:
        raise ConfigError(f"tune.boundary.reduce = {reduce!r}: allowed values are "
                          f"{sw._fmt_allowed(REDUCES)}")
    temp = sw._num("tune.boundary.temperature", d.get("temperature", 2.0))
    if not (math.isfinite(temp) and temp > 0):
        raise ConfigError(f"tune.boundary.temperature = {temp!r} must be finite and > 0 (N s)")
    return BoundarySettings(float(low), float(high), int(it), reduce, float(temp))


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
        _check_plant(spec, self.mode)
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
            marg = rec.margin if spec.margin == "rollout" else rec.margin_after_push
            ok = (~rec.diverged) & jnp.isfinite(marg)
            wv = jnp.where(ok, w, 0.0)
            j = objective(marg, wv, kind, temp)
            cost = jnp.sum(jnp.asarray(costs, u.dtype) * theta)
            real = w > 0
            m_ok = jnp.where(ok & real, marg, jnp.inf)
            aux = dict(objective=j, cost=cost, margin_min=jnp.min(m_ok),
                       margin_mean=jnp.sum(jnp.where(ok & real, marg, 0.0)) / jnp.maximum(wv.sum(), 1),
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
    def cached(cls, spec: TuneSpec, devices=None, mode: str | None = None):
        """A Problem (a BoundaryProblem for ``objective = "boundary"``) per (spec, devices,
        mode), so repeated runs compile once."""
        import json
        devs = sw._devices(devices)
        key = (json.dumps(sw._canon(spec.raw), sort_keys=True), tuple(d.id for d in devs), mode)
        if key not in cls._cache:
            kind = BoundaryProblem if spec.objective == "boundary" else Problem
            cls._cache[key] = kind(spec, devs, mode)
        return cls._cache[key]

    def rollouts_per_step(self) -> int:
        """Rollouts one loss-and-gradient evaluation costs (a tangent counted as one)."""
        k = len(self.spec.params) if self.mode == "fwd" else 1
        return self.n * (1 + k)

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


def _check_plant(spec: TuneSpec, mode: str) -> None:
    s = spec.sweep
    if mode not in ("rev", "fwd"):
        raise ConfigError(f"mode = {mode!r}: allowed values are 'rev', 'fwd'")
    if s.plant == "mjx" and mode == "rev":
        raise ConfigError("plant 'mjx' admits forward-mode gradients only (mode = 'fwd')")
    if s.plant == "mjx" and getattr(s.config, "physics", "jax") != "jax":
        raise ConfigError(f"simulation.physics = {s.config.physics!r}: gradients need MJX's "
                          f"JAX implementation (physics = \"jax\"); MuJoCo Warp does not "
                          f"differentiate")


def boundary_cells(spec: TuneSpec) -> int:
    """Training cells of a boundary-objective spec (its axes, the impulse bisected)."""
    return spec.sweep.boundary_grid().n_cells


class BoundaryProblem:
    """``objective = "boundary"``: the recoverable impulse J* of every training cell by
    bisection on the sign of ``Record.margin_after_push``, and its implicit gradient (see
    the module doc). Same interface as :class:`Problem` (``loss_and_grad``, ``u0``,
    ``theta``), plus ``loss_many`` (a population, no gradient) and ``boundaries``.

    aux: ``objective`` (N s, the reduced J*), ``cost``, ``boundary_min``,
    ``boundary_mean`` (N s), ``n_unbracketed`` (cells whose J* sits at a bracket end),
    ``n_bad_slope`` (no usable crossing slope), ``n_diverged``, ``margin_at_boundary``
    (median abs(m(J*)), m: how well the secant found the crossing; NaN without gradient).
    Forward mode on both plants (few parameters, one JVP each).
    """

    def __init__(self, spec: TuneSpec, devices=None, mode: str | None = None):
        import jax
        import jax.numpy as jnp

        from capjax import parallel
        from capjax.controller import MARGIN_UNSET
        self.spec, self.mode = spec, mode or "fwd"
        if self.mode != "fwd":
            raise ConfigError(f"mode = {self.mode!r}: the boundary objective uses forward "
                              f"mode (mode = 'fwd')")
        _check_plant(spec, self.mode)
        s, b = spec.sweep, spec.boundary
        self.devices = sw._devices(devices)
        grid = s.boundary_grid()
        self.grid = grid
        self.n = grid.n_cells
        nb = parallel.round_up(self.n, len(self.devices))
        self.nb = nb
        # pushes of unit impulse: the magnitude per N s of each cell (its duration and shape)
        params, pushes = grid.inputs(np.arange(self.n), size=np.ones(self.n))
        pad = lambda x: np.concatenate([x, np.repeat(x[-1:], nb - self.n)])
        params, pushes = jax.tree_util.tree_map(pad, (params, pushes))
        dtype = np.dtype(s.config.dtype)
        self.dtype = dtype
        cast = lambda t: jax.tree_util.tree_map(lambda x: np.asarray(x, dtype), t)
        mesh = parallel.batch_mesh(self.devices)
        self._mesh = mesh
        with sw._precision(s.config):
            self._batch = (parallel.shard_batch(cast(params), mesh), jax.device_put(cast(s.gait)),
                           parallel.shard_batch(cast(pushes), mesh))
        batch_fn = parallel.per_device(sw._batch_fn(s.config), mesh,
                                       (parallel.BATCHED, parallel.SHARED, parallel.BATCHED))
        paths = [t.path.split(".") for t in spec.params]
        self._real = np.arange(nb) < self.n

        def margins(theta_rows, J, params_b, gait, pushes_b):
            # theta_rows (R nb, n_par), J (R nb,): R copies of the cells (a population)
            reps = theta_rows.shape[0] // params_b.mass.shape[0]
            tile = lambda t: jax.tree_util.tree_map(
                lambda x: jnp.tile(x, (reps,) + (1,) * (x.ndim - 1)), t)
            p, q = tile(params_b), tile(pushes_b)
            for k, parts in enumerate(paths):
                p = replace_path(p, parts, theta_rows[:, k])
            q = q.replace(magnitude=J * q.magnitude)
            rec = batch_fn(p, gait, q)
            if spec.margin == "fall":
                # the physical outcome: > 0 recovered, by how far the measured capture point
                # stays inside settle_distance of the soles; <= 0 fell
                settle = s.config.mjx.settle_distance
                m = jnp.where(rec.fell, -jnp.maximum(rec.cp_outside, 0.01),
                              settle - rec.cp_outside)
            else:
                m = rec.margin_after_push
                unset = m >= 0.5 * MARGIN_UNSET  # no single-support tick after the onset
                m = jnp.where(unset, jnp.where(rec.fell, -1.0, 1.0), m)
            bad = rec.diverged | ~jnp.isfinite(m)
            return jnp.where(bad, -1.0, m), bad

        def with_tangents(theta_rows, J, *bt):
            f = lambda th: margins(th, J, *bt)[0]
            basis = jnp.eye(theta_rows.shape[1], dtype=theta_rows.dtype)
            m, dm = jax.vmap(lambda e: jax.jvp(f, (theta_rows,),
                                               (jnp.broadcast_to(e, theta_rows.shape),)),
                             out_axes=(None, 1))(basis)
            return m, dm

        self._m = jax.jit(margins)
        self._jvp = jax.jit(with_tangents)

    # the box coordinates are the gradient problem's
    u0 = Problem.u0
    theta = Problem.theta

    def rollouts_per_step(self) -> int:
        return self.n * (self.spec.boundary.iterations + 1 + len(self.spec.params))

    def _rows(self, thetas):
        return np.repeat(np.asarray(thetas, self.dtype), self.nb, axis=0)

    def boundaries(self, thetas, grad: bool = False):
        """J* (R, n) N s of every cell under each of the R parameter vectors ``thetas``
        (R, n_par) (their own units), and with ``grad`` (R = 1) dJ*/dtheta (n, n_par) and
        m(J*) (n,). Also the per-cell flags (unbracketed, bad slope, diverged)."""
        import jax
        b = self.spec.boundary
        thetas = np.atleast_2d(np.asarray(thetas, float))
        R = thetas.shape[0]
        rows = self._rows(thetas)
        lo = np.full(R * self.nb, b.low)
        hi = np.full(R * self.nb, b.high)
        mlo = np.full_like(lo, np.nan)
        mhi = np.full_like(lo, np.nan)
        bad_any = np.zeros(R * self.nb, bool)
        with sw._precision(self.spec.sweep.config):
            for _ in range(b.iterations):
                mid = 0.5 * (lo + hi)
                m, bad = jax.device_get(self._m(rows, np.asarray(mid, self.dtype), *self._batch))
                m = np.asarray(m, float)
                bad_any |= np.asarray(bad)
                pos = m > 0
                lo, mlo = np.where(pos, mid, lo), np.where(pos, m, mlo)
                hi, mhi = np.where(pos, hi, mid), np.where(pos, mhi, m)
            slope = (mhi - mlo) / (hi - lo)
            both = np.isfinite(mlo) & np.isfinite(mhi)
            usable = both & (slope < 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                secant = lo - mlo / slope
            J = np.where(usable, secant, np.where(np.isnan(mlo), lo, np.where(np.isnan(mhi), hi, 0.5 * (lo + hi))))
            flags = dict(unbracketed=~both, bad_slope=both & ~usable, diverged=bad_any)
            out = [J.reshape(R, self.nb)[:, :self.n],
                   {k: v.reshape(R, self.nb)[:, :self.n] for k, v in flags.items()}]
            if grad:
                if R != 1:
                    raise ValueError("boundaries(grad=True) takes one parameter vector")
                m, dm = jax.device_get(self._jvp(rows, np.asarray(J, self.dtype), *self._batch))
                with np.errstate(divide="ignore", invalid="ignore"):
                    dJ = np.where(usable[:, None], -np.asarray(dm, float) / slope[:, None], 0.0)
                dJ = np.where(np.isfinite(dJ), dJ, 0.0)
                out += [dJ[:self.n], np.asarray(m, float)[:self.n]]
        return tuple(out)

    def _reduce(self, J):
        """Reduced J (N s) of the cells' J* (..., n) and its weights d J / d J*_c."""
        b = self.spec.boundary
        if b.reduce == "mean":
            return J.mean(-1), np.full_like(J, 1.0 / J.shape[-1])
        z = -J / b.temperature
        zmax = z.max(-1, keepdims=True)
        e = np.exp(z - zmax)
        val = -b.temperature * (zmax[..., 0] + np.log(e.mean(-1)))
        return val, e / e.sum(-1, keepdims=True)

    def _aux(self, J, flags, val, cost, m_star=None):
        return dict(objective=float(val), cost=float(cost), boundary_min=float(J.min()),
                    boundary_mean=float(J.mean()),
                    n_unbracketed=int(flags["unbracketed"].sum()),
                    n_bad_slope=int(flags["bad_slope"].sum()),
                    n_diverged=int(flags["diverged"].sum()),
                    margin_at_boundary=float(np.median(np.abs(m_star))) if m_star is not None else float("nan"))

    def loss_and_grad(self, u):
        theta = self.theta(u)
        costs = np.array([t.cost for t in self.spec.params])
        widths = np.array([t.width for t in self.spec.params])
        J, flags, dJ, m_star = self.boundaries(theta[None], grad=True)
        J, flags = J[0], {k: v[0] for k, v in flags.items()}
        val, w = self._reduce(J)
        cost = float(costs @ theta)
        g_theta = costs - w @ dJ
        return cost - float(val), g_theta * widths, self._aux(J, flags, val, cost, m_star)

    def loss_many(self, us):
        """Losses (R,) and aux of R box-normalised parameter vectors, no gradient."""
        thetas = np.array([self.theta(u) for u in us])
        costs = np.array([t.cost for t in self.spec.params])
        J, flags = self.boundaries(thetas)
        vals, _ = self._reduce(J)
        out = []
        for r in range(len(us)):
            cost = float(costs @ thetas[r])
            out.append((cost - float(vals[r]),
                        self._aux(J[r], {k: v[r] for k, v in flags.items()}, vals[r], cost)))
        return out


_UNITS = {"loss": "m", "objective": "m", "cost": "m", "margin_min": "m", "margin_mean": "m",
          "boundary_min": "N s", "boundary_mean": "N s", "margin_at_boundary": "m",
          "rollouts": "1"}
_DOCS = {"loss": "cost - objective (minimised)", "cost": "sum of cost x parameter",
         "margin_min": "worst training margin", "margin_mean": "mean training margin",
         "n_fell": "training pushes that fell",
         "n_diverged": "diverged training rollouts (left out)",
         "n_detected": "training pushes with a fall detected",
         "boundary_min": "smallest recoverable impulse J* of the training cells",
         "boundary_mean": "mean recoverable impulse J* of the training cells",
         "n_unbracketed": "cells whose J* sits at a bisection bracket end (no gradient)",
         "n_bad_slope": "cells with no negative margin slope at J* (no gradient)",
         "margin_at_boundary": "median abs(margin after the push) at the cells' J*",
         "rollouts": "rollouts spent so far (a forward-mode tangent counted as one)",
         "skipped": "step skipped: non-finite gradient"}


def run_tune(spec: TuneSpec, *, steps: int | None = None, devices=None, progress: bool = True,
             mode: str | None = None, method: str | None = None, budget: int | None = None):
    """Tune ``spec``'s parameters; returns the history as an xarray Dataset.

    ``method`` (default ``spec.method``): "adam", Adam on the box-normalised parameters,
    projected into the box after every step; "cmaes", the gradient-free baseline (boundary
    objective only) at ``budget`` rollouts (default ``spec.budget``, else what ``steps``
    Adam steps cost).

    The Dataset is over ``iteration`` (Adam: 0 = the initial parameters, the last iteration
    evaluated, not stepped from; CMA-ES: 0 = the initial parameters, then one per
    generation, holding the best evaluated so far): ``loss``, ``objective``, ``cost``, the
    objective's diagnostics (margins in m, or boundaries in N s), ``rollouts``, ``value``
    and ``grad`` over (iteration, param), ``skipped`` (non-finite gradient). Attributes:
    provenance (spec, versions, device), ``method``, ``compile_time_s``, ``run_time_s``.
    """
    import xarray as xr

    from capjax import results
    method = spec.method if method is None else method
    if method not in METHODS:
        raise ConfigError(f"method = {method!r}: allowed values are {sw._fmt_allowed(METHODS)}")
    steps = spec.steps if steps is None else int(steps)
    if steps < 1:
        raise ConfigError(f"steps = {steps} must be >= 1")
    t0 = time.perf_counter()
    prob = Problem.cached(spec, devices, mode)
    if method == "cmaes":
        if spec.objective != "boundary":
            raise ConfigError("method = \"cmaes\" needs tune.objective = \"boundary\"")
        budget = budget or spec.budget or (steps + 1) * prob.rollouts_per_step()
        hist, t_compile, t_run = _cmaes(spec, prob, budget, progress)
    else:
        hist, t_compile, t_run = _adam(spec, prob, steps, progress)
    names = [t.path for t in spec.params]
    n_it = len(hist["loss"])
    docs = dict(_DOCS)
    docs["objective"] = (f"{spec.boundary.reduce} of the training cells' recoverable impulse J*"
                         if spec.objective == "boundary" else
                         f"{spec.objective} of the training margins ({spec.margin})")
    units = dict(_UNITS)
    if spec.objective == "boundary":
        units.update(loss="N s", objective="N s", cost="N s")
    vars_ = {k: xr.Variable("iteration", np.asarray(v),
                            {"units": units.get(k, "1"), "long_name": docs.get(k, k)})
             for k, v in hist.items() if k not in ("value", "grad")}
    vars_["value"] = xr.Variable(("iteration", "param"), np.asarray(hist["value"]),
                                 {"long_name": "tuned parameter values (their own units)"})
    vars_["grad"] = xr.Variable(("iteration", "param"), np.asarray(hist["grad"]),
                                {"long_name": "d loss / d parameter (NaN: CMA-ES)"})
    coords = {"iteration": np.arange(n_it), "param": np.array(names, dtype=object),
              "low": ("param", [t.low for t in spec.params]),
              "high": ("param", [t.high for t in spec.params]),
              "param_cost": ("param", [t.cost for t in spec.params]),
              "param_units": ("param", np.array([sw.param_units(n) for n in names], dtype=object))}
    timing = dict(compile_time_s=float(t_compile), run_time_s=float(t_run),
                  wall_time_s=float(time.perf_counter() - t0), n_pushes=int(prob.n),
                  n_devices=len(prob.devices))
    attrs = results.provenance(spec.sweep, timing, prob.devices)
    attrs.update(title=f"capjax tune {spec.name!r}", spec=spec.to_toml(),
                 gradient_mode=prob.mode, method=method, learning_rate=spec.learning_rate,
                 objective=spec.objective, temperature_m=spec.temperature, margin=spec.margin)
    return xr.Dataset(vars_, coords=coords, attrs=attrs)


def _adam(spec, prob, steps, progress):
    import optax
    from tqdm.auto import tqdm
    opt = optax.apply_if_finite(optax.adam(spec.learning_rate), max_consecutive_errors=steps + 1)
    u = prob.u0()
    state = opt.init(u)
    hist: dict[str, list] = {}
    t_compile, t_run0, rollouts = None, None, 0
    per_step = prob.rollouts_per_step()
    bar = tqdm(total=steps, unit="step", desc=f"tune {spec.name}", disable=not progress,
               dynamic_ncols=True)
    try:
        for it in range(steps + 1):
            t1 = time.perf_counter()
            loss, g, aux = prob.loss_and_grad(u)
            rollouts += per_step
            if t_compile is None:
                t_compile = time.perf_counter() - t1  # first call: compile + one evaluation
                t_run0 = time.perf_counter()
            finite = bool(np.all(np.isfinite(g)) and np.isfinite(loss))
            row = dict(loss=loss, **aux, rollouts=rollouts, value=prob.theta(u),
                       grad=g / np.array([t.width for t in spec.params]),  # d loss / d theta
                       skipped=not finite and it < steps)
            for k, v in row.items():
                hist.setdefault(k, []).append(v)
            if it == steps:
                break
            upd, state = opt.update(np.asarray(g, prob.dtype), state, u)
            u = np.clip(np.asarray(optax.apply_updates(u, upd)), 0.0, 1.0).astype(prob.dtype)
            bar.update(1)
            post = (dict(J=f"{aux['objective']:.2f} N s") if spec.objective == "boundary"
                    else dict(worst=f"{aux['margin_min']:.3f} m"))
            bar.set_postfix(loss=f"{loss:.4f}", **post)
    finally:
        bar.close()
    return hist, t_compile, time.perf_counter() - t_run0


def _cmaes(spec, prob, budget, progress):
    import cma
    from tqdm.auto import tqdm
    u0 = prob.u0().astype(float)
    opts = {"bounds": [0.0, 1.0], "seed": int(spec.sweep.seed) + 1, "verbose": -9}
    if spec.popsize:
        opts["popsize"] = spec.popsize
    es = cma.CMAEvolutionStrategy(u0, spec.sigma, opts)
    per_eval = prob.n * spec.boundary.iterations
    hist: dict[str, list] = {}
    nan_g = np.full(len(spec.params), np.nan)
    t1 = time.perf_counter()
    loss, aux = prob.loss_many([u0])[0]
    t_compile = time.perf_counter() - t1  # (the population's batch compiles again below)
    t_run0 = time.perf_counter()
    rollouts = per_eval
    best = (loss, aux, u0)

    def push_row():
        l, a, u = best
        for k, v in dict(loss=l, **a, rollouts=rollouts, value=prob.theta(u), grad=nan_g,
                         skipped=False).items():
            hist.setdefault(k, []).append(v)

    push_row()
    bar = tqdm(total=budget, unit="rollout", desc=f"cma-es {spec.name}", disable=not progress,
               dynamic_ncols=True)
    bar.update(rollouts)
    try:
        while rollouts + es.popsize * per_eval <= budget:
            xs = es.ask()
            outs = prob.loss_many(xs)
            es.tell(xs, [o[0] for o in outs])
            rollouts += len(xs) * per_eval
            for x, (l, a) in zip(xs, outs):
                if l < best[0]:
                    best = (l, a, np.asarray(x, float))
            push_row()
            bar.update(len(xs) * per_eval)
            bar.set_postfix(best=f"{best[0]:.3f}")
    finally:
        bar.close()
    return hist, t_compile, time.perf_counter() - t_run0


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
