"""Size checks before a sweep or bisection runs: the cell limit, the memory and time
estimate (:func:`check_size`)."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from capjax.errors import ConfigError
from capjax.records import record_fields
from capjax.sweep.runner import _devices

if TYPE_CHECKING:
    from capjax.sweep.grid import Grid
    from capjax.sweep.spec import SweepSpec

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
