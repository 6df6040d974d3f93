"""The layout's rules, checked statically (docs/architecture.md draws them).

Every import statement in the project's packages, at module level or inside a
function, is an edge. Two rules:

- floors: a package imports only packages on floors below its own (siblings
  on one floor do not import each other);
- no cycle between modules.

A parent package's ``__init__`` importing its own submodules is the usual
re-export and is not an edge back from the submodules to it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[1]

#: floor of each top-level package: data flows upwards, imports point downwards
FLOORS = {
    "snn_graph": 0,
    "backends": 1, "events": 1, "nir_io": 1, "pynn_io": 1,
    "pinball_model": 2, "sim": 2,
    "closed_loop": 3,
    "experiments": 4,
    "snn_compile": 5,
}


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules(root: Path = ROOT) -> dict[str, Path]:
    return {module_name(p, root): p for pkg in FLOORS for p in (root / pkg).rglob("*.py")}


def imports_of(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Project modules that ``name`` (at ``path``) imports, resolved to the deepest module named."""
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in modules]
            # "from pkg import sub" imports the submodule; names that are not modules come from pkg itself
            targets = subs if len(subs) == len(node.names) else subs + [mod]
        else:
            continue
        for t in targets:
            while t and t not in modules:  # "import a.b.c" of a name inside a module: the module
                t = t.rpartition(".")[0]
            if t and t != name:
                out.add(t)
    return out


def import_graph(root: Path = ROOT) -> nx.DiGraph:
    modules = project_modules(root)
    g = nx.DiGraph()
    g.add_nodes_from(modules)
    for name, path in modules.items():
        for dep in imports_of(name, path, modules):
            if name.startswith(dep + "."):  # a submodule importing its parent package's re-exports
                continue
            g.add_edge(name, dep)
    return g


def floor_violations(g: nx.DiGraph) -> list[str]:
    bad = []
    for a, b in g.edges:
        pa, pb = a.split(".")[0], b.split(".")[0]
        if pa != pb and FLOORS[pb] >= FLOORS[pa]:
            bad.append(f"{a} (floor {FLOORS[pa]}) imports {b} (floor {FLOORS[pb]})")
    return bad


def test_every_package_has_a_floor_and_a_docstring():
    for pkg in FLOORS:
        init = ROOT / pkg / "__init__.py"
        assert init.exists(), pkg
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc and "import" in doc.lower(), f"{pkg}/__init__.py must say what it may import"
    top = {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()}
    assert top <= set(FLOORS), f"packages without a floor: {top - set(FLOORS)}"


def test_every_package_is_installed():
    """pyproject.toml lists every package, so the console scripts find them outside the source tree."""
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {module_name(p.parent) for pkg in FLOORS for p in (ROOT / pkg).rglob("__init__.py")}
    assert listed == found


def test_packages_import_only_floors_below():
    assert floor_violations(import_graph()) == []


def test_no_import_cycle_between_modules():
    cycles = list(nx.simple_cycles(import_graph()))
    assert cycles == [], "import cycles: " + "; ".join(" -> ".join(c + [c[0]]) for c in cycles[:5])


def test_the_loop_never_compiles_a_program():
    g = import_graph()
    assert not any(d == "backends" or d.startswith("backends.") for m in g if m.startswith("closed_loop")
                   for d in g.successors(m))


@pytest.mark.parametrize("code, fails", [
    ({"snn_graph/__init__.py": "", "snn_graph/a.py": "from events import x\n",
      "events/__init__.py": "import snn_graph\n"}, "floor"),
    ({"sim/__init__.py": "", "sim/a.py": "from . import b\n", "sim/b.py": "def f():\n    from sim.a import g\n"},
     "cycle"),
    ({"sim/__init__.py": "", "pinball_model/__init__.py": "", "pinball_model/a.py": "import sim.x\n",
      "sim/x.py": ""}, "floor"),
    ({"sim/__init__.py": "from .a import f\n", "sim/a.py": "from . import b\n", "sim/b.py": "x = 1\n"}, None),
])
def test_the_checks_catch_what_they_guard(tmp_path, code, fails):
    for rel, text in code.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    g = import_graph(tmp_path)
    assert bool(floor_violations(g)) == (fails == "floor")
    assert bool(list(nx.simple_cycles(g))) == (fails == "cycle")


def test_every_cache_lives_in_the_project(monkeypatch, tmp_path):
    """A moved module must not move its cache out of the project (the characterisation cache once did)."""
    from backends.brian2.program import cache_root
    from backends.spinnaker.virtual import cache_dir as spinnaker_cache
    from experiments.line_runs import cache_dir as characterisation_cache

    from snn_graph.cache import cache_dir

    for var in ("SNN_COMPILE_CACHE", "SNN_COMPILE_BUILD_CACHE", "SNN_PINBALL_CACHE"):
        monkeypatch.delenv(var, raising=False)
    assert cache_root() == ROOT / ".cache" / "brian2"
    assert spinnaker_cache() == ROOT / ".cache" / "spinnaker"
    assert cache_dir("characterisation") == ROOT / ".cache" / "characterisation"
    # results move with SNN_COMPILE_CACHE (the test suite's temporary folder), compiled code stays
    monkeypatch.setenv("SNN_COMPILE_CACHE", str(tmp_path / "results"))
    assert characterisation_cache() == tmp_path / "results" / "characterisation"
    assert spinnaker_cache() == tmp_path / "results" / "spinnaker"
    assert cache_root() == ROOT / ".cache" / "brian2"
    monkeypatch.setenv("SNN_COMPILE_BUILD_CACHE", "/tmp/elsewhere")
    assert cache_root() == Path("/tmp/elsewhere/brian2")
