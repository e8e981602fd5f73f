"""The paper's pushes on the full body: outcomes and time series (issue 19).

Reads the sweep of ``paper_pushes_fullbody.toml`` (run it first, or pass ``--run``) and
prints, for each of the paper's five pushes (Sec. IV: four forward pushes of Fig. 8-9 and
the side push of Fig. 11-12), what the paper's CHIDORI did and what capjax's full-body
CHIDORI does: the strategies that engaged (thresholds as the strategy map's), the first and
second step's landing shift and step-time change, the angular-momentum request, the
detection and the outcome. ``--figures`` records the five rollouts (one vmapped batch, the
sweep's own config) and draws a time series of each in the manner of Fig. 9: push force,
generated and measured ZMP, capture point and landing position, time to touchdown, and the
torque about the COG (commanded and measured).

    python studies/paper_pushes.py [--out results/paper_pushes_fullbody] [--run] [--figures]
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SPEC = HERE / "paper_pushes_fullbody.toml"

#: (label, direction deg, peak N, impulse N s, what the paper's robot did)
PAPER = [
    ("forward 68 N / 17.7 N s", 0.0, 68.0, 17.7, "ZMP only"),
    ("forward 105 N / 20.4 N s", 0.0, 105.0, 20.4, "landing position"),
    ("forward 68 N / 26.5 N s", 0.0, 68.0, 26.5, "position + timing + AM"),
    ("forward 116 N / 36.0 N s", 0.0, 116.0, 36.0, "fall detected, knees bent"),
    ("right 43 N / 15.6 N s", -90.0, 43.0, 15.6, "step 1 time extended, step 2 shortened"),
]


def cell(ds, direction, peak, impulse):
    return ds.sel(direction=direction, magnitude=peak, impulse=impulse, method="nearest")


def report(ds):
    from capjax import results
    combo = results.strategy_combination(ds)
    out = results.outcome(ds)
    print("| push | paper | capjax: strategies | step 1 shift / time | step 2 shift / time "
          "| AM request | outcome |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for label, d, m, i, paper in PAPER:
        c = cell(ds, d, m, i)
        code = int(combo.sel(direction=d, magnitude=m, impulse=i, method="nearest"))
        strat = "diverged" if code < 0 else results.COMBINATIONS[code]
        oc = int(out.sel(direction=d, magnitude=m, impulse=i, method="nearest"))
        o = "diverged" if oc < 0 else results.OUTCOMES[oc]
        f = lambda k, s=100.0: float(c[k]) * s  # noqa: E731
        print(f"| {label} | {paper} | {strat} | {f('shift_step1'):.1f} cm / "
              f"{f('time_change_step1', 1e3):+.0f} ms | {f('shift_step2'):.1f} cm / "
              f"{f('time_change_step2', 1e3):+.0f} ms | {f('am_request'):.1f} cm | {o} |")
    th = results.engagement_thresholds(ds)
    am = results.am_measure(ds)
    print(f"\n(thresholds, the strategy map's: 1 mm, one tick and 5 mm above the unpushed "
          f"cells: landing shift > {1e3 * th['step_shift']:.1f} mm, step time > "
          f"{1e3 * th['time_shortened']:.0f} ms, {am} > {1e3 * th[am]:.1f} mm)")


def figures(spec, out):
    import jax
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from capjax import sweep
    grid = spec.grid()
    coords = grid.coords()
    dirs, mags, imps = (np.asarray(coords[k][1]) for k in ("direction", "magnitude", "impulse"))
    idx = [np.ravel_multi_index((int(np.argmin(abs(dirs - d))), int(np.argmin(abs(mags - m))),
                                 int(np.argmin(abs(imps - i)))), grid.shape)
           for _, d, m, i, _ in PAPER]
    params, push = grid.inputs(np.asarray(idx))
    cfg = spec.config
    dtype = np.dtype(cfg.dtype)
    cast = lambda t: jax.tree_util.tree_map(lambda x: np.asarray(x, dtype), t)  # noqa: E731
    with sweep._precision(cfg):
        pl = sweep.mjx_plant(cfg.robot, cfg.solver)
        fn = pl.rollout_fn(dataclasses.replace(cfg.mjx, record_trajectory=True))
        print(f"compiling and running the {len(idx)} recorded rollouts ...", flush=True)
        _, tr = jax.jit(jax.vmap(fn, in_axes=(0, None, 0)))(cast(params), cast(spec.gait),
                                                           cast(push))
        tr = {k: np.asarray(v) for k, v in jax.device_get(tr).items()}
    out.mkdir(parents=True, exist_ok=True)
    for j, (label, d, m, i, paper) in enumerate(PAPER):
        ax_i = 0 if d == 0.0 else 1  # the push's axis: x forward, y lateral
        t = tr["time"][j]
        fig, axs = plt.subplots(4, 1, figsize=(7.0, 8.0), sharex=True)
        axs[0].plot(t, np.linalg.norm(tr["push_force"][j], axis=-1), color="k")
        axs[0].set_ylabel("push force (N)")
        a = "xy"[ax_i]
        axs[1].plot(t, tr["cp"][j][:, ax_i], color="C3", label=f"capture point {a}")
        axs[1].plot(t, tr["zmp"][j][:, ax_i], color="C0", label=f"generated ZMP {a}")
        axs[1].plot(t, tr["zmp_meas"][j][:, ax_i], color="C0", alpha=0.4, lw=0.8,
                    label=f"measured ZMP {a}")
        axs[1].plot(t, tr["target"][j][:, ax_i], color="C2", ls="--", label=f"landing {a}")
        axs[1].set_ylabel("m")
        axs[1].legend(fontsize=7, loc="best")
        remain = np.where(tr["landed"][j], np.nan, tr["t_land"][j] - tr["t_step"][j])
        axs[2].plot(t, remain, color="C1")
        axs[2].set_ylabel("time to\ntouchdown (s)")
        k = 1 - ax_i  # a push along x is met by torque about y (index 1), along y by x (0)
        axs[3].plot(t, tr["tau_cmd"][j][:, k], color="C4", lw=0.8, label="commanded")
        axs[3].plot(t, tr["tau_meas_f"][j][:, k], color="C5", label="measured (filtered)")
        axs[3].set_ylabel(f"torque about\nthe COG, {'yx'[ax_i]} (N m)")
        axs[3].set_xlabel("time (s)")
        axs[3].legend(fontsize=7)
        for ax in axs:
            ax.grid(alpha=0.3)
        fig.suptitle(f"{label} (half-sine); the paper: {paper}", fontsize=10)
        p = out / f"paper_push_{j + 1}.png"
        fig.savefig(p, dpi=110, bbox_inches="tight")
        plt.close(fig)
        print("wrote", p)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("results/paper_pushes_fullbody"))
    ap.add_argument("--run", action="store_true", help="run the sweep first if missing")
    ap.add_argument("--figures", action="store_true", help="record and draw the five pushes")
    a = ap.parse_args(argv)
    import capjax as cj
    from capjax.results import load_results
    spec = cj.load_spec(SPEC)
    f = a.out / "results.nc"
    if not f.exists():
        if not a.run:
            raise SystemExit(f"{f} not found: run `capjax sweep {SPEC} --out {a.out}` or pass --run")
        cj.save_results(cj.run_sweep(spec, out=a.out), f)
    report(load_results(f))
    if a.figures:
        figures(spec, a.out)


if __name__ == "__main__":
    main()
