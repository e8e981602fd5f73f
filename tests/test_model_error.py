"""The robot's model errors (capjax.perturb.ModelError): batched physics against C MuJoCo,
no recompilation per value in a sweep, spec axes and errors (the identity error in the
closed loop: test_model_error_loop.py).

Cost on a 2-core CPU: the physics test compiles a 12-world float64 scan of 50 MJX steps
(about 90 s); the sweep test one 4-world closed-loop chunk program (float32).
"""

import copy

import numpy as np
import pytest

from capjax import perturb
from capjax.errors import ConfigError

#: max |qpos| difference (rad, m) after 50 steps, MJX float64 against C MuJoCo (measured:
#: 2e-15); the cells differ from the unperturbed one by 1e-6 or more.
QPOS_TOL = 1e-10
PHYS_STEPS = 50

#: One cell per field (each alone), and two with several at once.
ERRORS = [
    perturb.ModelError(),
    perturb.ModelError(mass_scale=1.3),
    perturb.ModelError(torso_mass_scale=0.7),
    perturb.ModelError(torso_com_x=0.04),
    perturb.ModelError(torso_com_y=-0.03),
    perturb.ModelError(torso_com_z=0.05),
    perturb.ModelError(friction_scale=0.2),
    perturb.ModelError(kp_scale=0.6),
    perturb.ModelError(kv_scale=2.0),
    perturb.ModelError(damping_scale=20.0),
    perturb.ModelError(armature_scale=0.3),
    perturb.ModelError(sole_scale=0.7),
    perturb.ModelError(floor_pitch=0.05),
    perturb.ModelError(floor_roll=-0.04),
    perturb.ModelError(mass_scale=0.9, torso_com_x=-0.02, friction_scale=0.5, kp_scale=1.4,
                       kv_scale=0.7, damping_scale=3.0, armature_scale=2.0, sole_scale=1.2,
                       floor_pitch=-0.03, floor_roll=0.02),
]


def _stack(items):
    import jax
    import jax.numpy as jnp
    return jax.tree_util.tree_map(lambda *x: jnp.asarray(x), *items)


def test_batched_model_error_steps_as_c_mujoco_with_the_edited_model():
    """Cell by cell: one vmapped MJX program over 15 ModelErrors (float64) against C
    MuJoCo stepping a copy of the MjModel edited by apply_model_host, under the same
    servo targets (a 5 Hz wiggle about the standing posture, 0.1 s)."""
    import jax
    import jax.numpy as jnp
    import mujoco

    from capjax import robots
    from capjax._mjx import mjx
    r = robots.load_robot("chidori")
    m = r.mj_model
    ix = perturb.ModelIndex.from_robot(r)
    t = np.arange(PHYS_STEPS) * m.opt.timestep
    ctrls = np.asarray(r.ctrl0)[None] + 0.05 * np.sin(2 * np.pi * 5.0 * t)[:, None]
    d = mujoco.MjData(m)
    d.qpos[:] = r.qpos0
    d.ctrl[:] = r.ctrl0
    mujoco.mj_forward(m, d)
    with jax.enable_x64(True):
        mx = mjx.put_model(m)
        dx = mjx.put_data(m, d)
        cs = jnp.asarray(ctrls)

        @jax.jit
        def run(errs):
            def one(e):
                mm = perturb.apply_model(mx, e, ix)
                d1 = mjx.step(mm, dx.replace(ctrl=cs[0]))  # (then MJX's own contact dtypes)
                body = lambda dd, c: (lambda n: (n, n.qpos))(mjx.step(mm, dd.replace(ctrl=c)))
                return jnp.concatenate([d1.qpos[None], jax.lax.scan(body, d1, cs[1:])[1]])
            return jax.vmap(one)(errs)

        q = np.asarray(run(_stack(ERRORS)))
        # other values, the same program
        run(_stack([e.replace(mass_scale=1.05) for e in ERRORS]))
        assert run._cache_size() == 1  # noqa: SLF001
    for i, e in enumerate(ERRORS):
        mc = copy.deepcopy(m)
        perturb.apply_model_host(mc, e, ix)
        dc = mujoco.MjData(mc)
        dc.qpos[:] = r.qpos0
        dc.ctrl[:] = r.ctrl0
        mujoco.mj_forward(mc, dc)
        q_c = []
        for c in ctrls:
            dc.ctrl[:] = c
            mujoco.mj_step(mc, dc)
            q_c.append(dc.qpos.copy())
        err = np.abs(np.asarray(q_c) - q[i]).max()
        assert err < QPOS_TOL, f"cell {i} ({e}): MJX vs C max |qpos error| = {err:.3g}"
        if i:
            moved = np.abs(q[i] - q[0]).max()
            assert moved > 1e-6, f"cell {i} ({e}) is the unperturbed physics ({moved:.3g})"


# ---- spec axes and errors (no rollouts) ------------------------------------------------------

SPEC = """
plant = "mjx"
[simulation]
duration = 2.0
[push]
magnitude = 0.0
onset = 1.2
[axes]
model.mass_scale = {values = [1.0, 1.2]}
"model.torso_com_x" = {start = -0.02, stop = 0.02, num = 3}
"sensing.com" = {values = [0.0, 0.01]}
"""


def test_model_and_sensing_axes_build_the_cells_errors():
    from capjax.sweep import load_spec
    s = load_spec(SPEC + "[model]\nkp_scale = 0.8\n")
    assert [a.name for a in s.axes] == ["model.mass_scale", "model.torso_com_x", "sensing.com"]
    g = s.grid()
    model, noise = g.errors(np.arange(g.n_cells))
    np.testing.assert_allclose(model.mass_scale, np.repeat([1.0, 1.2], 6))
    np.testing.assert_allclose(model.torso_com_x, np.tile(np.repeat([-0.02, 0.0, 0.02], 2), 2))
    np.testing.assert_allclose(noise.com, np.tile([0.0, 0.01], 6))
    np.testing.assert_allclose(model.kp_scale, 0.8)   # the [model] table, in every cell
    np.testing.assert_allclose(model.friction_scale, 1.0)


def test_delay_axes_are_batched_in_delay_lines_as_long_as_the_largest():
    """``sensing.delay`` / ``sensing.actuation_delay`` axes are SensorNoise leaves (no
    program per value); the spec sizes the loop's delay lines to the largest of them and
    of the [sensing] table."""
    from capjax.sweep import load_spec
    text = SPEC.replace('"sensing.com" = {values = [0.0, 0.01]}',
                        '"sensing.delay" = {values = [0, 2, 5]}')
    s = load_spec(text + "[sensing]\nactuation_delay = 3\n")
    assert s.config.mjx.delay_capacity == 5
    g = s.grid()
    _, noise = g.errors(np.arange(g.n_cells))
    np.testing.assert_allclose(noise.delay, np.tile([0, 2, 5], 6))
    np.testing.assert_allclose(noise.actuation_delay, 3)
    assert load_spec(text.replace("[0, 2, 5]", "[0, 1]") + "[sensing]\nactuation_delay = 7\n"
                     ).config.mjx.delay_capacity == 7
    assert load_spec(SPEC).config.mjx.delay_capacity == 0  # (no delay: the old program)


@pytest.mark.parametrize("edit, message", [
    (("[1.0, 1.2]", "[-0.5, 1.2]"), "ModelError.mass_scale = -0.5 must be finite and in (0, 10]"),
    (("model.mass_scale", "model.friction_scale"), None),
    (("model.mass_scale", "model.mass"), "unknown axis 'model.mass'"),
    (('"sensing.com" = {values = [0.0, 0.01]}', '"sensing.com" = {values = [-0.01]}'),
     "SensorNoise.com = -0.01 must be finite and in [0, inf) m"),
    (("duration = 2.0", "duration = 2.0\nsensing_delay = 1.5"),
     "simulation.sensing_delay = 1.5 must be an integer"),
    (("duration = 2.0", "duration = 2.0\nactuation_delay = -1"),
     "actuation_delay = -1 must be an integer number of control ticks in [0, 100]"),
    (('plant = "mjx"', 'plant = "lipm"'), "need plant = 'mjx'"),
    (('"sensing.com" = {values = [0.0, 0.01]}', '"sensing.delay" = {values = [0, 1.5]}'),
     "axes.sensing.delay = 1.5 must be an integer number of control ticks in [0, 100]"),
    (('"sensing.com" = {values = [0.0, 0.01]}', '"sensing.delay" = {values = [1.5, 2]}'),
     "SensorNoise.delay = 1.5 must be an integer number of control ticks"),
    (('"sensing.com" = {values = [0.0, 0.01]}', '"sensing.actuation_delay" = {values = [101]}'),
     "axes.sensing.actuation_delay = 101 must be an integer number of control ticks in "
     "[0, 100]"),
])
def test_bad_values_are_errors_naming_the_field(edit, message):
    from capjax.sweep import load_spec
    text = SPEC.replace(*edit)
    if message is None:  # friction 0 is refused, 0.1 taken
        load_spec(text.replace("[1.0, 1.2]", "[0.1, 1.2]"))
        text, message = (text.replace("[1.0, 1.2]", "[0.0, 1.2]"),
                         "ModelError.friction_scale = 0 must be finite and in (0, 10]")
    with pytest.raises(ConfigError) as e:
        load_spec(text)
    assert message in str(e.value)


def test_model_error_validate_rejects_each_bad_field():
    for k, v in (("mass_scale", 0.0), ("torso_mass_scale", -1.0), ("kp_scale", 0.0),
                 ("kv_scale", np.nan), ("torso_com_z", 0.8), ("sole_scale", 0.1),
                 ("damping_scale", -1.0)):
        with pytest.raises(ConfigError, match=f"ModelError.{k} = "):
            perturb.ModelError(**{k: v}).validate()
    with pytest.raises(ConfigError, match="SensorNoise.seed = 1.5 must be an integer"):
        perturb.SensorNoise(seed=1.5).validate()


def test_the_estimator_keeps_the_nominal_models_com():
    """believed_com of a state of the edited robot (torso COM moved, masses scaled) is the
    COM and COM velocity that C MuJoCo's nominal model gives at the same qpos and qvel
    (``subtree_com`` and ``subtree_linvel`` of the root), not the simulated one."""
    import jax
    import mujoco

    from capjax import robots
    from capjax._mjx import mjx
    r = robots.load_robot("chidori")
    m = r.mj_model
    ix = perturb.ModelIndex.from_robot(r)
    rng = np.random.default_rng(0)
    qpos = np.array(r.qpos0)
    qpos[7:] += rng.uniform(-0.2, 0.2, m.nq - 7)
    qvel = rng.uniform(-1.0, 1.0, m.nv)
    e = perturb.ModelError(mass_scale=1.2, torso_mass_scale=0.8, torso_com_x=0.05,
                           torso_com_z=-0.04)

    def state(model):
        d = mujoco.MjData(model)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(model, d)
        mujoco.mj_subtreeVel(model, d)
        return d

    mc = copy.deepcopy(m)
    perturb.apply_model_host(mc, e, ix)
    sim, nom = state(mc), state(m)
    with jax.enable_x64(True):
        com, vel = perturb.believed_com(mjx.put_model(m), mjx.put_data(mc, sim), ix)
    root = ix.root_body
    np.testing.assert_allclose(np.asarray(com), nom.subtree_com[root], atol=1e-12)
    np.testing.assert_allclose(np.asarray(vel), nom.subtree_linvel[root], atol=1e-12)
    assert np.abs(sim.subtree_com[root] - nom.subtree_com[root]).max() > 5e-3


def test_a_replay_refuses_cells_with_robot_errors():
    from capjax import render
    from capjax.sweep import load_spec
    with pytest.raises(ConfigError, match="axes.model.mass_scale, axes.model.torso_com_x, "
                                          "axes.sensing.com: replaying a cell"):
        render.spec_cell(load_spec(SPEC), 0)
    with pytest.raises(ConfigError, match=r"\[model\]: replaying a cell"):
        render.spec_cell(load_spec(SPEC.split("[axes]")[0] + "[model]\nkp_scale = 0.8\n"
                                   "[axes]\ndirection = {values = [0.0]}\n"), 0)
    render.spec_cell(load_spec(SPEC.split("[axes]")[0] + "[axes]\ndirection = {values = [0.0]}\n"), 0)


SWEEP = """
plant = "mjx"
[simulation]
duration = 1.2
[push]
duration = 0.1
onset = 1.05
impulse = 10.0
[axes]
direction = {values = [0.0, 90.0]}
"""


def test_a_sweep_over_model_values_compiles_once_and_its_identity_cells_match():
    """Two sweeps over different mass scales run in one compiled chunk program (the
    runner's compile log grows by one); their identity cells, from the same program, are
    equal, the others differ. (That the identity error is the loop without errors, to
    float32 rounding: test_model_error_loop.py, at the rollout function.)"""
    import capjax as cj
    from capjax.sweep import runner
    n0 = len(runner._COMPILE_LOG)  # noqa: SLF001
    a = cj.run_sweep(cj.load_spec(SWEEP + 'model.mass_scale = {values = [1.0, 1.3]}\n'),
                     chunk=4, progress=False)
    b = cj.run_sweep(cj.load_spec(SWEEP + 'model.mass_scale = {values = [0.7, 1.0]}\n'),
                     chunk=4, progress=False)
    assert len(runner._COMPILE_LOG) == n0 + 1  # noqa: SLF001
    ref = a.sel({"model.mass_scale": 1.0})
    for k in ("forward_distance", "zmp_error", "ang_mom_max", "slip", "margin"):
        np.testing.assert_allclose(b[k].sel({"model.mass_scale": 1.0}).values, ref[k].values,
                                   rtol=1e-6, atol=1e-7, err_msg=k)
    # (the 1.3 x heavier robot: +2.0 % measured against the loop without errors, 19 times
    # the identity cells' rounding there)
    heavy = a["ang_mom_max"].sel({"model.mass_scale": 1.3}).values
    assert np.abs(heavy / ref["ang_mom_max"].values - 1.0).max() > 0.01
    light = b["ang_mom_max"].sel({"model.mass_scale": 0.7}).values
    assert np.abs(light / ref["ang_mom_max"].values - 1.0).max() > 0.01


def test_tuning_refuses_specs_with_robot_errors():
    import capjax as cj
    text = (SWEEP + 'model.mass_scale = {values = [1.0, 1.3]}\n[tune]\nsteps = 2\n'
            '[tune.params]\n"stride_limits.forward" = {low = 0.2, high = 0.4}\n')
    with pytest.raises(ConfigError, match="tuning against them is not supported yet"):
        cj.load_tune_spec(text)
    cj.load_tune_spec(text.replace('model.mass_scale = {values = [1.0, 1.3]}\n', ''))
