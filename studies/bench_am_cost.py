"""What realising angular momentum costs the full-body closed loop, measured side by side.

    python studies/bench_am_cost.py [--robot chidori] [--batches 8 32] [--duration 0.5]

For each batch, in one process and on the same device(s): bare MJX physics steps/s
(position servos, no controller), the closed loop with the momentum task (the measured
centroidal momentum ``A_G(q) qvel`` each tick and the IK's three momentum rows: the
default) and without it (``MjxConfig.momentum_task = False``), their ratios, and the
compile times. The realised AM's cost is ``1 - loop_with / loop_without`` (issue 18's
bound: at most 15 % of the loop). Steps/s are physics steps per second, best of
``--repeats`` runs after a warm-up, the two loops timed alternately (on a shared machine
the load drifts between runs). On a CPU the batch is
sharded over one XLA host device per core (set before JAX starts).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="chidori")
    ap.add_argument("--batches", type=int, nargs="+", default=[8, 32])
    ap.add_argument("--duration", type=float, default=0.5, help="s per rollout")
    ap.add_argument("--steps", type=int, default=100, help="bare MJX physics steps")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    if "jax" not in __import__("sys").modules:
        n = os.cpu_count() or 1
        os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={n}")
    import jax

    from capjax import bench, sweep, workloads
    dev = jax.devices()
    print(f"devices: {len(dev)} x {dev[0].platform} ({dev[0].device_kind}); robot {a.robot}; "
          f"{a.duration} s rollouts")
    print(f"{'batch':>6} {'bare MJX':>12} {'loop + AM':>12} {'loop - AM':>12} "
          f"{'with/bare':>9} {'w/o/bare':>9} {'AM cost':>8}  compile bare / with / w/o (s)")
    for b in a.batches:
        bare = bench.bench_mjx_bare(a.robot, b, n_steps=a.steps, repeats=a.repeats)
        # Both loops compiled first, then timed alternately (on a shared machine the load
        # drifts; interleaving keeps it the same for both), best of --repeats each.
        # (sweep._precision: float32, as the sweeps run the loop)
        runs = {}
        for name, cfg in (("on", {}), ("off", dict(momentum_task=False))):
            plant, sweep_cfg, runner = workloads.closed_loop_runner(a.robot, b, a.duration, **cfg)
            with sweep._precision(sweep_cfg):
                args = workloads.closed_loop_args(plant, runner, b, a.duration)
                jax.block_until_ready(runner.compiled(*args))
            runs[name] = (runner, args, sweep_cfg, workloads.physics_steps(plant, sweep_cfg))
        best = {k: np.inf for k in runs}
        for _ in range(max(1, a.repeats)):
            for k, (runner, args, sweep_cfg, _n) in runs.items():
                with sweep._precision(sweep_cfg):
                    t0 = time.perf_counter()
                    jax.block_until_ready(runner.compiled(*args))
                    best[k] = min(best[k], time.perf_counter() - t0)
        s0 = bare["steps_per_s"]
        s1, s2 = (b * runs[k][3] / best[k] for k in ("on", "off"))
        c1, c2 = (runs[k][0].compile_time for k in ("on", "off"))
        print(f"{b:6d} {s0:12,.0f} {s1:12,.0f} {s2:12,.0f} {s1 / s0:9.2f} {s2 / s0:9.2f} "
              f"{1 - s1 / s2:8.1%}  {bare['compile_s']:.1f} / {c1:.1f} / {c2:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
