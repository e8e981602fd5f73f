"""Dotted paths into parameter pytrees: ``"t_min"``, ``"stride_limits.forward"``,
``"am_inertia"`` (a tuple: every entry) or ``"am_inertia.0"`` (one entry). The one walker
behind sweep axes (:mod:`capjax.sweep`) and tuning (:mod:`capjax.tune`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any


def _parts(path: str | Sequence[str]) -> list[str]:
    return path.split(".") if isinstance(path, str) else list(path)


def leaf_paths(obj) -> tuple[str, ...]:
    """Every float leaf of a (nested) dataclass, a tuple field both whole and by entry."""
    out = []

    def walk(obj, prefix):
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            p = prefix + f.name
            if dataclasses.is_dataclass(v):
                walk(v, p + ".")
            elif isinstance(v, tuple):
                out.append(p)
                out.extend(f"{p}.{i}" for i in range(len(v)))
            else:
                out.append(p)

    walk(obj, "")
    return tuple(out)


def get_path(obj, path: str | Sequence[str]) -> Any:
    """The value at ``path`` (a tuple entry by its index)."""
    for part in _parts(path):
        obj = obj[int(part)] if isinstance(obj, tuple) else getattr(obj, part)
    return obj


def replace_path(obj, path: str | Sequence[str], value):
    """``obj`` with ``value`` at ``path`` (frozen dataclasses rebuilt with
    ``dataclasses.replace``); a path that ends at a tuple sets every entry."""
    return _replace(obj, _parts(path), value)


def _replace(obj, parts, value):
    if isinstance(obj, tuple):
        if len(parts) == 0:
            return tuple(value for _ in obj)
        i = int(parts[0])
        return tuple(value if j == i else x for j, x in enumerate(obj))
    child = getattr(obj, parts[0])
    if len(parts) == 1 and not isinstance(child, tuple):
        return dataclasses.replace(obj, **{parts[0]: value})
    return dataclasses.replace(obj, **{parts[0]: _replace(child, parts[1:], value)})
