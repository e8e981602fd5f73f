"""The package's exceptions: one root, so callers can catch everything capjax raises."""

from __future__ import annotations


class CapjaxError(Exception):
    """Root of every error capjax raises on purpose."""


class ConfigError(CapjaxError, ValueError):
    """A parameter, push or spec is out of its allowed range.

    The message always names the field and the allowed range, e.g.
    ``"ControllerParams.t_min = 1.5 s must be in (0, step_time = 1.2 s]"``.
    """


class RobotModelError(CapjaxError, ValueError):
    """A robot's MJCF or spec is inconsistent (missing joint, site, body, unknown robot)."""
