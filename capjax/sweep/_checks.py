"""Checks of spec values: each error names the spec key (``push.duration``, ``axes.impulse``)."""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

from capjax.errors import ConfigError


def _fmt_allowed(names) -> str:
    return ", ".join(repr(n) for n in names)



def _num(where: str, v, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where} = {v!r} must be a number")
    if not math.isfinite(v):  # TOML and YAML accept nan/inf; no spec value means them
        raise ConfigError(f"{where} = {v!r} must be a finite number")
    if integer:
        if int(v) != v:
            raise ConfigError(f"{where} = {v!r} must be an integer")
        return int(v)
    return float(v)



def _check_keys(where: str, table: Any, allowed: Sequence[str]) -> Mapping:
    if table is None:
        return {}
    if not isinstance(table, Mapping):
        raise ConfigError(f"[{where}] must be a table, got {table!r}")
    for k in table:
        if k not in allowed:
            raise ConfigError(f"unknown key {where}.{k}: allowed keys are {_fmt_allowed(allowed)}")
    return table



@contextlib.contextmanager
def _spec_names(prefix: str):
    """Errors and warnings of a config class built from ``[simulation]`` name the spec's
    key (``simulation.dt``), not the class field (``LipmConfig.dt``)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        except ConfigError as e:
            raise ConfigError(str(e).replace(prefix, "simulation.")) from None
    for w in caught:
        msg = str(w.message).replace(prefix, "simulation.")
        warnings.warn(msg, w.category, stacklevel=4)
