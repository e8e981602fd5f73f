"""The physics backend setting (``[simulation] physics``, :mod:`capjax.physics`).

On CPU: the setting's default and its errors (a bad name, and "warp" where MuJoCo Warp
cannot run, each naming the field), and that the JAX backend's loop step is MJX's step.
With warp-lang and an NVIDIA GPU: a tiny closed loop on MuJoCo Warp against the JAX one
(skipped elsewhere).
"""

import numpy as np
import pytest

from capjax import physics, sweep
from capjax.errors import ConfigError

SPEC = """
name = "tiny"
robot = "chidori"
plant = "mjx"
[simulation]
duration = 2.0
{extra}
[push]
duration = 0.1
[axes]
impulse = {{values = [0.0, 10.0]}}
"""


def test_default_is_jax():
    spec = sweep.load_spec(SPEC.format(extra=""))
    assert spec.config.physics == "jax"
    assert physics.DEFAULT == "jax"


@pytest.mark.parametrize("value", ['"bullet"', "1", '""'])
def test_bad_name_names_the_field(value):
    with pytest.raises(ConfigError, match=r"simulation\.physics"):
        sweep.load_spec(SPEC.format(extra=f"physics = {value}"))


def test_check_names_the_field():
    with pytest.raises(ConfigError, match=r"--physics = 'ode' must be one of \['jax', 'warp'\]"):
        physics.check("ode", "--physics")
    assert physics.check("jax", "x") == "jax"


@pytest.mark.skipif(physics.warp_missing() is None, reason="MuJoCo Warp runs here")
def test_warp_where_it_cannot_run_names_the_field():
    # the spec itself loads (a result of a GPU sweep stays readable on a CPU) ...
    spec = sweep.load_spec(SPEC.format(extra='physics = "warp"'))
    assert spec.config.physics == "warp"
    # ... but building its plant says why it cannot run, naming the field
    with pytest.raises(ConfigError, match=r'simulation\.physics = "warp": (warp-lang|no NVIDIA GPU)'):
        sweep.mjx_plant("chidori", None, "warp")


def test_jax_loop_step_is_mjx_step():
    import jax

    from capjax._mjx import mjx
    plant = sweep.mjx_plant("chidori")
    assert plant.physics == "jax"
    with jax.enable_x64(False):
        a = jax.jit(plant.physics_step)(plant.d0)
        b = jax.jit(lambda d: mjx.step(plant.mx, d))(plant.d0)
    np.testing.assert_array_equal(np.asarray(a.qpos), np.asarray(b.qpos))
    np.testing.assert_array_equal(np.asarray(a.qvel), np.asarray(b.qvel))


@pytest.mark.skipif(physics.warp_missing() is not None,
                    reason=f"MuJoCo Warp cannot run here: {physics.warp_missing()}")
def test_warp_closed_loop_follows_jax():
    """A few pushed rollouts of 0.4 s on both backends: the same outcome, the measured
    quantities within float32 noise of one another (two implementations of one model)."""
    import jax

    from capjax.plants import mjx as pm
    from capjax.workloads import lipm_pushes
    cfg = pm.MjxConfig(duration=0.4, standing_time=0.1)
    pushes = lipm_pushes(4)
    pushes = pushes.replace(onset=pushes.onset * 0 + 0.15, magnitude=pushes.magnitude * 0 + 300.0)
    out = {}
    with jax.enable_x64(False):
        for b in ("jax", "warp"):
            plant = sweep.mjx_plant("chidori", None, b)
            fn = plant.rollout_fn(cfg)
            params, gait = plant.default_params(), plant.default_gait()
            out[b] = jax.jit(jax.vmap(lambda p: fn(params, gait, p)[0]))(pushes)
    j, w = out["jax"], out["warp"]
    for k in ("fell", "diverged", "n_steps", "push_step"):
        np.testing.assert_array_equal(np.asarray(getattr(j, k)), np.asarray(getattr(w, k)))
    for k, tol in (("forward_distance", 2e-3), ("step_shift", 5e-3), ("theta_max", 5e-3),
                   ("zmp_error", 5e-3), ("slip", 2e-3)):
        np.testing.assert_allclose(np.asarray(getattr(w, k)), np.asarray(getattr(j, k)),
                                   atol=tol, err_msg=k)
