"""Sweeps sharded over several (forced host) devices give the single-device results.

Each run is a subprocess, because XLA's host device count is fixed when JAX starts:
``XLA_FLAGS=--xla_force_host_platform_device_count=4``, then ``--devices 1`` or all 4.
In float64: in float32 the per-device batch size changes XLA's vectorised math enough to
flip the outcome of a cell on the recoverable boundary (seen: 1 of 64 cells). In float64
the outcomes agree exactly (asserted); the continuous records do not always (seen in 1-2 of
44 recovered cells: a touchdown or lift-off decided one or a few ticks apart moves
time_extended/time_shortened by 0.01-0.05 s and cmp_offset by 1e-5 m), so only outcomes are
compared here. The runs are not bit-identical because XLA CPU's vectorised math differs with
the per-device batch size, and the gait's discrete events amplify the last-bit differences
(studies/scaling_devices.py measures it: recovered margins agree to 1.6e-7 m at the 99th
percentile). Also here: a tune step's loss and gradient on 4 devices, and a sweep over two
local processes (jax.distributed with Gloo, 2 devices each), against one device.
"""

import os
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

SPEC = """
name = "devices"
robot = "chidori"
[simulation]
dt = 0.01
duration = 3.0
dtype = "float64"
[push]
duration = 0.1
phase = 0.5
[axes]
direction = {values = [0.0, 90.0, 180.0, -90.0]}
impulse = {start = 5.0, stop = 75.0, num = 16}
"""
FIELDS_EXACT = ("fell", "detected", "n_steps", "diverged")


def _sweep(spec, out, *extra):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1")
    code = "import sys; from capjax import cli; sys.exit(cli.main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, "sweep", str(spec), "--out", str(out),
                           "--chunk", "16", "--no-boundary", "--no-plots", "--no-progress", *extra],
                          env=env, capture_output=True, text=True, timeout=600)


def _same(a, b):
    for f in FIELDS_EXACT:
        np.testing.assert_array_equal(a[f].values, b[f].values, err_msg=f)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("devices")
    spec = tmp / "spec.toml"
    spec.write_text(SPEC)
    r1 = _sweep(spec, tmp / "one", "--devices", "1")
    r4 = _sweep(spec, tmp / "four")
    assert r1.returncode == 0, r1.stderr[-2000:]
    assert r4.returncode == 0, r4.stderr[-2000:]
    return spec, tmp, r1, r4


def test_four_devices_equal_one(runs):
    spec, tmp, r1, r4 = runs
    assert "cpu x4" in r4.stdout and "cpu x1" in r1.stdout, (r1.stdout[-300:], r4.stdout[-300:])
    with xr.open_dataset(tmp / "one" / "results.nc", engine="h5netcdf") as a, \
            xr.open_dataset(tmp / "four" / "results.nc", engine="h5netcdf") as b:
        _same(a, b)
        assert 0 < int(a["fell"].values.sum()) < a["fell"].size  # both outcomes present


def test_resume_across_device_counts(runs):
    """Started on 4 devices and stopped after one chunk, finished on 1: the same dataset."""
    spec, tmp, r1, _ = runs
    part = _sweep(spec, tmp / "mixed", "--max-chunks", "1")
    assert part.returncode == 3, part.stderr[-2000:]
    rest = _sweep(spec, tmp / "mixed", "--devices", "1")
    assert rest.returncode == 0, rest.stderr[-2000:]
    with xr.open_dataset(tmp / "one" / "results.nc", engine="h5netcdf") as a, \
            xr.open_dataset(tmp / "mixed" / "results.nc", engine="h5netcdf") as b:
        _same(a, b)


TUNE_SPEC = SPEC.replace("impulse = {start = 5.0, stop = 75.0, num = 16}",
                         "impulse = {values = [15.0, 30.0, 45.0]}") + """
[tune]
steps = 1
[tune.params]
"stride_limits.forward" = {low = 0.15, high = 0.5, cost = 0.05}
"t_min" = {low = 0.3, high = 0.8}
"""
TUNE_CODE = """
import json, sys
from capjax import tune
spec = tune.load_tune_spec(open(sys.argv[1]).read())
prob = tune.Problem(spec, devices=int(sys.argv[2]))
loss, g, aux = prob.loss_and_grad(prob.u0())
print(json.dumps({"n_dev": len(prob.devices), "loss": loss, "grad": list(g),
                  "n_fell": aux["n_fell"]}))
"""


def test_tune_gradient_same_on_four_devices(tmp_path):
    """A tune step's loss and gradient: 12 training pushes (padded to 12 on 4 devices) on
    1 and on 4 forced host devices, float64."""
    import json
    spec = tmp_path / "tune.toml"
    spec.write_text(TUNE_SPEC)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1")
    out = {}
    for n in (1, 4):
        r = subprocess.run([sys.executable, "-c", TUNE_CODE, str(spec), str(n)], env=env,
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        out[n] = json.loads(r.stdout.strip().splitlines()[-1])
    assert out[1]["n_dev"] == 1 and out[4]["n_dev"] == 4
    assert out[1]["n_fell"] == out[4]["n_fell"]
    np.testing.assert_allclose(out[4]["loss"], out[1]["loss"], rtol=1e-9)
    np.testing.assert_allclose(out[4]["grad"], out[1]["grad"], rtol=1e-7, atol=1e-10)
    assert max(abs(x) for x in out[1]["grad"]) > 1e-3


def _free_port():
    import socket
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _sweep_hosts(spec, out, n_hosts, *extra):
    """The same sweep command on ``n_hosts`` local processes (jax.distributed, Gloo), each
    with 2 forced host devices."""
    port = _free_port()
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu", JAX_ENABLE_X64="1")
    code = "import sys; from capjax import cli; sys.exit(cli.main(sys.argv[1:]))"
    procs = [subprocess.Popen(
        [sys.executable, "-c", code, "sweep", str(spec), "--out", str(out), "--chunk", "16",
         "--no-boundary", "--no-plots", "--no-progress", "--coordinator", f"localhost:{port}",
         "--num-processes", str(n_hosts), "--process-id", str(i), *extra],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for i in range(n_hosts)]
    outs = [p.communicate(timeout=600) for p in procs]
    return [(p.returncode, o, e) for p, (o, e) in zip(procs, outs)]


def test_two_hosts_equal_one_device_and_resume_on_one_host(runs):
    """A sweep over 2 processes x 2 devices (process 0 writes) gives the single-device
    outcomes; one stopped after a chunk on 2 hosts and finished on 1 host too."""
    spec, tmp, r1, _ = runs
    res = _sweep_hosts(spec, tmp / "hosts", 2)
    for rc, o, e in res:
        assert rc == 0, e[-2000:]
    assert "on 2 hosts" in res[0][1] and "cpu x4" in res[0][1]
    # Only process 0 reports. Gloo's C++ connection lines also reach stdout, from several
    # threads (so they can arrive split), hence the check is for capjax's own words.
    ours = ("wrote", "results.nc", "total", "cells/s")
    assert all(w in res[0][1] for w in ours)
    assert not [w for w in ours if w in res[1][1]], res[1][1][-2000:]
    with xr.open_dataset(tmp / "one" / "results.nc", engine="h5netcdf") as a, \
            xr.open_dataset(tmp / "hosts" / "results.nc", engine="h5netcdf") as b:
        _same(a, b)
    part = _sweep_hosts(spec, tmp / "hosts_resume", 2, "--max-chunks", "1")
    assert [rc for rc, _, _ in part] == [3, 3], part[0][2][-2000:]
    rest = _sweep(spec, tmp / "hosts_resume", "--devices", "1")
    assert rest.returncode == 0, rest.stderr[-2000:]
    with xr.open_dataset(tmp / "one" / "results.nc", engine="h5netcdf") as a, \
            xr.open_dataset(tmp / "hosts_resume" / "results.nc", engine="h5netcdf") as b:
        _same(a, b)


NO_COLLECTIVES_CODE = """
import re, sys
import jax
from capjax import bench, sweep
assert len(jax.devices()) == 2
roll, worlds = bench.bare_rollout("chidori", 4, 2)
with jax.enable_x64(False):
    bare = jax.jit(roll).lower(worlds).compile().as_text()
spec = sweep.load_spec({"name": "c", "robot": "chidori",
                        "simulation": {"duration": 0.5, "standing_time": 0.2},
                        "push": {"onset": 0.1}, "axes": {"impulse": {"values": [1.0, 2.0]}}})
lipm = sweep.Runner(spec.config, 4).compiled.as_text()
pat = r"\\b(all-reduce|all-gather|all-to-all|collective-permute|reduce-scatter)(-start)?\\("
print(len(re.findall(pat, bare)), len(re.findall(pat, lipm)), bare.count(" while("))
"""


def test_sharded_rollouts_have_no_collectives():
    """Rollouts sharded over 2 devices run per device (parallel.per_device): MJX's solver
    loop ("while any world is unconverged") must not all-reduce its condition across
    devices every iteration (under plain SPMD it did)."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    r = subprocess.run([sys.executable, "-c", NO_COLLECTIVES_CODE], env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    n_bare, n_lipm, n_while = map(int, r.stdout.split()[-3:])
    assert n_while > 0  # the solver loop is there
    assert n_bare == 0 and n_lipm == 0


def test_lapack_calls_and_the_safe_cpu_batch():
    """The batched LAPACK calls of a lowered program, with jaxlib's work estimates
    (Cholesky n^3/3, triangular solve m n k), and the largest batch keeping every call
    below the work at which jaxlib splits it over the thread pool."""
    import jax
    import jax.numpy as jnp

    from capjax import parallel

    def f(a, b):
        c = jax.scipy.linalg.cho_factor(a)
        x = jax.scipy.linalg.cho_solve(c, b[:, None])[:, 0]          # 20 x 1 solves
        dl = jax.jvp(jnp.linalg.cholesky, (a,), (a,))[1]             # 20 x 20 solves
        return x, dl

    f32 = jnp.float32  # (the session has x64 on)
    a = jnp.eye(20, dtype=f32)[None].repeat(16, 0)
    text = jax.jit(jax.vmap(f)).lower(a, jnp.ones((16, 20), f32)).as_text()
    calls = set(parallel.lapack_calls(text))
    assert {(t, b) for t, b, _ in calls} <= {("lapack_spotrf", 16), ("lapack_strsm", 16)}
    assert {w for _, _, w in calls} == {20 ** 3 // 3, 20 * 1 * 20, 20 * 20 * 20}
    # the 20 x 20 solves bind: 199,999 // 8,000
    assert parallel.cpu_lapack_max_batch(text, 16) == 24
    assert parallel.cpu_lapack_max_batch(jax.jit(jnp.sin).lower(a).as_text(), 16) is None
    # a call not batched over the rollouts: fine while small, never fixable by batch
    one = jax.jit(jnp.linalg.cholesky).lower(jnp.eye(20, dtype=f32)).as_text()
    assert parallel.cpu_lapack_max_batch(one, 16) == 16
    big = jax.jit(jnp.linalg.cholesky).lower(jnp.eye(100, dtype=f32)).as_text()
    assert parallel.cpu_lapack_max_batch(big, 16) == 0
