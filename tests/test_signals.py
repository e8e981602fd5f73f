"""Ctrl-C and kills (issue 21.5 and the kill-and-resume guarantee): a Ctrl-C always stops a
sweep after the chunk in flight with exit status 130 and one line on stderr, also during
the imports; a sweep killed (SIGKILL) at any point resumes to the uninterrupted results,
cell by cell.

The subprocesses share one persistent compilation cache, so only the first compiles.
"""

import gc
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from capjax import results, sweep

from test_outdir import CHUNK, SIM

pytestmark = pytest.mark.skipif(os.name != "posix", reason="POSIX signals")

# 256 cells: 8 chunks of 32 (test_sweep's LIPM configuration)
RAW = {"name": "kill", "robot": "chidori", "plant": "lipm", "seed": 1, "simulation": dict(SIM),
       "push": {"duration": 0.1, "phase": 0.5, "step": 0},
       "axes": {"direction": {"start": -180.0, "stop": 135.0, "num": 8},
                "impulse": {"start": 5.0, "stop": 80.0, "num": 16},
                "support": {"values": ["right", "left"]}}}
N_CHUNKS = 8

# The sweep command with slow chunks (so that a signal can land between or inside them):
# every fetch waits DELAY s; with PAUSE, a chunk's temp file waits PAUSE s before its rename.
DRIVER = """
import os, sys, time
from capjax import sweep
delay, pause = float(os.environ["DELAY"]), float(os.environ["PAUSE"])
fetch = sweep.Runner.fetch
def slow_fetch(self, handle):
    out = fetch(self, handle)
    time.sleep(delay)
    return out
sweep.Runner.fetch = slow_fetch
if pause:
    real = os.replace
    def slow_replace(src, dst):
        if ".npz.tmp-" in str(src):
            time.sleep(pause)
        real(src, dst)
    os.replace = slow_replace
from capjax.cli import main
sys.exit(main(sys.argv[1:]))
"""


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("spec") / "kill.toml"
    p.write_text(sweep.load_spec(RAW).to_toml())
    return p


def _env(cache, **extra):
    env = {**os.environ, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
           "CAPJAX_COMPILE_CACHE": str(cache), "DELAY": "0", "PAUSE": "0",
           "PYTHONPATH": os.pathsep.join([str(Path(sweep.__file__).parents[2]),
                                          os.environ.get("PYTHONPATH", "")])}
    env.update({k: str(v) for k, v in extra.items()})
    return env


def _start(argv, env):
    return subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _wait_for(cond, proc, timeout=120.0):
    t0 = time.monotonic()
    while not cond():
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"exited {proc.returncode} too early:\n{out}\n{err}")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            raise AssertionError("timed out")
        time.sleep(0.02)


def _chunks(out):
    return sorted((out / "chunks").glob("chunk_*.npz")) if (out / "chunks").is_dir() else []


def test_kill_and_ctrl_c_at_several_points_then_resume_equals_uninterrupted(spec_file,
                                                                           tmp_path):
    out, cache = tmp_path / "out", tmp_path / "xla"
    sweep_argv = ["sweep", str(spec_file), "--out", str(out), "--chunk", str(CHUNK),
                  "--no-boundary", "--no-plots", "--no-progress"]
    driver = [sys.executable, "-c", DRIVER, *sweep_argv]
    t0 = time.monotonic()
    lap = lambda what: print(f"{what}: {time.monotonic() - t0:.1f} s")  # noqa: E731

    # 0. the uninterrupted run (it fills the compilation cache for the others)
    ref = tmp_path / "ref"
    p = _start([*driver[:-len(sweep_argv)], *[str(ref) if a == str(out) else a
                                               for a in sweep_argv]], _env(cache))
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    lap("uninterrupted")

    # 1. Ctrl-C during the imports of `python -m capjax`: one line, exit 130
    p = _start([sys.executable, "-m", "capjax", *sweep_argv], _env(cache))
    time.sleep(0.8)  # (importing capjax and JAX takes seconds)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and err.startswith("capjax: interrupted"), ("1", err)
    assert "Traceback" not in err and "Exception ignored" not in err, ("1", err)
    assert not _chunks(out)
    lap("1")

    # 2. SIGKILL while it compiles (the out dir opened and locked, no chunk yet)
    p = _start(driver, _env(cache))
    _wait_for(lambda: (out / ".lock.owner").exists(), p)
    p.kill()
    p.wait()
    assert not _chunks(out)
    lap("2")

    # 3. Ctrl-C after two chunks: stops after the chunk in flight, exit 130, no traceback
    p = _start(driver, _env(cache, DELAY=0.5))
    _wait_for(lambda: len(_chunks(out)) >= 2, p)
    seen = len(_chunks(out))
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, ("3", err)
    assert "Traceback" not in err and "capjax: interrupted" in err and "resume" in err, err
    assert seen <= len(_chunks(out)) <= seen + 1 < N_CHUNKS, (seen, _chunks(out), err)
    lap("3")

    # 4. SIGKILL inside a chunk's write (its temp file complete, not yet renamed)
    before = len(_chunks(out))
    p = _start(driver, _env(cache, PAUSE=30))
    _wait_for(lambda: list((out / "chunks").glob("*.tmp-*")), p)
    p.kill()
    p.wait()
    assert len(_chunks(out)) == before and list((out / "chunks").glob("*.tmp-*")), \
        list((out / "chunks").iterdir())
    lap("4")

    # 5. the rerun finishes: nothing lost, duplicated or different
    p = _start(driver, _env(cache))
    _, err = p.communicate(timeout=300)
    assert p.returncode == 0, ("5", err)
    assert "warning" not in err, ("5", err)  # (a killed writer's temp file is removed quietly)
    assert len(_chunks(out)) == N_CHUNKS and not list((out / "chunks").glob("*.tmp-*"))
    lap("5")
    got = results.load_results(out / "results.nc")
    want = results.load_results(ref / "results.nc")
    assert got.attrs["cells"] == 256 and got.attrs["sessions"] == 3
    for k in want.data_vars:  # bitwise, cell by cell
        np.testing.assert_array_equal(got[k].values, want[k].values, err_msg=k)
    xr.testing.assert_equal(got, want)


def test_ctrl_c_inside_a_gc_callback_still_stops_the_sweep(tmp_path, capfd):
    """The Ctrl-C that was lost (issue 21.5: 'Exception ignored in _xla_gc_callback', then
    the sweep ran to the end): SIGINT delivered while a garbage-collector callback runs,
    where a KeyboardInterrupt is printed and dropped. The sweep must still stop after the
    chunk in flight."""
    import threading
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers are the main thread's")
    spec = sweep.load_spec(RAW)
    out = tmp_path / "o"
    ran = []

    def in_gc(phase, info):
        if phase == "start":
            gc.callbacks.remove(in_gc)
            signal.raise_signal(signal.SIGINT)
            time.sleep(0.01)  # the handler runs here, inside the callback

    def on_chunk(k, cells):
        ran.append(k)
        if k == 1:
            gc.callbacks.append(in_gc)
            gc.collect()

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(spec, out, chunk=CHUNK, on_chunk=on_chunk, progress=False)
    assert ran == [0, 1] and len(_chunks(out)) == 2
    assert "Exception ignored" not in capfd.readouterr().err
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    # and it resumes from there
    ds = sweep.run_sweep(spec, out, chunk=CHUNK, progress=False,
                         on_chunk=lambda k, c: ran.append(k))
    assert ran == [0, 1, *range(2, N_CHUNKS)] and ds.attrs["cells"] == 256
