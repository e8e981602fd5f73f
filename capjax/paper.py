"""The paper's push experiments (Sec. IV, Fig. 8-12) as data, and how to read them off a sweep.

Kojio et al. pushed CHIDORI with a bar through a force sensor during right single support:
four forward pushes that walk through the controller's regimes (Fig. 8-9) and a push to
the right towards the stance foot (Fig. 11-12). :data:`PAPER_PUSHES` gives each as
(direction, peak force, impulse) with what the paper's robot did; a sweep whose grid has
``direction``, ``magnitude`` (peak, N) and ``impulse`` axes with half-sine pushes holds them
as cells (``studies/paper_pushes_fullbody.toml``). :func:`push_table` reads what capjax's
robot did in those cells (the strategy combination with the strategy map's thresholds, the
first and second step's landing shift and step-time change, the angular-momentum request
and the outcome), :func:`push_table_markdown` prints it, and :func:`plot_push_series` draws
one recorded rollout (:func:`capjax.render.trajectory`) in the manner of Fig. 9.
Host-side only (xarray, matplotlib).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from capjax.errors import ArgumentError


class PaperPush(NamedTuple):
    """One of the paper's pushes: direction (deg, 0 forward, -90 right), peak (N),
    impulse (N s) and what the paper's robot did."""

    label: str
    direction: float
    peak: float
    impulse: float
    paper: str


#: The paper's five pushes on CHIDORI, all during right single support (Sec. IV).
PAPER_PUSHES = (
    PaperPush("forward 68 N / 17.7 N s", 0.0, 68.0, 17.7, "ZMP only"),
    PaperPush("forward 105 N / 20.4 N s", 0.0, 105.0, 20.4, "landing position"),
    PaperPush("forward 68 N / 26.5 N s", 0.0, 68.0, 26.5, "position + timing + AM"),
    PaperPush("forward 116 N / 36.0 N s", 0.0, 116.0, 36.0, "fall detected, knees bent"),
    PaperPush("right 43 N / 15.6 N s", -90.0, 43.0, 15.6,
              "step 1 time extended, step 2 shortened"),
)

_DIMS = ("direction", "magnitude", "impulse")


def _has(ds, p: PaperPush) -> bool:
    # (the push is a cell of the grid: each of its values is on its axis)
    return all(np.any(np.isclose(ds[k].values, v, atol=1e-6))
               for k, v in zip(_DIMS, (p.direction, p.peak, p.impulse)))


def pushes_in(ds, pushes=PAPER_PUSHES) -> list[PaperPush]:
    """The paper's pushes that are cells of ``ds`` (dims direction, magnitude, impulse)."""
    missing = [k for k in _DIMS if k not in ds.dims]
    if missing:
        raise ArgumentError(f"results without the axes {missing}: the paper's pushes are "
                            f"cells of a direction x magnitude (peak, N) x impulse grid "
                            f"(studies/paper_pushes_fullbody.toml)")
    other = [d for d in ds.dims if d not in _DIMS and ds.sizes[d] > 1]
    if other:
        raise ArgumentError(f"results with more axes than {list(_DIMS)}: {other}; select "
                            f"one value of each first (ds.sel({other[0]}=...))")
    return [p for p in pushes if _has(ds, p)]


def push_table(ds, pushes=PAPER_PUSHES) -> list[dict]:
    """One row per paper push in ``ds``: label, paper, strategies (``results.COMBINATIONS``
    label), shift_step1 / shift_step2 (m), time_change_step1 / time_change_step2 (s),
    am_request (m) and outcome (``results.OUTCOMES`` label)."""
    from capjax import results
    combo = results.strategy_combination(ds)
    out = results.outcome(ds)
    am = results.am_measure(ds)
    rows = []
    for p in pushes_in(ds, pushes):
        sel = dict(direction=p.direction, magnitude=p.peak, impulse=p.impulse)
        c = ds.sel(sel, method="nearest").squeeze()
        code = int(combo.sel(sel, method="nearest").squeeze())
        oc = int(out.sel(sel, method="nearest").squeeze())
        rows.append(dict(
            label=p.label, paper=p.paper,
            strategies="diverged" if code < 0 else results.COMBINATIONS[code],
            shift_step1=float(c["shift_step1"]), shift_step2=float(c["shift_step2"]),
            time_change_step1=float(c["time_change_step1"]),
            time_change_step2=float(c["time_change_step2"]),
            am_request=float(c[am]), outcome="diverged" if oc < 0 else results.OUTCOMES[oc]))
    return rows


def push_table_markdown(ds, pushes=PAPER_PUSHES) -> str:
    """:func:`push_table` as a Markdown table, with the strategy thresholds under it."""
    from capjax import results
    lines = ["| push | the paper | capjax: strategies | step 1 shift / time | "
             "step 2 shift / time | AM request | outcome |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in push_table(ds, pushes):
        lines.append(
            f"| {r['label']} | {r['paper']} | {r['strategies']} | "
            f"{100 * r['shift_step1']:.1f} cm / {1e3 * r['time_change_step1']:+.0f} ms | "
            f"{100 * r['shift_step2']:.1f} cm / {1e3 * r['time_change_step2']:+.0f} ms | "
            f"{100 * r['am_request']:.1f} cm | {r['outcome']} |")
    th = results.engagement_thresholds(ds)
    am = results.am_measure(ds)
    lines.append(f"\n(thresholds, the strategy map's, above the unpushed cells: landing "
                 f"shift > {1e3 * th['step_shift']:.1f} mm, step time > "
                 f"{1e3 * th['time_shortened']:.0f} ms, {am} > {1e3 * th[am]:.1f} mm)")
    return "\n".join(lines)


def plot_push_series(traj: dict, stem, title: str, axis: int = 0, i: int = 0,
                     formats=("png",)) -> list[Path]:
    """A Fig. 9-style time series of rollout ``i`` of a recorded trajectory (full body,
    :func:`capjax.render.trajectory`): push force; generated and measured ZMP, capture point
    and landing position along ``axis`` (0: x, a forward push; 1: y, a lateral one); time
    to touchdown; commanded and measured torque about the COG about the other axis.
    Writes ``stem.<fmt>`` for each format; returns the paths."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    need = ("time", "push_force", "cp", "zmp", "zmp_meas", "target", "landed", "t_land",
            "t_step", "tau_cmd", "tau_meas_f")
    missing = [k for k in need if k not in traj]
    if missing:
        raise ArgumentError(f"trajectory without {missing}: plot_push_series draws a "
                            f"full-body rollout (capjax.render.trajectory of an mjx spec)")
    sel = (lambda k: np.asarray(traj[k])[i]) if np.ndim(traj["time"]) > 1 else \
        (lambda k: np.asarray(traj[k]))
    t = sel("time")
    a = "xy"[axis]
    fig, axs = plt.subplots(4, 1, figsize=(7.0, 8.0), sharex=True)
    axs[0].plot(t, np.linalg.norm(sel("push_force"), axis=-1), color="k")
    axs[0].set_ylabel("push force (N)")
    axs[1].plot(t, sel("cp")[:, axis], color="C3", label=f"capture point {a}")
    axs[1].plot(t, sel("zmp")[:, axis], color="C0", label=f"generated ZMP {a}")
    axs[1].plot(t, sel("zmp_meas")[:, axis], color="C0", alpha=0.4, lw=0.8,
                label=f"measured ZMP {a}")
    axs[1].plot(t, sel("target")[:, axis], color="C2", ls="--", label=f"landing {a}")
    axs[1].set_ylabel("m")
    axs[1].legend(fontsize=7, loc="best")
    axs[2].plot(t, np.where(sel("landed"), np.nan, sel("t_land") - sel("t_step")), color="C1")
    axs[2].set_ylabel("time to\ntouchdown (s)")
    k = 1 - axis  # (a push along x is met by torque about y, index 1; along y by x, 0)
    axs[3].plot(t, sel("tau_cmd")[:, k], color="C4", lw=0.8, label="commanded")
    axs[3].plot(t, sel("tau_meas_f")[:, k], color="C5", label="measured (filtered)")
    axs[3].set_ylabel(f"torque about\nthe COG, {'yx'[axis]} (N m)")
    axs[3].set_xlabel("time (s)")
    axs[3].legend(fontsize=7)
    for ax in axs:
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in formats:
        p = stem.with_suffix(f".{fmt}")
        fig.savefig(p, dpi=110, bbox_inches="tight")
        paths.append(p)
    plt.close(fig)
    return paths


def cell_of(spec, push: PaperPush) -> int:
    """The flat grid cell of ``spec`` (a sweep spec with direction, magnitude and impulse
    axes) that is the paper's ``push``: for :func:`capjax.render.spec_cell`."""
    grid = spec.grid()
    coords = grid.coords()
    missing = [k for k in _DIMS if k not in coords]
    if missing or len(grid.shape) != len(_DIMS):
        raise ArgumentError(f"spec {spec.name!r}: the paper's pushes are cells of a grid "
                            f"of exactly the axes {list(_DIMS)} (missing: {missing})")
    idx = []
    for k, v in zip(_DIMS, (push.direction, push.peak, push.impulse)):
        vals = np.asarray(coords[k][1], float)
        j = int(np.argmin(np.abs(vals - v)))
        if abs(vals[j] - v) > 1e-6:
            raise ArgumentError(f"spec {spec.name!r}: axes.{k} has no value {v} "
                                f"({push.label}); it has {vals.tolist()}")
        idx.append(j)
    order = list(coords)
    return int(np.ravel_multi_index(tuple(idx[_DIMS.index(k)] for k in order), grid.shape))
