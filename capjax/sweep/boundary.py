"""Bisection of the largest recoverable push (:func:`run_boundary`, :func:`find_boundary`)."""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from capjax import _sigint
from capjax.errors import ArgumentError, ConfigError
from capjax.sweep.run import _deferring_interrupts, _is_writer
from capjax.sweep.runner import (Runner, _compile_times_since, _devices, _report_compile,
                                 choose_chunk, effective_chunk)
from capjax.sweep.size import check_size
from capjax.sweep.spec import SweepSpec, load_spec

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
        chunk, note = choose_chunk(spec.config, n, devs, errors=spec.boundary_has_errors)
        if progress:
            print(f"boundary: {note}", flush=True)
    else:
        chunk = effective_chunk(n, chunk, len(devs), spec.plant)
    runner = Runner(spec.config, chunk, devs, announce=_is_writer(),
                    errors=spec.boundary_has_errors, push_layout=grid.push_layout)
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
            errors = grid.errors(cells) if spec.boundary_has_errors else None
            handles.append((cells, runner.dispatch(params, spec.gait, pushes, errors)))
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
