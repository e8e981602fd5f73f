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


def test_spec_default_is_auto_and_resolves_to_a_backend_that_runs_here():
    spec = sweep.load_spec(SPEC.format(extra=""))
    assert physics.SPEC_DEFAULT == "auto" and physics.DEFAULT == "jax"
    assert spec.config.physics == physics.resolve("auto")
    if physics.warp_missing() is not None:  # (here: a CPU, or no warp-lang)
        assert spec.config.physics == "jax"
    # the results name the backend that ran
    from capjax.results import provenance
    assert provenance(spec, {})["physics"] == spec.config.physics


class _Dev:
    def __init__(self, platform):
        self.platform = platform


@pytest.mark.parametrize("gpus, errors, terrain, missing, expect", [
    (1, False, False, None, "warp"),
    (2, False, False, None, "jax"),      # (Warp's FFI call is not sharded)
    (1, True, False, None, "jax"),       # model / sensing errors batch the model
    (1, False, True, None, "jax"),       # so does the terrain step
    (1, False, False, "no warp-lang", "jax"),
    (0, False, False, None, "jax"),
])
def test_auto_picks_warp_only_where_it_runs_and_serves(monkeypatch, gpus, errors, terrain,
                                                       missing, expect):
    import jax
    monkeypatch.setattr(physics, "warp_missing", lambda: missing)
    monkeypatch.setattr(jax, "devices", lambda *a: [_Dev("gpu")] * gpus or [_Dev("cpu")])
    assert physics.resolve("auto", errors=errors, terrain=terrain) == expect
    # named backends are kept as given (checked where the plant is built)
    assert physics.resolve("jax", errors=errors) == "jax"
    assert physics.resolve("warp") == "warp"


def test_auto_with_model_errors_in_a_spec_is_jax(monkeypatch):
    import jax
    monkeypatch.setattr(physics, "warp_missing", lambda: None)
    monkeypatch.setattr(jax, "devices", lambda *a: [_Dev("gpu")])
    warp = sweep.load_spec(SPEC.format(extra=""))
    assert warp.config.physics == "warp"
    spec = sweep.load_spec(SPEC.format(extra="") + "[model]\nmass_scale = 1.1\n")
    assert spec.config.physics == "jax"
    # the same spec text on another backend is another study (not resumed by the other)
    monkeypatch.setattr(physics, "warp_missing", lambda: "no GPU")
    here = sweep.load_spec(SPEC.format(extra=""))
    assert here.config.physics == "jax" and here.to_json() == warp.to_json()
    assert sweep.study_hash(here) != sweep.study_hash(warp)


def test_resolve_names_the_field():
    with pytest.raises(ConfigError, match=r"simulation\.physics = 'gpu' must be one of "
                                          r"\['jax', 'warp', 'auto'\]"):
        physics.resolve("gpu")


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
    # (the same program op for op: traced, not compiled, which would cost ~40 s here)
    with jax.enable_x64(False):
        a = jax.make_jaxpr(plant.physics_step)(plant.d0)
        b = jax.make_jaxpr(lambda d: mjx.step(plant.mx, d))(plant.d0)
    assert len(a.eqns) > 100 and str(a) == str(b)
    assert len(a.consts) == len(b.consts)  # (and the same model in it)
    for x, y in zip(a.consts, b.consts):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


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
