"""Full-body records that must mean what they say: slip, physical-state bounds, the fall
criterion's settings (no rollout is compiled here)."""

import jax.numpy as jnp
import numpy as np
import pytest

from capjax.errors import ConfigError
from capjax.plants import mjx as pm

# the four sole contact points of a 0.2 m x 0.1 m sole (m)
SOLE = np.array([[0.1, 0.05], [0.1, -0.05], [-0.1, 0.05], [-0.1, -0.05]])


def test_slip_is_zero_for_a_sole_rolling_on_its_edge_and_the_slide_for_a_sliding_one():
    # rolling onto the front edge: the front points stay, the rear ones come forward
    rolled = SOLE.copy()
    rolled[2:, 0] += 0.02
    assert float(pm.contact_slip(jnp.asarray(rolled), jnp.asarray(SOLE))) == pytest.approx(0.0)
    slid = SOLE + np.array([0.03, -0.04])
    assert float(pm.contact_slip(jnp.asarray(slid), jnp.asarray(SOLE))) == pytest.approx(0.05)
    # spinning by 0.2 rad about the sole's centre moves every point by r * 2 sin(0.1)
    c, s = np.cos(0.2), np.sin(0.2)
    spun = SOLE @ np.array([[c, s], [-s, c]])
    r = np.hypot(0.1, 0.05)
    assert float(pm.contact_slip(jnp.asarray(spun), jnp.asarray(SOLE))) == pytest.approx(
        2 * r * np.sin(0.1), rel=1e-6)


@pytest.mark.parametrize("com_vel, com_z, qvel, ok", [
    ((0.5, 0.2, 0.0), 0.7, 5.0, True),            # walking
    ((pm.SANE_COM_SPEED + 1, 0.0, 0.0), 0.7, 5.0, False),
    ((0.0, 0.0, 0.0), pm.SANE_COM_HEIGHT * 0.7 + 0.1, 5.0, False),
    ((0.0, 0.0, 0.0), 0.7, pm.SANE_QVEL * 2, False),
])
def test_physical_state_bounds(com_vel, com_z, qvel, ok):
    q = jnp.full(30, 0.1).at[7].set(qvel)
    assert bool(pm.physical_state(jnp.asarray(com_vel), com_z, q, 0.7)) is ok


@pytest.mark.parametrize("bad", [0.0, -0.1, float("nan"), 4.0])
def test_fall_tilt_out_of_range_is_an_error_naming_it(bad):
    with pytest.raises(ConfigError, match=r"fall_tilt.*\(0, pi\]"):
        pm.MjxConfig(fall_tilt=bad)


def test_importing_mjx_prints_no_warp_lines():
    """MJX's "Failed to import warp" lines (capjax runs MJX's JAX implementation) are not
    shown to users (issue 20.5)."""
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", "from capjax.robots import load_robot, mjx_model; "
                        "mjx_model(load_robot('chidori'))"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Failed to import" not in r.stdout + r.stderr
