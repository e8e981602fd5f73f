"""State estimation from an MJX state: COG, capture point, soles, contacts, measured ZMP.

Everything is read from an ``mjx.Data`` after ``mjx.step`` (which has run the kinematics,
``com_pos``, ``com_vel``, collision and the constraint solver). Contact slots are laid out
statically by MJX for a given model; :func:`contact_layout` reads that layout once on the
host so the jitted code indexes plain integer arrays.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from capjax._struct import pytree_dataclass


@dataclasses.dataclass(frozen=True)
class ContactLayout:
    """Static contact-slot indices: which MJX contact rows are soles or fall geoms.

    left, right: each sole's slots with the floor; fall: the fall geoms' slots with the
    floor and the terrain step. With a terrain step (:func:`capjax.robots.with_step`),
    left_step / right_step: each sole's slots with the step, in the order of ``left`` /
    ``right`` (the same contact geom at the same position); empty without one."""

    left: tuple[int, ...]
    right: tuple[int, ...]
    fall: tuple[int, ...]
    left_step: tuple[int, ...] = ()
    right_step: tuple[int, ...] = ()


def contact_layout(robot, mx, data=None) -> ContactLayout:
    """Map MJX's (static) contact slots to the robot's geoms. ``data``: MJX Data already in
    MJX's contact layout (the plant passes its start state); default: one ``mjx.collision``
    pass at the nominal posture (which geoms a slot holds does not depend on the state;
    collision alone compiles in about a second where a whole ``mjx.forward`` took 8-10 s on
    a 2-core CPU)."""
    dx = data
    if dx is None:
        import mujoco
        from capjax._mjx import mjx

        m = robot.mj_model
        d = mujoco.MjData(m)
        d.qpos[:] = robot.qpos0
        mujoco.mj_forward(m, d)
        dx = jax.jit(mjx.collision)(mx, mjx.put_data(m, d))
    geoms = np.asarray(dx._impl.contact.geom)  # (ncon, 2)  # noqa: SLF001
    step = int(getattr(robot, "step_geom_id", -1))
    ground = [robot.floor_geom_id] + ([step] if step >= 0 else [])
    other = np.where(np.isin(geoms[:, 0], ground), geoms[:, 1], geoms[:, 0])
    on_step = np.any(geoms == step, axis=1) if step >= 0 else np.zeros(len(geoms), bool)

    def slots(ids, mask):
        return tuple(int(i) for i in np.nonzero(np.isin(other, ids) & mask)[0])

    left = slots(robot.sole_geom_ids[0], ~on_step)
    right = slots(robot.sole_geom_ids[1], ~on_step)
    fall = slots(robot.fall_geom_ids, np.ones(len(geoms), bool))
    if step < 0:
        return ContactLayout(left, right, fall)

    def twin(idx):  # each floor slot's step slot of the same sole geom
        out = []
        for i in idx:
            j = [k for k in np.nonzero(on_step & (other == other[i]))[0]]
            if len(j) != 1:
                raise ValueError(f"sole geom {other[i]} has {len(j)} contact slots with the "
                                 f"terrain step (one expected: a sphere)")
            out.append(int(j[0]))
        return tuple(out)

    return ContactLayout(left, right, fall, twin(left), twin(right))


@pytree_dataclass
class Estimate:
    """Measured state (world frame).

    com, com_vel: (3,) m, m/s. cp: (2,) m (Eq. 15 with the measured omega).
    sole_pos: (2, 3) m, left/right sole sites. sole_rot: (2, 3, 3).
    sole_force: (2,) N, normal contact force per sole. contact: (2,) bool (force > 5 % of
    the weight). zmp: (2,) m from the sole contact forces (NaN-free: the COM projection
    when nothing touches). fall_contact: bool, a non-foot geom touches the floor.
    root_tilt: (2,) rad, (pitch, roll) of the root link, in the controller's CMP order.
    root_rate: (2,) rad/s, its rate. torso_tilt, torso_rate: the same for the torso (the
    upper body that the angular-momentum strategy rotates). sole_points: (2, n, 2) m,
    horizontal positions of each sole's contact points (its sphere-floor contacts; the
    shorter list padded by repeating its last point), for slip.
    """

    com: jax.Array
    com_vel: jax.Array
    cp: jax.Array
    sole_pos: jax.Array
    sole_rot: jax.Array
    sole_force: jax.Array
    contact: jax.Array
    zmp: jax.Array
    fall_contact: jax.Array
    root_tilt: jax.Array
    root_rate: jax.Array
    torso_tilt: jax.Array
    torso_rate: jax.Array
    sole_points: jax.Array


def com_velocity(mx, d, root_body: int):
    """Whole-body COM velocity (3,) from MJX's com-based body velocities ``cvel``."""
    cvel = d.cvel  # (nbody, 6): [angular, linear] at subtree_com of each body's root
    c = d.subtree_com[root_body]
    v = cvel[:, 3:] + jnp.cross(cvel[:, :3], d.xipos - c)
    mass = mx.body_mass
    return jnp.sum(mass[:, None] * v, axis=0) / jnp.sum(mass)


def _normal_forces(mx, d):
    import capjax._mjx  # noqa: F401 - mujoco.mjx first, quietly
    from mujoco.mjx._src import support

    force, idx = support.contact_force_dim(mx, d, 3)
    fn = jnp.zeros(d._impl.contact.dist.shape[0], force.dtype).at[idx].set(force[:, 0])  # noqa: SLF001
    return fn


def tilt_from_rot(rot):
    """(pitch, roll) of a rotation matrix's z axis from vertical (rad): pitch > 0 leans the
    body forward (+x), roll > 0 leans it left (+y)."""
    z = rot[:, 2]
    return jnp.stack([jnp.arctan2(z[0], z[2]), jnp.arctan2(z[1], z[2])])


def estimate(mx, d, consts, layout: ContactLayout, omega_):
    """Measured :class:`Estimate` from ``d``; ``consts``: ``EstimatorConsts``."""
    com = d.subtree_com[consts.root_body]
    com_vel = com_velocity(mx, d, consts.root_body)
    cp = com[:2] + com_vel[:2] / omega_
    sites = jnp.asarray(consts.sole_sites, jnp.int32)
    sole_pos = d.site_xpos[sites]
    sole_rot = d.site_xmat[sites]
    fn = _normal_forces(mx, d)
    pos = d._impl.contact.pos  # noqa: SLF001
    # (a sole's slots with the terrain step count as support alike)
    lidx = jnp.asarray(layout.left + layout.left_step, jnp.int32)
    ridx = jnp.asarray(layout.right + layout.right_step, jnp.int32)
    fl = jnp.maximum(fn[lidx], 0.0)
    fr = jnp.maximum(fn[ridx], 0.0)
    sole_force = jnp.stack([jnp.sum(fl), jnp.sum(fr)])
    total = jnp.sum(sole_force)
    moment = jnp.sum(fl[:, None] * pos[lidx, :2], axis=0) + jnp.sum(fr[:, None] * pos[ridx, :2], axis=0)
    zmp = jnp.where(total > 1.0, moment / jnp.maximum(total, 1.0), com[:2])
    contact = sole_force > 0.05 * consts.weight
    if layout.fall:
        fidx = jnp.asarray(layout.fall, jnp.int32)
        fall_contact = jnp.any(fn[fidx] > 1.0) | jnp.any(d._impl.contact.dist[fidx] < 0.0)  # noqa: SLF001
    else:
        fall_contact = jnp.asarray(False)
    root_rot = d.xmat[consts.root_body]
    w_local = d.qvel[consts.root_dof + 3: consts.root_dof + 6]
    w_world = root_rot @ w_local
    root_rate = jnp.stack([w_world[1], -w_world[0]])  # d(pitch)/dt, d(roll)/dt (small angles)
    w_torso = d.cvel[consts.torso_body, :3]  # world angular velocity of the torso
    n = max(len(layout.left), len(layout.right))
    pad = lambda idx: list(idx) + [idx[-1]] * (n - len(idx))  # noqa: E731
    pts = pos[jnp.asarray([pad(layout.left), pad(layout.right)], jnp.int32), :2]
    if layout.left_step:
        # (per contact sphere, the point of whichever ground it is nearer: the floor's or
        # the step's; the other slot's point lies half way to a surface it does not touch)
        fi = jnp.asarray([pad(layout.left), pad(layout.right)], jnp.int32)
        si = jnp.asarray([pad(layout.left_step), pad(layout.right_step)], jnp.int32)
        dist = d._impl.contact.dist  # noqa: SLF001
        pts = jnp.where((dist[si] < dist[fi])[..., None], pos[si, :2], pts)
    return Estimate(com=com, com_vel=com_vel, cp=cp, sole_pos=sole_pos, sole_rot=sole_rot,
                    sole_force=sole_force, contact=contact, zmp=zmp, fall_contact=fall_contact,
                    root_tilt=tilt_from_rot(root_rot), root_rate=root_rate,
                    torso_tilt=tilt_from_rot(d.xmat[consts.torso_body]),
                    torso_rate=jnp.stack([w_torso[1], -w_torso[0]]), sole_points=pts)


@dataclasses.dataclass(frozen=True)
class EstimatorConsts:
    """Static indices for :func:`estimate` (hashable; closed over, not traced)."""

    root_body: int
    root_dof: int
    sole_sites: tuple[int, int]
    weight: float
    torso_body: int = 0

    @classmethod
    def from_robot(cls, robot):
        return cls(root_body=int(robot.body_id[robot.root_body]),
                   root_dof=int(robot.root_dof_adr),
                   sole_sites=(int(robot.site_id[robot.sole_sites[0]]),
                               int(robot.site_id[robot.sole_sites[1]])),
                   weight=float(robot.model_mass * 9.80665),
                   torso_body=int(robot.body_id[robot.torso_body]))
