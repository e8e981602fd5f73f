"""Issue 25: where the closed loop's compile time goes. Compiles each stage of one control
tick alone (vmapped over ``--batch`` worlds, as the sweep runs them) and the whole rollout,
and prints per part: StableHLO size of the lowered program (ops), lowering and XLA compile
time.

    python studies/compile_parts.py --batch 4          # 2-core CPU
    python studies/compile_parts.py --batch 16384      # one GPU

Parts: physics (``mjx.step``), estimation (the estimator + the measured centroidal
momentum), controller (``controller_step``), IK (``ik_step``, the sweep's settings), and
the whole rollout (``MjxPlant.rollout_fn``, the program a sweep compiles).
"""

from __future__ import annotations

import argparse
import re
import time

import numpy as np


def _ops(text: str) -> int:
    """Operations in a StableHLO module's text (lines that assign a value)."""
    return len(re.findall(r"^\s*%\S+(?:, %\S+)* = ", text, re.M))


def time_part(name, fn, *args):
    import jax
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    t_lower = time.perf_counter() - t0
    n = _ops(lowered.as_text())
    t0 = time.perf_counter()
    lowered.compile()
    t_comp = time.perf_counter() - t0
    print(f"{name:>12} {n:>9,} {t_lower:>9.2f} {t_comp:>10.2f}", flush=True)
    return dict(part=name, ops=n, lower_s=t_lower, compile_s=t_comp)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="chidori")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--duration", type=float, default=0.1)
    ap.add_argument("--parts", nargs="+",
                    default=["physics", "estimation", "controller", "ik", "rollout"])
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    from capjax import controller as ctl, gait as gait_lib, lipm, results, sweep
    from capjax._mjx import mjx
    from capjax.plants import mjx as pm
    from capjax.settings import configure_defaults
    from capjax.wholebody import estimation as est_lib, ik as ik_lib
    from capjax.workloads import lipm_pushes
    configure_defaults()
    jax.config.update("jax_enable_x64", False)
    # no persistent cache: every part compiles from scratch
    jax.config.update("jax_compilation_cache_dir", None)
    jax.config.update("jax_enable_compilation_cache", False)
    plant = sweep.mjx_plant(args.robot)
    cfg = pm.MjxConfig(duration=args.duration).for_robot(plant.robot)
    B = args.batch
    mx, ec, ikc, layout = plant.mx, plant.est_consts, plant.ik_consts, plant.layout
    params, gait = plant.default_params(), plant.default_gait()
    w = lipm.omega(params.com_height)
    dtype = plant.d0.qpos.dtype
    db = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + jnp.shape(x)), plant.d0)
    print(f"device: {results._device_string(jax.devices())}; batch {B}; {args.robot}")
    print(f"{'part':>12} {'HLO ops':>9} {'lower s':>9} {'compile s':>10}", flush=True)
    out = []
    if "physics" in args.parts:
        out.append(time_part("physics", jax.vmap(lambda d: mjx.step(mx, d)), db))
    if "estimation" in args.parts:
        out.append(time_part("estimation", jax.vmap(
            lambda d: (est_lib.estimate(mx, d, ec, layout, w),
                       ik_lib.centroidal_momentum(mx, d, ikc))), db))
    if "controller" in args.parts:
        gs0 = gait_lib.initial_state(gait, cfg.standing_time, dtype)
        reach = {} if cfg.swing_reach_speed <= 0 else dict(
            swing_foot=jnp.zeros(2), swing_speed=jnp.asarray(cfg.swing_reach_speed),
            swing_lead=jnp.asarray(cfg.swing_xy_lead))
        obs = ctl.Observation(com=jnp.zeros(2), com_vel=jnp.zeros(2), theta=jnp.zeros(2),
                              theta_dot=jnp.zeros(2), **reach)
        gsb, obsb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + jnp.shape(x)),
                                           (gs0, obs))
        dt = plant.timestep * cfg.decimation
        out.append(time_part("controller", jax.vmap(
            lambda g, o: ctl.controller_step(params, gait, g, o, dt)), gsb, obsb))
    if "ik" in args.parts:
        q0 = jnp.asarray(plant.qpos0)
        ident = jnp.eye(3)
        tg = ik_lib.IKTargets(sole_pos=jnp.asarray(plant.sole0), sole_rot=jnp.stack([ident, ident]),
                              com=jnp.zeros(3), root_rot=ident, ang_mom=jnp.zeros(3),
                              dt=plant.timestep * cfg.decimation, q_ref=q0)
        wts = ik_lib.default_weights(com=cfg.ik_com_weight)
        qb, tgb = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B,) + jnp.shape(x)),
                                         (q0, tg))
        out.append(time_part("ik", jax.vmap(
            lambda q, t: ik_lib.ik_step(mx, ikc, q, t, wts, cfg.ik_iterations, params.theta_lim,
                                        linsolve=cfg.ik_linsolve, report=False)[0]), qb, tgb))
    if "rollout" in args.parts:
        fn = plant.rollout_fn(cfg)
        pushes = lipm_pushes(B)
        out.append(time_part("rollout", jax.vmap(lambda p: fn(params, gait, p)[0]), pushes))
    return out


if __name__ == "__main__":
    main()
