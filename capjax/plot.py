"""Figures of sweep and boundary results (matplotlib, Agg backend; PNG and PDF).

* :func:`plot_region` -- push-recovery region: polar plot of the largest recoverable
  impulse (N s) vs push direction (forward up, left to the left), one curve per strategy
  set or parameter value, one panel per support side / phase.
* :func:`plot_heatmaps` -- capturability margin (cm) and outcome over push size x onset.
* :func:`plot_strategy_map` -- which of the paper's strategies the controller reached
  (ZMP only / landing position / position + timing / + angular momentum / fall detected,
  and falls the detector missed) over the same plane, thresholds on the figure.
* :func:`plot_regimes` -- the strategy quantities along the push size at one onset, with
  the bands of the same categories and their boundaries.
* :func:`plot_outcome_polar` -- one push size over direction x onset: the outcome per
  cell on a polar map (e.g. the 500 N JAXON study), one panel per further dimension.
* :func:`plot_tune` -- a tuning run: loss, objective and worst margin, and the tuned
  parameters within their boxes, per iteration.
* :func:`plot_fall_detection` -- lead time of the detection before the fall, and
  detections on recoverable pushes, vs push size.

:func:`plot_all` makes every figure a Dataset supports. Each function writes
``<stem>.png`` and ``<stem>.pdf`` and returns the paths.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from capjax import results  # noqa: E402
from capjax.sweep import STRATEGY_LABELS  # noqa: E402

__all__ = ["plot_all", "plot_fall_detection", "plot_heatmaps", "plot_outcome_polar", "plot_region",
           "plot_regimes", "plot_strategy_map", "plot_tune"]

FORMATS = ("png", "pdf")
_TIMING_DIMS = ("onset", "phase")
_PHASE_DIMS = ("support", "phase", "onset", "step")
#: Colours of :data:`capjax.results.STRATEGY_CATEGORIES` (the last: a fall not detected).
STRATEGY_COLORS = ("#d9d9d9", "#4c9be8", "#f5a623", "#9b59b6", "#d62728", "#6b3e26")
OUTCOME_COLORS = ("#a6d96a", "#fee08b", "#f46d43", "#7f0000", "#6baed6")
DIVERGED_COLOR = "#000000"
LIPM_LABEL = "LIPM model (same parameters)"

plt.rcParams.update({"font.size": 10, "axes.titlesize": 10.5, "axes.labelsize": 10,
                     "legend.fontsize": 9, "xtick.labelsize": 9, "ytick.labelsize": 9,
                     "figure.dpi": 100, "savefig.dpi": 150, "pdf.fonttype": 42})


def _save(fig, stem, formats=FORMATS) -> list[Path]:
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in formats:
        p = stem.with_suffix(f".{ext}")
        fig.savefig(p, bbox_inches="tight")
        paths.append(p)
    plt.close(fig)
    return paths


def _label(ds, name) -> str:
    """Axis label with units, e.g. 'push impulse (N s)'."""
    v = ds[name] if name in ds.variables else None
    long = {"impulse": "push impulse", "magnitude": "push force", "onset": "push onset",
            "phase": "push phase in single support", "direction": "push direction",
            "duration": "push duration", "height": "push height"}.get(name, name)
    units = "" if v is None else v.attrs.get("units", "")
    return f"{long} ({units})" if units and units != "1" else long


def _fmt(name, value) -> str:
    if name == "strategy_set":
        return STRATEGY_LABELS.get(str(value), str(value))
    if name == "support":
        return f"{value} support"
    if isinstance(value, (float, np.floating)):
        return f"{name} = {value:g}"
    return f"{name} = {value}"


def _fixed_note(da, keep) -> tuple[xr.DataArray, str]:
    """Select index 0 (the middle for phase/onset) of every dim not in ``keep``; note it."""
    notes = []
    for d in list(da.dims):
        if d in keep:
            continue
        i = _default_index(da, d)
        val = da[d].values[i] if d in da.coords else i
        notes.append(_fmt(d, val))
        da = da.isel({d: i})
    return da, ", ".join(notes)


def _default_index(da, d) -> int:
    """Index shown when a dim is not plotted: middle of onset/phase, the direction
    nearest 0 deg (forward), the 'full' strategy set, else the first."""
    if d in _TIMING_DIMS:
        return da.sizes[d] // 2
    if d == "direction" and d in da.coords:
        v = np.asarray(da[d].values, float)
        return int(np.argmin(np.abs((v + 180.0) % 360.0 - 180.0)))
    if d == "strategy_set" and d in da.coords and "full" in list(da[d].values):
        return list(da[d].values).index("full")
    return 0


def _facet_dim(da, exclude, prefer=_PHASE_DIMS, max_size=4):
    for d in prefer:
        if d in da.dims and d not in exclude and 1 < da.sizes[d] <= max_size:
            return d
    return None


def _curve_dim(da, exclude, max_size=8):
    cands = [d for d in da.dims if d not in exclude]
    cands.sort(key=lambda d: (d != "strategy_set", d in _PHASE_DIMS))
    for d in cands:
        if 1 < da.sizes[d] <= max_size:
            return d
    return None


# ---- region -------------------------------------------------------------------------------

def region_data(ds: xr.Dataset) -> xr.DataArray:
    """Largest recoverable push per direction: from a boundary Dataset or a grid."""
    if ds.attrs.get("kind") == "boundary":
        return ds[f"max_{ds.attrs['over']}"]
    return results.boundary_from_grid(ds)


def _context(ds: xr.Dataset) -> str:
    """E.g. 'chidori, full body (MJX), 0.1 s pushes at phase 0.5 of right support' from a
    Dataset's attributes (the parts it can tell; '' if none)."""
    import tomllib
    plant = {"mjx": "full body (MJX)", "lipm": "LIPM"}.get(ds.attrs.get("plant", ""), "")
    parts = [ds.attrs.get("robot", ""), plant]
    try:
        push = tomllib.loads(ds.attrs.get("spec", "")).get("push", {})
    except (tomllib.TOMLDecodeError, TypeError):
        push = {}
    dims = set(ds.dims)
    if "duration" in push and "duration" not in dims:
        when = ""
        if "onset" in push and "onset" not in dims:
            when = f" at {push['onset']:g} s"
        elif not dims & {"phase", "onset", "support", "step"}:
            sup = push.get("support", "right")
            k = int(push.get("step", 0))
            nth = "" if k == 0 else f" #{k + 1}"
            when = f" at phase {push.get('phase', 0.5):g} of {sup} support{nth}"
        parts.append(f"{push['duration']:g} s pushes{when}")
    return ", ".join(x for x in parts if x)


def _rlabel_angle(th, radii, ticks) -> float:
    """Direction (deg) of the radius labels: midway between two neighbouring directions
    of the data (off the spokes of grid cells), where the curves pass furthest from every
    label (``ticks``: the label radii), so the labels sit on neither."""
    if len(th) < 2 or not radii:
        return -22.5
    t = np.mod(np.asarray(th), 2 * np.pi)
    o = np.argsort(t)
    t = t[o]
    cands = 0.5 * (t + np.append(t[1:], t[0] + 2 * np.pi))
    tt = np.concatenate([t - 2 * np.pi, t, t + 2 * np.pi])
    at = np.stack([np.interp(cands, tt, np.tile(np.asarray(r)[o], 3)) for r in radii])
    ticks = np.asarray([x for x in ticks if x > 0], float)
    if ticks.size == 0:
        return float(np.rad2deg(cands[0]))
    gap = np.min(np.abs(at[:, :, None] - ticks[None, None, :]), axis=(0, 2))
    best = np.flatnonzero(gap >= gap.max() - 1e-9)
    return float(np.rad2deg(cands[best[np.argmin(at.max(0)[best])]]))


def _direction_axes(ax) -> None:
    """A polar axes with push directions as angles: forward up, left to the left."""
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(1)
    ax.set_thetagrids(range(0, 360, 45), ["forward", "45°", "left", "135°", "back",
                                          "-135°", "right", "-45°"])


def _category_colors(colors=OUTCOME_COLORS):
    """(cmap, norm) of category codes 0..len(colors)-1, with -1 (diverged) in black."""
    cmap = ListedColormap([DIVERGED_COLOR, *colors])
    return cmap, BoundaryNorm(np.arange(-1.5, len(colors)), cmap.N)


def _category_legend(fig, codes, labels=results.OUTCOMES, colors=OUTCOME_COLORS,
                     title=None) -> None:
    """Legend (right of the figure) of the category codes present in ``codes``."""
    present = set(np.unique(np.asarray(codes)))
    h = [Patch(color=c, label=lab) for i, (c, lab) in enumerate(zip(colors, labels))
         if i in present]
    if -1 in present:
        h.append(Patch(color=DIVERGED_COLOR, label="diverged (excluded)"))
    fig.legend(handles=h, loc="outside right center", frameon=False, title=title)


def plot_region(ds: xr.Dataset, stem, title: str | None = None, formats=FORMATS,
                lipm: xr.Dataset | None = None):
    """Polar push-recovery region (largest recoverable impulse vs direction). From a grid
    with direction and push size only, the cells are drawn too (recovered / fell), so
    recovered pushes above the first fall (a non-monotone outcome) show.

    ``lipm``: a :func:`capjax.sweep.lipm_region` Dataset of a full-body ``ds`` (the same
    region dims), drawn dashed as "LIPM model (same parameters)": what the reduced model
    promises; directions where every LIPM push recovered are marked (at least that)."""
    da = region_data(ds)
    if lipm is not None:
        if ds.attrs.get("plant") == "lipm":
            raise ValueError("plot_region(lipm=...): ds is itself a LIPM result; the LIPM "
                             "overlay is for full-body (plant 'mjx') results")
        if set(lipm["lipm_largest"].dims) != set(da.dims):
            raise ValueError(f"plot_region(lipm=...): lipm_largest has dims "
                             f"{lipm['lipm_largest'].dims}, the region {da.dims}: pass the "
                             f"lipm_region of the same spec and source (grid or boundary)")
    from_grid = ds.attrs.get("kind") != "boundary"
    if "direction" not in da.dims:
        raise ValueError("a region plot needs a 'direction' dimension")
    facet = _facet_dim(da, ("direction",))
    curve = _curve_dim(da, ("direction", facet))
    da, note = _fixed_note(da, {"direction", facet, curve})
    if lipm is not None:
        ldir = lipm["lipm_largest"].sel(direction=da["direction"].values)
        lda, _ = _fixed_note(ldir, {"direction", facet, curve})
        ltop, _ = _fixed_note(lipm["lipm_topped_out"].sel(direction=da["direction"].values),
                              {"direction", facet, curve})
    facets = [None] if facet is None else list(da[facet].values)
    n = len(facets)
    fig, axs = plt.subplots(1, n, figsize=(4.3 * n, 4.9), subplot_kw={"projection": "polar"},
                            squeeze=False)
    order = np.argsort(da["direction"].values)
    th = np.deg2rad(da["direction"].values[order])
    closed = np.ptp(da["direction"].values) + np.min(np.diff(np.sort(da["direction"].values)),
                                                      initial=360) >= 359.0
    curves = [None] if curve is None else list(da[curve].values)
    colors = plt.get_cmap("viridis" if curve not in (None, "strategy_set") else "tab10")(
        np.linspace(0, 0.9, max(len(curves), 2)) if curve not in (None, "strategy_set")
        else np.arange(10))
    rmax = float(np.nanmax(da.values)) if np.isfinite(da.values).any() else 1.0
    units = da.attrs.get("units", "N s")
    size = results.size_dim(ds) if from_grid else None
    cells = size is not None and facet is None and curve is None and not note and \
        set(ds["fell"].dims) == {"direction", size}
    if cells:
        rmax = max(rmax, float(np.max(ds[size].values)))
    if lipm is not None and np.isfinite(lda.values).any():
        rmax = max(rmax, float(np.nanmax(lda.values)))
    handles = []
    radii = []
    for ax, fv in zip(axs[0], facets):
        sub = da if facet is None else da.sel({facet: fv})
        if cells:
            g = ds.transpose("direction", size)
            tt, rr = np.meshgrid(np.deg2rad(g["direction"].values), g[size].values,
                                 indexing="ij")
            fell = g["fell"].values.astype(bool)
            bad = g["diverged"].values.astype(bool)
            for m, kw in ((~fell & ~bad, dict(marker="o", s=9, color="#2ca02c", alpha=0.55,
                                             lw=0, label="recovered (grid cell)")),
                          (fell & ~bad, dict(marker="x", s=12, color="#d62728", alpha=0.55,
                                            lw=0.9, label="fell (grid cell)")),
                          (bad, dict(marker="s", s=9, color=DIVERGED_COLOR,
                                     label="diverged (excluded)"))):
                if m.any():
                    handles.append(ax.scatter(tt[m], rr[m], zorder=1, **kw))
        for ci, cv in enumerate(curves):
            line = sub if curve is None else sub.sel({curve: cv})
            r = np.nan_to_num(line.values[order], nan=0.0)
            t = th
            if closed:
                t, r = np.append(t, t[0] + 2 * np.pi), np.append(r, r[0])
            radii.append(np.nan_to_num(line.values[order], nan=0.0))
            h, = ax.plot(t, r, ls=("-", "--", "-.", ":")[ci % 4], marker="osd^v"[ci % 5],
                         ms=3, lw=1.8, color=colors[ci], zorder=2.2,
                         label=("largest recoverable" + (" (below the first fall)" if cells
                                                          else "")) if cv is None
                         else _fmt(curve, cv))
            if ax is axs[0][0]:
                handles.append(h)
        if lipm is not None:
            lsub = lda if facet is None else lda.sel({facet: fv})
            tsub = ltop if facet is None else ltop.sel({facet: fv})
            for ci, cv in enumerate(curves):
                line = lsub if curve is None else lsub.sel({curve: cv})
                top = (tsub if curve is None else tsub.sel({curve: cv})).values[order]
                r = np.nan_to_num(line.values[order], nan=0.0)
                radii.append(r)
                t = th
                if closed:
                    t, r = np.append(t, t[0] + 2 * np.pi), np.append(r, r[0])
                h, = ax.plot(t, r, ls=(0, (4, 2.5)), lw=1.4, zorder=2.4,
                             color="0.15" if curve is None else colors[ci],
                             label=LIPM_LABEL)
                if ax is axs[0][0] and ci == 0:
                    handles.append(h)
                if top.any():
                    # the grid (or the bisection's high) ran out before the LIPM fell
                    ht = ax.scatter(th[top], r[:len(th)][top], marker="^", s=22, zorder=2.5,
                                    facecolors="none", edgecolors="0.15" if curve is None
                                    else colors[ci], lw=0.9,
                                    label=f"LIPM recovered every push up to {lipm.attrs['size_max']:g} "
                                          f"{units} (at least)")
                    if ax is axs[0][0] and not any(x.get_label() == ht.get_label()
                                                    for x in handles):
                        handles.append(ht)
        _direction_axes(ax)
        ax.set_rlim(0, rmax * 1.08)
        ax.set_rlabel_position(_rlabel_angle(th, radii, ax.get_yticks()) if cells else -22.5)

        ax.tick_params(axis="y", labelsize=8)
        ax.set_title(_fmt(facet, fv) if facet else "", pad=14)
        ax.grid(alpha=0.5)
    sup = title or f"Largest recoverable push {da.name.removeprefix('max_')} ({units})"
    ctx = _context(ds)
    src = "" if title else ("by bisection" if not from_grid else "from the grid")
    extra = ", ".join(x for x in (ctx, src, note) if x)
    if extra:
        sup += f"\n{extra}"
    fig.suptitle(sup, y=1.0)
    if curve is not None or cells or lipm is not None:
        rows = (len(handles) + 2) // 3
        fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 3),
                   bbox_to_anchor=(0.5, -0.06 - 0.035 * (rows - 1)), frameon=False)
    if lipm is not None:
        n_top = int(np.asarray(ltop.values).sum())
        fig.text(0.5, -0.08 - 0.035 * rows,
                 f"{LIPM_LABEL}: {lipm.attrs.get('params_note', '')}; same gait and pushes "
                 "(the LIPM ignores the push height; its fall: capture point beyond "
                 "fall_distance of the soles)"
                 + (f"; {n_top} of {ltop.size} LIPM values are the top of its "
                    f"{'grid' if lipm.attrs.get('source') == 'grid' else 'bisection range'} "
                    f"({lipm.attrs['size_max']:g} {units}): at least that" if n_top else ""),
                 ha="center", va="top", fontsize=7.5, wrap=True)
    fig.tight_layout()
    return _save(fig, stem, formats)


def plot_outcome_polar(ds: xr.Dataset, stem, formats=FORMATS) -> list[Path]:
    """Outcome of a sweep of one push size over direction (angle: forward up, left to the
    left) x onset or phase (radius), one panel per value of a further dimension (e.g. the
    angular-momentum switch); the recovered count per panel in its title."""
    t = next((d for d in _TIMING_DIMS if d in ds.dims), None)
    if "direction" not in ds.dims or t is None:
        raise ValueError("an outcome polar map needs 'direction' and 'onset' or 'phase' dimensions")
    code = results.outcome(ds)
    facet = _facet_dim(code, ("direction", t), prefer=tuple(d for d in code.dims
                                                             if d not in ("direction", t)))
    code, note = _fixed_note(code, {"direction", t, facet})
    facets = [None] if facet is None else list(code[facet].values)
    n = len(facets)
    fig, axs = plt.subplots(1, n, figsize=(4.3 * n + 1.8, 4.6), subplot_kw={"projection": "polar"},
                            squeeze=False, layout="constrained")
    dirs = np.sort(ds["direction"].values.astype(float))
    step = np.min(np.diff(dirs), initial=360.0)
    th_e = np.deg2rad(np.append(dirs - step / 2, dirs[-1] + step / 2))
    tv = np.sort(ds[t].values.astype(float))
    r_e = np.arange(len(tv) + 1) + 1.0  # one ring per timing, earliest inside, a hole at the centre
    cmap, norm = _category_colors()
    for ax, fv in zip(axs[0], facets):
        sub = code if facet is None else code.sel({facet: fv})
        z = sub.sortby("direction").sortby(t).transpose(t, "direction").values
        ax.pcolormesh(th_e, r_e, z, cmap=cmap, norm=norm, shading="flat", edgecolors="white",
                      linewidth=0.6)
        _direction_axes(ax)
        ax.set_rgrids(r_e[:-1] + 0.5, [f"{v:g}" for v in tv], fontsize=7.5)
        ax.set_rlim(0, r_e[-1])
        ok = int((sub.values == 0).sum() + (sub.values == 1).sum())
        head = _fmt(facet, fv) if facet else ""
        ax.set_title(f"{head}\nrecovered {ok} of {int((sub.values >= 0).sum())}".strip(), pad=14)
    _category_legend(fig, code.values)
    sup = f"Outcome by push direction and {_label(ds, t)} (radius)"
    extra = ", ".join(x for x in (_context(ds), note) if x)
    fig.suptitle(sup + (f"\n{extra}" if extra else ""))
    return _save(fig, stem, formats)


# ---- planes (size x onset) ----------------------------------------------------------------

def _plane_dims(ds):
    """(x dim, y dim) for heat maps: y = push size, x = onset/phase or direction/param."""
    y = results.size_dim(ds)
    if y is None:
        return None
    for x in _TIMING_DIMS + ("direction",):
        if x in ds.dims and ds.sizes[x] > 1:
            return x, y
    # a heat map's x is numeric: names (support, strategy_set, push shape) are not
    others = [d for d in ds.dims if d != y and ds.sizes[d] > 2 and d not in ("support",)
              and (d not in ds.coords or ds[d].dtype.kind in "biuf")]
    return (others[0], y) if others else None


def _edges(v):
    v = np.asarray(v, float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _x_values(ds, x):
    """x coordinate (values, label with units) of a heat map."""
    return np.asarray(ds[x].values, float), _label(ds, x)


def _plane_figure(ds, field_fn, draw, stem, title, formats, cbar=None):
    dims = _plane_dims(ds)
    if dims is None:
        raise ValueError("a heat map needs a push size dimension and a second one")
    x, y = dims
    da = field_fn(ds)
    facet = _facet_dim(da, (x, y))
    da, note = _fixed_note(da, {x, y, facet})
    facets = [None] if facet is None else list(da[facet].values)
    n = len(facets)
    fig, axs = plt.subplots(1, n, figsize=(4.4 * n + 1.6, 3.9), squeeze=False,
                            sharey=True, layout="constrained")
    xv, xl = _x_values(ds, x)
    yv = np.asarray(ds[y].values, float)
    mappable = None
    for ax, fv in zip(axs[0], facets):
        sub = da if facet is None else da.sel({facet: fv})
        z = sub.transpose(y, x).values
        mappable = draw(ax, _edges(xv), _edges(yv), z)
        ax.set_xlabel(xl)
        ax.set_title(_fmt(facet, fv) if facet else "")
    axs[0][0].set_ylabel(_label(ds, y))
    fig.suptitle(title + (f"\n{note}" if note else ""))
    if cbar is not None:
        cbar(fig, axs, mappable)
    return _save(fig, stem, formats)


def plot_heatmaps(ds: xr.Dataset, out_dir, formats=FORMATS) -> list[Path]:
    """``heatmap_margin`` (capturability margin, cm, diverged blank) and
    ``heatmap_outcome`` over push size x onset (or direction)."""
    out_dir = Path(out_dir)

    def margin(d):
        return (d["margin"] * 100.0).where(~d["diverged"].astype(bool))

    # One colour scale for all panels, set by the rollouts that did not fall (a fall can
    # drive the margin to metres below zero, which would wash out the recoverable region;
    # those cells saturate).
    m_all = margin(ds).values
    m_ok = margin(ds).where(~ds["fell"].astype(bool)).values
    src = m_ok if np.isfinite(m_ok).sum() >= 3 else m_all
    lim = np.nanpercentile(np.abs(src), 95) if np.isfinite(src).any() else 1.0
    lim = max(float(lim), 1e-3)

    def draw_margin(ax, xe, ye, z):
        # A diverged cell has no margin: it shows the diverged colour, not the white of
        # margin 0 in the diverging colour map.
        ax.set_facecolor(DIVERGED_COLOR)
        return ax.pcolormesh(xe, ye, z, cmap="RdBu", vmin=-lim, vmax=lim, shading="flat")

    n_div = int(ds["diverged"].astype(bool).sum())

    def cbar_margin(fig, axs, m):
        cb = fig.colorbar(m, ax=axs[0].tolist(), fraction=0.04, pad=0.02, extend="both")
        cb.set_label("min. capturability margin (cm)\n< 0: not capturable")
        if n_div:
            fig.legend(handles=[Patch(color=DIVERGED_COLOR, label=f"diverged ({n_div}, excluded)")],
                       loc="lower right", fontsize=8)

    paths = _plane_figure(ds, margin, draw_margin, out_dir / "heatmap_margin",
                          "Capturability margin", formats, cbar_margin)

    cmap, norm = _category_colors()

    def draw_outcome(ax, xe, ye, z):
        return ax.pcolormesh(xe, ye, z, cmap=cmap, norm=norm, shading="flat")

    def legend(fig, axs, m):
        _category_legend(fig, results.outcome(ds).values)

    paths += _plane_figure(ds, results.outcome, draw_outcome, out_dir / "heatmap_outcome",
                           "Outcome", formats, legend)
    return paths


def plot_strategy_map(ds: xr.Dataset, stem, formats=FORMATS) -> list[Path]:
    """Which strategy each push needed (highest of the controller's order)."""
    cmap, norm = _category_colors(STRATEGY_COLORS)
    cat = results.strategy_used(ds)

    def draw(ax, xe, ye, z):
        return ax.pcolormesh(xe, ye, z, cmap=cmap, norm=norm, shading="flat")

    title = "strategy reached\n" + results.thresholds_note(ds, sep="\n")

    def legend(fig, axs, m):
        _category_legend(fig, cat.values, results.STRATEGY_CATEGORIES, STRATEGY_COLORS,
                         title=title)

    return _plane_figure(ds, results.strategy_used, draw, stem,
                         "Strategy the controller reached (the paper's order)", formats, legend)


# ---- 1-D along the push size --------------------------------------------------------------

def _line_slices(ds, size, max_curves=4):
    """Split ``ds`` into 1-D slices along ``size``: one curve dim (small) kept, others at
    their middle/first value."""
    curve = _curve_dim(ds["fell"], (size,), max_size=max_curves)
    keep = {size, curve}
    sel, notes = {}, []
    for d in ds.dims:
        if d in keep:
            continue
        i = _default_index(ds, d)
        sel[d] = i
        val = ds[d].values[i] if d in ds.coords else i
        notes.append(_fmt(d, val))
    sub = ds.isel(sel)
    curves = [None] if curve is None else list(sub[curve].values)
    return sub, curve, curves, ", ".join(notes)


def plot_regimes(ds: xr.Dataset, stem, formats=FORMATS) -> list[Path]:
    """Strategy quantities vs push size with the regime bands of the first curve: the
    paper's categories (:func:`capjax.results.strategy_used`: ZMP only / landing position
    / position + timing / + angular momentum / fall detected / fell, not detected)."""
    size = results.size_dim(ds)
    if size is None:
        raise ValueError("a regime plot needs an impulse or magnitude dimension")
    # categories from the whole sweep (its unpushed cells set the thresholds), as on the
    # strategy map, then sliced like the curves
    ds = ds.assign(_strategy_code=results.strategy_used(ds))
    sub, curve, curves, note = _line_slices(ds, size)
    x = np.asarray(sub[size].values, float)
    o = np.argsort(x)
    x = x[o]
    fig, axs = plt.subplots(4, 1, figsize=(7.0, 8.2), sharex=True)
    styles = ["-", "--", ":", "-."]
    for ci, cv in enumerate(curves):
        line = sub if curve is None else sub.sel({curve: cv})
        line = line.isel({size: o})
        bad = line["diverged"].values.astype(bool)
        g = lambda k, s=1.0: np.where(bad, np.nan, line[k].values * s)
        lab = "" if cv is None else f" ({_fmt(curve, cv)})"
        ls = styles[ci % 4]
        axs[0].plot(x, g("step_shift", 100), ls, color="C0", label="step shift" + lab)
        axs[1].plot(x, g("time_shortened", 1e3), ls, color="C1", label="shortened" + lab)
        axs[1].plot(x, g("time_extended", 1e3), ls, color="C2", label="extended" + lab)
        axs[2].plot(x, g("cmp_offset", 100), ls, color="C4", label="CMP offset" + lab)
        if "am_request" in line:  # (the request for balance; the offset has the return law)
            axs[2].plot(x, g("am_request", 100), ls, color="C5", label="AM request" + lab)
        axs[3].plot(x, g("margin", 100), ls, color="C3", label="margin" + lab)
        if ci == 0:
            cat = line["_strategy_code"].values
            _bands(axs, x, cat)
            band_codes = sorted(set(cat.tolist()) - {-1})
    axs[0].set_ylabel("step shift (cm)")
    axs[1].set_ylabel("step-time change (ms)")
    axs[2].set_ylabel("CMP offset (cm)" if "am_request" not in sub else "CMP offset,\nAM request (cm)")
    axs[3].set_ylabel("min. capturability\nmargin (cm)")
    axs[3].axhline(0, color="k", lw=0.8)
    lo = np.nanmin(sub["margin"].values * 100) if np.isfinite(sub["margin"].values).any() else -1
    hi = np.nanmax(np.where(sub["margin"].values < 5, sub["margin"].values, np.nan) * 100) \
        if np.isfinite(sub["margin"].values).any() else 1
    axs[3].set_ylim(max(lo, -30) - 1, hi + 1 if np.isfinite(hi) else 10)
    axs[3].set_xlabel(_label(ds, size))
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=8, framealpha=0.8)
    h = [Patch(color=STRATEGY_COLORS[i], alpha=0.45, label=results.STRATEGY_CATEGORIES[i])
         for i in band_codes]
    fig.legend(handles=h, loc="lower center", ncol=min(len(h), 3),
               bbox_to_anchor=(0.5, -0.08 - 0.025 * ((len(h) - 1) // 3)), frameon=False,
               title="strategy reached" + (f" ({_fmt(curve, curves[0])})" if curve else "")
               + "\n" + results.thresholds_note(ds))
    fig.suptitle("Strategies engaged vs push size" + (f"\n{note}" if note else ""))
    fig.tight_layout()
    return _save(fig, stem, formats)


def regime_boundaries(x, cat):
    """[(x_start, x_end, category)] runs of equal category along sorted ``x``."""
    runs = []
    e = _edges(x)
    s = 0
    for i in range(1, len(cat) + 1):
        if i == len(cat) or cat[i] != cat[s]:
            runs.append((e[s], e[i], int(cat[s])))
            s = i
    return runs


def _bands(axs, x, cat):
    """Shade the runs of equal combination code; mark and label the changes (labels
    thinned so they never overlap)."""
    runs = regime_boundaries(x, cat)
    for ax in axs:
        for a, b, c in runs:
            if c >= 0:
                ax.axvspan(a, b, color=STRATEGY_COLORS[c], alpha=0.45, lw=0)
        for a, b, c in runs[1:]:
            ax.axvline(a, color="k", lw=0.6, alpha=0.6)
    span = (x[-1] - x[0]) if len(x) > 1 else 1.0
    last = -np.inf
    for a, b, c in runs[1:]:
        if a - last < 0.06 * span:
            continue
        last = a
        axs[0].annotate(f"{a:.3g}", (a, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(0, 2), textcoords="offset points", ha="center",
                        va="bottom", fontsize=8)


def plot_fall_detection(ds: xr.Dataset, stem, formats=FORMATS) -> list[Path]:
    """Lead time of the detection before the fall (s), and detection/fall rates (%)
    among valid rollouts vs push size; all other dims pooled."""
    size = results.size_dim(ds)
    if size is None:
        raise ValueError("a fall-detection plot needs an impulse or magnitude dimension")
    x = np.asarray(ds[size].values, float)
    valid = ~ds["diverged"].astype(bool)
    both = ds["fell"].astype(bool) & ds["detected"].astype(bool) & valid
    lead = ds["lead_time"].where(both)
    others = [d for d in ds.dims if d != size]
    agg = results.aggregate(ds, others)
    fig, axs = plt.subplots(2, 1, figsize=(7.0, 6.0), sharex=True)
    lv = lead.transpose(size, ...).values.reshape(len(x), -1)
    jitter = (np.random.default_rng(0).uniform(-0.25, 0.25, lv.shape)
              * (np.ptp(x) / max(len(x), 2)))
    xs = x[:, None] + jitter
    m = np.isfinite(lv)
    axs[0].scatter(xs[m], lv[m], s=6, alpha=0.35, color="C3", label="detected falls")
    med = np.array([np.median(r[f]) if f.any() else np.nan for r, f in zip(lv, m)])
    mn = np.array([np.min(r[f]) if f.any() else np.nan for r, f in zip(lv, m)])
    axs[0].plot(x, med, "-", color="k", lw=1.5, label="median")
    axs[0].plot(x, mn, "--", color="k", lw=1, label="minimum")
    axs[0].set_ylabel("lead time before the fall (s)")
    axs[0].set_ylim(bottom=0)
    axs[0].legend(loc="lower left")
    axs[0].set_title("Fall detection lead time (t_fall - t_detect)")
    pct = lambda k: 100 * agg[k].values
    axs[1].plot(x, 100 - pct("recovery_rate"), "-", lw=5, alpha=0.35, color="C3", label="fell")
    axs[1].plot(x, pct("detection_rate"), "--s", ms=3, color="C0", label="fall detected")
    axs[1].plot(x, pct("false_alarm_rate"), "-^", ms=4, color="C1",
                label="detected among recovered pushes")
    axs[1].plot(x, pct("missed_fall_rate"), "-v", ms=4, color="C2",
                label="undetected among falls")
    axs[1].set_ylabel("share of rollouts (%)")
    axs[1].set_ylim(-3, 103)
    axs[1].set_xlabel(_label(ds, size))
    axs[1].legend(loc="center left", fontsize=8)
    nd = int(ds["diverged"].sum())
    axs[1].set_title("Detections and falls" + (f" ({nd} diverged excluded)" if nd else "")
                     + (f", pooled over {', '.join(others)}" if others else ""))
    for ax in axs:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, stem, formats)


# ---- everything ---------------------------------------------------------------------------

def plot_all(ds: xr.Dataset | None, out_dir, boundary: xr.Dataset | None = None,
             formats=FORMATS, lipm: xr.Dataset | None = None) -> list[Path]:
    """Every figure the data supports, into ``out_dir``; returns the written paths.
    ``region`` comes from ``boundary`` if given, else from the grid (needs direction and
    a push-size dimension). ``lipm``: the :func:`capjax.sweep.lipm_region` of a full-body
    study, drawn over the region (its ``source`` must be the region's: "boundary" or
    "grid"; ``capjax sweep``/``capjax plot`` compute it for full-body results)."""
    out_dir = Path(out_dir)
    paths: list[Path] = []
    title = None
    if boundary is not None and "direction" in boundary.dims:
        paths += plot_region(boundary, out_dir / "region", formats=formats,
                             lipm=_lipm_for(lipm, "boundary"))
    elif ds is not None and "direction" in ds.dims and results.size_dim(ds) and \
            ds.sizes["direction"] > 2:
        paths += plot_region(ds, out_dir / "region", title=title, formats=formats,
                             lipm=_lipm_for(lipm, "grid"))
    if ds is None:
        return paths
    size = results.size_dim(ds)
    if size is None:
        if "direction" in ds.dims and any(d in ds.dims for d in _TIMING_DIMS):
            paths += plot_outcome_polar(ds, out_dir / "outcome_polar", formats)
        return paths
    if _plane_dims(ds) is not None:
        paths += plot_heatmaps(ds, out_dir, formats)
        paths += plot_strategy_map(ds, out_dir / "strategy_map", formats)
    paths += plot_regimes(ds, out_dir / "regimes", formats)
    paths += plot_fall_detection(ds, out_dir / "fall_detection", formats)
    return paths


def _lipm_for(lipm, source):
    if lipm is not None and lipm.attrs.get("source") != source:
        raise ValueError(f"plot_all(lipm=...): the region comes from the {source}, the LIPM "
                         f"overlay from the {lipm.attrs.get('source')!r}: compute it with "
                         f"lipm_region(spec, source={source!r})")
    return lipm


def plot_tune(ds: xr.Dataset, stem, formats=FORMATS) -> list[Path]:
    """History of a :func:`capjax.tune.run_tune` Dataset: loss terms (cm) and the tuned
    parameters (their values, drawn within their boxes) against the iteration."""
    it = ds["iteration"].values
    from matplotlib.ticker import MaxNLocator
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4.4), constrained_layout=True)
    bnd = "boundary_mean" in ds
    worst = ("boundary_min", ":", "smallest training J*") if bnd else \
        ("margin_min", ":", "worst training margin")
    scale = 1.0 if bnd else 100.0
    for k, style, lab in (("loss", "-", "loss (cost - objective)"),
                          ("objective", "--", f"objective ({ds.attrs.get('objective', '')})"),
                          worst):
        a.plot(it, scale * ds[k].values, style, label=lab)
    a.axhline(0, color="0.6", lw=0.8)
    meth = ds.attrs.get("method", "adam")
    a.set_xlabel("generation (CMA-ES, best so far)" if meth == "cmaes" else "iteration")
    a.set_ylabel("N s" if bnd else "cm")
    a.set_title(f"{ds.attrs.get('title', 'tune')}: loss terms")
    fell = ds["n_fell"].values if "n_fell" in ds else np.zeros(len(it))
    if fell.any():
        a2 = a.twinx()
        a2.step(it, fell, where="post", color="C3", alpha=0.5, lw=1)
        a2.set_ylabel("training pushes that fell", color="C3")
        a2.tick_params(axis="y", colors="C3")
        a2.set_ylim(bottom=0)
        a2.yaxis.set_major_locator(MaxNLocator(integer=True))
    a.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=8)
    lo, hi = ds["low"].values, ds["high"].values
    units = ds["param_units"].values
    for j, name in enumerate(ds["param"].values):
        v = ds["value"].values[:, j]
        b.plot(it, (v - lo[j]) / (hi[j] - lo[j]), label=f"{name}: {v[0]:.3g} -> {v[-1]:.3g} "
               f"{units[j]} (box {lo[j]:g}-{hi[j]:g})")
    b.set_ylim(-0.05, 1.05)
    b.set_xlabel("iteration")
    b.set_ylabel("position in the box (0 = low, 1 = high)")
    b.set_title("tuned parameters")
    b.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), fontsize=8)
    return _save(fig, stem, formats)
