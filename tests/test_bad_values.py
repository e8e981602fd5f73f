"""Issue 21.1 and 20.4: values that were accepted and silently meaningless now raise a
ConfigError naming the spec key and its allowed range (or warn, where legal but suspicious).

Nothing here runs a rollout: every check happens when the spec, config or push is built.
"""

import math
import warnings

import numpy as np
import pytest

import capjax as cj
from capjax import results, sweep
from capjax.errors import ConfigError, ConfigWarning, RobotModelError


def lipm_raw(**over):
    """A 16-cell LIPM spec (as test_sweep's); ``over`` replaces or merges top-level tables."""
    raw = {"name": "bad", "robot": "chidori", "plant": "lipm",
           "simulation": {"dt": 0.01, "duration": 3.0},
           "push": {"duration": 0.1, "phase": 0.5, "step": 0},
           "axes": {"direction": {"values": [0.0, 90.0]},
                    "impulse": {"start": 5.0, "stop": 75.0, "num": 8}}}
    for k, v in over.items():
        raw[k] = v
    return raw


def _error(raw) -> str:
    with pytest.raises(ConfigError) as e:
        sweep.load_spec(raw)
    return str(e.value)


# ---- pushes that never happen ------------------------------------------------------------

def test_onset_after_the_rollout_ends_is_an_error():
    msg = _error(lipm_raw(push={"duration": 0.1, "onset": 100.0}))
    assert "push.onset = 100 s" in msg and "simulation.duration = 3 s" in msg
    assert "before the end of the rollout" in msg


def test_an_onset_axis_after_the_end_names_the_axis():
    raw = lipm_raw(push={"duration": 0.1})
    raw["axes"]["onset"] = {"values": [1.0, 4.0]}
    assert "axes.onset = 4 s" in _error(raw)


def test_a_late_support_step_is_an_error():
    msg = _error(lipm_raw(push={"duration": 0.1, "phase": 0.5, "step": 10}))
    assert "push.step 10" in msg and "25.08 s" in msg and "simulation.duration = 3 s" in msg


def test_a_rollout_ending_before_the_onset_is_an_error():
    # phase 0.5 of the first right support: onset 0.6 + 0.5 x 0.96 = 1.08 s
    msg = _error(lipm_raw(simulation={"dt": 0.01, "duration": 1.0}))
    assert "push onset 1.08 s" in msg and "simulation.duration = 1 s" in msg


def test_a_push_cut_short_by_the_end_warns():
    with pytest.warns(ConfigWarning, match=r"push\.duration = 0\.1 s.*cut short"):
        sweep.load_spec(lipm_raw(simulation={"dt": 0.01, "duration": 1.12}))


def test_a_zero_duration_push_is_an_error():
    msg = _error(lipm_raw(push={"duration": 0.0, "phase": 0.5}))
    assert "push.duration: 0 s must be > 0 s" in msg
    raw = lipm_raw()
    raw["axes"]["duration"] = {"values": [0.0, 0.1]}
    assert "axes.duration: 0 s must be > 0 s" in _error(raw)


def test_onset_beyond_a_lipm_config_is_an_error_in_the_api():
    cfg = cj.LipmConfig(dt=0.01, duration=2.0)
    with pytest.raises(ConfigError, match=r"push\.onset = 5 s must be before the end.*"
                                          r"LipmConfig\.duration = 2 s"):
        cj.simulate(cj.ControllerParams(), cj.GaitParams(), cj.Push(onset=5.0), cfg)


# ---- [simulation] of the LIPM ------------------------------------------------------------

def test_a_tick_longer_than_the_rollout_is_an_error():
    msg = _error(lipm_raw(simulation={"dt": 10.0, "duration": 5.0}))
    assert "simulation.dt = 10 s must be at most simulation.duration = 5 s" in msg
    with pytest.raises(ConfigError, match=r"LipmConfig\.dt = 10 s must be at most"):
        cj.LipmConfig(dt=10.0, duration=5.0)


def test_a_coarse_tick_warns():
    with pytest.warns(ConfigWarning, match=r"simulation\.dt = 0\.1 s is coarser"):
        sweep.load_spec(lipm_raw(simulation={"dt": 0.1, "duration": 3.0}))


@pytest.mark.parametrize("value", [0.0, float("nan"), float("inf"), -1.0])
def test_zero_nan_or_negative_duration_is_not_called_negative(value):
    msg = _error(lipm_raw(simulation={"dt": 0.01, "duration": value}))
    assert msg.startswith("simulation.duration = ")
    assert ("finite" in msg) if not math.isfinite(value) else ("must be > 0" in msg)
    assert "negative duration" not in msg


def test_standing_through_the_whole_rollout_warns():
    raw = lipm_raw(simulation={"dt": 0.01, "duration": 3.0, "standing_time": 3.0},
                   push={"duration": 0.1, "onset": 1.0})
    with pytest.warns(ConfigWarning, match=r"simulation\.standing_time = 3 s.*never takes a step"):
        sweep.load_spec(raw)


# ---- directions, bisection ---------------------------------------------------------------

def test_direction_is_checked_in_degrees():
    msg = _error(lipm_raw(push={"duration": 0.1, "phase": 0.5, "direction": 6000.0},
                          axes={"impulse": {"values": [1.0]}}))
    assert "push.direction: 6000 deg must be in [-360, 360] deg" in msg
    raw = lipm_raw()
    raw["axes"]["direction"] = {"start": -180.0, "stop": 6000.0, "num": 5}
    assert "axes.direction: 6000 deg" in _error(raw)
    # the API's Push takes radians: 90 there is 90 rad (a degree value by mistake)
    with pytest.raises(ConfigError, match=r"Push\.direction = 90 .*rad"):
        cj.Push(direction=90.0).validate()
    cj.Push(direction=-math.pi).validate()


def test_a_tolerance_below_float_resolution_is_an_error():
    raw = lipm_raw(boundary={"over": "impulse", "low": 0.0, "high": 80.0, "tol": 1e-300,
                             "axes": {"direction": {"values": [0.0]}}})
    msg = _error(raw)
    assert "boundary.tol = 1e-300 N s must be in [4.77e-06, 80]" in msg
    raw["boundary"]["tol"] = 200.0
    assert "boundary.tol = 200" in _error(raw)
    raw["boundary"]["tol"] = 0.5
    assert sweep.load_spec(raw).boundary.n_iter == 8


# ---- [simulation] of the full body (MjxConfig: built, never compiled) --------------------

def mjx_raw(**sim):
    return {"name": "bad", "robot": "chidori", "plant": "mjx",
            "simulation": {"duration": 3.0, **sim},
            "push": {"duration": 0.1, "phase": 0.5, "step": 0},
            "axes": {"impulse": {"values": [10.0]}}}


@pytest.mark.parametrize("key,value,needle", [
    ("fall_com_ratio", 2.0, "simulation.fall_com_ratio = 2.0 must be in (0, 1)"),
    ("fall_com_ratio", 0.0, "simulation.fall_com_ratio = 0.0 must be in (0, 1)"),
    ("swing_height", float("nan"), "simulation.swing_height = nan must be a finite number"),
    ("swing_height", -0.5, "simulation.swing_height = -0.5 m must be finite and in (0, 0.5]"),
    ("am_weight_on", -1.0, "simulation.am_weight_on = -1.0 must be finite and >= 0"),
    ("ik_iterations", 0, "simulation.ik_iterations = 0 must be an integer >= 1"),
    ("decimation", 1e6, "simulation.decimation = 1000000: the control period"),
    ("standing_time", 100.0, "simulation.standing_time 100 s"),  # the push is after the end
    ("swing_gain", -1.0, "simulation.swing_gain = -1.0 1/s must be finite and > 0"),
])
def test_bad_mjx_simulation_values(key, value, needle):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConfigWarning)  # standing_time 100: also warned
        msg = _error(mjx_raw(**{key: value}))
    assert needle in msg


def test_mjx_config_names_its_fields():
    from capjax.plants.mjx import MjxConfig
    with pytest.raises(ConfigError, match=r"MjxConfig\.fall_com_ratio = 2"):
        MjxConfig(fall_com_ratio=2.0)
    with pytest.raises(ConfigError, match=r"MjxConfig\.duration = '4' must be a number"):
        MjxConfig(duration="4")
    with pytest.warns(ConfigWarning, match=r"MjxConfig\.standing_time = 5 s"):
        MjxConfig(duration=4.0, standing_time=5.0)


# ---- robot spec against its MJCF ---------------------------------------------------------

def test_robot_mass_must_match_the_mjcf(tmp_path):
    from capjax import robots
    src = robots.ROBOTS_DIR / "chidori" / "spec.toml"
    text = src.read_text().replace("mass = 67.0", "mass = 20.0")
    text = text.replace('mjcf = "chidori.xml"',
                        f'mjcf = "{(src.parent / "chidori.xml").resolve().as_posix()}"')
    p = tmp_path / "spec.toml"
    p.write_text(text)
    with pytest.raises(RobotModelError, match=r"mass = 20 kg, but the bodies of chidori\.xml "
                                              r"weigh 67 kg: they must agree within 2%"):
        robots.load_robot(p)


# ---- render --cell (issue 20.4) ----------------------------------------------------------

@pytest.fixture(scope="module")
def results_nc(tmp_path_factory):
    """A sweep's results.nc written from made-up records (no rollout)."""
    raw = lipm_raw()
    raw["axes"] = {"direction": {"start": -180.0, "stop": 172.5, "num": 48},
                   "impulse": {"start": 0.0, "stop": 30.0, "num": 7}}
    spec = sweep.load_spec(raw)
    grid = spec.grid()
    data = {k: np.zeros(grid.shape, bool if k in ("fell", "detected", "diverged") else float)
            for k in sweep.RECORD_FIELDS}
    ds = results.build_dataset(spec, grid, data, {"compile_time_s": 0.0})
    return results.save_results(ds, tmp_path_factory.mktemp("cell") / "results.nc")


@pytest.mark.parametrize("sel,needle", [
    ({"impulse": "99", "direction": "0"},
     "--cell impulse=99 N s is not a grid value (outside the grid: impulse has 7 value(s) "
     "from 0 to 30 N s); nearest: 25 (#5) or 30 (#6)"),
    ({"impulse": "12", "direction": "0"}, "nearest: 10 (#2) or 15 (#3)"),
    ({"impulse": "10", "direction": "abc"},
     "--cell direction='abc' is not a number: direction has 48 value(s) from -180 to 172.5 deg"),
    ({"impulse": "10", "direction": "9999"}, "--cell direction=9999 deg is not a grid value"),
    ({"impulse": "10", "direction": "nan"}, "is not a finite number"),
    ({"impulse": "#x", "direction": "0"}, "#INDEX takes an integer in 0..6"),
])
def test_render_cell_refuses_values_off_the_grid(results_nc, sel, needle):
    from capjax import render
    with pytest.raises(ConfigError) as e:
        render.cell_inputs(results_nc, sel)
    assert needle in str(e.value)


def test_render_cell_takes_grid_values_to_round_off(results_nc):
    from capjax import render
    _, _, push = render.cell_inputs(results_nc, {"impulse": "10", "direction": "172.5"})
    assert float(push.magnitude) * float(push.duration) == pytest.approx(10.0)
    assert np.rad2deg(float(push.direction)) == pytest.approx(172.5)
    # a grid value as a printout rounds it (6 significant digits) matches; a value between
    # two grid values does not
    _, _, push = render.cell_inputs(results_nc, {"impulse": "5.000001", "direction": "-165"})
    assert np.rad2deg(float(push.direction)) == pytest.approx(-165.0)
    with pytest.raises(ConfigError, match="nearest: 5 "):
        render.cell_inputs(results_nc, {"impulse": "5.01", "direction": "-165"})
