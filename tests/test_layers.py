"""Layers point one way: the kernels and io never import analysis (issue: a house to live in)."""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "ase_fluidbed"


def _imports(path):
    """Modules a file imports (absolute names), including imports inside functions."""
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    pkg = parts[:-1] if path.name != "__init__.py" else parts
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[: len(pkg) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out |= {f"{mod}.{a.name}" for a in node.names}
    return out


def test_io_and_kernels_never_import_analysis():
    lower = [*PKG.glob("io/*.py"), *PKG.glob("hydro/*.py"), *PKG.glob("collisions/*.py"),
             *PKG.glob("geometry/*.py"),
             PKG / "observables.py", PKG / "integrators.py", PKG / "presets.py",
             PKG / "spheres.py", PKG / "units.py"]
    bad = {str(p.relative_to(PKG)): sorted(m for m in _imports(p)
                                           if m.startswith("ase_fluidbed.analysis"))
           for p in lower}
    assert not {k: v for k, v in bad.items() if v}, bad


def test_kernels_never_import_ase():
    # the physics kernels are array-in/array-out: ASE stays in the thin layer
    kernels = [*PKG.glob("hydro/*.py"), *PKG.glob("collisions/*.py"), *PKG.glob("geometry/*.py"),
               PKG / "observables.py", PKG / "integrators.py"]
    bad = {str(p.relative_to(PKG)): sorted(m for m in _imports(p)
                                           if m == "ase" or m.startswith("ase."))
           for p in kernels}
    assert not {k: v for k, v in bad.items() if v}, bad


def _module_name(path):
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _graph():
    files = {_module_name(p): p for p in PKG.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        deps = set()
        for m in _imports(path):
            # "pkg.mod.Name" -> "pkg.mod" when only the module exists
            while m and m not in files and "." in m:
                m = m.rsplit(".", 1)[0]
            if m in files and m != name and not name.startswith(m + "."):
                deps.add(m)       # a submodule importing its own package is not a cycle
        graph[name] = deps
    return graph


def _cycles(graph):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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


def test_no_import_cycles():
    # imports inside function bodies count: a cycle hidden there is still a cycle
    assert _cycles(_graph()) == []


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
