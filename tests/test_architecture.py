"""The shape of the code (docs/architecture.md): no import circles among the extension's modules,
counting imports inside functions too (a lazy import is still a dependency), and the numpy-only
core imports nothing from the Blender side. Read from the source with ``ast``; nothing is imported."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("addon", "operators")


def modules():
    """{dotted name: path} of every module of the extension's packages."""
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def import_graph():
    """{module: modules it imports with relative imports} (a name imported from a package is the
    package unless it is one of its submodules)."""
    mods = modules()
    graph = {name: set() for name in mods}
    for name, path in mods.items():
        package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not (isinstance(node, ast.ImportFrom) and node.level):
                continue
            base = package[:len(package) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                hit = sub if sub in mods else target
                if hit in mods and hit != name:
                    graph[name].add(hit)
    return graph


def cycles(graph):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_circles():
    graph = import_graph()
    assert len(graph) > 50
    assert cycles(graph) == []


def test_the_core_imports_only_the_core():
    graph = import_graph()
    outside = {(m, t) for m, targets in graph.items() if m.startswith("addon.core")
               for t in targets if not t.startswith("addon.core")}
    assert outside == set()


LAYERS = (  # each layer may import its own and the ones before it, nothing after
    ("addon.core",),
    ("addon.gpu_backend", "addon.blender"),
    ("addon.pipeline",),
    ("addon.commands",),
    ("addon.ui",),
    ("operators", "addon"),
)


def layer_of(module):
    for rank, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return rank
    raise AssertionError(f"{module} is in no layer")


def test_no_module_imports_from_a_layer_above_it():
    """core → gpu_backend and blender → pipeline → commands → ui → operators (the one path reads
    top-down: docs/architecture.md)."""
    graph = import_graph()
    upward = sorted((m, t) for m, targets in graph.items() for t in targets if layer_of(t) > layer_of(m))
    assert upward == []
