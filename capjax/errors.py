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


class OutDirError(ConfigError):
    """An output directory that cannot be used as asked: it holds another study or another
    capjax build's chunks, another process is writing into it, it is not a writable
    directory, or it has too little free space. The message names the directory and what
    to do (``--force`` starts it over)."""


class ResultsFileError(CapjaxError, ValueError):
    """A results file (netCDF) that cannot be read, or that is not a capjax result."""


class CapjaxWarning(UserWarning):
    """Something capjax repaired by itself (a damaged chunk run again, a manifest rebuilt);
    the command prints these as ``capjax: warning: ...``."""
