"""Sweep specs, chunked/resumable execution, bisection boundary, results I/O, aggregates.

Every rollout here uses one LipmConfig (dt 0.01 s, 3 s) and one chunk size (32 cells), so
the whole file compiles the batched closed loop once (plus one single rollout).
"""

import numpy as np
import pytest
import xarray as xr

import capjax as cj
from capjax import results, sweep
from capjax.errors import ConfigError

CHUNK = 32
SIM = {"dt": 0.01, "duration": 3.0}


def tiny_raw(**over):
    raw = {
        "name": "tiny", "robot": "chidori", "plant": "lipm", "seed": 1,
        "simulation": dict(SIM),
        "push": {"duration": 0.1, "phase": 0.5, "step": 0},
        "axes": {"direction": {"values": [0.0, 90.0, 180.0, -90.0]},
                 "impulse": {"start": 5.0, "stop": 75.0, "num": 8},
                 "support": {"values": ["right", "left"]}},
    }
    raw.update(over)
    return raw


TOML = """
name = "t"
robot = "jaxon"
seed = 3
[simulation]
dt = 0.01
duration = 3.0
[params]
t_min = 0.6
[params.stride_limits]
forward = 0.3
[push]
direction = 10.0
duration = 0.1
[axes]
impulse = {start = 0.0, stop = 40.0, num = 5}
"stride_limits.inward" = {random = {low = 0.1, high = 0.2}, num = 3}
t_mgn = {random = {low = 0.1, high = 0.2}, num = 3}
strategy_set = {values = ["zmp", "full"]}
"""


# ---- specs ---------------------------------------------------------------------------------

def test_spec_parses_dumps_and_reloads_equal(tmp_path):
    s = sweep.load_spec(TOML)
    assert s.robot == "jaxon" and s.params.t_min == 0.6 and s.params.stride_limits.forward == 0.3
    assert s.config.dt == 0.01 and s.config.duration == 3.0
    g = s.grid()
    assert g.dims == ("impulse", "sample", "strategy_set") and g.shape == (5, 3, 2)
    again = sweep.load_spec(s.to_toml())
    assert again == s
    np.testing.assert_array_equal(again.grid().coords()["t_mgn"][1], g.coords()["t_mgn"][1])
    p = tmp_path / "s.toml"
    p.write_text(s.to_toml())
    assert sweep.load_spec(p) == s


def test_yaml_spec_equals_toml(tmp_path):
    yaml = pytest.importorskip("yaml")
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(tiny_raw()))
    assert sweep.load_spec(p) == sweep.load_spec(tiny_raw())


def test_random_axes_use_the_seed_and_share_the_sample_dimension():
    a, b = sweep.load_spec(TOML), sweep.load_spec(TOML)
    va = a.grid().coords()["stride_limits.inward"][1]
    np.testing.assert_array_equal(va, b.grid().coords()["stride_limits.inward"][1])
    assert np.all((va >= 0.1) & (va < 0.2)) and len(set(va)) == 3
    c = sweep.load_spec(TOML.replace("seed = 3", "seed = 4"))
    assert not np.array_equal(va, c.grid().coords()["stride_limits.inward"][1])
    # the params of cell (impulse 0, sample 2, strategy "full") carry sample 2's draws
    params, push = a.grid().inputs(np.array([2 * 2 + 1]))
    assert params.stride_limits.inward[0] == va[2]
    assert params.strategies.angular_momentum[0] == 1.0


def test_phase_maps_to_onset_per_support_and_step():
    raw = tiny_raw(axes={"phase": {"values": [0.0, 0.5]}, "support": {"values": ["right", "left"]},
                         "step": {"values": [0, 1]}, "impulse": {"values": [10.0]}},
                   simulation={**SIM, "duration": 6.0})  # the latest onset, 4.68 s, is in it
    s = sweep.load_spec(raw)
    g = s.grid()
    _, push = g.inputs(np.arange(g.n_cells))
    on = push.onset.reshape(g.shape)[..., 0]
    t_ss, T, st = s.gait.t_ss, s.gait.step_time, s.config.standing_time
    assert on[0, 0, 0] == pytest.approx(st)                     # first right support
    assert on[1, 0, 0] == pytest.approx(st + 0.5 * t_ss)
    assert on[1, 1, 0] == pytest.approx(st + T + 0.5 * t_ss)      # first left support
    assert on[1, 0, 1] == pytest.approx(st + 2 * T + 0.5 * t_ss)  # second right support
    np.testing.assert_allclose(push.magnitude, 100.0)            # 10 N s / 0.1 s


def test_strategy_sets_are_cumulative():
    order = ["zmp", "position", "timing", "momentum", "full"]
    vals = [np.array(sweep.STRATEGY_SETS[k]) for k in order]
    for a, b in zip(vals, vals[1:]):
        assert np.all(b >= a) and b.sum() == a.sum() + 1


@pytest.mark.parametrize("change,needle", [
    ({"axes": {"bogus": {"values": [1.0]}}}, "bogus"),
    ({"axes": {"impulse": {"start": 0.0, "stop": 1.0, "num": 0}}}, "impulse"),
    ({"axes": {"impulse": {"values": []}}}, "impulse"),
    ({"axes": {"impulse": {"random": {"low": 2.0, "high": 1.0}, "num": 3}}}, "impulse"),
    ({"axes": {"impulse": {"values": [1.0]}, "duration": {"values": [-0.1]}}}, "duration"),
    ({"push": {"duration": -0.1}}, "duration"),
    ({"simulation": {"dt": 0.01, "duration": -1.0}}, "duration"),
    ({"robot": "atlas"}, "atlas"),
    ({"plant": "mjx"}, "mjx"),  # the LIPM's dt 0.01 s is not the robot's 2 ms step
    ({"plant": "bullet"}, "bullet"),
    ({"params": {"stride_limits": {"sideways": 0.1}}}, "sideways"),
    ({"params": {"t_min": 5.0}}, "t_min"),
    ({"gait": {"cadence": 1.0}}, "cadence"),
    ({"axes": {"strategy_set": {"values": ["nope"]}, "impulse": {"values": [1.0]}}}, "nope"),
    ({"wat": 1}, "wat"),
])
def test_bad_specs_raise_config_error_naming_the_culprit(change, needle):
    with pytest.raises(ConfigError, match=needle) as e:
        sweep.load_spec(tiny_raw(**change))
    msg = str(e.value)
    if needle == "atlas":
        assert "chidori" in msg and "jaxon" in msg  # lists the allowed robots
    if needle == "bogus":
        assert "impulse" in msg and "stride_limits.forward" in msg
    if needle == "mjx":
        assert "simulation.dt" in msg and "0.002" in msg


# ---- execution -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def uninterrupted():
    return sweep.run_sweep(sweep.load_spec(tiny_raw()), None, chunk=CHUNK, progress=False)


def test_sweep_dataset_layout(uninterrupted):
    ds = uninterrupted
    assert dict(ds.sizes) == {"direction": 4, "impulse": 8, "support": 2}
    assert ds["fell"].dtype == bool and ds["t_fall"].attrs["units"] == "s"
    assert ds["direction"].attrs["units"] == "deg"
    assert ds.attrs["compile_time_s"] >= 0 and ds.attrs["run_time_s"] > 0
    assert ds.attrs["seed"] == 1 and "jax_version" in ds.attrs and "[axes]" in ds.attrs["spec"]
    # small pushes recover, the largest sideways ones fall; NaN = did not happen
    assert not ds["fell"].isel(impulse=0).any()
    assert ds["fell"].isel(impulse=-1).any()
    assert np.isnan(ds["t_fall"].where(~ds["fell"])).all()
    assert not ds["diverged"].any()


def test_a_cell_equals_a_single_rollout(uninterrupted):
    s = sweep.load_spec(tiny_raw())
    g = s.grid()
    cell = 2 * 16 + 5 * 2 + 1  # direction 180, impulse index 5, left support
    params, push = g.inputs(np.array([cell]))
    one = lambda t: __import__("jax").tree_util.tree_map(lambda x: np.float32(x[0]), t)
    rec, _ = cj.simulate(one(params), s.gait, one(push), s.config)
    got = uninterrupted.isel(direction=2, impulse=5, support=1)
    assert bool(got["fell"]) == bool(rec.fell)
    np.testing.assert_allclose(float(got["margin"]), float(rec.margin), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(got["step_shift"]), float(rec.step_shift), rtol=1e-5,
                               atol=1e-6)


def test_resume_after_kill_gives_identical_results(tmp_path, uninterrupted):
    spec = sweep.load_spec(tiny_raw())
    out = tmp_path / "run"
    seen = []

    def kill_after_first(k, cells):
        seen.append(k)
        raise KeyboardInterrupt  # as if the process was killed right after chunk 0

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(spec, out, chunk=CHUNK, on_chunk=kill_after_first, progress=False)
    assert seen == [0]
    assert sorted(p.name for p in (out / "chunks").iterdir()) == ["chunk_00000.npz"]
    assert (out / "spec.toml").exists()

    ran = []
    ds = sweep.run_sweep(spec, out, chunk=None, progress=False,
                         on_chunk=lambda k, cells: ran.append(k))
    assert ran == [1]  # only the missing chunk ran
    xr.testing.assert_equal(ds, uninterrupted)
    # once complete, a rerun runs nothing and gives the same
    ds2 = sweep.run_sweep(spec, out, progress=False, on_chunk=lambda k, c: ran.append(k))
    assert ran == [1]
    xr.testing.assert_equal(ds2, uninterrupted)


def test_max_chunks_and_spec_mismatch_on_resume(tmp_path):
    spec = sweep.load_spec(tiny_raw())
    out = tmp_path / "run"
    with pytest.raises(sweep.SweepInterrupted, match="1/2|32/64"):
        sweep.run_sweep(spec, out, chunk=CHUNK, max_chunks=1, progress=False)
    other = sweep.load_spec(tiny_raw(seed=2))
    with pytest.raises(ConfigError, match="different sweep"):
        sweep.run_sweep(other, out, chunk=CHUNK, progress=False)
    with pytest.raises(ConfigError, match="chunk"):
        sweep.run_sweep(spec, out, chunk=CHUNK * 2, progress=False)


def test_bisection_boundary_agrees_with_grid():
    dirs = [0.0, 135.0, 180.0, -90.0]  # monotone in the impulse (e.g. 60 deg is not: a
    # window at 61-61.5 N s recovers above a fall at 60.5 N s; at 90 deg the limiter's
    # braking parks the capture point within ~1 mm of the outer sole edge after the
    # largest outward step, and Eq. 28-29 flip between extending the step and stepping at
    # once in sub-N s windows near 56 N s)
    tol, step = 0.5, 0.5
    bd = sweep.find_boundary(dirs, phases=(0.5,), tol=tol, low=0.0, high=100.0,
                             simulation=SIM, chunk=CHUNK, exact_chunk=True)
    best = bd["max_impulse"].squeeze(drop=True)
    assert bd.attrs["n_iter"] == 8 and best.dims == ("direction",)
    raw = tiny_raw(axes={"direction": {"values": dirs},
                         "impulse": {"start": 0.0, "stop": 100.0, "num": 201}})
    grid = sweep.run_sweep(sweep.load_spec(raw), None, chunk=CHUNK, progress=False)
    # monotone outcome along the impulse: one boundary per direction
    f = grid["fell"].transpose("direction", "impulse").values.astype(int)
    assert np.all(np.diff(f, axis=1) >= 0)
    g = results.boundary_from_grid(grid)
    assert np.all(np.abs(best.values - g.values) <= max(tol, step) + 1e-6), (best.values, g.values)
    assert np.all(bd["bracket"].squeeze().values - best.values <= tol + 1e-9)
    assert not bd["recovers_at_high"].any() and not bd["falls_at_low"].any()
    assert np.all(best.values > 10.0) and np.all(best.values < 100.0)
    # much cheaper than the grid: (n_iter + 2) batched evaluations of 4 cells
    assert bd.attrs["rollouts"] == 10 * 4 < grid.attrs["cells"]


# ---- results -------------------------------------------------------------------------------

def fake_dataset(shape=(3, 4, 2), seed=0):
    raw = {"name": "fake", "simulation": dict(SIM),
           "axes": {"impulse": {"start": 0.0, "stop": 30.0, "num": shape[0]},
                    "stride_limits.forward": {"values": list(np.linspace(0.2, 0.4, shape[1]))},
                    "strategy_set": {"values": ["zmp", "full"][: shape[2]]}}}
    spec = sweep.load_spec(raw)
    grid = spec.grid()
    rng = np.random.default_rng(seed)
    data = {}
    for k in sweep.RECORD_FIELDS:
        if k in ("fell", "detected", "diverged"):
            data[k] = rng.random(grid.shape) < 0.3
        elif k == "n_steps":
            data[k] = rng.integers(0, 5, grid.shape).astype(np.int32)
        else:
            v = rng.random(grid.shape).astype(np.float32)
            if k in ("t_fall", "t_detect", "lead_time"):
                v[rng.random(grid.shape) < 0.5] = np.nan
            data[k] = v
    timing = {"compile_time_s": 1.5, "run_time_s": 0.25, "cells": grid.n_cells}
    return results.build_dataset(spec, grid, data, timing)


def test_netcdf_round_trip_is_exact(tmp_path):
    ds = fake_dataset()
    p = results.save_results(ds, tmp_path / "r.nc")
    back = results.load_results(p)
    xr.testing.assert_identical(back, ds)
    assert back["fell"].dtype == bool and np.isnan(back["t_fall"].values).any()
    with xr.open_dataset(p, engine="h5netcdf") as raw:
        assert raw["fell"].dtype == np.int8 and raw["fell"].attrs["capjax_dtype"] == "bool"
        assert raw.attrs["compile_time_s"] == 1.5


def test_diverged_rollouts_are_excluded_from_aggregates():
    rec = {"fell": np.array([False, True, False, True, False]),
           "detected": np.array([False, True, True, False, False]),
           "diverged": np.array([False, False, False, True, True]),
           "margin": np.array([0.1, -0.2, 0.05, np.nan, 99.0], np.float32),
           "lead_time": np.array([np.nan, 0.3, np.nan, np.nan, np.nan])}
    agg = results.aggregate(rec)
    assert int(agg["n_valid"]) == 3 and int(agg["n_diverged"]) == 2
    assert float(agg["recovery_rate"]) == pytest.approx(2 / 3)
    assert float(agg["false_alarm_rate"]) == pytest.approx(1 / 2)
    # (means over the recovered, valid rollouts: a fall's margin is unbounded)
    assert float(agg["mean_margin"]) == pytest.approx((0.1 + 0.05) / 2, rel=1e-6)
    assert float(agg["mean_lead_time"]) == pytest.approx(0.3)
    # a Record works too, and the grid boundary skips diverged cells
    full = {k: rec.get(k, np.zeros(5, np.float32)) for k in sweep.RECORD_FIELDS}
    agg2 = results.aggregate(cj.Record(**full))
    assert float(agg2["recovery_rate"]) == pytest.approx(2 / 3)
    ds = xr.Dataset({"fell": ("impulse", [False, False, True, False]),
                     "diverged": ("impulse", [False, True, False, False])},
                    coords={"impulse": [1.0, 2.0, 3.0, 4.0]})
    assert float(results.boundary_from_grid(ds)) == 1.0


def test_strategy_and_outcome_codes():
    ds = xr.Dataset({
        "step_shift": ("c", [0.0, 0.01, 0.01, 0.0, 0.0, 0.0]),
        "time_shortened": ("c", [0.0, 0.0, 0.05, 0.0, 0.0, 0.0]),
        "time_extended": ("c", [0.0, 0.0, 0.0, 0.004, 0.0, 0.0]),
        "cmp_offset": ("c", [0.0, 0.0, 0.0, 0.0, 0.02, 0.0]),
        "margin": ("c", np.zeros(6)),
        "detected": ("c", [False, False, False, False, True, False]),
        "fell": ("c", [False, False, False, False, True, True]),
        "diverged": ("c", [False, False, False, False, False, True])})
    np.testing.assert_array_equal(results.strategy_used(ds, dt=0.005).values, [0, 1, 2, 0, 4, -1])
    np.testing.assert_array_equal(results.outcome(ds).values, [0, 0, 0, 0, 2, -1])


def test_choose_chunk_fits_the_memory_limit():
    """The accelerator path of the chunk choice, on the CPU with a small memory limit: the
    chunk shrinks until its compiled program (measured) takes at most 75 % of the limit."""
    spec = sweep.load_spec(tiny_raw())
    config = spec.config
    import jax
    n_dev = len(jax.devices())
    full = sweep.Runner(config, 64, None).device_bytes
    assert full and full > 0
    c, note = sweep.choose_chunk(config, 64, None, max_chunk=64, memory_limit=10 ** 12)
    assert c == 64 and "KiB per rollout" in note
    limit = int(full / 2 / sweep.MEMORY_FRACTION)
    c, note = sweep.choose_chunk(config, 64, None, max_chunk=64, memory_limit=limit)
    assert c < 64 and c % n_dev == 0
    assert sweep.Runner(config, c, None).device_bytes <= sweep.MEMORY_FRACTION * limit
    assert f"chunk {c} cells" in note
    c_cpu, note = sweep.choose_chunk(config, 64, None)
    assert c_cpu == sweep.effective_chunk(64, None, n_dev, "lipm") and "CPU default" in note


def test_compile_time_counts_the_chunk_choice(monkeypatch):
    """On an accelerator the chunk choice compiles the batch (to measure its memory) and the
    sweep's own Runner reuses that executable: the sweep still reports the compile, rather
    than 0 s (as it did on the GPU)."""
    real = sweep.choose_chunk
    monkeypatch.setattr(sweep.run, "choose_chunk",
                        lambda c, n, d=None, **k: real(c, n, d, memory_limit=2 ** 40))
    raw = tiny_raw(simulation={**SIM, "duration": SIM["duration"] + 0.5})  # a new program
    ds = sweep.run_sweep(sweep.load_spec(raw), None, progress=False)
    assert ds.attrs["compile_time_s"] > 0
    # run again in the same process: nothing is compiled, and none is reported
    ds2 = sweep.run_sweep(sweep.load_spec(raw), None, progress=False)
    assert ds2.attrs["compile_time_s"] == 0
    assert ds.attrs["wall_time_s"] >= ds.attrs["compile_time_s"] + ds.attrs["run_time_s"]


def test_mujoco_version_from_the_core_wheel(monkeypatch):
    """MuJoCo installed from its core wheel (``mujoco-core``, as on the GPU machines) still
    has its version recorded, rather than 'not installed'."""
    from importlib import metadata
    real = metadata.version

    def version(dist):
        if dist == "mujoco":
            raise metadata.PackageNotFoundError(dist)
        return "9.9.9" if dist == "mujoco-core" else real(dist)

    monkeypatch.setattr(metadata, "version", version)
    assert results._version("mujoco") == "9.9.9"
    assert results._version("no-such-package-xyz") == "not installed"



def test_strategy_map_reads_the_am_request_not_the_return_law():
    """A cell counts as angular momentum only when the *request* exceeds 5 mm above the
    unpushed cells: the realised CMP offset also holds the limiter's return to the
    reference posture (a few cm on the full body even unpushed). Outcome code 4 is a
    completed fall motion."""
    ds = xr.Dataset({
        "step_shift": ("impulse", [0.0, 0.0, 0.0, 0.02]),
        "time_shortened": ("impulse", np.zeros(4)),
        "time_extended": ("impulse", np.zeros(4)),
        "cmp_offset": ("impulse", [0.03, 0.04, 0.05, 0.05]),
        "am_request": ("impulse", [0.001, 0.004, 0.02, 0.0]),
        "margin": ("impulse", np.zeros(4)),
        "detected": ("impulse", [False, False, False, True]),
        "fell": ("impulse", [False, False, False, True]),
        "fall_motion_completed": ("impulse", [False, False, False, True]),
        "diverged": ("impulse", np.zeros(4, bool))}, coords={"impulse": [0.0, 5.0, 10.0, 15.0]})
    np.testing.assert_array_equal(results.strategy_used(ds, dt=0.005).values, [0, 0, 3, 4])
    th = results.engagement_thresholds(ds, dt=0.005)
    assert th["am_request"] == pytest.approx(0.006)  # 5 mm above the unpushed 1 mm
    np.testing.assert_array_equal(results.outcome(ds).values, [0, 0, 0, 4])
    # results written before the request was recorded: the realised offset
    old = ds.drop_vars("am_request")
    np.testing.assert_array_equal(results.strategy_used(old, dt=0.005).values, [0, 3, 3, 4])


def test_render_outcome_words_for_an_unsettled_end_and_a_completed_fall_motion():
    from capjax import render
    s = render.outcome(dict(fell=True, unsettled=True, cp_outside=0.25, t_fall=4.0,
                            detected=True, t_detect=3.1))
    assert s.startswith("fell: still falling at the end") and "25 cm" in s and "3.10 s" in s
    s = render.outcome(dict(fell=True, t_fall=2.5, detected=True, t_detect=2.0,
                            fall_motion_completed=True))
    assert "fall motion completed" in s
