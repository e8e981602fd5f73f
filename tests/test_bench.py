"""``capjax bench`` end to end on the CPU at a tiny size: every figure is printed, and the
numbers are positive and finite (speeds are measured, never asserted)."""

import re

import pytest

from capjax import bench, cli


def _num(s):
    return float(s.replace(",", ""))


@pytest.mark.slow
def test_bench_all_prints_every_figure(capsys):
    # batch 2 of 2 s rollouts: the executable of tests/test_sweep_mjx.py's sweep (chunk 2,
    # 2 s), shared through the sweep's compile cache by whichever test runs first, and by
    # the timed sweep here
    argv = ["bench", "--batches", "2", "fit", "--duration", "2.0", "--repeats", "1",
            "--c-batch", "4", "--sweep-cells", "2", "--sweep-duration", "2.0"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "device: cpu" in out and "mujoco-mjx" in out
    m = re.search(r"C MuJoCo bare physics .*: ([\d,]+) steps/s", out)
    assert m and _num(m.group(1)) > 0
    row = re.search(r"^\s+2\s+([\d,]+)\s+([\d.]+)\s+([\d,]+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+"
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
