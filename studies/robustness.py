"""How far does the capturability region shrink when the robot is not its model?

For each error alone (a ``model.*`` or ``sensing.*`` axis of capjax.perturb, or a delay of
the loop), the largest recoverable impulse per push direction is bisected at the nominal
value and at the error's levels (``robustness.toml`` is the base spec: CHIDORI, 0.1 s
pushes at mid right single support, 4 s rollouts). The model and sensing errors run
together, as one design of ``{samples}`` axes (the nominal robot, then each error's levels
with the others nominal): one bisection whose cells are all in flight at once, in the
executable compiled once (errors, the sensing and actuation delays among them, are array
inputs; on a GPU the whole design costs what one error alone did). The terrain step
(``model.step_height``: a step up under the left foot's landing of the pushed step,
reaching 0.4 m beyond its sole, with the controller not told of it and, in the
``|step_known=1`` row, told) runs in the plant whose model carries the step (one more
compile, shared by both rows).

    python studies/robustness.py [--out DIR] [--gpu] [--only ERROR ...]
    python studies/robustness.py --joint [--num N] [--out DIR]

Writes ``DIR/robustness.nc`` (``max_impulse`` over error x level x direction, the level's
value as ``value``), ``DIR/robustness.png`` (one panel per error: region per direction
against the error's value) and prints the ranking: the mean over directions of the region
lost at each error's last level.

CPU size (default): 4 directions, 2 levels per error, 2.5 N s bisection (6 rollouts per
cell); GPU size (``--gpu``): 8 directions, 6 levels, every model field, the noise and the
delays, 0.5 N s.

``--joint``: ``robustness_joint.toml``, the six CPU errors drawn together (one scrambled
Sobol design of ``--num`` points, 8 by default; 1024 on a GPU) x 4 directions, and a
sensitivity ranking: the least-squares slope of the region (mean over directions) on
each error scaled to its range, i.e. the N s that going from one end of the range to the
other costs, the others held at their mean (``DIR/joint.nc``, ``DIR/joint.png``).
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: The terrain rows' fixed [model] fields: the step reaches 0.4 m beyond the nominal
#: landing's sole (the stride limits' reach: a modified landing is on it too, not on its
#: edge). ``|step_known=1``: the controller is told the step (capjax.perturb).
TERRAIN = {"step_margin": 0.4}

#: error -> (nominal value, levels). Axis names are sweep axes (``axis|field=value``: with
#: that fixed [model] field too).
CPU_ERRORS = {
    "model.mass_scale": (1.0, [0.8, 1.2]),
    "model.torso_com_x": (0.0, [-0.03, 0.03]),
    "model.friction_scale": (1.0, [0.6, 0.3]),
    "model.kp_scale": (1.0, [0.7, 0.5]),
    "model.sole_scale": (1.0, [0.9, 0.8]),
    "sensing.com_vel": (0.0, [0.02, 0.05]),
    "sensing.delay": (0, [3, 8]),
    "sensing.actuation_delay": (0, [3, 8]),
    "model.step_height": (0.0, [0.02, 0.04]),
    "model.step_height|step_known=1": (0.0, [0.02, 0.04]),
}
GPU_ERRORS = {
    "model.mass_scale": (1.0, [0.7, 0.8, 0.9, 1.1, 1.2, 1.3]),
    "model.torso_mass_scale": (1.0, [0.7, 0.8, 0.9, 1.1, 1.2, 1.3]),
    "model.torso_com_x": (0.0, [-0.05, -0.03, -0.01, 0.01, 0.03, 0.05]),
    "model.torso_com_y": (0.0, [-0.05, -0.03, -0.01, 0.01, 0.03, 0.05]),
    "model.torso_com_z": (0.0, [-0.1, -0.06, -0.03, 0.03, 0.06, 0.1]),
    "model.friction_scale": (1.0, [0.8, 0.6, 0.5, 0.4, 0.3, 0.2]),
    "model.kp_scale": (1.0, [0.3, 0.5, 0.7, 0.85, 1.2, 1.5]),
    "model.kv_scale": (1.0, [0.3, 0.5, 0.7, 1.5, 2.0, 3.0]),
    "model.damping_scale": (1.0, [0.0, 0.5, 2.0, 5.0, 10.0, 20.0]),
    "model.armature_scale": (1.0, [0.0, 0.5, 2.0, 3.0, 5.0, 10.0]),
    "model.sole_scale": (1.0, [0.6, 0.7, 0.8, 0.9, 1.1, 1.2]),
    "model.floor_pitch": (0.0, [-0.1, -0.05, -0.02, 0.02, 0.05, 0.1]),
    "model.floor_roll": (0.0, [-0.1, -0.05, -0.02, 0.02, 0.05, 0.1]),
    "sensing.com": (0.0, [0.002, 0.005, 0.01, 0.02, 0.03, 0.05]),
    "sensing.com_vel": (0.0, [0.01, 0.02, 0.05, 0.1, 0.15, 0.2]),
    "sensing.force": (0.0, [5.0, 10.0, 20.0, 50.0, 100.0, 200.0]),
    "sensing.zmp": (0.0, [0.002, 0.005, 0.01, 0.02, 0.03, 0.05]),
    "sensing.delay": (0, [1, 2, 3, 5, 8, 12]),
    "sensing.actuation_delay": (0, [1, 2, 3, 5, 8, 12]),
    "model.step_height": (0.0, [0.005, 0.01, 0.015, 0.02, 0.03, 0.04]),
    "model.step_height|step_known=1": (0.0, [0.005, 0.01, 0.015, 0.02, 0.03, 0.04]),
}


def axis_of(name: str) -> tuple[str, dict]:
    """(the sweep axis, its fixed [model] fields) of an error's name."""
    axis, _, extra = name.partition("|")
    fixed = {k: float(v) for k, v in (kv.split("=") for kv in extra.split(",") if kv)}
    if axis == "model.step_height":
        fixed = {**TERRAIN, **fixed}
    return axis, fixed


def spec_for(base: dict, name: str, values, directions, tol) -> dict:
    """The base spec's mapping with the error ``name`` at ``values`` (an axis)."""
    raw = copy.deepcopy(base)
    raw["boundary"]["tol"] = tol
    raw["boundary"]["axes"] = {"direction": {"values": list(directions)}}
    axis, fixed = axis_of(name)
    raw["boundary"]["axes"][axis] = {"values": list(values)}
    if fixed:
        raw.setdefault("model", {}).update(fixed)
    raw["name"] = "robustness_" + "".join(c if c.isalnum() else "_" for c in name)
    return raw


def batched(errors) -> dict:
    """The errors that one bisection can run together: ``model.*`` / ``sensing.*`` axes
    without fixed [model] fields (the terrain rows need a plant of their own)."""
    return {n: v for n, v in errors.items()
            if n.startswith(("model.", "sensing.")) and not axis_of(n)[1]}


def design(errors) -> tuple[dict, dict]:
    """One-error-at-a-time design of ``errors`` (:func:`batched`) as ``{samples}`` axes:
    sample 0 is the nominal robot, then each error's levels with the others nominal.
    Returns (the boundary axes, {error: sample indices of [nominal, *levels]})."""
    names = list(errors)
    cols = {n: [errors[n][0]] for n in names}
    rows = {}
    for n in names:
        _, levels = errors[n]
        rows[n] = [0]
        for v in levels:
            rows[n].append(len(cols[n]))
            for m in names:
                cols[m].append(v if m == n else errors[m][0])
    return {axis_of(n)[0]: {"samples": [float(x) for x in c]} for n, c in cols.items()}, rows


def run(errors, directions, tol, progress=True):
    """``{error: (values, max_impulse (len(values), len(directions)))}`` and the timings.

    The errors of :func:`batched` run as one bisection of one design (one compiled chunk
    program, every cell in flight together: on a GPU the batch costs what one error's
    does); the terrain rows run one by one."""
    import capjax as cj
    base = cj.load_spec(HERE / "robustness.toml").raw
    out, timing = {}, []
    together = batched(errors)
    if together:
        t0 = time.perf_counter()
        raw = copy.deepcopy(base)
        axes, rows = design(together)
        raw["boundary"].update(tol=tol, axes={"direction": {"values": list(directions)},
                                              **axes})
        raw["name"] = "robustness_errors"
        ds = cj.run_boundary(cj.load_spec(raw), progress=progress)
        best_all = np.asarray(ds["max_impulse"].transpose("sample", "direction").values)
        dt = time.perf_counter() - t0
        timing.append(("(model and sensing errors together)", best_all.size, dt))
        print(f"{len(together)} model and sensing errors in one design: {best_all.shape[0]} "
              f"robots x {len(directions)} directions, {dt:.0f} s")
        for name in together:
            nominal, levels = errors[name]
            out[name] = (np.asarray([nominal, *levels], float), best_all[rows[name]])
            _print_rows(name, out[name], directions)
    for name, (nominal, levels) in errors.items():
        if name in together:
            continue
        values = [nominal, *levels]
        t0 = time.perf_counter()
        ds = cj.run_boundary(cj.load_spec(spec_for(base, name, values, directions, tol)),
                             progress=progress)
        # (dims: direction, then the error's axis)
        best = np.asarray(ds["max_impulse"].transpose(axis_of(name)[0], "direction").values)
        cells = best.size
        dt = time.perf_counter() - t0
        timing.append((name, cells, dt))
        out[name] = (np.asarray(values, float), best)
        print(f"{name}: {dt:.0f} s for {cells} cells")
        _print_rows(name, out[name], directions)
    return out, timing


def _print_rows(name, res, directions):
    print(f"{name}: region (N s) per direction {list(directions)}:")
    for v, row in zip(*res):
        print(f"  {v:>8g}: " + " ".join(f"{x:5.1f}" for x in row))


def ranking(res):
    """Per error: (error, the mean over directions of the region lost at its worst level
    (N s), the most any one direction lost at any level (N s), that worst level, the
    nominal mean), dearest first."""
    rows = []
    for name, (values, best) in res.items():
        # (NaN: even the lowest impulse, 0, fell: the robot falls unpushed, no region)
        best = np.where(np.isnan(best), 0.0, best)
        lost = best[0][None] - best[1:]                  # (level, direction), > 0 lost
        i = int(np.nanargmax(np.nanmean(lost, axis=1)))
        rows.append((name, float(np.nanmean(lost[i])), float(np.nanmax(lost)),
                     float(values[1 + i]), float(np.nanmean(best[0]))))
    return sorted(rows, key=lambda r: (-r[1], -r[2]))


def save(res, directions, tol, out: Path):
    import xarray as xr
    names = list(res)
    n_lv = max(len(v) for v, _ in res.values())
    val = np.full((len(names), n_lv), np.nan)
    best = np.full((len(names), n_lv, len(directions)), np.nan)
    for i, n in enumerate(names):
        v, b = res[n]
        val[i, :len(v)], best[i, :len(v)] = v, b
    ds = xr.Dataset(
        {"max_impulse": (("error", "level", "direction"), best,
                         {"units": "N s", "long_name": "largest recoverable impulse "
                          f"(true boundary in [value, value + {tol:g}))"}),
         "value": (("error", "level"), val, {"long_name": "the error's value (level 0: "
                                                          "nominal)"})},
        coords={"error": np.array(names, dtype=object), "level": np.arange(n_lv),
                "direction": ("direction", np.asarray(directions, float), {"units": "deg"})})
    out.mkdir(parents=True, exist_ok=True)
    ds.to_netcdf(out / "robustness.nc", engine="h5netcdf")
    return ds


def figure(res, directions, out: Path, dpi: int = 120):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    names = list(res)
    nc = min(3, len(names))
    nr = -(-len(names) // nc)
    fig, axs = plt.subplots(nr, nc, figsize=(4.0 * nc, 3.0 * nr), squeeze=False,
                            sharey=True)
    labels = {0.0: "forward", 90.0: "left", 180.0: "back", -90.0: "right"}
    for ax, n in zip(axs.ravel(), names):
        v, b = res[n]
        order = np.argsort(v)
        for j, d in enumerate(directions):
            ax.plot(v[order], b[order, j], "o-", label=labels.get(float(d), f"{d:g} deg"))
        ax.axvline(v[0], color="0.7", lw=0.8)
        ax.set_xlabel(n)
        ax.grid(alpha=0.3)
    for ax in axs[:, 0]:
        ax.set_ylabel("largest recoverable\nimpulse (N s)")
    for ax in axs.ravel()[len(names):]:
        ax.axis("off")
    axs[0, 0].legend(fontsize=8)
    fig.suptitle("CHIDORI, 0.1 s pushes at mid right support: each error alone")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "robustness.png", dpi=dpi)


def joint(num: int, out: Path, gpu: bool = False, progress=True):
    """The joint Sobol study and its ranking ``[(error, N s over its range, stderr)]``
    (``gpu``: 8 directions, 0.5 N s)."""
    import capjax as cj
    raw = cj.load_spec(HERE / "robustness_joint.toml").raw
    if gpu:
        raw["boundary"]["tol"] = 0.5
        raw["boundary"]["axes"]["direction"] = {"values": [float(d) for d in range(-135, 181, 45)]}
    for name, ax in raw["boundary"]["axes"].items():
        if isinstance(ax, dict) and "random" in ax:
            ax["num"] = num
        elif isinstance(ax, dict) and name in ("model", "sensing"):
            for v in ax.values():
                v["num"] = num
    t0 = time.perf_counter()
    ds = cj.run_boundary(cj.load_spec(raw), progress=progress)
    dt = time.perf_counter() - t0
    names = [n for n in ds.coords if n.startswith(("model.", "sensing."))]
    x = np.stack([ds[n].values for n in names], axis=1)           # (sample, k)
    lo, hi = x.min(axis=0), x.max(axis=0)
    z = (x - lo) / np.where(hi > lo, hi - lo, 1.0)                  # 0..1 over the range
    y = ds["max_impulse"].mean("direction").values                  # (sample,)
    a = np.column_stack([np.ones(len(y)), z])
    ok = np.isfinite(y)
    coef, *_ = np.linalg.lstsq(a[ok], y[ok], rcond=None)
    resid = y[ok] - a[ok] @ coef
    dof = max(int(ok.sum()) - a.shape[1], 1)
    cov = np.linalg.pinv(a[ok].T @ a[ok]) * float(resid @ resid) / dof
    se = np.sqrt(np.diag(cov))
    rank = sorted(zip(names, coef[1:], se[1:]), key=lambda r: r[1])
    out.mkdir(parents=True, exist_ok=True)
    ds.attrs.update(wall_s=dt)
    cj.save_results(ds, out / "joint.nc")
    print(f"joint: {len(y)} samples x {ds.sizes['direction']} directions in {dt:.0f} s")
    print("sensitivity (N s of region over each error's range; least squares, +- 1 s.e.):")
    for n, c, e in rank:
        print(f"  {n:24s} {c:+6.1f} +- {e:4.1f}   range [{lo[names.index(n)]:g}, "
              f"{hi[names.index(n)]:g}]")
    try:
        import matplotlib
    except ImportError:  # (the GPU image has none: draw it from joint.nc elsewhere)
        return rank
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, len(names), figsize=(2.6 * len(names), 2.8), sharey=True)
    for ax, n, zi in zip(axs, names, z.T):
        ax.plot(x[:, names.index(n)], y, "o", ms=4)
        ax.set_xlabel(n, fontsize=8)
        ax.grid(alpha=0.3)
    axs[0].set_ylabel("region, mean over\ndirections (N s)")
    fig.suptitle(f"joint Sobol design, {len(y)} robots")
    fig.tight_layout()
    fig.savefig(out / "joint.png", dpi=120)
    return rank


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="results/robustness", type=Path)
    ap.add_argument("--gpu", action="store_true", help="the GPU-sized study")
    ap.add_argument("--only", nargs="*", help="run only these errors")
    ap.add_argument("--joint", action="store_true", help="the joint Sobol study instead")
    ap.add_argument("--num", type=int, default=8, help="--joint: Sobol points")
    ap.add_argument("--plot", nargs="+", type=Path, metavar="DIR",
                    help="draw the figure and ranking from the robustness.nc of these "
                         "directories (runs of disjoint --only sets, merged) into --out")
    a = ap.parse_args(argv)
    if a.plot:
        res, directions = load(a.plot)
        figure(res, directions, a.out)
        report(res)
        return
    if a.joint:
        joint(a.num, a.out, a.gpu)
        return
    errors = GPU_ERRORS if a.gpu else CPU_ERRORS
    if a.only:
        errors = {k: errors[k] for k in a.only}
    directions = (tuple(float(d) for d in range(-135, 181, 45)) if a.gpu
                  else (0.0, 90.0, 180.0, -90.0))
    tol = 0.5 if a.gpu else 2.5
    t0 = time.perf_counter()
    res, timing = run(errors, directions, tol)
    save(res, directions, tol, a.out)
    print(f"total {time.perf_counter() - t0:.0f} s")
    try:
        figure(res, directions, a.out)
    except ImportError:  # (the GPU image has no matplotlib: --plot DIR elsewhere)
        print("no matplotlib: draw the figure with --plot", a.out)
    report(res)


def report(res):
    print("ranking (region lost at each error's worst level, N s: mean over directions / "
          "the worst direction):")
    for name, lost, worst, level, nominal in ranking(res):
        print(f"  {name:24s} {lost:+5.1f} / {worst:+5.1f} of {nominal:.1f}  at {level:g}")


def load(dirs):
    """``(res, directions)`` of :func:`run` from the ``robustness.nc`` of ``dirs`` (their
    errors, in order; the same directions in each)."""
    import xarray as xr
    res, directions = {}, None
    for d in dirs:
        with xr.open_dataset(Path(d) / "robustness.nc", engine="h5netcdf") as ds:
            dirs_here = tuple(float(x) for x in ds["direction"].values)
            if directions is not None and dirs_here != directions:
                raise SystemExit(f"{d}: directions {dirs_here} differ from {directions}")
            directions = dirs_here
            for i, name in enumerate(ds["error"].values):
                v = ds["value"].values[i]
                n = int(np.sum(np.isfinite(v)))
                res[str(name)] = (v[:n], ds["max_impulse"].values[i, :n])
    return res, directions


if __name__ == "__main__":
    main()
