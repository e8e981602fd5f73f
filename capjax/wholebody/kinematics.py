"""Kinematic helpers on MJX for the whole-body IK.

All functions are pure JAX, jit-able and dtype-agnostic: they compute in the dtype of the
MJX model / ``q`` they are given (an MJX model made under ``jax_enable_x64`` is float64,
otherwise float32).

Conventions (MuJoCo's):

* ``q`` (nq,) generalized position; the floating base is a free joint whose 7 qpos are
  position (world, m) and orientation quaternion ``(w, x, y, z)``.
* tangent vectors / velocities have size nv; the free joint's 6 dofs are the linear part
  (world frame) then the angular part (**local** body frame), as ``qvel`` and
  ``mujoco.mj_integratePos``.
* :func:`integrate` / :func:`difference` assume the layout of capjax robots: the free root
  joint first (qpos 0:7, dof 0:6), then scalar (hinge/slide) joints with
  ``qpos = dof + 1``. :func:`check_layout` verifies this on an ``MjModel``.

Example::

    d = forward_kinematics(mx, q)
    c = com(d, root_body)
    p, R = site_pose(d, site_id)
    L = centroidal_angular_momentum(mx, d, qvel)     # about the COM, world frame, N m s
    A = centroidal_momentum_matrix(mx, d)            # (3, nv), L = A @ qvel

The IK (:mod:`capjax.wholebody.ik`) uses the ``*_masked`` variants with host-built masks.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "ancestor_dof_mask",
    "angular_momentum_masked",
    "momentum_matrix_masked",
    "centroidal_angular_momentum",
    "centroidal_momentum_matrix",
    "check_layout",
    "com",
    "difference",
    "forward_kinematics",
    "integrate",
    "quat_exp",
    "quat_log",
    "quat_mul",
    "quat_to_mat",
    "root_rotation",
    "rot_log",
    "site_pose",
    "subtree_mask",
    "tilt_angle",
]

# --------------------------------------------------------------------------------------
# Quaternion / rotation helpers (wxyz; safe derivatives at zero rotation)
# --------------------------------------------------------------------------------------
_SMALL = 1e-12


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product ``a * b`` of wxyz quaternions."""
    w1, x1, y1, z1 = a[0], a[1], a[2], a[3]
    w2, x2, y2, z2 = b[0], b[1], b[2], b[3]
    return jnp.stack([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def quat_exp(w: jax.Array) -> jax.Array:
    """Unit quaternion of the rotation vector ``w`` (3,) (rad); smooth at ``w = 0``."""
    t2 = jnp.dot(w, w)
    small = t2 < 1e-8
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    c = jnp.where(small, 1.0 - t2 / 8.0, jnp.cos(0.5 * t))
    s = jnp.where(small, 0.5 - t2 / 48.0, jnp.sin(0.5 * t) / t)
    return jnp.concatenate([c[None], s * w])


def quat_log(q: jax.Array) -> jax.Array:
    """Rotation vector (3,) of a unit wxyz quaternion (shortest rotation, angle <= pi)."""
    q = jnp.where(q[0] < 0.0, -q, q)
    v = q[1:]
    n2 = jnp.dot(v, v)
    small = n2 < 1e-12
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    w0 = jnp.where(small, 1.0, q[0])
    f = jnp.where(small, 2.0 / w0 * (1.0 - n2 / (3.0 * w0 * w0)),
                  2.0 * jnp.arctan2(n, q[0]) / n)
    return f * v


def quat_to_mat(q: jax.Array) -> jax.Array:
    """(3, 3) rotation matrix of a wxyz quaternion (normalized first)."""
    q = q / jnp.linalg.norm(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ])


def rot_log(R: jax.Array) -> jax.Array:
    """Rotation vector (3,) of a rotation matrix; accurate for angles well below pi.

    Smooth at the identity (used for task errors, which are small). Near pi the axis is
    ill-conditioned; IK errors never get there.
    """
    v = 0.5 * jnp.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    c = 0.5 * (jnp.trace(R) - 1.0)
    s2 = jnp.dot(v, v)
    small = s2 < 1e-12
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    f = jnp.where(small, 1.0 + s2 / 6.0, jnp.arctan2(s, c) / s)
    return f * v


def tilt_angle(R: jax.Array) -> jax.Array:
    """Angle (rad) between the body z axis (``R[:, 2]``) and the world vertical."""
    z = R[:, 2]
    h2 = z[0] ** 2 + z[1] ** 2
    h = jnp.where(h2 > _SMALL, jnp.sqrt(jnp.where(h2 > _SMALL, h2, 1.0)), h2)
    return jnp.arctan2(h, z[2])


# --------------------------------------------------------------------------------------
# Configuration space
# --------------------------------------------------------------------------------------
def check_layout(m: Any) -> None:
    """Raise ``ValueError`` unless ``m`` (MjModel) is a free root first + scalar joints."""
    import mujoco

    if m.njnt < 1 or m.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE or \
            m.jnt_qposadr[0] != 0 or m.jnt_dofadr[0] != 0:
        raise ValueError("whole-body kinematics needs the free root joint first "
                         "(qpos 0:7, dof 0:6)")
    for j in range(1, m.njnt):
        if int(m.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE),
                                      int(mujoco.mjtJoint.mjJNT_SLIDE)):
            raise ValueError(f"joint {m.joint(j).name!r}: only hinge/slide joints may follow "
                             f"the root")
        if m.jnt_qposadr[j] != m.jnt_dofadr[j] + 1:
            raise ValueError(f"joint {m.joint(j).name!r}: qpos address must be dof + 1")
    if m.nq != m.nv + 1:
        raise ValueError(f"nq = {m.nq} must be nv + 1 = {m.nv + 1}")


def integrate(q: jax.Array, dq: jax.Array) -> jax.Array:
    """``q (+) dq``: MuJoCo's ``mj_integratePos(q, dq, 1)`` for a free root + scalar joints.

    Root position += ``dq[0:3]`` (world); root quaternion ``<- quat * exp(dq[3:6])``
    (``dq[3:6]`` in the local body frame), renormalized; joints ``q[7:] += dq[6:]``.
    """
    quat = quat_mul(q[3:7], quat_exp(dq[3:6]))
    quat = quat / jnp.linalg.norm(quat)
    return jnp.concatenate([q[0:3] + dq[0:3], quat, q[7:] + dq[6:]])


def difference(q0: jax.Array, q1: jax.Array) -> jax.Array:
    """Tangent ``dq`` (nv,) with ``integrate(q0, dq) == q1`` (``mj_differentiatePos``)."""
    dquat = quat_mul(q0[3:7] * jnp.array([1.0, -1.0, -1.0, -1.0], q0.dtype), q1[3:7])
    dquat = dquat / jnp.linalg.norm(dquat)
    return jnp.concatenate([q1[0:3] - q0[0:3], quat_log(dquat), q1[7:] - q0[7:]])


# --------------------------------------------------------------------------------------
# Forward kinematics and centroidal quantities
# --------------------------------------------------------------------------------------
def forward_kinematics(mx: Any, q: jax.Array, data: Any = None) -> Any:
    """MJX Data after ``mjx.kinematics`` + ``mjx.com_pos`` at ``q``.

    Filled: xpos, xquat, xmat, xipos, ximat, site_xpos/site_xmat, subtree_com, cdof,
    cinert. ``data`` is a template (e.g. ``mjx.make_data(mx)``); made here if omitted.
    """
    from capjax._mjx import mjx

    d = mjx.make_data(mx) if data is None else data
    d = d.replace(qpos=q.astype(d.qpos.dtype))
    d = mjx.kinematics(mx, d)
    return mjx.com_pos(mx, d)


def com(d: Any, root_body: int | jax.Array = 1) -> jax.Array:
    """(3,) COM (world, m) of the subtree of ``root_body`` (the whole robot for its root)."""
    return d.subtree_com[root_body]


def site_pose(d: Any, site_id: int | jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(pos (3,), rot (3, 3))`` of a site in the world; ``rot`` columns = site axes."""
    return d.site_xpos[site_id], d.site_xmat[site_id].reshape(3, 3)


def root_rotation(q: jax.Array) -> jax.Array:
    """(3, 3) world rotation of the floating base from ``q[3:7]``."""
    return quat_to_mat(q[3:7])


def ancestor_dof_mask(mx: Any) -> np.ndarray:
    """(nbody, nv) float numpy array: 1 where dof ``v`` moves body ``b`` (v is on b's path).

    Computed on the host from the model's static ``body_parentid`` / ``dof_bodyid``.
    """
    parent = np.asarray(mx.body_parentid)
    dof_body = np.asarray(mx.dof_bodyid)
    nbody, nv = parent.shape[0], dof_body.shape[0]
    mask = np.zeros((nbody, nv))
    for b in range(nbody):
        a = b
        while a > 0:
            mask[b, dof_body == a] = 1.0
            a = int(parent[a])
    return mask


def centroidal_angular_momentum(mx: Any, d: Any, qvel: jax.Array,
                                root_body: int = 1) -> jax.Array:
    """Angular momentum (3,) about the COM of ``root_body``'s subtree, world frame, N m s.

    ``L = sum_b m_b (x_b - G) x v_b + R_b I_b R_b^T w_b`` over the bodies of the subtree,
    with ``x_b = xipos``, ``R_b = ximat``, ``I_b = body_inertia`` (principal) and the body
    velocities built from ``d.cdof`` (``d`` from :func:`forward_kinematics`): the spatial
    velocity of body b at its tree's root COM is ``sum_v mask[b, v] cdof_v qvel_v``.
    It equals C MuJoCo's ``subtree_angmom[root_body]`` (``mj_subtreeVel``). Linear in
    ``qvel``; :func:`centroidal_momentum_matrix` gives ``A_G`` with ``L = A_G qvel``.
    ``root_body`` is a static int (the masks are built on the host).
    """
    dt = d.cdof.dtype
    return angular_momentum_masked(
        mx, d, qvel, jnp.asarray(ancestor_dof_mask(mx), dt),
        jnp.asarray(subtree_mask(mx, root_body), dt), root_body)


def angular_momentum_masked(mx: Any, d: Any, qvel: jax.Array, dof_mask: jax.Array,
                            in_subtree: jax.Array, root_body: Any) -> jax.Array:
    """:func:`centroidal_angular_momentum` with precomputed masks (traceable root_body).

    ``dof_mask`` = :func:`ancestor_dof_mask` (nbody, nv); ``in_subtree`` (nbody,) 1 for the
    bodies of ``root_body``'s subtree.
    """
    cv = dof_mask @ (d.cdof * qvel[:, None])                              # (nbody, 6)
    w, v0 = cv[:, :3], cv[:, 3:]
    c0 = d.subtree_com[np.asarray(mx.body_rootid)]                        # (nbody, 3)
    vb = v0 + jnp.cross(w, d.xipos - c0)                                  # at xipos
    G = d.subtree_com[root_body]
    m = mx.body_mass * in_subtree
    lin = jnp.sum(m[:, None] * jnp.cross(d.xipos - G, vb), axis=0)
    Rw = jnp.einsum("bji,bj->bi", d.ximat, w)                             # R^T w
    rot = jnp.einsum("bij,bj->bi", d.ximat, (mx.body_inertia * in_subtree[:, None]) * Rw)
    return lin + jnp.sum(rot, axis=0)


def subtree_mask(mx: Any, root_body: int) -> np.ndarray:
    """(nbody,) float numpy array: 1 for the bodies of ``root_body``'s subtree."""
    parent = np.asarray(mx.body_parentid)
    out = np.zeros(parent.shape[0])
    for b in range(parent.shape[0]):
        a = b
        while True:
            if a == root_body:
                out[b] = 1.0
                break
            if a == 0:
                break
            a = int(parent[a])
    return out


def centroidal_momentum_matrix(mx: Any, d: Any, root_body: int = 1) -> jax.Array:
    """``A_G(q)`` (3, nv) with ``L = A_G qvel`` (closed form of the jacobian of
    :func:`centroidal_angular_momentum` w.r.t. ``qvel``); ``root_body`` static."""
    dt = d.cdof.dtype
    return momentum_matrix_masked(mx, d, jnp.asarray(ancestor_dof_mask(mx), dt),
                                  jnp.asarray(subtree_mask(mx, root_body), dt), root_body)


def momentum_matrix_masked(mx: Any, d: Any, dof_mask: jax.Array, in_subtree: jax.Array,
                           root_body: Any) -> jax.Array:
    """:func:`centroidal_momentum_matrix` with precomputed masks (traceable root_body).

    Column v: ``A[:, v] = S_v x lin_v + Q_v rot_v`` with ``cdof_v = (rot_v, lin_v)``,
    ``S_v = sum_b mask[b,v] m_b (x_b - G)`` and
    ``Q_v = sum_b mask[b,v] (R_b I_b R_b^T - m_b [x_b - G]x [x_b - c0]x)``.
    """
    rot, lin = d.cdof[:, :3], d.cdof[:, 3:]
    G = d.subtree_com[root_body]
    c0 = d.subtree_com[np.asarray(mx.body_rootid)]
    m = mx.body_mass * in_subtree
    a = d.xipos - G
    r = d.xipos - c0
    Iw = jnp.einsum("bij,bj,bkj->bik", d.ximat, mx.body_inertia * in_subtree[:, None],
                    d.ximat)
    P = Iw - m[:, None, None] * jnp.einsum("bij,bjk->bik", _skew(a), _skew(r))
    S = dof_mask.T @ (m[:, None] * a)                                     # (nv, 3)
    Q = jnp.einsum("bv,bij->vij", dof_mask, P)                            # (nv, 3, 3)
    return (jnp.cross(S, lin) + jnp.einsum("vij,vj->vi", Q, rot)).T


def _skew(v: jax.Array) -> jax.Array:
    """(..., 3, 3) cross-product matrices of (..., 3) vectors."""
    z = jnp.zeros_like(v[..., 0])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return jnp.stack([jnp.stack([z, -w, y], -1), jnp.stack([w, z, -x], -1),
                      jnp.stack([-y, x, z], -1)], -2)
