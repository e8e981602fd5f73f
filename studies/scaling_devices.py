"""Sweep scaling over devices: the same spec on 1, 2, ... N devices, cells per second,
scaling efficiency, and agreement of every dataset with the 1-device one.

Each run is a fresh ``capjax sweep SPEC --devices n`` process (its own compilation; the
run time excludes it), so the figures are what a user sees. On a CPU-only machine pass
``--force-cpu-devices 4`` to split the host into 4 XLA devices (this measures the
overhead of sharding, not a speed-up, when there are fewer cores than devices). On a
multi-GPU host leave it out: the devices are the GPUs. Examples::

    python studies/scaling_devices.py --force-cpu-devices 4 --counts 1 2 4      # CPU, LIPM
    python studies/scaling_devices.py --spec studies/sweep_10k_mjx.toml --counts 1 2 4 8

Agreement: ``fell`` and ``detected`` identical cells (share), and the largest and the
99th-percentile absolute difference of ``margin`` (m) over the recovered cells, against
the 1-device dataset.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

DEFAULT_SPEC = """
name = "scaling"
robot = "chidori"
plant = "lipm"
[simulation]
dt = 0.005
duration = 4.0
[push]
duration = 0.1
phase = 0.5
[axes]
direction = {start = -180.0, stop = 174.375, num = 64}
impulse = {start = 0.0, stop = 100.0, num = 64}
support = {values = ["right", "left"]}
"""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", type=Path, default=None,
                    help="sweep spec (default: a LIPM sweep of 8192 cells)")
    ap.add_argument("--counts", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--chunk", type=int, default=None,
                    help="cells per chunk, the same for every count (default: the sweep's)")
    ap.add_argument("--force-cpu-devices", type=int, default=None, metavar="N")
    ap.add_argument("--out", type=Path, default=None, help="keep the runs here")
    args = ap.parse_args(argv)
    from capjax import results
    tmp = Path(args.out or tempfile.mkdtemp(prefix="capjax_scaling_"))
    tmp.mkdir(parents=True, exist_ok=True)
    spec = args.spec
    if spec is None:
        spec = tmp / "scaling.toml"
        spec.write_text(DEFAULT_SPEC)
    env = dict(os.environ)
    if args.force_cpu_devices:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") +
                            f" --xla_force_host_platform_device_count={args.force_cpu_devices}")
        env["JAX_PLATFORMS"] = "cpu"
    code = "import sys; from capjax import cli; sys.exit(cli.main(sys.argv[1:]))"
    rows, ref = [], None
    for n in args.counts:
        out = tmp / f"devices_{n}"
        cmd = [sys.executable, "-c", code, "sweep", str(spec), "--out", str(out), "--devices",
               str(n), "--no-boundary", "--no-plots", "--no-progress"]
        if args.chunk:
            cmd += ["--chunk", str(args.chunk)]
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if r.returncode != 0:
            print(f"{n} devices failed:\n{r.stderr[-2000:]}")
            continue
        ds = results.load_results(out / "results.nc")
        a = ds.attrs
        row = dict(n=n, device=a["device"], cells=a["cells"], chunk=a["chunk"],
                   compile=a["compile_time_s"], run=a["run_time_s"], rate=a["cells_per_s"])
        if ref is None:
            ref = ds
        row["same_fell"] = float(np.mean(ds["fell"].values == ref["fell"].values))
        row["same_detected"] = float(np.mean(ds["detected"].values == ref["detected"].values))
        d = np.abs(ds["margin"].values - ref["margin"].values)
        ok = ~(ds["fell"].values | ref["fell"].values)
        row["margin_diff"] = float(np.nanmax(np.where(ok, d, 0.0)))
        row["margin_p99"] = float(np.nanpercentile(d[ok], 99)) if ok.any() else float("nan")
        rows.append(row)
        print(f"{n} device(s) done: {row['rate']:,.0f} cells/s", flush=True)
    if not rows:
        return
    base = rows[0]["rate"] / rows[0]["n"]
    print(f"\nspec {spec.name}: {rows[0]['cells']} cells, chunk {rows[0]['chunk']}")
    print(f"{'devices':>7} {'device':>22} {'compile s':>9} {'run s':>8} {'cells/s':>10} "
          f"{'efficiency':>10} {'same fell':>9} {'same det.':>9} {'|d margin| m: max':>17} {'p99':>8}")
    for r in rows:
        print(f"{r['n']:>7} {r['device']:>22} {r['compile']:>9.1f} {r['run']:>8.2f} "
              f"{r['rate']:>10,.0f} {r['rate'] / (base * r['n']):>10.2f} {r['same_fell']:>9.1%} "
              f"{r['same_detected']:>9.1%} {r['margin_diff']:>17.2e} {r['margin_p99']:>8.1e}")


if __name__ == "__main__":
    main()
