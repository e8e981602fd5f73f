"""Where forward-mode gradients through the full-body loop (controller + IK + MJX) are
usable: the JVP of the margin after the push against central finite differences, per
parameter, at several step sizes and horizons, on CHIDORI.

    python studies/grad_check_mjx.py [--out results/grad_check_mjx] [--duration 3.5]

One rollout per push with its trajectory recorded gives the per-tick capturability
margin and, from one JVP per parameter, its per-tick tangent; the margin after the push
up to a horizon H (the minimum over single-support ticks in [onset, onset + H], what
``Record.margin_after_push`` holds at H) and its derivative (the tangent at the minimising
tick) follow for every H from the same two programs. Finite differences rerun the primal
at theta +- eps (eps in units of each parameter's box width, as the tuner steps).

Prints, per parameter, horizon and eps, the median relative error |jvp - fd| / |fd| over
the pushes and the fraction with the same sign, and writes grad_check.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

PARAMS = {  # name: (path, box width) as in studies/tune_fullbody.toml; J: the impulse (N s)
    "impulse": (None, 40.0),
    "stride_limits.forward": ("forward", 0.20),
    "stride_limits.outward": ("outward", 0.20),
    "t_min": ("t_min", 0.46),
    "cmp_limit": ("cmp_limit", 0.06),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("results/grad_check_mjx"))
    ap.add_argument("--duration", type=float, default=3.5, help="s per rollout")
    ap.add_argument("--horizons", type=float, nargs="+", default=[0.1, 0.3, 0.6, 1.0, 2.0])
    ap.add_argument("--eps", type=float, nargs="+", default=[1e-1, 1e-2, 1e-3],
                    help="step sizes, in box widths")
    a = ap.parse_args(argv)
    import jax
    import jax.numpy as jnp

    import capjax as cj
    from capjax.controller import MARGIN_UNSET
    from capjax.plants import mjx as pm
    a.out.mkdir(parents=True, exist_ok=True)
    onset = 1.48
    dirs = np.array([0.0, 90.0, 180.0, -90.0, 0.0, 90.0, 180.0, -90.0])
    # N s: about 85 % of the default study's region and at its edge (where the landing is
    # modified, so the stride limits and the CMP limit bind)
    imps = np.array([20.0, 24.0, 18.0, 12.0, 22.0, 28.0, 20.0, 14.0])
    names = list(PARAMS)
    with jax.enable_x64(False):
        plant = pm.MjxPlant("chidori")
        cfg = pm.MjxConfig(duration=a.duration, record_trajectory=True)
        roll = plant.rollout_fn(cfg)
        p0, g = plant.default_params(), plant.default_gait()
        p0 = p0.replace(strategies=p0.strategies.replace(fall_mode=0.0))
        x0 = np.array([[j, p0.stride_limits.forward, p0.stride_limits.outward, p0.t_min,
                        p0.cmp_limit] for j in imps], np.float32)

        def margins(x, d):   # per-tick margin (MARGIN_UNSET where not evaluated)
            p = p0.replace(stride_limits=p0.stride_limits.replace(forward=x[1], outward=x[2]),
                           t_min=x[3], cmp_limit=x[4])
            push = cj.Push(magnitude=x[0] / 0.1, direction=jnp.deg2rad(d), onset=onset,
                           duration=0.1, height=1.0)
            _, tr = roll(p, g, push)
            return tr["margin"], tr["time"]

        def tangents(x, d):
            f = lambda y: margins(y, d)[0]
            return jax.vmap(lambda e: jax.jvp(f, (x,), (e,)), out_axes=(None, 0))(
                jnp.eye(5, dtype=x.dtype))

        t0 = time.perf_counter()
        jv = jax.jit(jax.vmap(tangents)).lower(x0, dirs).compile()
        prim = jax.jit(jax.vmap(margins)).lower(x0, dirs).compile()
        t_compile = time.perf_counter() - t0
        t0 = time.perf_counter()
        m, dm = jax.device_get(jv(x0, dirs))            # (n, T), (n, 5, T)
        t_jvp = time.perf_counter() - t0
        t0 = time.perf_counter()
        _, times = jax.device_get(prim(x0, dirs))
        t_prim = time.perf_counter() - t0
        times = np.asarray(times[0])
        fd_runs = {}
        for k in range(5):
            for eps in a.eps:
                e = np.zeros(5, np.float32)
                e[k] = eps * PARAMS[names[k]][1]
                mp = np.asarray(jax.device_get(prim(x0 + e, dirs))[0])
                mm = np.asarray(jax.device_get(prim(x0 - e, dirs))[0])
                fd_runs[(k, eps)] = (mp, mm, 2 * e[k])

    def after(mt, h):   # margin after the push up to onset + h: value, argmin tick
        win = (times >= onset) & (times <= onset + h) & (mt < 0.5 * MARGIN_UNSET)
        v = np.where(win, mt, np.inf)
        return v.min(-1), v.argmin(-1)

    rows = []
    print(f"compile {t_compile:.0f} s; one batch of {len(dirs)} rollouts x {a.duration} s: "
          f"primal {t_prim:.1f} s, 5 tangents {t_jvp:.1f} s")
    print(f"{'parameter':24s} {'H (s)':>6s} {'eps':>6s} {'med rel err':>11s} {'sign ok':>8s} "
          f"{'med |jvp|':>10s}")
    for k, name in enumerate(names):
        for h in a.horizons:
            v0, i0 = after(m, h)
            jvp_h = np.take_along_axis(dm[:, k, :], i0[:, None], 1)[:, 0]
            for eps in a.eps:
                mp, mm, step = fd_runs[(k, eps)]
                fd = (after(mp, h)[0] - after(mm, h)[0]) / step
                rel = np.abs(jvp_h - fd) / np.maximum(np.abs(fd), 1e-3 * max(1.0, np.abs(fd).max()))
                both0 = (np.abs(jvp_h) < 1e-9) & (np.abs(fd) < 1e-9)
                rel = np.where(both0, 0.0, rel)
                sign = np.mean((np.sign(jvp_h) == np.sign(fd)) | both0)
                rows.append(dict(param=name, horizon=h, eps=eps, median_rel_err=float(np.median(rel)),
                                 sign_agreement=float(sign), median_abs_jvp=float(np.median(np.abs(jvp_h))),
                                 jvp=jvp_h.tolist(), fd=fd.tolist()))
                print(f"{name:24s} {h:6.2f} {eps:6.0e} {np.median(rel):11.3g} {sign:8.2f} "
                      f"{np.median(np.abs(jvp_h)):10.3g}")
    (a.out / "grad_check.json").write_text(json.dumps(dict(
        rows=rows, compile_s=t_compile, primal_s=t_prim, jvp_s=t_jvp, directions=dirs.tolist(),
        impulses=imps.tolist(), duration=a.duration, onset=onset), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
