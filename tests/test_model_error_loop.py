"""The robot's model errors in the closed loop (capjax.perturb.ModelError): the identity
error and zero noise give today's rollout, other values run in the same compiled program
(split from test_model_error.py so its two closed-loop compilations run beside that file's
in the other pytest worker). Cost on a 2-core CPU: two 2-world closed loops of 50 ticks."""

import numpy as np

from capjax import perturb


def _stack(items):
    import jax
    import jax.numpy as jnp
    return jax.tree_util.tree_map(lambda *x: jnp.asarray(x), *items)


def test_identity_is_todays_rollout_and_values_do_not_recompile():
    """The closed loop with the identity ModelError and zero noise gives the records and
    states of the loop without them (to float32 rounding); other values run in the same
    compiled program and change the physics."""
    import jax
    import jax.numpy as jnp

    import capjax as cj
    with jax.enable_x64(False):
        from capjax.plants import mjx as pm
        plant = pm.MjxPlant("chidori")
        roll = plant.rollout_fn(pm.MjxConfig(duration=0.1, record_trajectory=True))
        p = plant.default_params()
        g = plant.default_gait()
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        push = cj.Push(magnitude=f32([0.0, 0.0]), direction=f32([0.0, 0.0]),
                       onset=f32([0.02, 0.02]), duration=f32([0.05, 0.05]),
                       height=f32([1.0, 1.0]))
        none = jax.jit(jax.vmap(lambda q: roll(p, g, q)))
        with_err = jax.jit(jax.vmap(lambda q, e, n: roll(p, g, q, e, n)))
        ident = _stack([perturb.ModelError()] * 2)
        quiet = _stack([perturb.SensorNoise()] * 2)
        rec0, tr0 = none(push)
        rec1, tr1 = with_err(push, ident, quiet)
        moved = _stack([perturb.ModelError(mass_scale=1.2), perturb.ModelError(kp_scale=0.5)])
        rec2, tr2 = with_err(push, moved, quiet)
        assert with_err._cache_size() == 1  # noqa: SLF001
    # (float32 rounding of a batched model against a closed-over one: the states agree to
    # 1e-6, the contact forces' ZMP, from an unconverged 4-iteration solver, to 3e-5 m)
    for k, tol in (("qpos", 1e-5), ("com", 1e-5), ("ctrl", 1e-5), ("zmp_meas", 1e-4)):
        np.testing.assert_allclose(np.asarray(tr1[k]), np.asarray(tr0[k]), atol=tol,
                                   err_msg=k)
    for f in ("fell", "diverged", "slip", "zmp_error"):
        np.testing.assert_allclose(np.asarray(getattr(rec1, f)), np.asarray(getattr(rec0, f)),
                                   atol=1e-6, err_msg=f)
    assert np.abs(np.asarray(tr2["qpos"]) - np.asarray(tr0["qpos"])).max() > 1e-4


