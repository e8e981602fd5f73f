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


class ConfigWarning(UserWarning):
    """A value that is legal but probably not what was meant (a push cut short by the end
    of the rollout, a very coarse control period, a robot that never leaves its standing
    phase). The message names the field, like :class:`ConfigError`'s."""


class ArgumentError(CapjaxError, TypeError):
    """A function got an argument of the wrong kind (``None`` or a ``GaitParams`` where a
    ``Push`` or ``ControllerParams`` belongs, a path where a ``SweepSpec`` belongs, batch
    leaves of different lengths). The message names the argument and what it takes."""


class GradientModeError(CapjaxError, NotImplementedError):
    """Reverse-mode differentiation (``jax.grad``, ``jax.vjp``, ``jax.jacrev``) asked of a
    function that supports forward mode only (the full-body rollout: MJX's constraint
    solver is a ``while_loop``). Raised when the function is traced, before anything runs;
    the message names ``jax.jvp`` / ``jax.jacfwd``."""
