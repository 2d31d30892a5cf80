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
