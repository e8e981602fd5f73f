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

from capjax.paper import PAPER_PUSHES as PAPER

HERE = Path(__file__).resolve().parent
SPEC = HERE / "paper_pushes_fullbody.toml"


def report(ds):
    from capjax import paper
    print(paper.push_table_markdown(ds))


def figures(spec, out):
    import jax

    from capjax import paper, sweep
    grid = spec.grid()
    idx = [paper.cell_of(spec, p) for p in PAPER]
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
    for j, p in enumerate(PAPER):
        axis = 0 if p.direction == 0.0 else 1  # the push's axis: x forward, y lateral
        path, = paper.plot_push_series(tr, out / f"paper_push_{j + 1}", axis=axis, i=j,
                                       title=f"{p.label} (half-sine); the paper: {p.paper}")
        print("wrote", path)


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
