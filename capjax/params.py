"""Controller, gait and push parameters as frozen pytrees, with host-side validation.

Every float field is an array leaf: it can be swept with ``vmap`` or differentiated.
Frames: world x forward, y left, z up. Foot quantities are given for the *left* foot and
mirrored for the right one (inner = towards the other foot).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from capjax._check import check_numeric as _check_numeric, check_range as _check  # (one checker)
from capjax._check import concrete as _concrete
from capjax._struct import pytree_dataclass
from capjax.errors import ArgumentError, ConfigError


@pytree_dataclass
class SoleGeometry:
    """Rectangular sole of the left foot relative to the ankle's ground projection (m).

    ``front``/``rear`` are distances along +x/-x, ``inner``/``outer`` along -y/+y for the
    left foot (mirrored for the right). ``margin_*`` shrink the rectangle to the region the
    ZMP is allowed in (safety margins).
    """

    front: float = 0.13
    rear: float = 0.09
    inner: float = 0.065
    outer: float = 0.065
    margin_front: float = 0.02
    margin_rear: float = 0.02
    margin_inner: float = 0.01
    margin_outer: float = 0.01

    def validate(self) -> "SoleGeometry":
        for f in ("front", "rear", "inner", "outer"):
            _check("SoleGeometry", f, getattr(self, f), 0.0, 1.0, lo_open=True)
        for f in ("front", "rear", "inner", "outer"):
            size = _concrete(getattr(self, f))
            _check("SoleGeometry", f"margin_{f}", getattr(self, f"margin_{f}"), 0.0,
                   None if size is None else float(np.min(size)), hi_open=True,
                   hint=f" (below the sole's {f} extent)")
        return self


@pytree_dataclass
class StrideLimits:
    """Reachable landing region of Fig. 4, in the support-foot frame (m).

    ``forward``/``backward``: s_x^max and the backward reach (positive number).
    ``outward``: s_y^max, the largest lateral distance from the support foot.
    ``inward``: s_y^min, the smallest lateral distance (leg interference).
    The region is mirrored for left and right support.
    """

    forward: float = 0.35
    backward: float = 0.25
    outward: float = 0.40
    inward: float = 0.16

    def validate(self) -> "StrideLimits":
        _check("StrideLimits", "forward", self.forward, 0.0, 2.0, lo_open=True)
        _check("StrideLimits", "backward", self.backward, 0.0, 2.0, lo_open=True)
        _check("StrideLimits", "inward", self.inward, 0.0, 2.0)
        inward = _concrete(self.inward)
        _check("StrideLimits", "outward", self.outward,
               None if inward is None else float(np.max(inward)), 2.0, lo_open=True,
               hint=" (above inward)")
        return self


@pytree_dataclass
class Strategies:
    """On/off switches for ablations (1.0 on, 0.0 off); array leaves, so they can be vmapped.

    The foot-guided ZMP is always on; the others engage in the paper's order.
    ``fall_mode``: whether a detected fall stops walking (off: detection only records).
    """

    step_position: float = 1.0
    step_timing: float = 1.0
    angular_momentum: float = 1.0
    fall_detection: float = 1.0
    fall_mode: float = 1.0

    def validate(self) -> "Strategies":
        for f in dataclasses.fields(self):
            _check("Strategies", f.name, getattr(self, f.name), 0.0, 1.0)
        return self


@pytree_dataclass
class ControllerParams:
    """Parameters of the balance controller (Sec. II-III). SI units.

    mass: kg. com_height: m above the sole plane (sets omega, Eq. 2).
    t_min: shortest step time T^min (s, lift-off to lift-off). t_mgn: landing is frozen
    once the remaining time to touchdown is below T^mgn (s). t_max: longest step time (s).
    theta_lim: root-posture limit (rad) that bounds the angular-momentum strategy.
    am_inertia: (x, y) rotational inertia about the COG (kg m^2) that a CMP shift along x
    (pitch) resp. y (roll) spins up. cmp_limit: largest CMP offset abs(tau) / (M g) (m).
    am_return: natural frequency (rad/s) of the return to the reference posture.
    fall_arm_ratio: detection is armed once abs(theta) reaches this fraction of theta_lim.
    detect_time: a fall is detected once the armed capturability margin has stayed negative
    this long (s; whole control ticks, to the nearest tick); 0 detects on the first such
    tick. Filters single-tick dips (transitions, a noisy measured posture).
    am_request_time: time constant (s) of a first-order low-pass on the angular-momentum
    request (Eq. 32-34's CMP offset, before the posture limit); 0 (default, the paper)
    passes it unfiltered. On a full body the measured capture point moves with the upper
    body that the request itself rotates, and the shortage's high gain near touchdown turns
    that into a request switching between +-cmp_limit every few ticks, which no servo
    realises. A setting to study that: on CHIDORI 0.05 s smoothed the request but did not
    raise the measured tracking gain nor the recovered region, so the default stays 0.
    """

    mass: float = 67.0
    com_height: float = 0.70
    sole: SoleGeometry = dataclasses.field(default_factory=SoleGeometry)
    stride_limits: StrideLimits = dataclasses.field(default_factory=StrideLimits)
    t_min: float = 0.5
    t_mgn: float = 0.2
    t_max: float = 2.0
    theta_lim: float = 0.3
    am_inertia: tuple = (6.0, 6.0)
    cmp_limit: float = 0.05
    am_return: float = 3.0
    fall_arm_ratio: float = 0.9
    detect_time: float = 0.03
    am_request_time: float = 0.0
    strategies: Strategies = dataclasses.field(default_factory=Strategies)

    def validate(self, gait: "GaitParams | None" = None) -> "ControllerParams":
        _check("ControllerParams", "mass", self.mass, 0.0, None, lo_open=True)
        _check("ControllerParams", "com_height", self.com_height, 0.0, 10.0, lo_open=True)
        self.sole.validate()
        self.stride_limits.validate()
        _check("ControllerParams", "t_min", self.t_min, 0.0, None, lo_open=True)
        _check("ControllerParams", "t_mgn", self.t_mgn, 0.0, None)
        tmin = _concrete(self.t_min)
        _check("ControllerParams", "t_max", self.t_max,
               None if tmin is None else float(np.max(tmin)), None,
               hint=" (at least t_min)")
        _check("ControllerParams", "theta_lim", self.theta_lim, 0.0, math.pi / 2)
        _check("ControllerParams", "am_inertia", self.am_inertia, 0.0, None, lo_open=True)
        _check("ControllerParams", "cmp_limit", self.cmp_limit, 0.0, 1.0)
        _check("ControllerParams", "am_return", self.am_return, 0.0, None, lo_open=True)
        _check("ControllerParams", "fall_arm_ratio", self.fall_arm_ratio, 0.0, 1.0,
               lo_open=True)
        _check("ControllerParams", "detect_time", self.detect_time, 0.0, None,
               hint=" (s the armed margin must stay negative before a fall is detected)")
        _check("ControllerParams", "am_request_time", self.am_request_time, 0.0, None,
               hint=" (s; 0: no filter)")
        self.strategies.validate()
        if gait is not None:
            gait.validate()
            st = _concrete(gait.step_time)
            if st is not None:
                _check("ControllerParams", "t_min", self.t_min, 0.0, float(np.min(st)),
                       lo_open=True, hint=" = (0, GaitParams.step_time]")
                _check("ControllerParams", "t_max", self.t_max, float(np.max(st)), None,
                       hint=" (at least GaitParams.step_time)")
                ds = _concrete(gait.ds_ratio)
                if ds is not None:
                    _check("ControllerParams", "t_mgn", self.t_mgn, 0.0,
                           float(np.min(st * (1.0 - ds))),
                           hint=" (at most the single-support time)")
        return self


@pytree_dataclass
class GaitParams:
    """Nominal gait: stepping on the spot (``step_length = 0``) or forward.

    step_time: one step, lift-off to lift-off, single plus double support (s).
    ds_ratio: fraction of ``step_time`` spent in double support, in [0, 1).
    step_length: forward stride per step (m). foot_width: lateral distance between the
    feet (m).
    """

    step_time: float = 1.2
    ds_ratio: float = 0.2
    step_length: float = 0.0
    foot_width: float = 0.2

    def validate(self) -> "GaitParams":
        _check("GaitParams", "step_time", self.step_time, 0.0, 10.0, lo_open=True)
        _check("GaitParams", "ds_ratio", self.ds_ratio, 0.0, 1.0, hi_open=True)
        _check("GaitParams", "step_length", self.step_length, -1.0, 1.0)
        _check("GaitParams", "foot_width", self.foot_width, 0.0, 2.0, lo_open=True)
        return self

    @property
    def t_ss(self):
        """Single-support duration (s)."""
        return self.step_time * (1.0 - self.ds_ratio)

    @property
    def t_ds(self):
        """Double-support duration (s)."""
        return self.step_time * self.ds_ratio


@pytree_dataclass
class Push:
    """A horizontal push on the body over ``[onset, onset + duration)``.

    magnitude: the PEAK force, N (>= 0). direction: rad, 0 = +x (forward), pi/2 = +y
    (left). onset: s from the start of the rollout. duration: s. height: m above the sole
    plane where the force is applied (used by the full-body plant; the LIPM ignores it).
    shape: the force profile, a float code (an array leaf, so sweeps batch it; names in
    :data:`capjax.push.PUSH_SHAPES`): 0 constant, 1 half-sine ``magnitude sin(pi u /
    duration)``, 2 trapezoid. ramp: the trapezoid's rise (and fall) time as a fraction of
    ``duration``, in (0, 0.5] (0.5: a triangle); ignored by the other shapes. None (the
    defaults) means constant and 0.25: no leaf, so a batch built without them still maps
    every leaf over axis 0.
    point: where on the robot the push acts, an index (a float code like ``shape``) into the
    robot's named push points (``[push_points]`` of its robot spec, in order; spec files
    name them: ``point = "pelvis"``): the force acts on that site's body at the site's x, y
    and z = ``height``. None (the default): the robot's ``sites.push`` on its torso body,
    as before push points existed. Full-body plant only; the LIPM (a point mass) ignores
    ``point`` and ``height``.
    Several pushes in one rollout: pass a tuple of Push (:func:`as_pushes`).
    :attr:`impulse` = magnitude x duration x (1, 2/pi, 1 - ramp). The plants apply the
    exact mean force of the profile over each tick (:func:`capjax.push.push_force`).
    """

    magnitude: float = 0.0
    direction: float = 0.0
    onset: float = 1.0
    duration: float = 0.1
    height: float = 1.0
    shape: float | None = None
    ramp: float | None = None
    point: float | None = None

    def validate(self) -> "Push":
        _check("Push", "magnitude", self.magnitude, 0.0, 1e5)
        _check("Push", "direction", self.direction, -2 * math.pi - 1e-9, 2 * math.pi + 1e-9,
               hint=" rad (radians, 0 = forward, pi/2 = left; degrees? np.deg2rad)")
        _check("Push", "onset", self.onset, 0.0, None)
        _check("Push", "duration", self.duration, 0.0, None)
        _check("Push", "height", self.height, 0.0, None)
        if self.shape is not None:
            _check_numeric("Push", "shape", self.shape)
            v = _concrete(self.shape)
            if v is not None and not np.all(np.isin(v, (0.0, 1.0, 2.0))):
                bad = v[~np.isin(v, (0.0, 1.0, 2.0))].ravel()[0]
                raise ConfigError(f"Push.shape = {float(bad):g} must be 0 (constant), 1 (half_sine) "
                                  f"or 2 (trapezoid)")
        if self.ramp is not None:
            _check("Push", "ramp", self.ramp, 0.0, 0.5, lo_open=True,
                   hint=" (trapezoid rise time / duration)")
        if self.point is not None:
            _check("Push", "point", self.point, 0.0, None,
                   hint=" (an index into the robot's push points)")
            v = _concrete(self.point)
            if v is not None and not np.all(v == np.round(v)):
                bad = v[v != np.round(v)].ravel()[0]
                raise ConfigError(f"Push.point = {float(bad):g} must be a whole number (an "
                                  f"index into the robot's push points)")
        return self

    @property
    def impulse(self):
        """N s: magnitude x duration x the profile's area factor."""
        from capjax.push import area_factor, profile_of
        return self.magnitude * self.duration * area_factor(*profile_of(self))


def as_pushes(push, name: str = "push") -> tuple:
    """``push`` as a tuple of :class:`capjax.Push` (one push: a 1-tuple). ArgumentError for
    anything else or an empty tuple, naming ``name``."""
    if isinstance(push, Push):
        return (push,)
    if isinstance(push, (tuple, list)) and push and all(isinstance(p, Push) for p in push):
        return tuple(push)
    raise ArgumentError(f"{name} must be a capjax.Push or a non-empty tuple of them (several "
                        f"pushes in one rollout), got {type(push).__name__}"
                        + (f" of {[type(p).__name__ for p in push]}"
                           if isinstance(push, (tuple, list)) else ""))


def first_push(push):
    """The push the records count from: ``push`` itself, or a tuple's first."""
    return push[0] if isinstance(push, (tuple, list)) else push


def validate_pushes(push, name: str = "push"):
    """``Push.validate`` of each push; a tuple's errors name the push (``push[1]: ...``)."""
    pushes = as_pushes(push, name)
    if len(pushes) == 1 and not isinstance(push, (tuple, list)):
        push.validate()
        return push
    for i, p in enumerate(pushes):
        try:
            p.validate()
        except ConfigError as e:
            raise ConfigError(f"{name}[{i}] (push {i + 1} of {len(pushes)}): {e}") from None
    return push
