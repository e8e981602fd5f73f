"""Errors of the robot against its model, and of its sensors and actuators.

Two pytrees of float leaves (each one a sweep axis, batched with ``vmap`` like the
controller's parameters):

- :class:`ModelError`: the *simulated* robot differs from the MJCF that the controller,
  its estimator and its IK are built on (mass and inertia, the torso's COM, friction,
  servo gains, joint damping and armature, the sole's size). :func:`apply_model` writes it
  into the closed-over ``mjx.Model`` inside the jitted rollout (``Model.replace``, as
  mujoco_playground's domain randomisation does), so a batch of values is one compiled
  program. Derived constants that C MuJoCo's ``mj_setConst`` would recompute
  (``body_invweight0``, ``dof_invweight0``, ``body_subtreemass``: the constraint
  regularisation's scale) keep their nominal values, in MJX as in a C ``MjModel`` whose
  fields are edited directly; the tests compare against the latter.
- :class:`SensorNoise`: seeded white Gaussian noise, per control tick, on the estimated
  COM, COM velocity, each sole's normal force and the measured ZMP.

The controller's *belief* is separate: ``ControllerParams.mass``, ``com_height`` and
``sole`` are what its LIPM, torque and support polygon use (set them in ``[params]`` or
sweep them as parameter axes: that is the controller's model error), and its estimator
computes the COM from the nominal MJCF masses and COM positions (a robot's COM estimate is
its model applied to its encoders), so a torso COM offset or a mass error is a COM the
controller does not see. Foot forces, contacts and the torso's attitude are measured on
the simulated robot. Sensing and actuation delays (integer control ticks) are static
settings of the loop: ``MjxConfig.sensing_delay`` and ``MjxConfig.actuation_delay``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from capjax._struct import pytree_dataclass
from capjax._check import check_range as _check


@pytree_dataclass
class ModelError:
    """The simulated robot's departures from its MJCF (identity by default).

    Every field multiplies (``*_scale``) or offsets (``torso_com_*``) the MJCF's value.
    """

    mass_scale: float = 1.0        # 1, every body's mass and rotational inertia
    torso_mass_scale: float = 1.0  # 1, the torso body's (times mass_scale)
    torso_com_x: float = 0.0       # m, the torso body's COM, moved in its body frame (fwd)
    torso_com_y: float = 0.0       # m, ... left
    torso_com_z: float = 0.0       # m, ... up
    friction_scale: float = 1.0    # 1, every geom's sliding friction (a contact takes the
    #                                larger of its two geoms'; both robots' MJCF have mu = 1,
    #                                so this is the contact's mu)
    kp_scale: float = 1.0          # 1, the position servos' stiffness kp
    kv_scale: float = 1.0          # 1, the position servos' damping kv
    damping_scale: float = 1.0     # 1, the joints' passive damping (dof_damping)
    armature_scale: float = 1.0    # 1, the joints' armature (rotor inertia, dof_armature)
    sole_scale: float = 1.0        # 1, the sole's contact points' spread about the sole
    #                                site, in x and y (the sole's length and width)
    floor_pitch: float = 0.0       # rad, a slope: > 0 rises ahead (+x), walking uphill
    floor_roll: float = 0.0        # rad, ... > 0 rises to the left (+y)
    #                                (as gravity tilted in the floor's frame, which is the
    #                                world frame of the simulation and of the controller:
    #                                its attitude readings are then relative to the slope)

    def validate(self) -> None:
        """ConfigError naming the field, its value and the allowed range."""
        for k in ("mass_scale", "torso_mass_scale"):
            _check("ModelError", k, getattr(self, k), 0.0, 10.0, lo_open=True,
                   hint=" (a scale of the MJCF's masses: > 0)")
        for k in ("torso_com_x", "torso_com_y", "torso_com_z"):
            _check("ModelError", k, getattr(self, k), -0.5, 0.5, hint=" m")
        _check("ModelError", "friction_scale", self.friction_scale, 0.0, 10.0, lo_open=True,
               hint=" (a scale of the contacts' friction: > 0)")
        for k in ("kp_scale", "kv_scale"):
            _check("ModelError", k, getattr(self, k), 0.0, 10.0, lo_open=True,
                   hint=" (a scale of the servos' gains: > 0)")
        for k in ("damping_scale", "armature_scale"):
            _check("ModelError", k, getattr(self, k), 0.0, 100.0)
        _check("ModelError", "sole_scale", self.sole_scale, 0.2, 3.0)
        for k in ("floor_pitch", "floor_roll"):
            _check("ModelError", k, getattr(self, k), -0.3, 0.3, hint=" rad")


@pytree_dataclass
class SensorNoise:
    """Standard deviations of white Gaussian noise added at every control tick (0: none).

    ``seed`` picks the noise stream (an integer value; the same seed gives the same noise,
    so cells that differ in another axis see the same noise)."""

    com: float = 0.0       # m, on each axis of the estimated COM
    com_vel: float = 0.0   # m/s, on each axis of the estimated COM velocity
    force: float = 0.0     # N, on each sole's measured normal force
    zmp: float = 0.0       # m, on each axis of the measured ZMP (the force sensors' COP)
    seed: float = 0.0      # an integer in [0, 2^31)

    def validate(self) -> None:
        for k, u in (("com", "m"), ("com_vel", "m/s"), ("force", "N"), ("zmp", "m")):
            _check("SensorNoise", k, getattr(self, k), 0.0, None, hint=f" {u} (a standard "
                   f"deviation)")
        _check("SensorNoise", "seed", self.seed, 0.0, 2.0 ** 31 - 1)
        s = np.asarray(self.seed) if not isinstance(self.seed, jax.core.Tracer) else None
        if s is not None and np.any(s != np.round(s)):
            from capjax.errors import ConfigError
            raise ConfigError(f"SensorNoise.seed = {float(np.ravel(s)[0]):g} must be an "
                              f"integer")


#: Field docs (units, meaning) for result coordinates and tables.
MODEL_UNITS = {f.name: ("m" if f.name.startswith("torso_com") else
                       "rad" if f.name.startswith("floor_") else "1")
               for f in dataclasses.fields(ModelError)}
NOISE_UNITS = {"com": "m", "com_vel": "m/s", "force": "N", "zmp": "m", "seed": "1"}


@dataclasses.dataclass(frozen=True)
class ModelIndex:
    """Host-side indices of what :func:`apply_model` edits (resolved once, at load)."""

    torso_body: int
    root_body: int
    robot_bodies: np.ndarray      # (nbody,) bool: bodies of the robot's tree
    sole_geoms: np.ndarray        # (k,) int, the sole contact geoms (both feet)
    sole_centre: np.ndarray       # (k, 3) m, their sole site's position in their body frame

    @classmethod
    def from_robot(cls, robot) -> "ModelIndex":
        m = robot.mj_model
        torso = int(robot.body_id[robot.torso_body])
        root = int(robot.body_id[robot.root_body])
        geoms, centre = [], []
        for side in (0, 1):
            site = int(robot.site_id[robot.sole_sites[side]])
            for g in np.asarray(robot.sole_geom_ids[side]).ravel():
                if int(m.geom_bodyid[g]) != int(m.site_bodyid[site]):
                    raise ValueError(f"sole geom {g} is not on its sole site's body")
                geoms.append(int(g))
                centre.append(np.array(m.site_pos[site]))
        return cls(torso_body=torso, root_body=root,
                   robot_bodies=np.asarray(m.body_rootid) == root,
                   sole_geoms=np.asarray(geoms, np.int32),
                   sole_centre=np.asarray(centre, np.float64))

    # (hashable by identity: a closed-over constant, never a traced argument)
    __hash__ = object.__hash__


def apply_model(mx, err: ModelError, ix: ModelIndex):
    """``mx`` (an ``mjx.Model``) with ``err`` applied; traceable, so ``err`` may be batched.

    The identity error returns the same numbers (each edit is ``x * 1`` or ``x + 0``)."""
    f = lambda a: jnp.asarray(a, mx.body_mass.dtype)  # noqa: E731
    torso = jnp.zeros(mx.body_mass.shape[0], bool).at[ix.torso_body].set(True)
    s_mass = f(err.mass_scale) * jnp.where(torso, f(err.torso_mass_scale), f(1.0))
    ipos = mx.body_ipos.at[ix.torso_body].add(
        jnp.stack([f(err.torso_com_x), f(err.torso_com_y), f(err.torso_com_z)]))
    fr = mx.geom_friction.at[:, 0].multiply(f(err.friction_scale))
    # position servo: force = kp (ctrl - q) - kv qdot: gain[0] = kp, bias = (0, -kp, -kv)
    gain = mx.actuator_gainprm.at[:, 0].multiply(f(err.kp_scale))
    bias = (mx.actuator_biasprm.at[:, 1].multiply(f(err.kp_scale))
            .at[:, 2].multiply(f(err.kv_scale)))
    sg = jnp.asarray(ix.sole_geoms)
    pos = mx.geom_pos[sg]
    spread = (f(err.sole_scale) - 1.0) * (pos - jnp.asarray(ix.sole_centre, pos.dtype))
    geom_pos = mx.geom_pos.at[sg, :2].add(spread[:, :2])
    g = _quat_rot_inv(floor_quat(f(err.floor_pitch), f(err.floor_roll)), mx.opt.gravity)
    return mx.replace(opt=mx.opt.replace(gravity=g), body_mass=mx.body_mass * s_mass,
                      body_inertia=mx.body_inertia * s_mass[:, None],
                      body_ipos=ipos, geom_friction=fr, actuator_gainprm=gain,
                      actuator_biasprm=bias, dof_damping=mx.dof_damping * f(err.damping_scale),
                      dof_armature=mx.dof_armature * f(err.armature_scale), geom_pos=geom_pos)


def floor_quat(pitch, roll):
    """The floor's rotation (w, x, y, z): about y by -pitch (the normal leans back, the
    floor rises ahead), then about x by roll (the floor rises to the left)."""
    qy = jnp.stack([jnp.cos(-pitch / 2), 0.0 * pitch, jnp.sin(-pitch / 2), 0.0 * pitch])
    qx = jnp.stack([jnp.cos(roll / 2), jnp.sin(roll / 2), 0.0 * roll, 0.0 * roll])
    return _quat_mul(qy, qx)


def _quat_rot_inv(q, v):
    """``v`` in the frame rotated by ``q`` from the world (R(q)^T v)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = jnp.stack([jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
                   jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
                   jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])])
    return r.T @ v


def _quat_mul(a, b):
    w1, x1, y1, z1 = a[0], a[1], a[2], a[3]
    w2, x2, y2, z2 = b[0], b[1], b[2], b[3]
    return jnp.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                      w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def apply_model_host(m, err: ModelError, ix: ModelIndex) -> None:
    """The same edit on a C ``mujoco.MjModel`` in place (host function; for tests and
    replays; ``err``'s leaves scalars)."""
    torso = ix.torso_body
    s = float(err.mass_scale)
    st = s * float(err.torso_mass_scale)
    for b in range(m.nbody):
        k = st if b == torso else s
        m.body_mass[b] *= k
        m.body_inertia[b] *= k
    m.body_ipos[torso] += [float(err.torso_com_x), float(err.torso_com_y),
                           float(err.torso_com_z)]
    # (C MuJoCo skips a frame flagged the same as its body's; MJX computes every frame)
    m.body_sameframe[torso] = 0
    m.geom_friction[:, 0] *= float(err.friction_scale)
    m.actuator_gainprm[:, 0] *= float(err.kp_scale)
    m.actuator_biasprm[:, 1] *= float(err.kp_scale)
    m.actuator_biasprm[:, 2] *= float(err.kv_scale)
    m.dof_damping[:] *= float(err.damping_scale)
    m.dof_armature[:] *= float(err.armature_scale)
    for g, c in zip(ix.sole_geoms, ix.sole_centre):
        m.geom_pos[g, :2] = c[:2] + float(err.sole_scale) * (m.geom_pos[g, :2] - c[:2])
    import mujoco
    qy, qx, q = np.zeros(4), np.zeros(4), np.zeros(4)
    mujoco.mju_axisAngle2Quat(qy, np.array([0.0, 1.0, 0.0]), -float(err.floor_pitch))
    mujoco.mju_axisAngle2Quat(qx, np.array([1.0, 0.0, 0.0]), float(err.floor_roll))
    mujoco.mju_mulQuat(q, qy, qx)
    qi, g = np.zeros(4), np.zeros(3)
    mujoco.mju_negQuat(qi, q)
    mujoco.mju_rotVecQuat(g, np.array(m.opt.gravity), qi)
    m.opt.gravity[:] = g


def believed_com(mx, d, ix: ModelIndex):
    """(COM (3,), COM velocity (3,)) of the state ``d`` computed with the masses and COM
    positions of the nominal model ``mx`` (what the robot's estimator knows), while ``d``
    was stepped with the simulated one."""
    nominal_ipos = mx.body_ipos
    xipos = d.xpos + jnp.einsum("bij,bj->bi", d.xmat, nominal_ipos)
    mass = jnp.where(jnp.asarray(ix.robot_bodies), mx.body_mass, 0.0)
    total = jnp.sum(mass)
    com = jnp.sum(mass[:, None] * xipos, axis=0) / total
    c_sim = d.subtree_com[ix.root_body]  # cvel's reference point (the simulated COM)
    v = d.cvel[:, 3:] + jnp.cross(d.cvel[:, :3], xipos - c_sim)
    return com, jnp.sum(mass[:, None] * v, axis=0) / total


def _changes_com(err: ModelError):
    return ((err.mass_scale != 1.0) | (err.torso_mass_scale != 1.0) | (err.torso_com_x != 0.0)
            | (err.torso_com_y != 0.0) | (err.torso_com_z != 0.0))


@pytree_dataclass
class SenseState:
    """Delay lines of the loop (oldest first; empty with no delay)."""

    est: object        # Estimate with a leading (sensing_delay,) axis
    ctrl: jax.Array    # (actuation_delay, nu) servo targets not yet applied


def init_sense(e0, ctrl0, sensing_delay: int, actuation_delay: int) -> SenseState:
    rep = lambda x, k: jnp.repeat(jnp.asarray(x)[None], k, axis=0)  # noqa: E731
    return SenseState(est=jax.tree_util.tree_map(lambda x: rep(x, sensing_delay), e0),
                      ctrl=rep(ctrl0, actuation_delay))


def _shift(buf, new):
    """(the oldest entry, the buffer with ``new`` appended); a length-0 buffer passes
    ``new`` through."""
    if jax.tree_util.tree_leaves(buf)[0].shape[0] == 0:
        return new, buf
    out = jax.tree_util.tree_map(lambda b: b[0], buf)
    return out, jax.tree_util.tree_map(lambda b, x: jnp.concatenate([b[1:], x[None]]), buf, new)


def sense(e_sim, d, state: SenseState, mx, ix: ModelIndex, err: ModelError | None,
          noise: SensorNoise | None, tick, omega_, weight: float):
    """The estimate the controller reads at control tick ``tick`` (int): ``e_sim`` (the
    estimate of the simulated state) with the COM from the nominal model (under a mass or
    COM error), the noise of ``noise`` and the delay of ``state``'s buffer.
    Returns (estimate, new state)."""
    e = e_sim
    if err is not None:
        com_b, vel_b = believed_com(mx, d, ix)
        ch = _changes_com(err)
        e = e.replace(com=jnp.where(ch, com_b, e.com), com_vel=jnp.where(ch, vel_b, e.com_vel))
    if noise is not None:
        key = jax.random.fold_in(jax.random.PRNGKey(jnp.asarray(noise.seed).astype(jnp.int32)),
                                 tick)
        n = jax.random.normal(key, (10,), e.com.dtype)
        com = e.com + noise.com * n[0:3]
        vel = e.com_vel + noise.com_vel * n[3:6]
        force = e.sole_force + noise.force * n[6:8]
        e = e.replace(com=com, com_vel=vel, sole_force=force, zmp=e.zmp + noise.zmp * n[8:10],
                      contact=force > 0.05 * weight)
    if err is not None or noise is not None:
        e = e.replace(cp=e.com[:2] + e.com_vel[:2] / omega_)
    e, est = _shift(state.est, e)
    return e, state.replace(est=est)


def delay_ctrl(ctrl, state: SenseState):
    """(the servo targets to apply now, new state): ``ctrl`` after ``actuation_delay`` ticks."""
    out, buf = _shift(state.ctrl, ctrl)
    return out, state.replace(ctrl=buf)
