"""The package layout: imports go one way (no circle), the public API is importable from the top."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "morphlib"


def module_imports():
    """{module: set of morphlib modules it imports}, function-local imports included."""
    def name_of(path):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)

    modules = {name_of(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for module, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for alias in node.names:
                    full = f"{node.module}.{alias.name}"
                    deps.add(full if full in modules else node.module)
            elif isinstance(node, ast.Import):
                deps.update(alias.name for alias in node.names)
        graph[module] = {d for d in deps if d in modules and d != module}
    return graph


def cycles(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_imports_itself_back():
    graph = module_imports()
    assert len(graph) > 60 and "morphlib.online.morph" in graph["morphlib.foreign.morph"]
    assert cycles(graph) == []


def test_every_subpackage_says_what_lives_there():
    for init in PACKAGE.rglob("__init__.py"):
        assert ast.get_docstring(ast.parse(init.read_text())), f"{init} has no docstring"


@pytest.mark.parametrize("name", ["load_database", "prepare", "morph", "morph_foreign", "PreparedSpaces",
                                  "MorphResult", "MorphlibError", "DatabaseError", "MeshFormatError"])
def test_the_public_api_is_importable_from_the_package(name):
    import importlib

    import morphlib

    home = importlib.import_module(morphlib._PUBLIC.get(name, "morphlib.errors"))
    assert name in morphlib.__all__ and getattr(morphlib, name) is getattr(home, name)
    with pytest.raises(AttributeError):
        morphlib.no_such_name  # noqa: B018
