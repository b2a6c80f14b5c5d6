"""No import circles among the project's modules: the import graph, read from every module's AST.

Every import statement counts, also those inside functions (a deferred import hides a circle, it
does not remove it). ``import a.b`` is an edge to module ``a.b``; ``from a.b import c`` an edge to
``a.b.c`` when that is a module, else to ``a.b``; relative imports are resolved against the
importing module's package. Only edges between the project's own modules are kept.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("canopycorr", "recorder", "replay", "blueprints")

#: No circle is known: the tree stage the engine and its workers share lives in replay.tree_stage.
KNOWN_CIRCLES: list[frozenset[str]] = []

Graph = dict[str, set[str]]


def module_files(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """Dotted module name -> file, for every ``.py`` below the packages (``__init__`` is the package)."""
    out: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _targets(node: ast.Import | ast.ImportFrom, module: str, is_package: bool, known: set[str]) -> set[str]:
    if isinstance(node, ast.Import):
        return {alias.name for alias in node.names}
    if node.level:
        base = module.split(".") if is_package else module.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        source = ".".join(base + ([node.module] if node.module else []))
    else:
        source = node.module or ""
    found = set()
    for alias in node.names:
        sub = f"{source}.{alias.name}"
        found.add(sub if sub in known else source)
    return found


def import_graph(root: Path, packages: Iterable[str]) -> Graph:
    """module -> the project modules it imports, anywhere in its file."""
    files = module_files(root, packages)
    known = set(files)
    graph: Graph = {name: set() for name in files}
    for name, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, ast.Import | ast.ImportFrom):
                targets = _targets(node, name, is_package, known)
                graph[name] |= {t for t in targets if t in known and t != name}
    return graph


def circles(graph: Graph) -> list[frozenset[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[frozenset[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = set()
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.add(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(frozenset(component))
    return found


def test_the_project_has_no_import_circle_but_the_known_one() -> None:
    graph = import_graph(ROOT, PACKAGES)
    assert len(graph) > 50, sorted(graph)  # the walk found the modules
    new = [sorted(c) for c in circles(graph) if c not in KNOWN_CIRCLES]
    assert not new, f"import circles: {new}"


def test_the_method_library_does_not_import_scipy_signal() -> None:
    """scipy.signal costs over a second of import, paid by every process that finds trees."""
    heavy = {"scipy.signal"}
    wrong = []
    for name, path in module_files(ROOT, ["canopycorr"]).items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                mods = {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                mods = {node.module} | {f"{node.module}.{a.name}" for a in node.names}
            else:
                continue
            wrong += [f"{name}: {m}" for m in mods if any(m == h or m.startswith(h + ".") for h in heavy)]
    assert not wrong, wrong


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")


def test_circles_are_found_through_function_imports_from_imports_and_relative_ones(tmp_path: Path) -> None:
    _write(
        tmp_path,
        {
            "pkg/__init__.py": "",
            "pkg/a.py": "import os\nfrom pkg import b\n",
            "pkg/b.py": "def f():\n    from pkg.sub.c import thing\n",
            "pkg/sub/__init__.py": "",
            "pkg/sub/c.py": "from .. import a\nthing = 1\n",
            "pkg/d.py": "from pkg.sub import c\nimport pkg.e\n",
            "pkg/e.py": "from . import d\n",
            "pkg/f.py": "from pkg.sub.c import thing\n",
        },
    )
    graph = import_graph(tmp_path, ["pkg"])
    assert graph["pkg.a"] == {"pkg.b"}  # os is not the project's
    assert graph["pkg.b"] == {"pkg.sub.c"}  # inside a function; thing is a name, not a module
    assert graph["pkg.sub.c"] == {"pkg.a"}  # relative, two levels
    assert graph["pkg.d"] == {"pkg.sub.c", "pkg.e"}
    assert graph["pkg.e"] == {"pkg.d"}
    assert sorted(sorted(c) for c in circles(graph)) == [
        ["pkg.a", "pkg.b", "pkg.sub.c"],
        ["pkg.d", "pkg.e"],
    ]
