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
- The terrain: ``ModelError.step_height`` raises a flat block (a box geom that a plant
  built with ``terrain=True`` carries, :func:`capjax.robots.with_step`) under the next
  footstep after the push onset: at the first control tick at or after ``Push.onset`` at
  which a foot swings (single support) with every contact sphere of its sole more than
  ``step_height`` + :data:`STEP_CLEARANCE` above the floor, the block's top is put at
  ``step_height`` under that step's *nominal* landing (the gait's planned footprint,
  before the controller's modifications), covering the sole's rectangle there and
  ``step_margin`` beyond it on every side but the stance foot's, where it ends half way
  between the two soles' inner edges (so it never reaches under the stance foot); it stays
  there for the rest of the rollout. A block that appears mid-swing is the only
  static-looking step a gait stepping on the spot (the default) can meet: its foot lands
  where it lifted off. Height 0 (default) never places it: the box stays
  :data:`capjax.robots.STEP_AWAY_DEPTH` below the floor, out of reach of every geom, so
  the physics is that of the robot without it (in C MuJoCo bit for bit; in MJX to
  rounding: its fixed contact slots hold the step's inactive contacts too). The block
  counts as ground: sole contacts with it are support (forces, ZMP, touchdown), any other
  geom touching it is a fall. By default the controller does not know it: it assumes flat
  ground at z = 0 and a constant COG height (the LIPM), so the swing foot aims at z = 0,
  meets the block early (touchdown by contact) and both soles' targets stay at z = 0: the
  IK's legs are those of a flat stance, and with one foot on the block the robot pivots
  about it (on CHIDORI the other foot lifted off in double support and the unpushed robot
  fell on a 1 cm step). With ``step_known = 1`` the controller is told the block (as a
  perfect terrain map would): a sole over its footprint is targeted at its top, and the
  swing rises ``swing_height`` above the landing's ground and descends onto it; the COG
  height target is unchanged.
- :class:`SensorNoise`: seeded white Gaussian noise, per control tick, on the estimated
  COM, COM velocity, each sole's normal force and the measured ZMP.

The controller's *belief* is separate: ``ControllerParams.mass``, ``com_height`` and
``sole`` are what its LIPM, torque and support polygon use (set them in ``[params]`` or
sweep them as parameter axes: that is the controller's model error), and its estimator
computes the COM from the nominal MJCF masses and COM positions (a robot's COM estimate is
its model applied to its encoders), so a torso COM offset or a mass error is a COM the
controller does not see. Foot forces, contacts and the torso's attitude are measured on
the simulated robot. Sensing and actuation delays (integer control ticks) are
``SensorNoise.delay`` and ``SensorNoise.actuation_delay``: batched like the noise (no
recompile per value), in delay lines of a static length ``MjxConfig.delay_capacity`` (a
sweep sets it to its largest delay); ``MjxConfig.sensing_delay`` / ``actuation_delay`` are
fixed delays of the loop itself, added to them.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from capjax._struct import pytree_dataclass
from capjax._check import check_range as _check, concrete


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
    step_height: float = 0.0       # m, the terrain step under the next footstep after the
    #                                push onset (module docstring); 0: none. Needs a plant
    #                                built with the step (MjxPlant(..., terrain=True))
    step_margin: float = 0.1       # m, how far the step extends beyond the nominal
    #                                landing's sole rectangle (but the stance foot's side)
    step_known: float = 0.0        # 0 or 1: whether the controller is told the step (its
    #                                foot targets then use the ground's height under each
    #                                foot, and the swing lands on the step's top)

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
        _check("ModelError", "step_height", self.step_height, 0.0, STEP_MAX_HEIGHT,
               hint=" m (a step up under the next footstep; a step down is not modelled)")
        _check("ModelError", "step_margin", self.step_margin, 0.0, 1.0, hint=" m")
        _check("ModelError", "step_known", self.step_known, 0.0, 1.0,
               hint=" (0: the controller assumes flat ground, 1: it is told the step)")
        k = concrete(self.step_known)
        if k is not None and np.any((k != 0.0) & (k != 1.0)):
            from capjax.errors import ConfigError
            raise ConfigError(f"ModelError.step_known = {float(np.ravel(k)[0]):g} must be 0 "
                              f"or 1")


#: m, the highest terrain step (the swing foot rises 5 cm by default: a higher step is
#: only placed under a foot that clears it).
STEP_MAX_HEIGHT = 0.2
#: m, how far every contact sphere of the swing sole must be above the step's top when it
#: is placed (no geom starts inside it).
STEP_CLEARANCE = 0.003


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
    delay: float = 0.0     # control ticks (an integer) by which the estimate lags the robot
    actuation_delay: float = 0.0  # control ticks (an integer) before a servo target acts

    def validate(self, capacity: int | None = None) -> None:
        """ConfigError naming the field and its range; ``capacity``: the loop's delay
        lines' length (``MjxConfig.delay_capacity``), the largest delay they hold."""
        for k, u in (("com", "m"), ("com_vel", "m/s"), ("force", "N"), ("zmp", "m")):
            _check("SensorNoise", k, getattr(self, k), 0.0, None, hint=f" {u} (a standard "
                   f"deviation)")
        _check("SensorNoise", "seed", self.seed, 0.0, 2.0 ** 31 - 1)
        for k in ("delay", "actuation_delay"):
            hi = MAX_DELAY if capacity is None else capacity
            _check("SensorNoise", k, getattr(self, k), 0.0, hi,
                   hint=" control ticks" + ("" if capacity is None else
                                             " (MjxConfig.delay_capacity, the delay lines' "
                                             "length)"))
        from capjax.errors import ConfigError
        for k in ("seed", "delay", "actuation_delay"):
            x = getattr(self, k)
            s = np.asarray(x) if not isinstance(x, jax.core.Tracer) else None
            if s is not None and np.any(s != np.round(s)):
                bad = float(np.ravel(s)[np.argmax(np.ravel(s) != np.round(np.ravel(s)))])
                raise ConfigError(f"SensorNoise.{k} = {bad:g} must be an integer"
                                  + ("" if k == "seed" else " number of control ticks"))


#: Longest delay (control ticks) of a delay line.
MAX_DELAY = 100


#: Field docs (units, meaning) for result coordinates and tables.
MODEL_UNITS = {f.name: ("m" if f.name in ("step_height", "step_margin")
                       or f.name.startswith("torso_com") else
                       "rad" if f.name.startswith("floor_") else "1")
               for f in dataclasses.fields(ModelError)}
NOISE_UNITS = {"com": "m", "com_vel": "m/s", "force": "N", "zmp": "m", "seed": "1",
               "delay": "tick", "actuation_delay": "tick"}


@dataclasses.dataclass(frozen=True)
class ModelIndex:
    """Host-side indices of what :func:`apply_model` edits (resolved once, at load)."""

    torso_body: int
    root_body: int
    robot_bodies: np.ndarray      # (nbody,) bool: bodies of the robot's tree
    sole_geoms: np.ndarray        # (k,) int, the sole contact geoms (both feet)
    sole_centre: np.ndarray       # (k, 3) m, their sole site's position in their body frame
    step_geom: int = -1           # the terrain step's box geom (-1: the model has none)
    sole_rect: tuple = (0.0, 0.0, 0.0, 0.0)  # m, the sole's front, rear, inner, outer
    #                                           extents from its site (the step's footprint)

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
        so = robot.sole
        return cls(torso_body=torso, root_body=root,
                   robot_bodies=np.asarray(m.body_rootid) == root,
                   sole_geoms=np.asarray(geoms, np.int32),
                   sole_centre=np.asarray(centre, np.float64),
                   step_geom=int(getattr(robot, "step_geom_id", -1)),
                   sole_rect=tuple(float(x) for x in (so.front, so.rear, so.inner, so.outer)))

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


# ---- the terrain step ----------------------------------------------------------------


@pytree_dataclass
class StepState:
    """The terrain step of one rollout (the loop's carry): placed (bool), pos (3,) m and
    half size (3,) m of its box (world; out of the way until placed)."""

    placed: jax.Array
    pos: jax.Array
    size: jax.Array


def step_away(dtype=jnp.float32) -> StepState:
    """The step not placed: the box's top :data:`capjax.robots.STEP_AWAY_DEPTH` below the
    floor (the model's own placement, :func:`capjax.robots.with_step`)."""
    from capjax.robots import STEP_AWAY_DEPTH, STEP_HALF_THICKNESS as hz
    return StepState(placed=jnp.asarray(False),
                     pos=jnp.asarray([0.0, 0.0, -STEP_AWAY_DEPTH - hz], dtype),
                     size=jnp.asarray([0.1, 0.1, hz], dtype))


def step_box(height, margin, land_xy, stance_xy, side, ix: ModelIndex):
    """(pos (3,), half size (3,)) m of the step's box: top at ``height``, covering the sole
    rectangle at the landing ``land_xy`` (2,) (the sole site's xy) of foot ``side`` (0
    left, 1 right) and ``margin`` beyond it, except towards the stance foot (sole site at
    ``stance_xy``), where it ends half way between the two soles' inner edges."""
    from capjax.robots import STEP_HALF_THICKNESS as hz
    front, rear, inner, outer = ix.sole_rect
    out = jnp.where(side == 0, 1.0, -1.0)        # the landing foot's outward y direction
    x_lo, x_hi = land_xy[0] - rear - margin, land_xy[0] + front + margin
    u_land, u_st = out * land_xy[1], out * stance_xy[1]  # lateral, outward positive
    u_hi = u_land + outer + margin
    u_mid = 0.5 * ((u_land - inner) + (u_st + inner))
    u_lo = jnp.minimum(jnp.maximum(u_land - inner - margin, u_mid), u_hi - 1e-3)
    pos = jnp.stack([0.5 * (x_lo + x_hi), out * 0.5 * (u_lo + u_hi), height - hz])
    size = jnp.stack([0.5 * (x_hi - x_lo), 0.5 * (u_hi - u_lo), jnp.full_like(height, hz)])
    return pos, size


def update_step(state: StepState, err: ModelError, ix: ModelIndex, time, onset, swinging,
                side, sole_clearance, land_xy, stance_xy) -> StepState:
    """Place the step (module docstring) at the first tick (s ``time``) at or after the
    push ``onset`` at which foot ``side`` swings (``swinging``: single support, walking)
    with every contact sphere of its sole more than ``step_height`` + STEP_CLEARANCE
    above the floor (``sole_clearance``: their least distance to the floor plane, m), under
    that step's nominal landing ``land_xy``; once placed it stays."""
    h = jnp.asarray(err.step_height, state.pos.dtype)
    now = ((~state.placed) & (h > 0.0) & (time >= onset) & swinging
           & (sole_clearance > h + STEP_CLEARANCE))
    pos, size = step_box(h, jnp.asarray(err.step_margin, h.dtype), land_xy, stance_xy, side, ix)
    return StepState(placed=state.placed | now, pos=jnp.where(now, pos, state.pos),
                     size=jnp.where(now, size, state.size))


def ground_height(state: StepState, xy, known):
    """The ground's height (m) under the point ``xy`` (2,) as the controller knows it: the
    step's top inside its footprint once placed, if ``known`` (1), else 0 (flat ground)."""
    lo, hi = state.pos[:2] - state.size[:2], state.pos[:2] + state.size[:2]
    inside = state.placed & jnp.all(xy >= lo) & jnp.all(xy <= hi)
    return jnp.where(inside & (known > 0.5), state.pos[2] + state.size[2], 0.0)


def place_step(mx, state: StepState, ix: ModelIndex):
    """``mx`` with the step's box where ``state`` says (position, size and the bounds that
    a broad phase reads); traceable."""
    g = ix.step_geom
    size = state.size.astype(mx.geom_size.dtype)
    return mx.replace(geom_pos=mx.geom_pos.at[g].set(state.pos.astype(mx.geom_pos.dtype)),
                      geom_size=mx.geom_size.at[g].set(size),
                      geom_rbound=mx.geom_rbound.at[g].set(jnp.linalg.norm(size)),
                      geom_aabb=mx.geom_aabb.at[g, 3:].set(size))


def place_step_host(m, ix: ModelIndex, pos, size) -> None:
    """The same on a C ``mujoco.MjModel`` in place (host; for tests and replays)."""
    g = ix.step_geom
    m.geom_pos[g] = np.asarray(pos, float)
    m.geom_size[g] = np.asarray(size, float)
    m.geom_rbound[g] = float(np.linalg.norm(size))
    m.geom_aabb[g] = np.concatenate([np.zeros(3), np.asarray(size, float)])
    # (C MuJoCo's broad phase reads the body's bounding volume, in the body frame, which
    # the compiler made from the geom's placement: the step's body holds this one geom)
    b = int(m.geom_bodyid[g])
    if int(m.body_bvhnum[b]) != 1:
        raise ValueError(f"the step's body has {int(m.body_bvhnum[b])} bounding volumes, not 1")
    m.bvh_aabb[int(m.body_bvhadr[b])] = np.concatenate([np.asarray(pos, float),
                                                        np.asarray(size, float)])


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

    est: object        # Estimate with a leading (sensing_delay + delay_capacity,) axis
    ctrl: jax.Array    # (actuation_delay + delay_capacity, nu) servo targets not yet applied


def init_sense(e0, ctrl0, sensing_delay: int, actuation_delay: int,
               capacity: int = 0) -> SenseState:
    """Delay lines holding the fixed delays (static) and ``capacity`` ticks more for the
    batched ones (``SensorNoise.delay`` / ``actuation_delay``), filled with the start
    state's values."""
    rep = lambda x, k: jnp.repeat(jnp.asarray(x)[None], k, axis=0)  # noqa: E731
    return SenseState(est=jax.tree_util.tree_map(lambda x: rep(x, sensing_delay + capacity),
                                                 e0),
                      ctrl=rep(ctrl0, actuation_delay + capacity))


def _shift(buf, new, capacity: int = 0, extra=None):
    """(the entry due now, the buffer with ``new`` appended, its oldest entry dropped).

    With ``capacity`` 0 the oldest entry is due (a length-0 buffer passes ``new``
    through); otherwise the buffer's last ``capacity`` slots are a variable delay and the
    entry ``extra`` (int, traced, clipped to [0, capacity]) ticks newer than the oldest
    is due, so the delay is the buffer's length minus ``capacity - extra``."""
    if jax.tree_util.tree_leaves(buf)[0].shape[0] == 0:
        return new, buf
    if capacity == 0:
        out = jax.tree_util.tree_map(lambda b: b[0], buf)
        return out, jax.tree_util.tree_map(lambda b, x: jnp.concatenate([b[1:], x[None]]),
                                           buf, new)
    full = jax.tree_util.tree_map(lambda b, x: jnp.concatenate([b, x[None]]), buf, new)
    rest = jax.tree_util.tree_map(lambda b: b[1:], full)
    i = capacity - jnp.clip(jnp.round(extra).astype(jnp.int32), 0, capacity)
    return jax.tree_util.tree_map(lambda b: jax.lax.dynamic_index_in_dim(b, i, 0, False),
                                  full), rest


def _extra(noise, field: str):
    return jnp.zeros((), jnp.int32) if noise is None else getattr(noise, field)


def sense(e_sim, d, state: SenseState, mx, ix: ModelIndex, err: ModelError | None,
          noise: SensorNoise | None, tick, omega_, weight: float, capacity: int = 0):
    """The estimate the controller reads at control tick ``tick`` (int): ``e_sim`` (the
    estimate of the simulated state) with the COM from the nominal model (under a mass or
    COM error), the noise of ``noise`` and the delay of ``state``'s buffer (its fixed
    part, plus ``noise.delay`` within ``capacity``: :func:`init_sense`).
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
    e, est = _shift(state.est, e, capacity, _extra(noise, "delay"))
    return e, state.replace(est=est)


def delay_ctrl(ctrl, state: SenseState, noise: SensorNoise | None = None, capacity: int = 0):
    """(the servo targets to apply now, new state): ``ctrl`` after the fixed actuation
    delay plus ``noise.actuation_delay`` ticks (within ``capacity``)."""
    out, buf = _shift(state.ctrl, ctrl, capacity, _extra(noise, "actuation_delay"))
    return out, state.replace(ctrl=buf)
