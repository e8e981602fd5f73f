"""Command line: ``capjax sweep | boundary | tune | render | plot | spec | bench | robot``.

Examples::

    capjax sweep                                   # the default study -> results/default
    capjax sweep --plant lipm                      # the LIPM default -> results/default_lipm
    capjax sweep studies/forward_impulse.toml --out results/forward_impulse
    capjax boundary studies/ablation.toml --tol 0.25
    capjax plot results/default/results.nc --out figs
    capjax tune studies/tune_stride.toml           # stride limits by gradient -> results/tune_stride
    capjax render --impulse 16 --direction 90 --out push.gif   # watch one full-body rollout
    capjax render results/default/results.nc --cell direction=90 impulse=16
    capjax spec > my_study.toml                    # the default spec, to edit
    capjax spec --plant lipm > my_lipm_study.toml
    capjax bench                                   # every speed figure side by side
    capjax bench --plant lipm --batches 4096 65536
    capjax robot check path/to/mybot               # what a robot model has and lacks
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

EPILOG = """\
A sweep writes into --out: spec.toml (the spec, compared on resume), sweep.json and
chunks/ (finished chunks, each with the study's hash and the capjax build; an interrupted
sweep -- killed, or Ctrl-C, which stops after the chunk in flight with exit status 130 --
resumes from them when run again with the same spec and --out; another spec or capjax
build is refused, --force starts over; a damaged chunk is named and run again; one
process at a time), results.nc (xarray/netCDF: one dimension per axis), boundary.nc
(bisected largest recoverable push, if the spec has [boundary]) and the figures
(region, heatmap_margin, heatmap_outcome, strategy_map, regimes, fall_detection; PNG+PDF).
Spec format: see studies/README.md or `capjax spec`.

Default studies (no SPEC): `capjax sweep` runs the full-body default (plant "mjx":
CHIDORI's MJCF model in MJX, 2 ms physics step, walking on the spot; 16 push directions x
16 impulses (0-30 N s) of 0.1 s pushes at mid right single support, 4 s rollouts;
region.png from the grid) -> results/default, in under 2 minutes on a 2-core CPU, over
half of it building and compiling. `capjax sweep --plant lipm` runs the LIPM default (24
directions x 16 impulses x 2 support sides plus the bisected boundary of 3 strategy sets)
-> results/default_lipm, in about 15 s. `capjax spec [--plant P]` prints them. Of the
robots, "chidori" is the default; "jaxon" (its stabiliser settings in its spec's [loop]
table) walks, and survives about half of the paper's 500 N x 0.1 s pushes
(studies/jaxon_500n.toml)."""

PLANTS = ("mjx", "lipm")


def _add_plant_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", choices=PLANTS, default=None,
                   help="without SPEC: which embedded default study (mjx: full body, the "
                        "default; lipm: reduced-order LIPM); with SPEC: run SPEC on this "
                        "plant instead of its own")


def _add_override_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", action="append", default=[], metavar="PATH=VALUE", dest="sets",
                   help="set one spec field (repeatable), a dotted path and a TOML literal, "
                        "e.g. --set simulation.duration=6 --set "
                        "params.stride_limits.forward=0.35 --set push.support=left; applied "
                        "after --params, checked as the spec, recorded in spec.toml")
    p.add_argument("--params", type=Path, default=None, metavar="TUNED.toml",
                   help="merge the [params] table of this file (tuned.toml of `capjax "
                        "tune`) over the spec's [params]")


def _count(text: str) -> int:
    """An argparse type: an integer >= 0 (argparse names the option in its error)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v} must be >= 0")
    return v


def _add_lipm_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-lipm-overlay", action="store_true",
                   help="full-body results: do not run the LIPM with the same controller "
                        "parameters (seconds) to draw its region over region.png (written "
                        "to lipm_region.nc)")


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--chunk", type=int, default=None, metavar="N",
                   help="cells per compiled batch (default 1024 LIPM, 32 MJX; rounded up "
                        "to a multiple of the device count; on resume the stored size)")
    p.add_argument("--devices", type=int, default=None, metavar="N",
                   help="shard each batch over the first N devices (default: all; on a CPU "
                        "one host device per core)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--max-cells", type=int, default=None, metavar="N",
                   help="confirm a sweep or bisection of up to N cells (default limit 10^7 "
                        "LIPM, 10^5 MJX; a larger one is refused with its cell count, memory "
                        "and time estimate)")
    _add_host_options(p)


def _add_cache_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--compile-cache", default=None, metavar="DIR|off",
                   help="keep compiled executables in DIR between runs (default: env "
                        "CAPJAX_COMPILE_CACHE, else JAX_COMPILATION_CACHE_DIR, else "
                        "~/.cache/capjax/xla); 'off' compiles afresh")
    p.add_argument("--deterministic", action="store_true",
                   help="deterministic GPU ops: the same results bit for bit on every run, "
                        "at about twice the GPU run time (without it, chaotic cells near a "
                        "boundary can change outcome from run to run on a GPU; CPUs are "
                        "deterministic either way); env CAPJAX_DETERMINISTIC=1")


def _add_host_options(p: argparse.ArgumentParser) -> None:
    _add_cache_option(p)
    g = p.add_argument_group("several hosts (jax.distributed; run the same command on each)")
    g.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="address of process 0 (or 'auto' on SLURM/Open MPI); env "
                        "CAPJAX_COORDINATOR")
    g.add_argument("--num-processes", type=int, default=None, metavar="N",
                   help="number of hosts (processes); env CAPJAX_NUM_PROCESSES")
    g.add_argument("--process-id", type=int, default=None, metavar="I",
                   help="this host's index, 0..N-1 (0 writes the files); env CAPJAX_PROCESS_ID")


def build_parser() -> argparse.ArgumentParser:
    from capjax import bench
    ap = argparse.ArgumentParser(
        prog="capjax", description="Capturability-based biped push recovery (Kojio et al., "
        "IROS 2019) in JAX: batched push-recovery sweeps on the full-body MJX or the "
        "LIPM plant.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("sweep", help="run a sweep spec (default: the embedded default study)",
                       description="Run every cell of SPEC's [axes] (chunked, sharded, "
                       "resumable), then its [boundary] bisection, write results.nc, "
                       "boundary.nc and the figures into --out.", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", nargs="?", default=None, metavar="SPEC",
                   help="spec file (.toml, .yaml); default: the embedded default study "
                        "(full body on chidori: 16 directions x 16 impulses; with --plant "
                        "lipm the LIPM study: 24 directions x 16 impulses x 2 support sides "
                        "+ boundary of 3 strategy sets)")
    _add_plant_option(p)
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default: results/<spec name>, i.e. "
                        "results/default for the default study, results/default_lipm for "
                        "the LIPM one)")
    _add_run_options(p)
    p.add_argument("--max-chunks", type=_count, default=None, metavar="N",
                   help="stop after N chunks (exit status 3; run again to resume)")
    p.add_argument("--force", action="store_true",
                   help="discard what --out holds of an earlier sweep (spec.toml, sweep.json, "
                        "chunks, results.nc, boundary.nc) and start over; without it a "
                        "directory of another study or capjax build is refused")
    _add_override_options(p)
    p.add_argument("--no-boundary", action="store_true", help="skip the [boundary] bisection")
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    _add_lipm_option(p)

    p = sub.add_parser("boundary", help="bisect the largest recoverable push of SPEC's "
                       "[boundary]", description="Batched bisection of the largest "
                       "recoverable push impulse (or magnitude) for every cell of SPEC's "
                       "[boundary.axes]; writes boundary.nc and region.png/pdf.")
    p.add_argument("spec", nargs="?", default=None, metavar="SPEC",
                   help="spec file with a [boundary] table (default: the LIPM default "
                        "study)")
    _add_plant_option(p)
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default: results/<spec name>)")
    p.add_argument("--tol", type=float, default=None,
                   help="tolerance (N s or N), overrides boundary.tol")
    _add_override_options(p)
    _add_run_options(p)
    p.add_argument("--no-plots", action="store_true", help="write no figures")

    p = sub.add_parser("tune", help="tune controller parameters by gradient (optax)",
                       description="Minimise cost - softmin (or mean) of the capturability "
                       "margins of SPEC's training pushes ([axes]) over the parameters of its "
                       "[tune] table (Adam in box-normalised coordinates, projected into the "
                       "box). Writes tune.nc (the history), tuned.toml (the best parameters as "
                       "a [params] table) and tune.png/pdf into --out.",
                       epilog="Tune spec format: the module doc of capjax.tune, or "
                       "studies/tune_stride.toml (LIPM, reverse-mode gradients; plant 'mjx' "
                       "uses forward mode, one JVP per tuned parameter).",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("spec", metavar="SPEC", help="tune spec file (.toml, .yaml)")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="output directory (default: results/<spec name>)")
    p.add_argument("--steps", type=int, default=None, metavar="N",
                   help="optimiser steps (default: tune.steps of SPEC)")
    p.add_argument("--method", choices=("adam", "cmaes"), default=None,
                   help="adam (gradient) or cmaes (the gradient-free baseline, objective "
                        "'boundary' only; default: tune.method of SPEC)")
    p.add_argument("--budget", type=int, default=None, metavar="ROLLOUTS",
                   help="CMA-ES: stop at this many rollouts (default: tune.budget, else what "
                        "the Adam run of --steps costs)")
    _add_override_options(p)
    p.add_argument("--devices", type=int, default=None, metavar="N",
                   help="shard the training batch over the first N devices (default: all)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-plots", action="store_true", help="write no figures")
    _add_host_options(p)

    p = sub.add_parser("render", help="video (GIF/MP4) of one rollout or sweep cell",
                       description="Run one rollout with its trajectory recorded and write a "
                       "video: the robot (MuJoCo's renderer if an OpenGL context can be made "
                       "headless -- MUJOCO_GL=egl or osmesa -- else matplotlib views), the push "
                       "as an arrow, the capture point, ZMP, CMP, planned and modified "
                       "footsteps, and a caption with the time and the strategy in use.",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", nargs="?", type=Path, default=None, metavar="RESULTS.nc",
                   help="render a cell of this sweep result (with --cell); default: the push "
                        "given by the options below")
    p.add_argument("--cell", nargs="+", default=[], metavar="DIM=VALUE",
                   help="the cell: one DIM=VALUE (a grid value, to float round-off) or DIM=#INDEX per "
                        "dimension of RESULTS")
    p.add_argument("--plant", choices=PLANTS, default="mjx")
    p.add_argument("--robot", default="chidori")
    p.add_argument("--impulse", type=float, default=20.0, help="N s (default 20)")
    p.add_argument("--direction", type=float, default=0.0, help="deg, 0 forward, 90 left")
    p.add_argument("--phase", type=float, default=0.5, help="of the single support (0-1)")
    p.add_argument("--support", choices=["right", "left"], default="right")
    p.add_argument("--push-duration", type=float, default=0.1, help="s")
    p.add_argument("--height", type=float, default=1.0, help="push height above the soles (m)")
    p.add_argument("--duration", type=float, default=4.0, help="rollout length (s)")
    p.add_argument("--out", type=Path, default=Path("rollout.gif"),
                   help="video path: .gif, or .mp4 (H.264; needs pip install 'capjax[video]' "
                        "or ffmpeg on the PATH)")
    p.add_argument("--fps", type=int, default=25)
    p.add_argument("--max-frames", type=int, default=None, metavar="N")
    p.add_argument("--size", default="480x400", metavar="WxH", help="3-D view size in pixels")
    p.add_argument("--fall-mode", action="store_true",
                   help="act on a detected fall (stop walking, bend the knees); default: "
                        "detection recorded only, as in the default study")
    p.add_argument("--no-gl", action="store_true", help="matplotlib views only (no OpenGL)")
    p.add_argument("--no-video", action="store_true",
                   help="run the rollout and print its outcome only (no video)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar over the frames")
    _add_override_options(p)
    _add_cache_option(p)

    p = sub.add_parser("plot", help="figures of a results.nc (and boundary.nc beside it)",
                       description="Make every figure RESULTS supports (PNG and PDF). A "
                       "boundary.nc next to RESULTS is used for the region plot.")
    p.add_argument("results", type=Path, metavar="RESULTS.nc",
                   help="results.nc or boundary.nc of a sweep")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="directory for the figures (default: beside RESULTS)")
    p.add_argument("--boundary", type=Path, default=None, metavar="BOUNDARY.nc",
                   help="boundary results for the region plot (default: boundary.nc beside "
                        "RESULTS, if any)")
    _add_lipm_option(p)

    p = sub.add_parser("spec", help="print the default spec (or check and print SPEC)",
                       description="Print the embedded default spec, or load SPEC (checking "
                       "it) and print it, with --set/--params applied and checked. A TOML "
                       "spec keeps its comments and layout (a changed value keeps its "
                       "comment); a YAML spec is printed as normalised TOML. E.g. capjax "
                       "spec my_study.toml --set simulation.duration=6 > longer.toml")
    p.add_argument("spec", nargs="?", default=None, metavar="SPEC")
    p.add_argument("--plant", choices=PLANTS, default=None,
                   help="without SPEC: print the embedded default study of this plant "
                        "(default: mjx); with SPEC: print SPEC on this plant")
    _add_override_options(p)

    p = sub.add_parser("robot", help="bring your own robot: check an MJCF or robot "
                       "directory against what capjax needs",
                       description="Robot models. `capjax robot check PATH` reports each "
                       "requirement of robots/README.md (leg joints and their order, "
                       "<position> servos, sole contact spheres, sites, IMU sensors, "
                       "floor-touching geoms, postures, mass vs spec) as PASS, WARN or FAIL "
                       "with what to change; exit status 1 if any FAIL. Robots are found by "
                       "name in $CAPJAX_ROBOT_PATH (directories separated by "
                       f"'{os.pathsep}'), then among the robots shipped with capjax.")
    rsub = p.add_subparsers(dest="robot_command", metavar="ACTION", required=True)
    rp = rsub.add_parser("check", help="check a robot (name, directory, spec.toml or MJCF)",
                         description="Check PATH: a robot name, a robot directory holding "
                         "spec.toml, a spec.toml, or a bare MJCF (model-level checks only, "
                         "feet found as the lowest bodies on each side).")
    rp.add_argument("path", metavar="PATH", help="robot name, directory, spec.toml or MJCF")
    rsub.add_parser("list", help="the robots found by name, with their spec paths")
    rp = rsub.add_parser("convert", help="draft a capjax robot (MJCF + spec.toml) from a "
                         "mujoco_menagerie-style MJCF", description=(
                             "Write OUT/<name>.xml and OUT/spec.toml converted from MJCF: "
                             "geoms stop colliding, 4 sole spheres and a sole site per foot "
                             "(from the foot geoms' bounding box), fall spheres on the root "
                             "and torso, <position> servos on every hinge instead of the "
                             "actuators, an IMU site and sensors, a floor if missing; then "
                             "check the result. A first draft: review gains and postures "
                             "(robots/README.md)."))
    rp.add_argument("mjcf", type=Path, metavar="MJCF")
    rp.add_argument("--out", type=Path, required=True, metavar="DIR",
                    help="robot directory to write (its name is the robot's, unless --name)")
    rp.add_argument("--name", default=None, help="robot name (default: the name of --out)")
    rp.add_argument("--kp-per-kg", type=float, default=None, metavar="KP",
                    help="servo stiffness of the main leg joints per kg of robot mass "
                         "(Nm/rad/kg; default 150, as the shipped robots)")

    p = sub.add_parser("bench", help="steps per second on this device: bare MJX, closed "
                       "loop, C MuJoCo, LIPM, a timed sweep",
                       description=bench.__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    bench.add_arguments(p)
    return ap


def _load(spec_arg, plant=None, default_plant=None, args=None):
    from capjax import sweep
    if spec_arg is None:
        raw = sweep.read_spec(sweep.default_spec_text(plant or default_plant))
    else:
        raw = sweep.read_spec(spec_arg)
        if plant is not None and plant != raw.get("plant", "lipm"):
            raw = {**raw, "plant": plant}
    return sweep.load_spec(_overridden(raw, args))


def _overridden(raw, args):
    """``raw`` with ``--params FILE`` and each ``--set PATH=VALUE`` of ``args`` applied (the
    spec parser then checks them as any spec value)."""
    from capjax import sweep
    sets, pfile = getattr(args, "sets", None) or [], getattr(args, "params", None)
    if not sets and pfile is None:
        return raw
    params = sweep.read_params_file(pfile) if pfile is not None else None
    return sweep.apply_overrides(raw, sets, params)


def _out_dir(args, spec) -> Path:
    return args.out if args.out is not None else Path("results") / spec.name


def _same_spec(path: Path, spec, kind: str = "boundary"):
    """The results at ``path`` if they are of ``spec``'s study, ``kind`` and this capjax
    build (a rerun then keeps them), else None (absent, unreadable or stale: recompute)."""
    from capjax import results, sweep
    if not path.exists():
        return None
    try:
        old = results.load_results(path)
    except Exception:  # noqa: BLE001 -- unreadable: recompute
        return None
    a = old.attrs
    ok = (a.get("kind") == kind and a.get("spec") == spec.to_toml()
          and a.get("capjax_code") == sweep.build_info(spec.plant)["code"])
    return old if ok else None


def _lipm_overlay(spec, ds, bd, out: Path, say=print):
    """The LIPM's region for full-body ``spec`` (:func:`capjax.sweep.lipm_region`) with
    the source of the region plot (boundary.nc if it has directions, else the grid), kept
    in ``out``/lipm_region.nc (reused while of the same study and capjax build); None for a
    LIPM spec or when no region is drawn. A failure is a warning: the full-body figures
    still come."""
    from capjax import results, sweep
    from capjax.errors import CapjaxError
    if spec.plant != "mjx":
        return None  # (LIPM over LIPM says nothing)
    if bd is not None and "direction" in bd.dims:
        source = "boundary"
    elif ds is not None and "direction" in ds.dims and results.size_dim(ds) and \
            ds.sizes["direction"] > 2:
        source = "grid"
    else:
        return None
    path = out / "lipm_region.nc"
    if path.exists():
        try:
            old = results.load_results(path)
            a = old.attrs
            if (a.get("kind") == "lipm_region" and a.get("source") == source
                    and a.get("source_study") == sweep.study_hash(spec)
                    and a.get("capjax_code") == sweep.build_info("lipm")["code"]):
                return old
        except Exception:  # noqa: BLE001 -- unreadable: recompute
            pass
    say(f"LIPM overlay: the {source} of {spec.name!r} on the LIPM plant with the same "
        f"controller parameters -> {path}", flush=True)
    try:
        lipm = sweep.lipm_region(spec, source)
    except CapjaxError as e:
        _warning(f"no LIPM overlay on region.png ({e})")
        return None
    results.save_results(lipm, path)
    return lipm


def _timing_line(what, ds) -> str:
    a = ds.attrs
    rate = a.get("cells_per_s", float("nan"))
    unit = "rollouts/s" if "rollouts" in a else "cells/s"
    setup = a.get("setup_time_s", 0.0)
    setup = f"plant setup {setup:.2f} s, " if setup else ""
    fmt = ",.0f" if rate >= 100 else ".3g"
    over = f" (over {a['sessions']} runs)" if a.get("sessions", 1) > 1 else ""
    return (f"{what}: {setup}compile {a['compile_time_s']:.2f} s{_cache_note()}, run "
            f"{a['run_time_s']:.2f} s ({rate:{fmt}} {unit}) on {a['device']}{over}")


def _cache_note() -> str:
    import jax
    path = jax.config.jax_compilation_cache_dir
    if not path:
        return ""
    home = os.path.expanduser("~")
    return f" (cache {'~' + path[len(home):] if path.startswith(home + os.sep) else path})"


def _region_line(ds) -> str | None:
    """'largest recoverable impulse (N s) by direction: 0: 20, 45: 17.5, ...' if the
    region is one curve over direction."""
    from capjax import plot
    try:
        da = plot.region_data(ds)
    except (ValueError, KeyError):
        return None
    da = da.squeeze(drop=True)
    if da.dims != ("direction",):
        return None
    da = da.sortby("direction")
    vals = ", ".join(f"{d:g}: {v:.3g}" for d, v in zip(da["direction"].values, da.values))
    return (f"largest recoverable {da.name.removeprefix('max_')} "
            f"({da.attrs.get('units', '')}) by direction (deg): {vals}")


def _shared_chunk(args, spec):
    """Chunk size of the sweep: ``--chunk``, or, when the boundary's batch is smaller than
    the sweep's but not tiny, the boundary's, so both share one compilation (LIPM; an MJX
    batch smaller than 32 runs fewer rollouts per second, so there the bisection reuses
    the sweep's executable instead, see :func:`_reuse_sweep_chunk`)."""
    if args.chunk is not None or spec.boundary is None or args.no_boundary \
            or spec.plant == "mjx":
        return args.chunk
    if (Path(_out_dir(args, spec)) / "sweep.json").exists():
        return None  # resume: the stored size
    import jax

    from capjax import sweep
    ndev = args.devices or len(jax.devices())
    c_sweep = sweep.effective_chunk(spec.grid().n_cells, None, ndev, spec.plant)
    c_bound = sweep.effective_chunk(spec.boundary_grid().n_cells, None, ndev, spec.plant)
    return c_bound if 128 <= c_bound < c_sweep else None


#: A compilation costs about as much as this many rollouts (CPU): LIPM a few seconds,
#: MJX about a minute (~4 s-rollouts at ~10 rollout-seconds/s on 2 cores).
COMPILE_COST_ROLLOUTS = {"lipm": 15000, "mjx": 150}


def _reuse_sweep_chunk(args, spec, sweep_chunk: int) -> bool:
    """Whether the bisection should run on the sweep's executable (same LipmConfig and
    chunk, padded) rather than compile its own: compares padded rollouts (run time is
    about proportional to the batch) plus one compilation."""
    import jax

    from capjax import sweep
    ndev = args.devices or len(jax.devices())
    n = spec.boundary_grid().n_cells
    iters = spec.boundary.n_iter + 2
    own = sweep.effective_chunk(n, args.chunk, ndev, spec.plant)
    cost_own = iters * -(-n // own) * own + COMPILE_COST_ROLLOUTS[spec.plant]
    cost_reuse = iters * -(-n // sweep_chunk) * sweep_chunk
    return cost_reuse <= cost_own


def cmd_sweep(args) -> int:
    import contextlib

    from capjax import parallel, sweep
    spec = _load(args.spec, args.plant, args=args)
    out = _out_dir(args, spec)
    # one writer per out dir for the whole command (chunks, results, boundary, figures)
    with sweep.out_dir_lock(out) if parallel.is_writer() else contextlib.nullcontext():
        return _sweep(args, spec, out)


def _sweep(args, spec, out) -> int:
    import time

    from capjax import parallel, plot, results, sweep
    t0 = time.perf_counter()
    writer = parallel.is_writer()  # several hosts: process 0 writes and reports
    multi = parallel.process_count() > 1
    say = print if writer else (lambda *a, **k: None)
    progress = not args.no_progress and writer
    ds = bd = None
    written = []
    if spec.boundary is not None and not args.no_boundary:  # refuse before the sweep runs
        n_iter = spec.boundary.n_iter + 2
        sweep.check_size(spec, spec.boundary_grid(), f"boundary {spec.name!r}",
                         rollouts=spec.boundary_grid().n_cells * n_iter,
                         max_cells=args.max_cells, devices=args.devices)
    if spec.axes:
        n = spec.grid().n_cells
        say(f"sweep {spec.name!r} ({spec.plant} plant, {spec.robot}): {n} cells "
            f"({' x '.join(map(str, spec.grid().shape))} over {', '.join(spec.grid().dims)}"
            f"), {spec.config.duration:g} s rollouts at dt {spec.config.dt:g} s -> {out}"
            + (f" on {parallel.process_count()} hosts" if multi else ""), flush=True)
        ds = sweep.run_sweep(spec, out, chunk=args.chunk if multi else _shared_chunk(args, spec),
                             devices=args.devices, max_chunks=args.max_chunks,
                             progress=progress, force=args.force, max_cells=args.max_cells)
        if writer:
            rpath = out / "results.nc"
            kept = _same_spec(rpath, spec, "sweep") if ds.attrs["cells_run"] == 0 else None
            if kept is not None:  # nothing ran: keep the file and its provenance as they are
                ds = kept
                say(f"sweep: {rpath} is up to date (every chunk was done)")
            else:
                written.append(results.save_results(ds, rpath))
            say(_timing_line("sweep", ds), flush=True)
            nd = ds.attrs["n_diverged"]
            if nd:
                say(f"warning: {nd} rollout(s) diverged (marked, excluded from aggregates)")
    elif writer:
        if args.force:
            sweep._discard(out)
        sweep._atomic_write(out / "spec.toml", lambda f: f.write(spec.to_toml()), "w")
    if spec.boundary is not None and not args.no_boundary:
        bpath = out / "boundary.nc"
        kept = _same_spec(bpath, spec) if writer else None
        fresh = bool(parallel.broadcast(np.asarray(kept is not None)))
        if fresh:
            bd = kept
            say(f"boundary: {bpath} is up to date")
        else:
            n = spec.boundary_grid().n_cells
            say(f"boundary: bisecting {spec.boundary.over} in [{spec.boundary.low:g}, "
                f"{spec.boundary.high:g}] {spec.boundary.units} to {spec.boundary.tol:g} for "
                f"{n} cells ({spec.boundary.n_iter + 2} batched iterations)", flush=True)
            reuse = not multi and ds is not None and _reuse_sweep_chunk(args, spec, ds.attrs["chunk"])
            bd = sweep.run_boundary(spec, chunk=ds.attrs["chunk"] if reuse else args.chunk,
                                    devices=args.devices, progress=progress,
                                    exact_chunk=reuse, max_cells=args.max_cells)
            if writer:
                written.append(results.save_results(bd, bpath))
            say(_timing_line("boundary", bd), flush=True)
    if not writer:
        return 0
    if not args.no_plots:
        lipm = None if args.no_lipm_overlay else _lipm_overlay(spec, ds, bd, out, say)
        if lipm is not None:
            written.append(out / "lipm_region.nc")
        written += plot.plot_all(ds, out, boundary=bd, lipm=lipm)
    src = bd if bd is not None else ds
    line = _region_line(src) if src is not None else None
    if line:
        print(line)
    _report(out, written)
    print(f"total {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_boundary(args) -> int:
    from capjax import sweep
    spec = _load(args.spec, args.plant, default_plant="lipm", args=args)
    if spec.boundary is None:
        from capjax.errors import ConfigError
        raise ConfigError(f"spec {spec.name!r} has no [boundary] table")
    if args.tol is not None:
        raw = dict(spec.raw)
        raw["boundary"] = {**raw["boundary"], "tol": float(args.tol)}
        spec = sweep.load_spec(raw)
    out = _out_dir(args, spec)
    with sweep.out_dir_lock(out):  # (a file, unwritable or in use: refused before compiling)
        sweep._check_writable(out)
        return _boundary(args, spec, out)


def _boundary(args, spec, out) -> int:
    from capjax import plot, results, sweep
    bd = sweep.run_boundary(spec, chunk=args.chunk, devices=args.devices,
                            progress=not args.no_progress, max_cells=args.max_cells)
    written = [results.save_results(bd, out / "boundary.nc")]
    print(_timing_line("boundary", bd))
    var = bd[f"max_{spec.boundary.over}"]
    print(f"largest recoverable {spec.boundary.over} ({spec.boundary.units}): min "
          f"{float(var.min()):.3g}, median {float(var.median()):.3g}, max {float(var.max()):.3g}"
          f" (tolerance {spec.boundary.tol:g})")
    if not args.no_plots and "direction" in bd.dims:
        written += plot.plot_region(bd, out / "region")
    _report(out, written)
    return 0


def cmd_tune(args) -> int:
    from capjax import plot, results, tune
    from capjax import sweep
    spec = tune.load_tune_spec(_overridden(sweep.read_spec(args.spec), args))
    out = args.out if args.out is not None else Path("results") / spec.name
    out.mkdir(parents=True, exist_ok=True)
    n = (tune.boundary_cells(spec) if spec.objective == "boundary"
         else spec.sweep.grid().n_cells)
    steps = spec.steps if args.steps is None else args.steps
    names = ", ".join(t.path for t in spec.params)
    from capjax import parallel
    if parallel.is_writer():
        print(f"tune {spec.name!r} ({spec.sweep.plant} plant, {spec.sweep.robot}): {names} over "
              f"{n} training pushes, {steps} steps -> {out}", flush=True)
    ds = tune.run_tune(spec, steps=args.steps, devices=args.devices,
                       progress=not args.no_progress and parallel.is_writer(),
                       method=args.method, budget=args.budget)
    if not parallel.is_writer():  # several hosts: process 0 writes and reports
        return 0
    (out / "spec.toml").write_text(spec.to_toml())
    written = [results.save_results(ds, out / "tune.nc")]
    best = tune.best_params(ds)
    p = out / "tuned.toml"
    p.write_text(tune.params_toml(best))
    written.append(p)
    if not args.no_plots:
        written += plot.plot_tune(ds, out / "tune")
    a = ds.attrs
    how = ("CMA-ES, no gradient" if a.get("method") == "cmaes"
           else f"{a['gradient_mode']}-mode gradients")
    print(f"tune: compile {a['compile_time_s']:.1f} s, run {a['run_time_s']:.1f} s on "
          f"{a['device']} ({how}; {int(ds['rollouts'].values[-1])} rollouts)")
    i = int(np.nanargmin(ds["loss"].values))
    for k, v in best.items():
        print(f"  {k}: {float(ds['value'].values[0, list(best).index(k)]):.4g} -> {v:.4g} "
              f"{tune.sw.param_units(k)}")
    if "boundary_mean" in ds:
        print(f"  recoverable impulse J* of the {a['n_pushes']} training cells: mean "
              f"{float(ds['boundary_mean'][0]):.2f} -> {float(ds['boundary_mean'][i]):.2f} N s, "
              f"smallest {float(ds['boundary_min'][0]):.2f} -> {float(ds['boundary_min'][i]):.2f} N s")
    else:
        print(f"  worst training margin {float(ds['margin_min'][0]):.3f} -> "
              f"{float(ds['margin_min'][i]):.3f} m; falls {int(ds['n_fell'][0])} -> "
              f"{int(ds['n_fell'][i])} of {a['n_pushes']}")
    if int(ds["skipped"].sum()):
        print(f"warning: {int(ds['skipped'].sum())} step(s) skipped (non-finite gradient)")
    _report(out, written)
    return 0


def cmd_render(args) -> int:
    from capjax import render, sweep
    from capjax.errors import ConfigError
    if args.results is not None:
        sel = {}
        for c in args.cell:
            if "=" not in c:
                raise ConfigError(f"--cell {c!r}: write DIM=VALUE")
            k, v = c.split("=", 1)
            sel[k] = v
        # the sweep's own spec (its [simulation], [params], [gait], [push], plant, robot):
        # the replay is the sweep's rollout of that cell
        spec, params, push = render.cell_inputs(args.results, sel,
                                                 overrides=lambda raw: _overridden(raw, args))
    else:
        if args.cell:
            raise ConfigError("--cell needs a RESULTS.nc")
        raw = {"name": "render", "robot": args.robot, "plant": args.plant,
               "simulation": {"duration": args.duration},
               "push": {"duration": args.push_duration, "height": args.height,
                        "direction": args.direction, "phase": args.phase,
                        "support": args.support, "step": 0},
               "axes": {"impulse": {"values": [args.impulse]}}}
        raw["params"] = {"strategies": {"fall_mode": 1.0 if args.fall_mode else 0.0}}
        spec = sweep.load_spec(_overridden(raw, args))
        spec.grid().validate()
        params, push = render.spec_cell(spec, 0)
    plant, robot, duration = spec.plant, spec.robot, spec.config.duration
    try:
        w, h = (int(x) for x in args.size.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--size {args.size!r}: write WIDTHxHEIGHT, e.g. 480x400") from None
    if not args.no_video:  # a format or place that cannot be written: said before the compile
        render.check_video_output(args.out)
        if args.fps < 1:
            raise ConfigError(f"--fps {args.fps}: fps = {args.fps} must be >= 1")
    from capjax.params import as_pushes
    shown = "; ".join(f"{float(q.magnitude):.0f} N x {float(q.duration):g} s at "
                      f"{np.rad2deg(float(q.direction)):.0f} deg, onset {float(q.onset):.2f} s"
                      for q in as_pushes(push))
    print(f"render: {plant} rollout of {robot}, {duration:g} s, push {shown}", flush=True)
    traj = render.trajectory(spec.config, params, spec.gait, push, announce=True)
    rec = traj["record"]
    print(f"outcome: {render.outcome(rec)} (margin {float(rec['margin']):.4g} m, "
          f"{int(rec['n_steps'])} steps)", flush=True)
    if args.no_video:
        return 0
    out = render.render_video(traj, args.out, robot=robot if plant == "mjx" else None,
                              fps=args.fps, max_frames=args.max_frames, width=w, height=h,
                              gl=False if args.no_gl else None,
                              progress=not args.no_progress)
    print(f"wrote {out}")
    return 0


def cmd_plot(args) -> int:
    from capjax import plot, results
    from capjax.errors import ConfigError, ResultsFileError
    ds = results.check_result(results.load_results(args.results), args.results)
    out = args.out if args.out is not None else args.results.parent
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is an existing file: pass a directory for the figures")
    if ds.attrs.get("kind") == "boundary":
        if args.boundary is not None:
            raise ConfigError(f"--boundary: {args.results} is itself a boundary result")
        lipm = _plot_lipm(args, ds, None, ds, out)
        written = plot.plot_all(None, out, boundary=ds, lipm=lipm)
    else:
        bd = None
        bpath = args.boundary or args.results.parent / "boundary.nc"
        if args.boundary is not None and not bpath.exists():
            raise ConfigError(f"--boundary {bpath}: no such file")
        if bpath.exists():
            bd = results.check_result(results.load_results(bpath), bpath, "boundary")
            diff = results.same_closed_loop(ds, bd)
            if diff and args.boundary is not None:
                raise ResultsFileError(
                    f"--boundary {bpath} is of another study than {args.results} (they "
                    f"differ in {', '.join(diff)}): pass the boundary.nc of the same sweep")
            if diff:
                _warning(f"{bpath} is of another study than {args.results} (they differ in "
                         f"{', '.join(diff)}): not drawn; the region comes from the grid")
                bd = None
        lipm = _plot_lipm(args, ds, ds, bd, out)
        written = plot.plot_all(ds, out, boundary=bd, lipm=lipm)
    if written and lipm is not None:
        written.insert(0, out / "lipm_region.nc")
    if not written:
        raise ResultsFileError(
            f"no figure applies to {args.results} (dims {', '.join(ds.dims) or 'none'}): the "
            f"figures need a direction axis or a push-size axis (impulse or magnitude)")
    _report(out, written)
    return 0


def _plot_lipm(args, src, ds, bd, out: Path):
    """`capjax plot`'s LIPM overlay (:func:`_lipm_overlay`) of full-body results."""
    from capjax import sweep
    from capjax.errors import CapjaxError
    if args.no_lipm_overlay or src.attrs.get("plant") != "mjx":
        return None
    try:
        spec = sweep.load_spec(src.attrs["spec"])
    except CapjaxError as e:  # (e.g. the robot of another machine's results)
        _warning(f"no LIPM overlay on region.png: the results' spec does not load here ({e})")
        return None
    out.mkdir(parents=True, exist_ok=True)
    lipm = _lipm_overlay(spec, ds, bd, out)
    return lipm


def _warning(msg: str) -> None:
    print(f"capjax: warning: {msg}", file=sys.stderr, flush=True)


def cmd_spec(args) -> int:
    from capjax import sweep
    if args.spec is None:
        text = sweep.default_spec_text(args.plant)
    elif Path(args.spec).suffix in (".yaml", ".yml"):
        text = None
    else:
        text = Path(args.spec).read_text() if Path(args.spec).is_file() else None
    spec = _load(args.spec, args.plant, args=args)  # every check, before anything is printed
    if text is None:  # YAML (or a missing file, which _load has reported)
        sys.stdout.write(spec.to_toml())
        return 0
    if args.spec is None and not args.sets and args.params is None:
        sys.stdout.write(text)  # the embedded file, byte for byte
        return 0
    pfile = sweep.read_params_file(args.params) if args.params is not None else None
    # what _load changed beyond --set/--params: the plant, and a robot path made absolute
    # (relative to SPEC's directory, which the printed spec may not stay in)
    top = {k: spec.raw[k] for k in ("plant", "robot")
           if k in spec.raw and spec.raw[k] != sweep.apply_overrides(
               sweep.read_spec(text), args.sets, pfile).get(k)}
    sys.stdout.write(sweep.edit_spec_text(text, args.sets, pfile, top))
    return 0


def cmd_robot(args) -> int:
    from capjax import robots
    if args.robot_command == "list":
        print("search path (CAPJAX_ROBOT_PATH, then the packaged robots): "
              + os.pathsep.join(str(d) for d in robots.robot_search_path()))
        for n in robots.available_robots():
            print(f"  {n}: {robots.resolve_robot(n)}")
        return 0
    if args.robot_command == "convert":
        kw = {} if args.kp_per_kg is None else {"kp_per_kg": args.kp_per_kg}
        spec = robots.convert_robot(args.mjcf, args.out, name=args.name, **kw)
        import tomllib
        print(f"wrote {spec.parent / tomllib.loads(spec.read_text())['mjcf']} and "
              f"{spec}; the check of the result:")
        args.path = spec.parent
    items = robots.check_robot(args.path)
    print(robots.format_check(items))
    return 0 if all(i.ok for i in items) else 1


def _report(out: Path, written) -> None:
    print(f"wrote into {out}/:")
    for p in written:
        print(f"  {p}")


def main(argv=None) -> int:
    """Entry point of the ``capjax`` command; returns the exit status (0 done, 2 an error
    named on stderr, 3 stopped by --max-chunks, 130 Ctrl-C)."""
    command = None
    try:
        from capjax import parallel, settings
        # the same settings as `import capjax` (every CPU core a device, before JAX starts
        # its backends; the compile cache below, once --compile-cache is known)
        settings.configure_defaults()
        args = build_parser().parse_args(argv)
        command = args.command
        # several hosts (a no-op without --coordinator or CAPJAX_COORDINATOR)
        parallel.initialize_distributed(getattr(args, "coordinator", None),
                                        getattr(args, "num_processes", None),
                                        getattr(args, "process_id", None))
        import warnings

        from capjax.errors import CapjaxError, CapjaxWarning
        from capjax.sweep import SweepInterrupted
        with warnings.catch_warnings():
            warnings.simplefilter("always", CapjaxWarning)
            _show = warnings.showwarning

            def show(message, category, *a, **k):
                if issubclass(category, CapjaxWarning):
                    _warning(str(message))
                else:
                    _show(message, category, *a, **k)

            warnings.showwarning = show
            try:
                if getattr(args, "deterministic", False):  # (before JAX starts its backends)
                    settings.configure(deterministic=True)
                if hasattr(args, "compile_cache"):  # the commands that compile
                    settings.configure(compile_cache=True if args.compile_cache is None
                                       else args.compile_cache, _name="--compile-cache")
                if args.command == "bench":
                    from capjax import bench
                    bench.run(args)
                    return 0
                return {"sweep": cmd_sweep, "boundary": cmd_boundary, "tune": cmd_tune,
                        "render": cmd_render, "plot": cmd_plot, "robot": cmd_robot,
                        "spec": cmd_spec}[args.command](args)
            except SweepInterrupted as e:
                print(f"capjax: {e}", file=sys.stderr)
                return 3
            except (CapjaxError, FileNotFoundError) as e:
                print(f"capjax: error: {e}", file=sys.stderr)
                return 2
            except OSError as e:  # a file that cannot be written (disk full, permissions)
                print(f"capjax: error: {e}", file=sys.stderr)
                return 2
    except KeyboardInterrupt:
        from capjax import _sigint
        _sigint.handled()
        if command == "sweep":
            print("capjax: interrupted; finished chunks are on disk: run the same command "
                  "again to resume", file=sys.stderr)
        else:
            print("capjax: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
