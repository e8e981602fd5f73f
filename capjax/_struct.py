"""Frozen dataclass pytrees without a framework dependency.

Array-valued fields are pytree leaves (vmapped, differentiated); fields declared with
``static_field()`` are auxiliary data (shapes, modes) and must be hashable.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax

T = TypeVar("T")


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is pytree metadata, not a leaf."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


def pytree_dataclass(cls: type[T]) -> type[T]:
    """``@dataclasses.dataclass(frozen=True)`` registered as a JAX pytree."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    data = [f.name for f in dataclasses.fields(cls) if not f.metadata.get("static", False)]
    meta = [f.name for f in dataclasses.fields(cls) if f.metadata.get("static", False)]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)
    cls.replace = dataclasses.replace  # type: ignore[attr-defined]
    return cls
