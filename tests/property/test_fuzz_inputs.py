"""Bounded fuzzing of the file edges: mutated Vicon exports through ``repro replay`` and mutated
scenario configs through ``repro check``, both in-process via :func:`repro.cli.main`.

Every case must end in one of two ways:

- success (exit 0) with finite results: every number ``repro replay`` wrote is finite or an empty
  (missing) cell, and positions lie within the 10 km the reader accepts;
- exit 2 with exactly one line on stderr and no traceback.

Any other exception escaping ``main`` fails the test (hypothesis shrinks it to a minimal input).
Mutations: truncation, byte flips, inserted bytes, deleted / duplicated lines, numbers replaced by
extreme ones, and re-encoding as Latin-1 or UTF-16. ``derandomize=True`` keeps the examples the
same on every run (reproducible failures, no flaky CI); 150 examples per test take about 11 s
in all on one core (measured with pytest on this module), well inside the 40 s budget.
"""

import contextlib
import io
import json
import math
import re
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from repro import cli

ROOT = Path(__file__).resolve().parents[2]
VICON = sorted((ROOT / "tests" / "data" / "vicon").glob("*.csv"))
CONFIG = ROOT / "configs" / "hexagon_short.toml"
# the seed config with its `extends` made absolute, so that the copy in a temporary folder resolves
SEED_CONFIG = CONFIG.read_bytes().replace(b'extends = "scenarios/', f'extends = "{CONFIG.parent}/scenarios/'.encode())
EXTREMES = ["9223372036854775808", "1e30", "1e308", "-1e308", "1e-300", "nan", "inf", "-0", "", "0x10", "1e",
            "٣", "１"]

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@st.composite
def mutated(draw, original: bytes) -> bytes:
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["truncate", "flip", "insert", "delete_line", "duplicate_line", "number",
                                     "encoding"]))
        if kind == "truncate" and data:
            del data[draw(st.integers(0, len(data) - 1)):]
        elif kind == "flip" and data:
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
        elif kind == "insert":
            i = draw(st.integers(0, len(data)))
            data[i:i] = draw(st.sampled_from([b",", b";", b"\n", b"\r", b"\x00", b"\xff", b'"', b"\t", b"[", b"="]))
        elif kind in ("delete_line", "duplicate_line"):
            lines = bytes(data).split(b"\n")
            k = draw(st.integers(0, len(lines) - 1))
            lines[k:k + 1] = [] if kind == "delete_line" else [lines[k], lines[k]]
            data = bytearray(b"\n".join(lines))
        elif kind == "number":
            numbers = list(re.finditer(rb"\d+(\.\d+)?", bytes(data)))
            if numbers:
                m = numbers[draw(st.integers(0, len(numbers) - 1))]
                data[m.start():m.end()] = draw(st.sampled_from(EXTREMES)).encode()
        elif kind == "encoding":
            text = bytes(data).decode("utf-8", errors="replace") + "é"
            data = bytearray(text.encode(draw(st.sampled_from(["latin-1", "utf-16"])), errors="replace"))
    return bytes(data)


def _run(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main([str(a) for a in argv])
    return code, err.getvalue()


def _assert_one_line_error(code: int, err: str) -> None:
    assert code == 2, (code, err)
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert "Traceback" not in err


def _assert_finite_outputs(out: Path) -> None:
    summary = json.loads((out / "summary.json").read_text())  # allow_nan=False wrote it: no NaN/inf
    assert summary["log"]["n_frames"] >= 1
    frames = pd.read_csv(out / "trajectories.csv")
    values = frames[["time_s", "x_m", "y_m", "z_m", "qw", "qx", "qy", "qz"]].to_numpy(dtype=float)
    assert not np.isinf(values).any()
    assert np.isfinite(frames["time_s"]).all()
    pos = frames[["x_m", "y_m", "z_m"]].to_numpy(dtype=float)
    assert (np.abs(pos[np.isfinite(pos)]) <= 1e4).all()
    q = frames[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float)
    norms = np.linalg.norm(q[np.isfinite(q).all(axis=1)], axis=1)
    assert np.allclose(norms, 1.0, atol=1e-9)  # present orientations are unit quaternions


@FUZZ
@given(st.sampled_from(VICON).flatmap(lambda p: st.tuples(st.just(p), mutated(p.read_bytes()))))
def test_mutated_vicon_exports_replay_cleanly_or_fail_in_one_line(case):
    _, data = case
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "log.csv"
        log.write_bytes(data)
        code, err = _run(["replay", log, "--out", Path(tmp) / "out", "--no-figures"])
        if code == 0:
            _assert_finite_outputs(Path(tmp) / "out")
        else:
            _assert_one_line_error(code, err)


@FUZZ
@given(mutated(SEED_CONFIG))
def test_mutated_configs_load_cleanly_or_fail_in_one_line(data):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scenario.toml"
        path.write_bytes(data)
        code, err = _run(["check", path])
        if code != 0:
            _assert_one_line_error(code, err)
        else:
            assert err == "" or "warning" in err.lower(), err


def test_the_unmutated_inputs_succeed():
    """Positive control: every seed file replays / checks with exit 0 (the mutations make the failures)."""
    with tempfile.TemporaryDirectory() as tmp:
        for k, p in enumerate(VICON):
            assert _run(["replay", p, "--out", Path(tmp) / str(k), "--no-figures"])[0] == 0, p
        (Path(tmp) / "seed.toml").write_bytes(SEED_CONFIG)
        assert _run(["check", Path(tmp) / "seed.toml"])[0] == 0
    assert math.isfinite(len(VICON)) and len(VICON) >= 5
