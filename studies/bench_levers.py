"""Speed levers of the full-body closed loop, each measured and checked for accuracy.

For every variant (solver iterations, line-search iterations, solver, IK iterations per
tick, the IK's linear solve (``cholu``), control decimation, scan unrolling, a longer
physics step) this runs the same fixed
set of pushes (``--directions`` x ``--impulses`` 0.1 s pushes at mid right single
support, ``--duration`` s rollouts, CHIDORI) as one batch through the sweep's executable,
and prints its compile time and closed-loop physics steps per second. Accuracy, per
variant:

* physics against C MuJoCo: a 0.5 s open-loop rollout (servos holding the nominal posture,
  a 150 N push on the torso for 0.1 s) in MJX with the variant's solver settings against C
  MuJoCo with the same settings (implementation error) and against C MuJoCo with an
  accurate solver (100 iterations, 50 line-search: truncation error); max |qpos| error.
* recovery against the accurate reference variant (``reference``: 16 solver iterations,
  16 line-search, 3 IK iterations): the share of pushes with the same outcome (fell or
  not), and the mean |difference| of the largest recovered impulse per direction (N s).

Records of each variant go to ``--out`` as ``<variant>.npz``, so variants measured in
separate runs (one device call each) are compared with ``--compare DIR``. Examples::

    python studies/bench_levers.py --out /tmp/levers                    # every variant
    python studies/bench_levers.py --variants reference baseline iter2 --out $OUT
    python studies/bench_levers.py --compare /tmp/levers                # agreement table
    python studies/bench_levers.py --directions 2 --impulses 2 --duration 0.3 \\
        --variants reference baseline --out /tmp/lv                     # tiny, CPU
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

#: name -> (SolverSettings overrides, MjxConfig overrides)
VARIANTS = {
    "reference": (dict(iterations=16, ls_iterations=16), dict(ik_iterations=3)),
    "baseline": ({}, {}),
    "iter2": (dict(iterations=2), {}),
    "iter1": (dict(iterations=1), {}),
    "ls4": (dict(ls_iterations=4), {}),
    "iter2ls4": (dict(iterations=2, ls_iterations=4), {}),
    "cg": (dict(solver="cg"), {}),
    "ik1": ({}, dict(ik_iterations=1)),
    "decim2": ({}, dict(decimation=2)),
    "unroll2": ({}, dict(scan_unroll=2)),
    "cholu": ({}, dict(ik_linsolve="unrolled")),
    "dt3ms": (dict(timestep=0.003), {}),
}


def _pushes(n_dir, n_imp, high, t_onset):
    from capjax import Push
    d = np.deg2rad(np.linspace(-180, 180, n_dir, endpoint=False))
    imp = np.linspace(high / n_imp, high, n_imp)
    D, I = np.meshgrid(d, imp, indexing="ij")
    n = D.size
    return Push(magnitude=(I / 0.1).ravel(), direction=D.ravel(), onset=np.full(n, t_onset),
                duration=np.full(n, 0.1), height=np.ones(n)), d, imp


def run_variant(name, robot, pushes, duration, devices=None, repeats=1):
    from capjax import robots, sweep
    from capjax.bench import closed_loop_runner, physics_steps
    from capjax.parallel import round_up
    s_over, c_over = VARIANTS[name]
    solver = robots.SolverSettings(**s_over) if s_over else None
    devs = sweep._devices(devices)
    n = len(pushes.magnitude)
    t0 = time.perf_counter()
    sweep.mjx_plant(robot, solver)
    t_setup = time.perf_counter() - t0
    plant, cfg, runner = closed_loop_runner(robot, round_up(n, len(devs)), duration, devs, solver,
                                            **c_over)
    params = plant.default_params()
    params = sweep._broadcast_params(params.replace(
        strategies=params.strategies.replace(fall_mode=0.0)), n)
    rec = runner.fetch(runner.dispatch(params, plant.default_gait(), pushes))  # warm-up
    times = []
    for _ in range(max(1, repeats)):
        t1 = time.perf_counter()
        rec = runner.fetch(runner.dispatch(params, plant.default_gait(), pushes))
        times.append(time.perf_counter() - t1)
    return rec, dict(setup_s=t_setup, compile_s=runner.compile_time, run_s=min(times),
                     steps_per_s=runner.chunk * physics_steps(plant, cfg) / min(times),
                     batch=runner.chunk,
                     device=f"{devs[0].platform} {getattr(devs[0], 'device_kind', '')} x{len(devs)}")


def physics_error(robot, s_over, n_steps=250, force=150.0):
    """(max |qpos| MJX - C same settings, max |qpos| MJX - C accurate) over an open-loop
    pushed rollout of ``n_steps`` physics steps."""
    import jax
    import mujoco
    from mujoco import mjx

    from capjax import robots
    from capjax.bench import c_pushed_qpos
    solver = robots.SolverSettings(**s_over)
    r = robots.load_robot(robot, solver=solver)
    acc = robots.load_robot(robot, solver=robots.SolverSettings(
        **{**s_over, "iterations": 100, "ls_iterations": 50}))
    torso = int(r.body_id[r.torso_body])
    n_push = int(round(0.1 / solver.timestep))

    m = r.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = r.qpos0
    d.ctrl[:] = r.ctrl0
    mujoco.mj_forward(m, d)
    with jax.enable_x64(False):
        mx = mjx.put_model(m)
        dx = mjx.put_data(m, d)

        def body(dd, k):
            xf = dd.xfrc_applied.at[torso, 0].set(jax.numpy.where(k < n_push, force, 0.0))
            dd = mjx.step(mx, dd.replace(xfrc_applied=xf))
            return dd, dd.qpos

        _, q = jax.jit(lambda dd: jax.lax.scan(body, dd, np.arange(n_steps)))(dx)
    q = np.asarray(q)
    c_traj = lambda rb: c_pushed_qpos(rb, n_steps, force)
    return float(np.abs(q - c_traj(r)).max()), float(np.abs(q - c_traj(acc)).max())


def _largest_recovered(fell, n_dir, imp):
    f = fell.reshape(n_dir, len(imp))
    out = np.zeros(n_dir)
    for i in range(n_dir):
        first = np.argmax(f[i]) if f[i].any() else len(imp)
        out[i] = imp[first - 1] if first > 0 else 0.0
    return out


def compare(out_dir: Path, against: str = "reference") -> None:
    ref_p = out_dir / f"{against}.npz"
    if not ref_p.exists():
        raise SystemExit(f"{ref_p} is missing: run the {against!r} variant first")
    ref = np.load(ref_p)
    meta = json.loads((out_dir / "levers.json").read_text()) if (out_dir / "levers.json").exists() else {}
    n_dir, imp = int(ref["n_dir"]), ref["impulses"]
    b_ref = _largest_recovered(ref["fell"], n_dir, imp)
    print(f"agreement with {against!r} on {ref['fell'].size} pushes ({n_dir} directions x "
          f"{len(imp)} impulses up to {imp[-1]:g} N s); grid step {imp[1] - imp[0] if len(imp) > 1 else 0:g} N s")
    print(f"{'variant':>10} {'device':>22} {'steps/s':>12} {'x baseline':>10} {'compile s':>9} "
          f"{'same outcome':>12} {'|d boundary| N s':>16} {'qpos err C same':>15} {'C accurate':>10}")
    base = meta.get("baseline", {}).get("steps_per_s")
    for p in sorted(out_dir.glob("*.npz")):
        v = p.stem
        z = np.load(p)
        if z["fell"].shape != ref["fell"].shape:
            print(f"{v:>10} (skipped: {z['fell'].size} pushes, not the same grid as {against!r})")
            continue
        same = float(np.mean(z["fell"] == ref["fell"]))
        db = float(np.mean(np.abs(_largest_recovered(z["fell"], n_dir, imp) - b_ref)))
        m = meta.get(v, {})
        sps = m.get("steps_per_s", float("nan"))
        print(f"{v:>10} {m.get('device', '?'):>22} {sps:>12,.0f} "
              f"{sps / base if base else float('nan'):>10.2f} {m.get('compile_s', float('nan')):>9.1f} "
              f"{same:>12.1%} {db:>16.2f} {m.get('err_same', float('nan')):>15.1e} "
              f"{m.get('err_accurate', float('nan')):>10.1e}")


def main(argv=None):
    from capjax import parallel
    parallel.use_all_cpu_cores()
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--robot", default="chidori")
    ap.add_argument("--directions", type=int, default=64)
    ap.add_argument("--impulses", type=int, default=64)
    ap.add_argument("--max-impulse", type=float, default=40.0, help="N s")
    ap.add_argument("--duration", type=float, default=4.0, help="s")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--out", type=Path, default=Path("results/levers"))
    ap.add_argument("--compare", type=Path, default=None, metavar="DIR",
                    help="only print the agreement table of the variants in DIR")
    ap.add_argument("--against", default="reference", choices=list(VARIANTS),
                    help="the variant the others are compared with (default: reference)")
    ap.add_argument("--no-physics-check", action="store_true")
    args = ap.parse_args(argv)
    if args.compare:
        compare(args.compare, args.against)
        return
    args.out.mkdir(parents=True, exist_ok=True)
    onset = 1.0 + 0.5 * 0.96  # mid right single support of the full-body gait (1.2 s, 20 % DS)
    pushes, d, imp = _pushes(args.directions, args.impulses, args.max_impulse, onset)
    meta_p = args.out / "levers.json"
    meta = json.loads(meta_p.read_text()) if meta_p.exists() else {}
    for v in args.variants:
        rec, m = run_variant(v, args.robot, pushes, args.duration, repeats=args.repeats)
        if not args.no_physics_check:
            m["err_same"], m["err_accurate"] = physics_error(args.robot, VARIANTS[v][0])
        np.savez(args.out / f"{v}.npz", fell=rec["fell"], margin=rec["margin"],
                 step_shift=rec["step_shift"], n_dir=args.directions, impulses=imp)
        meta[v] = m
        meta_p.write_text(json.dumps(meta, indent=1))
        print(f"{v}: {m['steps_per_s']:,.0f} steps/s at batch {m['batch']} (compile "
              f"{m['compile_s']:.1f} s, run {m['run_s']:.2f} s) on {m['device']}; "
              f"fell {int(rec['fell'].sum())}/{rec['fell'].size}"
              + (f"; qpos err vs C same {m['err_same']:.1e}, vs C accurate {m['err_accurate']:.1e}"
                 if "err_same" in m else ""), flush=True)
    if (args.out / f"{args.against}.npz").exists():
        compare(args.out, args.against)


if __name__ == "__main__":
    main()
