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
DEFAULT_LARGEST = {0.0: 22.0, 180.0: 22.0, 90.0: 14.0, -90.0: 14.0}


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
