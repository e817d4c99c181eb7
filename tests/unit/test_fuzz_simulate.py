"""Bounded fuzz test: mutated scenario configs through ``repro simulate`` in-process (``repro.cli.main``).

Each example overrides one to three config keys of the short hexagon with a value of any type and size
(NaN, inf, 1e308, 1e-300, 2**63 - 1, negative, strings, booleans, lists of wrong length or depth) and flies
three control steps with ``--strict``. Every case must end in exactly one of

- exit 0: the run is saved, every array is finite and the verdict is safe (in the box, no collision);
- exit 2: bad input refused with exactly one stderr line and no traceback, nothing written;
- exit 3 / 4 (unsafe / failed verdict): exactly one stderr line, and the run is saved with its verdict
  (4: aborted or every QP failed, as the summary says).

An exception escaping ``main`` fails the test. Bounded to about 30 s: 120 examples of 3 steps each.
"""

import contextlib
import dataclasses
import io
import json
import math
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from repro.cli import main
from repro.core import scenario as scenario_types
from repro.core.verdict import BOX_TOL_M, verdict
from repro.io import config

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "configs" / "hexagon_short.toml"
STEPS = ["--set", "sim.duration=0.15", "--set", "scenario.snapshot_times=[]", "--no-progress", "--strict"]

SECTIONS = {"model": scenario_types.ModelConfig, "law": scenario_types.LawConfig, "nmpc": scenario_types.NMPCConfig,
            "solver": scenario_types.SolverConfig, "sim": scenario_types.SimConfig, "faults": scenario_types.FaultConfig,
            "scenario": scenario_types.ScenarioInfo}
KEYS = sorted(f"{name}.{f.name}" for name, cls in SECTIONS.items() for f in dataclasses.fields(cls)
              if f.name not in ("name", "description")) + ["nmpc.no_such_key", "phases", "extends"]


def toml_value(v) -> str:
    """A Python value as a TOML value (the text a user would type after --set KEY=)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


numbers = st.one_of(
    st.sampled_from([0, 1, -1, 2**63 - 1, -(2**63), 0.0, -0.0, 1e308, -1e308, 1e-300, math.nan, math.inf,
                     -math.inf, 0.05, 1e6, 3000]),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
)
scalars = st.one_of(numbers, st.booleans(), st.sampled_from(["", "rk4", "all", "x" * 300, "nan"]))
values = st.one_of(
    scalars,
    st.lists(numbers, max_size=12),
    st.lists(st.lists(numbers, min_size=3, max_size=3), max_size=9),
    st.lists(st.lists(numbers, max_size=4), max_size=3),
)
BASE = config.load_scenario(SHORT).to_dict()
FACTORS = [0.0, 0.5, 0.9, 1.1, 2.0, 10.0, 1e3, -1.0, 1e300, 1e-300]


def scaled(value, factor):
    """The hexagon's own value scaled (ints stay ints): near-plausible inputs that reach the closed loop."""
    if isinstance(value, list):
        return [scaled(v, factor) for v in value]
    if isinstance(value, bool) or not isinstance(value, int | float):
        return value
    return type(value)(value * factor) if isinstance(value, float) else int(round(value * factor))


@st.composite
def near_default(draw):
    key = draw(st.sampled_from([k for k in KEYS if k.count(".") == 1 and k.split(".")[1]
                                in BASE.get(k.split(".")[0], {})]))
    section, name = key.split(".")
    return key, scaled(BASE[section][name], draw(st.sampled_from(FACTORS)))


mutations = st.lists(st.one_of(st.tuples(st.sampled_from(KEYS), values), near_default()), min_size=1, max_size=3)


def few_steps(muts) -> bool:
    """At most 20 control steps when sim.duration and nmpc.h stay numbers (the bound of this test's time)."""
    last = {"sim.duration": 0.15, "nmpc.h": 0.05} | {k: v for k, v in muts if k in ("sim.duration", "nmpc.h")}
    d, h = last["sim.duration"], last["nmpc.h"]
    numeric = all(isinstance(x, int | float) and not isinstance(x, bool) for x in (d, h))
    return not numeric or not (h > 0 and d / h > 20)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(muts=mutations)
def test_mutated_configs_end_in_success_or_one_line(muts):
    assume(few_steps(muts))
    argv = [a for key, v in muts for a in ("--set", f"{key}={toml_value(v)}")]
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = Path(tmp) / "run"
        err, out = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            code = main(["simulate", str(SHORT), "--out", str(out_dir), *STEPS, *argv])
        err = err.getvalue()
        assert "Traceback" not in err
        if code == 2:
            assert err.count("\n") == 1 and err.startswith("repro simulate: error: "), err
            assert not out_dir.exists()
            return
        assert code in (0, 3, 4), (code, err)
        meta = json.loads((out_dir / "meta.json").read_text())
        v = verdict(meta["summary"])
        with np.load(out_dir / "run.npz", allow_pickle=False) as z:
            finite = all(np.all(np.isfinite(z[k])) for k in ("x", "u", "z", "z_v", "u_f"))
        assert finite  # an aborted run keeps only the finite steps before the blow-up
        if code == 0:
            assert err == "" and v.label == "safe" and meta["summary"]["box_violation_m"] <= BOX_TOL_M
        else:
            assert err.count("\n") == 1 and v.label == ("UNSAFE" if code == 3 else "FAILED"), err
