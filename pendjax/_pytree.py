"""Frozen dataclasses registered as JAX pytrees.

Every parameter object in pendjax (plants, controllers, disturbances) is a
frozen dataclass whose numeric fields are pytree leaves, so that ``jit``,
``vmap`` and ``grad`` see through it, and whose structural choices (a mode
string, a sharpness that selects a code path) are static metadata.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

import jax
import jax.numpy as jnp

__all__ = ["pytree_dataclass", "static_field", "param", "stack", "unstack", "is_traced"]


def static_field(default: Any = dataclasses.MISSING, **metadata: Any):
    """A dataclass field that is part of the pytree structure, not a leaf."""
    return dataclasses.field(default=default, metadata={"static": True, **metadata})


def param(
    default: Any = dataclasses.MISSING,
    *,
    unit: str = "",
    constraint: str = "finite",
    doc: str = "",
):
    """A numeric (leaf) field with a unit and a validity constraint.

    Parameters
    ----------
    default
        Default value.
    unit
        SI unit, for documentation and error messages.
    constraint
        One of ``"finite"``, ``"positive"``, ``"nonnegative"``,
        ``"nonpositive"``, ``"nonzero"``; checked by :func:`check_fields`.
    doc
        One-line description.
    """
    if constraint not in _CONSTRAINTS:
        raise ValueError(f"unknown constraint {constraint!r}")
    return dataclasses.field(
        default=default, metadata={"unit": unit, "constraint": constraint, "doc": doc}
    )


def pytree_dataclass(cls):
    """Turn ``cls`` into a frozen dataclass registered as a pytree.

    Fields made with :func:`static_field` become pytree metadata (hashable,
    part of the jit cache key); all others are leaves.
    """
    cls = dataclasses.dataclass(frozen=True)(cls)
    data, meta = [], []
    for f in dataclasses.fields(cls):
        (meta if f.metadata.get("static") else data).append(f.name)
    return jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)


def is_traced(*values: Any) -> bool:
    """True when any leaf of ``values`` is a JAX tracer (we are inside jit/vmap/grad)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(values))


_CONSTRAINTS = {
    "finite": (lambda v: True, "finite"),
    "positive": (lambda v: v > 0, "> 0"),
    "nonnegative": (lambda v: v >= 0, ">= 0"),
    "nonpositive": (lambda v: v <= 0, "<= 0"),
    "nonzero": (lambda v: v != 0, "!= 0"),
}


def check_fields(obj: Any) -> None:
    """Validate every :func:`param` field of a dataclass instance.

    Raises
    ------
    ValueError
        Naming the class, the field, its value and what was expected.
        Traced values (inside ``jit``) are skipped: they cannot be inspected.
    """
    import numpy as np

    name = type(obj).__name__
    for f in dataclasses.fields(obj):
        if "constraint" not in f.metadata:
            continue
        value = getattr(obj, f.name)
        if is_traced(value):
            continue
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"{name}.{f.name} must be a real number, got {value!r}"
            ) from None
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}.{f.name} must be finite, got {value!r}")
        test, expected = _CONSTRAINTS[f.metadata["constraint"]]
        if not np.all(test(arr)):
            unit = f" {f.metadata['unit']}" if f.metadata.get("unit") else ""
            raise ValueError(
                f"{name}.{f.name} must be {expected}{unit}, got {value!r}"
            )


def stack(trees: Sequence[Any]) -> Any:
    """Stack a sequence of same-structure pytrees along a new leading axis.

    The result is what ``vmap`` with ``in_axes=0`` expects, e.g. a batch of
    plants with different masses.
    """
    if len(trees) == 0:
        raise ValueError("stack: trees must not be empty")
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *trees)


def unstack(tree: Any) -> list:
    """Inverse of :func:`stack`: split the leading axis into a list of pytrees."""
    leaves, treedef = jax.tree.flatten(tree)
    if not leaves:
        return []
    n = leaves[0].shape[0]
    return [treedef.unflatten([leaf[i] for leaf in leaves]) for i in range(n)]
