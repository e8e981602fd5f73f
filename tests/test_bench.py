"""``capjax bench`` end to end on the CPU at a tiny size: every figure is printed, and the
numbers are positive and finite (speeds are measured, never asserted). The full run of
every figure is in tests/test_sweep_mjx.py, beside the sweep whose executable it reuses."""

import re

import pytest

from capjax import bench, cli


def _num(s):
    return float(s.replace(",", ""))


def test_bench_rejects_bad_batches():
    import argparse
    ap = argparse.ArgumentParser()
    bench.add_arguments(ap)
    with pytest.raises(SystemExit, match="positive integer or 'fit'"):
        bench._batches(ap.parse_args(["--batches", "lots"]), "cpu")
    with pytest.raises(SystemExit, match="must be >= 1"):
        bench._batches(ap.parse_args(["--batches", "0"]), "cpu")
    assert bench._batches(ap.parse_args([]), "cpu") == [16, 64]
    assert bench._batches(ap.parse_args([]), "gpu") == [1024, 4096, 16384, "fit"]


def test_fit_row_out_of_memory_is_retried_at_half_the_batch(monkeypatch, capsys):
    """The 'fit' batch comes from a linear memory estimate; XLA may need more at that size
    (an H100 ran out at 2^20): the row is retried at half the batch, here twice."""
    import argparse
    import types

    from capjax import sweep
    ran, configs = [], []

    def closed(robot, b, duration, repeats, devs, solver=None, **config):
        ran.append(b)
        configs.append(config)
        if b > 256:
            raise RuntimeError("RESOURCE_EXHAUSTED: Out of memory while trying to allocate")
        return dict(steps_per_s=2.0e5, compile_s=1.0, bytes_per_rollout=4096.0)

    monkeypatch.setattr(sweep, "mjx_plant",
                        lambda robot, solver=None: types.SimpleNamespace(timestep=0.002))
    monkeypatch.setattr(bench, "_solver", lambda plant: "stub")
    monkeypatch.setattr(bench, "bench_c_mujoco", lambda *a: dict(steps_per_s=1.0e5, threads=1))
    monkeypatch.setattr(bench, "bench_mjx_bare", lambda *a, **k: dict(steps_per_s=4.0e5, compile_s=1.0))
    monkeypatch.setattr(bench, "bench_mjx_closed", closed)
    monkeypatch.setattr(bench, "_fit_batch", lambda mem, devs, n: (1024, 2.0**30))
    monkeypatch.setattr(bench, "_lipm_table", lambda *a: None)
    swept = []

    def sweep_stub(robot, n, duration, devs, progress=False, **config):
        swept.append((n, duration, config))
        assert progress  # the long sweep shows its chunks (issue 20)
        return dict(n_cells=n, wall_s=3.0, setup_s=0.0, compile_s=2.0, run_s=1.0,
                    cells_per_s=n / 1.0, note="chunk 3", n_fell=1, n_diverged=0)

    monkeypatch.setattr(bench, "bench_sweep", sweep_stub)
    args = argparse.Namespace(duration=1.0, robot="chidori", c_batch=4, threads=1, repeats=1,
                              sweep_cells=3, sweep_duration=2.0, ik_linsolve="unrolled")
    bench._all(args, ["fit"], [object()])
    out = capsys.readouterr().out
    assert ran == [1024, 512, 256]
    # --ik-linsolve reaches the loop, and the timed sweep; jax alone where Warp cannot run
    assert configs == [{"physics": "jax", "ik_linsolve": "unrolled"}] * 3
    assert swept == [(3, 2.0, {"physics": "jax", "ik_linsolve": "unrolled"})]
    assert "physics: jax only (warp skipped: " in out
    assert "largest batch that fits: 1024" in out and "retrying at 256" in out
    # each stage is announced before it compiles, in order (issue 20)
    stages = [out.index(f"bench [{k}/4] ") for k in (1, 2, 3, 4)]
    assert stages == sorted(stages) and "full-body sweep of 3 pushes" in out[stages[3]:]
    assert re.search(r"^\s+256\s+jax\s+400,000\s+1\.0\s+200,000\s+1\.0\s+0\.50\s+2\.00\s+4\.0\s*$", out, re.M), out


_HLO = '''HloModule jit_roll

FileNames
1 "/x/capjax/bench.py"
2 "/x/mujoco/mjx/_src/forward.py"
3 "/x/mujoco/mjx/_src/solver.py"

FunctionNames
1 "roll"
2 "forward"
3 "named_scope.<locals>.wrapper"
4 "solve"
5 "_linesearch"

FileLocations
1 {file_name_id=1 function_name_id=1 line=10 end_line=10 column=1 end_column=2}
2 {file_name_id=2 function_name_id=2 line=20 end_line=20 column=1 end_column=2}
3 {file_name_id=2 function_name_id=3 line=30 end_line=30 column=1 end_column=2}
4 {file_name_id=3 function_name_id=4 line=40 end_line=40 column=1 end_column=2}
5 {file_name_id=3 function_name_id=5 line=50 end_line=50 column=1 end_column=2}

StackFrames
1 {file_location_id=1 parent_frame_id=1}
2 {file_location_id=2 parent_frame_id=2}
3 {file_location_id=3 parent_frame_id=3}
4 {file_location_id=4 parent_frame_id=4}
5 {file_location_id=5 parent_frame_id=5}

ENTRY %main {
  %fusion.7 = f32[4]{0} fusion(%p), kind=kLoop, metadata={op_name="jit(roll)/while/body/vmap(step)/forward/solve/while/body/mul" stack_frame_id=5}
  %dot.2 = f32[4]{0} dot(%p, %q), metadata={op_name="jit(roll)/while/body/mul" stack_frame_id=1}
  ROOT %copy.1 = f32[4]{0} copy(%fusion.7)
}
'''


def test_profile_charges_instructions_to_mjx_functions():
    """The HLO text's stack tables (parent ids printed one above) name the MJX function a
    pipeline stage called: a line-search kernel is charged to forward/solve."""
    from capjax import profile
    meta = profile.hlo_metadata(_HLO)
    assert meta["fusion.7"] == ("jit(roll)/while/body/vmap(step)/forward/solve/while/body/mul",
                                "forward/solve")
    assert meta["dot.2"] == ("jit(roll)/while/body/mul", "capjax bench.py")
    assert "copy.1" not in meta  # no metadata
    assert profile.stage_of(meta["fusion.7"][0]) == "solve"
    assert profile.stage_of("jit(f)/vmap(step)/forward/fwd_position/add") == "fwd_position"
    assert profile._union_ns([(0, 10), (5, 12), (20, 25)]) == pytest.approx(17)


def _stack_hlo(funcs):
    """An HLO module text whose one kernel sits under the Python stack ``funcs`` (root
    first; (function, file) pairs), in XLA's table layout (parent ids printed one above)."""
    files = sorted({f for _, f in funcs})
    rows = ["HloModule jit_roll", "", "FileNames"]
    rows += [f'{i + 1} "/x/{f}"' for i, f in enumerate(files)]
    rows += ["", "FunctionNames"] + [f'{i + 1} "{fn}"' for i, (fn, _) in enumerate(funcs)]
    rows += ["", "FileLocations"] + [
        f"{i + 1} {{file_name_id={files.index(f) + 1} function_name_id={i + 1} line=1 "
        f"end_line=1 column=1 end_column=2}}" for i, (_, f) in enumerate(funcs)]
    rows += ["", "StackFrames"] + [f"{i + 1} {{file_location_id={i + 1} parent_frame_id={i + 1}}}"
                                   for i in range(len(funcs))]
    rows += ["", "ENTRY %main {",
             f'  ROOT %fusion.1 = f32[4]{{0}} fusion(%p), kind=kLoop, metadata={{op_name="x" '
             f'stack_frame_id={len(funcs)}}}', "}"]
    return "\n".join(rows) + "\n"


_W = ("named_scope.<locals>.wrapper", "mujoco/mjx/_src/forward.py")


@pytest.mark.parametrize("funcs, part", [
    # mujoco-mjx 3.x: forward calls the solver itself
    ([("roll", "capjax/bench.py"), ("forward", "mujoco/mjx/_src/forward.py"), _W,
      ("solve", "mujoco/mjx/_src/solver.py"), ("_linesearch", "mujoco/mjx/_src/solver.py")],
     "forward/solve"),
    # mujoco-mjx 4.1: forward -> _forward -> solve (the private helper is not a callee)
    ([("roll", "capjax/bench.py"), ("step", "mujoco/mjx/_src/forward.py"), _W,
      ("forward", "mujoco/mjx/_src/forward.py"), _W, ("_forward", "mujoco/mjx/_src/forward.py"),
      _W, ("solve", "mujoco/mjx/_src/solver.py"), ("_linesearch", "mujoco/mjx/_src/solver.py")],
     "forward/solve"),
    ([("roll", "capjax/bench.py"), ("forward", "mujoco/mjx/_src/forward.py"),
      ("_forward", "mujoco/mjx/_src/forward.py"), ("fwd_position", "mujoco/mjx/_src/forward.py"),
      _W, ("kinematics", "mujoco/mjx/_src/smooth.py")], "fwd_position/kinematics"),
    ([("roll", "capjax/bench.py"), ("ik_step", "capjax/wholebody/ik.py"),
      ("cholesky", "jax/_src/lax/linalg.py")], "capjax ik.py"),
])
def test_profile_part_across_mjx_versions(funcs, part):
    from capjax import profile
    assert profile.hlo_metadata(_stack_hlo(funcs))["fusion.1"] == ("x", part)


def test_bench_profile_prints_kernel_shares(capsys):
    """A real trace of two bare MJX worlds on the CPU: every stage of the step shows up and
    the shares are of measured kernel time."""
    assert cli.main(["bench", "--plant", "profile", "--batches", "2", "--steps", "2"]) == 0
    out = capsys.readouterr().out
    m = re.search(r"bare MJX, chidori, batch 2 x 2 steps: ([\d,]+) steps/s while traced\n"
                  r"\s+wall ([\d.]+) ms, kernels ([\d.]+) ms \((\d+) launches\)", out)
    assert m, out
    assert _num(m.group(1)) > 0 and float(m.group(3)) > 0 and int(m.group(4)) > 100
    shares = dict((k, float(v)) for k, v in re.findall(
        r"^\s{4}(\S.*?)\s+[\d.]+ ms\s+([\d.]+)%$", out, re.M))
    for part in ("forward/solve", "fwd_position/kinematics", "fwd_position/collision",
                 "fwd_position/make_constraint"):
        assert shares.get(part, 0) > 0, (part, out)
    # parts under 0.1 % share one row: the rows add up to the kernel time (to rounding)
    assert 99 < sum(shares.values()) < 101, out


def test_fit_batch_leaves_headroom_for_xla(monkeypatch):
    """'fit' is the largest power of two within the memory fraction at FIT_HEADROOM times the
    measured bytes per rollout (XLA's temporaries grow faster than the batch)."""
    from capjax import sweep
    gib = 2.0 ** 30
    monkeypatch.setattr(sweep, "device_memory", lambda d: int(59.4 * gib))
    kib = 23.9 * 1024
    b, limit = bench._fit_batch(kib, [object()], 1)
    assert limit == int(59.4 * gib)
    assert b & (b - 1) == 0  # a power of two
    assert b * bench.FIT_HEADROOM * kib <= sweep.MEMORY_FRACTION * limit < 2 * b * bench.FIT_HEADROOM * kib
    assert b == 2 ** 19  # the H100 case: 2^20 needed ~42 KiB per rollout and did not fit
    monkeypatch.setattr(sweep, "device_memory", lambda d: None)
    assert bench._fit_batch(kib, [object()], 1) == (None, None)


def test_bench_linsolve_prints_every_solve(capsys):
    """studies/bench_linsolve.py: a row per IK linsolve, each agreeing with LAPACK's."""
    import importlib.util
    import pathlib

    from capjax.wholebody.ik import LINSOLVES
    path = pathlib.Path(__file__).parents[1] / "studies" / "bench_linsolve.py"
    spec = importlib.util.spec_from_file_location("bench_linsolve", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["--batches", "8", "--n", "4", "--repeats", "2"])
    out = capsys.readouterr().out
    rows = re.findall(r"^\s+8\s+(\w+)\s+([\d.]+)\s+([\d,]+)\s+([\d.]+)\s+([\d.e+-]+)\s*$",
                      out, re.M)
    assert [r[0] for r in rows] == list(LINSOLVES), out
    for _, _, rate, _, err in rows:
        assert _num(rate) > 0 and float(err) < 1e-4


def test_bench_sweep_says_its_estimate_and_shows_progress(monkeypatch, capsys):
    """The timed sweep (10,000 full-body pushes by default: ~17 min on a 2-core CPU) says
    its size and estimate before it starts and runs with the sweep's progress bar."""
    import types

    import numpy as np
    import xarray as xr

    from capjax import sweep
    seen = {}

    def run(spec, out, chunk=None, devices=None, progress=False):
        seen["progress"], seen["n"] = progress, spec.grid().n_cells
        return xr.Dataset({"fell": ("cell", np.zeros(3)), "diverged": ("cell", np.zeros(3))},
                          attrs=dict(compile_time_s=1.0, run_time_s=2.0, chunk=2))

    monkeypatch.setattr(sweep, "run_sweep", run)
    monkeypatch.setattr(sweep, "mjx_plant",
                        lambda robot, solver=None, physics="jax": types.SimpleNamespace())
    r = bench.bench_sweep("chidori", 3, 4.0, chunk=2, progress=True)
    out = capsys.readouterr().out
    assert seen == {"progress": True, "n": 3} and r["cells_per_s"] == 1.5
    assert re.search(r"full-body sweep of 3 pushes x 4 s on \d+ cpu device\(s\): about "
                     r"[\d.]+ (s|min) to run", out), out
