"""Issue 21.8: API misuse gets an error naming the argument (ArgumentError, a CapjaxError and
TypeError) or the field (ConfigError), not a raw JAX or Python error from deep inside.

Each check happens before anything is traced or compiled.
"""

import jax.numpy as jnp
import numpy as np
import pytest

import capjax as cj
from capjax import sweep
from capjax.errors import ArgumentError, CapjaxError, ConfigError

P, G = cj.ControllerParams(), cj.GaitParams()
CFG = cj.LipmConfig(dt=0.01, duration=2.0)


def _pushes(n, **over):
    base = dict(magnitude=jnp.zeros(n), direction=jnp.zeros(n), onset=jnp.ones(n),
                duration=jnp.full(n, 0.1), height=jnp.ones(n))
    base.update(over)
    return cj.Push(**base)


def test_a_string_push_magnitude_names_the_field():
    with pytest.raises(ConfigError, match=r"Push\.magnitude = '300' must be a number"):
        cj.simulate(P, G, cj.Push(magnitude="300"), CFG)
    with pytest.raises(ConfigError, match=r"ControllerParams\.t_min = None must be a number"):
        cj.simulate(P.replace(t_min=None), G, cj.Push(), CFG)
    with pytest.raises(ConfigError, match=r"GaitParams\.step_time = \['1.2'\]"):
        G.replace(step_time=["1.2"]).validate()


@pytest.mark.parametrize("args,needle", [
    ((P, G, None, CFG), r"simulate\(push=\.\.\.\) takes a capjax\.Push, got NoneType"),
    ((G, P, cj.Push(), CFG), r"simulate\(params=\.\.\.\) takes a capjax\.ControllerParams, got "
                             r"GaitParams \(arguments in the wrong order\? the order is params, "
                             r"gait, push, config\)"),
    ((P, cj.Push(), G, CFG), r"simulate\(gait=\.\.\.\) takes a capjax\.GaitParams, got Push"),
    ((P, G, cj.Push(), {"dt": 0.01}), r"simulate\(config=\.\.\.\) takes a capjax\.LipmConfig, "
                                      r"got dict"),
])
def test_wrong_or_swapped_arguments_of_simulate(args, needle):
    with pytest.raises(ArgumentError, match=needle) as e:
        cj.simulate(*args)
    assert isinstance(e.value, TypeError) and isinstance(e.value, CapjaxError)


def test_simulate_batch_arguments():
    with pytest.raises(ArgumentError, match=r"simulate_batch\(pushes=\.\.\.\) takes a capjax\.Push"):
        cj.simulate_batch(P, G, None, CFG)
    with pytest.raises(ArgumentError, match=r"pushes\.magnitude has 4, pushes\.direction has 3"):
        cj.simulate_batch(P, G, _pushes(4, direction=jnp.zeros(3)), CFG)
    with pytest.raises(ArgumentError, match=r"pushes\.direction, pushes\.onset, pushes\.duration,"
                                            r" pushes\.height are scalars"):
        cj.simulate_batch(P, G, cj.Push(magnitude=jnp.zeros(4)), CFG)
    params = P.replace(stride_limits=P.stride_limits.replace(forward=jnp.full(5, 0.3)))
    with pytest.raises(ArgumentError, match=r"params\.stride_limits\.forward has 5"):
        cj.simulate_batch(params, G, _pushes(4), CFG,
                          params_axes=cj.batch_axes(P, "stride_limits.forward"))


@pytest.mark.parametrize("source", [42, None, 3.5, b"name = 'x'"])
def test_load_spec_of_something_that_is_not_a_spec(source):
    with pytest.raises(ArgumentError, match=r"load_spec\(source=.*\): a spec source is a "
                                            r"\.toml/\.yaml path, a TOML string or a mapping"):
        sweep.load_spec(source)


def test_run_sweep_of_a_path():
    with pytest.raises(ArgumentError, match=r"run_sweep\(spec=\.\.\.\) takes a SweepSpec, got "
                                            r"str 'file\.toml': load it first"):
        cj.run_sweep("file.toml")
    with pytest.raises(ArgumentError, match=r"run_boundary\(spec=\.\.\.\) takes a SweepSpec"):
        cj.run_boundary({"name": "x"})


def test_configs_name_wrongly_typed_fields():
    with pytest.raises(ConfigError, match=r"LipmConfig\.dt = '0\.01' must be a number"):
        cj.LipmConfig(dt="0.01")
    from capjax.plants.mjx import MjxConfig
    with pytest.raises(ConfigError, match=r"MjxConfig\.ik_iterations = 2\.5 must be an integer"):
        MjxConfig(ik_iterations=2.5)
    with pytest.raises(ConfigError, match=r"MjxConfig\.zmp_feedback = nan must be >= 0"):
        MjxConfig(zmp_feedback=float("nan"))
    MjxConfig(zmp_feedback=None)  # None: the robot's value


def test_a_valid_call_still_runs():
    rec, _ = cj.simulate(P, G, cj.Push(magnitude=np.float32(100.0)),
                         cj.LipmConfig(dt=0.01, duration=1.5))
    assert not bool(rec.fell)
