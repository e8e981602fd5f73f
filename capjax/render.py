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

The push arrow is drawn on every frame whose time window overlaps the push (a 0.1 s push
spans only 2-3 frames at 25 fps), then kept, faded, for :data:`PUSH_HOLD` s so that it can
be seen; the legend says so. The caption says FELL from the record's ``t_fall`` on.

Videos are GIF (Pillow, always available; :data:`GIF_COLOURS` colours a frame: about 2 MB
for a 4 s rollout) or MP4 (H.264 through the ffmpeg of ``imageio-ffmpeg``, installed by
``pip install 'capjax[video]'``, or an ``ffmpeg`` on the PATH). :func:`check_video_output`
says whether a path can be written before anything is computed. Host-side only: the
rollout itself is one jitted call with ``record_trajectory``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

# MuJoCo picks its OpenGL backend when it is first imported: headless EGL unless told
os.environ.setdefault("MUJOCO_GL", "egl")

from capjax.errors import ConfigError

#: caption strategy names, in the paper's order of engagement
STRATEGY_NAMES = ("ZMP", "ZMP saturated", "step position", "step timing", "angular momentum",
                  "fall mode")

#: seconds the push arrow stays (faded) after the push has ended: at 25 fps a 0.1 s push
#: would otherwise be on screen for 2-3 frames
PUSH_HOLD = 0.3
#: colours of each GIF frame's palette (octree, no dithering): about 20 kB a 960 x 460 frame
#: with the MuJoCo view, 2 MB for a 4 s rollout at 25 fps; the median-cut palette spent its
#: colours on the floor's shades and turned the markers grey, and dithering noise defeats
#: the GIF's compression of the flat plot areas
GIF_COLOURS = 128
#: the push arrow's colour (RGB, 0-255), used nowhere else in a frame
PUSH_RGB = (230, 0, 0)
#: video formats by suffix
VIDEO_FORMATS = {".gif": "GIF (Pillow)",
                 ".mp4": "MP4 (H.264 through ffmpeg: imageio-ffmpeg's or the PATH's)"}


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
    from capjax.params import first_push
    # (m above the soles: the side view's arrow, at the first push's height)
    out["push_height"] = float(first_push(push).height)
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
    fell = _fell_caption(traj, i)
    return (f"t = {t:5.2f} s | {phase} | {' + '.join(strategies_in_use(traj, i))}{det}"
            f"{fell}{am}")


def _fell_caption(traj: dict, i: int) -> str:
    """' | FELL at t s' from the record's t_fall on; a rollout that fell without a fall time
    (full body: ended unsettled, still falling) says so over its last second."""
    rec = traj.get("record")
    if rec is None or not bool(rec.get("fell", False)):
        return ""
    t, t_fall = float(traj["time"][i]), float(rec.get("t_fall", np.nan))
    if np.isfinite(t_fall):
        return f" | FELL at {t_fall:.2f} s" if t >= t_fall - 1e-9 else ""
    return " | FELL (still falling at the end)" if t >= float(traj["time"][-1]) - 1.0 else ""


def frame_ticks(traj: dict, fps: int, max_frames: int | None = None):
    """(ticks, stride): the trajectory tick shown by each frame (one per ``1/fps`` s of
    simulated time, the rollout's start kept under ``max_frames``) and the ticks per frame."""
    if fps < 1:
        raise ConfigError(f"fps = {fps} must be >= 1")
    t = traj["time"]
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.005
    stride = max(1, int(round(1.0 / (fps * dt))))
    idx = np.arange(0, len(t), stride)
    if max_frames is not None:
        idx = idx[:max(1, int(max_frames))]
    return idx, stride


def push_frames(traj: dict, idx, stride: int, hold: float = PUSH_HOLD):
    """(force, state) per frame: the push to draw (N, x/y) and 1 if the push acts within the
    frame's window of ticks ``[idx[k], idx[k] + stride)`` (its largest force there, so that a
    push shorter than a frame is drawn), 2 for the frames up to ``hold`` s after the push
    ended (its peak force, drawn faded), else 0."""
    f = np.asarray(traj["force"])[:, :2]
    t = np.asarray(traj["time"])
    mag = np.linalg.norm(f, axis=1)
    on = mag > 1e-6
    force, state = np.zeros((len(idx), 2)), np.zeros(len(idx), int)
    if not on.any():
        return force, state
    t_end, peak = float(t[np.nonzero(on)[0][-1]]), f[int(np.argmax(mag))]
    for k, i in enumerate(idx):
        w = slice(int(i), min(len(t), int(i) + stride))
        if on[w].any():
            force[k], state[k] = f[w][int(np.argmax(mag[w]))], 1
        elif t_end < t[i] <= t_end + hold:
            force[k], state[k] = peak, 2
    return force, state


# ---- drawing ------------------------------------------------------------------------------

def _sole_rect(center, sole):
    """Corners of a sole rectangle (x forward) around a sole-site position."""
    front, rear, half_w = sole
    x, y = center
    return np.array([[x - rear, y - half_w], [x + front, y - half_w], [x + front, y + half_w],
                     [x - rear, y + half_w], [x - rear, y - half_w]])


_PUSH = tuple(c / 255 for c in PUSH_RGB)
# marker styles shared by the views and the legend (sizes readable in a 480-pixel-wide GIF)
_CP = dict(marker="o", color="C3", ms=10, ls="none", label="capture point")
_ZMP = dict(marker="s", color="C1", ms=8, ls="none", label="ZMP")
_CMP = dict(marker="x", color="C4", ms=10, mew=2.5, ls="none", label="CMP")


def _arrow(ax, start, vec, state, text):
    """The push arrow (``state`` 1: acting, 2: held, faded, after it ended)."""
    alpha = 1.0 if state == 1 else 0.35
    ax.annotate("", xy=start + vec, xytext=start, zorder=6,
                arrowprops=dict(arrowstyle="-|>,head_width=0.5,head_length=0.8", color=_PUSH,
                                lw=3.5, alpha=alpha, shrinkA=0, shrinkB=0))
    ax.text(*(start + vec * 1.2), text, color=_PUSH, alpha=alpha, fontsize=9,
            ha="center", va="center", zorder=6)


def _top_view(ax, traj, i, sole, span, push=(np.zeros(2), 0)):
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
        ax.plot(rn[:, 0], rn[:, 1], "--", color="C0", lw=1.8, zorder=3)
        ax.plot(rt[:, 0], rt[:, 1], "-", color="C2", lw=2.2, zorder=3)
    j0 = max(0, i - 200)
    ax.plot(traj["cp"][j0:i + 1, 0], traj["cp"][j0:i + 1, 1], color="C3", lw=1.0, alpha=0.5)
    ax.plot(*traj["cp"][i], zorder=5, **_CP)
    ax.plot(*traj["zmp"][i], zorder=5, **_ZMP)
    ax.plot(*traj["cmp"][i], zorder=5, **_CMP)
    center = feet.mean(0)
    f, state = push
    if state:
        _arrow(ax, center, f / np.linalg.norm(f) * 0.25, state, f"{np.linalg.norm(f):.0f} N")
    ax.set_xlim(center[0] - span, center[0] + span)
    ax.set_ylim(center[1] - span, center[1] + span)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, forward)", fontsize=8)
    ax.set_ylabel("y (m, left)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_title("top view", fontsize=9)


def _legend(fig, anchor):
    """One legend for both views, beside them (the top view's own was over its markers)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    h = [Line2D([], [], **_CP), Line2D([], [], **_ZMP), Line2D([], [], **_CMP),
         Patch(color="0.55", label="support sole"), Patch(color="0.85", label="swing sole"),
         Line2D([], [], ls="--", color="C0", lw=1.8, label="planned step"),
         Line2D([], [], color="C2", lw=2.2, label="modified step"),
         Line2D([], [], color=_PUSH, lw=3.5, label="push"),
         Line2D([], [], color=_PUSH, lw=3.5, alpha=0.35,
                label=f"push ended\n(kept {PUSH_HOLD:g} s)")]
    fig.legend(handles=h, loc="center left", bbox_to_anchor=anchor, fontsize=8, frameon=False,
               handlelength=1.8, labelspacing=0.9)


def _side_view(ax, model, data_xpos, traj, i, push=(np.zeros(2), 0), push_z=1.0):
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
    ax.plot(traj["cp"][i][0], 0, zorder=5, **_CP)
    ax.plot(traj["zmp"][i][0], 0, zorder=5, **_ZMP)
    f, state = push
    if state and abs(f[0]) > 1e-3 * np.linalg.norm(f):  # (a sideways push has no x-z arrow)
        d = np.array([f[0] / np.linalg.norm(f) * 0.3, 0.0])
        _arrow(ax, np.array([cx - d[0], push_z]), d, state, f"{np.linalg.norm(f):.0f} N")
    ax.set_xlim(cx - 0.8, cx + 0.8)
    ax.set_ylim(-0.05, 1.55)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, forward)", fontsize=8)
    ax.set_ylabel("z (m)", fontsize=8)
    ax.tick_params(labelsize=7)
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
        # looking down by more than half the vertical field of view (45 deg), so the floor
        # fills the frame: at -15 deg the black beyond the horizon was its top third
        v.cam.distance, v.cam.elevation, v.cam.azimuth = 2.6, -28.0, 135.0
        return v

    def frame(self, data, traj, i, com_z, push=(np.zeros(2), 0)):
        import mujoco
        self.cam.lookat[:] = [*traj["feet"][i].mean(0), 0.5]
        self.r.update_scene(data, self.cam)
        scn = self.r.scene

        def sphere(pos, rgba, size=0.025):
            if scn.ngeom >= scn.maxgeom:
                return
            mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                                np.array([size, 0, 0]), np.asarray(pos, float), np.eye(3).ravel(),
                                np.asarray(rgba, np.float32))
            scn.ngeom += 1

        sphere([*traj["cp"][i], 0.005], [0.84, 0.15, 0.16, 1], 0.04)
        sphere([*traj["zmp"][i], 0.005], [1.0, 0.5, 0.05, 1], 0.032)
        if not bool(traj["in_ds"][i]):
            sphere([*traj["nominal"][i], 0.005], [0.12, 0.47, 0.71, 0.8], 0.035)
            sphere([*traj["target"][i], 0.005], [0.17, 0.63, 0.17, 1], 0.035)
        f, state = push
        if state and scn.ngeom < scn.maxgeom:
            u = f / np.linalg.norm(f)
            a = np.array([*traj["feet"][i].mean(0) - u * 0.45, com_z + 0.2])
            b = a + np.array([*(u * 0.4), 0.0])
            g = scn.geoms[scn.ngeom]
            rgba = np.array([*_PUSH, 1.0 if state == 1 else 0.35], np.float32)
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_ARROW, np.zeros(3), np.zeros(3),
                                np.eye(3).ravel(), rgba)
            mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_ARROW, 0.03, a, b)
            scn.ngeom += 1
        return self.r.render()


def _ffmpeg_exe() -> str | None:
    """imageio-ffmpeg's ffmpeg (it ships one), else one on the PATH, else None."""
    try:
        import imageio_ffmpeg
        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):  # not installed / its binary missing
        return shutil.which("ffmpeg")


def check_video_output(out: str | Path) -> Path:
    """``out`` as a Path if a video can be written there, else a ConfigError saying why (the
    suffix is not a format of :data:`VIDEO_FORMATS`, MP4 without an ffmpeg, a directory, a
    directory that cannot be made or written). Its directory is made. ``capjax render`` calls
    this before the rollout, so that a bad ``--out`` costs no compile."""
    out = Path(out)
    suffix = out.suffix.lower()
    if out.is_dir():
        raise ConfigError(f"render output {out} is a directory: give a file path ending in "
                          f"{' or '.join(VIDEO_FORMATS)}")
    if suffix not in VIDEO_FORMATS:
        fmts = "; ".join(f"{k}: {v}" for k, v in VIDEO_FORMATS.items())
        raise ConfigError(f"render output {out}: cannot write "
                          f"{repr(out.suffix) if out.suffix else 'a path without a suffix'}; "
                          f"the video formats are {fmts}")
    if suffix == ".mp4" and _ffmpeg_exe() is None:
        raise ConfigError(f"render output {out}: MP4 needs ffmpeg: pip install "
                          f"'capjax[video]' (imageio-ffmpeg, which brings its own) or put "
                          f"ffmpeg on the PATH; or write a .gif")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"render output {out}: cannot make its directory ({e})") from None
    if not os.access(out.parent, os.W_OK):
        raise ConfigError(f"render output {out}: directory {out.parent} is not writable")
    return out


def render_frames(traj: dict, *, robot: str | None = None, fps: int = 25,
                  max_frames: int | None = None, width: int = 480, height: int = 400,
                  gl: bool | None = None):
    """The frames of :func:`render_video` (same arguments), an iterator of RGB uint8 arrays
    (height x width x 3, all of one size); ``len()`` of it is the frame count."""
    return _Frames(traj, robot, fps, max_frames, width, height, gl)


class _Frames:
    def __init__(self, traj, robot, fps, max_frames, width, height, gl):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.traj = traj
        self.idx, stride = frame_ticks(traj, fps, max_frames)
        self.push = push_frames(traj, self.idx, stride)
        self.model = self.data = self.view = None
        self.sole, self.com_z = (0.13, 0.09, 0.065), 1.0
        if robot is not None:
            import mujoco

            from capjax import robots
            rb = robots.load_robot(robot)
            self.model, self.data = rb.mj_model, mujoco.MjData(rb.mj_model)
            s = rb.sole
            self.sole = (float(s.front), float(s.rear), 0.5 * float(s.inner + s.outer))
            self.com_z = float(rb.model_com_height)
            if gl is not False:
                self.view = _GLView.make(self.model, width, height)
                if self.view is None and gl:
                    raise ConfigError("no OpenGL context (set MUJOCO_GL=egl or osmesa, or "
                                      "pass gl=False for the matplotlib views)")
        self.three = robot is not None
        # even pixel sizes: H.264 (yuv420p) needs them
        fig = self.fig = plt.figure(figsize=(9.6 if self.three else 6.4, 4.6), dpi=100)
        if self.three:
            self.a3 = fig.add_axes([0.03, 0.1, 0.44, 0.76])
            self.atop = fig.add_axes([0.55, 0.12, 0.3, 0.72])
            _legend(fig, (0.855, 0.5))
        else:
            self.a3 = None
            self.atop = fig.add_axes([0.1, 0.12, 0.62, 0.72])
            _legend(fig, (0.76, 0.5))
        self.title = fig.text(0.5, 0.945, "", ha="center", va="center", fontsize=10,
                              family="monospace")
        self.push_z = float(traj.get("push_height", self.com_z))

    def __len__(self):
        return len(self.idx)

    def __iter__(self):
        import matplotlib.pyplot as plt
        try:
            for k in range(len(self.idx)):
                yield self.frame(k)
        finally:
            plt.close(self.fig)
            if self.view is not None:  # its GL context, now (at exit its __del__ fails)
                self.view.r.close()

    def frame(self, k: int) -> np.ndarray:
        traj, i = self.traj, int(self.idx[k])
        push = (self.push[0][k], int(self.push[1][k]))
        self.atop.clear()
        _top_view(self.atop, traj, i, self.sole, 0.55, push)
        self.title.set_text(caption(traj, i))
        self.title.set_color("C3" if _fell_caption(traj, i) else "black")
        if self.three:
            import mujoco
            self.a3.clear()
            self.data.qpos[:] = traj["qpos"][i]
            mujoco.mj_kinematics(self.model, self.data)
            if self.view is not None:
                self.a3.imshow(self.view.frame(self.data, traj, i, self.com_z, push))
                self.a3.set_axis_off()
                self.a3.set_title("MuJoCo (markers as in the top view)", fontsize=8)
            else:
                _side_view(self.a3, self.model, (self.data.geom_xpos, self.data.geom_xmat),
                           traj, i, push, self.push_z)
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()


def _write_gif(frames, out: Path, fps: int, bar) -> None:
    from PIL import Image
    ims = []
    for rgb in frames:
        ims.append(Image.fromarray(rgb).quantize(GIF_COLOURS, method=Image.Quantize.FASTOCTREE,
                                                 dither=Image.Dither.NONE))
        if bar is not None:
            bar.update(1)
    ims[0].save(out, save_all=True, append_images=ims[1:], duration=round(1000 / fps), loop=0,
                optimize=True, disposal=1)


def _write_mp4(frames, out: Path, fps: int, bar) -> None:
    exe = _ffmpeg_exe()
    proc = None
    try:
        for rgb in frames:
            if proc is None:
                h, w = rgb.shape[:2]
                proc = subprocess.Popen(
                    [exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
                     "-s", f"{w}x{h}", "-r", str(fps), "-i", "-", "-an", "-c:v", "libx264",
                     "-pix_fmt", "yuv420p", "-crf", "23", str(out)],
                    stdin=subprocess.PIPE, stderr=subprocess.PIPE)
            proc.stdin.write(rgb.tobytes())
            if bar is not None:
                bar.update(1)
    finally:
        if proc is not None:
            proc.stdin.close()
            err = proc.stderr.read().decode(errors="replace")
            if proc.wait() != 0:
                raise OSError(f"ffmpeg ({exe}) could not write {out}: {err.strip()[-500:]}")


def render_video(traj: dict, out: str | Path, *, robot: str | None = None, fps: int = 25,
                 max_frames: int | None = None, width: int = 480, height: int = 400,
                 gl: bool | None = None, progress: bool = False) -> Path:
    """Write the video of a :func:`trajectory` to ``out`` (.gif or .mp4); returns the path.

    ``robot``: the robot's name for the full-body views (None: top view only, e.g. for the
    LIPM plant). ``fps``: frames per second of simulated time shown in real time;
    ``max_frames`` caps the frame count (the rollout's start is kept). ``gl``: force the
    MuJoCo 3-D view on (error if impossible) or off (then a matplotlib side view of the
    robot's geoms beside the top view); default: use it if it works.
    ``progress``: a line with the frame count, then a progress bar over the frames.
    """
    out = check_video_output(out)
    frames = render_frames(traj, robot=robot, fps=fps, max_frames=max_frames, width=width,
                           height=height, gl=gl)
    bar = None
    if progress:
        from tqdm import tqdm
        print(f"rendering {len(frames)} frames -> {out} ...", flush=True)
        bar = tqdm(total=len(frames), unit="frame", desc="render", dynamic_ncols=True)
    try:
        (_write_gif if out.suffix.lower() == ".gif" else _write_mp4)(frames, out, fps, bar)
    finally:
        if bar is not None:
            bar.close()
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

    from capjax.perturb import ModelError, SensorNoise
    errs = [f"axes.{a.name}" for a in spec.axes if a.kind in ("model", "sensing")]
    errs += [f"[{k}]" for k, base in (("model", ModelError()), ("sensing", SensorNoise()))
             if getattr(spec, k) not in (None, base)]
    if errs:  # (a replay of the nominal robot would be silently another rollout)
        raise ConfigError(f"{', '.join(errs)}: replaying a cell with the robot's model or "
                          f"sensing errors is not supported yet (capjax.perturb; the sweep's "
                          f"records are right, the replay would drop the errors)")
    params, push = spec.grid().inputs(np.array([cell]))
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[0], (params, push))
