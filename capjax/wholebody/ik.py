"""Whole-body Levenberg-Marquardt IK (Sugihara's damping from the task error).

One control tick: starting from ``q`` (the posture commanded at the previous tick), run a
fixed number of LM iterations on the stacked task residual

    e = [ left sole pos (3), left sole rot-log (3), right sole pos (3), right sole rot (3),
          COM (3), root rot-log (3), angular momentum (3), posture (nv) ]

with ``e = target - current`` (rotation rows ``log(R_target R^T)``, world frame) and, per
iteration,

    W_N = (e^T W_E e + 1e-6) I,   dq = (J^T W_E J + W_N)^-1 J^T W_E e,   q <- q (+) dq,

then the limits: the named joints are kept in ``robot.jnt_range`` (knee lower limit
included) by one active-set pass (joints the step would push past a limit are set on it
and frozen, the others re-solve the step; a final clip catches the rest), and the root
(pelvis) tilt from upright is limited to ``theta_lim`` by rotating the root quaternion
about a horizontal axis (the root target is tilt-limited the same way first).

Angular momentum. The row is ``L_ref - A_G(q) (q (-) q_tick) / dt`` (N m s): the
centroidal angular momentum that the motion of this tick (from the ``q`` passed in,
``q_tick``, over the control period ``dt``) produces, against the wanted one; ``info``
reports it in N m s. Inside the LM cost the three momentum rows (residual and jacobian)
are scaled by ``dt / diag(I_G(q))`` (``I_G``: the centroidal composite inertia), turning
them into radians like the rotation rows, as the authors' lab IK (ik_constraint2's
AngularMomentumConstraint) does. With that scaling the weights of facts.md mean what they
say: ``ang_mom = 1e-3`` tracks a requested L to within ~1 % per tick, ``1e-7`` is
negligible. Unscaled, ``w (A_G/dt)^2`` is ~1e5 w at dt = 2 ms and 1e-7 would still
dominate the posture rows.

Posture rows pull the joints (not the root, whose rows are zero) toward ``q_ref``.

Jacobians: ``jacobian="analytic"`` (default) builds them from MJX's ``cdof`` (one
``mjx.kinematics`` + ``mjx.com_pos`` per iteration, no differentiation through MJX):
sole/COM/root rows are the exact geometric jacobians; rotation rows use the
angular-velocity jacobian (exact at zero rotation error, LM-standard otherwise); the
momentum rows use ``A_G(q) / dt`` (closed form), dropping ``dA_G/dq`` and the root's
right-jacobian (both second order in the tick's motion; exact at the tick start).
``jacobian="jacfwd"`` differentiates the whole residual with ``jax.jacfwd`` along the nv
tangent directions (exact; on the 2-core CPU, n_iter = 2, float64: ~2-6x slower at
batch 1 and ~8x at batch 64, with ~3-5x the compile time).

Pure JAX, single robot (``jax.vmap`` outside), jit-able (``n_iter``, ``jacobian`` and
``linsolve`` are static), dtype-agnostic: it computes in the MJX model's dtype.

Example::

    consts = ik_constants(robot)
    mx = robots.mjx_model(robot)
    tg = targets_at(mx, consts, q, dt=0.002)             # hold the current pose
    tg = tg.replace(com=tg.com + jnp.array([0.03, 0.02, -0.01]))
    step = jax.jit(ik_step, static_argnames=("n_iter", "jacobian"))
    for _ in range(5):
        q, info = step(mx, consts, q, tg, default_weights(), 2, robot.theta_lim)
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from capjax._struct import pytree_dataclass
from capjax.errors import ConfigError
from capjax.wholebody import kinematics as K

__all__ = [
    "IKConstants",
    "IKInfo",
    "IKTargets",
    "IKWeights",
    "default_weights",
    "cho_solve_unrolled",
    "ik_constants",
    "ik_step",
    "limit_tilt_quat",
    "limit_tilt_rot",
    "targets_at",
    "centroidal_momentum",
]

_LAMBDA0 = 1e-6          # Sugihara's constant damping term
# The task rows of the stacked residual, in _residual's order (posture rows follow: nv).
ROW_LEFT_POS, ROW_LEFT_ROT = slice(0, 3), slice(3, 6)
ROW_RIGHT_POS, ROW_RIGHT_ROT = slice(6, 9), slice(9, 12)
ROW_COM, ROW_ROOT, ROW_MOMENTUM = slice(12, 15), slice(15, 18), slice(18, 21)
_ROWS_TASK = ROW_MOMENTUM.stop


# --------------------------------------------------------------------------------------
# Data structures
# --------------------------------------------------------------------------------------
class IKConstants(NamedTuple):
    """Index arrays and masks the IK needs (from :func:`ik_constants`; a pytree)."""

    sole_site: jax.Array       # (2,) int, left/right sole site ids
    sole_body: jax.Array       # (2,) int, bodies carrying the sole sites
    root_body: jax.Array       # () int, the floating-base body (pelvis)
    joint_qpos_adr: jax.Array  # (nj,) int, named joints' qpos addresses
    joint_dof_adr: jax.Array   # (nj,) int, named joints' dof addresses
    jnt_lo: jax.Array          # (nj,) rad
    jnt_hi: jax.Array          # (nj,) rad
    posture_mask: jax.Array    # (nv,) 1 on the named joints' dofs, 0 on the root dofs
    dof_mask: jax.Array        # (nbody, nv) 1 where dof v moves body b
    in_subtree: jax.Array      # (nbody,) 1 for the bodies of the robot (root's subtree)
    total_mass: jax.Array      # () kg, mass of the root's subtree


@pytree_dataclass
class IKTargets:
    """Task targets of one control tick (all world frame).

    Attributes:
        sole_pos: (2, 3) left/right sole site positions (m).
        sole_rot: (2, 3, 3) left/right sole site rotations.
        com: (3,) whole-robot COM (m).
        root_rot: (3, 3) root (pelvis) rotation; its tilt is limited to ``theta_lim``.
        ang_mom: (3,) centroidal angular momentum wanted after this tick (N m s).
        dt: () control period (s) turning the tick's ``dq`` into a velocity.
        q_ref: (nq,) posture regulariser target (only its joint part is used).
    """

    sole_pos: jax.Array
    sole_rot: jax.Array
    com: jax.Array
    root_rot: jax.Array
    ang_mom: jax.Array
    dt: jax.Array
    q_ref: jax.Array


@pytree_dataclass
class IKWeights:
    """Diagonal task weights ``W_E`` (per residual row of the task).

    Attributes:
        sole: (2,) left/right sole weight (position rows in m, rotation rows in rad).
        com: COM weight (rows in m).
        root: root-rotation weight (rad).
        ang_mom: angular-momentum weight on the rows scaled to rad by
            ``dt / diag(I_G)`` (see the module docstring); facts: ~1e-3 when balancing
            torque is needed, ~1e-7 otherwise.
        posture: posture weight on the joint dofs (rad). Per LM iteration the null-space
            joints move a fraction ``posture / (posture + W_N)`` of the way to ``q_ref``
            (``W_N >= 1e-6``).

    Each is a float (or a 0-d array; ``sole`` a (2,) array) and may be batched.
    """

    sole: jax.Array
    com: jax.Array
    root: jax.Array
    ang_mom: jax.Array
    posture: jax.Array


@pytree_dataclass
class IKInfo:
    """Task errors at the returned ``q`` (after limits).

    Attributes:
        sole_pos_err: (2,) m.  sole_rot_err: (2,) rad.  com_err: () m.
        root_rot_err: () rad (against the tilt-limited target).
        ang_mom: (3,) achieved ``A_G(q) (q (-) q_tick) / dt`` (N m s).
        ang_mom_err: () N m s, ``|ang_mom - L_ref|``.
        tilt: () rad, root tilt from upright.
        com: (3,) achieved COM (m).
    """

    sole_pos_err: jax.Array
    sole_rot_err: jax.Array
    com_err: jax.Array
    root_rot_err: jax.Array
    ang_mom: jax.Array
    ang_mom_err: jax.Array
    tilt: jax.Array
    com: jax.Array


def default_weights(ang_mom: float = 1e-7, *, sole: float = 1.0, com: float = 1e-2,
                    root: float = 1e-2, posture: float = 1e-7) -> IKWeights:
    """Default weights; pass ``ang_mom=1e-3`` while balancing torque is needed.

    Soles dominate (1) so an unreachable COM never lifts a foot by more than ~1 mm
    (COM 1e-2); root 1e-2 keeps the pelvis upright unless momentum needs it; posture 1e-7
    regularises the null space (~10 % of the way back to ``q_ref`` per iteration).
    With these the COM shift of the tests is reached to ~4e-5 m and the soles to ~2e-7 m.
    """
    return IKWeights(sole=jnp.full((2,), sole), com=jnp.asarray(com), root=jnp.asarray(root),
                     ang_mom=jnp.asarray(ang_mom), posture=jnp.asarray(posture))


def ik_constants(robot: Any) -> IKConstants:
    """Host function: resolve the index arrays of ``robot`` (a :class:`capjax.robots.Robot`).

    Raises:
        ConfigError: the model is not a free root first followed by scalar joints.
    """
    m = robot.mj_model
    try:
        K.check_layout(m)
    except ValueError as e:
        raise ConfigError(f"robot {robot.name!r}: {e}") from e
    if robot.root_qpos_adr != 0 or robot.root_dof_adr != 0:
        raise ConfigError(f"robot {robot.name!r}: root joint must be at qpos/dof 0")
    sites = np.array([robot.site_id[s] for s in robot.sole_sites], np.int32)
    root = int(robot.body_id[robot.root_body])
    post = np.zeros(m.nv)
    post[np.asarray(robot.dof_adr)] = 1.0
    sub = K.subtree_mask(m, root)
    return IKConstants(
        sole_site=jnp.asarray(sites),
        sole_body=jnp.asarray(m.site_bodyid[sites].astype(np.int32)),
        root_body=jnp.asarray(root, jnp.int32),
        joint_qpos_adr=jnp.asarray(np.asarray(robot.qpos_adr, np.int32)),
        joint_dof_adr=jnp.asarray(np.asarray(robot.dof_adr, np.int32)),
        jnt_lo=jnp.asarray(robot.jnt_range[:, 0]),
        jnt_hi=jnp.asarray(robot.jnt_range[:, 1]),
        posture_mask=jnp.asarray(post),
        dof_mask=jnp.asarray(K.ancestor_dof_mask(m)),
        in_subtree=jnp.asarray(sub),
        total_mass=jnp.asarray(float(np.sum(m.body_mass * sub))),
    )


# --------------------------------------------------------------------------------------
# Limits
# --------------------------------------------------------------------------------------
def _tilt_correction(R: jax.Array, theta_lim: Any) -> jax.Array:
    """World-frame rotation vector bringing the tilt of ``R`` down to ``theta_lim``."""
    z = R[:, 2]
    s = jnp.sqrt(z[0] ** 2 + z[1] ** 2 + 1e-30)
    tilt = jnp.arctan2(s, z[2])
    excess = jnp.maximum(tilt - theta_lim, 0.0)
    axis = jnp.stack([z[1], -z[0], jnp.zeros_like(z[0])]) / jnp.maximum(s, 1e-12)
    return excess * axis


def limit_tilt_quat(quat: jax.Array, theta_lim: Any) -> jax.Array:
    """Rotate a wxyz quaternion about a horizontal axis so its tilt is <= ``theta_lim``."""
    w = _tilt_correction(K.quat_to_mat(quat), theta_lim)
    out = K.quat_mul(K.quat_exp(w), quat)
    return out / jnp.linalg.norm(out)


def limit_tilt_rot(R: jax.Array, theta_lim: Any) -> jax.Array:
    """Rotation matrix version of :func:`limit_tilt_quat` (yaw kept)."""
    return K.quat_to_mat(K.quat_exp(_tilt_correction(R, theta_lim))) @ R


def _enforce_limits(q: jax.Array, c: IKConstants, theta_lim: Any) -> jax.Array:
    qj = jnp.clip(q[c.joint_qpos_adr], c.jnt_lo.astype(q.dtype), c.jnt_hi.astype(q.dtype))
    q = q.at[c.joint_qpos_adr].set(qj)
    return q.at[3:7].set(limit_tilt_quat(q[3:7], theta_lim))


# --------------------------------------------------------------------------------------
# Tasks
# --------------------------------------------------------------------------------------
def _momentum_matrix(mx: Any, d: Any, c: IKConstants) -> jax.Array:
    dt = d.cdof.dtype
    return K.momentum_matrix_masked(mx, d, c.dof_mask.astype(dt), c.in_subtree.astype(dt),
                                    c.root_body)


def centroidal_momentum(mx: Any, d: Any, c: IKConstants) -> jax.Array:
    """(3,) centroidal angular momentum ``A_G(q) qvel`` of MJX data ``d`` (after kinematics
    and ``com_pos``; N m s, about the robot's COM, world axes), the same as C MuJoCo's
    ``subtree_angmom`` of the root: the measured counterpart of the IK's momentum task."""
    return _momentum_matrix(mx, d, c) @ d.qvel


def _residual(mx: Any, d: Any, q: jax.Array, q_tick: jax.Array, tg: IKTargets,
              root_rot_t: jax.Array, c: IKConstants,
              momentum: bool = True) -> tuple[jax.Array, jax.Array]:
    """Stacked ``target - current`` residual (21 + nv,) at kinematics ``d`` of ``q``.

    Also returns ``A_G(q)`` (3, nv); the momentum rows are in N m s (unscaled). Without
    ``momentum`` (static) ``A_G`` is not computed: zeros, and the momentum rows are 0.
    """
    ps = d.site_xpos[c.sole_site]                                  # (2, 3)
    Rs = d.site_xmat[c.sole_site].reshape(2, 3, 3)
    e_pos = tg.sole_pos - ps
    e_rot = jax.vmap(lambda Rt, R: K.rot_log(Rt @ R.T))(tg.sole_rot, Rs)
    e_com = tg.com - d.subtree_com[c.root_body]
    e_root = K.rot_log(root_rot_t @ d.xmat[c.root_body].reshape(3, 3).T)
    if momentum:
        A = _momentum_matrix(mx, d, c)
        e_mom = tg.ang_mom - A @ K.difference(q_tick, q) / tg.dt
    else:
        A = jnp.zeros((3, mx.nv), q.dtype)
        e_mom = jnp.zeros(3, q.dtype)
    e_post = c.posture_mask.astype(q.dtype) * K.difference(q, tg.q_ref.astype(q.dtype))
    e = jnp.concatenate([e_pos[0], e_rot[0], e_pos[1], e_rot[1], e_com, e_root, e_mom,
                         e_post])
    return e, A


def _jacobian_analytic(mx: Any, d: Any, A: jax.Array, tg: IKTargets,
                       c: IKConstants) -> jax.Array:
    """d(current)/d(tangent) (21 + nv, nv) from ``cdof``; see the module docstring."""
    dt = d.cdof.dtype
    mask = c.dof_mask.astype(dt)
    rot, lin = d.cdof[:, :3], d.cdof[:, 3:]                        # (nv, 3)
    c0 = d.subtree_com[np.asarray(mx.body_rootid)]                 # (nbody, 3)

    def point_jac(p, body):                                        # (3, nv) each
        mk = mask[body][:, None]
        jp = mk * (lin + jnp.cross(rot, p - c0[body]))
        return jp.T, (mk * rot).T

    jps, jrs = jax.vmap(point_jac)(d.site_xpos[c.sole_site], c.sole_body)
    mb = mx.body_mass * c.in_subtree.astype(dt)                    # (nbody,)
    Mv = mb @ mask                                                 # (nv,)
    Sv = mask.T @ (mb[:, None] * (d.xipos - c0))                   # (nv, 3)
    j_com = ((Mv[:, None] * lin + jnp.cross(rot, Sv)) / c.total_mass.astype(dt)).T
    j_root = (mask[c.root_body][:, None] * rot).T
    j_post = jnp.diag(c.posture_mask.astype(dt))
    return jnp.concatenate([jps[0], jrs[0], jps[1], jrs[1], j_com, j_root, A / tg.dt,
                            j_post], axis=0)


def _mom_scale(A: jax.Array, d: Any, tg: IKTargets, c: IKConstants) -> jax.Array:
    """(3,) row scale ``dt / diag(I_G)`` turning momentum rows (N m s) into rad.

    ``I_G`` (world) is the centroidal composite inertia, ``A_G``'s block on the root's
    angular velocity (local frame) times ``R_root^T``. Held constant in the jacobian.
    """
    R = d.xmat[c.root_body].reshape(3, 3)
    diag_I = jnp.sum(A[:, 3:6] * R, axis=1)
    return jax.lax.stop_gradient(tg.dt / jnp.maximum(diag_I, 1e-9))


def _weight_rows(w: IKWeights, c: IKConstants, dtype: Any) -> jax.Array:
    one = lambda x, n: jnp.full((n,), x, dtype)                    # noqa: E731
    ws = jnp.asarray(w.sole, dtype)
    return jnp.concatenate([one(ws[0], 6), one(ws[1], 6), one(w.com, 3), one(w.root, 3),
                            one(w.ang_mom, 3), jnp.asarray(w.posture, dtype) *
                            c.posture_mask.astype(dtype)])


# --------------------------------------------------------------------------------------
# IK step
# --------------------------------------------------------------------------------------
def cho_solve_unrolled(H: jax.Array, b: jax.Array) -> jax.Array:
    """``H^-1 b`` for a small SPD ``H`` (n, n), by a Cholesky factorisation written out
    element by element (left-looking, unrolled at trace time; n is static).

    The same result as ``jax.scipy.linalg.cho_solve(cho_factor(H), b)``, built from
    multiplies, adds and square roots only, so that under ``vmap`` XLA fuses it into a
    few elementwise kernels over the batch instead of calling the batched LAPACK /
    cuSOLVER and cuBLAS triangular-solve kernels, which are slow for many tiny matrices
    (on an H100 the IK's two batched 20 x 20 solves took a tenth of the closed loop's
    kernel time).
    Also keeps the IK out of jaxlib's CPU LAPACK thread pool (``capjax.parallel``).
    Cost: O(n^2) operations in the graph (compile time grows with n^2).
    """
    n = H.shape[-1]
    cols = []                    # cols[j] = L[j:, j], the factor's column j from the diagonal
    for j in range(n):
        v = H[j:, j]
        for k in range(j):       # L[i, j] L[j, j] = H[i, j] - sum_k<j L[i, k] L[j, k]
            v = v - cols[k][j - k:] * cols[k][j - k]
        d = jnp.sqrt(v[0])
        cols.append(jnp.concatenate([d[None], v[1:] / d]))
    y = []                       # L y = b
    for i in range(n):
        s = b[i]
        for k in range(i):
            s = s - cols[k][i - k] * y[k]
        y.append(s / cols[i][0])
    x = [None] * n               # L^T x = y
    for i in reversed(range(n)):
        s = y[i]
        for k in range(i + 1, n):
            s = s - cols[i][k - i] * x[k]
        x[i] = s / cols[i][0]
    return jnp.stack(x)


def _cho_solve_lapack(H: jax.Array, b: jax.Array) -> jax.Array:
    return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(H), b)


_LINSOLVES = {"lapack": _cho_solve_lapack, "unrolled": cho_solve_unrolled}
#: The values of ``ik_step``'s ``linsolve`` (and ``MjxConfig.ik_linsolve``).
LINSOLVES = tuple(_LINSOLVES)


def ik_step(mx: Any, robot_consts: IKConstants, q: jax.Array, targets: IKTargets,
            weights: IKWeights, n_iter: int, theta_lim: Any, *,
            jacobian: str = "analytic", linsolve: str = "lapack", report: bool = True,
            data: Any = None, momentum: bool = True) -> tuple[jax.Array, IKInfo | None]:
    """One control tick of LM whole-body IK: ``n_iter`` iterations from ``q``.

    Args:
        mx: MJX model (``robots.mjx_model(robot)``); its dtype is the compute dtype.
        robot_consts: :func:`ik_constants` of the robot.
        q: (nq,) start posture of this tick (warm start: the previous tick's output).
        targets, weights: :class:`IKTargets`, :class:`IKWeights`.
        n_iter: static number of LM iterations.
        theta_lim: root tilt limit (rad); the root target is tilt-limited too.
        jacobian: static, ``"analytic"`` (cdof-based, fast) or ``"jacfwd"`` (exact).
        linsolve: static, how the LM steps' nv x nv systems are solved: ``"lapack"``
            (``jax.scipy.linalg.cho_solve``) or ``"unrolled"`` (:func:`cho_solve_unrolled`;
            the same step to rounding, a speed setting).
        report: static; False skips the task errors at the returned posture (one forward
            kinematics pass of ``n_iter + 1``) and returns ``info = None``; the posture is
            the same.
        data: optional MJX Data template (``mjx.make_data(mx)``).
        momentum: static; False drops the centroidal-momentum task altogether (``A_G`` is
            not computed, its rows are zero, ``weights.ang_mom`` is ignored): what the
            momentum task costs, measured by ``studies/bench_am_cost.py``.

    Returns:
        ``(q_new, info)``: the posture after limits and :class:`IKInfo` at ``q_new``
        (None when ``report`` is False).
    """
    from capjax._mjx import mjx

    if jacobian not in ("analytic", "jacfwd"):
        raise ConfigError(f"ik_step jacobian = {jacobian!r} must be 'analytic' or 'jacfwd'")
    if linsolve not in LINSOLVES:
        raise ConfigError(f"ik_step linsolve = {linsolve!r} must be one of {list(LINSOLVES)}")
    solve = _LINSOLVES[linsolve]
    c = robot_consts
    d0 = mjx.make_data(mx) if data is None else data
    dtype = d0.qpos.dtype
    q_tick = jnp.asarray(q, dtype)
    root_t = limit_tilt_rot(jnp.asarray(targets.root_rot, dtype), theta_lim)
    W = _weight_rows(weights, c, dtype)
    nv = mx.nv

    def fk(qq):
        return K.forward_kinematics(mx, qq, d0)

    def lm_update(qq, d, e, A):
        if jacobian == "analytic":
            J = _jacobian_analytic(mx, d, A, targets, c)
        else:
            def res(dlt):
                q1 = K.integrate(qq, dlt)
                return _residual(mx, fk(q1), q1, q_tick, targets, root_t, c, momentum)[0]
            J = -jax.jacfwd(res)(jnp.zeros(nv, dtype))
        rows = jnp.ones_like(e)
        if momentum:
            rows = rows.at[ROW_MOMENTUM].set(_mom_scale(A, d, targets, c))
        es, Js = rows * e, rows[:, None] * J
        WJ = W[:, None] * Js
        lam = jnp.dot(es, W * es) + _LAMBDA0
        H = Js.T @ WJ + lam * jnp.eye(nv, dtype=dtype)
        dq = solve(H, WJ.T @ es)
        # Joint limits, one active-set pass: the joints this step would push past a limit
        # are moved to it and frozen, and the rest re-solve the LM step for what is left
        # (so the soles are kept by the other joints rather than lost to clipping).
        qj, sj = qq[c.joint_qpos_adr], dq[c.joint_dof_adr]
        lo, hi = c.jnt_lo.astype(dtype), c.jnt_hi.astype(dtype)
        tj = jnp.clip(qj + sj, lo, hi)
        viol = (qj + sj > hi) | (qj + sj < lo)
        dq_c = jnp.zeros(nv, dtype).at[c.joint_dof_adr].set(jnp.where(viol, tj - qj, 0.0))
        free = jnp.ones(nv, dtype).at[c.joint_dof_adr].set(jnp.where(viol, 0.0, 1.0))
        e2, J2 = es - Js @ dq_c, Js * free[None, :]
        WJ2 = W[:, None] * J2
        H2 = J2.T @ WJ2 + lam * jnp.eye(nv, dtype=dtype)
        dq2 = solve(H2, WJ2.T @ e2)
        dq = jnp.where(jnp.any(viol), dq2 * free + dq_c, dq)
        return _enforce_limits(K.integrate(qq, dq), c, theta_lim)

    # n_iter + 1 passes of one body (one FK in the graph): pass i evaluates the tasks at
    # q_i; passes < n_iter update q (the loop index is never batched, so the cond stays a
    # branch under vmap); the last pass only yields the errors at the returned q, and is
    # left out without ``report``.
    def body(i, carry):
        qq, _ = carry
        d = fk(qq)
        e, A = _residual(mx, d, qq, q_tick, targets, root_t, c, momentum)
        tilt = K.tilt_angle(d.xmat[c.root_body].reshape(3, 3))
        info_rows = jnp.concatenate([e, d.subtree_com[c.root_body], tilt[None]])
        q_next = jax.lax.cond(i < n_iter, lambda: lm_update(qq, d, e, A), lambda: qq)
        return q_next, info_rows

    n_e = _ROWS_TASK + nv
    init = (q_tick, jnp.zeros(n_e + 4, dtype))
    q_new, rows = jax.lax.fori_loop(0, n_iter + int(report), body, init)
    if not report:
        return q_new, None
    e = rows[:n_e]
    info = IKInfo(
        sole_pos_err=jnp.stack([jnp.linalg.norm(e[ROW_LEFT_POS]), jnp.linalg.norm(e[ROW_RIGHT_POS])]),
        sole_rot_err=jnp.stack([jnp.linalg.norm(e[ROW_LEFT_ROT]), jnp.linalg.norm(e[ROW_RIGHT_ROT])]),
        com_err=jnp.linalg.norm(e[ROW_COM]),
        root_rot_err=jnp.linalg.norm(e[ROW_ROOT]),
        ang_mom=targets.ang_mom - e[ROW_MOMENTUM],
        ang_mom_err=jnp.linalg.norm(e[ROW_MOMENTUM]),
        tilt=rows[n_e + 3],
        com=rows[n_e:n_e + 3],
    )
    return q_new, info


def targets_at(mx: Any, robot_consts: IKConstants, q: jax.Array, dt: Any = 0.002,
               data: Any = None) -> IKTargets:
    """Targets that hold posture ``q``: its soles, COM and root rotation; zero momentum."""
    c = robot_consts
    d = K.forward_kinematics(mx, q, data)
    return IKTargets(
        sole_pos=d.site_xpos[c.sole_site],
        sole_rot=d.site_xmat[c.sole_site].reshape(2, 3, 3),
        com=d.subtree_com[c.root_body],
        root_rot=d.xmat[c.root_body].reshape(3, 3),
        ang_mom=jnp.zeros(3, d.qpos.dtype),
        dt=jnp.asarray(dt, d.qpos.dtype),
        q_ref=jnp.asarray(q, d.qpos.dtype),
    )
