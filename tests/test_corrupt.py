"""Damaged files and unusable paths (issue 21.4): each is named in a warning and repaired
(a chunk run again, a manifest rebuilt) or is a clear error, exit status 2, no traceback.

Sweeps use test_sweep's LIPM configuration at chunk 32 (no new compilation).
"""

import errno
import os
import zipfile

import numpy as np
import pytest
import xarray as xr

from capjax import cli, results, sweep
from capjax.errors import CapjaxWarning, OutDirError, ResultsFileError

from test_outdir import CHUNK, SPEC, half, raw, run


@pytest.fixture(scope="module")
def whole():
    return sweep.run_sweep(SPEC, None, chunk=CHUNK, progress=False)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished CLI sweep with its results.nc and boundary.nc (tiny boundary)."""
    d = tmp_path_factory.mktemp("finished")
    r = raw(boundary={"over": "impulse", "high": 100.0, "tol": 10.0,
                      "axes": {"direction": {"values": [0.0, 90.0, 180.0, -90.0]}}})
    spec_file = d / "s.toml"
    spec_file.write_text(sweep.load_spec(r).to_toml())
    out = d / "out"
    assert cli.main(["sweep", str(spec_file), "--out", str(out), "--chunk", str(CHUNK),
                     "--no-plots", "--no-progress"]) == 0
    return out


def _truncate(p):
    p.write_bytes(p.read_bytes()[:200])


def _empty(p):
    p.write_bytes(b"")


def _random(p):
    p.write_bytes(np.random.default_rng(0).bytes(3000))


def _fieldless(p):
    z = dict(np.load(p))
    z.pop("margin")
    np.savez(p, **z)


def _zip_without_npy(p):
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("hello.txt", "not arrays")


@pytest.mark.parametrize("damage,reason", [
    (_truncate, "not an npz archive"), (_empty, "empty file"),
    (_random, "not an npz archive"), (_fieldless, "no field 'margin'"),
    (_zip_without_npy, "no field 'cells'")])
def test_a_damaged_chunk_is_named_and_run_again(tmp_path, whole, damage, reason):
    out = tmp_path / "o"
    half(SPEC, out)
    p = out / "chunks" / "chunk_00000.npz"
    damage(p)
    with pytest.warns(CapjaxWarning, match=rf"chunk_00000\.npz is damaged \({reason}.*"
                                           r"running chunk 0 again"):
        ds, ran = run(SPEC, out)
    assert ran == [0, 1]
    xr.testing.assert_equal(ds, whole)
    assert np.load(p)["cells"].tolist() == list(range(CHUNK))  # written again, whole


def test_corrupt_sweep_json_is_rebuilt(tmp_path, whole):
    out = tmp_path / "o"
    half(SPEC, out)
    (out / "sweep.json").write_text('{"chunk": 32, "n_ce')
    with pytest.warns(CapjaxWarning, match=r"sweep\.json is unreadable .*rebuilt from the chunks"):
        ds, ran = run(SPEC, out, chunk=None)
    assert ran == [1]
    xr.testing.assert_equal(ds, whole)


def test_plot_of_a_damaged_results_file_names_it(finished, tmp_path, capsys):
    bad = tmp_path / "results.nc"
    bad.write_bytes((finished / "results.nc").read_bytes()[:1000])
    assert cli.main(["plot", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad} is not a readable netCDF results file" in err and "Traceback" not in err
    with pytest.raises(ResultsFileError):
        results.load_results(bad)


def test_plot_of_a_netcdf_that_is_not_a_capjax_result_is_an_error(tmp_path, capsys):
    p = tmp_path / "other.nc"
    xr.Dataset({"t": ("x", np.arange(3.0))}).to_netcdf(p, engine="h5netcdf")
    assert cli.main(["plot", str(p), "--out", str(tmp_path / "figs")]) == 2
    assert "is not a capjax sweep or boundary result" in capsys.readouterr().err


def test_plot_refuses_a_boundary_of_another_study(finished, tmp_path, capsys, monkeypatch):
    # the same shape of study with another stride limit: another closed loop
    other = finished.parent / "other"
    r = raw(params={"stride_limits": {"forward": 0.3}},
            boundary={"over": "impulse", "high": 100.0, "tol": 10.0,
                      "axes": {"direction": {"values": [0.0, 90.0]}}})
    spec_file = finished.parent / "other.toml"
    spec_file.write_text(sweep.load_spec(r).to_toml())
    assert cli.main(["sweep", str(spec_file), "--out", str(other), "--chunk", str(CHUNK),
                     "--no-plots", "--no-progress"]) == 0  # (its bisection reuses chunk 32)
    capsys.readouterr()
    from capjax import plot
    drawn = []  # (the figures themselves are test_plot's and test_cli's)
    monkeypatch.setattr(plot, "plot_all", lambda ds, out, boundary=None, **kw: drawn.append(
        boundary) or [out / "region.png"])
    argv = ["plot", str(finished / "results.nc"), "--out", str(tmp_path / "figs")]
    assert cli.main(argv + ["--boundary", str(other / "boundary.nc")]) == 2
    err = capsys.readouterr().err
    assert "is of another study" in err and "params" in err and not drawn
    # a results.nc given as --boundary is not a boundary
    assert cli.main(argv + ["--boundary", str(finished / "results.nc")]) == 2
    assert "not a capjax boundary result" in capsys.readouterr().err
    # the sweep's own boundary is drawn
    assert cli.main(argv + ["--boundary", str(finished / "boundary.nc")]) == 0
    assert drawn[-1].attrs["study"] == sweep.study_hash(sweep.load_spec(drawn[-1].attrs["spec"]))
    assert drawn[-1].attrs["kind"] == "boundary" and "params" not in drawn[-1].attrs["spec"]
    # a boundary.nc of another study lying beside RESULTS: a warning, not drawn
    import shutil
    beside = tmp_path / "beside"
    beside.mkdir()
    shutil.copy(finished / "results.nc", beside / "results.nc")
    shutil.copy(other / "boundary.nc", beside / "boundary.nc")
    assert cli.main(["plot", str(beside / "results.nc")]) == 0
    assert "not drawn" in capsys.readouterr().err and drawn[-1] is None


def _deny(monkeypatch, under, err=errno.EACCES, match=lambda p: True):
    """Make writes below ``under`` fail with ``err`` through the out-dir module's open (as a
    read-only or full directory would; the tests run as root, where chmod does not)."""
    real = open

    def fake(path, mode="r", *a, **k):
        p = os.fspath(path)
        if any(c in mode for c in "wax") and p.startswith(str(under)) and match(p):
            raise OSError(err, os.strerror(err), p)
        return real(path, mode, *a, **k)

    monkeypatch.setattr(sweep.outdir, "open", fake, raising=False)


def _no_compile(monkeypatch):
    def runner(*a, **k):
        raise AssertionError("compiled before checking the out dir")
    monkeypatch.setattr(sweep.run, "Runner", runner)


def test_read_only_out_dir_is_refused_before_compiling(tmp_path, monkeypatch):
    out = tmp_path / "o"
    out.mkdir()
    _deny(monkeypatch, out)
    _no_compile(monkeypatch)
    with pytest.raises(OutDirError, match=f"cannot write into {out}: Permission denied"):
        run(SPEC, out)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores modes")
def test_read_only_out_dir_by_mode(tmp_path, monkeypatch):
    out = tmp_path / "o"
    out.mkdir()
    out.chmod(0o555)
    _no_compile(monkeypatch)
    try:
        with pytest.raises(OutDirError, match="cannot write"):
            run(SPEC, out)
    finally:
        out.chmod(0o755)


def test_full_disk_is_refused_before_compiling(tmp_path, monkeypatch):
    import shutil
    out = tmp_path / "o"
    monkeypatch.setattr(shutil, "disk_usage",
                        lambda p: shutil._ntuple_diskusage(2**30, 2**30 - 2**20, 2**20))
    _no_compile(monkeypatch)
    with pytest.raises(OutDirError, match=r"has 1\.0 MiB free; this sweep needs about"):
        run(SPEC, out)


def test_disk_full_during_the_sweep_is_an_error_naming_the_file(tmp_path, monkeypatch, whole):
    out = tmp_path / "o"
    _deny(monkeypatch, out, errno.ENOSPC, match=lambda p: "chunk_00001" in p)
    with pytest.raises(OutDirError, match=r"cannot write .*chunk_00001\.npz: No space left"):
        run(SPEC, out)
    assert [p.name for p in (out / "chunks").iterdir()] == ["chunk_00000.npz"]  # no temp
    monkeypatch.undo()
    ds, ran = run(SPEC, out)
    assert ran == [1]
    xr.testing.assert_equal(ds, whole)


def test_cli_path_errors(tmp_path, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(SPEC.to_toml())
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    assert cli.main(["sweep", str(spec_file), "--out", str(a_file)]) == 2
    err = capsys.readouterr().err
    assert f"the out directory {a_file} is an existing file" in err and "Traceback" not in err
    assert cli.main(["sweep", str(spec_file), "--out", str(a_file / "sub")]) == 2
    assert "cannot create the out directory" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        cli.main(["sweep", str(spec_file), "--max-chunks", "-1"])
    assert e.value.code == 2
    assert "--max-chunks: -1 must be >= 0" in capsys.readouterr().err
    with pytest.raises(sweep.ConfigError, match="max_chunks = -1"):
        sweep.run_sweep(SPEC, tmp_path / "x", max_chunks=-1)
