"""Issue 21.6: huge axes. A spec's axes are checked from their bounds and never built to be
validated; a sweep above the confirmation limit (or this machine's memory) is refused with
its cell count and its memory and time estimate, before anything is compiled or written.
"""

import tracemalloc

import numpy as np
import pytest

from capjax import cli, sweep
from capjax.errors import ConfigError

HUGE = """
name = "huge"
[simulation]
dt = 0.01
duration = 3.0
[push]
duration = 0.1
phase = 0.5
[axes]
impulse = {start = 0.0, stop = 40.0, num = 1e9}
direction = {start = -180.0, stop = 165.0, num = 24}
"""


def _peak_mib(fn):
    tracemalloc.start()
    try:
        out = fn()
        return out, tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def test_a_billion_value_axis_loads_without_building_it():
    spec, peak = _peak_mib(lambda: sweep.load_spec(HUGE))
    assert peak < 50  # the eager tuple of 10^9 floats took 24 GB
    g = spec.grid()
    assert g.shape == (10**9, 24) and g.n_cells == 24 * 10**9
    assert "num = 1000000000" in spec.to_toml()
    # cells far out in the grid are computed on their own, equal to numpy's linspace
    _, push = g.inputs(np.array([g.n_cells - 1, 12 * 10**9]))
    np.testing.assert_allclose(push.magnitude * push.duration, [40.0, 20.0000000200000002])


def test_a_bad_corner_of_a_huge_grid_is_found_from_the_bounds():
    raw = sweep.read_spec(HUGE)
    raw["axes"]["t_min"] = {"start": 0.3, "stop": 1.5, "num": 1000}  # > step_time 1.2 s
    with pytest.raises(ConfigError, match=r"t_min = 1\.5.*step_time"):
        _peak_mib(lambda: sweep.load_spec(raw))
    raw["axes"]["t_min"] = {"random": {"low": 0.3, "high": 1.0}, "num": 10**9}
    spec, peak = _peak_mib(lambda: sweep.load_spec(raw))
    assert peak < 50 and spec.grid().shape == (10**9, 24, 10**9)


def test_lazy_axes_equal_the_eager_values():
    raw = {"name": "lazy", "seed": 7, "simulation": {"dt": 0.01, "duration": 3.0},
           "push": {"duration": 0.1, "phase": 0.5},
           "axes": {"impulse": {"start": 0.3, "stop": 77.7, "num": 97},
                    "t_mgn": {"random": {"low": 0.1, "high": 0.2}, "num": 5},
                    "stride_limits.inward": {"random": {"low": 0.1, "high": 0.15}, "num": 5}}}
    spec = sweep.load_spec(raw)
    imp, t_mgn, inward = spec.axes
    eager = np.round(np.linspace(0.3, 77.7, 97), 12)
    np.testing.assert_array_equal(imp.array, eager)
    np.testing.assert_array_equal(imp.take(np.arange(97)), eager)  # bit for bit
    rng = np.random.default_rng(7)  # the draws of the eager parser, in spec order
    np.testing.assert_array_equal(t_mgn.array, rng.uniform(0.1, 0.2, 5))
    np.testing.assert_array_equal(inward.array, rng.uniform(0.1, 0.15, 5))
    assert t_mgn.bounds == (0.1, 0.2) and len(inward) == 5


def test_a_huge_sweep_is_refused_before_anything_runs(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(ConfigError) as e:
        sweep.run_sweep(sweep.load_spec(HUGE), out)
    msg = str(e.value)
    assert "24,000,000,000 cells (1,000,000,000 x 24 over impulse, direction)" in msg
    assert "TiB of records in memory" in msg and "days on" in msg
    assert "more than this machine's memory" in msg
    assert not out.exists()


def test_above_the_limit_needs_max_cells(monkeypatch):
    raw = sweep.read_spec(HUGE)
    raw["axes"]["impulse"]["num"] = 500_000  # 12 M cells, above the 10 M LIPM limit
    spec = sweep.load_spec(raw)
    with pytest.raises(ConfigError, match=r"12,000,000 cells.*above the 10,000,000-cell limit"
                                          r".*max_cells=12000000 \(CLI: --max-cells 12000000\)"):
        sweep.run_sweep(spec, None)
    line = sweep.check_size(spec, spec.grid(), "sweep", max_cells=12_000_000)
    assert line.startswith("sweep: 12,000,000 cells") and "GiB of records" in line
    # a bisection counts its cells, and estimates all its rollouts
    raw = sweep.read_spec(HUGE)
    del raw["axes"]
    raw["boundary"] = {"axes": {"direction": {"start": -180.0, "stop": 165.0, "num": 10**8}}}
    with pytest.raises(ConfigError, match=r"100,000,000 cells.*1,000,000,000 rollouts"):
        sweep.run_boundary(sweep.load_spec(raw))


def test_the_estimate_is_printed_before_a_large_sweep(capsys):
    raw = sweep.read_spec(HUGE)
    raw["axes"]["impulse"]["num"] = 10_000
    spec = sweep.load_spec(raw)
    sweep.check_size(spec, spec.grid(), "sweep 'huge'", progress=True)
    out = capsys.readouterr().out
    assert out.startswith("estimate: sweep 'huge': 240,000 cells") and "roughly" in out


def test_cli_refuses_and_max_cells_confirms(tmp_path, monkeypatch, capsys):
    p = tmp_path / "huge.toml"
    p.write_text(HUGE)
    assert cli.main(["spec", str(p)]) == 0  # prints the spec as written; builds no axis
    assert "num = 1e9" in capsys.readouterr().out
    assert cli.main(["sweep", str(p), "--out", str(tmp_path / "h"), "--no-progress"]) == 2
    assert "24,000,000,000 cells" in capsys.readouterr().err
    # a small sweep above a (lowered) limit: refused, then run once confirmed
    monkeypatch.setitem(sweep.MAX_CELLS, "lipm", 10)
    small = tmp_path / "small.toml"
    small.write_text(HUGE.replace("num = 1e9", "num = 4").replace("num = 24", "num = 4"))
    args = ["sweep", str(small), "--out", str(tmp_path / "s"), "--no-progress", "--no-plots",
            "--chunk", "32"]
    assert cli.main(args) == 2
    assert "16 cells" in capsys.readouterr().err and not (tmp_path / "s" / "chunks").exists()
    assert cli.main(args + ["--max-cells", "16"]) == 0
    assert (tmp_path / "s" / "results.nc").exists()
