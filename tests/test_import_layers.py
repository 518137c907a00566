"""The packages form layers: no import cycle between modules, nor between the subpackages of ``mvpose``.

Every import statement of every module of ``mvpose`` and ``cli`` counts, wherever it stands: at the top,
inside a function (a lazy import), or under ``if TYPE_CHECKING:``.  A lazy import hides a cycle from the
interpreter but not from the reader, so it is a dependency all the same.  The graph is built from the
source with :mod:`ast`; nothing is imported.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mvpose", "cli")
#: Installed names of the packages (pyproject's ``package-dir``): the commands import each other as ``mvpose_cli``.
ALIASES = {"mvpose_cli": "cli"}


def _modules() -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package ``__init__``)."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            out[".".join(parts)] = (path, is_package)
    return out


def _resolve(name: str, modules) -> str | None:
    """The module a dotted name lives in: the longest prefix that is one of ours (None: a third-party name)."""
    head, dot, rest = name.partition(".")
    name = ALIASES.get(head, head) + dot + rest
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, path: Path, is_package: bool, modules) -> set[str]:
    """Our modules that ``module`` imports anywhere in its source (``from a import b``: ``a.b`` if a module)."""
    deps = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module if is_package else module.rpartition(".")[0]
                for _ in range(node.level - 1):
                    base = base.rpartition(".")[0]
                source = f"{base}.{node.module}" if node.module else base
            else:
                source = node.module
            targets = [f"{source}.{a.name}" for a in node.names]
        else:
            continue
        deps.update(t for t in (_resolve(name, modules) for name in targets) if t is not None)
    deps.discard(module)
    return deps


def import_graph() -> dict[str, set[str]]:
    modules = _modules()
    return {m: _imports(m, path, is_pkg, modules) for m, (path, is_pkg) in modules.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node (Tarjan), each sorted; self-loops ignored."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]  # iterative: no recursion limit on deep chains
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def _describe(component: list[str], graph: dict[str, set[str]]) -> str:
    members = set(component)
    lines = [f"{m} -> {', '.join(sorted(graph[m] & members))}" for m in component]
    return "\n  ".join(lines)


def package_graph(graph: dict[str, set[str]]) -> dict[str, set[str]]:
    """The same edges between the subpackages of ``mvpose`` (``mvpose.estimate``, ``mvpose.models``, ...)."""

    def layer(module: str) -> str | None:
        parts = module.split(".")
        return ".".join(parts[:2]) if parts[0] == "mvpose" and len(parts) > 2 else None

    out: dict[str, set[str]] = {}
    for module, deps in graph.items():
        a = layer(module)
        if a is None:
            continue
        out.setdefault(a, set())
        for dep in deps:
            b = layer(dep)
            if b is not None and b != a:
                out[a].add(b)
    return out


def test_the_graph_sees_lazy_and_type_checking_imports():
    graph = import_graph()
    assert len(graph) > 100
    # a top-level import, one inside a function, and one under TYPE_CHECKING
    assert "mvpose.estimate.padded_contours" in graph["mvpose.estimate.hierarchical_matching"]
    assert "mvpose.models.matching_likelihoods" in graph["mvpose.estimate.hierarchical_matching"]
    assert "mvpose.library.exemplar_tree" in graph["mvpose.estimate.hierarchical_matching"]
    assert "mvpose.models.trained_models" in graph["mvpose.estimate.single_frame"]
    # the commands import each other under their installed name
    assert "cli.errors" in graph["cli.estimate_command"]


def test_cycle_finder_on_a_known_graph():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e", "d"}, "f": {"g"}, "g": {"f"}}
    assert sorted(cycles(graph)) == [["a", "b", "c"], ["f", "g"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


@pytest.mark.parametrize("level", ["modules", "packages"])
def test_no_import_cycle(level):
    graph = import_graph()
    if level == "packages":
        graph = package_graph(graph)
    found = cycles(graph)
    assert not found, f"import cycles between {level} (lazy imports included):\n  " + "\n  ".join(
        _describe(c, graph) for c in found
    )
