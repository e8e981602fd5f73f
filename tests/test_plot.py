"""Figures from fabricated results (no rollouts): every plot writes a PNG and a PDF."""

import numpy as np
import pytest

from capjax import plot, results, sweep

SIM = {"dt": 0.01, "duration": 3.0}


def synthetic(axes, boundary=None, push=None):
    """A sweep Dataset with plausible records: strategies engage in order with the
    impulse, falls above a direction/phase dependent threshold, a few diverged cells.
    ``push``: further [push] settings (e.g. a fixed impulse when no axis sweeps it)."""
    raw = {"name": "synthetic", "simulation": SIM, "push": {"duration": 0.1, **(push or {})},
           "axes": axes}
    spec = sweep.load_spec(raw)
    grid = spec.grid()
    _, push = grid.inputs(np.arange(grid.n_cells))
    imp = (push.magnitude * push.duration).reshape(grid.shape)
    ang = push.direction.reshape(grid.shape)
    thr = 40.0 + 25.0 * np.cos(ang) ** 2 + 5.0 * np.sin(push.onset.reshape(grid.shape))
    fell = imp > thr
    data = {
        "fell": fell, "detected": imp > thr - 3.0,
        "t_fall": np.where(fell, 2.0, np.nan).astype(np.float32),
        "t_detect": np.where(imp > thr - 3.0, 1.5, np.nan).astype(np.float32),
        "margin": ((thr - imp) / 200.0).astype(np.float32),
        "margin_after_push": ((thr - imp) / 200.0).astype(np.float32),
        "zmp_saturation": np.zeros(grid.shape, np.float32),
        "step_shift": np.clip((imp - 10.0) / 100.0, 0, 0.25).astype(np.float32),
        "time_shortened": np.clip((imp - 20.0) / 100.0, 0, 0.7).astype(np.float32),
        "time_extended": np.zeros(grid.shape, np.float32),
        "cmp_offset": np.clip((imp - 30.0) / 300.0, 0, 0.05).astype(np.float32),
        "am_request": np.clip((imp - 30.0) / 200.0, 0, 0.08).astype(np.float32),
        "push_step": np.ones(grid.shape, np.int32),
        "shift_step1": np.clip((imp - 10.0) / 100.0, 0, 0.25).astype(np.float32),
        "shift_step2": np.zeros(grid.shape, np.float32),
        "time_change_step1": -np.clip((imp - 20.0) / 100.0, 0, 0.7).astype(np.float32),
        "time_change_step2": np.zeros(grid.shape, np.float32),
        "theta_max": np.zeros(grid.shape, np.float32),
        "n_steps": np.full(grid.shape, 3, np.int32),
        "diverged": np.zeros(grid.shape, bool),
    }
    data["lead_time"] = np.where(fell, 0.5, np.nan).astype(np.float32)
    data["diverged"].flat[::97] = True
    return results.build_dataset(spec, grid, data, {"compile_time_s": 1.0, "run_time_s": 1.0})


def synthetic_boundary():
    raw = {"name": "b", "simulation": SIM,
           "boundary": {"high": 100.0, "tol": 0.5, "axes": {
               "direction": {"start": -180.0, "stop": 165.0, "num": 24},
               "support": {"values": ["right", "left"]},
               "strategy_set": {"values": ["zmp", "position", "full"]}}}}
    spec = sweep.load_spec(raw)
    grid = spec.boundary_grid()
    d = np.deg2rad(grid.coords()["direction"][1])[:, None, None]
    k = np.array([1.0, 1.5, 2.5])[None, None, :]
    best = (20 + 10 * np.cos(d) ** 2) * k * np.ones(grid.shape)
    data = {"max_impulse": best, "bracket": best + 0.5,
            "recovers_at_high": np.zeros(grid.shape, bool),
            "falls_at_low": np.zeros(grid.shape, bool), "diverged": np.zeros(grid.shape, bool)}
    return results.build_boundary_dataset(spec, grid, data, {"compile_time_s": 0.0,
                                                             "run_time_s": 1.0})


def _check(paths, *names):
    got = {p.name for p in paths}
    for n in names:
        for ext in ("png", "pdf"):
            assert f"{n}.{ext}" in got, (n, got)
    for p in paths:
        assert p.stat().st_size > 1000


def test_region_from_boundary_and_from_grid(tmp_path):
    bd = synthetic_boundary()
    _check(plot.plot_region(bd, tmp_path / "region"), "region")
    ds = synthetic({"direction": {"start": -180.0, "stop": 150.0, "num": 12},
                    "impulse": {"start": 0.0, "stop": 90.0, "num": 10},
                    "strategy_set": {"values": ["zmp", "full"]}})
    _check(plot.plot_region(ds, tmp_path / "grid_region"), "grid_region")
    with pytest.raises(ValueError):
        plot.plot_region(ds.isel(direction=0, drop=True), tmp_path / "x")


def test_all_plots_of_an_impulse_by_phase_sweep(tmp_path):
    ds = synthetic({"impulse": {"start": 0.0, "stop": 90.0, "num": 31},
                    "phase": {"start": 0.0, "stop": 1.0, "num": 11},
                    "support": {"values": ["right", "left"]}})
    paths = plot.plot_all(ds, tmp_path)
    _check(paths, "heatmap_margin", "heatmap_outcome", "strategy_map", "regimes",
           "fall_detection")
    assert not any(p.name.startswith("region") for p in paths)  # no direction axis


def test_one_dimensional_sweep_and_boundary_only(tmp_path):
    ds = synthetic({"impulse": {"start": 0.0, "stop": 90.0, "num": 46}})
    paths = plot.plot_all(ds, tmp_path / "a")
    _check(paths, "regimes", "fall_detection")
    _check(plot.plot_all(None, tmp_path / "b", boundary=synthetic_boundary()), "region")


def test_regime_boundaries_are_runs():
    x = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    runs = plot.regime_boundaries(x, np.array([0, 0, 1, 1, 4]))
    assert [r[2] for r in runs] == [0, 1, 4]
    assert runs[1][0] == pytest.approx(1.5) and runs[2][0] == pytest.approx(3.5)


def test_outcome_polar_map_of_a_one_size_sweep(tmp_path):
    """The JAXON 500 N study's shape: one push size over direction x phase x AM switch."""
    ds = synthetic({"direction": {"start": -180.0, "stop": 135.0, "num": 8},
                    "phase": {"values": [0.1, 0.4, 0.7, 0.95]},
                    "strategies.angular_momentum": {"values": [1.0, 0.0]}}, push={"impulse": 50.0})
    assert ds["fell"].any() and not ds["fell"].all()
    paths = plot.plot_all(ds, tmp_path)
    _check(paths, "outcome_polar")
    assert {p.stem for p in paths} == {"outcome_polar"}
    with pytest.raises(ValueError, match="onset' or 'phase"):
        plot.plot_outcome_polar(ds.isel(phase=0, drop=True), tmp_path / "x")


def test_margin_heat_map_shows_diverged_cells_in_their_own_colour(tmp_path, monkeypatch):
    """A diverged cell has no margin; it must not look like margin 0 (white in RdBu)."""
    from matplotlib.colors import to_rgba
    ds = synthetic({"impulse": {"start": 0.0, "stop": 90.0, "num": 31},
                    "phase": {"start": 0.0, "stop": 1.0, "num": 11}})
    assert int(ds["diverged"].sum()) > 0
    figs = []
    save = plot._save
    monkeypatch.setattr(plot, "_save", lambda fig, stem, formats=plot.FORMATS:
                        (figs.append((stem.name, fig)), save(fig, stem, formats))[1])
    plot.plot_heatmaps(ds, tmp_path)
    fig = dict(figs)["heatmap_margin"]
    assert fig.axes[0].get_facecolor() == to_rgba(plot.DIVERGED_COLOR)
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    assert any(t.startswith(f"diverged ({int(ds['diverged'].sum())}") for t in labels)


def _cells(**cols):
    """Hand-made cells along the impulse (cell 0 unpushed): the strategy records given,
    the rest zero / False."""
    n = len(next(iter(cols.values())))
    zero = {"step_shift": np.zeros(n), "time_shortened": np.zeros(n),
            "time_extended": np.zeros(n), "am_request": np.zeros(n), "cmp_offset": np.zeros(n),
            "margin": np.zeros(n), "detected": np.zeros(n, bool), "fell": np.zeros(n, bool),
            "diverged": np.zeros(n, bool)}
    import xarray as xr
    return xr.Dataset({k: ("impulse", np.asarray(cols.get(k, v))) for k, v in zero.items()},
                      coords={"impulse": np.arange(n, dtype=float)}, attrs={"dt_s": 0.005})


def test_strategy_categories_are_the_papers_in_its_order():
    assert results.STRATEGY_CATEGORIES == ("ZMP only", "landing position", "position + timing",
                                           "+ angular momentum", "fall detected",
                                           "fell (not detected)")
    # unpushed (its values set the baseline), then: ZMP only below the thresholds; shift
    # only; timing only; shift and timing; AM alone; AM with shift and timing; detected
    # and fell; detected and recovered; fell undetected (with AM); diverged
    ds = _cells(
        step_shift=[0.002, 0.0025, 0.01, 0.0, 0.01, 0.0, 0.01, 0.01, 0.0, 0.01, 0.01],
        time_shortened=[0.0, 0.004, 0.0, 0.05, 0.05, 0.0, 0.05, 0.0, 0.0, 0.0, 0.0],
        time_extended=[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        am_request=[0.001, 0.005, 0.0, 0.0, 0.0, 0.02, 0.02, 0.0, 0.0, 0.02, 0.0],
        detected=[False] * 7 + [True, True, False, False],
        fell=[False] * 7 + [True, False, True, False],
        diverged=[False] * 10 + [True])
    code = results.strategy_used(ds).values
    np.testing.assert_array_equal(code, [0, 0, 1, 2, 2, 3, 3, 4, 4, 5, -1])
    th = results.engagement_thresholds(ds)
    # each threshold is the tolerance above the unpushed cell: shift 1 mm over 2 mm, a tick
    # (5 ms) over 0 / 10 ms, AM 5 mm over 1 mm
    assert th["step_shift"] == pytest.approx(0.003)
    assert th["time_shortened"] == pytest.approx(0.005)
    assert th["time_extended"] == pytest.approx(0.015)
    assert th["am_request"] == pytest.approx(0.006)
    note = results.thresholds_note(ds)
    assert "unpushed" in note and "landing shift > 3.0 mm" in note
    assert "5 ms (shortened) / 15 ms (extended)" in note and "AM request > 6.0 mm" in note


def test_strategy_map_and_regimes_use_the_categories_and_state_the_thresholds(
        tmp_path, monkeypatch):
    ds = synthetic({"impulse": {"start": 0.0, "stop": 90.0, "num": 31},
                    "phase": {"start": 0.0, "stop": 1.0, "num": 11}})
    ds["fell"] = ds["fell"] & (ds["impulse"] < 85)  # falls at the top escape the detector
    ds["detected"] = ds["detected"] & (ds["impulse"] < 85)
    ds["fell"] = ds["fell"] | (ds["impulse"] >= 85)
    figs = {}
    save = plot._save
    monkeypatch.setattr(plot, "_save", lambda fig, stem, formats=plot.FORMATS:
                        (figs.__setitem__(stem.name, fig), save(fig, stem, formats))[1])
    plot.plot_strategy_map(ds, tmp_path / "strategy_map")
    plot.plot_regimes(ds, tmp_path / "regimes")
    note = results.thresholds_note(ds, sep="\n")
    for name in ("strategy_map", "regimes"):
        leg = figs[name].legends[0]
        labels = [t.get_text() for t in leg.get_texts()]
        want = [c for c in results.STRATEGY_CATEGORIES if c in labels]
        assert labels[:len(want)] == want  # in the paper's order
        assert {"ZMP only", "landing position", "position + timing", "+ angular momentum",
                "fall detected", "fell (not detected)"} <= set(labels), (name, labels)
        title = leg.get_title().get_text()
        assert "unpushed" in title and "landing shift >" in title and "AM request >" in title
    assert note in figs["strategy_map"].legends[0].get_title().get_text()
