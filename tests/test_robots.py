"""Robot models and loader: spec consistency, standing under position servos, MJX vs C.

C MuJoCo is the oracle. MJX is compiled once per robot (about 20 s each on a 2-core CPU).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from capjax import robots
from capjax.bench import c_pushed_qpos
from capjax.errors import ConfigError, RobotModelError

ROBOT_NAMES = ("chidori", "jaxon")

# MJX (float32, JAX on CPU) vs C MuJoCo (float64), 50 steps from the nominal pose with a
# 0.05 rad, 5 Hz ctrl perturbation: measured max |qpos error| 3.1e-7 (chidori) and
# 1.8e-7 (jaxon), i.e. float32 rounding. Tolerance set a few times above.
MJX_QPOS_TOL = 2e-6
MJX_STEPS = 50


@pytest.fixture(scope="module", params=ROBOT_NAMES)
def robot(request) -> robots.Robot:
    return robots.load_robot(request.param)


def _kinematics(robot: robots.Robot, qpos: np.ndarray) -> mujoco.MjData:
    d = mujoco.MjData(robot.mj_model)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(robot.mj_model, d)
    mujoco.mj_comPos(robot.mj_model, d)
    return d


def _cross2(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _convex_hull(pts: np.ndarray) -> np.ndarray:
    """Counter-clockwise hull of 2-D points (monotone chain)."""
    pts = sorted(map(tuple, pts))

    def half(points):
        out: list[tuple[float, float]] = []
        for p in points:
            while len(out) >= 2 and _cross2(np.subtract(out[-1], out[-2]),
                                             np.subtract(p, out[-2])) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(pts[::-1]))


def _inside(hull: np.ndarray, p: np.ndarray, margin: float) -> bool:
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        edge, rel = b - a, p - a
        if _cross2(edge, rel) / np.linalg.norm(edge) < margin:
            return False
    return True


# --------------------------------------------------------------------------------------
def test_available_robots():
    assert set(ROBOT_NAMES) <= set(robots.available_robots())


def test_spec_matches_model(robot):
    m = robot.mj_model
    assert robot.model_mass == pytest.approx(robot.mass, rel=0.02)
    assert robot.model_height == pytest.approx(robot.height, rel=0.05)
    assert robot.model_com_height == pytest.approx(robot.com_height, abs=0.02)
    assert len(robot.left_leg) == len(robot.right_leg) == 6
    for i, n in enumerate(robot.joint_names):
        j = robot.joint_id[i]
        assert m.joint(j).name == n
        assert robot.qpos_adr[i] == m.jnt_qposadr[j]
        assert robot.dof_adr[i] == m.jnt_dofadr[j]
        assert m.actuator_trnid[robot.actuator_id[i], 0] == j
        assert m.jnt_limited[j]
    for n, s in robot.site_id.items():
        assert m.site(s).name == n
    for n, b in robot.body_id.items():
        assert m.body(b).name == n
    for role, n in robot.sensors.items():
        assert m.sensor(n).adr == robot.sensor_adr[role]
    # contact sets: soles only on the sole bodies, fall geoms only on fall bodies
    for side, ids in zip(("left", "right"), robot.sole_geom_ids):
        assert len(ids) >= 1
        assert {m.body(m.geom_bodyid[g]).name for g in ids} == {
            robot.sole_bodies[0 if side == "left" else 1]}
    assert {m.body(m.geom_bodyid[g]).name for g in robot.fall_geom_ids} <= set(
        robot.fall_bodies)
    # solver options come from SolverSettings
    assert m.opt.timestep == robot.solver.timestep
    assert m.opt.iterations == robot.solver.iterations
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON


def test_nominal_pose_on_floor(robot):
    d = _kinematics(robot, robot.qpos0)
    corners = []
    for k, (side, site) in enumerate(zip(("left", "right"), robot.sole_sites)):
        s = robot.site_id[site]
        assert abs(d.site_xpos[s, 2]) < 1e-3, f"{site} z = {d.site_xpos[s, 2]}"
        R = d.site_xmat[s].reshape(3, 3)
        assert R[2, 2] > np.cos(1e-3), f"{site} is not flat"
        assert d.site_xpos[s, 1] == pytest.approx((1 - 2 * k) * robot.foot_width / 2, abs=1e-3)
        x0, x1, y0, y1 = robot.sole.rect(side)
        for x, y in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
            corners.append((d.site_xpos[s] + R @ np.array([x, y, 0.0]))[:2])
    com = d.subtree_com[robot.body_id[robot.root_body]]
    hull = _convex_hull(np.array(corners))
    assert _inside(hull, com[:2], margin=0.02), f"COM {com[:2]} not inside the support polygon"
    # postures within range (the loader checks; this pins it)
    lo, hi = robot.jnt_range.T
    q = robot.qpos0[robot.qpos_adr]
    assert np.all((lo <= q) & (q <= hi))
    qf = robot.posture_qpos(robot.fall_posture)[robot.qpos_adr]
    assert np.all((lo <= qf) & (qf <= hi))


def test_stands_with_position_servos(robot):
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos0
    d.ctrl[:] = robot.ctrl0
    mujoco.mj_forward(m, d)
    z0 = d.qpos[robot.root_qpos_adr + 2]
    torso = robot.body_id[robot.torso_body]
    sole_geoms = set(np.concatenate(robot.sole_geom_ids).tolist())
    max_tilt = 0.0
    for _ in range(int(round(2.0 / m.opt.timestep))):
        mujoco.mj_step(m, d)
        max_tilt = max(max_tilt, float(np.arccos(np.clip(d.xmat[torso][8], -1.0, 1.0))))
        for c in d.contact[: d.ncon]:
            other = c.geom2 if c.geom1 == robot.floor_geom_id else c.geom1
            assert other in sole_geoms, f"non-sole geom {m.geom(other).name!r} touches floor"
    assert z0 - d.qpos[robot.root_qpos_adr + 2] < 0.03
    assert max_tilt < 0.05
    assert np.all(np.isfinite(d.qpos))
    # both soles carry contacts at the end
    touching = {int(g) for c in d.contact[: d.ncon] for g in (c.geom1, c.geom2)}
    for ids in robot.sole_geom_ids:
        assert len(touching & set(ids.tolist())) >= 3
    # sensors are off by default (nothing reads them): sensordata stays zero
    a = robot.sensor_adr
    assert not np.any(d.sensordata)


def test_imu_reads_gravity_with_sensors_on(robot):
    """``SolverSettings(sensors=True)``: the IMU at rest reads gravity and no rotation."""
    r = robots.load_robot(robot.name, solver=robots.SolverSettings(sensors=True))
    m = r.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = r.qpos0
    d.ctrl[:] = r.ctrl0
    for _ in range(100):
        mujoco.mj_step(m, d)
    a = r.sensor_adr
    assert d.sensordata[a["accelerometer"] + 2] == pytest.approx(9.81, abs=0.3)
    assert np.linalg.norm(d.sensordata[a["gyro"]: a["gyro"] + 3]) < 0.05


def test_mjx_matches_c(robot):
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    m = robot.mj_model
    t = np.arange(MJX_STEPS) * m.opt.timestep
    ctrls = robot.ctrl0[None, :] + 0.05 * np.sin(2 * np.pi * 5.0 * t)[:, None]
    ctrls = np.clip(ctrls, m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])

    d = mujoco.MjData(m)
    d.qpos[:] = robot.qpos0
    d.ctrl[:] = robot.ctrl0
    mujoco.mj_forward(m, d)

    @jax.jit
    def rollout(mx, dx, ctrls):
        def body(dx, c):
            dx = mjx.step(mx, dx.replace(ctrl=c))
            return dx, dx.qpos
        return jax.lax.scan(body, dx, ctrls)[1]

    # The suite's conftest turns on float64 for closed-form checks; MJX here runs as users
    # run it, in float32 (the tolerance is set for float32).
    with jax.enable_x64(False), jax.default_matmul_precision("highest"):
        mx = robots.mjx_model(robot)
        dx = mjx.put_data(m, d)
        q_mjx = np.asarray(rollout(mx, dx, jnp.asarray(ctrls, dtype=dx.ctrl.dtype)))
    q_c = []
    for c in ctrls:
        d.ctrl[:] = c
        mujoco.mj_step(m, d)
        q_c.append(d.qpos.copy())
    q_c = np.array(q_c)
    assert np.abs(q_c - robot.qpos0).max() > 1e-3  # the perturbation moved something
    err = np.abs(q_mjx - q_c).max()
    assert err < MJX_QPOS_TOL, f"{robot.name}: MJX vs C max |qpos error| = {err:.3g}"


def _start_states(robot):
    """The nominal standing state, and one with a joint pressed past its limit (an active
    limit row: start_data's fallback to a full mjx.forward)."""
    m = robot.mj_model
    out = []
    for past_limit in (False, True):
        d = mujoco.MjData(m)
        d.qpos[:] = robot.qpos0
        d.ctrl[:] = robot.ctrl0
        if past_limit:
            j = int(np.nonzero(m.jnt_limited)[0][-1])
            d.qpos[m.jnt_qposadr[j]] = m.jnt_range[j, 1] + 0.01
        mujoco.mj_forward(m, d)
        out.append(d)
    return out


def test_start_data_matches_an_mjx_forward(robot):
    """The rollouts' start state (C MuJoCo's, with its contact forces moved into MJX's
    contact slots) reads as MJX's own forward pass does: the same slots, and the
    estimator's sole forces, ZMP and contact flags at tick 0 (C's constraint solution
    against MJX's, both converged at rest: measured 3-5 mN of ~300-1000 N)."""
    import jax
    from mujoco import mjx

    from capjax.plants.mjx import start_data
    from capjax.wholebody import estimation as est
    with jax.enable_x64(False):
        mx = robots.mjx_model(robot)
        layout = est.contact_layout(robot, mx)
        consts = est.EstimatorConsts.from_robot(robot)
        for d in _start_states(robot):
            assert d.ncon > 0
            new = start_data(mx, robot.mj_model, d)
            assert est.contact_layout(robot, mx, new) == layout  # the plant's path
            ref = jax.jit(mjx.forward)(mx, mjx.put_data(robot.mj_model, d))
            np.testing.assert_array_equal(np.asarray(new._impl.contact.geom),
                                          np.asarray(ref._impl.contact.geom))
            e_new, e_ref = (est.estimate(mx, x, consts, layout, 3.0) for x in (new, ref))
            f_ref = np.asarray(e_ref.sole_force)
            assert f_ref.sum() > 0.5 * consts.weight          # standing on its soles
            np.testing.assert_allclose(np.asarray(e_new.sole_force), f_ref, rtol=1e-4, atol=0.05)
            np.testing.assert_allclose(np.asarray(e_new.zmp), np.asarray(e_ref.zmp), atol=1e-5)
            assert np.array_equal(np.asarray(e_new.contact), np.asarray(e_ref.contact))
            assert bool(e_new.fall_contact) == bool(e_ref.fall_contact)
            np.testing.assert_allclose(np.asarray(new.qpos), d.qpos, atol=1e-6)


# ---- errors --------------------------------------------------------------------------
def _spec_copy(tmp_path: Path, name: str, old: str, new: str, drop_loop: bool = False) -> Path:
    """The robot's spec with ``old`` replaced by ``new``; drop_loop: without its own [loop]
    table first (for a ``new`` that brings one)."""
    src = robots.ROBOTS_DIR / name / "spec.toml"
    text = src.read_text()
    if drop_loop:
        import re
        text, n = re.subn(r"(?m)^\[loop\]\n(?:(?!\[).*\n)*", "", text)
        assert n == 1
    assert old in text
    text = text.replace(old, new)
    mjcf = (src.parent / f"{name}.xml").resolve()
    text = text.replace(f'mjcf = "{name}.xml"', f'mjcf = "{mjcf.as_posix()}"')
    out = tmp_path / "spec.toml"
    out.write_text(text)
    return out


def test_unknown_robot_lists_available():
    with pytest.raises(RobotModelError, match="unknown robot 'asimo'") as e:
        robots.load_robot("asimo")
    for n in ROBOT_NAMES:
        assert n in str(e.value)


def test_missing_joint(tmp_path):
    p = _spec_copy(tmp_path, "chidori", '"l_knee", "l_ankle_pitch"', '"l_kne", "l_ankle_pitch"')
    with pytest.raises(RobotModelError, match="'l_kne'") as e:
        robots.load_robot(p)
    assert "chidori.xml" in str(e.value)


def test_missing_site(tmp_path):
    p = _spec_copy(tmp_path, "jaxon", 'push = "push_point"', 'push = "push_pt"')
    with pytest.raises(RobotModelError, match="'push_pt'") as e:
        robots.load_robot(p)
    assert "jaxon.xml" in str(e.value)


def test_missing_body(tmp_path):
    p = _spec_copy(tmp_path, "chidori", 'torso = "torso"', 'torso = "chest"')
    with pytest.raises(RobotModelError, match="'chest'"):
        robots.load_robot(p)


def test_nominal_out_of_range(tmp_path):
    p = _spec_copy(tmp_path, "chidori", "l_knee = 0.55", "l_knee = 0.0")
    with pytest.raises(ConfigError, match=r"l_knee = 0.0 rad must be in .*\[0.1, 2.6\]"):
        robots.load_robot(p)


def test_solver_settings_override():
    r = robots.load_robot("chidori", robots.SolverSettings(iterations=1, ls_iterations=4))
    assert r.mj_model.opt.iterations == 1 and r.mj_model.opt.ls_iterations == 4
    with pytest.raises(ConfigError, match="iterations"):
        robots.SolverSettings(iterations=0)
    with pytest.raises(ConfigError, match="integrator"):
        robots.SolverSettings(integrator="verlet")


@pytest.mark.parametrize("robot", ["chidori", "jaxon"])
def test_speed_solver_settings_match_an_accurate_solver(robot):
    """The default (speed) solver settings -- 4 Newton iterations, 8 line-search -- give the
    trajectory of a converged solver (100 / 50) on a pushed 0.5 s rollout (C MuJoCo; MJX
    matches C to 2e-6, test_mjx_matches_c). One iteration is visibly less accurate."""
    fast = c_pushed_qpos(robots.load_robot(robot))
    acc = c_pushed_qpos(robots.load_robot(robot, solver=robots.SolverSettings(
        iterations=100, ls_iterations=50)))
    one = c_pushed_qpos(robots.load_robot(robot, solver=robots.SolverSettings(iterations=1)))
    err, err_one = np.abs(fast - acc).max(), np.abs(one - acc).max()
    assert err < 1e-4, err
    assert err_one > err


_TUNING = "\n[controller]\nt_min = 0.9\n[controller.stride_limits]\nbackward = 0.3\n[loop]\nzmp_feedback = 2.5\n"


def test_robot_tuning_tables_set_controller_and_loop_defaults(tmp_path):
    """A spec's [controller] / [loop] tables become the robot's defaults; explicit values win."""
    from capjax.plants.mjx import MjxConfig, controller_params_for
    p = _spec_copy(tmp_path, "chidori", "[bodies]", _TUNING + "[bodies]", drop_loop=True)
    r = robots.load_robot(p)
    c = controller_params_for(r)
    assert c.t_min == 0.9 and c.stride_limits.backward == 0.3
    assert c.stride_limits.forward == controller_params_for(robots.load_robot("chidori")).stride_limits.forward
    assert controller_params_for(r, t_min=0.7).t_min == 0.7
    cfg = MjxConfig().for_robot(r)
    assert cfg.zmp_feedback == 2.5 and cfg.zmp_feedback_limit == 0.08  # unset: the fallback
    assert MjxConfig(zmp_feedback=1.5).for_robot(r).zmp_feedback == 1.5
    assert cfg.force_diff_gain == 0.0  # foot force difference control off unless the spec sets it
    jaxon = MjxConfig().for_robot(robots.load_robot("jaxon"))
    assert jaxon.zmp_feedback == 3.0 and jaxon.force_diff_gain == 0.3 and jaxon.ankle_damping_gain == 3.0
    assert cfg.ankle_damping_gain == 0.0
    chidori = MjxConfig().for_robot(robots.load_robot("chidori"))
    assert chidori.swing_reach_speed == 1.0 and chidori.ik_com_weight == 0.1
    assert jaxon.swing_reach_speed == 0.0 and jaxon.ik_com_weight == 0.01  # the defaults
    from capjax.plants.mjx import ROBOT_LOOP_DEFAULTS
    assert set(ROBOT_LOOP_DEFAULTS) == set(robots.LOOP_KEYS)  # every spec key has a default


@pytest.mark.parametrize("table, match", [
    ("[controller]\nmass = 80.0\n", r"\[controller\]\.mass"),          # the loader's own
    ("[controller]\nstride = 0.3\n", r"\[controller\]\.stride"),
    ("[controller.stride_limits]\nback = 0.3\n", r"unknown keys \['back'\]"),
    ("[controller]\nt_min = \"fast\"\n", r"controller\.t_min"),
    ("[loop]\nzmp_gain = 2.0\n", r"\[loop\]\.zmp_gain"),
    ("[loop]\nzmp_feedback = -1.0\n", r"loop\.zmp_feedback = -1\.0 must be >= 0"),
])
def test_robot_tuning_table_errors(tmp_path, table, match):
    p = _spec_copy(tmp_path, "chidori", "[bodies]", table + "[bodies]", drop_loop=True)
    with pytest.raises((RobotModelError, ConfigError), match=match):
        robots.load_robot(p)


@pytest.mark.parametrize("robot", ["chidori", "jaxon"])
def test_am_inertia_is_the_whole_body_inertia_about_the_com(robot):
    """Robot.model_am_inertia (the AM posture model's inertia, controller_params_for) against
    C MuJoCo's joint-space mass matrix: the free joint's angular block is the whole body's
    inertia about the root origin (root frame); moved to the COM by the parallel-axis rule."""
    import mujoco
    from capjax.plants.mjx import controller_params_for
    r = robots.load_robot(robot)
    m, d = r.mj_model, mujoco.MjData(r.mj_model)
    d.qpos[:] = r.qpos0
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    a, rb = r.root_dof_adr, r.body_id[r.root_body]
    rot = d.xmat[rb].reshape(3, 3)
    c = rot.T @ (d.subtree_com[0] - d.xpos[rb])
    at_com = full[a + 3:a + 6, a + 3:a + 6] - m.body_mass.sum() * (c @ c * np.eye(3) - np.outer(c, c))
    world = rot @ at_com @ rot.T
    np.testing.assert_allclose(r.model_am_inertia, (world[1, 1], world[0, 0]), rtol=1e-9)
    np.testing.assert_allclose(controller_params_for(r).am_inertia, r.model_am_inertia)
