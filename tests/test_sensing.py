"""Sensing and actuation errors of the closed loop (capjax.perturb.SensorNoise,
MjxConfig.sensing_delay / actuation_delay): delay lines shift by exactly the ticks asked
for, noise is seeded and reproducible and reaches the controller, not the records.

One compile of a 3-world closed loop of 40 ticks (float32; 2-3 minutes on a 2-core CPU).
"""

import numpy as np
import pytest

from capjax import perturb
from capjax.errors import ConfigError

SENSE_DELAY, ACT_DELAY = 3, 2


def test_delays_and_seeded_noise():
    import jax
    import jax.numpy as jnp

    import capjax as cj
    with jax.enable_x64(False):
        from capjax.plants import mjx as pm
        plant = pm.MjxPlant("chidori")
        cfg = pm.MjxConfig(duration=0.08, standing_time=0.0, record_trajectory=True,
                           sensing_delay=SENSE_DELAY, actuation_delay=ACT_DELAY)
        roll = plant.rollout_fn(cfg)
        p = plant.default_params()
        g = plant.default_gait()
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        push = cj.Push(magnitude=f32([50.0] * 3), direction=f32([0.0] * 3),
                       onset=f32([0.0] * 3), duration=f32([0.05] * 3), height=f32([1.0] * 3))
        noise = jax.tree_util.tree_map(lambda *x: f32(x), perturb.SensorNoise(),
                                       perturb.SensorNoise(com=0.005, seed=3),
                                       perturb.SensorNoise(com=0.005, seed=3))
        model = jax.tree_util.tree_map(lambda x: jnp.full(3, x, jnp.float32), perturb.ModelError())
        _, tr = jax.jit(jax.vmap(lambda q, e, n: roll(p, g, q, e, n)))(push, model, noise)
    com, sensed = np.asarray(tr["com"]), np.asarray(tr["com_sensed"])
    ctrl, applied = np.asarray(tr["ctrl"]), np.asarray(tr["ctrl_applied"])
    k, a = SENSE_DELAY, ACT_DELAY
    # no noise: the controller reads the estimate of k ticks ago (the first one before)
    np.testing.assert_array_equal(sensed[0, k:], com[0, :-k])
    np.testing.assert_array_equal(sensed[0, :k], np.repeat(com[0, :1], k, axis=0))
    # the servos get the targets of a ticks ago
    np.testing.assert_array_equal(applied[:, a:], ctrl[:, :-a])
    assert np.abs(ctrl[0, -1] - ctrl[0, 0]).max() > 1e-3  # (the pushed loop moved them)
    # the same seed, the same noise; its size as asked; the records see the true COM
    np.testing.assert_array_equal(tr["com_sensed"][1], tr["com_sensed"][2])
    dev = sensed[1, k:] - com[1, :-k]
    assert 0.0035 < dev.std() < 0.0065, dev.std()
    assert abs(dev.mean()) < 0.002
    assert np.abs(ctrl[1] - ctrl[0]).max() > 1e-4  # the noise reached the controller


def test_delay_and_noise_errors():
    from capjax.plants import mjx as pm
    with pytest.raises(ConfigError, match=r"MjxConfig.sensing_delay = 2.5 must be an integer"):
        pm.MjxConfig(sensing_delay=2.5)
    with pytest.raises(ConfigError, match=r"MjxConfig.actuation_delay = -1 must be an integer "
                                          r"number of control ticks in \[0, 100\]"):
        pm.MjxConfig(actuation_delay=-1)
    with pytest.raises(ConfigError, match=r"SensorNoise.force = -1 must be finite and in "
                                          r"\[0, inf\) N"):
        perturb.SensorNoise(force=-1.0).validate()
