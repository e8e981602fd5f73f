"""``capjax render``: captions from the trajectory, and valid videos written headless."""

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from capjax import cli, render
from capjax.errors import ConfigError

#: largest recoverable impulse (N s) of the full-body default study (``capjax sweep``,
#: 2 N s grid, mid right single support) by direction (deg)
DEFAULT_LARGEST = {0.0: 24.0, 180.0: 18.0, 90.0: 26.0, -90.0: 14.0}


def _traj(n=3):
    z = np.zeros((n, 2))
    return dict(time=np.arange(n) * 0.01, zmp=z.copy(), zmp_raw=z.copy(), dcmp=z.copy(),
                target=z.copy(), nominal=z.copy(), time_shift=np.zeros(n),
                fall_mode=np.zeros(n, bool), in_ds=np.zeros(n, bool), support=np.zeros(n, int),
                detected=np.zeros(n, bool))


@pytest.mark.parametrize("edit,want", [
    ({}, ["ZMP"]),
    ({"zmp_raw": [0.05, 0.0]}, ["ZMP saturated"]),
    ({"target": [0.0, 0.03]}, ["ZMP", "step position"]),
    ({"time_shift": -0.1}, ["ZMP", "step timing"]),
    ({"dcmp": [0.01, 0.0]}, ["ZMP", "angular momentum"]),
    ({"zmp_raw": [0.2, 0.0], "target": [0.1, 0.0], "time_shift": 0.2, "dcmp": [0.0, 0.02]},
     ["ZMP saturated", "step position", "step timing", "angular momentum"]),
    ({"fall_mode": True, "dcmp": [0.01, 0.0]}, ["fall mode"]),
])
def test_strategies_in_use(edit, want):
    t = _traj()
    for k, v in edit.items():
        t[k][1] = v
    assert render.strategies_in_use(t, 1) == want
    assert render.strategies_in_use(t, 0) == ["ZMP"]
    assert " + ".join(want) in render.caption(t, 1)


def test_caption_phase_and_detection():
    t = _traj()
    t["support"][:] = 1
    t["detected"][1] = True
    assert "right support" in render.caption(t, 0) and "DETECTED" not in render.caption(t, 0)
    assert "FALL DETECTED" in render.caption(t, 2)
    t["in_ds"][2] = True
    assert "double support" in render.caption(t, 2)


def _frames(path):
    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames, im.size


def test_render_lipm_rollout_and_bad_output(tmp_path, capsys):
    out = tmp_path / "lipm.gif"
    assert cli.main(["render", "--plant", "lipm", "--impulse", "30", "--duration", "2.0",
                     "--out", str(out), "--max-frames", "4", "--fps", "10"]) == 0
    n, size = _frames(out)
    assert n == 4 and size[0] > 200
    # said before the compile, with its time after; the frames counted (issue 20)
    text = capsys.readouterr()
    lines = text.out
    assert lines.index("compiling the rollout of the LIPM closed loop") < lines.index(
        "compiled in ") < lines.index("ran in ") < lines.index("rendering 4 frames")
    assert "4/4" in text.err  # the frame bar
    assert cli.main(["render", "--plant", "lipm", "--out", str(tmp_path / "x.avi")]) == 2


def _readme_showcase():
    """The push of the README's render examples (one push for all of them)."""
    text = (Path(__file__).parents[1] / "README.md").read_text()
    pushes = set(re.findall(r"capjax render (--impulse \S+ --direction [^\s`:]+)", text))
    cells = set(re.findall(r"capjax render \S+results\.nc --cell direction=(\S+) impulse=(\S+)",
                           text))
    assert len(pushes) == 1, f"README render examples push differently: {sorted(pushes)}"
    push = pushes.pop().split()
    assert cells == {(push[3], push[1])}, "README's --cell example is another push"
    return push


def test_readme_showcase_is_inside_the_default_region():
    """(cheap) The README's push lies inside the default study's recorded region."""
    push = _readme_showcase()
    assert float(push[1]) <= DEFAULT_LARGEST[float(push[3])] - 2.0  # a grid step inside


@pytest.mark.slow
def test_render_full_body_headless(tmp_path, capsys):
    """The README's showcase push (its command, with frames capped) as a full-body MJX
    rollout: it recovers; MuJoCo's view if EGL/OSMesa works here, else the matplotlib views;
    either way a GIF of the asked-for frames."""
    out = tmp_path / "full.gif"
    assert cli.main(["render", *_readme_showcase(),
                     "--out", str(out), "--max-frames", "3", "--fps", "5"]) == 0
    n, size = _frames(out)
    assert n == 3 and size == (960, 460)
    assert "outcome: recovered" in capsys.readouterr().out


def test_render_a_sweep_cell(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text("""
name = "cells"
robot = "chidori"
[simulation]
dt = 0.01
duration = 2.0
[push]
duration = 0.1
phase = 0.5
[axes]
direction = {values = [0.0, 90.0]}
impulse = {values = [10.0, 20.0]}
""")
    res = tmp_path / "res"
    assert cli.main(["sweep", str(spec), "--out", str(res), "--no-plots", "--no-progress"]) == 0
    out = tmp_path / "cell.gif"
    assert cli.main(["render", str(res / "results.nc"), "--cell", "direction=90", "impulse=#1",
                     "--out", str(out), "--max-frames", "2"]) == 0
    assert _frames(out)[0] == 2
    with pytest.raises(ConfigError, match="needs impulse="):
        render.cell_inputs(res / "results.nc", {"direction": "90"})
    with pytest.raises(ConfigError, match="unknown dimensions"):
        render.cell_inputs(res / "results.nc", {"direction": "90", "impulse": "10", "x": "1"})


# ---- frames from synthetic trajectories (no rollout): the push, the fall, the files ---------

def _walk(T=4.0, dt=0.005, onset=1.02, dur=0.1, t_fall=None, robot=None):
    """A made-up trajectory of the fields the frames draw: standing on two soles, the CP
    wandering, one sideways push of 160 N at ``onset`` for ``dur`` s."""
    n = int(round(T / dt))
    t = np.arange(n) * dt
    cp = np.stack([0.02 * np.sin(t), 0.05 * np.sin(2 * t)], 1)
    f = np.zeros((n, 2))
    f[(t >= onset - 1e-9) & (t < onset + dur - 1e-9)] = [0.0, 160.0]
    z = np.zeros((n, 2))
    tr = dict(time=t, feet=np.tile([[0.0, 0.1], [0.0, -0.1]], (n, 1, 1)),
              support=(t // 0.6 % 2).astype(int), in_ds=(t % 0.6) < 0.1,
              fall_mode=np.zeros(n, bool), nominal=z + [0.1, 0.1], target=z + [0.15, 0.12],
              cp=cp, zmp=cp * 0.5, cmp=cp * 0.4, zmp_raw=cp * 0.5, dcmp=z.copy(),
              time_shift=np.zeros(n), detected=np.zeros(n, bool), force=f,
              record=dict(fell=np.asarray(t_fall is not None),
                          t_fall=np.asarray(np.nan if t_fall is None else t_fall)))
    if robot is not None:
        from capjax import robots
        tr["qpos"] = np.tile(robots.load_robot(robot).mj_model.qpos0, (n, 1))
    return tr


def test_push_frames_cover_every_frame_the_push_overlaps_then_hold_it():
    tr = _walk()  # 0.1 s from 1.02 s; 25 fps: a frame per 8 ticks (0.04 s)
    idx, stride = render.frame_ticks(tr, 25)
    assert stride == 8 and len(idx) == 100
    force, state = render.push_frames(tr, idx, stride)
    # frames 25-27 ([1.00, 1.04) ... [1.08, 1.12)) overlap the push; the old sampling of one
    # tick per frame drew it on 26 and 27 only
    assert list(np.nonzero(state == 1)[0]) == [25, 26, 27]
    assert np.allclose(force[state == 1], [0.0, 160.0])
    held = np.nonzero(state == 2)[0]  # faded for PUSH_HOLD s after the push (ended 1.115 s)
    assert held[0] == 28 and tr["time"][idx[held[-1]]] <= 1.115 + render.PUSH_HOLD
    assert len(held) == 8 and not state[held[-1] + 1:].any() and not state[:25].any()
    # a push shorter than a frame's window still shows
    tr = _walk(onset=1.01, dur=0.01)
    _, state = render.push_frames(tr, idx, stride)
    assert list(np.nonzero(state == 1)[0]) == [25]


def _push_pixels(rgb, alpha=1.0):
    want = np.array(render.PUSH_RGB) * alpha + 255 * (1 - alpha)
    return int((np.abs(rgb.astype(float) - want).max(-1) <= 3).sum())


def test_push_arrow_is_in_the_frames_of_the_push():
    frames = render.render_frames(_walk(T=1.6), max_frames=38)
    imgs = {k: frames.frame(k) for k in (10, 24, 25, 26, 27, 30, 35, 36, 37)}
    assert imgs[10].shape == (460, 640, 3)
    solid = {k: _push_pixels(v) for k, v in imgs.items()}
    faded = {k: _push_pixels(v, 0.35) for k, v in imgs.items()}
    base = solid[10]  # before the push: the legend's entries only
    assert base > 0 and faded[10] > 0
    for k in (25, 26, 27):  # the push: the arrow (and its label) at full colour
        assert solid[k] > base + 200, (k, solid)
    for k in (30, 35):  # ended, held faded until 1.415 s (frame 35 shows 1.40 s)
        assert solid[k] == base and faded[k] > faded[10] + 50, (k, solid, faded)
    for k in (24, 36, 37):
        assert solid[k] == base and faded[k] == faded[10], (k, solid, faded)


def test_caption_says_fell_from_t_fall_on():
    tr = _walk(t_fall=2.0)
    i_fall = int(np.searchsorted(tr["time"], 2.0))
    assert "FELL" not in render.caption(tr, i_fall - 1)
    assert "FELL at 2.00 s" in render.caption(tr, i_fall)
    assert "FELL at 2.00 s" in render.caption(tr, len(tr["time"]) - 1)
    assert "FELL" not in render.caption(_walk(), len(tr["time"]) - 1)
    # fell without a fall time (full body: ended unsettled): said over the last second
    tr["record"]["t_fall"] = np.asarray(np.nan)
    assert "FELL" not in render.caption(tr, i_fall)
    assert "still falling at the end" in render.caption(tr, len(tr["time"]) - 1)


def test_no_gl_gif_of_a_rollout_is_small_with_side_and_top_views(tmp_path):
    # (1 s of walking: the size per second of a 4 s GIF, at a quarter of the drawing time)
    tr = _walk(robot="chidori", T=1.0, onset=0.4)
    frames = render.render_frames(tr, robot="chidori", gl=False)
    frames.frame(0)
    assert frames.a3.get_title().startswith("side view") and frames.atop.get_title() == "top view"
    out = render.render_video(tr, tmp_path / "walk.gif", robot="chidori", gl=False)
    n, size = _frames(out)
    assert n == 25 and size == (960, 460)  # 1 s at 25 fps
    # 256 dithered colours a frame made 4 s GIFs of 10 MB and more; now about 0.6 MB (2 MB
    # with MuJoCo's view): below 0.5 MB a second
    assert out.stat().st_size < 5e5


def test_mp4_is_written_and_readable(tmp_path):
    import imageio_ffmpeg
    out = render.render_video(_walk(T=1.0), tmp_path / "walk.mp4", fps=20)
    n, secs = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert n == 20 and secs == pytest.approx(1.0, abs=0.06)


def test_unwritable_output_fails_before_the_rollout(tmp_path, monkeypatch, capsys):
    def no_rollout(*a, **k):
        raise AssertionError("the rollout ran before the output was checked")

    monkeypatch.setattr(render, "trajectory", no_rollout)
    base = ["render", "--plant", "lipm", "--out"]
    assert cli.main([*base, str(tmp_path / "x.avi")]) == 2
    err = capsys.readouterr().err
    assert "cannot write '.avi'" in err and ".gif" in err and ".mp4" in err
    assert cli.main([*base, str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    monkeypatch.setattr(render, "_ffmpeg_exe", lambda: None)
    assert cli.main([*base, str(tmp_path / "x.mp4")]) == 2
    assert "MP4 needs ffmpeg" in capsys.readouterr().err
    assert cli.main([*base, str(tmp_path / "x.gif"), "--fps", "0"]) == 2
    assert "fps = 0" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="cannot write a path without a suffix"):
        render.check_video_output(tmp_path / "video")
