"""``mujoco.mjx``, imported once without its "Failed to import warp" lines.

MJX 4.1 tries its NVIDIA Warp backend on import and prints a line for each part it cannot
load. capjax uses MJX's JAX implementation, so without warp-lang those lines only alarm
users (issue 20.5); anything else MJX prints on import is passed through.
"""

import contextlib
import io

_out = io.StringIO()
with contextlib.redirect_stdout(_out):
    from mujoco import mjx  # noqa: E402
for _line in _out.getvalue().splitlines():
    if not _line.startswith(("Failed to import warp", "Failed to import mujoco_warp")):
        print(_line)

__all__ = ["mjx"]
