"""Issue 25: bare full-body physics on MJX's Warp implementation against its JAX one, in one
process, same model and solver settings; and the agreement of both with C MuJoCo.

    python studies/bench_warp.py --batches 4096 16384 65536 262144 --steps 100

Prints, per batch: steps/s and compile time of each backend and their ratio; then the qpos
error of each against C MuJoCo (float64) over a short pushed horizon (the worlds of
``capjax.bench.c_pushed_qpos``: nominal posture under the servos, a forward push on the
torso), and of one against the other. ``--json PATH`` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import time
import traceback

import numpy as np


def _worlds(robot, m, physics, batch, dtype):
    import jax
    import jax.numpy as jnp
    from capjax import physics as ph
    d = ph.make_data(m, physics, batch)
    rng = np.random.default_rng(0)
    qpos = np.repeat(robot.qpos0[None], batch, 0)
    qpos[:, 7:] += rng.normal(0, 0.01, (batch, m.nq - 7))
    ctrl = jnp.asarray(robot.ctrl0, dtype)
    return jax.vmap(lambda q: d.replace(qpos=q, ctrl=ctrl))(jnp.asarray(qpos, dtype))


def bare(robot, physics, batch, n_steps, repeats):
    import jax
    from capjax import physics as ph
    from capjax._mjx import mjx
    m = robot.mj_model
    mx = ph.put_model(m, physics)
    dx = _worlds(robot, m, physics, batch, np.float32)

    def roll(x):
        def body(x, _):
            return jax.vmap(lambda di: mjx.step(mx, di))(x), None
        return jax.lax.scan(body, x, None, length=n_steps)[0]

    t0 = time.perf_counter()
    compiled = jax.jit(roll).lower(dx).compile()
    t_c = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(dx))
    ts = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(dx))
        ts.append(time.perf_counter() - t0)
    finite = bool(np.all(np.isfinite(np.asarray(out.qpos))))
    return dict(compile_s=t_c, run_s=min(ts), steps_per_s=batch * n_steps / min(ts),
                finite=finite, overflow=ph.overflowed(out))


def pushed(robot, physics, n_steps, force=150.0, push_time=0.1):
    """qpos (n_steps, nq) of one world pushed as in ``capjax.bench.c_pushed_qpos``."""
    import jax
    import jax.numpy as jnp
    from capjax import physics as ph
    from capjax._mjx import mjx
    m = robot.mj_model
    mx = ph.put_model(m, physics)
    d = _worlds(robot, m, physics, 1, np.float32)
    d = d.replace(qpos=jnp.asarray(robot.qpos0, d.qpos.dtype)[None])
    torso = int(robot.body_id[robot.torso_body])
    n_push = int(round(push_time / m.opt.timestep))

    def roll(x):
        def body(x, k):
            f = jnp.where(k < n_push, force, 0.0).astype(x.xfrc_applied.dtype)
            x = x.replace(xfrc_applied=x.xfrc_applied.at[:, torso, 0].set(f))
            x = jax.vmap(lambda di: mjx.step(mx, di))(x)
            return x, x.qpos[0]
        return jax.lax.scan(body, x, jnp.arange(n_steps))[1]

    return np.asarray(jax.jit(roll)(d), np.float64)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="chidori")
    ap.add_argument("--batches", nargs="*", type=int, default=[4096, 16384, 65536, 262144])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--agree-steps", type=int, default=250)
    ap.add_argument("--backends", nargs="+", default=["jax", "warp"])
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    import jax
    from capjax import bench, physics as ph, robots, results
    from capjax.settings import configure_defaults
    configure_defaults()
    jax.config.update("jax_enable_x64", False)
    robot = robots.load_robot(args.robot)
    m = robot.mj_model
    print(f"device: {results._device_string(jax.devices())}; {bench._versions()}; "
          f"warp-lang {results._version('warp-lang')}", flush=True)
    o = m.opt
    print(f"{args.robot}: nq {m.nq} nv {m.nv}; timestep {o.timestep} s, solver {int(o.solver)} "
          f"(2 = Newton), {o.iterations} iterations, {o.ls_iterations} line-search, cone "
          f"{int(o.cone)}, integrator {int(o.integrator)}; float32; warp contacts/world "
          f"{ph.WARP_CONTACTS_PER_WORLD}, njmax {ph.warp_njmax(m)}", flush=True)
    out = dict(device=results._device_string(jax.devices()), bare=[], agreement={})
    # agreement first (small, quick)
    ref = bench.c_pushed_qpos(robot, n_steps=args.agree_steps)
    traj = {}
    for b in args.backends:
        try:
            t0 = time.perf_counter()
            traj[b] = pushed(robot, b, args.agree_steps)
            err = np.abs(traj[b] - ref)
            out["agreement"][b] = dict(max_abs=float(err.max()), end_abs=float(err[-1].max()),
                                       root_xyz_end=float(np.abs(err[-1, :3]).max()),
                                       wall_s=time.perf_counter() - t0)
            print(f"agreement {b} vs C MuJoCo over {args.agree_steps} steps: max |dq| "
                  f"{err.max():.2e}, at the end {err[-1].max():.2e} (root xyz "
                  f"{np.abs(err[-1, :3]).max():.2e} m)", flush=True)
        except Exception:  # noqa: BLE001
            traceback.print_exc()
    if len(traj) == 2:
        a, b = traj.values()
        e = np.abs(a - b)
        out["agreement"]["jax_vs_warp"] = dict(max_abs=float(e.max()), end_abs=float(e[-1].max()))
        print(f"agreement jax vs warp: max |dq| {e.max():.2e}, at the end {e[-1].max():.2e}",
              flush=True)
    print(f"{'batch':>8} " + " ".join(f"{b + ' steps/s':>16} {'compile s':>9}" for b in args.backends)
          + (f" {'warp/jax':>9}" if len(args.backends) == 2 else ""), flush=True)
    for batch in args.batches:
        row = dict(batch=batch)
        for b in args.backends:
            try:
                row[b] = bare(robot, b, batch, args.steps, args.repeats)
            except Exception as e:  # noqa: BLE001
                traceback.print_exc()
                row[b] = dict(error=str(e).splitlines()[0][:200])
        out["bare"].append(row)
        cells = []
        for b in args.backends:
            r = row[b]
            cells.append(f"{r['steps_per_s']:>16,.0f} {r['compile_s']:>9.1f}" if "steps_per_s" in r
                         else f"{'failed':>16} {'':>9}")
        ratio = ""
        if len(args.backends) == 2 and all("steps_per_s" in row[b] for b in args.backends):
            ratio = f" {row[args.backends[1]]['steps_per_s'] / row[args.backends[0]]['steps_per_s']:>9.2f}"
        flags = " ".join(f"{b}:{'' if row[b].get('finite', True) else 'NONFINITE '}"
                         f"{'OVERFLOW' if row[b].get('overflow') else ''}" for b in args.backends)
        print(f"{batch:>8} " + " ".join(cells) + ratio + f"  {flags}", flush=True)
        if args.json:
            with open(args.json, "w") as f:
                json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
