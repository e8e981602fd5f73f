"""Whole-body kinematics and LM IK (capjax.wholebody).

Dtype: the code is dtype-agnostic (it computes in the MJX model's dtype); these tests run
in float64 because tests/conftest.py turns on jax x64, so ``robots.mjx_model`` is float64.

Tolerances (the float64 values measured are far below them):
  kinematics vs C MuJoCo: COM, sole positions and rotation matrices 1e-5 (measured
  ~1e-16); centroidal angular momentum 1e-4 N m s (~1e-14); integrate / difference 1e-9.
  Analytic IK jacobian vs central finite differences at the tick start: 1e-6.
  IK, COM shifted (+3, +2, -1) cm from qpos0, 5 ticks of 2 iterations with
  default_weights(): sole position < 1 mm (measured ~2e-7 m chidori, 1e-7 m jaxon), sole
  rotation < 0.01 rad (~1e-8), COM < 2 mm (~4e-5 m, 2e-5 m), joints inside their ranges.
  Momentum, weight 1e-3, L_ref = 3 (chidori) / 8 (jaxon) N m s about y: achieved
  A_G dq/dt over the first tick within 20 % of L_ref (measured within 0.5 %), soles
  < 2 mm; weight 1e-7: the joints return toward q_ref (< 60 % of the distance in 5 ticks).
  Root tilt <= theta_lim + 1e-9 rad every tick, even when 0.58 rad is asked.

Compiles one ``ik_step`` per robot (n_iter = 2, shared by the tests: arguments are
committed to the device so jit never recompiles on committed/uncommitted mixes), one
vmapped one (chidori), one kinematics function per robot and one residual+jacobian. The
``jacobian="jacfwd"`` check is marked slow (~25 s compile).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from capjax import robots
from capjax.errors import ConfigError
from capjax.wholebody import (
    IKTargets,
    centroidal_angular_momentum,
    centroidal_momentum_matrix,
    default_weights,
    difference,
    forward_kinematics,
    ik_constants,
    ik_step,
    integrate,
    limit_tilt_quat,
    targets_at,
)
from capjax.wholebody import ik as ik_mod
from capjax.wholebody import kinematics as K

N_ITER = 2
DT = 0.002
_step = jax.jit(ik_step, static_argnames=("n_iter", "jacobian"))
# (report=False, what sweeps use; shared by the tests that need it: one compile per option)
_step_quiet = jax.jit(functools.partial(ik_step, n_iter=N_ITER, report=False),
                      static_argnames="momentum")


_DEV = jax.devices("cpu")[0]


def _commit(tree):
    """Commit arrays to the device: jit keys on committed vs uncommitted arguments, so
    mixing fresh ``jnp`` arrays with jit outputs would recompile ``ik_step``."""
    return jax.device_put(tree, _DEV)


@functools.lru_cache(maxsize=None)
def _setup(name: str):
    robot = robots.load_robot(name)
    return robot, _commit(robots.mjx_model(robot)), _commit(ik_constants(robot))


@pytest.fixture(params=["chidori", "jaxon"], scope="module")
def rig(request):
    return _setup(request.param)


def _random_state(robot, rng):
    m = robot.mj_model
    q = np.array(robot.qpos0)
    q[:3] += rng.normal(size=3) * 0.2
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    lo, hi = robot.jnt_range.T
    q[robot.qpos_adr] = rng.uniform(lo, hi)
    return q, rng.normal(size=m.nv)


def _tick(mx, c, q, tg, w, theta_lim):
    q, tg, w, lim = _commit((q, tg, w, jnp.asarray(theta_lim)))
    return _step(mx, c, q, tg, w, N_ITER, lim)


def _run(mx, c, q, tg, w, theta_lim, ticks):
    infos = []
    for _ in range(ticks):
        q, info = _tick(mx, c, q, tg, w, theta_lim)
        infos.append(info)
    return q, infos


def _in_ranges(robot, q):
    qj = np.asarray(q)[robot.qpos_adr]
    lo, hi = robot.jnt_range.T
    return bool(np.all(qj >= lo - 1e-12) and np.all(qj <= hi + 1e-12))


# --------------------------------------------------------------------------------------
# Kinematics
# --------------------------------------------------------------------------------------
@functools.partial(jax.jit, static_argnames=("root", "sites"))
def _kin(mx, q, v, root, sites):
    """Everything the tests read from the kinematics, in one compiled function."""
    d = forward_kinematics(mx, q)
    L = centroidal_angular_momentum(mx, d, v, root)
    A = centroidal_momentum_matrix(mx, d, root)
    A_fwd = jax.jacfwd(lambda vv: centroidal_angular_momentum(mx, d, vv, root))(
        jnp.zeros_like(v))
    s = np.array(sites)
    return dict(com=K.com(d, root), sole_pos=d.site_xpos[s],
                sole_rot=d.site_xmat[s].reshape(-1, 3, 3), L=L, A=A, A_fwd=A_fwd,
                root_rot=K.root_rotation(d.qpos))


def _kin_of(robot, mx, q, v=None):
    root = robot.body_id[robot.root_body]
    sites = tuple(robot.site_id[s] for s in robot.sole_sites)
    v = jnp.zeros(robot.mj_model.nv) if v is None else jnp.asarray(v)
    return {k: np.asarray(x) for k, x in _kin(mx, *_commit((jnp.asarray(q), v)), root,
                                               sites).items()}


def _targets(robot, mx, q):
    """``targets_at`` (eager MJX compiles every primitive once: slow) from ``_kin``."""
    k = _kin_of(robot, mx, q)
    return IKTargets(sole_pos=jnp.asarray(k["sole_pos"]), sole_rot=jnp.asarray(k["sole_rot"]),
                     com=jnp.asarray(k["com"]), root_rot=jnp.asarray(k["root_rot"]),
                     ang_mom=jnp.zeros(3), dt=jnp.asarray(DT), q_ref=jnp.asarray(q))


def test_kinematics_match_c_mujoco(rig):
    robot, mx, _ = rig
    m = robot.mj_model
    d = mujoco.MjData(m)
    root = robot.body_id[robot.root_body]
    sites = [robot.site_id[s] for s in robot.sole_sites]
    rng = np.random.default_rng(1)
    for _ in range(4):
        q, v = _random_state(robot, rng)
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_subtreeVel(m, d)
        k = _kin_of(robot, mx, q, v)
        np.testing.assert_allclose(k["com"], d.subtree_com[root], atol=1e-5)
        np.testing.assert_allclose(k["sole_pos"], d.site_xpos[sites], atol=1e-5)
        np.testing.assert_allclose(k["sole_rot"], d.site_xmat[sites].reshape(-1, 3, 3),
                                   atol=1e-5)
        np.testing.assert_allclose(k["root_rot"], d.xmat[root].reshape(3, 3), atol=1e-9)
        # C's subtree_angmom is about the subtree COM, world frame
        np.testing.assert_allclose(k["L"], d.subtree_angmom[root], atol=1e-4)
        np.testing.assert_allclose(k["A"] @ v, d.subtree_angmom[root], atol=1e-4)
        # A_G is the jacobian of L w.r.t. qvel (closed form vs jax.jacfwd)
        np.testing.assert_allclose(k["A"], k["A_fwd"], atol=1e-9)


def test_measured_momentum_matrix_matches_c_mujoco(rig):
    """The plant's measured centroidal angular momentum (``ik.centroidal_momentum``, the
    IK's masked momentum matrix times qvel) is C MuJoCo's subtree_angmom of the root."""
    robot, mx, c = rig
    m = robot.mj_model
    d = mujoco.MjData(m)
    root = robot.body_id[robot.root_body]
    f = jax.jit(lambda q, v: ik_mod.centroidal_momentum(
        mx, forward_kinematics(mx, q).replace(qvel=v), c))
    rng = np.random.default_rng(2)
    for _ in range(3):
        q, v = _random_state(robot, rng)
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        np.testing.assert_allclose(f(*_commit((jnp.asarray(q), jnp.asarray(v)))),
                                   d.subtree_angmom[root], atol=1e-4)


def test_integrate_matches_mujoco(rig):
    robot, _, _ = rig
    m = robot.mj_model
    rng = np.random.default_rng(2)
    f_int, f_diff = jax.jit(integrate), jax.jit(difference)
    for scale in (1e-3, 0.3, 1.5):
        q, _ = _random_state(robot, rng)
        dq = rng.normal(size=m.nv) * scale
        q_c = q.copy()
        mujoco.mj_integratePos(m, q_c, dq, 1.0)
        q_j = np.asarray(f_int(jnp.asarray(q), jnp.asarray(dq)))
        np.testing.assert_allclose(q_j, q_c, atol=1e-9)
        back_c = np.zeros(m.nv)
        mujoco.mj_differentiatePos(m, back_c, 1.0, q, q_c)
        back = np.asarray(f_diff(jnp.asarray(q), jnp.asarray(q_j)))
        np.testing.assert_allclose(back, back_c, atol=1e-9)
        if np.linalg.norm(dq[3:6]) < np.pi:
            np.testing.assert_allclose(back, dq, atol=1e-9)


def test_limit_tilt_quat():
    rng = np.random.default_rng(3)
    lim = 0.3
    f = jax.jit(lambda qq: limit_tilt_quat(qq, lim))
    for _ in range(20):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        out = np.asarray(f(jnp.asarray(quat)))
        R0, R1 = np.asarray(K.quat_to_mat(quat)), np.asarray(K.quat_to_mat(out))
        t0 = np.arctan2(np.hypot(R0[0, 2], R0[1, 2]), R0[2, 2])
        t1 = np.arctan2(np.hypot(R1[0, 2], R1[1, 2]), R1[2, 2])
        assert t1 <= lim + 1e-9
        if t0 <= lim:
            np.testing.assert_allclose(R1, R0, atol=1e-12)
        else:
            assert t1 == pytest.approx(lim, abs=1e-9)
            # the correction is the smallest one: about a horizontal axis, by t0 - lim
            w = np.asarray(K.rot_log(jnp.asarray(R1 @ R0.T)))
            assert abs(w[2]) < 1e-9
            assert np.linalg.norm(w) == pytest.approx(t0 - lim, abs=1e-9)


def test_analytic_jacobian_matches_finite_differences():
    """At the tick start with targets = current pose every analytic row is exact."""
    robot, mx, c = _setup("chidori")
    rng = np.random.default_rng(4)
    q = np.array(robot.qpos0)
    q[robot.qpos_adr] += rng.normal(size=len(robot.qpos_adr)) * 0.1
    q[3:7] = np.asarray(K.quat_exp(jnp.asarray(rng.normal(size=3) * 0.2)))
    q = jnp.asarray(q)
    tg = _commit(_targets(robot, mx, q))

    @jax.jit
    def res_and_jac(q_tick, dlt):
        q1 = integrate(q_tick, dlt)
        d = forward_kinematics(mx, q1)
        e, A = ik_mod._residual(mx, d, q1, q_tick, tg, tg.root_rot, c)
        return e, ik_mod._jacobian_analytic(mx, d, A, tg, c)

    nv, h = mx.nv, 1e-6
    _, J_an = res_and_jac(q, jnp.zeros(nv))
    J_fd = np.zeros_like(np.asarray(J_an))
    for i in range(nv):
        dlt = jnp.zeros(nv).at[i].set(h)
        e_p, _ = res_and_jac(q, dlt)
        e_m, _ = res_and_jac(q, -dlt)
        J_fd[:, i] = -(np.asarray(e_p) - np.asarray(e_m)) / (2 * h)
    np.testing.assert_allclose(np.asarray(J_an), J_fd, atol=1e-6)


# --------------------------------------------------------------------------------------
# IK
# --------------------------------------------------------------------------------------
def test_ik_reaches_com_shift(rig):
    robot, mx, c = rig
    q0 = jnp.asarray(robot.qpos0)
    tg = _targets(robot, mx, q0)
    tg = tg.replace(com=tg.com + jnp.array([0.03, 0.02, -0.01]))
    q, infos = _run(mx, c, q0, tg, default_weights(), robot.theta_lim, 5)
    info = infos[-1]
    assert float(jnp.max(info.sole_pos_err)) < 1e-3
    assert float(jnp.max(info.sole_rot_err)) < 0.01
    assert float(info.com_err) < 2e-3
    assert float(info.tilt) <= robot.theta_lim + 1e-9
    assert _in_ranges(robot, q)
    # info reports the errors at the returned q
    k = _kin_of(robot, mx, q)
    np.testing.assert_allclose(np.asarray(info.com), k["com"], atol=1e-12)
    np.testing.assert_allclose(float(info.com_err), np.linalg.norm(tg.com - k["com"]),
                               atol=1e-12)
    np.testing.assert_allclose(np.asarray(info.sole_pos_err),
                               np.linalg.norm(tg.sole_pos - k["sole_pos"], axis=1), atol=1e-12)


@pytest.mark.parametrize("name, L_y", [("chidori", 3.0), ("jaxon", 8.0)])
def test_ik_tracks_angular_momentum(name, L_y):
    robot, mx, c = _setup(name)
    q0 = jnp.asarray(robot.qpos0)
    tg = _targets(robot, mx, q0).replace(ang_mom=jnp.array([0.0, L_y, 0.0]))
    q, infos = _run(mx, c, q0, tg, default_weights(ang_mom=1e-3), robot.theta_lim, 4)
    first = infos[0]
    assert abs(float(first.ang_mom[1]) - L_y) < 0.2 * L_y
    assert float(jnp.linalg.norm(first.ang_mom[jnp.array([0, 2])])) < 0.05 * L_y
    for info in infos:
        assert float(jnp.max(info.sole_pos_err)) < 2e-3
        assert float(info.com_err) < 2e-3
    # with the weight small the request is dropped and the posture comes back
    dist = lambda qq: float(jnp.linalg.norm((qq - q0)[robot.qpos_adr]))  # noqa: E731
    d_before = dist(q)
    assert d_before > 1e-3
    q2, infos2 = _run(mx, c, q, tg, default_weights(ang_mom=1e-7), robot.theta_lim, 5)
    assert dist(q2) < 0.6 * d_before
    assert float(infos2[0].ang_mom[1]) < 0.5 * L_y
    assert float(jnp.max(infos2[-1].sole_pos_err)) < 2e-3
    assert _in_ranges(robot, q2)


def test_root_tilt_never_exceeds_limit(rig):
    robot, mx, c = rig
    q0 = jnp.asarray(robot.qpos0)
    R_ask = K.quat_to_mat(K.quat_exp(jnp.array([0.3, 0.5, 0.0])))     # tilt ~0.58 rad
    tg = _targets(robot, mx, q0).replace(root_rot=R_ask)
    q, infos = _run(mx, c, q0, tg, default_weights(root=1.0), robot.theta_lim, 5)
    for info in infos:
        assert float(info.tilt) <= robot.theta_lim + 1e-9
    R = np.asarray(K.root_rotation(q))
    assert np.arctan2(np.hypot(R[0, 2], R[1, 2]), R[2, 2]) <= robot.theta_lim + 1e-9
    assert float(infos[-1].tilt) > robot.theta_lim - 0.01      # it goes to the limit
    assert float(jnp.max(infos[-1].sole_pos_err)) < 1e-3
    assert _in_ranges(robot, q)


def test_joint_limits_active_set():
    """COM asked 15 cm up: the knees stop at their lower limit, the soles stay put."""
    robot, mx, c = _setup("chidori")
    q0 = jnp.asarray(robot.qpos0)
    tg = _targets(robot, mx, q0)
    tg = tg.replace(com=tg.com + jnp.array([0.0, 0.0, 0.15]))
    q, infos = _run(mx, c, q0, tg, default_weights(), robot.theta_lim, 6)
    assert _in_ranges(robot, q)
    knees = [robot.joint_index(n) for n in ("l_knee", "r_knee")]
    np.testing.assert_allclose(np.asarray(q)[robot.qpos_adr[knees]],
                               robot.jnt_range[knees, 0], atol=1e-9)
    assert float(jnp.max(infos[-1].sole_pos_err)) < 2e-3
    assert float(infos[-1].com_err) > 0.05          # unreachable, reported honestly


def test_vmap_and_jit_batch():
    robot, mx, c = _setup("chidori")
    q0 = jnp.asarray(robot.qpos0)
    tg = _targets(robot, mx, q0)
    shifts = jnp.array([[0.03, 0.02, -0.01], [-0.02, 0.0, 0.0], [0.0, -0.03, 0.01],
                        [0.01, 0.01, -0.02]])
    tgb = jax.tree.map(lambda x: jnp.stack([x] * 4), tg)
    tgb = tgb.replace(com=tgb.com + shifts)
    w = default_weights()
    vstep = jax.jit(jax.vmap(lambda qq, t: ik_step(mx, c, qq, t, w, N_ITER,
                                                   robot.theta_lim)))
    qb = jnp.tile(q0, (4, 1))
    for _ in range(4):
        qb, infob = vstep(qb, tgb)
    assert infob.com_err.shape == (4,)
    assert float(jnp.max(infob.com_err)) < 2e-3
    assert float(jnp.max(infob.sole_pos_err)) < 1e-3
    for i in range(4):
        qi = q0
        ti = jax.tree.map(lambda x: x[i], tgb)
        for _ in range(4):
            qi, _ = _tick(mx, c, qi, ti, w, robot.theta_lim)
        np.testing.assert_allclose(np.asarray(qb[i]), np.asarray(qi), atol=1e-9)


@pytest.mark.parametrize("n", [1, 3, 20])
def test_cho_solve_unrolled_matches_lapack(n):
    rng = np.random.default_rng(n)
    a = rng.normal(size=(2 * n + 3, n))
    H = jnp.asarray(a.T @ a + 1e-3 * np.eye(n))
    b = jnp.asarray(rng.normal(size=n))
    x = jax.jit(ik_mod.cho_solve_unrolled)(H, b)
    np.testing.assert_allclose(np.asarray(x), np.linalg.solve(np.asarray(H), np.asarray(b)),
                               rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(x), np.asarray(ik_mod._cho_solve_lapack(H, b)),
                               rtol=1e-9, atol=1e-9)


def test_cho_solve_unrolled_gradients():
    from jax.test_util import check_grads
    rng = np.random.default_rng(0)
    a = rng.normal(size=(7, 4))
    H, b = jnp.asarray(a.T @ a + 0.5 * np.eye(4)), jnp.asarray(rng.normal(size=4))
    # symmetric perturbations only: the factorisation reads the lower triangle
    f = lambda s, b: ik_mod.cho_solve_unrolled(H + s + s.T, b)            # noqa: E731
    check_grads(f, (jnp.zeros((4, 4)), b), order=1, modes=("fwd", "rev"), eps=1e-6)


def test_unrolled_linsolve_gives_the_same_ik_steps():
    """The joint-limit case (both LM solves, the active-set one included) with the
    unrolled solve against LAPACK's: the same postures to rounding."""
    robot, mx, c = _setup("chidori")
    q0 = jnp.asarray(robot.qpos0)
    tg = _targets(robot, mx, q0)
    tg = tg.replace(com=tg.com + jnp.array([0.02, 0.0, 0.15]))
    w, lim = _commit((default_weights(), jnp.asarray(robot.theta_lim)))
    out = {}
    # (LAPACK's is the default: the module's compiled step)
    unrolled = jax.jit(functools.partial(ik_step, n_iter=N_ITER, linsolve="unrolled"))
    for name in ("unrolled", "lapack"):
        q = q0
        for _ in range(4):
            if name == "unrolled":
                q, info = unrolled(mx, c, q, _commit(tg), w, theta_lim=lim)
            else:
                q, info = _tick(mx, c, q, tg, w, robot.theta_lim)
        out[name] = (np.asarray(q), float(info.com_err))
    np.testing.assert_allclose(out["unrolled"][0], out["lapack"][0], atol=1e-9)
    np.testing.assert_allclose(out["unrolled"][1], out["lapack"][1], atol=1e-9)
    assert not np.allclose(out["lapack"][0], np.asarray(q0), atol=1e-3)  # the IK moved


def test_without_report_the_same_posture():
    """``report=False`` (what sweeps use: one forward-kinematics pass fewer per tick)
    returns the same posture and no info."""
    robot, mx, c = _setup("chidori")
    q0 = jnp.asarray(robot.qpos0)
    tg = _targets(robot, mx, q0)
    tg = _commit(tg.replace(com=tg.com + jnp.array([0.03, 0.02, 0.12])))
    w, lim = _commit((default_weights(), jnp.asarray(robot.theta_lim)))
    q_r, info = _step_quiet(mx, c, q0, tg, w, theta_lim=lim)
    assert info is None
    q_l, _ = _tick(mx, c, q0, tg, w, robot.theta_lim)
    np.testing.assert_allclose(np.asarray(q_r), np.asarray(q_l), atol=1e-12)


def test_bad_jacobian_option_raises():
    robot, mx, c = _setup("chidori")
    q0 = jnp.asarray(robot.qpos0)
    with pytest.raises(ConfigError, match="jacobian"):
        ik_step(mx, c, q0, _targets(robot, mx, q0), default_weights(), 1,
                robot.theta_lim, jacobian="finite")
    with pytest.raises(ConfigError, match="linsolve"):
        ik_step(mx, c, q0, _targets(robot, mx, q0), default_weights(), 1,
                robot.theta_lim, linsolve="qr")


def test_targets_at_holds_the_pose():
    robot, mx, c = _setup("chidori")
    q0 = jnp.asarray(robot.qpos0)
    tg = jax.jit(lambda qq: targets_at(mx, c, qq, DT))(q0)
    ref = _targets(robot, mx, q0)
    for a, b in zip(jax.tree.leaves(tg), jax.tree.leaves(ref)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)


@pytest.mark.slow
def test_jacfwd_option_matches_analytic():
    """The exact-jacobian option (``jacobian="jacfwd"``, ~25 s to compile on this CPU)
    reaches the same solution as the analytic one."""
    robot, mx, c = _setup("chidori")
    q0 = jnp.asarray(robot.qpos0)
    ref = _targets(robot, mx, q0)
    tg = _commit(ref.replace(com=ref.com + jnp.array([0.02, -0.01, 0.0])))
    w, lim = _commit((default_weights(), jnp.asarray(robot.theta_lim)))
    q_fwd, info = jax.jit(functools.partial(ik_step, n_iter=3, jacobian="jacfwd"))(
        mx, c, q0, tg, w, theta_lim=lim)
    assert float(info.com_err) < 2e-3 and float(jnp.max(info.sole_pos_err)) < 1e-3
    q_an, _ = _run(mx, c, q0, tg, w, robot.theta_lim, 3)
    np.testing.assert_allclose(np.asarray(q_fwd), np.asarray(q_an), atol=1e-3)


def test_without_momentum_task_the_same_as_zero_weight():
    """``momentum=False`` (what ``MjxConfig.momentum_task = False`` measures the task's cost
    with) skips ``A_G`` and is the same LM step as the momentum rows at weight 0, while a
    momentum target at the task's working weight moves the posture elsewhere."""
    robot, mx, c = _setup("chidori")
    q0 = jnp.asarray(robot.qpos0)
    tg = _targets(robot, mx, q0)
    tg = _commit(tg.replace(com=tg.com + jnp.array([0.03, 0.02, 0.12]),
                            ang_mom=jnp.array([0.0, 3.0, 0.0])))
    lim = _commit(jnp.asarray(robot.theta_lim))
    step = _step_quiet
    q_off, _ = step(mx, c, q0, tg, _commit(default_weights(1e-1)), theta_lim=lim, momentum=False)
    q_zero, _ = step(mx, c, q0, tg, _commit(default_weights(0.0)), theta_lim=lim)
    q_on, _ = step(mx, c, q0, tg, _commit(default_weights(1e-1)), theta_lim=lim)
    np.testing.assert_allclose(np.asarray(q_off), np.asarray(q_zero), atol=1e-12)
    assert np.max(np.abs(np.asarray(q_on) - np.asarray(q_off))) > 1e-3
