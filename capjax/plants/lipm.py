"""Closed loop of the controller with a reduced-order plant (point mass, constant height).

The plant is the LIPM of Eq. (1) driven by the controller's CMP (ZMP in the support
polygon plus the angular-momentum offset, Eq. 31) and the push; feet land where and when
the controller says. Propagation is exact for piecewise-constant inputs (Eq. 20).

Definition of a fall (``Record.fell``): at some tick the capture point is more than
``LipmConfig.fall_distance`` (default 1.0 m) from the nearest sole in contact. Every
capturable state keeps the capture point within the reach of one step plus the Eq. 37/39
bound (about 0.6 m for the default stride limits), and a capture point outside the
infinite-step capture region diverges as ``exp(omega t)`` (omega ~ 3.7 1/s), so the
threshold is crossed within a few tenths of a second of the loss of capturability and
never by a recoverable rollout. After a fall (or a non-finite state) the plant is frozen
so that its numbers stay finite; the records are those at that moment.
"""

from __future__ import annotations

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from capjax import controller as ctl, gait as gait_lib, lipm, momentum, params as prm
from capjax._struct import pytree_dataclass
from capjax.errors import ArgumentError, ConfigError, ConfigWarning
from capjax.footguided import project_to_box, sole_box
from capjax.params import as_pushes, first_push, validate_pushes
from capjax.push import push_force
from capjax.records import Record, initial_record_fields, update_record_fields  # noqa: F401  (capjax.plants.lipm.Record)


#: A control period above this (s) is legal but warned about (the paper's is 5 ms).
MAX_QUIET_DT = 0.05


@dataclasses.dataclass(frozen=True)
class LipmConfig:
    """Static settings of a LIPM rollout (they define shapes; hashable).

    dt: control and plant period (s). duration: rollout length (s).
    standing_time: initial double support before the first lift-off (s).
    fall_distance: capture point distance from the nearest sole in contact that counts
    as a fall (m). record_trajectory: also return per-tick arrays (memory ~ steps).
    dtype: float dtype of the state.
    """

    dt: float = 0.005
    duration: float = 4.0
    standing_time: float = 0.6
    fall_distance: float = 1.0
    record_trajectory: bool = False
    dtype: str = "float32"

    def __post_init__(self):
        for name, lo in (("dt", 1e-5), ("duration", 0.0), ("standing_time", 0.0),
                         ("fall_distance", 0.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ConfigError(f"LipmConfig.{name} = {v!r} must be a number (s or m)")
            if not (np.isfinite(v) and v > lo):
                raise ConfigError(f"LipmConfig.{name} = {v!r} must be finite and > {lo:g}")
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"LipmConfig.dtype = {self.dtype!r} must be 'float32' or 'float64'")
        if self.n_steps < 1:  # else the scan has no tick and every record keeps its initial value
            raise ConfigError(f"LipmConfig.dt = {self.dt:g} s must be at most LipmConfig.duration"
                              f" = {self.duration:g} s (the rollout would have no tick)")
        if self.dt > MAX_QUIET_DT:
            warnings.warn(f"LipmConfig.dt = {self.dt:g} s is coarser than {MAX_QUIET_DT:g} s: "
                          f"step timing and fall detection resolve to whole ticks",
                          ConfigWarning, stacklevel=3)
        if self.standing_time >= self.duration:
            warnings.warn(f"LipmConfig.standing_time = {self.standing_time:g} s is not shorter "
                          f"than LipmConfig.duration = {self.duration:g} s: the robot never "
                          f"takes a step", ConfigWarning, stacklevel=3)

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))


@pytree_dataclass
class PlantState:
    """com, com_vel: (2,) m, m/s. theta, theta_dot: (2,) rad, rad/s. time: s."""

    com: jax.Array
    com_vel: jax.Array
    theta: jax.Array
    theta_dot: jax.Array
    time: jax.Array


def _norm(v):
    # sqrt with a safe gradient at 0
    s = jnp.sum(v * v, axis=-1)
    return jnp.where(s > 0, jnp.sqrt(jnp.where(s > 0, s, 1.0)), 0.0)


def _dist_to_contact(p, gs, sole):
    sup = gs.support
    swing = 1 - sup
    lo, hi = sole_box(gs.feet[sup], sup, sole, safe=False)
    d = _norm(p - project_to_box(p, lo, hi))
    lo2, hi2 = sole_box(gs.feet[swing], swing, sole, safe=False)
    d2 = _norm(p - project_to_box(p, lo2, hi2))
    return jnp.where(gs.landed, jnp.minimum(d, d2), d)


def initial_plant_state(gait, config):
    """COG at rest midway between the feet (m)."""
    z = jnp.zeros(2, config.dtype)
    return PlantState(com=z, com_vel=z, theta=z, theta_dot=z, time=jnp.zeros((), config.dtype))


def _cast(tree, dtype):
    return jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, dtype) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)
        or isinstance(x, float) else x, tree)


def simulate(params, gait, push, config: LipmConfig = LipmConfig()):
    """Run one closed-loop rollout. Returns ``(Record, trajectory or None)``.

    Single-robot and pure: ``jax.vmap`` over pushes and/or parameters outside, ``jax.jit``
    with ``config`` static, ``jax.grad`` of ``Record.margin`` w.r.t. float parameters.
    Validation of concrete inputs happens here (it is skipped for traced values).
    ``push``: a :class:`capjax.Push` or a tuple of them (several pushes; their forces add,
    and the records count "from the push" from the first one's onset). ``Push.point`` and
    ``Push.height`` do not matter here: the LIPM is a point mass.
    """
    _check_args("simulate", params, gait, push, config)
    params.validate(gait)
    validate_pushes(push)
    _check_onset("push", push, config)
    dtype = jnp.dtype(config.dtype)
    params, gait, push = _cast(params, dtype), _cast(gait, dtype), _cast(push, dtype)
    dt = jnp.asarray(config.dt, dtype)
    w = lipm.omega(params.com_height)
    g0 = gait_lib.initial_state(gait, config.standing_time, dtype)
    p0 = initial_plant_state(gait, config)
    r0 = Record(**initial_record_fields(dtype))

    def tick(carry, _):
        ps, gs, rec = carry
        obs = ctl.Observation(ps.com, ps.com_vel, ps.theta, ps.theta_dot)
        gs1, cmd = ctl.controller_step(params, gait, gs, obs, dt)
        force = push_force(push, ps.time, dt)
        # Eq. (1) with the CMP and the push: xdd = w^2 (x - cmp) + F/M, i.e. a shifted CMP.
        p_eff = cmd.cmp - force / (params.mass * w * w)
        com1, vel1 = lipm.propagate_com(ps.com, ps.com_vel, p_eff, dt, w)
        th1, thd1 = momentum.integrate_posture(ps.theta, ps.theta_dot, cmd.dcmp, params, dt)
        ps1 = PlantState(com1, vel1, th1, thd1, ps.time + dt)

        live = ~(rec.fell | rec.diverged)
        finite = jnp.all(jnp.isfinite(com1)) & jnp.all(jnp.isfinite(vel1)) & jnp.all(jnp.isfinite(th1))
        fell_now = live & (_dist_to_contact(cmd.cp, gs, params.sole) > config.fall_distance)
        diverged_now = live & ~finite
        t_now = ps.time
        keep = live & finite & ~fell_now
        ps_next = jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), ps1, ps)
        gs_next = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), gs1, gs)
        rec1 = Record(**update_record_fields(
            rec, cmd, live=live, fell_now=fell_now, diverged_now=diverged_now, time=t_now,
            theta_abs=jnp.abs(ps.theta), steps=gs_next.steps, step_index=gs.steps,
            onset=first_push(push).onset))
        out = None
        if config.record_trajectory:
            out = dict(time=t_now, com=ps.com, com_vel=ps.com_vel, cp=cmd.cp, zmp=cmd.zmp,
                       zmp_raw=cmd.zmp_raw, cmp=cmd.cmp, dcmp=cmd.dcmp, theta=ps.theta,
                       target=cmd.target, nominal=cmd.nominal, feet=gs.feet,
                       support=gs.support, in_ds=cmd.in_ds, t_step=gs.t,
                       t_land=cmd.t_land, t_lift=cmd.t_lift, time_shift=cmd.time_shift,
                       margin=cmd.margin, detected=cmd.detected, armed=cmd.armed,
                       force=force, fall_mode=gs.fall_mode, live=live)
        return (ps_next, gs_next, rec1), out

    (_, _, rec), traj = jax.lax.scan(tick, (p0, g0, r0), None, length=config.n_steps)
    rec = rec.replace(lead_time=jnp.where(rec.fell & rec.detected, rec.t_fall - rec.t_detect, jnp.nan))
    return rec, traj


def simulate_batch(params, gait, pushes, config: LipmConfig = LipmConfig(), params_axes=None):
    """``vmap`` of :func:`simulate` over a batch of pushes (leading axis of every leaf).

    params_axes: None (shared parameters) or a pytree like ``params`` with 0 on the leaves
    that are batched alongside the pushes (MJX's in_axes pattern), e.g.
    ``batch_axes(params, "stride_limits.forward")``.
    """
    _check_args("simulate_batch", params, gait, pushes, config, push_name="pushes")
    params.validate(gait)
    validate_pushes(pushes, "pushes")
    _check_onset("pushes", pushes, config)
    _check_batch(params, pushes, params_axes)
    fn = lambda p, q: simulate(p, gait, q, config)
    return jax.vmap(fn, in_axes=(params_axes, 0))(params, pushes)


def _check_args(fn: str, params, gait, push, config, push_name: str = "push") -> None:
    """Each argument of the kind its position takes (swapped or missing arguments would
    fail deep inside JAX with no argument named)."""
    from capjax.params import ControllerParams, GaitParams, Push
    if isinstance(push, (tuple, list)):  # several pushes: each a Push
        as_pushes(push, f"{fn}({push_name}=...)")
        push = push[0]
    for arg, value, kind in (("params", params, ControllerParams), ("gait", gait, GaitParams),
                             (push_name, push, Push), ("config", config, LipmConfig)):
        if not isinstance(value, kind):
            raise ArgumentError(f"{fn}({arg}=...) takes a capjax.{kind.__name__}, got "
                                f"{type(value).__name__}"
                                + (" (arguments in the wrong order? the order is params, "
                                   f"gait, {push_name}, config)"
                                   if isinstance(value, (ControllerParams, GaitParams, Push,
                                                         LipmConfig)) else ""))


def _check_onset(name: str, push, config: LipmConfig) -> None:
    """A push that starts after the rollout ends is never applied: every such rollout
    would read as "recovered"."""
    pushes = as_pushes(push, name)
    for i, p in enumerate(pushes):
        _check_one_onset(name if len(pushes) == 1 and not isinstance(push, (tuple, list))
                         else f"{name}[{i}]", p, config)


def _check_one_onset(name: str, push, config) -> None:
    v = prm._concrete(push.onset)
    if v is not None and np.any(v >= config.duration):
        raise ConfigError(f"{name}.onset = {float(np.max(v)):g} s must be before the end of "
                          f"the rollout (LipmConfig.duration = {config.duration:g} s)")


def _check_batch(params, pushes, params_axes) -> None:
    """Every batched leaf (all of ``pushes``', ``params``' where ``params_axes`` is 0) an
    array of one common leading length, named when not (vmap's error names none)."""
    sizes = {}
    many = isinstance(pushes, (tuple, list))
    for i, q in enumerate(as_pushes(pushes, "pushes")):
        for f in dataclasses.fields(q):
            if getattr(q, f.name) is not None:  # None: an empty subtree (Push.shape/ramp)
                sizes[f"pushes{f'[{i}]' if many else ''}.{f.name}"] = jnp.shape(getattr(q, f.name))
    if isinstance(params_axes, int):  # an in_axes prefix: every leaf
        params_axes = jax.tree_util.tree_map(lambda _: params_axes, params)
    if params_axes is not None:
        flat, _ = jax.tree_util.tree_flatten_with_path(params)
        axes = jax.tree_util.tree_leaves(params_axes, is_leaf=lambda x: x is None)
        if len(axes) == len(flat):
            for (path, leaf), ax in zip(flat, axes):
                if ax == 0:
                    sizes["params" + jax.tree_util.keystr(path).replace("'", "")
                          .replace("[", ".").replace("]", "")] = jnp.shape(leaf)
    scalars = [k for k, s in sizes.items() if len(s) == 0]
    if scalars:
        raise ArgumentError(f"simulate_batch maps every batched leaf over its first axis, but "
                            f"{', '.join(scalars)} {'is a scalar' if len(scalars) == 1 else 'are scalars'}"
                            f": give arrays of one length "
                            f"(e.g. np.full(n, value)), or call simulate for one push")
    lengths = {k: s[0] for k, s in sizes.items()}
    if len(set(lengths.values())) > 1:
        shown = ", ".join(f"{k} has {n}" for k, n in lengths.items())
        raise ArgumentError(f"simulate_batch: batched leaves differ in length ({shown}); "
                            f"they must all have the same leading length")


def batch_axes(tree, *paths):
    """An ``in_axes`` pytree: None everywhere but 0 at the dotted ``paths`` ("a.b")."""
    from capjax.paths import replace_path
    axes = jax.tree_util.tree_map(lambda _: None, tree)
    for p in paths:
        axes = replace_path(axes, p, 0)
    return axes
