"""docs/images/rollout.png: a frame of the README's showcase push (12 N s left) near t = 1.7 s.

Usage: MUJOCO_GL=osmesa python studies/readme_rollout_png.py docs/images/rollout.png [t]
(the region picture is `capjax sweep`'s region.png, copied)."""
import os, sys
import numpy as np
from PIL import Image
from capjax import render, sweep
spec = sweep.load_spec({"name": "showcase", "robot": "chidori", "plant": "mjx",
                        "params": {"strategies": {"fall_mode": 0.0}},
                        "push": {"direction": 90.0, "duration": 0.1, "phase": 0.5, "support": "right"},
                        "axes": {"impulse": {"values": [12.0]}}})
params, push = render.spec_cell(spec, 0)
traj = render.trajectory(spec.config, params, spec.gait, push, announce=True)
print(render.outcome(traj["record"]))
t_show = float(sys.argv[2]) if len(sys.argv) > 2 else 1.7
fps = 25
ticks, _ = render.frame_ticks(traj, fps)
k = int(np.argmin(abs(traj["time"][ticks] - t_show)))
frames = render.render_frames(traj, robot="chidori", fps=fps, max_frames=k + 1)
for i, f in enumerate(frames):
    if i == k:
        Image.fromarray(f).save(sys.argv[1])
        print("saved", f.shape, traj["time"][ticks[k]])
