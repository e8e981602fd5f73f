"""Full-body (MJX) sweeps: spec handling, and a tiny sweep end to end through the CLI.

The end-to-end test compiles one batch of 2 full-body rollouts of 2 s (chidori; about a
minute on a 2-core CPU; ``capjax bench``'s closed loop at batch 2 reuses it, hence its
test here) and runs the 4-cell sweep in 2 chunks (interrupted after the
first, then resumed) and a 3-iteration bisection on that same executable. The rollouts
run in float32 although the test session has x64 on (the sweep switches it off itself).
"""

import os
import re

import numpy as np
import pytest

from capjax import cli, results, sweep
from capjax.errors import ConfigError

SPEC = """
name = "tiny_mjx"
robot = "chidori"
plant = "mjx"
[simulation]
duration = 2.0
[params.strategies]
fall_mode = 0.0
[push]
duration = 0.1
phase = 0.1          # onset 1.0 + 0.1 x 0.96 s, early in the first right single support
[axes]
direction = {values = [90.0, -90.0]}
impulse = {values = [0.0, 60.0]}
[boundary]
over = "impulse"
high = 60.0
tol = 30.0
[boundary.axes]
direction = {values = [90.0, -90.0]}
"""


def raw(**over):
    s = sweep.load_spec(SPEC)
    return {**s.raw, **over}


# ---- specs (no rollouts) -------------------------------------------------------------------

def test_mjx_spec_takes_the_robots_defaults_with_overrides_on_top():
    s = sweep.load_spec(raw(params={"t_mgn": 0.15, "strategies": {"fall_mode": 0.0}},
                            gait={"step_time": 1.1}))
    assert s.plant == "mjx" and isinstance(s.config, sweep.MjxSweepConfig)
    assert s.config.duration == 2.0 and s.config.standing_time == 1.0
    assert s.config.dt == pytest.approx(0.002) and s.config.dtype == "float32"
    assert s.params.com_height == pytest.approx(0.7074, abs=1e-3)  # chidori's, not 0.70
    assert s.params.t_min == 0.8 and s.params.t_mgn == 0.15        # plant default + override
    assert s.params.strategies.fall_mode == 0.0 and s.gait.step_time == 1.1
    # phase -> onset uses the plant's standing time (1.0 s)
    _, push = s.grid().inputs(np.arange(s.grid().n_cells))
    np.testing.assert_allclose(push.onset, 1.0 + 0.1 * 1.1 * 0.8)
    assert s.config.mjx.ik_linsolve == "lapack"
    u = sweep.load_spec(raw(simulation={"ik_linsolve": "unrolled"}))
    assert u.config.mjx.ik_linsolve == "unrolled"
    j = sweep.load_spec(raw(robot="jaxon"))  # any robot is accepted
    assert j.params.mass > s.params.mass and j.config.robot == "jaxon"


@pytest.mark.parametrize("sim,needle", [
    ({"dt": 0.005}, "0.002"),
    ({"fall_distance": 1.0}, "fall_com_ratio"),
    ({"dtype": "float64"}, "float32"),
    ({"duration": -1.0}, "duration"),
    ({"decimation": 1.5}, "decimation"),
    ({"cadence": 1.0}, "cadence"),
    ({"ik_linsolve": "qr"}, "ik_linsolve"),
    ({"ik_linsolve": 1.0}, "ik_linsolve"),
])
def test_bad_mjx_simulation_tables_name_the_problem(sim, needle):
    with pytest.raises(ConfigError, match=needle):
        sweep.load_spec(raw(simulation=sim))


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="one core: CPU LAPACK never splits")
def test_cpu_chunk_that_would_split_lapack_is_refused():
    """Beyond 75 chidori rollouts per CPU device the program's Hessian factorisations (20 x
    20, MJX's and the IK's) would reach jaxlib's parallel-LAPACK work and could deadlock
    XLA: refused after lowering, before compiling, with the allowed range named; the bound
    read from the program equals the one a CPU sweep picks its chunk by."""
    import jax
    s = sweep.load_spec(SPEC)
    n_dev = len(jax.devices())
    assert sweep.cpu_mjx_max_per_device("chidori") == 75
    with pytest.raises(ConfigError, match=r"chunk: 76 full-body rollouts per CPU device; "
                                          r"allowed 1 to 75 for this robot"):
        sweep.Runner(s.config, 76 * n_dev)


def test_cpu_default_chunk_stays_within_safe_lapack():
    """JAXON (nv 29) would go parallel from 25 rollouts per device: the CPU default chunk
    (32) shrinks to fit and says why; chidori keeps it."""
    import dataclasses

    import jax
    one = jax.devices()[:1]
    chidori = sweep.load_spec(SPEC).config
    assert sweep.cpu_mjx_max_per_device("jaxon") == 24
    c, note = sweep.choose_chunk(dataclasses.replace(chidori, robot="jaxon"), 128, one)
    assert c <= 24 and "LAPACK" in note
    c, note = sweep.choose_chunk(chidori, 128, one)
    assert c == 32 and "LAPACK" not in note


def test_default_studies():
    d = sweep.default_spec()
    assert d.plant == "mjx" and d.robot == "chidori" and d.grid().dims == ("direction", "impulse")
    assert d.params.strategies.fall_mode == 0.0
    lipm = sweep.default_spec("lipm")
    assert lipm.plant == "lipm" and lipm.grid().shape == (24, 16, 2) and lipm.boundary


# ---- end to end ----------------------------------------------------------------------------

@pytest.mark.slow
def test_tiny_mjx_sweep_end_to_end(tmp_path, capsys):
    spec_file = tmp_path / "tiny_mjx.toml"
    spec_file.write_text(SPEC)
    out = tmp_path / "out"
    args = ["sweep", str(spec_file), "--out", str(out), "--chunk", "2", "--no-progress"]
    assert cli.main(args + ["--max-chunks", "1"]) == 3
    assert "resume" in capsys.readouterr().err
    first = out / "chunks" / "chunk_00000.npz"
    stamp = first.stat().st_mtime_ns
    assert cli.main(args) == 0  # resumes: runs chunk 1, then the bisection, then plots
    text = capsys.readouterr().out
    assert first.stat().st_mtime_ns == stamp
    assert "compile" in text and "cells/s" in text and str(out) in text
    for f in ("results.nc", "boundary.nc", "region.png", "region.pdf", "heatmap_outcome.png",
              "fall_detection.png"):
        assert (out / f).stat().st_size > 0, f
    assert (out / "region.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    ds = results.load_results(out / "results.nc")
    assert dict(ds.sizes) == {"direction": 2, "impulse": 2}
    assert ds.attrs["plant"] == "mjx" and ds.attrs["physics_dt_s"] == pytest.approx(0.002)
    for k in sweep.record_fields("mjx"):
        assert k in ds, k
    assert ds["fell"].dtype == bool and ds["slip"].attrs["units"] == "m"
    assert not ds["diverged"].any()
    calm = ds.sel(impulse=0.0)
    assert not calm["fell"].any() and not calm["detected"].any()
    assert np.isnan(calm["t_touch"]).all() and np.isnan(calm["t_fall"]).all()
    assert (calm["n_steps"] >= 1).all()                       # lifted off at 1.0 s
    assert (calm["slip"] < 0.01).all() and (calm["zmp_error"] < 0.06).all()
    assert (calm["step_shift"] < 1e-3).all() and (calm["theta_max"] < 0.1).all()
    hard = ds.sel(impulse=60.0)  # 60 N s sideways: beyond what the steps can take
    assert (hard["detected"] | hard["fell"]).all()
    assert (hard["step_shift"] > 0.01).all()
    agg = results.aggregate(ds, "direction")
    assert float(agg["recovery_rate"].sel(impulse=0.0)) == 1.0

    bd = results.load_results(out / "boundary.nc")
    m = bd["max_impulse"].squeeze(drop=True)
    assert m.dims == ("direction",) and not bd["falls_at_low"].any()
    assert np.all((m.values >= 0.0) & (m.values < 60.0))


def _num(s):
    return float(s.replace(",", ""))


@pytest.mark.slow
def test_bench_all_prints_every_figure(capsys):
    """``capjax bench`` end to end on the CPU at a tiny size (its other tests:
    tests/test_bench.py): every figure is printed, the numbers positive and finite."""
    # batch 2 of 2 s rollouts: the executable of the sweep above (chunk 2, 2 s), shared
    # through the sweep's compile cache by whichever test runs first (in this file, so that
    # both run in one pytest worker), and by the timed sweep here
    argv = ["bench", "--batches", "2", "fit", "--duration", "2.0", "--repeats", "1",
            "--c-batch", "4", "--sweep-cells", "2", "--sweep-duration", "2.0"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "device: cpu" in out and "mujoco-mjx" in out
    m = re.search(r"C MuJoCo bare physics .*: ([\d,]+) steps/s", out)
    assert m and _num(m.group(1)) > 0
    row = re.search(r"^\s+2\s+jax\s+([\d,]+)\s+([\d.]+)\s+([\d,]+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+"
                    r"([\d.]+)\s*$", out, re.M)
    assert row, out
    bare, _, loop, _, ratio, over_c, kib = (_num(g) for g in row.groups())
    assert bare > 0 and loop > 0 and kib > 0
    assert ratio == pytest.approx(loop / bare, rel=0.02, abs=0.01)
    assert "fit" in out  # the memory-fit row (skipped on a CPU: memory unknown)
    assert re.search(r"LIPM plant: .*\n.*\n\s+2\s+[\d.]+\s+[\d.]+\s+[\d,]+\s+[\d.]+", out)
    sw = re.search(r"full-body sweep of 2 pushes .*wall ([\d.]+) s = plant setup ([\d.]+) s \+ "
                   r"compile ([\d.]+) s \+ run ([\d.]+) s \(([\d.,]+) cells/s\); chunk 2 cells", out)
    assert sw, out
    wall, setup, comp, run, rate = (_num(g) for g in sw.groups())
    assert wall >= run > 0 and rate > 0
    assert comp < 5.0  # the closed-loop benchmark's executable was reused (no compilation)
