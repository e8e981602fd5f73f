"""Full-body fidelity report: does the robot do what the controller commands?

Reads (or runs) two full-body sweeps and prints, from their per-rollout records:

- the ablation table of ``fullbody_ablation.toml``: per push direction and cumulative
  strategy set, the largest impulse recovered below the first fall (N s); whether an added
  strategy ever shrinks it by more than one grid step; whether the outcome is monotone in
  the impulse (no recovery above a fall) per direction x set column;
- angular momentum: the least-squares gain and correlation of the measured torque about
  the COG (dL/dt of ``A_G(q) qvel``) against the commanded one (Eq. 34), per cell where
  the momentum strategy was used (``am_gain``, ``am_corr``);
- contact timing and slip: measured touchdown against the planned one (``touchdown_error``),
  the old support's unloading after the planned lift-off (``liftoff_delay``), and the
  largest support-sole slip on every recovered push;
- fall detection, on the ablation's "full" set and on the default study (``capjax sweep``):
  missed falls, false alarms among recovered pushes, lead times;
- with ``--jaxon``: JAXON's 500 N pushes (``jaxon_500n_phases.toml``), recovered cells with
  and without the angular-momentum strategy.

    python studies/fullbody_fidelity.py [--ablation DIR] [--default DIR] [--jaxon DIR]

A directory without ``results.nc`` is filled by running its spec first (the ablation:
260 five-second rollouts, about 3 minutes on a 2-core CPU; the default study about 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from capjax import results

HERE = Path(__file__).resolve().parent


def _load(out: Path, spec: str | None):
    import capjax as cj
    from capjax.results import load_results
    f = out / "results.nc"
    if not f.exists():
        ds = cj.run_sweep(cj.load_spec(spec) if spec else cj.sweep.default_spec(), out=out)
        cj.save_results(ds, f)  # (the API returns the Dataset; the CLI writes it)
    return load_results(f)


def first_fall_boundary(impulses, fell):
    """Largest impulse recovered below the first fall (0 if the smallest falls), and whether
    the column is monotone (no recovery above a fall)."""
    bad = np.flatnonzero(fell)
    if bad.size == 0:
        return float(impulses[-1]), True
    k = bad[0]
    best = float(impulses[k - 1]) if k > 0 else 0.0
    return best, bool(np.all(fell[k:]))


def ablation_report(ds):
    imp = ds["impulse"].values
    sets = [str(s) for s in ds["strategy_set"].values]
    dirs = ds["direction"].values
    fell = (ds["fell"] | ds["diverged"]).transpose("direction", "strategy_set", "impulse").values
    step = float(np.min(np.diff(imp)))
    print("\n## Ablation: largest impulse recovered below the first fall (N s)\n")
    print("| direction | " + " | ".join(sets) + " |")
    print("| ---: | " + " | ".join("---:" for _ in sets) + " |")
    n_mono, n_cols, shrink = 0, 0, []
    for i, d in enumerate(dirs):
        row, prev = [], None
        for j, s in enumerate(sets):
            b, mono = first_fall_boundary(imp, fell[i, j])
            n_mono += mono
            n_cols += 1
            row.append(f"{b:g}" + ("" if mono else "*"))
            if prev is not None and b < prev - step - 1e-9:
                shrink.append((float(d), s, prev, b))
            prev = b
        print(f"| {d:g} | " + " | ".join(row) + " |")
    print(f"\n(* not monotone: a recovery above the first fall.) Monotone columns: {n_mono} / "
          f"{n_cols} ({100.0 * n_mono / n_cols:.0f} %). An added strategy shrinking the "
          f"boundary by more than one grid step ({step:g} N s): {shrink or 'none'}")
    return fell


def _stats(name, x, unit):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        print(f"- {name}: no cells")
        return
    q = np.percentile(x, [0, 50, 100])
    print(f"- {name}: n = {x.size}, min {q[0]:.3g}, median {q[1]:.3g}, max {q[2]:.3g} {unit}")


def fidelity_report(ds, label):
    ok = ~(ds["fell"].values | ds["diverged"].values)
    print(f"\n## {label}: physical fidelity of the recovered pushes ({int(ok.sum())} of {ok.size})\n")
    _stats("touchdown error (measured - planned)", ds["touchdown_error"].values[ok], "s")
    te = np.abs(ds["touchdown_error"].values[ok])
    print(f"  within +-10 ms: {np.mean(te <= 0.010) * 100:.0f} %, within +-20 ms: "
          f"{np.mean(te <= 0.020) * 100:.0f} %")
    for k in (1, 2):
        name = f"touchdown_error_step{k}"
        if name in ds:  # (results.nc written before 2026-12-19 lacks the per-step records)
            tk = ds[name].values[ok]
            _stats(f"touchdown error, step {k} after the push", tk, "s")
            tk = np.abs(tk[np.isfinite(tk)])
            print(f"  within +-20 ms: {np.mean(tk <= 0.020) * 100:.0f} %")
            sk = ds[f"slip_step{k}"].values[ok]
            print(f"  support-sole slip during step {k}: below 1 cm {np.mean(sk < 0.01) * 100:.0f} %"
                  f", max {np.max(sk, initial=0.0):.3g} m")
    _stats("lift-off delay (unloading after planned T_d)", ds["liftoff_delay"].values[ok], "s")
    sl = ds["slip"].values[ok]
    _stats("support-sole slip", sl, "m")
    print(f"  below 1 cm: {np.mean(sl < 0.01) * 100:.0f} %")
    _stats("RMS ZMP error in single support", ds["zmp_error"].values[ok], "m")
    used = ds[results.am_measure(ds)].values > results.AM_TOL
    _stats("AM gain (measured dL/dt on commanded torque), cells with AM use",
           ds["am_gain"].values[used], "")
    _stats("AM correlation, cells with AM use", ds["am_corr"].values[used], "")


def detection_report(ds, label, without=None):
    """Missed falls, false alarms and lead times of the detector in ``ds``.

    without: the same pushes with the same strategies but no detection (the ablation's
    "momentum" set for its "full" set). With the fall motion on, a detection ends walking
    (the robot crouches), so whether that push would have been recovered is read from
    ``without``: a false alarm is a detection of a push that ``without`` recovers, a missed
    fall one that ``without`` falls from and ``ds`` never detects.
    """
    det = ds["detected"].values
    src = ds if without is None else without
    fell = src["fell"].values | src["diverged"].values
    rec = ~fell
    false = det & rec
    print(f"\n## Fall detection, {label}\n")
    if without is not None:
        print("(falls and recoveries: the same pushes without detection)")
    print(f"- falls {int(fell.sum())}, missed (fell, never detected) {int((fell & ~det).sum())}")
    print(f"- false alarms: {int(false.sum())} of {int(rec.sum())} recovered pushes "
          f"({100.0 * false.sum() / max(rec.sum(), 1):.1f} %)")
    if without is None:
        lead = ds["lead_time"].values[fell & det]
    else:  # detection in ds, fall time in the run without detection
        lead = (src["t_fall"] - ds["t_detect"]).values[fell & det]
    _stats("lead time (fall - detection)", lead, "s")


def jaxon_report(ds):
    """JAXON's 500 N pushes: cells recovered with and without the AM strategy."""
    am = "strategies.angular_momentum"
    ok = ~(ds["fell"] | ds["diverged"])
    print("\n## JAXON 500 N x 0.1 s: recovered cells, AM on / AM off\n")
    print("| direction | phases | AM on | AM off | on-only phases | off-only phases |")
    print("| ---: | ---: | ---: | ---: | --- | --- |")
    tot = [0, 0]
    for d in ds["direction"].values:
        on = ok.sel(direction=d, **{am: 1.0}).values
        off = ok.sel(direction=d, **{am: 0.0}).values
        ph = ds["phase"].values
        tot[0] += int(on.sum())
        tot[1] += int(off.sum())
        print(f"| {d:g} | {ph.size} | {int(on.sum())} | {int(off.sum())} | "
              f"{', '.join(f'{p:g}' for p in ph[on & ~off]) or '-'} | "
              f"{', '.join(f'{p:g}' for p in ph[off & ~on]) or '-'} |")
    print(f"\nTotal: AM on {tot[0]}, AM off {tot[1]} of {ok.sizes['phase'] * ok.sizes['direction']}")
    used = ds[results.am_measure(ds)].sel(**{am: 1.0}).values > results.AM_TOL
    _stats("JAXON AM gain, AM on, cells with AM use", ds["am_gain"].sel(**{am: 1.0}).values[used], "")
    _stats("JAXON AM correlation", ds["am_corr"].sel(**{am: 1.0}).values[used], "")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ablation", type=Path, default=Path("results/fullbody_ablation"))
    ap.add_argument("--default", type=Path, default=Path("results/default"))
    ap.add_argument("--jaxon", type=Path, default=None,
                    help="a sweep of jaxon_500n_phases.toml (run if it has no results.nc)")
    a = ap.parse_args(argv)
    ab = _load(a.ablation, str(HERE / "fullbody_ablation.toml"))
    ablation_report(ab)
    fidelity_report(ab, "Ablation (all sets)")
    detection_report(ab.sel(strategy_set="full"), "ablation, full set (fall motion on)",
                     without=ab.sel(strategy_set="momentum"))
    de = _load(a.default, None)
    fidelity_report(de, "Default study")
    detection_report(de, "default study (detection only)")
    reg = []
    for d in de["direction"].values:
        col = (de["fell"] | de["diverged"]).sel(direction=d).values
        reg.append((float(d), first_fall_boundary(de["impulse"].values, col)[0]))
    print("\n## Default study region (largest impulse below the first fall, N s)\n")
    print(", ".join(f"{d:g}: {b:g}" for d, b in reg))
    if a.jaxon is not None:
        jaxon_report(_load(a.jaxon, str(HERE / "jaxon_500n_phases.toml")))


if __name__ == "__main__":
    main()
