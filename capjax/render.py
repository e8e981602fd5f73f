"""Videos of single rollouts (``capjax render``): the robot, the push, and the controller.

Each frame has a caption (time, support phase and the strategies in use at that instant:
ZMP only / ZMP saturated / step position / step timing / angular momentum / fall mode) and
a top view of the ground plane: the soles, the capture point, the generated ZMP, the CMP,
the planned (nominal) and the modified landing position of the swing foot, and the push
as an arrow. For the full-body plant a 3-D view of the robot from MuJoCo's renderer sits
beside it, with the same markers and the push arrow drawn into the scene, when an OpenGL
context can be made headless (``MUJOCO_GL=egl`` on GPU machines, ``osmesa`` or ``egl``
with Mesa on a CPU); without one the video has the top view and a side view of the robot's
geoms drawn by matplotlib instead, so rendering works on any machine.

Videos are GIF (Pillow, always available) or MP4 (needs ``ffmpeg`` on the PATH).
Host-side only: the rollout itself is one jitted call with ``record_trajectory``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

# MuJoCo picks its OpenGL backend when it is first imported: headless EGL unless told
os.environ.setdefault("MUJOCO_GL", "egl")

from capjax.errors import ConfigError

#: caption strategy names, in the paper's order of engagement
STRATEGY_NAMES = ("ZMP", "ZMP saturated", "step position", "step timing", "angular momentum",
                  "fall mode")


# ---- the rollout ----------------------------------------------------------------------------

def trajectory(config, params, gait, push, announce: bool = False) -> dict:
    """Per-tick arrays (NumPy) of one rollout with ``record_trajectory`` on.

    ``config``: a spec's plant config (``spec.config``: a :class:`capjax.LipmConfig` or a
    :class:`capjax.sweep.MjxSweepConfig`), so that a replayed sweep cell runs the sweep's own
    rollout: the same ``[simulation]`` settings, solver, dtype and input casting.
    ``params``/``gait``: ControllerParams and GaitParams (scalar leaves); ``push``: a
    :class:`capjax.Push` of scalars. ``out["record"]`` is the rollout's record.
    ``announce``: print a line before the compile (with its usual length) and the compile
    and run times after (a full-body compile is otherwise minutes of silence).
    """
    import dataclasses
    import time

    import jax

    from capjax import sweep
    mjx = isinstance(config, sweep.MjxSweepConfig)
    if not mjx and not hasattr(config, "fall_distance"):  # (capjax.LipmConfig has it)
        raise ConfigError(f"config {config!r}: expected a spec's LipmConfig or MjxSweepConfig")
    # as sweep.Runner: built and run under the plant's precision (MJX: x64 off, else its
    # float32 constants meet float64 state), inputs cast to the plant's dtype
    dtype = np.dtype(config.dtype)
    cast = lambda t: jax.tree_util.tree_map(lambda x: np.asarray(x, dtype), t)
    say = (lambda m: print(m, flush=True)) if announce else (lambda m: None)
    t0 = time.perf_counter()
    say("compiling the rollout " + ("of the full-body closed loop (plant setup and compile "
                                    "30-120 s on a CPU; a cached executable is reused)"
                                    if mjx else "of the LIPM closed loop (a few seconds)")
        + " ...")
    with sweep._precision(config):
        if mjx:
            pl = sweep.mjx_plant(config.robot, config.solver)
            fn = pl.rollout_fn(dataclasses.replace(config.mjx, record_trajectory=True))
        else:
            import capjax as cj
            cfg = dataclasses.replace(config, record_trajectory=True)
            fn = lambda p, g, q: cj.simulate(p, g, q, cfg)
        args = (cast(params), cast(gait), cast(push))
        compiled = jax.jit(fn).lower(*args).compile()
        t1 = time.perf_counter()
        say(f"compiled in {t1 - t0:.1f} s; running the rollout ...")
        rec, traj = compiled(*args)
        traj, rec = jax.device_get((traj, rec))
        say(f"ran in {time.perf_counter() - t1:.1f} s")
    out = {k: np.asarray(v) for k, v in traj.items()}
    if "sole_pos" in out:  # full body
        out["feet"] = out["sole_pos"][..., :2]
        out["force"] = out["push_force"]
    out["record"] = {k: np.asarray(getattr(rec, k)) for k in rec.__dataclass_fields__}
    return out


def outcome(record: dict) -> str:
    """The record of one rollout in words: recovered or fell (at t s), and the detection."""
    fell = bool(record["fell"])
    if bool(record.get("unsettled", False)):
        s = (f"fell: still falling at the end (capture point "
             f"{100 * float(record['cp_outside']):.0f} cm outside the soles)")
    elif fell and "t_fall" in record and np.isfinite(float(record["t_fall"])):
        s = f"fell at {float(record['t_fall']):.2f} s"
    else:
        s = "fell" if fell else "recovered"
    if bool(record.get("detected", False)):
        s += f", fall detected at {float(record['t_detect']):.2f} s"
    if bool(record.get("fall_motion_completed", False)):
        s += ", fall motion completed (crouched in the fall posture)"
    return s


def strategies_in_use(traj: dict, i: int, tol: float = 1e-3) -> list[str]:
    """Names (:data:`STRATEGY_NAMES`) of what the controller does at tick ``i``."""
    if bool(traj["fall_mode"][i]):
        return ["fall mode"]
    out = []
    sat = np.linalg.norm(traj["zmp_raw"][i] - traj["zmp"][i]) > tol
    out.append("ZMP saturated" if sat else "ZMP")
    if np.linalg.norm(traj["target"][i] - traj["nominal"][i]) > tol:
        out.append("step position")
    if abs(float(traj["time_shift"][i])) > 1e-3:
        out.append("step timing")
    if np.linalg.norm(traj["dcmp"][i]) > tol:
        out.append("angular momentum")
    return out


def caption(traj: dict, i: int) -> str:
    t = float(traj["time"][i])
    if bool(traj["fall_mode"][i]):
        phase = "fall"
    elif bool(traj["in_ds"][i]):
        phase = "double support"
    else:
        phase = ("left" if int(traj["support"][i]) == 0 else "right") + " support"
    det = " | FALL DETECTED" if bool(traj["detected"][:i + 1].any()) else ""
    am = ""
    if "ang_mom" in traj:  # full body: measured centroidal AM and torque beside the command
        L, tm, tc = traj["ang_mom"][i], traj["tau_meas_f"][i], traj["tau_cmd_f"][i]
        am = (f"\nL = ({L[0]:+5.1f}, {L[1]:+5.1f}) N m s | torque x/y: measured "
              f"({tm[0]:+5.0f}, {tm[1]:+5.0f}) commanded ({tc[0]:+5.0f}, {tc[1]:+5.0f}) N m")
    return f"t = {t:5.2f} s | {phase} | {' + '.join(strategies_in_use(traj, i))}{det}{am}"


# ---- drawing ------------------------------------------------------------------------------

def _sole_rect(center, sole):
    """Corners of a sole rectangle (x forward) around a sole-site position."""
    front, rear, half_w = sole
    x, y = center
    return np.array([[x - rear, y - half_w], [x + front, y - half_w], [x + front, y + half_w],
                     [x - rear, y + half_w], [x - rear, y - half_w]])


def _top_view(ax, traj, i, sole, span):
    feet = traj["feet"][i]
    sup = int(traj["support"][i])
    in_ds = bool(traj["in_ds"][i])
    for k in range(2):
        r = _sole_rect(feet[k], sole)
        stance = in_ds or k == sup
        ax.fill(r[:, 0], r[:, 1], color="0.55" if stance else "0.85", zorder=1)
        ax.plot(r[:, 0], r[:, 1], color="0.3", lw=0.8, zorder=2)
    if not in_ds and not bool(traj["fall_mode"][i]):
        nom, tgt = traj["nominal"][i], traj["target"][i]
        rn, rt = _sole_rect(nom, sole), _sole_rect(tgt, sole)
        ax.plot(rn[:, 0], rn[:, 1], "--", color="C0", lw=1.0, label="planned step", zorder=3)
        ax.plot(rt[:, 0], rt[:, 1], "-", color="C2", lw=1.4, label="modified step", zorder=3)
    j0 = max(0, i - 200)
    ax.plot(traj["cp"][j0:i + 1, 0], traj["cp"][j0:i + 1, 1], color="C3", lw=0.8, alpha=0.5)
    ax.plot(*traj["cp"][i], "o", color="C3", ms=6, label="capture point", zorder=5)
    ax.plot(*traj["zmp"][i], "s", color="C1", ms=5, label="ZMP", zorder=5)
    ax.plot(*traj["cmp"][i], "x", color="C4", ms=7, mew=2, label="CMP", zorder=5)
    f = traj["force"][i]
    center = feet.mean(0)
    if np.linalg.norm(f) > 1e-6:
        d = f / np.linalg.norm(f) * 0.18
        ax.annotate("", xy=center + d, xytext=center, zorder=6,
                    arrowprops=dict(arrowstyle="-|>", color="red", lw=2.5))
        ax.text(*(center + d * 1.15), f"{np.linalg.norm(f):.0f} N", color="red", fontsize=8)
    ax.set_xlim(center[0] - span, center[0] + span)
    ax.set_ylim(center[1] - span, center[1] + span)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, forward)")
    ax.set_ylabel("y (m, left)")
    ax.legend(loc="lower left", fontsize=7, ncol=2, framealpha=0.8)
    ax.set_title("top view", fontsize=9)


def _side_view(ax, model, data_xpos, traj, i):
    """Geoms projected on the x-z plane (matplotlib fallback for the 3-D view)."""
    import mujoco
    from matplotlib.patches import Circle
    xpos, xmat = data_xpos
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == 0:
            continue
        p = xpos[g]
        R = xmat[g].reshape(3, 3)
        t = model.geom_type[g]
        s = model.geom_size[g]
        if t == mujoco.mjtGeom.mjGEOM_CAPSULE or t == mujoco.mjtGeom.mjGEOM_CYLINDER:
            a, b = p - R[:, 2] * s[1], p + R[:, 2] * s[1]
            ax.plot([a[0], b[0]], [a[2], b[2]], color="C0", lw=max(1.0, 400 * s[0]),
                    solid_capstyle="round", alpha=0.8)
        elif t == mujoco.mjtGeom.mjGEOM_BOX:
            c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * s
            w = p + c @ R.T
            ax.fill([w[:, 0].min(), w[:, 0].max(), w[:, 0].max(), w[:, 0].min()],
                    [w[:, 2].min(), w[:, 2].min(), w[:, 2].max(), w[:, 2].max()],
                    color="C0", alpha=0.5)
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE or t == mujoco.mjtGeom.mjGEOM_ELLIPSOID:
            ax.add_patch(Circle((p[0], p[2]), s[0], color="C0", alpha=0.7))
    cx = float(traj["feet"][i].mean(0)[0])
    ax.axhline(0, color="0.3", lw=1)
    ax.plot(traj["cp"][i][0], 0, "o", color="C3", ms=6)
    ax.plot(traj["zmp"][i][0], 0, "s", color="C1", ms=5)
    ax.set_xlim(cx - 0.8, cx + 0.8)
    ax.set_ylim(-0.05, 1.55)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title("side view (no OpenGL: matplotlib)", fontsize=9)


class _GLView:
    """MuJoCo's offscreen renderer with markers; ``None`` if no GL context can be made."""

    @staticmethod
    def make(model, width, height):
        if os.environ.get("CAPJAX_RENDER_GL", "1") == "0":
            return None
        import mujoco
        try:
            r = mujoco.Renderer(model, height, width)
        except Exception:  # noqa: BLE001 - no display/EGL/OSMesa: fall back to matplotlib
            return None
        # brighter than MuJoCo's default headlight: the robot's grey geoms on a dark floor
        model.vis.headlight.ambient[:] = 0.45
        model.vis.headlight.diffuse[:] = 0.6
        v = _GLView()
        v.r, v.model = r, model
        v.cam = mujoco.MjvCamera()
        v.cam.distance, v.cam.elevation, v.cam.azimuth = 3.2, -15.0, 135.0
        return v

    def frame(self, data, traj, i, com_z):
        import mujoco
        self.cam.lookat[:] = [*traj["feet"][i].mean(0), 0.55]
        self.r.update_scene(data, self.cam)
        scn = self.r.scene

        def sphere(pos, rgba, size=0.025):
            if scn.ngeom >= scn.maxgeom:
                return
            mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                                np.array([size, 0, 0]), np.asarray(pos, float), np.eye(3).ravel(),
                                np.asarray(rgba, np.float32))
            scn.ngeom += 1

        sphere([*traj["cp"][i], 0.005], [0.95, 0.1, 0.1, 1], 0.035)
        sphere([*traj["zmp"][i], 0.005], [1.0, 0.55, 0.0, 1], 0.028)
        if not bool(traj["in_ds"][i]):
            sphere([*traj["nominal"][i], 0.005], [0.2, 0.4, 0.9, 0.8], 0.03)
            sphere([*traj["target"][i], 0.005], [0.1, 0.7, 0.2, 1], 0.03)
        f = traj["force"][i]
        if np.linalg.norm(f) > 1e-6 and scn.ngeom < scn.maxgeom:
            a = np.array([*traj["feet"][i].mean(0) - f / np.linalg.norm(f) * 0.4, com_z + 0.2])
            b = a + np.array([*(f / np.linalg.norm(f) * 0.35), 0.0])
            g = scn.geoms[scn.ngeom]
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3),
                                np.eye(3).ravel(), np.array([1, 0, 0, 1], np.float32))
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, 0.02, a, b)
            scn.ngeom += 1
        return self.r.render()


def render_video(traj: dict, out: str | Path, *, robot: str | None = None, fps: int = 25,
                 max_frames: int | None = None, width: int = 480, height: int = 400,
                 gl: bool | None = None, progress: bool = False) -> Path:
    """Write the video of a :func:`trajectory` to ``out`` (.gif or .mp4); returns the path.

    ``robot``: the robot's name for the full-body views (None: top view only, e.g. for the
    LIPM plant). ``fps``: frames per second of simulated time shown in real time;
    ``max_frames`` caps the frame count (the rollout's start is kept). ``gl``: force the
    MuJoCo 3-D view on (error if impossible) or off; default: use it if it works.
    ``progress``: a line with the frame count, then a progress bar over the frames.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation

    out = Path(out)
    if out.suffix not in (".gif", ".mp4"):
        raise ConfigError(f"render output {out}: the suffix must be .gif or .mp4")
    if fps < 1:
        raise ConfigError(f"fps = {fps} must be >= 1")
    t = traj["time"]
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.005
    stride = max(1, int(round(1.0 / (fps * dt))))
    idx = np.arange(0, len(t), stride)
    if max_frames is not None:
        idx = idx[:max(1, int(max_frames))]
    model = data = view = None
    sole = (0.13, 0.09, 0.065)
    if robot is not None:
        import mujoco

        from capjax import robots
        rb = robots.load_robot(robot)
        model, data = rb.mj_model, mujoco.MjData(rb.mj_model)
        s = rb.sole
        sole = (float(s.front), float(s.rear), 0.5 * float(s.inner + s.outer))
        com_z = float(rb.model_com_height)
        if gl is not False:
            view = _GLView.make(model, width, height)
            if view is None and gl:
                raise ConfigError("no OpenGL context (set MUJOCO_GL=egl or osmesa, or pass "
                                  "gl=False for the matplotlib views)")
    three = robot is not None
    fig = plt.figure(figsize=(9.6 if three else 5.2, 4.6), dpi=100)
    if three:
        a3 = fig.add_axes([0.04, 0.11, 0.46, 0.77])
        atop = fig.add_axes([0.57, 0.12, 0.4, 0.74])
    else:
        a3 = None
        atop = fig.add_axes([0.14, 0.12, 0.8, 0.74])
    title = fig.text(0.5, 0.95, "", ha="center", va="center", fontsize=10, family="monospace")

    def draw(k):
        i = int(idx[k])
        atop.clear()
        _top_view(atop, traj, i, sole, 0.55)
        title.set_text(caption(traj, i))
        if three:
            import mujoco
            a3.clear()
            data.qpos[:] = traj["qpos"][i]
            mujoco.mj_kinematics(model, data)
            if view is not None:
                a3.imshow(view.frame(data, traj, i, com_z))
                a3.set_axis_off()
                a3.set_title("MuJoCo (push arrow red; CP red, ZMP orange, planned blue, "
                             "modified green)", fontsize=7)
            else:
                _side_view(a3, model, (data.geom_xpos, data.geom_xmat), traj, i)
        return []

    anim = animation.FuncAnimation(fig, draw, frames=len(idx), blit=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    else:
        if not animation.FFMpegWriter.isAvailable():
            plt.close(fig)
            raise ConfigError("MP4 needs ffmpeg on the PATH; write a .gif instead")
        writer = animation.FFMpegWriter(fps=fps, bitrate=2400)
    bar = None
    if progress:
        from tqdm import tqdm
        print(f"rendering {len(idx)} frames -> {out} ...", flush=True)
        bar = tqdm(total=len(idx), unit="frame", desc="render", dynamic_ncols=True)
    try:
        anim.save(out, writer=writer, dpi=fig.dpi,  # (not savefig.dpi: frames of the stated size)
                  progress_callback=(lambda i, n: bar.update(1)) if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    plt.close(fig)
    return out


# ---- a rollout or a sweep cell --------------------------------------------------------------

def cell_inputs(results_path: str | Path, selection: dict[str, str], overrides=None):
    """(spec, ControllerParams, Push) of one cell of a sweep's results.nc: ``selection``
    maps each dimension to a coordinate value (a grid value to float round-off, else an
    error naming the range and the nearest values; strings exact) or
    ``#k`` (index); unset dimensions of size 1 are taken, others are an error.
    ``overrides``: a function of the sweep's raw spec mapping to the one to replay (the
    command's ``--set``/``--params``)."""
    from capjax import results, sweep
    ds = results.load_results(results_path)
    if "spec" not in ds.attrs:
        raise ConfigError(f"{results_path} has no spec attribute: not a capjax sweep result")
    raw = sweep.read_spec(ds.attrs["spec"])
    spec = sweep.load_spec(overrides(raw) if overrides is not None else raw)
    grid = spec.grid() if ds.attrs.get("kind") != "boundary" else None
    if grid is None:
        raise ConfigError("render a cell of a sweep's results.nc (not boundary.nc)")
    index = []
    for d, size in zip(grid.dims, grid.shape):
        if d not in selection:
            if size == 1:
                index.append(0)
                continue
            raise ConfigError(f"--cell needs {d}=VALUE (or {d}=#INDEX): {d} has {size} values")
        v = selection[d]
        coord = ds[d].values
        if v.startswith("#"):
            try:
                k = int(v[1:])
            except ValueError:
                raise ConfigError(f"--cell {d}={v!r}: #INDEX takes an integer in "
                                  f"0..{size - 1}") from None
            if not 0 <= k < size:
                raise ConfigError(f"--cell {d}=#{k}: index must be in 0..{size - 1}")
        elif coord.dtype.kind in "fiu":
            k = _grid_index(d, v, coord.astype(float), ds[d].attrs.get("units", ""))
        else:
            hits = np.nonzero(coord.astype(str) == v)[0]
            if not len(hits):
                raise ConfigError(f"--cell {d}={v!r}: allowed values are {list(coord)}")
            k = int(hits[0])
        index.append(k)
    unknown = set(selection) - set(grid.dims)
    if unknown:
        raise ConfigError(f"--cell names unknown dimensions {sorted(unknown)}: the dimensions "
                          f"are {list(grid.dims)}")
    flat = int(np.ravel_multi_index(index, grid.shape)) if grid.shape else 0
    return (spec, *spec_cell(spec, flat))


def _grid_index(dim: str, text: str, coord: np.ndarray, units: str) -> int:
    """Index of the grid value ``text`` names on numeric dimension ``dim``: equal up to
    float round-off (a value typed from a printout), else an error naming the range and the
    nearest grid values (no silent snapping to another cell)."""
    u = f" {units}" if units and units != "1" else ""
    span = (f"{dim} has {len(coord)} value(s) from {coord.min():g} to {coord.max():g}{u}")
    try:
        x = float(text)
    except ValueError:
        raise ConfigError(f"--cell {dim}={text!r} is not a number: {span}") from None
    if not np.isfinite(x):
        raise ConfigError(f"--cell {dim}={text!r} is not a finite number: {span}")
    # round-off of a printed value (6 significant digits, as ``:g`` writes 1/6), and never
    # so loose that two grid values could match
    tol = 1e-6 * max(float(np.max(np.abs(coord))), 1.0)
    if len(coord) > 1:
        tol = min(tol, 1e-3 * float(np.min(np.diff(np.sort(coord)))))
    hits = np.nonzero(np.abs(coord - x) <= tol)[0]
    if len(hits):
        return int(hits[0])
    order = np.argsort(np.abs(coord - x), kind="stable")[:2]
    near = " or ".join(f"{coord[i]:.10g} (#{i})" for i in sorted(order, key=lambda i: coord[i]))
    where = "outside" if not coord.min() <= x <= coord.max() else "inside"
    raise ConfigError(f"--cell {dim}={x:g}{u} is not a grid value ({where} the grid: {span}); "
                      f"nearest: {near}")


def spec_cell(spec, cell: int):
    """(ControllerParams, Push) with scalar leaves of flat cell ``cell`` of ``spec``'s grid."""
    import jax
    params, push = spec.grid().inputs(np.array([cell]))
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[0], (params, push))
