"""Sensing and actuation errors of the closed loop (capjax.perturb.SensorNoise, its
batched delays, MjxConfig.sensing_delay / actuation_delay): delay lines shift by exactly
the ticks asked for, noise is seeded and reproducible and reaches the controller, not the
records.

One compile of a 4-world closed loop of 40 ticks (float32; 2-3 minutes on a 2-core CPU).
"""

import numpy as np
import pytest

from capjax import perturb
from capjax.errors import ConfigError

#: The loop's fixed sensing delay, and the batched delays' capacity (ticks).
FIXED, CAPACITY = 1, 3
#: Per world: (SensorNoise.delay, SensorNoise.actuation_delay, com noise, seed).
WORLDS = [(2, 2, 0.0, 0), (0, 0, 0.005, 3), (0, 0, 0.005, 3), (3, 3, 0.0, 0)]


def test_delays_and_seeded_noise():
    """Fixed and batched delays in one program: each world's controller reads the estimate
    of exactly FIXED + its delay ticks ago and its servos get the targets of its
    actuation delay ago."""
    import jax
    import jax.numpy as jnp

    import capjax as cj
    with jax.enable_x64(False):
        from capjax.plants import mjx as pm
        plant = pm.MjxPlant("chidori")
        cfg = pm.MjxConfig(duration=0.08, standing_time=0.0, record_trajectory=True,
                           sensing_delay=FIXED, delay_capacity=CAPACITY)
        roll = plant.rollout_fn(cfg)
        p = plant.default_params()
        g = plant.default_gait()
        n = len(WORLDS)
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        push = cj.Push(magnitude=f32([50.0] * n), direction=f32([0.0] * n),
                       onset=f32([0.0] * n), duration=f32([0.05] * n), height=f32([1.0] * n))
        noise = jax.tree_util.tree_map(lambda *x: f32(x), *[
            perturb.SensorNoise(com=c, seed=s, delay=k, actuation_delay=a)
            for k, a, c, s in WORLDS])
        model = jax.tree_util.tree_map(lambda x: jnp.full(n, x, jnp.float32),
                                       perturb.ModelError())
        _, tr = jax.jit(jax.vmap(lambda q, e, z: roll(p, g, q, e, z)))(push, model, noise)
    com, sensed = np.asarray(tr["com"]), np.asarray(tr["com_sensed"])
    ctrl, applied = np.asarray(tr["ctrl"]), np.asarray(tr["ctrl_applied"])
    for w in (0, 3):  # no noise: the estimate of k ticks ago (the first one before)
        k, a = FIXED + WORLDS[w][0], WORLDS[w][1]
        np.testing.assert_array_equal(sensed[w, k:], com[w, :-k])
        np.testing.assert_array_equal(sensed[w, :k], np.repeat(com[w, :1], k, axis=0))
        # the servos get the targets of a ticks ago
        np.testing.assert_array_equal(applied[w, a:], ctrl[w, :-a])
        assert np.abs(ctrl[w, -1] - ctrl[w, 0]).max() > 1e-3  # (the pushed loop moved them)
    np.testing.assert_array_equal(applied[1], ctrl[1])  # no actuation delay
    # the same seed, the same noise; its size as asked; the records see the true COM
    np.testing.assert_array_equal(tr["com_sensed"][1], tr["com_sensed"][2])
    dev = sensed[1, FIXED:] - com[1, :-FIXED]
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
    with pytest.raises(ConfigError, match=r"SensorNoise.delay = 1.5 must be an integer number "
                                          r"of control ticks"):
        perturb.SensorNoise(delay=1.5).validate()
    with pytest.raises(ConfigError, match=r"SensorNoise.actuation_delay = 4 must be .*\[0, 3\]"
                                          r" control ticks \(MjxConfig.delay_capacity"):
        perturb.SensorNoise(actuation_delay=4.0).validate(capacity=3)
