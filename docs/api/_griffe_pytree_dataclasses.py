"""Griffe extensions for the API reference: pytree dataclasses get their ``__init__``; Sphinx roles become links.

Griffe (mkdocstrings' reader) re-creates the ``__init__`` of classes decorated
with ``dataclasses.dataclass`` only. pendjax's parameter objects are decorated
with :func:`pendjax._pytree.pytree_dataclass` or
:func:`pendjax.plants.plant_dataclass`, which make them frozen dataclasses at
import time; this extension gives them the same ``__init__`` statically, so the
signatures show their fields and the numpy ``Parameters`` sections match them.
A field made with ``param(...)`` or ``static_field(...)`` has the default given
to that call (keyword or first positional argument), or none.

The docstrings cross-reference in Sphinx's roles (``:func:`place```,
``:class:`~pendjax.tune.Objective```), which mkdocstrings does not read:
:class:`SphinxRoles` turns each into an optional cross-reference (a link where
the target is documented, plain code where it is not), resolving a short name
in the scope of the object whose docstring holds it, and a reST literal-block
marker (a paragraph ending in ``::``) into a colon.
"""

from __future__ import annotations

import re
from html import escape
from typing import Any

import griffe

#: Decorators that make a class a dataclass (canonical paths, and the names they are imported under).
DECORATORS = frozenset(
    {
        "pendjax._pytree.pytree_dataclass",
        "pendjax.plants.base.plant_dataclass",
        "pendjax.plants.plant_dataclass",
        "pendjax.plant_dataclass",
    }
)
#: Field specifiers: their ``default`` (keyword or first positional argument) is the field's default.
FIELDS = frozenset({"pendjax._pytree.param", "pendjax._pytree.static_field", "dataclasses.field"})


def _path(expr: Any) -> str:
    if isinstance(expr, griffe.ExprCall):
        expr = expr.function
    return getattr(expr, "canonical_path", str(expr))


def _is_pytree_dataclass(cls: griffe.Class) -> bool:
    return any(_path(d.value) in DECORATORS for d in cls.decorators)


def _default(attribute: griffe.Attribute) -> tuple[bool, Any]:
    """``(has_default, default)`` of a dataclass field."""
    value = attribute.value
    if isinstance(value, griffe.ExprCall) and _path(value) in FIELDS:
        positional = [a for a in value.arguments if not isinstance(a, griffe.ExprKeyword)]
        keywords = {a.name: a.value for a in value.arguments if isinstance(a, griffe.ExprKeyword)}
        if "default" in keywords:
            return True, keywords["default"]
        if "default_factory" in keywords:
            return True, griffe.ExprCall(function=keywords["default_factory"], arguments=[])
        if positional and _path(value) != "dataclasses.field":
            return True, positional[0]
        return False, None
    return value is not None, value


def _fields(cls: griffe.Class) -> list[griffe.Parameter]:
    out = []
    for member in cls.members.values():
        if member.is_alias or not member.is_attribute or member.annotation is None:
            continue
        if "property" in member.labels or (
            "class-attribute" in member.labels and "instance-attribute" not in member.labels
        ):
            continue
        if _path(member.annotation) == "typing.ClassVar" or str(member.annotation).startswith("ClassVar"):
            continue
        has_default, default = _default(member)
        out.append(
            griffe.Parameter(
                member.name,
                annotation=member.annotation,
                kind=griffe.ParameterKind.positional_or_keyword,
                default=default if has_default else None,
                docstring=member.docstring,
            )
        )
    return out


def _set_init(cls: griffe.Class) -> None:
    if "__init__" in cls.members or not _is_pytree_dataclass(cls):
        return
    try:
        mro = cls.mro()
    except ValueError:
        mro = []
    params: dict[str, griffe.Parameter] = {}
    for parent in [*reversed(mro), cls]:
        if parent is cls or _is_pytree_dataclass(parent) or "dataclass" in parent.labels:
            for p in _fields(parent):
                params[p.name] = p
    cls.labels.add("dataclass")
    self_ = griffe.Parameter("self", kind=griffe.ParameterKind.positional_or_keyword)
    cls.set_member(
        "__init__",
        griffe.Function(
            "__init__",
            lineno=0,
            endlineno=0,
            parent=cls,
            parameters=griffe.Parameters(self_, *params.values()),
            returns="None",
        ),
    )


def _walk(obj: griffe.Module | griffe.Class, seen: set[str]) -> None:
    if obj.path in seen:
        return
    seen.add(obj.path)
    if isinstance(obj, griffe.Class):
        _set_init(obj)
    for member in obj.members.values():
        if not member.is_alias and (member.is_module or member.is_class):
            _walk(member, seen)


class PytreeDataclasses(griffe.Extension):
    """Give classes decorated with pendjax's dataclass decorators the ``__init__`` of a dataclass."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        _walk(pkg, set())


_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|attr|data|mod|obj|exc|const|type):`(~?)([^`<>]+)`")
_LITERAL = re.compile(r"(\S)::\n(\s*\n)")


def _target(obj: griffe.Object, name: str) -> str:
    if name.startswith("pendjax."):
        return name
    head, _, rest = name.partition(".")
    try:
        path = obj.resolve(head)
    except Exception:  # a name griffe cannot place: left as written (an optional link resolves or stays code)
        return name
    return f"{path}.{rest}" if rest else path


def _rewrite(obj: griffe.Object, text: str) -> str:
    def link(m: re.Match) -> str:
        short, name = m.group(1), m.group(2).strip()
        title = name.rsplit(".", 1)[-1] if short else name
        return f'<autoref identifier="{escape(_target(obj, name))}" optional><code>{escape(title)}</code></autoref>'

    return _LITERAL.sub(r"\1:\n\2", _ROLE.sub(link, text))


def _walk_docstrings(obj: griffe.Object, seen: set[str]) -> None:
    if obj.path in seen:
        return
    seen.add(obj.path)
    if obj.docstring is not None:
        obj.docstring.value = _rewrite(obj, obj.docstring.value)
    for member in obj.members.values():
        if not member.is_alias:
            _walk_docstrings(member, seen)


class SphinxRoles(griffe.Extension):
    """Sphinx roles in docstrings as optional cross-references; reST ``::`` markers as colons."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        _walk_docstrings(pkg, set())
