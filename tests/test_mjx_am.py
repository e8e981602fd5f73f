"""The full body realises commanded angular momentum (Sec. III-D.2): a torque probe.

``MjxConfig.am_probe`` commands torque pulses about the COG to the IK's momentum task of a
standing CHIDORI (the controller's own strategy off, so the command is exactly the probe);
the measured centroidal angular momentum (``A_G(q) qvel`` of the MJX state) must follow:
its rate against the command, low-passed alike, by least squares. Measured (2 ms physics,
float32): gain 0.95, correlation 0.95 (JAXON with +-40 N m: 0.92 / 0.93).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytestmark = pytest.mark.slow

PROBE = ((0.5, 0.65, 0.0, 20.0), (0.65, 0.8, 0.0, -20.0),   # pitch (tau_y), N m
         (1.2, 1.35, -20.0, 0.0), (1.35, 1.5, 20.0, 0.0))   # roll (tau_x)


def test_commanded_torque_is_realised_as_angular_momentum():
    import capjax as cj
    from capjax.plants import mjx as pm
    with jax.enable_x64(False):
        plant = pm.MjxPlant("chidori")
        roll = plant.rollout_fn(pm.MjxConfig(duration=2.0, standing_time=3.0, am_probe=PROBE,
                                             record_trajectory=True))
        p = plant.default_params()
        p = p.replace(strategies=p.strategies.replace(angular_momentum=0.0))
        rec, tr = jax.jit(roll)(p, plant.default_gait(), cj.Push(onset=5.0))
    print("gain", rec.am_gain, "corr", rec.am_corr)
    assert 0.7 <= float(rec.am_gain) <= 1.3
    assert float(rec.am_corr) >= 0.8
    # the momentum itself: +20 N m for 0.15 s is 3 N m s; it comes back to ~0 after each pair
    L = np.asarray(tr["ang_mom"])
    t = np.asarray(tr["time"])
    k = np.searchsorted(t, 0.65)
    assert 1.5 < L[k, 1] < 4.0
    assert abs(L[np.searchsorted(t, 0.9), 1]) < 0.8
    assert not bool(rec.fell)


def test_probe_entries_are_checked():
    from capjax.errors import ConfigError
    from capjax.plants import mjx as pm
    with pytest.raises(ConfigError, match="am_probe"):
        pm.MjxConfig(am_probe=((1.0, 0.5, 0.0, 1.0),))
    with pytest.raises(ConfigError, match="am_lead"):
        pm.MjxConfig(am_lead=-0.1)
