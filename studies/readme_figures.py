"""The README's pictures and numbers from the current code, in one run.

    MUJOCO_GL=osmesa python studies/readme_figures.py [--out results/readme] [--write]

1. Runs the embedded default study (``capjax sweep``'s job, into ``--out``) and prints the
   largest recoverable impulse forward / back / left / right (``results.boundary_from_grid``),
   the numbers the README quotes, with the recovered / fallen / false-alarm counts.
2. Replays the README's showcase push (its ``capjax render --impulse I --direction D``
   command, read from README.md) with the trajectory recorded, says whether it recovered,
   and draws its frame nearest t = 1.7 s (mid push-step; MuJoCo's view where an OpenGL
   context can be made headless, else the matplotlib views).
3. With ``--write``: copies the sweep's region.png and that frame to docs/images/ (the
   README's two pictures). Without it, nothing in the checkout changes.

About 3-4 minutes on a 2-core CPU (most of it the sweep's compile and run).
"""

from __future__ import annotations

import argparse
import re
import shutil
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FRAME_TIME = 1.7  # s


def showcase_push() -> tuple[float, float]:
    text = (ROOT / "README.md").read_text()
    m = re.search(r"capjax render --impulse ([0-9.]+) --direction (-?[0-9.]+)", text)
    return float(m.group(1)), float(m.group(2))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "results" / "readme"))
    ap.add_argument("--write", action="store_true", help="copy the pictures to docs/images")
    a = ap.parse_args(argv)
    from PIL import Image

    from capjax import cli, render, results, sweep
    out = Path(a.out)
    assert cli.main(["sweep", "--out", str(out), "--no-progress"]) == 0
    ds = results.load_results(out / "results.nc")
    region = results.boundary_from_grid(ds)
    largest = {name: float(region.sel(direction=d).values)
               for name, d in (("forward", 0.0), ("back", -180.0), ("left", 90.0), ("right", -90.0))}
    fell = ds["fell"].values.astype(bool)
    rec = ~fell & ~ds["diverged"].values.astype(bool)
    false_alarms = int((rec & ds["detected"].values.astype(bool)).sum())
    print("largest recoverable impulses (N s): " +
          ", ".join(f"{k} {v:g}" for k, v in largest.items()))
    print(f"{int(rec.sum())} recovered, {int(fell.sum())} falls, {false_alarms} false alarms")

    impulse, direction = showcase_push()
    spec = sweep.load_spec({"name": "showcase", "robot": "chidori", "plant": "mjx",
                            "params": {"strategies": {"fall_mode": 0.0}},
                            "push": {"direction": direction, "duration": 0.1, "phase": 0.5,
                                     "support": "right"},
                            "axes": {"impulse": {"values": [impulse]}}})
    params, push = render.spec_cell(spec, 0)
    traj = render.trajectory(spec.config, params, spec.gait, push, announce=True)
    print(f"showcase {impulse:g} N s at {direction:g} deg: {render.outcome(traj['record'])}")
    fps = 25
    ticks, _ = render.frame_ticks(traj, fps)
    k = int(np.argmin(np.abs(traj["time"][ticks] - FRAME_TIME)))
    frame = None
    for i, f in enumerate(render.render_frames(traj, robot="chidori", fps=fps, max_frames=k + 1)):
        frame = f if i == k else frame
    rollout = out / "rollout.png"
    Image.fromarray(frame).save(rollout)
    print(f"wrote {rollout} (t = {traj['time'][ticks[k]]:.2f} s) and {out / 'region.png'}")
    if a.write:
        shutil.copy(out / "region.png", ROOT / "docs" / "images" / "region.png")
        shutil.copy(rollout, ROOT / "docs" / "images" / "rollout.png")
        print("copied both to docs/images/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
