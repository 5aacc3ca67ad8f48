#!/usr/bin/env python3
"""Public functions without a return annotation, counted per file.

A public function is a module-level function, or a method of a public class
(nested classes included), whose name does not start with ``_``; functions
defined inside functions are local and not counted. With ``--params`` a
public function also needs an annotation on each parameter (``self`` and
``cls`` excepted).

Usage::

    python .ci/annotations.py [--params] [--all] [PATH ...]

PATH defaults to the installed package's code (``pendjax`` and ``studies``).
Files listed in ``ALLOW`` are reported but do not fail the check (``--all``
fails on them too). Exit status: 1 when a file not allowed has a public
function lacking an annotation, else 0.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Files not yet annotated (relative to the repository root, POSIX separators): reported, not failed.
#: Remove a file from here once its public functions are annotated; a file not listed must stay annotated.
ALLOW: frozenset[str] = frozenset()


def allowed(rel: str) -> bool:
    return rel in ALLOW


def public_functions(tree: ast.Module) -> Iterator[ast.FunctionDef | ast.AsyncFunctionDef]:
    """Module-level functions and methods of public classes whose names do not start with ``_``."""

    def walk(body: list[ast.stmt]) -> Iterator[ast.FunctionDef | ast.AsyncFunctionDef]:
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_"):
                yield node
            elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                yield from walk(node.body)
            elif isinstance(node, (ast.If, ast.Try)):  # definitions under `if TYPE_CHECKING:` or a try/except import
                yield from walk(node.body)
                yield from walk(node.orelse)

    yield from walk(tree.body)


def missing(fn: ast.FunctionDef | ast.AsyncFunctionDef, params: bool) -> list[str]:
    """What ``fn`` lacks: ``"return"`` and, with ``params``, the names of unannotated parameters."""
    out = [] if fn.returns is not None else ["return"]
    if params:
        a = fn.args
        every = a.posonlyargs + a.args + a.kwonlyargs + [v for v in (a.vararg, a.kwarg) if v is not None]
        out += [
            p.arg for i, p in enumerate(every) if p.annotation is None and not (i == 0 and p.arg in ("self", "cls"))
        ]
    return out


def files(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for p in map(Path, paths):
        p = p if p.is_absolute() else ROOT / p
        out += sorted(p.rglob("*.py")) if p.is_dir() else [p]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="*", default=["pendjax", "studies"])
    ap.add_argument("--params", action="store_true", help="also require an annotation on every parameter")
    ap.add_argument("--all", action="store_true", help="ignore the allow-list")
    ap.add_argument("-v", "--verbose", action="store_true", help="name every function that lacks an annotation")
    args = ap.parse_args(argv)
    failed, total, pending = [], 0, 0
    for path in files(args.paths):
        rel = path.resolve().relative_to(ROOT).as_posix() if path.resolve().is_relative_to(ROOT) else str(path)
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        lacking = [(fn, m) for fn in public_functions(tree) if (m := missing(fn, args.params))]
        if not lacking:
            if allowed(rel) and not args.params:
                print(f"{rel}: complete; remove it from ALLOW")
            continue
        ok = allowed(rel) and not args.all
        total += len(lacking)
        pending += len(lacking) if allowed(rel) else 0
        print(f"{rel}: {len(lacking)}" + (" (allowed)" if ok else ""))
        if args.verbose or not ok:
            for fn, m in lacking:
                print(f"    {rel}:{fn.lineno}: {fn.name} lacks {', '.join(m)}")
        if not ok:
            failed.append(rel)
    what = "an annotation" if args.params else "a return annotation"
    print(
        f"{total} public function(s) lack {what}; {pending} of them in files of the allow-list; "
        f"{len(failed)} file(s) fail"
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
