"""The rollouts that the benchmarks (:mod:`capjax.bench`) time and the profiler
(:mod:`capjax.profile`) traces: random LIPM pushes, bare MJX worlds, and the sweep's
compiled full-body closed loop with its arguments."""

from __future__ import annotations

import numpy as np


def lipm_pushes(n, seed=0):
    import jax.numpy as jnp
    import capjax as cj
    rng = np.random.default_rng(seed)
    f = lambda a: jnp.asarray(a, jnp.float32)
    return cj.Push(magnitude=f(rng.uniform(0, 600, n)), direction=f(rng.uniform(-np.pi, np.pi, n)),
                   onset=f(rng.uniform(0.8, 2.0, n)), duration=f(np.full(n, 0.1)),
                   height=f(np.ones(n)))


def bare_rollout(robot_name, batch, n_steps=200, devices=None, solver=None, physics="jax"):
    """``(roll, worlds)``: ``batch`` bare MJX worlds (no controller) holding the nominal
    posture under their position servos (joints perturbed by 0.01 rad so the worlds
    differ), sharded over ``devices``, and ``roll(worlds)`` stepping them ``n_steps`` times
    on the ``physics`` backend (:mod:`capjax.physics`; MuJoCo Warp on one device)."""
    import jax
    import jax.numpy as jnp
    import mujoco
    from capjax._mjx import mjx
    from capjax import parallel, physics as physics_lib, robots
    physics_lib.check(physics)
    robot = robots.load_robot(robot_name, solver=solver)
    m = robot.mj_model
    mesh = parallel.batch_mesh(devices)
    rng = np.random.default_rng(0)
    qpos = np.repeat(robot.qpos0[None], batch, 0)
    qpos[:, 7:] += rng.normal(0, 0.01, (batch, m.nq - 7))
    if physics == "warp":
        if mesh.size != 1:
            raise ValueError("bare_rollout(physics='warp') runs on one device (devices=1)")
        mx = physics_lib.put_model(m, "warp")
        dx = physics_lib.make_data(m, "warp", batch)
        ctrl = jnp.asarray(robot.ctrl0, dx.ctrl.dtype)
        batched = jax.vmap(lambda q: dx.replace(qpos=q, ctrl=ctrl))(jnp.asarray(qpos, dx.qpos.dtype))

        def roll_warp(dxb):
            def body(x, _):
                return jax.vmap(lambda di: mjx.step(mx, di))(x), None
            return jax.lax.scan(body, dxb, None, length=n_steps)[0]

        return roll_warp, batched
    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos0
    d.ctrl[:] = robot.ctrl0
    mujoco.mj_forward(m, d)
    mx = mjx.put_model(m)
    dx = mjx.put_data(m, d)
    batched = jax.vmap(lambda q: dx.replace(qpos=q))(jnp.asarray(qpos, dx.qpos.dtype))
    batched = parallel.shard_batch(batched, mesh)

    def roll(dxb):
        def body(x, _):
            return jax.vmap(lambda di: mjx.step(mx, di))(x), None
        return jax.lax.scan(body, dxb, None, length=n_steps)[0]

    return parallel.per_device(roll, mesh, (parallel.BATCHED,)), batched


def closed_loop_runner(robot_name, batch, duration, devices=None, solver=None, physics="jax",
                       **config):
    """``(plant, config, runner)``: the full-body closed loop of ``batch`` rollouts of
    ``duration`` s as the compiled :class:`capjax.sweep.Runner` a sweep uses (cached: a
    sweep of the same config and chunk size compiles nothing more). ``config`` overrides
    :class:`capjax.plants.mjx.MjxConfig` fields, ``solver`` the robot's
    :class:`capjax.robots.SolverSettings` (None: its defaults), ``physics`` the backend."""
    from capjax import sweep
    from capjax.plants import mjx as pm
    plant = sweep.mjx_plant(robot_name, solver, physics)
    cfg = sweep.MjxSweepConfig(robot=robot_name, mjx=pm.MjxConfig(duration=duration, **config),
                               timestep=plant.timestep, solver=solver, physics=physics)
    return plant, cfg, sweep.Runner(cfg, batch, devices)


def physics_steps(plant, cfg) -> int:
    """Physics steps of one rollout of a closed-loop config (whole control ticks)."""
    return int(round(cfg.duration / plant.timestep)) // cfg.mjx.decimation * cfg.mjx.decimation


def closed_loop_args(plant, runner, batch, duration):
    """The device arguments of :func:`closed_loop_runner`'s executable for ``batch``
    rollouts pushed at mid-rollout (``duration / 2``; 0-600 N, 0.1 s, random directions)
    under the plant's default parameters and gait."""
    import jax
    from capjax import sweep
    pushes = lipm_pushes(batch)
    pushes = jax.tree_util.tree_map(np.asarray, pushes.replace(onset=pushes.onset * 0 + 0.5 * duration))
    params = sweep._broadcast_params(plant.default_params(), batch)
    return runner._put(params, plant.default_gait(), pushes)
