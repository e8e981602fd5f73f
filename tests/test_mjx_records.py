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


@pytest.mark.parametrize("cp, expected", [
    ((0.0, 0.0), 0.0),             # between the feet
    ((0.13, 0.17), 0.0),           # on the box's front-left corner
    ((0.33, 0.0), 0.2),            # 0.2 m ahead of the front edges
    ((-0.1 - 0.3, 0.0), 0.3),      # behind the rear edges
    ((0.0, -0.1 - 0.07 - 0.05), 0.05),  # outside the right foot
    ((0.16, 0.21), 0.05),          # off the corner: (0.03, 0.04)
])
def test_capture_point_outside_the_soles_box(cp, expected):
    """The end-state measure of an unsettled rollout: the distance outside the box around
    both soles (feet at y = +-0.1 m; front 0.13, rear 0.10, half width max(inner, outer)
    0.07 m), closed form."""
    from capjax.params import SoleGeometry
    sole = SoleGeometry(front=0.13, rear=0.10, inner=0.05, outer=0.07)
    feet = jnp.asarray([[0.0, 0.1], [0.0, -0.1]])
    assert float(pm.cp_outside_soles(jnp.asarray(cp), feet, sole)) == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize("bad", [0.0, -0.1, float("nan"), float("inf")])
def test_settle_distance_must_be_positive_and_finite(bad):
    with pytest.raises(ConfigError, match="settle_distance"):
        pm.MjxConfig(settle_distance=bad)
