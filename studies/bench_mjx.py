"""Closed loop (controller + IK + MJX) against bare MJX physics, same robot and batch.

Prints, per batch size: compile time and physics steps per second of both, and their
ratio, on the default JAX device (on a CPU the batch is sharded over one host device per
core). Example::

    python studies/bench_mjx.py --robot chidori --batches 16 64 --duration 0.4
"""

from __future__ import annotations

import argparse

from capjax import parallel


def main(argv=None):
    parallel.use_all_cpu_cores()
    import jax
    from capjax import bench

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="chidori")
    ap.add_argument("--batches", type=int, nargs="+", default=[16, 64])
    ap.add_argument("--duration", type=float, default=0.4, help="rollout length (s)")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    d = jax.devices()[0]
    n = jax.device_count()
    print(f"device: {d.platform} {getattr(d, 'device_kind', '')} x{n}, jax {jax.__version__}, "
          f"robot {args.robot}, {args.duration} s rollouts, float32")
    print(f"{'batch':>7} {'bare compile s':>15} {'bare steps/s':>13} {'loop compile s':>15} "
          f"{'loop steps/s':>13} {'loop/bare':>10}")
    from capjax import robots
    # the physics step from the model alone (building an MjxPlant here would cost ~10 s)
    steps = int(round(args.duration / robots.load_robot(args.robot).mj_model.opt.timestep))
    for b in args.batches:
        b = parallel.round_up(b, n)
        tc_b, _, sps_b = bench.bench_mjx_bare(args.robot, b, steps, args.repeats)
        tc_l, _, sps_l = bench.bench_mjx_closed(args.robot, b, args.duration, args.repeats)
        print(f"{b:>7} {tc_b:>15.1f} {sps_b:>13,.0f} {tc_l:>15.1f} {sps_l:>13,.0f} {sps_l / sps_b:>10.2f}",
              flush=True)


if __name__ == "__main__":
    main()
