"""The physics backend of the full-body plant: MJX's JAX implementation or its NVIDIA Warp one.

``"jax"`` (the Python API's default) is MJX's JAX implementation: it runs on any device and
is the only one that differentiates. ``"warp"`` is MJX's MuJoCo Warp implementation
(``mjx.put_model(m, impl="warp")``, called from JAX through its FFI): not differentiable,
and built for NVIDIA GPUs, where it is the faster one (``capjax bench`` measures both). A
spec's default, ``"auto"``, is resolved by :func:`resolve`: Warp where it runs and serves,
JAX elsewhere.

The closed loop keeps its state in MJX's JAX layout whatever the backend (the estimator,
the IK and the records read it unchanged); with ``"warp"`` each physics step hands the
state to MuJoCo Warp and copies back what the loop reads: the state, the kinematics, the
com-based quantities, and the contacts in the JAX layout's fixed slots (:func:`warp_step`).
"""

from __future__ import annotations

import functools

import numpy as np

from capjax.errors import ConfigError

#: Physics backends (``[simulation] physics``; ``MjxPlant(physics=...)``).
BACKENDS = ("jax", "warp")
#: The Python API's backend (``MjxPlant``): the one that differentiates and runs anywhere.
DEFAULT = "jax"
#: A spec's ``[simulation] physics`` when it names none: :func:`resolve` picks the backend.
SPEC_DEFAULT = "auto"

#: Contacts allotted per world in MuJoCo Warp's contact buffer (shared by all worlds of a
#: batch) and constraint rows per world. CHIDORI standing holds 8 (sphere soles on the
#: floor); a fall onto the protector and torso adds up to 8 more.
WARP_CONTACTS_PER_WORLD = 24


def warp_missing() -> str | None:
    """Why MJX's Warp implementation cannot run here (no warp-lang, no NVIDIA GPU), or None."""
    import capjax._mjx  # noqa: F401 - mujoco.mjx first, quietly
    from mujoco.mjx._src import io as mjx_io
    if not mjx_io.mjxw.WARP_INSTALLED:
        return ("warp-lang is not installed (pip install 'mujoco-mjx[warp]', which pins the "
                "warp-lang release that this MJX was built against)")
    import jax
    if not any(d.platform == "gpu" for d in jax.devices()):
        return (f"no NVIDIA GPU is visible to JAX (devices: {jax.devices()[0].platform}); "
                f"MuJoCo Warp is for GPUs: use physics = \"jax\" here")
    return None


def check(physics, field: str = "physics", allow_cpu: bool = False) -> str:
    """``physics`` if it names a backend that can run here, else a :class:`ConfigError`
    naming ``field``. ``allow_cpu``: accept Warp on a CPU (Warp's CPU kernels; for checks
    of agreement only, far slower than the JAX implementation there)."""
    if physics not in BACKENDS:
        raise ConfigError(f"{field} = {physics!r} must be one of {list(BACKENDS)}")
    if physics == "warp":
        why = warp_missing()
        if why is not None and not (allow_cpu and why.startswith("no NVIDIA GPU")):
            raise ConfigError(f"{field} = \"warp\": {why}")
    return physics


def resolve(physics: str, *, errors: bool = False, terrain: bool = False,
            field: str = "simulation.physics") -> str:
    """The backend a sweep runs for ``physics`` (``"jax"``, ``"warp"`` or ``"auto"``).

    ``"auto"`` is MuJoCo Warp where it runs and serves: an NVIDIA GPU with warp-lang
    (:func:`warp_missing`), exactly one GPU visible to JAX (Warp's FFI call is not sharded
    here), and a spec without model or sensing errors (``errors``) or a terrain step
    (``terrain``), which batch the model and need MJX's JAX implementation. Anywhere else it
    is ``"jax"``. Measured on an H200 (studies/README, "MuJoCo Warp physics"): the closed
    loop 2.2x faster on Warp, a fresh 10,000-push sweep 28.3 s against 54.9 s, and the
    default study's outcomes those of a CPU (202 of 256 recovered). ``"jax"`` and
    ``"warp"`` are returned as given (checked where the plant is built)."""
    if physics not in (*BACKENDS, "auto"):
        raise ConfigError(f"{field} = {physics!r} must be one of {[*BACKENDS, 'auto']}")
    if physics != "auto":
        return physics
    if errors or terrain or warp_missing() is not None:
        return "jax"
    import jax
    return "warp" if len([d for d in jax.devices() if d.platform == "gpu"]) == 1 else "jax"


def put_model(m, physics: str):
    """``mjx.put_model`` of the MuJoCo model ``m`` for ``physics``."""
    from capjax._mjx import mjx
    mx = mjx.put_model(m, impl=physics)
    if physics == "warp":
        # MuJoCo Warp prints a line whenever a world ends its solve at the iteration limit
        # (MJX's JAX solver stops there silently, as C MuJoCo does); keep the warnings of
        # buffer overflows (contacts, constraint rows), which lose physics.
        from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType as ov
        keep = int(ov.ALL) & ~int(ov.ITERATIONS) & ~int(ov.LS_ITERATIONS)
        impl = mx.opt._impl  # noqa: SLF001
        w = impl.warn_overflow
        w = type(w)(keep) if isinstance(w, int) else np.asarray(keep, np.asarray(w).dtype)
        mx = mx.replace(opt=mx.opt.replace(_impl=impl.replace(warn_overflow=w)))
    return mx


def warp_njmax(m) -> int:
    """Constraint rows per world for MuJoCo Warp: every limited joint and
    :data:`WARP_CONTACTS_PER_WORLD` pyramidal contacts of the model's largest condim."""
    import mujoco
    dim = int(max(np.max(m.geom_condim), 1)) if m.ngeom else 1
    rows = 1 if dim == 1 else 2 * (dim - 1)
    if int(m.opt.cone) == int(mujoco.mjtCone.mjCONE_ELLIPTIC):
        rows = dim
    return int(np.sum(m.jnt_limited)) + int(m.neq) * 6 + WARP_CONTACTS_PER_WORLD * rows


def make_data(m, physics: str, batch: int = 1):
    """An ``mjx.Data`` of ``m`` for ``physics``, sized for ``batch`` worlds under ``vmap``
    (MuJoCo Warp's contact buffer is shared by all the worlds of one call)."""
    from capjax._mjx import mjx
    if physics == "jax":
        return mjx.make_data(m, impl="jax")
    return mjx.make_data(m, impl="warp", naconmax=int(batch) * WARP_CONTACTS_PER_WORLD,
                         njmax=warp_njmax(m))


def overflowed(d) -> bool:
    """Whether a MuJoCo Warp ``Data`` ran out of contact or constraint room (False for JAX;
    a solve that stopped at the iteration limit is no overflow: every backend stops there)."""
    impl = getattr(d, "_impl", None)
    ov = getattr(impl, "overflow", None)
    if ov is None:
        return False
    from mujoco.mjx.third_party.mujoco_warp._src.types import OverflowType as t
    lost = int(t.ALL) & ~int(t.ITERATIONS) & ~int(t.LS_ITERATIONS)
    return bool(np.any(np.asarray(ov).astype(np.int64) & lost))


@functools.lru_cache(maxsize=None)
def _quat_to_mat_fn():
    import jax.numpy as jnp

    def q2m(q):
        w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        n = w * w + x * x + y * y + z * z
        s = 2.0 / jnp.where(n > 0, n, 1.0)
        r = [[1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w)],
             [s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w)],
             [s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y)]]
        return jnp.stack([jnp.stack(row, -1) for row in r], -2)

    return q2m


#: Public ``mjx.Data`` fields that MuJoCo Warp does not keep (it keeps quaternions): the
#: loop's JAX-layout state gets them from ``xquat``, ``xiquat``, ``geom_xquat``, ``site_xquat``.
_FROM_QUAT = {"xmat": ("xquat", False), "ximat": ("xiquat", True),
              "geom_xmat": ("geom_xquat", True), "site_xmat": ("site_xquat", True)}
#: Public fields never copied back (inputs the loop sets, or buffers MJX does not step).
_NOT_COPIED = {"userdata", "plugin_state", "history", "ctrl", "xfrc_applied", "qfrc_applied",
               "eq_active", "mocap_pos", "mocap_quat"}
#: Inputs of a step, from the loop's state to MuJoCo Warp's.
_INPUTS = ("qpos", "qvel", "act", "qacc_warmstart", "time", "ctrl", "qfrc_applied",
           "xfrc_applied", "eq_active", "mocap_pos", "mocap_quat", "plastic")


def _slot_tables(m, d0):
    """Static tables of the JAX layout's contact slots (``d0``: MJX Data of the JAX
    implementation): slot of each geom pair (its first; ``nslot`` where none), the efc
    rows of each slot, and the slots of sphere-on-plane pairs with their geoms."""
    import mujoco
    c = d0._impl.contact  # noqa: SLF001
    geom = np.asarray(c.geom)
    nslot = geom.shape[0]
    slot_of = np.full((m.ngeom, m.ngeom), nslot, np.int32)
    for s in range(nslot - 1, -1, -1):
        a, b = (int(g) for g in geom[s])
        slot_of[a, b] = slot_of[b, a] = s
    dims = np.asarray(c.dim)
    if len(set(dims.tolist())) > 1:
        raise NotImplementedError("physics = \"warp\": contacts of mixed condim")
    dim = int(dims[0]) if nslot else 3
    pyramidal = int(m.opt.cone) == int(mujoco.mjtCone.mjCONE_PYRAMIDAL)
    nrow = (1 if dim == 1 else 2 * (dim - 1)) if pyramidal else dim
    rows = np.asarray(c.efc_address)[:, None] + np.arange(nrow)[None]
    plane, sphere = int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_SPHERE)
    sph = []
    for s in range(nslot):
        a, b = (int(g) for g in geom[s])
        ta, tb = int(m.geom_type[a]), int(m.geom_type[b])
        if {ta, tb} == {plane, sphere} and m.geom_bodyid[a if ta == plane else b] == 0:
            sph.append((s, a if ta == plane else b, b if ta == plane else a))
    return slot_of, nslot, nrow, rows, sph


def loop_step(m, physics: str, mx, d0):
    """One physics step ``d -> d'`` of the closed loop's state (MJX Data in the JAX layout,
    one world; ``vmap`` it). ``"jax"``: ``mjx.step(mx, d)``. ``"warp"``: MuJoCo Warp steps
    the batch in one call; the state, kinematics and com-based quantities are copied back
    (rotation matrices from Warp's quaternions), and its contacts (a buffer shared by the
    batch) go into the JAX layout's slots: each slot's pyramid forces (summed over the
    contacts of the same geom pair), its penetration (the least ``dist``; 1 m where none);
    sphere-on-plane slots take their point and distance from the geoms as MJX's JAX
    collision does for every slot, touching or not."""
    from capjax._mjx import mjx
    if physics == "jax":
        return lambda d: mjx.step(mx, d)
    import jax
    import jax.numpy as jnp
    from jax.custom_batching import custom_vmap

    mxw = put_model(m, "warp")
    slot_of, nslot, nrow, rows, sph = _slot_tables(m, d0)
    q2m = _quat_to_mat_fn()
    radius = np.asarray([m.geom_size[g, 0] for _, _, g in sph], np.float32)
    # (world-body planes: their pose is the model's)
    plane_pos = np.asarray([m.geom_pos[p] for _, p, _ in sph], np.float32)
    plane_n = np.asarray([_quat_mat(m.geom_quat[p])[:, 2] for _, p, _ in sph], np.float32)
    sph_slot = np.asarray([s for s, _, _ in sph], np.int32)
    sph_geom = np.asarray([g for _, _, g in sph], np.int32)
    templates = {}

    def template(batch):
        if batch not in templates:
            with jax.ensure_compile_time_eval():  # (built once, outside the traced program)
                templates[batch] = jax.tree_util.tree_map(np.asarray, make_data(m, "warp", batch))
        return templates[batch]

    def batched(batch, dj):
        tw = _traced(template(batch))
        ins = {k: getattr(dj, k) for k in _INPUTS}
        dw = jax.vmap(lambda kw: tw.replace(**kw))(ins)
        ow = jax.vmap(lambda x: mjx.step(mxw, x))(dw)
        out = {}
        for f in dj.fields():
            k = f.name
            if k == "_impl" or k in _NOT_COPIED or k in _FROM_QUAT:
                continue
            v = getattr(ow, k, None)
            if v is not None and v.shape == getattr(dj, k).shape:
                out[k] = v.astype(getattr(dj, k).dtype)
        for k, (src, private) in _FROM_QUAT.items():
            q = getattr(ow._impl if private else ow, src)  # noqa: SLF001
            out[k] = q2m(q).astype(getattr(dj, k).dtype).reshape(getattr(dj, k).shape)
        # contacts into the slots
        wi = ow._impl  # noqa: SLF001
        ncmax = wi.contact__geom.shape[0]
        valid = jnp.arange(ncmax) < wi.nacon[0]
        g = wi.contact__geom
        slot = jnp.where(valid, jnp.asarray(slot_of)[g[:, 0], g[:, 1]], nslot)
        world = jnp.where(valid, wi.contact__worldid, 0)
        addr = wi.contact__efc_address[:, :nrow]
        f = wi.efc__force[world[:, None], jnp.maximum(addr, 0)]
        f = jnp.where(valid[:, None] & (addr >= 0), f, 0.0)
        slot_f = jnp.zeros((batch, nslot + 1, nrow), f.dtype).at[world, slot].add(f)
        dist = jnp.ones((batch, nslot + 1), wi.contact__dist.dtype).at[world, slot].min(
            jnp.where(valid, wi.contact__dist, 1.0))
        pos = jnp.zeros((batch, nslot + 1, 3), wi.contact__pos.dtype).at[world, slot].set(
            wi.contact__pos)
        if len(sph):
            centre = out["geom_xpos"][:, sph_geom]                       # (B, ns, 3)
            dd = jnp.sum((centre - plane_pos) * plane_n, -1) - radius
            pp = centre - plane_n * (radius + 0.5 * dd)[..., None]
            dist = dist.at[:, sph_slot].set(dd)
            pos = pos.at[:, sph_slot].set(pp)
        ji = dj._impl  # noqa: SLF001
        efc = jnp.zeros_like(ji.efc_force).at[:, rows.reshape(-1)].set(
            slot_f[:, :nslot].reshape(batch, -1).astype(ji.efc_force.dtype))
        contact = ji.contact.replace(dist=dist[:, :nslot].astype(ji.contact.dist.dtype),
                                     pos=pos[:, :nslot].astype(ji.contact.pos.dtype))
        return dj.replace(**out, _impl=ji.replace(contact=contact, efc_force=efc))

    @custom_vmap
    def step(d):
        one = jax.tree_util.tree_map(lambda x: x[None], d)
        return jax.tree_util.tree_map(lambda x: x[0], batched(1, one))

    @step.def_vmap
    def _rule(axis_size, in_batched, d):
        d = jax.tree_util.tree_map(
            lambda x, b: x if b else jnp.broadcast_to(x, (axis_size,) + jnp.shape(x)), d,
            in_batched[0])
        out = batched(axis_size, d)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return step


def _quat_mat(q):
    import mujoco
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, np.asarray(q, np.float64))
    return r.reshape(3, 3)


def _traced(dw):
    """MuJoCo Warp ``Data`` with its large constant buffers (the batch's contacts) made by
    the program instead of embedded in it as constants."""
    import jax
    import jax.numpy as jnp

    def f(x):
        x = np.asarray(x)
        if x.size > 1024 and x.size and np.all(x == x.reshape(-1)[0]):
            return jnp.full(x.shape, x.reshape(-1)[0], x.dtype)
        return x
    return jax.tree_util.tree_map(f, dw)
