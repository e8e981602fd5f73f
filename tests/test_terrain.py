"""The terrain step (ModelError.step_height, capjax.perturb): a box geom placed per cell
through the mjx.Model, against C MuJoCo with the same box placed by hand; height 0 is the
robot without it; no recompilation per height; spec keys and errors; and the closed loop
walking onto a 2 cm step.

Cost on a 2-core CPU: the physics test compiles a 3-world float64 scan of 80 MJX steps
(38 s on an idle machine, 70-100 s shared); the closed-loop test one 3-world loop of
1.8 s (float32; 38 s idle, about 100 s shared); the rest is host-side.
"""

import copy

import numpy as np
import pytest

from capjax import perturb
from capjax.errors import ConfigError

#: max |qpos| difference (rad, m) over 80 steps, MJX float64 against C MuJoCo.
QPOS_TOL = 1e-9
PHYS_STEPS = 80
DROP = 0.03        # m, the robot starts this high above the floor, and falls onto it
HEIGHTS = (0.0, 0.01, 0.02)


def _stack(items):
    import jax
    import jax.numpy as jnp
    return jax.tree_util.tree_map(lambda *x: jnp.asarray(x), *items)


def _boxes(r, ix, heights, margin=0.05):
    """The StepState of each height under the left foot (0: out of the way)."""
    import jax.numpy as jnp
    import mujoco
    d = mujoco.MjData(r.mj_model)
    d.qpos[:] = r.qpos0
    mujoco.mj_kinematics(r.mj_model, d)
    sole = [d.site_xpos[int(r.site_id[s])][:2] for s in r.sole_sites]
    out = []
    for h in heights:
        if h == 0.0:
            out.append(perturb.step_away(jnp.float64))
            continue
        pos, size = perturb.step_box(jnp.asarray(h), jnp.asarray(margin), jnp.asarray(sole[0]),
                                     jnp.asarray(sole[1]), 0, ix)
        out.append(perturb.StepState(placed=jnp.asarray(True), pos=pos, size=size))
    return out


def test_batched_step_steps_as_c_mujoco_and_height_zero_is_the_robot_without_it():
    """A robot dropped from 3 cm onto a step under its left foot (heights 0, 1, 2 cm, one
    vmapped float64 MJX program) against C MuJoCo stepping the MjModel with the same box
    placed by hand; height 0 (the box out of the way) against the robot's own model
    without a box, in C MuJoCo bit for bit and in MJX to the same tolerance; other heights
    run in the same program; the estimator reads the step's contacts as the left sole's."""
    import jax
    import jax.numpy as jnp
    import mujoco

    from capjax import robots
    from capjax._mjx import mjx
    from capjax.wholebody import estimation as est_lib
    r0 = robots.load_robot("chidori")
    r = robots.with_step(r0)
    m = r.mj_model
    ix = perturb.ModelIndex.from_robot(r)
    assert ix.step_geom == m.ngeom - 1
    t = np.arange(PHYS_STEPS) * m.opt.timestep
    ctrls = np.asarray(r.ctrl0)[None] + 0.05 * np.sin(2 * np.pi * 5.0 * t)[:, None]
    q0 = np.array(r.qpos0)
    q0[r.root_qpos_adr + 2] += DROP

    def c_run(model):
        d = mujoco.MjData(model)
        d.qpos[:] = q0
        d.ctrl[:] = r.ctrl0
        mujoco.mj_forward(model, d)
        out = []
        for c in ctrls:
            d.ctrl[:] = c
            mujoco.mj_step(model, d)
            out.append(d.qpos.copy())
        return np.asarray(out), d

    d = mujoco.MjData(m)
    d.qpos[:] = q0
    d.ctrl[:] = r.ctrl0
    mujoco.mj_forward(m, d)
    with jax.enable_x64(True):
        mx = mjx.put_model(m)
        dx = mjx.put_data(m, d)
        layout = est_lib.contact_layout(r, mx)
        est = est_lib.EstimatorConsts.from_robot(r)
        cs = jnp.asarray(ctrls)

        @jax.jit
        def run(steps):
            def one(st):
                mm = perturb.place_step(mx, st, ix)
                d1 = mjx.step(mm, dx.replace(ctrl=cs[0]))
                body = lambda dd, c: (lambda n: (n, n.qpos))(mjx.step(mm, dd.replace(ctrl=c)))
                dl, qs = jax.lax.scan(body, d1, cs[1:])
                e = est_lib.estimate(mm, dl, est, layout, 1.0)
                return jnp.concatenate([d1.qpos[None], qs]), e.sole_force, e.fall_contact
            return jax.vmap(one)(steps)

        boxes = _boxes(r, ix, HEIGHTS)
        q, force, fall = (np.asarray(x) for x in run(_stack(boxes)))
        run(_stack(_boxes(r, ix, (0.005, 0.015, 0.03))))  # other heights, the same program
        assert run._cache_size() == 1  # noqa: SLF001
    assert layout.left_step and len(layout.left_step) == len(layout.left)
    # (every slot of a fall geom with the step is a fall slot, as with the floor)
    with jax.enable_x64(True):
        slot_geoms = np.asarray(jax.jit(mjx.collision)(mx, dx)._impl.contact.geom)  # noqa: SLF001
    step_fall = [i for i, g in enumerate(slot_geoms) if ix.step_geom in g
                 and np.isin(g, r.fall_geom_ids).any()]
    assert step_fall and set(step_fall) <= set(layout.fall)
    q_plain, _ = c_run(r0.mj_model)
    q_away, _ = c_run(m)
    assert np.array_equal(q_plain, q_away), "the box out of the way changed C MuJoCo's physics"
    err0 = np.abs(q[0] - q_plain).max()
    assert err0 < QPOS_TOL, f"height 0 against the robot without a box: {err0:.3g}"
    for i, (h, b) in enumerate(zip(HEIGHTS, boxes)):
        mc = copy.deepcopy(m)
        perturb.place_step_host(mc, ix, np.asarray(b.pos), np.asarray(b.size))
        q_c, dc = c_run(mc)
        err = np.abs(q_c - q[i]).max()
        assert err < QPOS_TOL, f"height {h}: MJX vs C max |qpos error| = {err:.3g}"
        if h:
            # (the left foot stands on the box: the estimator's left sole force is C
            # MuJoCo's normal force of the contacts with the step)
            f_c, f6 = 0.0, np.zeros(6)
            for k in range(dc.ncon):
                if ix.step_geom in dc.contact[k].geom:
                    mujoco.mj_contactForce(mc, dc, k, f6)
                    f_c += f6[0]
            assert f_c > 0.05 * 9.81 * r.model_mass, f"height {h}: {f_c:.3g} N on the step"
            np.testing.assert_allclose(force[i, 0], f_c, rtol=1e-6)
            assert not fall[i]


# ---- spec keys and errors (no rollouts) --------------------------------------------------

SPEC = """
plant = "mjx"
[simulation]
duration = 2.0
[push]
magnitude = 0.0
onset = 1.2
[axes]
model.step_height = {values = [0.0, 0.02, 0.04]}
"""


def test_step_height_axis_and_table_build_the_cells_and_a_terrain_plant():
    from capjax.sweep import load_spec
    s = load_spec(SPEC + "[model]\nstep_margin = 0.2\n")
    assert s.config.terrain and s.has_errors
    g = s.grid()
    model, _ = g.errors(np.arange(g.n_cells))
    np.testing.assert_allclose(model.step_height, [0.0, 0.02, 0.04])
    np.testing.assert_allclose(model.step_margin, 0.2)
    # a fixed height in [model] too; no step: the plant without the box
    assert load_spec(SPEC.split("[axes]")[0] + "[model]\nstep_height = 0.01\n[axes]\n"
                     "direction = {values = [0.0]}\n").config.terrain
    assert not load_spec(SPEC.replace("model.step_height", "model.mass_scale")
                         .replace("0.0, 0.02, 0.04", "1.0, 1.1")).config.terrain


@pytest.mark.parametrize("edit, message", [
    ("[0.0, -0.02]", "ModelError.step_height = -0.02 must be finite and in [0, 0.2] m (a step "
                     "up under the next footstep; a step down is not modelled)"),
    ("[0.0, 0.5]", "ModelError.step_height = 0.5 must be finite and in [0, 0.2] m"),
    ("[0.0, nan]", "axes.model.step_height.values[1] = nan must be a finite number"),
])
def test_bad_step_heights_are_errors_naming_the_field(edit, message):
    from capjax.sweep import load_spec
    with pytest.raises(ConfigError) as e:
        load_spec(SPEC.replace("[0.0, 0.02, 0.04]", edit))
    assert message in str(e.value)


def test_step_fields_validate_and_need_a_terrain_plant():
    with pytest.raises(ConfigError, match="ModelError.step_margin = -0.1 must be finite and "
                                          "in \\[0, 1\\] m"):
        perturb.ModelError(step_margin=-0.1).validate()
    with pytest.raises(ConfigError, match="ModelError.step_known = 0.5 must be 0 or 1"):
        perturb.ModelError(step_known=0.5).validate()
    with pytest.raises(ConfigError, match="need plant = 'mjx'"):
        from capjax.sweep import load_spec
        load_spec(SPEC.replace('plant = "mjx"', 'plant = "lipm"'))


def test_step_box_covers_the_landing_and_stops_short_of_the_stance_foot():
    """The footprint rule of perturb.step_box: the landing sole plus the margin, towards
    the stance foot only to half way between the soles' inner edges."""
    import jax.numpy as jnp
    ix = perturb.ModelIndex(torso_body=0, root_body=0, robot_bodies=np.zeros(1, bool),
                            sole_geoms=np.zeros(0, np.int32), sole_centre=np.zeros((0, 3)),
                            step_geom=0, sole_rect=(0.11, 0.11, 0.065, 0.065))
    for side, land, stance in ((0, (0.0, 0.1), (0.0, -0.1)), (1, (0.2, -0.1), (0.0, 0.1))):
        pos, size = (np.asarray(x) for x in perturb.step_box(
            jnp.asarray(0.03), jnp.asarray(0.1), jnp.asarray(land), jnp.asarray(stance),
            side, ix))
        lo, hi = pos - size, pos + size
        np.testing.assert_allclose(hi[2], 0.03, atol=1e-7)
        np.testing.assert_allclose([lo[0], hi[0]], [land[0] - 0.21, land[0] + 0.21], atol=1e-7)
        out = 1.0 if side == 0 else -1.0
        edge_y = (hi[1], lo[1])[side]                           # the outer edge
        np.testing.assert_allclose(edge_y, land[1] + out * 0.165, atol=1e-7)
        inner_y = (lo[1], hi[1])[side]                          # stops at the mid line
        np.testing.assert_allclose(inner_y, 0.0, atol=1e-7)


# ---- the closed loop -----------------------------------------------------------------------

STAND = 0.5     # s of standing before the first lift-off (the left foot's)
ONSET = 0.8     # s, the (zero) push's onset: the left foot is about 4 cm up


def test_the_robot_walks_onto_a_2cm_step():
    """Unpushed stepping on the spot, in one program: no step, a 2 cm step the controller
    is not told, and one it is told (step_known). The step appears under the left foot's
    nominal landing once the foot clears it after the onset (until then the three cells
    are the same rollout); the foot touches down on it (measured contact; untold, earlier
    than on the floor: the swing aims at z = 0), stands on it and carries load, and the
    told robot does not fall. Reversing the cells reverses the results, in the same
    compiled program. A plant built without the step refuses a step height."""
    import jax
    import jax.numpy as jnp

    import capjax as cj
    from capjax.plants import mjx as pm
    errs = [perturb.ModelError(), perturb.ModelError(step_height=0.02),
            perturb.ModelError(step_height=0.02, step_known=1.0)]
    with jax.enable_x64(False):
        plant = pm.MjxPlant("chidori", terrain=True)
        cfg = pm.MjxConfig(duration=1.8, standing_time=STAND, record_trajectory=True)
        roll = plant.rollout_fn(cfg)
        p, g = plant.default_params(), plant.default_gait()
        f32 = lambda x: jnp.asarray([x] * 3, jnp.float32)  # noqa: E731
        push = cj.Push(magnitude=f32(0.0), direction=f32(0.0), onset=f32(ONSET),
                       duration=f32(0.1), height=f32(1.0))
        run = jax.jit(jax.vmap(lambda q, e: roll(p, g, q, e)))
        rec, tr = run(push, _stack(errs))
        rec_r, _ = run(push, _stack(errs[::-1]))
        assert run._cache_size() == 1  # noqa: SLF001
        with pytest.raises(ConfigError, match="ModelError.step_height = 0.02 m needs the "
                                              "terrain step in the model"):
            pm.MjxPlant("chidori").rollout_fn(cfg)(p, g, cj.Push(
                magnitude=0.0, direction=0.0, onset=ONSET, duration=0.1, height=1.0),
                perturb.ModelError(step_height=0.02))
    tr = {k: np.asarray(v) for k, v in tr.items()}
    t = tr["time"][0]
    placed = tr["step_placed"]
    assert not placed[0].any(), "height 0 placed a step"
    k = int(np.argmax(placed[1]))
    assert (placed[1:, k].all() and not placed[1:, k - 1].any() and placed[1:, -1].all()
            and t[k] >= ONSET - 1e-6)
    # the same rollout until the step is placed
    for i in (1, 2):
        np.testing.assert_array_equal(tr["qpos"][i, :k + 1], tr["qpos"][0, :k + 1])
    lo = tr["step_pos"][1, -1] - tr["step_size"][1, -1]
    hi = tr["step_pos"][1, -1] + tr["step_size"][1, -1]
    np.testing.assert_allclose(hi[2], 0.02, atol=1e-6)
    sole0 = np.asarray(plant.sole0)
    assert lo[0] < sole0[0, 0] < hi[0] and lo[1] < sole0[0, 1] < hi[1] < 0.3
    assert lo[1] > sole0[1, 1] + 0.065, "the step reaches under the stance foot"
    weight = 9.81 * plant.robot.model_mass
    t_td = []
    for i, z_ground in ((0, 0.0), (1, 0.02), (2, 0.02)):
        td = np.nonzero(tr["touchdown"][i])[0]
        assert len(td) >= 1, f"cell {i}: no touchdown"
        j = td[0]
        t_td.append(t[j])
        assert t[j] > STAND and tr["support"][i, j] == 1  # (the left foot's landing)
        z = tr["sole_pos"][i, j, 0, 2]
        assert abs(z - z_ground) < 0.005, f"cell {i}: touched down at z = {z:.4f} m"
        if i != 1:  # (standing on it at the end, loaded; the untold robot: see the README)
            assert abs(tr["sole_pos"][i, -1, 0, 2] - z_ground) < 0.005
            assert tr["sole_force"][i, -1, 0] > 0.05 * weight
            assert not np.asarray(rec.fell)[i] and not np.asarray(rec.diverged)[i]
    assert t_td[1] < t_td[0], "the untold foot did not meet the step early"
    for f in ("fell", "slip", "zmp_error", "forward_distance"):
        np.testing.assert_array_equal(np.asarray(getattr(rec_r, f)),
                                      np.asarray(getattr(rec, f))[::-1], err_msg=f)
