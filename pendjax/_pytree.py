"""Frozen dataclasses registered as JAX pytrees, and filter semantics at transform boundaries.

Every parameter object in pendjax (plants, controllers, disturbances) is a
frozen dataclass whose numeric fields are pytree leaves, so that ``jit``,
``vmap`` and ``grad`` see through it, and whose structural choices (a mode
string, a sharpness that selects a code path) are static metadata.

Objects that are not ours need not follow that discipline: an
``equinox.nn.MLP`` keeps its activation function as a leaf. At every
transform boundary pendjax therefore uses *filter semantics*, as equinox's
``filter_jit`` does: :func:`partition` splits a pytree into the leaves that
are traced (arrays and numbers) and the rest (functions, strings, bools,
any other object), which become part of the compilation key, and
:func:`combine` puts them back together inside.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol, TypeVar, cast, overload

import jax
import jax.numpy as jnp
import numpy as np

from . import fastmath

__all__ = [
    "pytree_dataclass",
    "register_fields",
    "static_by_type",
    "static_field",
    "param",
    "stack",
    "unstack",
    "is_traced",
    "is_frozen",
    "is_dynamic",
    "is_trainable",
    "partition",
    "combine",
    "filter_jit",
    "tracing",
]

_C = TypeVar("_C", bound=type)


class _Jitted(Protocol):
    """What :func:`filter_jit` returns: the compiled function, and its ``lower``."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any: ...

    def lower(self, *args: Any, **kwargs: Any) -> jax.stages.Lowered: ...


def static_field(default: Any = dataclasses.MISSING, **metadata: Any) -> Any:
    """A dataclass field that is part of the pytree structure, not a leaf."""
    return dataclasses.field(default=default, metadata={"static": True, **metadata})


def param(
    default: Any = dataclasses.MISSING,
    *,
    unit: str = "",
    constraint: str = "finite",
    doc: str = "",
) -> Any:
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
    if constraint not in CONSTRAINTS:
        raise ValueError(f"unknown constraint {constraint!r}")
    return dataclasses.field(default=default, metadata={"unit": unit, "constraint": constraint, "doc": doc})


@overload
def pytree_dataclass(
    cls: _C, *, static: Sequence[str] = (), data: Sequence[str] = (), infer_static: bool = False
) -> _C: ...
@overload
def pytree_dataclass(
    cls: None = None, *, static: Sequence[str] = (), data: Sequence[str] = (), infer_static: bool = False
) -> Callable[[_C], _C]: ...
@typing.dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, static_field, param))
def pytree_dataclass(
    cls: type | None = None, *, static: Sequence[str] = (), data: Sequence[str] = (), infer_static: bool = False
) -> Any:
    """Turn ``cls`` into a frozen dataclass registered as a pytree.

    Fields made with :func:`static_field` become pytree metadata (hashable,
    part of the jit cache key); all others are leaves.

    A class that is already a dataclass is registered as it is.

    Parameters
    ----------
    cls : type
        The class (usable as a bare decorator, or with keywords only).
    static : sequence of str
        More fields to keep static.
    data : sequence of str
        Fields to keep as leaves whatever :func:`static_by_type` would say.
    infer_static : bool
        Also keep static every field whose annotation or default is not a
        number (see :func:`static_by_type`); pendjax's own classes mark each
        static field and leave this off.

    Raises
    ------
    ValueError
        When ``static`` or ``data`` names a field the class does not have,
        or a field is named in both.
    """
    if cls is None:
        return functools.partial(pytree_dataclass, static=static, data=data, infer_static=infer_static)
    static_set, data_set = set(static), set(data)
    # A dataclass already keeps its own options (and decorating it twice would fail).
    if "__dataclass_fields__" not in cls.__dict__:
        cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    names = {f.name for f in fields}
    for arg, given in (("static", static_set), ("data", data_set)):
        if given - names:
            raise ValueError(
                f"{arg}: {cls.__name__} has no field(s) {sorted(given - names)}; its fields are {sorted(names)}"
            )
    if static_set & data_set:
        raise ValueError(f"static and data both name {sorted(static_set & data_set)}")
    inferred = set(static_by_type(cls)) if infer_static else set()
    meta = [
        f.name
        for f in fields
        if f.metadata.get("static") or f.name in static_set or (f.name in inferred and f.name not in data_set)
    ]
    leaves = [f.name for f in fields if f.name not in meta]
    return jax.tree_util.register_dataclass(cls, data_fields=leaves, meta_fields=meta)


@overload
def register_fields(cls: _C, *, meta: Sequence[str] = ()) -> _C: ...
@overload
def register_fields(cls: None = None, *, meta: Sequence[str] = ()) -> Callable[[_C], _C]: ...
def register_fields(cls: type | None = None, *, meta: Sequence[str] = ()) -> Any:
    """Register the frozen dataclass ``cls`` as a pytree of its fields, rebuilt without running ``__init__``.

    For objects whose construction checks and normalises their arguments
    (a :class:`~pendjax.tune.Problem`, a family): the check ran when the
    object was made, and a pytree rebuilt by JAX (with tracers, or with the
    placeholders JAX's tree utilities use) must not run it again. Every
    field is a child except those named in ``meta``, which are part of the
    structure (hashable: counts, names, periods that size a program). At a
    transform boundary the children's arrays and numbers are traced and
    their other leaves (functions, strings, bools) are static, as
    :func:`partition` says; so two objects that differ only in values share
    one compiled program.

    Parameters
    ----------
    cls : type
        A dataclass (usable as a bare decorator, or with ``meta=`` only).
    meta : sequence of str
        Fields that are structure, not values.

    Returns
    -------
    type
        ``cls``, registered.
    """
    if cls is None:
        return functools.partial(register_fields, meta=meta)
    names = [f.name for f in dataclasses.fields(cls)]
    meta = tuple(meta)
    unknown = set(meta) - set(names)
    if unknown:
        raise ValueError(f"meta: {cls.__name__} has no field(s) {sorted(unknown)}; its fields are {names}")
    data = tuple(n for n in names if n not in meta)

    def flatten_with_keys(obj):
        return [(jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in data], tuple(getattr(obj, n) for n in meta)

    def flatten(obj):
        return [getattr(obj, n) for n in data], tuple(getattr(obj, n) for n in meta)

    def unflatten(aux, children):
        obj = object.__new__(cls)
        for n, v in zip(data, children):
            object.__setattr__(obj, n, v)
        for n, v in zip(meta, aux):
            object.__setattr__(obj, n, v)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


#: Annotations (by name, as written) of fields that name or select, never hold numbers.
_STATIC_NAMES = {"str", "bool", "bytes", "type", "Callable", "callable", "Literal"}


def static_by_type(cls) -> list:
    """The fields of dataclass ``cls`` that are not numbers, by annotation or default: what stays static.

    A field is static when it is annotated ``str``, ``bool``, ``bytes``, a
    ``Callable``, a ``type``, a ``Literal``, an ``Optional`` of one of these,
    or a ``tuple`` of ints, strings or bools (indices, names); or, whatever
    its annotation says, when its default is such a value (a string, a bool,
    a function, a tuple of ints or strings). Everything else (``float``,
    ``int``, arrays, ``Any``, nested pytrees, no annotation) is a leaf.
    """
    import typing

    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # an annotation that names something not importable here: read it as written
        hints = {}
    out = []
    for f in dataclasses.fields(cls):
        tp = hints.get(f.name, f.type)
        default = f.default if f.default is not dataclasses.MISSING else None
        if _static_annotation(tp) or (default is not None and _static_value(default)):
            out.append(f.name)
    return out


def _static_annotation(tp) -> bool:
    import collections.abc
    import types
    import typing

    if isinstance(tp, str):  # unresolved (from __future__ import annotations): judge the outer name
        outer = tp.replace(" ", "").split("[", 1)[0].rsplit(".", 1)[-1]
        if outer == "Optional":
            return _static_annotation(tp.split("[", 1)[1].rsplit("]", 1)[0])
        if outer in ("tuple", "Tuple") and "[" in tp:
            inner = tp.split("[", 1)[1].rsplit("]", 1)[0].replace(" ", "")
            return all(part in ("int", "str", "bool", "...") for part in inner.split(","))
        if "|" in tp and "[" not in tp:
            parts = [part.strip() for part in tp.split("|") if part.strip() != "None"]
            return bool(parts) and all(_static_annotation(part) for part in parts)
        return outer in _STATIC_NAMES
    if tp in (str, bool, bytes, type) or tp is collections.abc.Callable or tp is typing.Callable:
        return True
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (collections.abc.Callable, type, typing.Literal):
        return True
    if origin in (typing.Union, types.UnionType):
        rest = [a for a in args if a is not type(None)]
        return bool(rest) and all(_static_annotation(a) for a in rest)
    if origin is tuple:
        return bool(args) and all(a in (int, str, bool, Ellipsis) for a in args)
    return False


def _static_value(value) -> bool:
    import types

    if isinstance(value, (str, bytes, bool, np.bool_, type)):
        return True
    if isinstance(value, tuple):
        return all(isinstance(v, (int, str, np.integer)) and not isinstance(v, float) for v in value)
    # Functions only: a callable module (an equinox MLP) holds weights, which are leaves.
    return isinstance(value, (types.FunctionType, types.BuiltinFunctionType, types.MethodType, functools.partial))


def tracing() -> bool:
    """True inside a JAX transformation (``jit``, ``grad``, ``vmap``, ``eval_shape``): values cannot be inspected."""
    try:
        from jax._src import core

        return not core.trace_state_clean()
    except (ImportError, AttributeError):  # a JAX without the probe: assume the worst, skip value checks
        return True


def is_frozen(obj: Any) -> bool:
    """True for an instance of a frozen dataclass (a wrapper counts as its ``law``): values that cannot change.

    pendjax remembers checks and device conversions of such objects by identity;
    anything else (a user's mutable class) is checked and converted on every call.
    """
    law = getattr(obj, "law", None)
    if law is not None and type(obj).__name__ == "_Adapted":
        return is_frozen(law)
    params = getattr(type(obj), "__dataclass_params__", None)
    return bool(params is not None and params.frozen)


def is_traced(*values: Any) -> bool:
    """True when any leaf of ``values`` is a JAX tracer (we are inside jit/vmap/grad)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(values))


#: A :func:`param` constraint: the numpy test of a finite value and the words an error uses.
CONSTRAINTS = {
    "finite": (lambda v: np.ones(np.shape(v), bool), "finite"),
    "positive": (lambda v: v > 0, "> 0"),
    "nonnegative": (lambda v: v >= 0, ">= 0"),
    "nonpositive": (lambda v: v <= 0, "<= 0"),
    "nonzero": (lambda v: v != 0, "!= 0"),
}


def real_array(value: Any) -> np.ndarray | None:
    """``value`` as a float numpy array, or None when it is not a real number (or an array of them).

    numpy would read ``"0.45"`` as a number; a string leaf is static in a
    rollout, so it is not one.
    """
    try:
        if isinstance(value, (str, bytes)) or np.asarray(value).dtype.kind not in "biuf":
            return None
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None


def constrained_fields(tree: Any) -> Iterator[tuple[Any, dataclasses.Field, Any]]:
    """Every ``(node, field, value)`` of a :func:`param` field with a constraint, anywhere in ``tree``.

    Dataclass nodes are searched through their non-static fields, tuples
    and lists through their items; values are yielded as they are (traced
    or not), so each caller decides what it can inspect.
    """
    if dataclasses.is_dataclass(tree) and not isinstance(tree, type):
        for f in dataclasses.fields(tree):
            if f.metadata.get("static"):
                continue
            value = getattr(tree, f.name, None)
            if f.metadata.get("constraint") is None:
                yield from constrained_fields(value)
            else:
                yield tree, f, value
    elif isinstance(tree, (tuple, list)):
        for item in tree:
            yield from constrained_fields(item)


def check_fields(obj: Any) -> None:
    """Validate every :func:`param` field of a dataclass instance.

    Raises
    ------
    ValueError
        Naming the class, the field, its value and what was expected.
        Traced values (inside ``jit``) are skipped: they cannot be inspected.
    """
    name = type(obj).__name__
    for f in dataclasses.fields(obj):
        if "constraint" not in f.metadata:
            continue
        value = getattr(obj, f.name)
        if is_traced(value):
            continue
        arr = real_array(value)
        if arr is None:
            raise ValueError(f"{name}.{f.name} must be a real number, got {value!r}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}.{f.name} must be finite, got {value!r}")
        test, expected = CONSTRAINTS[f.metadata["constraint"]]
        if not np.all(test(arr)):
            unit = f" {f.metadata['unit']}" if f.metadata.get("unit") else ""
            raise ValueError(f"{name}.{f.name} must be {expected}{unit}, got {value!r}")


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
    return [jax.tree.unflatten(treedef, [leaf[i] for leaf in leaves]) for i in range(n)]


# ---------------------------------------------------------------- filter semantics


def is_dynamic(leaf: Any) -> bool:
    """True for a leaf that is traced at a transform boundary: a numeric array or a number.

    Python and numpy bools are static (they select code paths), and so is
    everything that is not a number: functions, strings, arbitrary objects.
    """
    if isinstance(leaf, (bool, np.bool_)):
        return False
    if isinstance(leaf, jax.Array):
        return True
    if isinstance(leaf, (np.ndarray, np.number)):
        return leaf.dtype.kind in "biufc"
    return isinstance(leaf, (int, float, complex))


def is_trainable(leaf: Any) -> bool:
    """True for a floating-point (or complex) array leaf: what the optimiser updates.

    As ``equinox.is_inexact_array``: integer arrays, Python numbers and
    non-array leaves are held fixed.
    """
    return isinstance(leaf, (jax.Array, np.ndarray)) and jnp.issubdtype(leaf.dtype, jnp.inexact)


class _Static:
    """The static part of a partitioned pytree: hashable, compared by value where the leaves allow it."""

    __slots__ = ("treedef", "leaves", "mask", "_key")

    def __init__(self, treedef, leaves, mask):
        self.treedef, self.leaves, self.mask = treedef, leaves, mask
        # PyTreeDef equality (jax 0.10) does not compare the node types of registered
        # dataclasses (a Pulse equals an Impulse of the same fields): key on the types too.
        types = _node_types(treedef)
        try:
            hash(leaves)
            self._key = (treedef, types, leaves, mask)
        except TypeError:  # an unhashable leaf (a list inside a numpy object array, say): compare by identity
            self._key = (treedef, types, tuple(id(leaf) for leaf in leaves), mask)

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        if not isinstance(other, _Static):
            return NotImplemented
        try:
            return bool(self._key == other._key)
        except Exception:  # numpy leaves compare elementwise; fall back to identity
            return self._key is other._key


def _node_types(treedef) -> tuple:
    out, stack = [], [treedef]
    while stack:
        node = stack.pop()
        data = node.node_data()
        out.append(None if data is None else data[0])
        stack.extend(node.children())
    return tuple(out)


def partition(tree: Any, predicate: Callable[[Any], bool] = is_dynamic) -> tuple[list[Any], _Static]:
    """Split ``tree`` into ``(dynamic, static)``.

    ``dynamic`` is a list with the leaves for which ``predicate`` holds and
    ``None`` elsewhere (a valid pytree for ``jit``, ``grad`` and optax);
    ``static`` is a hashable record of the structure and the other leaves.
    :func:`combine` inverts it.
    """
    leaves, treedef = jax.tree.flatten(tree)
    mask = tuple(bool(predicate(leaf)) for leaf in leaves)
    dynamic = [leaf if m else None for leaf, m in zip(leaves, mask)]
    static = tuple(None if m else leaf for leaf, m in zip(leaves, mask))
    return dynamic, _Static(treedef, static, mask)


def combine(dynamic: Sequence[Any], static: _Static) -> Any:
    """Inverse of :func:`partition`."""
    leaves = [d if m else s for d, s, m in zip(dynamic, static.leaves, static.mask)]
    return jax.tree.unflatten(static.treedef, leaves)


@overload
def filter_jit(fun: Callable[..., Any], *, static_argnames: Sequence[str] = ()) -> _Jitted: ...
@overload
def filter_jit(fun: None = None, *, static_argnames: Sequence[str] = ()) -> Callable[[Callable[..., Any]], _Jitted]: ...
def filter_jit(fun: Callable[..., Any] | None = None, *, static_argnames: Sequence[str] = ()) -> Any:
    """``jax.jit`` with filter semantics: arrays and numbers in the positional arguments are traced,
    every other leaf is static (part of the compilation key).

    Keyword arguments named in ``static_argnames`` are static (hashable);
    other keyword arguments are traced like positional ones. The result
    must be a pytree of arrays. The switches of :mod:`pendjax.fastmath`
    (read at trace time) are part of the key too, so switching them never
    leaves a program traced with the other numerics in use.
    """
    if fun is None:
        return functools.partial(filter_jit, static_argnames=static_argnames)
    static_argnames = tuple(static_argnames)

    def _inner(dynamic, *, _static, _numerics, **static_kw):
        args, kw = combine(dynamic, _static)
        with fastmath.switched(_numerics):
            return fun(*args, **kw, **static_kw)

    # The program is named after the function (compilation logs, profiles, pendjax.count_compiles).
    _inner.__name__ = getattr(fun, "__name__", "filter_jit")
    _inner.__qualname__ = getattr(fun, "__qualname__", _inner.__name__)
    _inner = jax.jit(_inner, static_argnames=("_static", "_numerics") + static_argnames)

    def split(args, kwargs):
        kwargs = dict(kwargs)
        static_kw = {k: kwargs.pop(k) for k in static_argnames if k in kwargs}
        dynamic, static = partition((args, kwargs), _is_dynamic_or_abstract)
        return dynamic, static, static_kw

    @functools.wraps(fun)
    def wrapper(*args, **kwargs):
        dynamic, static, static_kw = split(args, kwargs)
        return _inner(dynamic, _static=static, _numerics=fastmath.switches(), **static_kw)

    def lower(*args, **kwargs):
        """``jax.jit(...).lower`` for the same arguments (``jax.ShapeDtypeStruct`` leaves allowed)."""
        dynamic, static, static_kw = split(args, kwargs)
        return _inner.lower(dynamic, _static=static, _numerics=fastmath.switches(), **static_kw)

    wrapper.lower = lower  # type: ignore[attr-defined]
    return cast(_Jitted, wrapper)


def _is_dynamic_or_abstract(leaf) -> bool:
    return is_dynamic(leaf) or isinstance(leaf, jax.ShapeDtypeStruct)
