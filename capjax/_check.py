"""One range checker for every config (parameters, pushes, model errors, MjxConfig, robot
specs, solver settings).

A failed check is a :class:`~capjax.errors.ConfigError` whose message reads
``"<owner>.<name> = <value>[ <unit>] must be <what> <range><hint>"``: the field, the
value it got and the allowed range, e.g. ``"MjxConfig.swing_height = -0.5 m must be
finite and in (0, 0.5]"`` or ``"SolverSettings.iterations = 0 must be >= 1"``. The range
is an interval (``[lo, hi]``, ``(lo, inf)``) or, with ``relation=True``, a one-sided
bound (``>= lo``). Checks run on the host: a traced value (inside ``jit``/``vmap``) is
not checked.
"""

from __future__ import annotations

import jax
import numpy as np

from capjax.errors import ConfigError


def concrete(x):
    """A NumPy view of ``x`` or None when ``x`` is traced (validation is host-side only)."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        return None


def check_numeric(owner: str, name: str, value) -> None:
    """A number or an array of numbers (a string such as "300" would pass NumPy's float
    conversion here and fail later inside JAX with no field name)."""
    _numeric(f"{owner}.{name}", value)


def _numeric(label: str, value) -> None:
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(value)):
        return
    ok = not isinstance(value, (str, bytes)) and value is not None
    if ok:
        try:
            ok = np.asarray(value).dtype.kind in "biuf"
        except (TypeError, ValueError):
            ok = False
    if not ok:
        raise ConfigError(f"{label} = {value!r} must be a number or an array of numbers")


def check_range(owner: str | None, name: str, value, lo=None, hi=None, lo_open=False,
                hi_open=False, hint: str = "", *, unit: str = "", what: str = "finite and",
                relation: bool = False, as_written: bool = False,
                hi_text: str | None = None) -> None:
    """ConfigError unless every element of ``value`` is finite and within the range.

    owner, name: the message's ``owner.name`` (owner None: ``name`` alone, e.g. a spec
    file's ``"path: key"``). lo, hi: bounds (None: unbounded), closed unless
    ``lo_open``/``hi_open``. unit: written after the value (``"s"``). hint: appended to
    the message. what: the words before the range (``"finite and"``, ``"an integer"``).
    relation: a one-sided range reads ``>= lo`` / ``> lo`` / ``<= hi`` rather than as an
    interval. as_written: the value as given (``2.0``, ``nan``) rather than ``%g`` of the
    first offending element. hi_text: the upper bound's text (``"pi"``).
    """
    label = name if owner is None else f"{owner}.{name}"
    _numeric(label, value)
    v = concrete(value)
    if v is None:
        return
    bad = ~np.isfinite(v)
    if lo is not None:
        bad |= (v <= lo) if lo_open else (v < lo)
    if hi is not None:
        bad |= (v >= hi) if hi_open else (v > hi)
    if not np.any(bad):
        return
    lo_s = "-inf" if lo is None else f"{lo:g}"
    hi_s = "inf" if hi is None else (hi_text or f"{hi:g}")
    if relation and (lo is None) != (hi is None):
        rng = (f"{'>' if lo_open else '>='} {lo_s}" if hi is None
               else f"{'<' if hi_open else '<='} {hi_s}")
    else:
        rng = (f"{'(' if lo_open or lo is None else '['}{lo_s}, "
               f"{hi_s}{')' if hi_open or hi is None else ']'}")
        rng = f"in {rng}"
    shown = value if as_written else f"{float(v[bad].ravel()[0] if v.ndim else v):g}"
    unit_s = f" {unit}" if unit else ""
    what_s = f"{what} " if what else ""
    raise ConfigError(f"{label} = {shown}{unit_s} must be {what_s}{rng}{hint}")
