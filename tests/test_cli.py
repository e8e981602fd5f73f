"""The ``capjax`` command: help, a tiny sweep end to end, resume, errors, plot, spec."""

import numpy as np
import pytest
import xarray as xr

from capjax import cli, results, sweep

# same LipmConfig and chunk size as tests/test_sweep.py: one compilation per session
SPEC = """
name = "tiny"
robot = "chidori"
[simulation]
dt = 0.01
duration = 3.0
[push]
duration = 0.1
phase = 0.5
[axes]
direction = {values = [0.0, 90.0, 180.0, -90.0]}
impulse = {start = 5.0, stop = 75.0, num = 8}
support = {values = ["right", "left"]}
[boundary]
over = "impulse"
high = 100.0
tol = 1.0
[boundary.axes]
direction = {values = [0.0, 90.0, 180.0, -90.0]}
strategy_set = {values = ["zmp", "full"]}
"""
RUN = ["--chunk", "32", "--no-progress"]


@pytest.fixture
def spec_file(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(SPEC)
    return p


@pytest.mark.parametrize("argv", [[], ["sweep"], ["boundary"], ["plot"], ["spec"], ["bench"]])
def test_help(argv, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(argv + ["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "usage: capjax" in out
    if argv == ["sweep"]:
        assert "--out" in out and "--chunk" in out and "--devices" in out
        assert "--plant" in out and "lipm" in out and "mjx" in out


def test_tiny_sweep_end_to_end(spec_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec_file), "--out", str(out), *RUN]) == 0
    text = capsys.readouterr().out
    assert "compile" in text and "cells/s" in text and str(out) in text
    for f in ("results.nc", "boundary.nc", "spec.toml", "region.png", "region.pdf",
              "heatmap_margin.png", "strategy_map.png", "regimes.png", "fall_detection.png"):
        assert (out / f).stat().st_size > 0, f
    assert (out / "region.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ds = results.load_results(out / "results.nc")
    assert dict(ds.sizes) == {"direction": 4, "impulse": 8, "support": 2}
    assert sweep.load_spec(ds.attrs["spec"]) == sweep.load_spec(SPEC)
    bd = results.load_results(out / "boundary.nc")
    m = bd["max_impulse"].squeeze(drop=True)
    # adding strategies never shrinks the recoverable push
    assert np.all(m.sel(strategy_set="full").values >= m.sel(strategy_set="zmp").values)
    # plot again from the file
    figs = tmp_path / "figs"
    assert cli.main(["plot", str(out / "results.nc"), "--out", str(figs)]) == 0
    assert (figs / "region.png").exists() and (figs / "heatmap_outcome.pdf").exists()


def test_interrupted_cli_sweep_resumes_to_the_same_results(spec_file, tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    args = [str(spec_file), "--no-boundary", "--no-plots", *RUN]
    assert cli.main(["sweep", *args, "--out", str(a), "--max-chunks", "1"]) == 3
    assert "resume" in capsys.readouterr().err
    assert len(list((a / "chunks").glob("chunk_*.npz"))) == 1
    assert not (a / "results.nc").exists()
    assert cli.main(["sweep", *args, "--out", str(a)]) == 0
    assert cli.main(["sweep", *args, "--out", str(b)]) == 0
    xr.testing.assert_equal(results.load_results(a / "results.nc"),
                            results.load_results(b / "results.nc"))


def test_cli_errors_name_the_problem(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SPEC.replace('robot = "chidori"', 'robot = "asimo"'))
    assert cli.main(["sweep", str(bad), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "asimo" in err and "chidori" in err
    bad.write_text(SPEC.replace("impulse = {start", "impulz = {start"))
    assert cli.main(["sweep", str(bad)]) == 2
    assert "impulz" in capsys.readouterr().err
    assert cli.main(["sweep", str(tmp_path / "missing.toml")]) == 2


def test_spec_command_prints_a_loadable_default(capsys):
    assert cli.main(["spec"]) == 0
    text = capsys.readouterr().out
    s = sweep.load_spec(text)
    assert s == sweep.default_spec()
    assert s.plant == "mjx" and s.robot == "chidori"  # the full-body default study
    assert s.grid().dims == ("direction", "impulse") and s.grid().n_cells <= 512
    assert cli.main(["spec", "--plant", "lipm"]) == 0
    s = sweep.load_spec(capsys.readouterr().out)
    assert s == sweep.default_spec("lipm") and s.plant == "lipm"
    assert s.grid().shape == (24, 16, 2) and s.boundary is not None


def test_plant_option_overrides_a_specs_plant(spec_file, capsys):
    # the LIPM spec's dt (0.01 s) is not the full body's 2 ms step: named in the error
    assert cli.main(["spec", str(spec_file), "--plant", "mjx"]) == 2
    err = capsys.readouterr().err
    assert "simulation.dt" in err and "mjx" in err
    assert cli.main(["spec", str(spec_file), "--plant", "lipm"]) == 0
    assert sweep.load_spec(capsys.readouterr().out) == sweep.load_spec(SPEC)


def test_python_dash_m_capjax_is_the_command():
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "capjax", "--help"], capture_output=True, text=True,
                         check=True).stdout
    assert "usage: capjax" in out and "sweep" in out


def test_compile_cache_keeps_executables_between_runs(spec_file, tmp_path):
    """Two processes run the same tiny sweep with --compile-cache DIR: the first fills DIR,
    the second finds every executable there (nothing new written) and gets the same
    results; the timing line names the cache; 'off' names none."""
    import os
    import subprocess
    import sys
    cache = tmp_path / "xla"
    env = {**os.environ, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}
    env.pop("CAPJAX_COMPILE_CACHE", None)

    def run(out, *extra):
        r = subprocess.run([sys.executable, "-m", "capjax", "sweep", str(spec_file), "--out",
                            str(tmp_path / out), "--no-boundary", "--no-plots", *RUN, *extra],
                           capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stderr
        return r.stdout

    first = run("a", "--compile-cache", str(cache))
    # (said before it starts, also under --no-progress: issue 20.6)
    assert first.index("compiling the 32-cell batch ...") < first.index("compiled 32-cell")
    entries = sorted(p.name for p in cache.iterdir())
    assert entries and f"(cache {cache})" in first
    second = run("b", "--compile-cache", str(cache))
    assert sorted(p.name for p in cache.iterdir()) == entries and f"(cache {cache})" in second
    a, b = (results.load_results(tmp_path / d / "results.nc") for d in "ab")
    np.testing.assert_array_equal(a["margin"].values, b["margin"].values)
    assert "(cache" not in run("c", "--compile-cache", "off")


@pytest.fixture
def unmakeable_dir(tmp_path):
    """A directory path under a plain file: os.makedirs fails on it."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    return str(blocker / "x")


def test_compile_cache_that_cannot_be_made_is_an_error(spec_file, unmakeable_dir, capsys):
    assert cli.main(["sweep", str(spec_file), "--compile-cache", unmakeable_dir]) == 2
    err = capsys.readouterr().err
    assert "--compile-cache" in err and "writable directory or 'off'" in err


@pytest.mark.parametrize("var", ["CAPJAX_COMPILE_CACHE", "JAX_COMPILATION_CACHE_DIR"])
def test_compile_cache_error_names_the_variable_it_came_from(var, unmakeable_dir, monkeypatch):
    from capjax import parallel
    from capjax.errors import ConfigError
    monkeypatch.delenv("CAPJAX_COMPILE_CACHE", raising=False)
    monkeypatch.setenv(var, unmakeable_dir)
    with pytest.raises(ConfigError, match=f"^{var} ") as e:
        parallel.use_compile_cache(None)
    assert "writable directory or 'off'" in str(e.value)
