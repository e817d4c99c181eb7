"""The numerical core imports only numpy, scipy, the standard library and other core modules.

Checked two ways: statically, on the import statements of each core module's source (found by
module path through ``importlib.util.find_spec``, never executed), and dynamically, in a fresh
interpreter that imports the whole core and then lists which edge packages got loaded.
"""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

CORE = ("repro.dynamics", "repro.flatness", "repro.ellipsoid", "repro.topology", "repro.reference", "repro.theory",
        "repro.qp", "repro.condense", "repro.sqp", "repro.rti", "repro.agent", "repro.faults", "repro.plant",
        "repro.simulate", "repro.metrics", "repro.analysis", "repro.preflight", "repro.verdict", "repro.wind",
        "repro.attitude", "repro.identification")
#: repro modules the core may use besides itself: the exception types, the validated scenario dataclasses
#: (config reads TOML with the standard library only, checking its input files with repro.paths, which is
#: standard library only too) and the solver-independent status enum
CORE_MAY_USE = {"repro", "repro.errors", "repro.config", "repro.paths", "repro.solvers", "repro.solvers.status"}
THIRD_PARTY_ALLOWED = {"numpy", "scipy"}
EDGE_ONLY = ("matplotlib", "pandas", "osqp", "clarabel", "daqp", "threadpoolctl", "control", "casadi", "tqdm", "rotorpy")
#: deferred imports inside a function, each with its reason; any other one fails the test
DEFERRED_ALLOWED = {
    ("repro.simulate", "repro.solvers"): "the default backend factory of simulate() (it picks s.solver.backend), "
                                         "loaded when used",
    ("repro.theory", "control"): "the optional python-control cross-check of check(statespace=True)",
    ("repro.simulate", "repro.rotorpy_plant"): "the optional third-party plant ([vehicle] extra), built only when "
                                               "plant.kind = 'rotorpy'",
}


def _source(module: str) -> str:
    spec = importlib.util.find_spec(module)
    assert spec is not None and spec.origin is not None, module
    return Path(spec.origin).read_text(encoding="utf-8")


def _imports(module: str) -> list[tuple[str, bool]]:
    return _imports_in(_source(module))


def _imports_in(text: str) -> list[tuple[str, bool]]:
    """``(imported module, deferred)`` for every import statement; ``from repro import x`` names repro.x."""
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
        deferred = id(node) not in top and not _in_type_checking(tree, node)
        found += [(name, deferred) for name in names]
    return found


def _in_type_checking(tree: ast.Module, node: ast.AST) -> bool:
    """True for imports under a top-level ``if TYPE_CHECKING:`` (never executed at run time)."""
    for stmt in tree.body:
        if isinstance(stmt, ast.If) and "TYPE_CHECKING" in ast.unparse(stmt.test):
            if any(n is node for n in ast.walk(stmt)):
                return True
    return False


def _allowed_at_import(name: str) -> bool:
    root = name.split(".")[0]
    if root == "repro":
        return name in CORE or name in CORE_MAY_USE
    return root in THIRD_PARTY_ALLOWED or root in sys.stdlib_module_names or root == "__future__"


@pytest.mark.parametrize("module", CORE)
def test_core_module_imports_only_numerics_and_core(module):
    bad = [name for name, deferred in _imports(module) if not deferred and not _allowed_at_import(name)]
    assert bad == [], f"{module} imports {bad} at import time"


@pytest.mark.parametrize("module", CORE)
def test_deferred_imports_of_the_core_are_the_listed_ones(module):
    deferred = {name for name, d in _imports(module) if d and not _allowed_at_import(name)}
    assert deferred <= {dep for mod, dep in DEFERRED_ALLOWED if mod == module}


def test_the_modules_the_core_may_use_import_nothing_outside_it():
    # config, errors and solvers.status are imported by the core, so they obey the same rule
    for module in sorted(CORE_MAY_USE - {"repro"}):
        bad = [name for name, deferred in _imports(module) if not deferred and not _allowed_at_import(name)]
        assert bad == [], f"{module} imports {bad}"


def test_the_import_scan_sees_a_forbidden_import():
    # the scanner itself can fail: pandas and plotting at import time, osqp deferred into a function
    text = "import numpy as np\nimport pandas as pd\nfrom repro import plotting\n\ndef f():\n    import osqp\n"
    names = _imports_in(text)
    assert ("pandas", False) in names and ("repro.plotting", False) in names and ("osqp", True) in names
    assert not _allowed_at_import("pandas") and not _allowed_at_import("repro.plotting")
    assert _allowed_at_import("numpy") and _allowed_at_import("repro.dynamics")


def test_core_is_free_of_io_and_solver_imports_when_run():
    # a fresh interpreter: other tests have long imported matplotlib into this one
    code = (f"import sys; import {', '.join(CORE)};"
            f"print(sorted(m for m in {EDGE_ONLY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_import_repro_alone_loads_no_numerics():
    # the public API is lazy: `import repro` must not pay for numpy, a solver or matplotlib
    code = "import sys, repro; print(sorted(m for m in ('numpy', 'osqp', 'matplotlib', 'pandas') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
