"""The package's layers: no import cycle, and no module imports from a layer above its own.

Every ``import limbctl...`` and ``from limbctl... import`` is read from the source with :mod:`ast`,
the ones inside functions too (a lazy import is still a dependency). :data:`LAYERS` is the
documentation of the layout; README.md's Architecture section repeats it.
"""

import ast
from pathlib import Path

import limbctl

SRC = Path(limbctl.__file__).parent

LAYERS = (
    ("base", ("errors", "numba_util", "mjlib", "interrupts")),
    ("output formats", ("io", "plotting")),
    ("plants", ("plants", "models")),
    ("control", ("control", "stability")),
    ("references", ("reference",)),
    ("records", ("perturbations", "simulation")),
    ("loop", ("loop",)),
    ("studies", ("experiments", "sweep", "metrics")),
    ("live page", ("serve",)),
    ("peers and speed", ("bench", "peers")),
    ("command line", ("cli", "__main__", "")),
)
"""Bottom to top: a layer's name and the top-level modules or packages of ``limbctl`` in it
(``""`` is the package's own ``__init__``, its public API)."""


def modules() -> dict[str, tuple[Path, bool]]:
    """Every module's dotted name -> (its file, whether it is a package's ``__init__``)."""
    out = {}
    for path in sorted(SRC.rglob("*.py")):
        parts = ("limbctl",) + path.relative_to(SRC).with_suffix("").parts
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return out


def imports(mods: dict[str, tuple[Path, bool]]) -> dict[str, set[str]]:
    """Each module -> the limbctl modules it imports (``from limbctl import io`` is ``limbctl.io``)."""

    def known(name: str) -> str:
        while name not in mods:
            name = name.rpartition(".")[0]
        return name

    graph = {}
    for name, (path, is_pkg) in mods.items():
        package = name if is_pkg else name.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                deps.update(known(a.name) for a in node.names if a.name.split(".")[0] == "limbctl")
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                if base.split(".")[0] != "limbctl":
                    continue
                deps.update(known(f"{base}.{a.name}") for a in node.names)
        deps.discard(name)
        graph[name] = deps
    return graph


def layer(name: str) -> int:
    """The index in :data:`LAYERS` of a module's layer, from its top-level name under ``limbctl``."""
    top = name.split(".")[1] if "." in name else ""
    for i, (_, members) in enumerate(LAYERS):
        if top in members:
            return i
    raise AssertionError(f"{name} is in no layer of LAYERS: add it to the table")


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_reader_sees_imports_inside_functions():
    """The parser is not blind: the kinds of import the package uses are all found."""
    mods = modules()
    graph = imports(mods)
    assert "limbctl.cli" in graph["limbctl.__main__"]  # a from-import inside a function (entry)
    assert "limbctl.bench" in graph["limbctl.cli"]  # `from limbctl import bench` inside a function
    assert "limbctl.interrupts" in graph["limbctl.__main__"]  # `from limbctl import <module>` in a function
    # (the package itself imports its public names by string, on first use: top layer, nothing to check)


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles():
    assert cycles(imports(modules())) == []


def test_every_module_is_in_a_layer():
    for name in modules():
        layer(name)


def test_no_module_imports_from_a_layer_above_its_own():
    upward = [f"{m} ({LAYERS[layer(m)][0]}) imports {d} ({LAYERS[layer(d)][0]})"
              for m, deps in sorted(imports(modules()).items()) for d in sorted(deps) if layer(d) > layer(m)]
    assert upward == []
