"""The LIPM overlay on a full-body region plot (issue 19): the LIPM run with the full-body
study's resolved parameters, drawn dashed over the measured region. No full-body rollout
runs: the "full-body" results are a LIPM sweep relabelled as plant "mjx"."""

import dataclasses

import numpy as np
import pytest

from capjax import cli, plot, results, sweep
from capjax.params import ControllerParams
from capjax.plants.mjx import controller_params_for, gait_params_for
from capjax.robots import load_robot

AXES = {"direction": {"start": -180.0, "stop": 90.0, "num": 4},
        "impulse": {"start": 0.0, "stop": 40.0, "num": 5}}


def mjx_raw(**over):
    return {"name": "fb", "robot": "chidori", "plant": "mjx", "simulation": {"duration": 3.0},
            "params": {"stride_limits": {"forward": 0.3}},
            "push": {"duration": 0.1, "support": "right", "phase": 0.5}, "axes": AXES, **over}


@pytest.fixture(scope="module")
def mjx_spec():
    return sweep.load_spec(mjx_raw())  # (parses and loads the robot model; compiles nothing)


@pytest.fixture(scope="module")
def independent(mjx_spec):
    """The LIPM sweep written by hand from the robot's own parameters (not through
    lipm_counterpart), and its grid boundary."""
    robot = load_robot("chidori")
    params = controller_params_for(robot, stride_limits=dataclasses.replace(
        controller_params_for(robot).stride_limits, forward=0.3))
    raw = {"name": "by_hand", "robot": "chidori", "plant": "lipm",
           "simulation": {"dt": 0.002, "duration": 3.0, "standing_time": 1.0},
           "gait": dataclasses.asdict(gait_params_for(robot)),
           "params": {k: (list(v) if isinstance(v, tuple) else v)
                      for k, v in dataclasses.asdict(params).items()},
           "push": mjx_raw()["push"], "axes": AXES}
    ds = sweep.run_sweep(sweep.load_spec(raw), None, progress=False)
    return ds, results.boundary_from_grid(ds)


@pytest.fixture(scope="module")
def overlay(mjx_spec):
    return sweep.lipm_region(mjx_spec)


def fake_fullbody(ds, spec):
    """LIPM results posing as a full-body sweep of ``spec`` that falls above 20 N s."""
    fb = ds.copy()
    fb.attrs.update(plant="mjx", spec=spec.to_toml())
    fb["fell"] = fb["fell"] | (fb["impulse"] > 20.0)
    return fb


def capture_figures(monkeypatch):
    figs = {}
    save = plot._save
    monkeypatch.setattr(plot, "_save", lambda fig, stem, formats=plot.FORMATS:
                        (figs.__setitem__(stem.name, fig), save(fig, stem, formats))[1])
    return figs


def test_counterpart_takes_the_robots_parameters_not_the_lipm_defaults(mjx_spec):
    lspec = sweep.lipm_counterpart(mjx_spec)
    robot = load_robot("chidori")
    assert lspec.plant == "lipm"
    assert lspec.params == mjx_spec.params and lspec.gait == mjx_spec.gait
    assert lspec.params.stride_limits.forward == 0.3  # the spec's [params] on top
    assert lspec.params.com_height == pytest.approx(robot.model_com_height)
    assert lspec.params.sole.front == pytest.approx(robot.sole.front)
    assert (lspec.params.sole.front, lspec.params.t_min) != (ControllerParams().sole.front,
                                                             ControllerParams().t_min)
    assert lspec.config.dt == pytest.approx(mjx_spec.config.dt)
    assert lspec.config.standing_time == pytest.approx(mjx_spec.config.standing_time)
    assert sweep.load_spec(lspec.to_toml()) == lspec  # a spec that reloads as itself
    with pytest.raises(sweep.ConfigError, match="plant = 'mjx'"):
        sweep.lipm_counterpart(lspec)


def test_overlay_equals_an_independent_lipm_sweep(overlay, independent):
    _, largest = independent
    np.testing.assert_array_equal(overlay["lipm_largest"].values, largest.values)
    assert overlay["lipm_largest"].attrs["units"] == "N s"
    assert "LIPM" in overlay["lipm_largest"].attrs["long_name"]
    np.testing.assert_array_equal(overlay["lipm_topped_out"].values, largest.values >= 40.0)
    assert overlay.attrs["source_study"] == sweep.study_hash(sweep.load_spec(mjx_raw()))
    assert "mass" in overlay.attrs["params_note"] and "chidori" in overlay.attrs["params_note"]


def test_region_plot_draws_the_lipm_curve(overlay, independent, mjx_spec, tmp_path, monkeypatch):
    ds, largest = independent
    fb = fake_fullbody(ds, mjx_spec)
    figs = capture_figures(monkeypatch)
    plot.plot_all(fb, tmp_path, lipm=overlay)
    ax = figs["region"].axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert plot.LIPM_LABEL in lines
    o = np.argsort(largest["direction"].values)
    r = lines[plot.LIPM_LABEL].get_ydata()
    np.testing.assert_allclose(r[:len(o)], largest.values[o])
    measured = results.boundary_from_grid(fb)
    assert (measured.values <= 20.0).all() and not np.array_equal(measured.values, largest.values)
    text = " ".join(t.get_text() for t in figs["region"].texts)
    assert "chidori's controller parameters" in text
    topped = int((largest.values >= 40.0).sum())
    assert 0 < topped < 4  # (40 N s recovered forward and back, not to the right)
    # the grid ran out before the LIPM fell: said, and marked
    assert f"{topped} of 4 LIPM values are the top of its grid" in text
    legend = [t.get_text() for leg in figs["region"].legends for t in leg.get_texts()]
    assert any("up to 40 N s (at least)" in t for t in legend)
    # a boundary region takes a boundary overlay only
    with pytest.raises(ValueError, match="source='boundary'"):
        plot.plot_all(None, tmp_path, boundary=_boundary_like(fb), lipm=overlay)


def _boundary_like(fb):
    bd = results.boundary_from_grid(fb).to_dataset(name="max_impulse")
    bd.attrs.update(fb.attrs, kind="boundary", over="impulse")
    return bd


def test_lipm_results_get_no_overlay(independent, overlay, tmp_path, monkeypatch):
    ds, _ = independent
    figs = capture_figures(monkeypatch)
    plot.plot_all(ds, tmp_path)
    assert plot.LIPM_LABEL not in [ln.get_label() for ln in figs["region"].axes[0].get_lines()]
    with pytest.raises(ValueError, match="itself a LIPM result"):
        plot.plot_region(ds, tmp_path / "r", lipm=overlay)
    lspec = sweep.load_spec(ds.attrs["spec"])
    assert cli._lipm_overlay(lspec, ds, None, tmp_path) is None
    assert not (tmp_path / "lipm_region.nc").exists()


def test_capjax_plot_overlays_and_opts_out(independent, mjx_spec, tmp_path, monkeypatch):
    ds, largest = independent
    rpath = results.save_results(fake_fullbody(ds, mjx_spec), tmp_path / "results.nc")
    figs = capture_figures(monkeypatch)
    assert cli.main(["plot", str(rpath), "--out", str(tmp_path / "off"),
                     "--no-lipm-overlay"]) == 0
    assert not (tmp_path / "off" / "lipm_region.nc").exists()
    assert plot.LIPM_LABEL not in [ln.get_label() for ln in figs["region"].axes[0].get_lines()]
    assert cli.main(["plot", str(rpath), "--out", str(tmp_path / "on")]) == 0
    saved = results.load_results(tmp_path / "on" / "lipm_region.nc")
    np.testing.assert_array_equal(saved["lipm_largest"].values, largest.values)
    assert saved["lipm_topped_out"].dtype == bool
    assert plot.LIPM_LABEL in [ln.get_label() for ln in figs["region"].axes[0].get_lines()]


def test_boundary_source_bisects_and_says_where_it_topped_out(tmp_path, monkeypatch):
    """A full-body boundary.nc gets the LIPM's bisection of the same [boundary]."""
    raw = mjx_raw(boundary={"high": 30.0, "tol": 2.0, "axes": {
        "direction": {"start": -180.0, "stop": 90.0, "num": 4}}})
    spec = sweep.load_spec(raw)
    lip = sweep.lipm_region(spec, "boundary")
    assert lip.attrs["source"] == "boundary" and lip.attrs["size_max"] == 30.0
    by_hand = sweep.run_boundary(sweep.lipm_counterpart(spec), progress=False)
    np.testing.assert_array_equal(lip["lipm_largest"].values, by_hand["max_impulse"].values)
    np.testing.assert_array_equal(lip["lipm_topped_out"].values,
                                  by_hand["recovers_at_high"].values)
    assert lip["lipm_topped_out"].any()  # 30 N s forward is within the LIPM's reach
    with pytest.raises(sweep.ConfigError, match="source is 'grid' or 'boundary'"):
        sweep.lipm_region(spec, "bisection")


def test_lipm_spec_of_another_robot_is_that_robots_point_mass():
    """plant = "lipm" with robot = "jaxon" runs JAXON's controller parameters (those its
    full-body sweep uses), not CHIDORI-F's defaults; robot = "chidori" keeps the paper's."""
    base = {"plant": "lipm", "axes": {"impulse": {"values": [10.0]}}}
    jax_spec = sweep.load_spec({"name": "j", "robot": "jaxon", **base})
    r = load_robot("jaxon")
    assert jax_spec.params == controller_params_for(r)
    assert jax_spec.gait == gait_params_for(r)
    assert jax_spec.params.mass == pytest.approx(127.0)
    assert sweep.load_spec({"name": "c", "robot": "chidori", **base}).params == ControllerParams()


def test_jaxon_point_mass_needs_angular_momentum_for_late_pushes():
    """The paper's JAXON push (500 N x 0.1 s on the upper body, Fig. 6) on JAXON's point mass:
    late in right single support the landing is frozen and the stride limit binds at the
    next step, and only the CMP shift of the angular-momentum strategy saves it; early
    pushes are recovered by stepping alone."""
    raw = {"name": "j500", "robot": "jaxon", "plant": "lipm",
           "simulation": {"duration": 6.0}, "gait": {"step_time": 1.2, "ds_ratio": 0.2},
           "params": {"strategies": {"fall_mode": 0.0}},
           "push": {"magnitude": 500.0, "duration": 0.1, "support": "right", "step": 0},
           "axes": {"direction": {"values": [0.0, 180.0]}, "phase": {"values": [0.3, 0.85]},
                    "strategies.angular_momentum": {"values": [1.0, 0.0]}}}
    ds = sweep.run_sweep(sweep.load_spec(raw), None, progress=False)
    fell = ds["fell"].transpose("direction", "phase", "strategies.angular_momentum").values
    assert not fell[:, 0, :].any()          # phase 0.3: recovered with or without AM
    assert not fell[:, 1, 0].any()          # phase 0.85, AM on: recovered
    assert fell[:, 1, 1].all()              # phase 0.85, AM off: falls
