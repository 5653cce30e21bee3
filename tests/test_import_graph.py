"""The import graph of xraypack/ and sim/, read from the sources with ``ast`` (nothing imported).

No import cycles (imports inside functions count too); no module imports
another module's private name (a leading underscore); the simulator takes
from xraypack only the rod table and its error type.
"""

import ast

import pytest

from conftest import ROOT

PACKAGES = ("xraypack", "sim")
#: What the simulator may import from xraypack.
SIM_MAY_IMPORT = {"xraypack.rodtable", "xraypack.errors"}


def modules():
    """``{module name: path}`` of every source file of the packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def imports(name, path, known):
    """``[(imported module, [names taken from it])]`` of one module, relative imports resolved."""
    is_pkg = path.name == "__init__.py"
    here = name.split(".") if is_pkg else name.split(".")[:-1]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = here[:len(here) - node.level + 1] if node.level else []
            mod = ".".join(base + (node.module.split(".") if node.module else []))
            for a in node.names:
                sub = f"{mod}.{a.name}"
                # ``from pkg import submodule`` imports the submodule; else a name of `mod`
                found.append((sub, []) if sub in known else (mod, [a.name]))
    return [(m, names) for m, names in found if m.split(".")[0] in PACKAGES]


@pytest.fixture(scope="module")
def graph():
    known = modules()
    return {name: imports(name, path, known) for name, path in known.items()}, known


def cycles(edges):
    """Every strongly connected component of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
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
            if len(comp) > 1 or v in edges.get(v, ()):
                out.append(sorted(comp))

    for v in edges:
        if v not in index:
            visit(v)
    return out


def test_the_reader_resolves_relative_imports(graph):
    g, known = graph
    assert ("xraypack.segment.pipeline", ["segment_volume"]) in g["xraypack.segment"]
    assert any(m == "xraypack.rodtable" for m, _ in g["sim.protocol"])
    assert len(known) > 50


def test_tarjan_finds_a_planted_cycle():
    assert cycles({"a": ["b"], "b": ["c"], "c": ["a"], "d": ["a"]}) == [["a", "b", "c"]]
    assert cycles({"a": ["b"], "b": []}) == []


def test_no_import_cycles(graph):
    g, known = graph
    edges = {name: sorted({m for m, _ in deps if m in known and m != name}) for name, deps in g.items()}
    assert cycles(edges) == []


def test_no_private_names_across_modules(graph):
    g, _ = graph
    bad = [f"{name} imports {mod}.{n}" for name, deps in g.items() for mod, names in deps
           for n in names if n.startswith("_") and not n.startswith("__") and mod != name]
    assert bad == []


def test_the_simulator_imports_only_the_rod_table_from_xraypack(graph):
    g, _ = graph
    used = {m for name, deps in g.items() if name.split(".")[0] == "sim" for m, _ in deps
            if m.split(".")[0] == "xraypack"}
    assert used and used <= SIM_MAY_IMPORT
