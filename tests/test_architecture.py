"""The house's rules, read from the source (docs/architecture.md): no import circles, no private name across modules.

Every import of a package module counts, at module level or inside a function (an import inside a
function hides a circle, it does not break it). A module imported by name (``from drsc_rt import
_kernels``) is a module, not a private name; ``from X import _name`` of anything else is refused.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("drsc_rt", "plant", "hil")


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _imports(path: Path, name: str, modules: dict[str, Path]) -> tuple[set[str], list[str]]:
    """The package modules ``path`` imports, and the private names it takes from another module."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found, private = set(), []
    aliases = {}  # a local name bound to a package module -> that module
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name in modules}
            aliases.update({a.asname: a.name for a in node.names if a.asname and a.name in modules})
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else [])
                )
            if base.split(".")[0] not in PACKAGES:
                continue
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in modules or (ROOT / sub.replace(".", "/")).with_suffix(".c").is_file():  # _bound: a C module
                    found.add(sub)
                    aliases[alias.asname or alias.name] = sub
                else:
                    found.add(base)
                    if alias.name.startswith("_") and not alias.name.startswith("__"):
                        private.append(f"{name}: from {base} import {alias.name}")
    for node in ast.walk(tree):  # module._name: a private name of another module, taken by attribute
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases:
            if node.attr.startswith("_") and not node.attr.startswith("__"):
                private.append(f"{name}: {aliases[node.value.id]}.{node.attr}")
    found.discard(name)
    return found, private


def test_no_import_circles_and_no_private_names_across_modules():
    modules = _modules()
    graph, private = {}, []
    for name, path in modules.items():
        graph[name], p = _imports(path, name, modules)
        private += p
    assert private == []
    # Tarjan's strongly connected components: a component of two or more modules is a circle
    index, low, stack, on, circles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert circles == []
    assert {"drsc_rt.runs", "drsc_rt.output.files", "hil.cli"} <= set(graph)  # the walk saw the package
