"""Bad input gets a clear error naming the field; batching and jit over parameters."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax as cj

CFG = cj.LipmConfig(dt=0.01, duration=2.0, dtype="float32")


@pytest.mark.parametrize("make,field", [
    (lambda: cj.ControllerParams(sole=cj.SoleGeometry(front=-0.1)), "SoleGeometry.front"),
    (lambda: cj.ControllerParams(sole=cj.SoleGeometry(margin_inner=0.2)), "SoleGeometry.margin_inner"),
    (lambda: cj.ControllerParams(t_min=1.5), "ControllerParams.t_min"),
    (lambda: cj.ControllerParams(mass=float("nan")), "ControllerParams.mass"),
    (lambda: cj.ControllerParams(stride_limits=cj.StrideLimits(outward=0.1, inward=0.2)),
     "StrideLimits.outward"),
])
def test_bad_controller_params(make, field):
    with pytest.raises(cj.ConfigError, match=field.replace(".", r"\.")) as e:
        make().validate(cj.GaitParams())
    assert "must be" in str(e.value)


@pytest.mark.parametrize("ds", [1.0, -0.1, 1.5])
def test_double_support_ratio_range(ds):
    with pytest.raises(cj.ConfigError, match=r"GaitParams\.ds_ratio.*\[0, 1\)"):
        cj.ControllerParams().validate(cj.GaitParams(ds_ratio=ds))


def test_t_min_above_step_time_names_both():
    with pytest.raises(cj.ConfigError, match=r"t_min = 1\.5.*step_time"):
        cj.simulate(cj.ControllerParams(t_min=1.5), cj.GaitParams(step_time=1.2), cj.Push(), CFG)


@pytest.mark.parametrize("field", ["magnitude", "direction", "onset", "duration"])
def test_nan_push_is_an_error(field):
    push = cj.Push(**{field: float("nan")})
    with pytest.raises(cj.ConfigError, match=f"Push.{field}"):
        cj.simulate(cj.ControllerParams(), cj.GaitParams(), push, CFG)


def test_nan_in_a_batch_of_pushes_is_an_error():
    push = cj.Push(magnitude=jnp.array([10.0, np.nan]), direction=jnp.zeros(2),
                   onset=jnp.ones(2), duration=jnp.full(2, 0.1), height=jnp.ones(2))
    with pytest.raises(cj.ConfigError, match="Push.magnitude = nan"):
        cj.simulate_batch(cj.ControllerParams(), cj.GaitParams(), push, CFG)


def test_negative_duration_and_bad_config():
    with pytest.raises(cj.ConfigError, match="Push.duration"):
        cj.Push(duration=-0.1).validate()
    with pytest.raises(cj.ConfigError, match="LipmConfig.dt"):
        cj.LipmConfig(dt=0.0)


def test_vmap_over_parameters_and_pushes():
    """One call batches stride limits alongside pushes; a longer forward reach never hurts."""
    fwd = jnp.array([0.15, 0.25, 0.35, 0.45])
    p = cj.ControllerParams(stride_limits=cj.StrideLimits(forward=fwd))
    push = cj.Push(magnitude=jnp.full(4, 650.0), direction=jnp.zeros(4), onset=jnp.full(4, 0.9),
                   duration=jnp.full(4, 0.1), height=jnp.ones(4))
    axes = cj.batch_axes(p, "stride_limits.forward")
    rec, _ = jax.jit(cj.simulate_batch, static_argnames=("config", "params_axes"))(
        p, cj.GaitParams(), push, CFG, params_axes=axes)
    ok = ~np.asarray(rec.fell)
    assert ok[-1] and not ok[0]
    assert np.all(np.diff(ok.astype(int)) >= 0)
    # and the same as running each on its own
    for i in range(4):
        pi = cj.ControllerParams(stride_limits=cj.StrideLimits(forward=float(fwd[i])))
        qi = cj.Push(magnitude=650.0, direction=0.0, onset=0.9, duration=0.1)
        r1, _ = jax.jit(cj.simulate, static_argnames="config")(pi, cj.GaitParams(), qi, CFG)
        np.testing.assert_allclose(r1.margin, rec.margin[i], rtol=1e-5, atol=1e-6)
