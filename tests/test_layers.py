"""The layers import one way: nothing imports from a layer above it (docs/design.md)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "pendjax"

#: Rank of each top-level module or subpackage; a module may import only equal or lower ranks.
RANKS = {
    "_pytree": 0,
    "fastmath": 0,
    "signals": 0,
    "storage": 0,
    "compilation_cache": 0,
    "compiles": 0,
    "distributed": 0,
    "validation": 0,
    "actuators": 1,
    "plants": 2,
    "plots": 3,
    "linear": 4,
    "design": 5,
    "controllers": 6,
    "sim": 7,
    "metrics": 8,
    "animation": 8,
    "tune": 9,
    "robust": 10,
    "cli": 11,
    "studies": 11,
}


def _unit(path: Path) -> str:
    rel = path.relative_to(PACKAGE)
    return rel.parts[0].removesuffix(".py")


def _imports(path: Path):
    tree = ast.parse(path.read_text())
    pkg_parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts[:-1])  # e.g. ["pendjax", "sim"]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg_parts[: len(pkg_parts) - node.level + 1]
                target = base + (node.module.split(".") if node.module else [])
            else:
                target = (node.module or "").split(".")
            names = [alias.name for alias in node.names]
            if target[:1] == ["pendjax"]:
                yield (target[1] if len(target) > 1 else names[0]), node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "pendjax" and len(parts) > 1:
                    yield parts[1], node.lineno


def test_no_module_imports_from_a_layer_above_it():
    violations = []
    for path in sorted(PACKAGE.rglob("*.py")):
        unit = _unit(path)
        if unit == "__init__":
            continue
        for target, line in _imports(path):
            if target in RANKS and RANKS[target] > RANKS[unit]:
                violations.append(f"{path.relative_to(PACKAGE.parent)}:{line} ({unit}) imports {target}")
    assert not violations, "\n".join(violations)


def test_every_module_has_a_rank():
    units = {_unit(p) for p in PACKAGE.rglob("*.py")} - {"__init__", "__main__"}
    assert units <= set(RANKS), units - set(RANKS)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _module_graph() -> dict:
    """Module -> the pendjax modules it imports (anywhere in it, function bodies included)."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        is_pkg = path.name == "__init__.py"
        pkg = name.split(".") if is_pkg else name.split(".")[:-1]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = pkg[: len(pkg) - node.level + 1] if node.level else []
                target = base + (node.module.split(".") if node.module else [])
                for alias in node.names:
                    full = ".".join(target + [alias.name])
                    # "from .x import y": y is a submodule, or a name defined in module x.
                    edges.add(full if full in modules else ".".join(target))
            elif isinstance(node, ast.Import):
                edges.update(alias.name for alias in node.names)
        # A package's modules import their package's __init__ as Python does when they load: that is no circle.
        graph[name] = {e for e in edges if e in modules and e != name and not name.startswith(e + ".")}
    return graph


def test_no_import_circle():
    graph = _module_graph()
    index, low, on_stack, stack, circles = {}, {}, set(), [], []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not circles, "import circles:\n" + "\n".join(" <-> ".join(c) for c in circles)
