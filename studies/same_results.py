"""Do sweeps agree? Compares the results.nc of several runs of the same spec, cell by cell.

    python studies/same_results.py RUN_DIR RUN_DIR [...]

Prints, for each run after the first, how many cells change outcome (fell) and how many
differ in any bit of ``margin``, plus each run's recovered count and region mean, and the
wall time of the run from its sweep.json. Used to measure whether a GPU gives the same
sweep twice (``studies/gpu_warp.sh determinism``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    a = ap.parse_args(argv)
    from capjax import results
    first = None
    for run in a.runs:
        ds = results.load_results(run / "results.nc")
        fell = ds["fell"].values.astype(bool)
        margin = ds["margin"].values
        ok = ~fell & ~ds["diverged"].values.astype(bool)
        region = float(np.nanmean(results.boundary_from_grid(ds).values))
        meta = json.loads((run / "sweep.json").read_text()) if (run / "sweep.json").exists() else {}
        last = (meta.get("sessions") or [{}])[-1]
        timing = {k: v for k, v in last.items() if k.endswith("_s") and isinstance(v, (int, float))}
        line = f"{run}: recovered {int(ok.sum())} of {ok.size}, region mean {region:.3f} N s"
        if first is not None:
            f0, m0 = first
            same_bits = (margin == m0) | (np.isnan(margin) & np.isnan(m0))
            line += (f"; against {a.runs[0]}: outcome differs in {int((fell != f0).sum())} "
                     f"cells, margin bits in {int((~same_bits).sum())}")
        else:
            first = (fell, margin)
        if timing:
            line += "; " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(timing.items()))
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
