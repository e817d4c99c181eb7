"""The numerical core stays importable without plotting, tables or a QP solver (STYLE §3.1)."""

import subprocess
import sys

CORE = ("repro.dynamics", "repro.flatness", "repro.ellipsoid", "repro.topology", "repro.reference", "repro.theory",
        "repro.qp", "repro.rti", "repro.agent", "repro.faults", "repro.simulate", "repro.metrics", "repro.analysis")
EDGE_ONLY = ("matplotlib", "pandas", "osqp", "clarabel")


def test_core_is_free_of_io_and_solver_imports():
    # a fresh interpreter: other tests have long imported matplotlib into this one
    code = (f"import sys; import {', '.join(CORE)};"
            f"print(sorted(m for m in {EDGE_ONLY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_solver_is_reached_only_through_the_backend_factory():
    # rti never names a solver: the backend is passed in (so the same controller runs OSQP or IPOPT)
    import inspect

    import repro.rti

    src = inspect.getsource(repro.rti)
    assert "import osqp" not in src and "import clarabel" not in src
