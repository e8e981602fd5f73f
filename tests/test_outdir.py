"""Out-directory integrity (issue 21.3, 20.7): an out dir holds one study of one capjax
build; resume refuses to mix, rebuilds what it can from the chunks, and one process writes
at a time.

Every sweep here is test_sweep's LIPM configuration (dt 0.01 s, 3 s) at chunk 32, so the
file adds no compilation to the session.
"""

import json
import subprocess
import sys
import time

import numpy as np
import pytest
import xarray as xr

from capjax import cli, results, sweep
from capjax.errors import CapjaxWarning, OutDirError

CHUNK = 32
SIM = {"dt": 0.01, "duration": 3.0}


def raw(**over):
    r = {"name": "tiny", "robot": "chidori", "plant": "lipm", "seed": 1,
         "simulation": dict(SIM), "push": {"duration": 0.1, "phase": 0.5, "step": 0},
         "axes": {"direction": {"values": [0.0, 90.0, 180.0, -90.0]},
                  "impulse": {"start": 5.0, "stop": 75.0, "num": 8},
                  "support": {"values": ["right", "left"]}}}  # 64 cells: 2 chunks
    r.update(over)
    return r


SPEC = sweep.load_spec(raw())
OTHER = sweep.load_spec(raw(axes={**raw()["axes"],
                                  "impulse": {"start": 10.0, "stop": 80.0, "num": 8}}))


def run(spec, out, **kw):
    ran = []
    ds = sweep.run_sweep(spec, out, chunk=kw.pop("chunk", CHUNK), progress=False,
                         on_chunk=lambda k, c: ran.append(k), **kw)
    return ds, ran


def half(spec, out):
    """A sweep stopped after its first chunk."""
    with pytest.raises(sweep.SweepInterrupted):
        run(spec, out, max_chunks=1)
    assert [p.name for p in (out / "chunks").glob("chunk_*.npz")] == ["chunk_00000.npz"]


@pytest.fixture(scope="module")
def whole():
    return sweep.run_sweep(SPEC, None, chunk=CHUNK, progress=False)


def test_spec_toml_deleted_and_another_spec_is_refused(tmp_path, whole):
    out = tmp_path / "o"
    half(SPEC, out)
    (out / "spec.toml").unlink()
    with pytest.raises(OutDirError, match="another study") as e:
        run(OTHER, out)
    assert "--force" in str(e.value) and "spec.toml is gone" in str(e.value)
    # the same spec resumes (spec.toml written again) and runs only the missing chunk
    ds, ran = run(SPEC, out)
    assert ran == [1] and (out / "spec.toml").exists()
    xr.testing.assert_equal(ds, whole)


def test_another_capjax_build_is_refused_and_force_starts_over(tmp_path, whole, monkeypatch):
    out = tmp_path / "o"
    half(SPEC, out)
    meta = json.loads(str(np.load(out / "chunks" / "chunk_00000.npz")["meta"]))
    assert meta["study"] == sweep.study_hash(SPEC) and meta["build"] == sweep.build_info()
    other = {**sweep.build_info(), "code": "0123456789abcdef", "revision": "feedbeef"}
    monkeypatch.setitem(sweep._BUILD_INFO, "lipm", other)
    with pytest.raises(OutDirError, match="another capjax build") as e:
        run(SPEC, out)
    msg = str(e.value)
    assert "chunk_00000.npz" in msg and "0123456789abcdef" in msg and "feedbeef" in msg
    assert "--force" in msg
    with pytest.warns(CapjaxWarning, match="discarded 1 chunk"):
        ds, ran = run(SPEC, out, force=True)
    assert ran == [0, 1]  # everything again, by this build
    xr.testing.assert_equal(ds, whole)
    assert ds.attrs["capjax_code"] == "0123456789abcdef" and ds.attrs["git_revision"] == "feedbeef"


def test_a_commit_that_changes_no_source_is_the_same_build(tmp_path, monkeypatch):
    out = tmp_path / "o"
    half(SPEC, out)
    monkeypatch.setitem(sweep._BUILD_INFO, "lipm", {**sweep.build_info(), "revision": "x"})
    _, ran = run(SPEC, out)
    assert ran == [1]


def test_a_chunk_copied_in_from_another_study_is_refused(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    half(OTHER, b)
    half(SPEC, a)
    (a / "chunks" / "chunk_00000.npz").unlink()
    (b / "chunks" / "chunk_00000.npz").rename(a / "chunks" / "chunk_00000.npz")
    with pytest.raises(OutDirError, match=r"chunk_00000\.npz \(study") as e:
        run(SPEC, a)
    assert sweep.study_hash(OTHER) in str(e.value)
    # a chunk of capjax before the format carried its study: refused the same way
    z = dict(np.load(tmp_path / "a" / "chunks" / "chunk_00000.npz"))
    z.pop("meta")
    np.savez(a / "chunks" / "chunk_00000.npz", **z)
    with pytest.raises(OutDirError, match="older capjax"):
        run(SPEC, a)


def test_a_chunk_renamed_within_the_study_is_run_again(tmp_path, whole):
    out = tmp_path / "o"
    half(SPEC, out)
    (out / "chunks" / "chunk_00000.npz").rename(out / "chunks" / "chunk_00001.npz")
    with pytest.warns(CapjaxWarning, match=r"chunk_00001\.npz is damaged .*chunk 0 of 32"):
        ds, ran = run(SPEC, out)
    assert ran == [0, 1]
    xr.testing.assert_equal(ds, whole)


def test_deleted_sweep_json_is_rebuilt_from_the_chunks(tmp_path, whole):
    out = tmp_path / "o"
    half(SPEC, out)
    (out / "sweep.json").unlink()
    # without --chunk the fresh choice (64 cells in one chunk) would not fit chunk_00000
    with pytest.warns(CapjaxWarning, match="sweep.json is missing: rebuilt from the 1 chunk"):
        ds, ran = run(SPEC, out, chunk=None)
    assert ran == [1]
    xr.testing.assert_equal(ds, whole)
    assert json.loads((out / "sweep.json").read_text())["chunk"] == CHUNK


def test_edited_sweep_json_yields_to_the_chunks(tmp_path, whole):
    out = tmp_path / "o"
    half(SPEC, out)
    m = json.loads((out / "sweep.json").read_text())
    (out / "sweep.json").write_text(json.dumps({**m, "chunk": 16}))
    with pytest.warns(CapjaxWarning, match="chunk size 16 but its chunks were run with 32"):
        ds, ran = run(SPEC, out, chunk=None)
    assert ran == [1]
    xr.testing.assert_equal(ds, whole)


def test_a_refused_chunk_size_is_not_recorded(tmp_path, monkeypatch):
    """Issue 20.7: a chunk size the Runner refuses (the CPU-LAPACK check of a full-body
    batch, here simulated) must not bind the directory to it."""
    from capjax.errors import ConfigError
    out = tmp_path / "o"
    real = sweep.Runner

    def refuse(config, chunk, devices=None, **kw):
        if chunk != CHUNK:
            raise ConfigError(f"chunk {chunk} refused")
        return real(config, chunk, devices, **kw)

    monkeypatch.setattr(sweep.run, "Runner", refuse)  # the Runner run_sweep builds
    with pytest.raises(ConfigError, match="refused"):
        run(SPEC, out, chunk=16)
    assert not (out / "sweep.json").exists()
    _, ran = run(SPEC, out)  # another --chunk is accepted
    assert ran == [0, 1]


def test_a_second_writer_is_refused_and_a_dead_ones_lock_is_not(tmp_path, whole):
    out = tmp_path / "o"
    half(SPEC, out)
    stray = out / "chunks" / "chunk_00001.npz.tmp-999999"  # the other writer's temp file
    stray.write_bytes(b"partial")
    holder = subprocess.Popen(
        [sys.executable, "-c", "import filelock, sys, time\n"
         f"l = filelock.FileLock({str(out / '.lock')!r}); l.acquire()\n"
         "print('locked', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(OutDirError, match="in use: another capjax process"):
            run(SPEC, out)
        assert stray.exists()  # not deleted under the other writer
        spec_file = tmp_path / "s.toml"
        spec_file.write_text(SPEC.to_toml())
        assert cli.main(["sweep", str(spec_file), "--out", str(out), "--no-progress"]) == 2
    finally:
        holder.kill()  # SIGKILL: the OS drops its lock
        holder.wait()
    ds, ran = run(SPEC, out)
    assert ran == [1] and not stray.exists()
    xr.testing.assert_equal(ds, whole)


def test_rerun_of_a_finished_sweep_keeps_results_and_provenance(tmp_path, capsys):
    """Issue 20.7: a rerun of a finished sweep leaves results.nc as it was (not rewritten
    with zero times, NaN cells/s and a new creation time); one rebuilt from the chunks
    carries the study's recorded times."""
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(SPEC.to_toml())
    out = tmp_path / "o"
    argv = ["sweep", str(spec_file), "--out", str(out), "--chunk", str(CHUNK), "--no-plots",
            "--no-progress"]
    assert cli.main(argv + ["--max-chunks", "1"]) == 3
    assert cli.main(argv) == 0
    first = results.load_results(out / "results.nc")
    stat = (out / "results.nc").stat()
    capsys.readouterr()
    time.sleep(1.1)  # a rewrite would show in the creation time (1 s resolution)
    assert cli.main(argv) == 0
    assert "up to date" in capsys.readouterr().out
    assert (out / "results.nc").stat().st_mtime_ns == stat.st_mtime_ns
    again = results.load_results(out / "results.nc")
    xr.testing.assert_identical(again, first)
    assert first.attrs["sessions"] == 2 and first.attrs["compile_time_s"] >= 0
    assert first.attrs["run_time_s"] > 0 and np.isfinite(first.attrs["cells_per_s"])
    assert first.attrs["study"] == sweep.study_hash(SPEC)
    (out / "results.nc").unlink()
    assert cli.main(argv) == 0
    rebuilt = results.load_results(out / "results.nc")
    xr.testing.assert_equal(rebuilt, first)
    for k in ("compile_time_s", "run_time_s", "cells_per_s", "started", "sessions"):
        assert rebuilt.attrs[k] == first.attrs[k], k
