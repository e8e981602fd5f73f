"""What realising angular momentum costs the full-body closed loop, measured side by side.

    python studies/bench_am_cost.py [--robot chidori] [--batches 8 32] [--duration 0.5]

For each batch, in one process and on the same device(s): bare MJX physics steps/s
(position servos, no controller), the closed loop with the momentum task (the measured
centroidal momentum ``A_G(q) qvel`` each tick and the IK's three momentum rows: the
default) and without it (``MjxConfig.momentum_task = False``), their ratios, and the
compile times. The realised AM's cost is ``1 - loop_with / loop_without`` (issue 18's
bound: at most 15 % of the loop). Steps/s are physics steps per second, best of
``--repeats`` runs after a warm-up (``capjax.bench``'s timing). On a CPU the batch is
sharded over one XLA host device per core (set before JAX starts).
"""

from __future__ import annotations

import argparse
import os


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="chidori")
    ap.add_argument("--batches", type=int, nargs="+", default=[8, 32])
    ap.add_argument("--duration", type=float, default=0.5, help="s per rollout")
    ap.add_argument("--steps", type=int, default=100, help="bare MJX physics steps")
    ap.add_argument("--repeats", type=int, default=2)
    a = ap.parse_args(argv)
    if "jax" not in __import__("sys").modules:
        n = os.cpu_count() or 1
        os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={n}")
    import jax

    from capjax import bench
    dev = jax.devices()
    print(f"devices: {len(dev)} x {dev[0].platform} ({dev[0].device_kind}); robot {a.robot}; "
          f"{a.duration} s rollouts")
    print(f"{'batch':>6} {'bare MJX':>12} {'loop + AM':>12} {'loop - AM':>12} "
          f"{'with/bare':>9} {'w/o/bare':>9} {'AM cost':>8}  compile bare / with / w/o (s)")
    for b in a.batches:
        bare = bench.bench_mjx_bare(a.robot, b, n_steps=a.steps, repeats=a.repeats)
        run = bench._float32(bench.bench_mjx_closed)
        on = run(a.robot, b, duration=a.duration, repeats=a.repeats)
        off = run(a.robot, b, duration=a.duration, repeats=a.repeats, momentum_task=False)
        s0, s1, s2 = bare["steps_per_s"], on["steps_per_s"], off["steps_per_s"]
        print(f"{b:6d} {s0:12,.0f} {s1:12,.0f} {s2:12,.0f} {s1 / s0:9.2f} {s2 / s0:9.2f} "
              f"{1 - s1 / s2:8.1%}  {bare['compile_s']:.1f} / {on['compile_s']:.1f} / "
              f"{off['compile_s']:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
