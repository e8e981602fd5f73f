"""Full-body gradient tuning against a gradient-free baseline, checked on held-out pushes.

    python studies/tune_fullbody.py [--out results/tune_fullbody_study] [--gpu]

1. Adam on ``studies/tune_fullbody.toml`` (objective "boundary": the mean recoverable
   impulse J* of 8 training pushes, implicit gradients through MJX).
2. CMA-ES (the ``cma`` package) on the same loss with the same budget of rollouts (a
   forward-mode tangent counted as one rollout; wall time printed too).
3. An ordinary full-body sweep (the default study's 16 directions x 16 impulses at mid
   single support, phase 0.5: pushes the tuners never saw) with the default, the
   Adam-tuned and the CMA-ES-tuned parameters: the largest recovered impulse per direction
   (below the first fall) and the recovered cells.

Writes tune_adam.nc / tune_cmaes.nc (histories), eval_<name>/results.nc, summary.json,
history.png and region.png into --out. ``--gpu``: 8 directions x 3 phases of training,
12 steps, 6 bisection halvings, 0.5 N s evaluation grid (a GPU's minutes); the default
is the CPU size (about 25 min on a 2-core CPU).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _sweep(out: Path, params_toml: Path | None, gpu: bool) -> dict:
    """The held-out sweep (the embedded default study, duration 3.5 s) -> region numbers."""
    from capjax import results
    # (deterministic GPU ops: parameter sets are compared cell by cell, and a GPU's
    # atomics alone change ~8 of 1,296 outcomes from run to run; no effect on a CPU)
    cmd = [sys.executable, "-m", "capjax", "sweep", "--out", str(out), "--no-progress",
           "--no-plots", "--force", "--deterministic", "--set", "simulation.duration=3.5"]
    if gpu:
        cmd += ["--set", "axes.impulse={start = 0.0, stop = 40.0, num = 81}"]
    if params_toml is not None:
        cmd += ["--params", str(params_toml)]
    subprocess.run(cmd, check=True)
    ds = results.load_results(out / "results.nc")
    b = results.boundary_from_grid(ds)
    ok = (~ds["fell"].astype(bool)) & (~ds["diverged"].astype(bool))
    return dict(region={f"{float(d):g}": float(v) for d, v in zip(b["direction"].values, b.values)},
                region_mean=float(np.nanmean(b.values)), recovered=int(ok.sum()),
                cells=int(ok.size))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("results/tune_fullbody_study"))
    ap.add_argument("--gpu", action="store_true", help="the GPU-sized study")
    ap.add_argument("--skip-eval", action="store_true", help="tune only")
    ap.add_argument("--eval-only", action="store_true",
                    help="no tuning: the held-out sweeps of the tuned_<method>.toml already in "
                         "--out (a GPU study split over calls: tune first, then evaluate)")
    ap.add_argument("--margin", choices=("after_push", "fall"), default="after_push",
                    help="what J* is the zero of: the controller's margin after the push, or "
                         "the physical outcome (tune.margin)")
    ap.add_argument("--methods", nargs="+", choices=("adam", "cmaes"), default=["adam", "cmaes"])
    ap.add_argument("--popsize", type=int, default=None,
                    help="CMA-ES population (default: the spec's, 4 with --gpu)")
    ap.add_argument("--budget", type=int, default=None,
                    help="CMA-ES rollouts (default: what the Adam run spent)")
    a = ap.parse_args(argv)
    from capjax import plot, results, sweep, tune
    a.out.mkdir(parents=True, exist_ok=True)
    raw = sweep.read_spec(HERE / "tune_fullbody.toml")
    if a.gpu:
        raw["axes"] = {"direction": {"start": -135.0, "stop": 180.0, "num": 8},
                       "phase": {"values": [0.3, 0.5, 0.7]}}
        # (popsize 4: Adam's 12-step budget holds 5 generations of it; at 8, two, and
        # on one H100 that gained nothing held out, against +28 cells at 4)
        raw["tune"].update(steps=12, popsize=4)
        raw["tune"]["boundary"]["iterations"] = 6
    if a.popsize is not None:
        raw["tune"]["popsize"] = a.popsize
    raw["tune"]["margin"] = a.margin
    spec = tune.load_tune_spec(raw)
    # a study split over several runs (--methods adam, then cmaes, then --eval-only) keeps
    # one summary: each run adds its part to what is already there
    old = a.out / "summary.json"
    summary: dict = json.loads(old.read_text()) if old.exists() else {}
    summary["spec"] = spec.to_toml()
    runs = {m: results.load_results(a.out / f"tune_{m}.nc") for m in ("adam", "cmaes")
            if a.eval_only and (a.out / f"tune_{m}.nc").exists()}
    if a.eval_only and not runs:
        ap.error(f"--eval-only: no tune_adam.nc or tune_cmaes.nc in {a.out}")
    for method in ([] if a.eval_only else a.methods):
        t0 = time.perf_counter()
        budget = a.budget
        if method == "cmaes" and budget is None and "adam" in summary:
            budget = int(summary["adam"]["rollouts"])
        ds = tune.run_tune(spec, method=method, budget=budget)
        wall = time.perf_counter() - t0
        results.save_results(ds, a.out / f"tune_{method}.nc")
        best = tune.best_params(ds)
        (a.out / f"tuned_{method}.toml").write_text(tune.params_toml(best))
        i = int(np.nanargmin(ds["loss"].values))
        summary[method] = dict(best=best, J_train_initial=float(ds["objective"][0]),
                               J_train_best=float(ds["objective"][i]),
                               rollouts=int(ds["rollouts"].values[-1]), wall_s=wall,
                               compile_s=float(ds.attrs["compile_time_s"]),
                               run_s=float(ds.attrs["run_time_s"]))
        runs[method] = ds
        print(f"{method}: J* mean {summary[method]['J_train_initial']:.2f} -> "
              f"{summary[method]['J_train_best']:.2f} N s on the training cells, "
              f"{summary[method]['rollouts']} rollouts, {wall:.0f} s "
              f"(compile {summary[method]['compile_s']:.0f} s)", flush=True)
        plot.plot_tune(ds, a.out / f"tune_{method}")
    if "adam" in runs and not a.eval_only:
        n_steps = len(runs["adam"]["iteration"]) - 1
        per_step = summary["adam"]["run_s"] / max(n_steps, 1)
        summary["adam"]["s_per_step"] = per_step
        summary["adam"]["gradient_evals_per_s"] = 1.0 / per_step
    if not a.skip_eval:
        evals = {}
        for name, toml in (("default", None),
                           *((m, a.out / f"tuned_{m}.toml") for m in runs)):
            evals[name] = _sweep(a.out / f"eval_{name}", toml, a.gpu)
            print(f"held-out sweep, {name}: region mean {evals[name]['region_mean']:.2f} N s, "
                  f"recovered {evals[name]['recovered']} of {evals[name]['cells']}", flush=True)
        summary["held_out"] = evals
        _figure(runs, evals, a.out / "region")
    (a.out / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    print(json.dumps({k: v for k, v in summary.items() if k != "spec"}, indent=1, default=float))
    return 0


def _figure(runs, evals, stem):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(11, 4.5), constrained_layout=True)
    ax = fig.add_subplot(1, 2, 1)
    for name, ds in runs.items():
        ax.plot(ds["rollouts"].values, ds["objective"].values, "o-", label=name)
    ax.set_xlabel("rollouts (a forward-mode tangent counted as one)")
    ax.set_ylabel("training objective: mean J* (N s)")
    ax.set_title("tuning history (CMA-ES: best so far)")
    ax.legend()
    pax = fig.add_subplot(1, 2, 2, projection="polar")
    for name, ev in evals.items():
        d = np.deg2rad(np.array([float(k) for k in ev["region"]]))
        r = np.array(list(ev["region"].values()))
        o = np.argsort(d)
        d, r = np.append(d[o], d[o][0]), np.append(r[o], r[o][0])
        pax.plot(d, r, "o-", ms=3, label=f"{name}: {ev['recovered']} cells")
    pax.set_title("held-out sweep: largest recovered impulse (N s)")
    pax.legend(loc="lower left", bbox_to_anchor=(-0.25, -0.15), fontsize=8)
    for ext in ("png",):
        fig.savefig(f"{stem}.{ext}", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
