"""Throughput benchmarks (``capjax bench``): closed-loop steps per second on this device."""

from __future__ import annotations

import argparse
import time

import numpy as np


def _time_compiled(fn, arg, repeats):
    """Compile ``fn`` for ``arg``, warm up once, return (compile s, best run s)."""
    import jax
    t0 = time.perf_counter()
    compiled = fn.lower(arg).compile()
    t_compile = time.perf_counter() - t0
    jax.block_until_ready(compiled(arg))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(arg))
        times.append(time.perf_counter() - t0)
    return t_compile, min(times)


def lipm_pushes(n, seed=0):
    import jax.numpy as jnp
    import capjax as cj
    rng = np.random.default_rng(seed)
    f = lambda a: jnp.asarray(a, jnp.float32)
    return cj.Push(magnitude=f(rng.uniform(0, 600, n)), direction=f(rng.uniform(-np.pi, np.pi, n)),
                   onset=f(rng.uniform(0.8, 2.0, n)), duration=f(np.full(n, 0.1)),
                   height=f(np.ones(n)))


def bench_lipm(batch, duration=4.0, dt=0.005, repeats=3, devices=None):
    """Returns (compile s, run s, controller steps/s) of a ``batch`` of LIPM rollouts
    sharded over ``devices`` (default all)."""
    import jax
    import capjax as cj
    from capjax import parallel
    cfg = cj.LipmConfig(dt=dt, duration=duration)
    params, gait = cj.ControllerParams(), cj.GaitParams()
    mesh = parallel.batch_mesh(devices)
    pushes = parallel.shard_batch(lipm_pushes(batch), mesh)
    fn = jax.jit(lambda p: cj.simulate_batch(params, gait, p, cfg)[0])
    t_compile, t_run = _time_compiled(fn, pushes, repeats)
    return t_compile, t_run, batch * cfg.n_steps / t_run


def bench_mjx_bare(robot_name, batch, n_steps=200, repeats=2, devices=None):
    """Bare MJX physics (no controller): (compile s, run s, steps/s) for ``batch`` worlds
    holding the nominal posture under their position servos, sharded over ``devices``."""
    import jax
    import jax.numpy as jnp
    import mujoco
    from mujoco import mjx
    from capjax import parallel, robots
    robot = robots.load_robot(robot_name)
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos0
    d.ctrl[:] = robot.ctrl0
    mujoco.mj_forward(m, d)
    mx = mjx.put_model(m)
    dx = mjx.put_data(m, d)
    mesh = parallel.batch_mesh(devices)
    rng = np.random.default_rng(0)
    # small joint perturbations so the worlds differ
    qpos = np.repeat(robot.qpos0[None], batch, 0)
    qpos[:, 7:] += rng.normal(0, 0.01, (batch, m.nq - 7))
    batched = jax.vmap(lambda q: dx.replace(qpos=q))(jnp.asarray(qpos, dx.qpos.dtype))
    batched = parallel.shard_batch(batched, mesh)

    def roll(dxb):
        def body(x, _):
            return jax.vmap(lambda di: mjx.step(mx, di))(x), None
        return jax.lax.scan(body, dxb, None, length=n_steps)[0]

    fn = jax.jit(roll)
    t_compile, t_run = _time_compiled(fn, batched, repeats)
    return t_compile, t_run, batch * n_steps / t_run


def bench_mjx_closed(robot_name, batch, duration=1.0, repeats=2, devices=None):
    """Controller + IK + MJX closed loop: (compile s, run s, physics steps/s) for ``batch``
    pushed rollouts of ``duration`` s, sharded over ``devices``."""
    import jax
    from capjax import parallel
    from capjax.plants import mjx as pm
    plant = pm.MjxPlant(robot_name)
    cfg = pm.MjxConfig(duration=duration)
    params, gait = plant.default_params(), plant.default_gait()
    pushes = lipm_pushes(batch)
    pushes = pushes.replace(onset=pushes.onset * 0 + 0.5 * duration)
    mesh = parallel.batch_mesh(devices)
    pushes = parallel.shard_batch(pushes, mesh)
    roll = plant.rollout_fn(cfg)
    fn = jax.jit(lambda q: jax.vmap(lambda pi: roll(params, gait, pi)[0])(q))
    t_compile, t_run = _time_compiled(fn, pushes, repeats)
    n_phys = int(round(duration / plant.timestep))
    return t_compile, t_run, batch * n_phys / t_run


def bench_c_mujoco(robot_name, batch, n_steps=200, threads=None):
    """C MuJoCo bare physics with ``mujoco.rollout`` on ``threads`` threads (default all
    cores): (run s, steps/s)."""
    import os
    import mujoco
    from mujoco import rollout
    from capjax import robots
    robot = robots.load_robot(robot_name)
    m = robot.mj_model
    threads = threads or os.cpu_count() or 1
    datas = [mujoco.MjData(m) for _ in range(threads)]
    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos0
    d.ctrl[:] = robot.ctrl0
    mujoco.mj_forward(m, d)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state, spec)
    init = np.repeat(state[None], batch, 0)
    ctrl = np.repeat(np.repeat(robot.ctrl0[None, None], n_steps, 1), batch, 0)
    rollout.rollout(m, datas, init[:threads], ctrl[:threads])  # warm-up
    t0 = time.perf_counter()
    rollout.rollout(m, datas, init, ctrl)
    t_run = time.perf_counter() - t0
    return t_run, batch * n_steps / t_run


def add_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--plant", choices=["lipm", "mjx", "mjx-bare", "c-mujoco"], default="lipm",
                    help="lipm: controller + LIPM plant; mjx: controller + IK + MJX closed loop; "
                         "mjx-bare: MJX physics alone; c-mujoco: C MuJoCo rollout on every core")
    ap.add_argument("--robot", default="chidori", help="robot for the physics benchmarks")
    ap.add_argument("--steps", type=int, default=200, help="physics steps per world (mjx/c)")
    ap.add_argument("--batches", type=int, nargs="+", default=[256, 1024, 4096])
    ap.add_argument("--duration", type=float, default=4.0, help="rollout length (s)")
    ap.add_argument("--dt", type=float, default=0.005, help="control period (s)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--devices", type=int, default=None,
                    help="use only the first N devices (default: all)")


def run(args) -> None:
    import os
    import jax
    devs = jax.devices()[: args.devices] if args.devices else jax.devices()
    d = devs[0]
    what = {"lipm": f"controller + LIPM plant, dt {args.dt} s, {args.duration} s rollouts",
            "mjx-bare": f"bare MJX {args.robot}, {args.steps} steps",
            "mjx": f"closed loop (controller + IK + MJX) {args.robot}, {args.duration} s rollouts",
            "c-mujoco": f"C MuJoCo {args.robot}, mujoco.rollout on {os.cpu_count()} threads, "
                        f"{args.steps} steps"}[args.plant]
    print(f"device: {d.platform} {getattr(d, 'device_kind', '')} x{len(devs)}, jax {jax.__version__}, "
          f"{what}")
    print(f"{'batch':>8} {'compile s':>10} {'run s':>8} {'steps/s':>14}")
    for b in args.batches:
        b = -(-b // len(devs)) * len(devs)
        if args.plant == "lipm":
            tc, tr, sps = bench_lipm(b, args.duration, args.dt, args.repeats, devs)
        elif args.plant == "mjx":
            tc, tr, sps = bench_mjx_closed(args.robot, b, args.duration, args.repeats, devs)
        elif args.plant == "mjx-bare":
            tc, tr, sps = bench_mjx_bare(args.robot, b, args.steps, args.repeats, devs)
        else:
            tc = 0.0
            tr, sps = bench_c_mujoco(args.robot, b, args.steps)
        print(f"{b:>8} {tc:>10.2f} {tr:>8.3f} {sps:>14,.0f}", flush=True)


def main(argv=None) -> None:
    from capjax import parallel
    parallel.use_all_cpu_cores()
    ap = argparse.ArgumentParser(description="Closed-loop controller steps per second.")
    add_arguments(ap)
    run(ap.parse_args(argv))


if __name__ == "__main__":
    main()
