"""Throughput benchmarks (``capjax bench``), measured side by side on one device.

``capjax bench`` (``--plant all``, the default) prints, for each batch size: bare MJX
physics steps per second of the robot (position servos holding the nominal posture, no
controller), the closed loop (controller + IK + MJX) steps per second, their ratio, the
compile time of each, and the device memory per rollout (arguments, outputs and
temporaries of the compiled program); C MuJoCo's bare-physics rate on every CPU core of
the machine (``mujoco.rollout``, one thread per core) and the closed loop's multiple of
it; the LIPM plant's controller steps per second; the largest batch that fits the device
memory; and the wall time of a full-body push sweep (default 10,000 pushes of 4 s
rollouts) with its setup, compile and run times. The single-plant modes
(``--plant lipm|mjx|mjx-bare|c-mujoco``) print one of these tables alone. Bare MJX, the
closed loop and the sweep are timed on each physics backend of ``--physics`` (default:
``jax`` and, where MuJoCo Warp runs, ``warp``; :mod:`capjax.physics`), one row each.

Steps per second count physics steps (MJX, C MuJoCo) or controller ticks (LIPM):
rollouts x steps / best run time of ``--repeats`` runs after a warm-up. On a CPU the batch
is sharded over one XLA host device per core.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from capjax.workloads import (bare_rollout, closed_loop_args, closed_loop_runner,  # noqa: F401
                              lipm_pushes, physics_steps)

#: Default batch sizes per platform (a CPU is too slow for GPU-sized batches).
DEFAULT_BATCHES = {"cpu": ("16", "64"), "gpu": ("1024", "4096", "16384", "fit")}


def _memory_per_rollout(compiled, batch: int, n_dev: int) -> float:
    """Bytes of device memory per rollout of a compiled sharded program (NaN if unknown)."""
    try:
        m = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - backends without memory analysis
        return float("nan")
    if m is None:
        return float("nan")
    per_dev = (m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
               - m.alias_size_in_bytes)
    return per_dev * n_dev / batch


def _time_compiled(fn, args, repeats, mesh, batch):
    """Compile ``fn`` for ``args`` (``batch`` rollouts over ``mesh``), warm up once, time
    ``repeats`` runs. Returns dict(compile_s, run_s (best), bytes_per_rollout)."""
    import jax

    from capjax import parallel
    args = args if isinstance(args, tuple) else (args,)
    n_dev = mesh.size
    t0 = time.perf_counter()
    lowered = fn.lower(*args)
    parallel.check_cpu_lapack(lowered, batch // n_dev, mesh.devices.flat[0], "batch")
    compiled = lowered.compile()
    t_compile = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return dict(compile_s=t_compile, run_s=min(times),
                bytes_per_rollout=_memory_per_rollout(compiled, batch, n_dev))


def bench_lipm(batch, duration=4.0, dt=0.005, repeats=3, devices=None) -> dict:
    """A ``batch`` of LIPM closed-loop rollouts sharded over ``devices`` (default all):
    dict(compile_s, run_s, steps_per_s (controller ticks), bytes_per_rollout)."""
    import jax
    import capjax as cj
    from capjax import parallel
    cfg = cj.LipmConfig(dt=dt, duration=duration)
    params, gait = cj.ControllerParams(), cj.GaitParams()
    mesh = parallel.batch_mesh(devices)
    pushes = parallel.shard_batch(lipm_pushes(batch), mesh)
    fn = jax.jit(parallel.per_device(lambda p: cj.simulate_batch(params, gait, p, cfg)[0],
                                     mesh, (parallel.BATCHED,)))
    r = _time_compiled(fn, pushes, repeats, mesh, batch)
    r["steps_per_s"] = batch * cfg.n_steps / r["run_s"]
    return r


def bench_mjx_bare(robot_name, batch, n_steps=200, repeats=2, devices=None, solver=None,
                   physics="jax") -> dict:
    """Bare MJX physics of :func:`bare_rollout` on the ``physics`` backend: dict(compile_s,
    run_s, steps_per_s, bytes_per_rollout)."""
    import jax
    from capjax import parallel
    roll, batched = bare_rollout(robot_name, batch, n_steps, devices, solver, physics)
    r = _time_compiled(jax.jit(roll), batched, repeats, parallel.batch_mesh(devices), batch)
    r["steps_per_s"] = batch * n_steps / r["run_s"]
    return r


def _float32(fn):
    """Run a benchmark with x64 off (float32 throughout, also in a float64 session)."""
    import functools

    @functools.wraps(fn)
    def wrapped(*a, **k):
        import jax
        with jax.enable_x64(False):
            return fn(*a, **k)

    return wrapped


bench_mjx_bare = _float32(bench_mjx_bare)


def bench_mjx_closed(robot_name, batch, duration=1.0, repeats=2, devices=None, solver=None,
                     physics="jax", **config) -> dict:
    """Controller + IK + MJX closed loop: ``batch`` rollouts of ``duration`` s pushed at
    mid-rollout (0-600 N, 0.1 s, random directions), sharded over ``devices``, through
    :func:`closed_loop_runner` (``solver``, ``config`` as there). dict(compile_s, setup_s,
    run_s, steps_per_s (physics steps), bytes_per_rollout)."""
    import jax
    from capjax import sweep
    plant, cfg, runner = closed_loop_runner(robot_name, batch, duration, devices, solver, physics,
                                            **config)
    args = closed_loop_args(plant, runner, batch, duration)
    with sweep._precision(cfg):
        jax.block_until_ready(runner.compiled(*args))
        times = []
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            jax.block_until_ready(runner.compiled(*args))
            times.append(time.perf_counter() - t0)
    n_dev = len(runner.devices)
    return dict(compile_s=runner.compile_time, setup_s=runner.setup_time, run_s=min(times),
                steps_per_s=batch * physics_steps(plant, cfg) / min(times),
                bytes_per_rollout=(runner.device_bytes or float("nan")) * n_dev / batch)


def c_pushed_qpos(robot, n_steps=250, force=150.0, push_time=0.1) -> np.ndarray:
    """C MuJoCo reference trajectory for accuracy checks: ``robot`` (a loaded
    :class:`capjax.robots.Robot`, with its solver settings) holding the nominal posture
    under its servos, ``force`` N forward on the torso for ``push_time`` s; qpos of every
    one of ``n_steps`` physics steps, shape (n_steps, nq)."""
    import mujoco
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos0
    d.ctrl[:] = robot.ctrl0
    mujoco.mj_forward(m, d)
    torso = int(robot.body_id[robot.torso_body])
    n_push = int(round(push_time / m.opt.timestep))
    out = np.zeros((n_steps, m.nq))
    for k in range(n_steps):
        d.xfrc_applied[torso, 0] = force if k < n_push else 0.0
        mujoco.mj_step(m, d)
        out[k] = d.qpos
    return out


def bench_c_mujoco(robot_name, batch, n_steps=200, threads=None, solver=None) -> dict:
    """C MuJoCo bare physics with ``mujoco.rollout`` on ``threads`` threads (default every
    core), same worlds as :func:`bench_mjx_bare`: dict(run_s, steps_per_s, threads)."""
    import mujoco
    from mujoco import rollout
    from capjax import robots
    robot = robots.load_robot(robot_name, solver=solver)
    m = robot.mj_model
    threads = threads or os.cpu_count() or 1
    datas = [mujoco.MjData(m) for _ in range(threads)]
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    rng = np.random.default_rng(0)
    init = np.zeros((batch, mujoco.mj_stateSize(m, spec)))
    for i in range(batch):
        d.qpos[:] = robot.qpos0
        d.qpos[7:] += rng.normal(0, 0.01, m.nq - 7)
        d.qvel[:] = 0
        mujoco.mj_forward(m, d)
        mujoco.mj_getState(m, d, init[i], spec)
    ctrl = np.broadcast_to(robot.ctrl0[None, None], (batch, n_steps, m.nu)).copy()
    rollout.rollout(m, datas, init[:threads], ctrl[:threads])  # warm-up
    t0 = time.perf_counter()
    rollout.rollout(m, datas, init, ctrl)
    t_run = time.perf_counter() - t0
    return dict(run_s=t_run, steps_per_s=batch * n_steps / t_run, threads=threads)


def bench_sweep(robot_name="chidori", n_cells=10000, duration=4.0, devices=None,
                chunk=None, progress: bool = False, physics="jax", **config) -> dict:
    """Wall time of a full-body sweep of ``n_cells`` random pushes (direction, impulse
    0-38 N s, onset phase of the first right single support; 0.1 s; ``duration`` s
    rollouts), chunk chosen to fit the device (:func:`capjax.sweep.choose_chunk`) unless
    given; ``config``: more ``[simulation]`` (MjxConfig) fields. dict(setup_s, compile_s,
    run_s, wall_s, cells_per_s, chunk, note, n_fell). ``progress``: print the estimate
    before it starts and a progress bar over its chunks (it runs for minutes on a CPU)."""
    from capjax import sweep
    raw = {"name": "bench_sweep", "robot": robot_name, "plant": "mjx", "seed": 0,
           "simulation": {"duration": float(duration), "physics": physics, **config},
           "gait": {"step_time": 1.2, "ds_ratio": 0.2},
           "params": {"strategies": {"fall_mode": 0.0}},
           "push": {"duration": 0.1, "height": 1.0, "support": "right", "step": 0},
           "axes": {"direction": {"random": {"low": -180.0, "high": 180.0}, "num": n_cells},
                    "impulse": {"random": {"low": 0.0, "high": 38.0}, "num": n_cells},
                    "phase": {"random": {"low": 0.0, "high": 1.0}, "num": n_cells}}}
    spec = sweep.load_spec(raw)
    devs = sweep._devices(devices)
    if progress:
        est = sweep.estimate(spec, n_cells, n_devices=len(devs), platform=devs[0].platform)
        print(f"full-body sweep of {n_cells:,} pushes x {duration:g} s on {len(devs)} "
              f"{devs[0].platform} device(s): about {_minutes(est['seconds'])} to run, plus "
              f"the plant setup and compile (30-120 s on a CPU) ...", flush=True)
    t0 = time.perf_counter()
    sweep.mjx_plant(robot_name, None, physics=physics)  # the MJX model and its layout (cached)
    t_setup = time.perf_counter() - t0
    if chunk is None:
        chunk, note = sweep.choose_chunk(spec.config, n_cells, devs)  # compiles on a GPU
    else:
        note = f"chunk {chunk} cells (given)"
    t_choose = time.perf_counter() - t0 - t_setup
    ds = sweep.run_sweep(spec, None, chunk=chunk, devices=devs, progress=progress)
    wall = time.perf_counter() - t0
    a = ds.attrs
    return dict(setup_s=t_setup, compile_s=t_choose + a["compile_time_s"], run_s=a["run_time_s"],
                wall_s=wall, cells_per_s=n_cells / a["run_time_s"], chunk=int(a["chunk"]),
                note=note, n_fell=int(ds["fell"].sum()), n_diverged=int(ds["diverged"].sum()),
                n_cells=n_cells)


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


def _stage(args, k: int, n: int, what: str) -> None:
    """``bench [k/n] what ...``: each stage says what it is about to compile and time."""
    print(f"bench [{k}/{n}] {what} ...", flush=True)


# ---- command line ---------------------------------------------------------------------------

def add_arguments(ap: argparse.ArgumentParser) -> None:
    from capjax.wholebody.ik import LINSOLVES
    ap.add_argument("--plant", choices=["all", "lipm", "mjx", "mjx-bare", "c-mujoco", "profile",
                                        "profile-loop"],
                    default="all",
                    help="all (default): every figure side by side; lipm: controller + LIPM "
                         "plant; mjx: controller + IK + MJX closed loop; mjx-bare: MJX physics "
                         "alone; c-mujoco: C MuJoCo rollout on every core; profile: a device "
                         "trace of bare MJX (--steps, default 20) with the kernel time per MJX "
                         "function; profile-loop: the same of the closed loop (--duration, "
                         "default 0.1 s)")
    ap.add_argument("--robot", default="chidori", help="robot for the physics benchmarks")
    ap.add_argument("--batches", nargs="+", default=None, metavar="B",
                    help="batch sizes; 'fit' = the largest the device memory holds (from the "
                         "closed loop's measured memory per rollout); default: 16 64 on a CPU, "
                         "1024 4096 16384 fit on a GPU")
    ap.add_argument("--duration", type=float, default=None,
                    help="rollout length (s); default 1.0 for MJX/C MuJoCo, 4.0 for the LIPM")
    ap.add_argument("--steps", type=int, default=None,
                    help="physics steps per world of mjx-bare/c-mujoco (default: duration / "
                         "physics step)")
    ap.add_argument("--dt", type=float, default=0.005, help="LIPM control period (s)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--devices", type=int, default=None,
                    help="use only the first N devices (default: all)")
    ap.add_argument("--threads", type=int, default=None,
                    help="C MuJoCo threads (default: every core)")
    ap.add_argument("--c-batch", type=int, default=4096,
                    help="worlds of the C MuJoCo run (its rate does not depend on the batch "
                         "beyond the thread count)")
    ap.add_argument("--sweep-cells", type=int, default=10000,
                    help="pushes of the timed full-body sweep (--plant all; 0: skip it)")
    ap.add_argument("--sweep-duration", type=float, default=4.0,
                    help="rollout length of the timed sweep (s)")
    ap.add_argument("--sensors", action="store_true",
                    help="evaluate the robot's sensors (IMU) in every physics benchmark (off by "
                         "default, as in sweeps: nothing reads them; see SolverSettings.sensors)")
    ap.add_argument("--no-progress", action="store_true",
                    help="no progress bar over the timed sweep's chunks")
    ap.add_argument("--deterministic", action="store_true",
                    help="time with XLA's deterministic GPU ops (capjax sweep --deterministic: "
                         "about 2.2x the closed loop's GPU run time on an H100)")
    ap.add_argument("--physics", nargs="+", choices=["jax", "warp"], default=None,
                    help="physics backends to time side by side (simulation.physics); "
                         "default: jax and warp where MuJoCo Warp runs (warp-lang and an "
                         "NVIDIA GPU), else jax alone")
    ap.add_argument("--ik-linsolve", choices=LINSOLVES, default="lapack",
                    help="how the closed loop's IK solves its LM steps (MjxConfig.ik_linsolve)")


def _backends(args) -> list:
    """The physics backends of this run (``--physics``; default: every one that runs here),
    each checked (an error naming --physics where one cannot run)."""
    from capjax import physics as physics_lib
    if getattr(args, "physics", None):
        return [physics_lib.check(p, "--physics") for p in dict.fromkeys(args.physics)]
    why = physics_lib.warp_missing()
    if why is not None:
        print(f"physics: jax only (warp skipped: {why})", flush=True)
        return ["jax"]
    return ["jax", "warp"]


def _loop_config(args) -> dict:
    """MjxConfig overrides of the closed-loop benchmarks."""
    return dict(ik_linsolve=getattr(args, "ik_linsolve", "lapack"))


def _solver_of(args):
    """The robots.SolverSettings of the physics benchmarks (None: the robot's defaults)."""
    if not getattr(args, "sensors", False):
        return None
    from capjax import robots
    return robots.SolverSettings(sensors=True)


def _batches(args, platform):
    vals = args.batches or DEFAULT_BATCHES.get(platform, DEFAULT_BATCHES["gpu"])
    out = []
    for v in vals:
        if str(v) == "fit":
            out.append("fit")
            continue
        try:
            b = int(v)
        except ValueError:
            raise SystemExit(f"capjax bench: --batches {v!r}: a positive integer or 'fit'")
        if b < 1:
            raise SystemExit(f"capjax bench: --batches {b}: must be >= 1")
        out.append(b)
    return out


#: Allowance for XLA's temporaries growing faster than the batch: on an H100 the closed loop
#: measured 23.9 KiB per rollout at 65,536 but needed ~42 KiB at 2^20 (1.76x), where XLA
#: then spent minutes rematerialising instead of compiling. The 'fit' row aims below that.
FIT_HEADROOM = 2.0


def _fit_batch(bytes_per_rollout, devs, n_dev):
    """The largest power-of-two batch whose memory, at ``FIT_HEADROOM`` times the measured
    bytes per rollout, stays within ``sweep.MEMORY_FRACTION`` of the device: (batch, bytes
    per device), or (None, None) where the memory is unknown."""
    from capjax import sweep
    limit = sweep.device_memory(devs[0])
    if limit is None or not np.isfinite(bytes_per_rollout):
        return None, None
    b = int(sweep.MEMORY_FRACTION * limit * n_dev / (FIT_HEADROOM * bytes_per_rollout))
    return 2 ** int(np.floor(np.log2(max(b, n_dev)))), limit


def _versions():
    from capjax import results
    return ", ".join(f"{p} {results._version(p)}" for p in ("jax", "jaxlib", "mujoco", "mujoco-mjx"))


def run(args) -> None:
    import jax
    from capjax import parallel, results
    devs = jax.devices()[: args.devices] if args.devices else jax.devices()
    n_dev = len(devs)
    d = devs[0]
    print(f"device: {results._device_string(devs)}; host: {os.cpu_count()} CPU cores; "
          f"{_versions()}; float32", flush=True)
    cache = jax.config.jax_compilation_cache_dir
    print(f"persistent compilation cache: {cache or 'off (set JAX_COMPILATION_CACHE_DIR)'}")
    batches = _batches(args, d.platform)
    if args.plant == "lipm":
        _lipm_table(args, batches, devs)
        return
    if args.plant == "all":
        _all(args, batches, devs)
        return
    if args.plant.startswith("profile"):
        _profile(args, batches, devs)
        return
    duration = args.duration or 1.0
    backends = _backends(args) if args.plant in ("mjx", "mjx-bare") else ["c"]
    print(f"{'batch':>8} {'physics':>7} {'compile s':>10} {'run s':>8} {'steps/s':>14} "
          f"{'KiB/rollout':>12}")
    for b in batches:
        if b == "fit":
            continue
        b = parallel.round_up(b, n_dev)
        for physics in backends:
            if args.plant == "mjx":
                r = bench_mjx_closed(args.robot, b, duration, args.repeats, devs,
                                     _solver_of(args), physics, **_loop_config(args))
            elif args.plant == "mjx-bare":
                r = bench_mjx_bare(args.robot, b, _n_steps(args, duration), args.repeats, devs,
                                   _solver_of(args), physics)
            else:
                r = dict(compile_s=0.0, bytes_per_rollout=float("nan"),
                         **bench_c_mujoco(args.robot, b, _n_steps(args, duration), args.threads,
                                          _solver_of(args)))
            print(f"{b:>8} {physics:>7} {r['compile_s']:>10.2f} {r['run_s']:>8.3f} "
                  f"{r['steps_per_s']:>14,.0f} {r['bytes_per_rollout'] / 1024:>12.1f}", flush=True)


def _profile(args, batches, devs):
    from capjax import parallel, profile
    n_dev = len(devs)
    for b in batches:
        if b == "fit":
            continue
        b = parallel.round_up(b, n_dev)
        if args.plant == "profile":
            n = args.steps or 20
            r = profile.profile_mjx_bare(args.robot, b, n, devs, _solver_of(args))
            title = f"bare MJX, {args.robot}, batch {b} x {n} steps"
        else:
            duration = args.duration or 0.1
            r = profile.profile_mjx_closed(args.robot, b, duration, devs, _solver_of(args),
                                           **_loop_config(args))
            title = f"closed loop (controller + IK + MJX), {args.robot}, batch {b} x {duration:g} s"
        print(profile.format_profile(r, f"{title}: {r['steps_per_s']:,.0f} steps/s while traced"),
              flush=True)


def _n_steps(args, duration):
    from capjax import robots
    if args.steps:
        return args.steps
    return int(round(duration / robots.load_robot(args.robot).mj_model.opt.timestep))


def _lipm_table(args, batches, devs):
    from capjax import parallel
    n_dev = len(devs)
    duration = args.duration or 4.0
    print(f"LIPM plant: controller + exact LIPM, dt {args.dt} s, {duration} s rollouts "
          f"(steps = controller ticks)")
    print(f"{'batch':>8} {'compile s':>10} {'run s':>8} {'steps/s':>14} {'KiB/rollout':>12}")
    for b in batches:
        if b == "fit":
            continue
        b = parallel.round_up(b, n_dev)
        r = bench_lipm(b, duration, args.dt, args.repeats, devs)
        print(f"{b:>8} {r['compile_s']:>10.2f} {r['run_s']:>8.3f} {r['steps_per_s']:>14,.0f} "
              f"{r['bytes_per_rollout'] / 1024:>12.2f}", flush=True)


def _all(args, batches, devs):
    n_dev = len(devs)
    duration = args.duration or 1.0
    from capjax import parallel, sweep
    solver = _solver_of(args)
    n_stages = 4 if args.sweep_cells > 0 else 3
    _stage(args, 1, n_stages, f"C MuJoCo bare physics ({args.c_batch} worlds on every core)")
    plant = sweep.mjx_plant(args.robot, solver)
    n_steps = int(round(duration / plant.timestep))
    c = bench_c_mujoco(args.robot, args.c_batch, n_steps, args.threads, solver)
    print(f"C MuJoCo bare physics ({args.robot}, mujoco.rollout, {c['threads']} threads, "
          f"{args.c_batch} worlds x {n_steps} steps): {c['steps_per_s']:,.0f} steps/s", flush=True)
    print(f"MJX ({args.robot}, {duration:g} s rollouts = {n_steps} physics steps of "
          f"{plant.timestep * 1e3:g} ms; solver {_solver(plant)}); closed loop = controller + IK "
          f"+ MJX; loop/C = closed loop / C MuJoCo all cores")
    backends = _backends(args)
    head = (f"{'batch':>8} {'physics':>7} {'bare steps/s':>14} {'compile s':>10} "
            f"{'loop steps/s':>14} {'compile s':>10} {'loop/bare':>10} {'loop/C':>8} "
            f"{'KiB/rollout':>12}")
    _stage(args, 2, n_stages, f"bare MJX and the closed loop at batch "
           f"{', '.join(map(str, batches))} (each batch compiles both: 30-120 s on a CPU, a "
           f"cached executable is reused)")
    print(head, flush=True)
    last_mem = float("nan")
    for b in batches:
        is_fit = b == "fit"
        if is_fit:
            fit, limit = _fit_batch(last_mem, devs, n_dev)
            if fit is None:
                print(f"{'fit':>8} (device memory unknown on {devs[0].platform}: skipped)")
                continue
            print(f"largest batch that fits: {fit} ({sweep.MEMORY_FRACTION:.0%} of {limit / 2**30:.1f} GiB "
                  f"per device at {FIT_HEADROOM:g} x {last_mem / 1024:.1f} KiB per rollout)",
                  flush=True)
            b = fit
        # The estimate is linear in the batch, but XLA's temporaries grow faster at very
        # large batches (H100: 22.8 KiB/rollout measured at 16384, ~42 KiB needed at 2^20):
        # a 'fit' row that runs out of memory is retried at half the batch (3 times).
        retries = 3 if is_fit else 0
        while True:
            b = parallel.round_up(b, n_dev)
            try:
                rows = []
                for physics in backends:
                    bare = bench_mjx_bare(args.robot, b, n_steps, args.repeats, devs, solver,
                                          physics=physics)
                    loop = bench_mjx_closed(args.robot, b, duration, args.repeats, devs, solver,
                                            physics=physics, **_loop_config(args))
                    rows.append((physics, bare, loop))
                break
            except Exception as e:  # noqa: BLE001
                msg = str(e)
                if "RESOURCE_EXHAUSTED" not in msg and "out of memory" not in msg.lower():
                    raise
                print(f"{b:>8} out of device memory: {msg.splitlines()[0][:120]}", flush=True)
                if retries == 0 or b // 2 < n_dev:
                    bare = None
                    break
                retries, b = retries - 1, b // 2
                print(f"{'fit':>8} retrying at {b}", flush=True)
        if bare is None:
            break
        last_mem = max(r[2]["bytes_per_rollout"] for r in rows)
        for physics, bare, loop in rows:
            print(f"{b:>8} {physics:>7} {bare['steps_per_s']:>14,.0f} {bare['compile_s']:>10.1f} "
                  f"{loop['steps_per_s']:>14,.0f} {loop['compile_s']:>10.1f} "
                  f"{loop['steps_per_s'] / bare['steps_per_s']:>10.2f} "
                  f"{loop['steps_per_s'] / c['steps_per_s']:>8.2f} "
                  f"{loop['bytes_per_rollout'] / 1024:>12.1f}", flush=True)
        if len(rows) > 1:
            j, w = rows[0][2]["steps_per_s"], rows[-1][2]["steps_per_s"]
            print(f"{b:>8} closed loop {rows[-1][0]}/{rows[0][0]}: {w / j:.2f}", flush=True)
    _stage(args, 3, n_stages, "the LIPM plant")
    _lipm_table(argparse.Namespace(**{**vars(args), "duration": 4.0}),
                [b for b in batches if b != "fit"] or [1024], devs)
    if args.sweep_cells > 0:
        _stage(args, 4, n_stages, f"a timed full-body sweep of {args.sweep_cells:,} pushes "
               f"(--sweep-cells N; 0 skips it)")
        for physics in backends:
            s = bench_sweep(args.robot, args.sweep_cells, args.sweep_duration, devs,
                            progress=not getattr(args, "no_progress", False), physics=physics,
                            **_loop_config(args))
            print(f"full-body sweep of {s['n_cells']:,} pushes x {args.sweep_duration:g} s "
                  f"({args.robot}, physics {physics}): wall {s['wall_s']:.1f} s = plant setup "
                  f"{s['setup_s']:.1f} s + compile {s['compile_s']:.1f} s + run "
                  f"{s['run_s']:.1f} s ({s['cells_per_s']:,.1f} cells/s); {s['note']}; fell "
                  f"{s['n_fell']}, diverged {s['n_diverged']}", flush=True)


def _solver(plant):
    o = plant.robot.mj_model.opt
    import mujoco
    solver = {int(mujoco.mjtSolver.mjSOL_NEWTON): "newton", int(mujoco.mjtSolver.mjSOL_CG): "cg",
              int(mujoco.mjtSolver.mjSOL_PGS): "pgs"}.get(int(o.solver), str(o.solver))
    sensors = "off" if int(o.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_SENSOR) else "on"
    return f"{solver}, {o.iterations} iterations, {o.ls_iterations} line-search, sensors {sensors}"


def main(argv=None) -> None:
    from capjax import settings
    settings.configure_defaults()
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    run(ap.parse_args(argv))


if __name__ == "__main__":
    main()
