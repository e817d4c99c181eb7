"""The package layering of ``repro/``, checked on package paths.

The sub-packages form layers, lowest first; a module may import (at import time or deferred into a function) only
its own package or a lower one, so that no import runs back up and there are no cycles between packages; and no
modules import each other round a circle, not even deferred or for annotations only, so that every module can be
read, tested and moved after the ones it builds on. The
numerical core additionally imports nothing but numpy, scipy and the standard library. Checked statically on the
import statements of every module's source (found by file path, never executed) and, for the core, dynamically in a
fresh interpreter. Imports under ``if TYPE_CHECKING:`` are annotations only and never run, so they are exempt.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import repro

ROOT = Path(repro.__file__).resolve().parent
#: the layers, lowest first: errors (the exception types everyone raises), the numerical core, the QP solver backends,
#: the closed loop, files, motion-capture replay, plotting (drawing from data handed in), experiments and paper
#: checks, flying real vehicles, benchmarks, and the command line on top
LAYERS = ("errors", "core", "solvers", "sim", "io", "replays", "plotting", "experiments", "fly", "benchmarks", "cli")
#: numba compiles the core's hot loops (repro.core.*_kernel modules): pure numerics,
#: no I/O, kernels kept in Python source
THIRD_PARTY_IN_CORE = {"numpy", "scipy", "numba"}
#: deferred imports that run up a layer or leave the core's third-party set, each with its reason; any other fails
DEFERRED_ALLOWED = {
    ("repro.core.statespace", "control"): "the optional python-control cross-check of check(statespace=True)",
}
SOLVER_PACKAGES = {"osqp", "daqp", "clarabel"}
#: modules outside plotting/ that still import matplotlib; the list may only shrink (it is empty: every figure is
#: drawn in plotting/)
MATPLOTLIB_OUTSIDE_PLOTTING: set[str] = set()


def _modules() -> dict[str, Path]:
    """Every module of the package by dotted name (``repro.core.dynamics`` -> its file)."""
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(("repro", *parts))] = path
    return out


MODULES = _modules()
CORE = sorted(m for m in MODULES if m.startswith("repro.core"))


def _layer(module: str) -> str | None:
    """The layer of a repro module (``repro.core.qp`` -> ``core``), None for the package root."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def _imports(module: str) -> list[tuple[str, bool]]:
    return _imports_in(MODULES[module].read_text(encoding="utf-8"))


def _imports_in(text: str, *, annotations: bool = False) -> list[tuple[str, bool]]:
    """``(imported module, deferred)`` for every import statement that can run; ``from repro import x`` names repro.x.

    Imports under a top-level ``if TYPE_CHECKING:`` are left out (they are annotations for type checkers only)
    unless ``annotations``.
    """
    tree = ast.parse(text)
    top = set(map(id, tree.body))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "repro":
                names = [f"repro.{a.name}" for a in node.names]
            else:
                names = [node.module]
        else:
            continue
        if not annotations and _in_type_checking(tree, node):
            continue
        deferred = id(node) not in top
        found += [(name, deferred) for name in names]
    return found


def _in_type_checking(tree: ast.Module, node: ast.AST) -> bool:
    """True for imports under a top-level ``if TYPE_CHECKING:`` (never executed at run time)."""
    for stmt in tree.body:
        if isinstance(stmt, ast.If) and "TYPE_CHECKING" in ast.unparse(stmt.test):
            if any(n is node for n in ast.walk(stmt)):
                return True
    return False


def _allowed_in_core(name: str) -> bool:
    root = name.split(".")[0]
    if root == "repro":
        return name == "repro" or name == "repro.errors" or name.startswith("repro.core")
    return root in THIRD_PARTY_IN_CORE or root in sys.stdlib_module_names or root == "__future__"


def _repro_names(module: str):
    return [(name, deferred) for name, deferred in _imports(module) if name.split(".")[0] == "repro"]


def test_every_module_belongs_to_a_layer():
    stray = [m for m in MODULES if m != "repro" and _layer(m) not in LAYERS]
    assert stray == [], f"modules outside the layers {LAYERS}: {stray}"


@pytest.mark.parametrize("module", [m for m in MODULES if m != "repro"])
def test_imports_go_only_to_the_same_or_a_lower_layer(module):
    mine = LAYERS.index(_layer(module))
    up = [name for name, _ in _repro_names(module)
          if _layer(name) is not None and _layer(name) in LAYERS and LAYERS.index(_layer(name)) > mine]
    assert up == [], f"{module} ({_layer(module)}) imports a higher layer: {up}"


@pytest.mark.parametrize("module", CORE)
def test_core_module_imports_only_numerics_and_core(module):
    bad = [name for name, deferred in _imports(module) if not _allowed_in_core(name)
           and not (deferred and (module, name.split(".")[0]) in DEFERRED_ALLOWED)]
    assert bad == [], f"{module} imports {bad}"


@pytest.mark.parametrize("module", CORE)
def test_core_does_not_import_io_even_for_annotations(module):
    # the scenario dataclasses are declared in the core (repro.core.scenario), so no core module needs repro.io,
    # not even under TYPE_CHECKING
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    found = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
             and n.module.split(".")[:2] == ["repro", "io"]]
    found += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
              if a.name.split(".")[:2] == ["repro", "io"]]
    assert found == [], f"{module} imports {found}"


def test_only_the_solver_backends_import_a_qp_solver():
    found = [(m, name) for m in MODULES for name, _ in _imports(m)
             if name.split(".")[0] in SOLVER_PACKAGES and _layer(m) != "solvers"]
    assert found == []


def test_matplotlib_only_in_plotting():
    found = {m for m in MODULES for name, _ in _imports(m)
             if name.split(".")[0] == "matplotlib" and _layer(m) != "plotting"}
    assert found <= MATPLOTLIB_OUTSIDE_PLOTTING, f"new matplotlib imports outside plotting/: {found - MATPLOTLIB_OUTSIDE_PLOTTING}"


def test_the_import_scan_sees_a_forbidden_import():
    # the scanner itself can fail: pandas and plotting at import time, osqp deferred into a function, and a
    # TYPE_CHECKING import that must not count
    text = ("from typing import TYPE_CHECKING\nimport numpy as np\nimport pandas as pd\nfrom repro import plotting\n"
            "if TYPE_CHECKING:\n    from repro.io import config\n\ndef f():\n    import osqp\n")
    names = _imports_in(text)
    assert ("pandas", False) in names and ("repro.plotting", False) in names and ("osqp", True) in names
    assert all(not n.startswith("repro.io") for n, _ in names)
    assert not _allowed_in_core("pandas") and not _allowed_in_core("repro.plotting")
    assert _allowed_in_core("numpy") and _allowed_in_core("repro.core.dynamics")
    assert _layer("repro.sim.simulate") == "sim" and LAYERS.index("io") > LAYERS.index("core")


def test_core_is_free_of_io_and_solver_imports_when_run():
    # a fresh interpreter: other tests have long imported matplotlib into this one
    edge = ("matplotlib", "pandas", "osqp", "clarabel", "daqp", "threadpoolctl", "control", "casadi", "tqdm",
            "rotorpy", "repro.io", "repro.solvers", "repro.sim", "repro.plotting")
    code = f"import sys; import {', '.join(CORE)}; print(sorted(m for m in {edge!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_import_repro_alone_loads_no_numerics():
    # the public API is lazy: `import repro` must not pay for numpy, a solver or matplotlib
    code = "import sys, repro; print(sorted(m for m in ('numpy', 'osqp', 'matplotlib', 'pandas') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def import_graph(sources: dict[str, str]) -> dict[str, set[str]]:
    """Module -> the modules of ``sources`` it imports, in any way: at import time, deferred, or for annotations.

    ``from a.b import c`` names the module ``a.b.c`` when there is one, else ``a.b``. A module's own package
    (imported implicitly with it) is not an edge, so a package that re-exports its modules is no circle by itself.
    """
    graph: dict[str, set[str]] = {m: set() for m in sources}
    for module, text in sources.items():
        tree = ast.parse(text)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in sources else node.module
                         for a in node.names]
            else:
                continue
            graph[module] |= {n for n in names if n in sources and n != module}
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles of a module graph: its strongly connected components of more than one module, sorted.

    Tarjan's algorithm, iterative (no recursion limit on deep chains).
    """
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    circles = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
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
                    circles.append(sorted(component))
    return sorted(circles)


def test_the_circle_check_finds_a_circle_and_passes_a_chain():
    # a three-module circle closed by a deferred import, a two-module one closed under TYPE_CHECKING (the form
    # replays/outputs <-> replays/pipeline had), and a chain beside them that is no circle
    sources = {
        "pkg": "",
        "pkg.a": "from pkg import b\n",
        "pkg.b": "import pkg.c\n",
        "pkg.c": "def f():\n    from pkg.a import thing\n",
        "pkg.d": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.e import Result\n",
        "pkg.e": "from pkg.d import summary\n",
        "pkg.f": "from pkg.a import thing\nimport numpy\n",
        "pkg.g": "from pkg import f\n",
    }
    graph = import_graph(sources)
    assert graph["pkg.a"] == {"pkg.b"} and graph["pkg.c"] == {"pkg.a"} and graph["pkg.d"] == {"pkg.e"}
    assert import_circles(graph) == [["pkg.a", "pkg.b", "pkg.c"], ["pkg.d", "pkg.e"]]
    del sources["pkg.c"], sources["pkg.d"]
    assert import_circles(import_graph(sources)) == []


def test_no_module_imports_round_a_circle():
    graph = import_graph({m: path.read_text(encoding="utf-8") for m, path in MODULES.items()})
    assert import_circles(graph) == [], "modules that import each other round a circle (move the shared piece "\
        "to a module both can import)"
