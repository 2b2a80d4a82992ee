"""Frozen dataclasses registered as JAX pytrees (every field is a leaf unless marked static)."""

from __future__ import annotations

import dataclasses

import jax


def pytree_dataclass(cls):
    """Make `cls` a frozen dataclass whose fields are pytree leaves.

    A field declared with ``dataclasses.field(metadata={"static": True})`` is
    auxiliary data instead (hashed into the tree structure, never traced).
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = [f.name for f in fields if not f.metadata.get("static", False)]
    meta = [f.name for f in fields if f.metadata.get("static", False)]
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)


def static_field(**kwargs):
    """A dataclass field that is static (part of the tree structure)."""
    return dataclasses.field(metadata={"static": True}, **kwargs)
