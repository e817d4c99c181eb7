"""The curated public API: every name resolves, is documented in numpydoc sections, and the README's
Python example runs as written."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys
from pathlib import Path

import pytest

import repro

ROOT = Path(__file__).resolve().parents[2]
SECTIONS = ("Parameters", "Returns", "Yields", "Raises", "Warns", "See Also", "Notes", "References", "Examples",
            "Attributes", "Methods")


def numpydoc_sections(doc: str) -> dict[str, list[str]]:
    """Split a numpydoc docstring into ``{section: lines}``; the text before the first header is "Summary".

    A header is a known section name on its own line followed by a line of dashes of the same length.
    """
    lines = inspect.cleandoc(doc or "").splitlines()
    out: dict[str, list[str]] = {"Summary": []}
    current = "Summary"
    i = 0
    while i < len(lines):
        name = lines[i].strip()
        if name in SECTIONS and i + 1 < len(lines) and re.fullmatch(r"-{3,}", lines[i + 1].strip()):
            if len(lines[i + 1].strip()) != len(name):
                raise ValueError(f"section {name!r}: underline of {len(lines[i + 1].strip())} dashes")
            current = name
            out[current] = []
            i += 2
            continue
        out[current].append(lines[i])
        i += 1
    return out


def documented_parameters(section: list[str]) -> set[str]:
    """Names of a Parameters section: unindented ``name : type`` lines (``a, b : type`` names both)."""
    names = set()
    for line in section:
        if line and not line[0].isspace():
            for name in line.split(" : ")[0].split(","):
                names.add(name.strip().lstrip("*"))
    return names


def _public_callables():
    for name in repro.__all__:
        obj = getattr(repro, name)
        if callable(obj) and not (inspect.isclass(obj) and issubclass(obj, BaseException)):
            yield name, obj


def test_the_section_parser_finds_sections_and_rejects_a_bad_underline():
    doc = """Summary line.

    Parameters
    ----------
    a, b : float
        Two numbers [m].
    c : int

    Returns
    -------
    float
    """
    sec = numpydoc_sections(doc)
    assert sec["Summary"][0] == "Summary line."
    assert documented_parameters(sec["Parameters"]) == {"a", "b", "c"}
    assert "Returns" in sec
    with pytest.raises(ValueError, match="underline"):
        numpydoc_sections("S.\n\nReturns\n----\nint\n")


def test_every_public_name_resolves_and_is_listed():
    assert len(set(repro.__all__)) == len(repro.__all__)
    for name in repro.__all__:
        assert getattr(repro, name) is not None
    assert set(repro.__all__) <= set(dir(repro))
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        repro.no_such_name  # noqa: B018


def test_simulate_and_replay_stay_functions_after_their_modules_are_imported():
    import importlib

    importlib.import_module("repro.sim.simulate")
    importlib.import_module("repro.replays.pipeline")
    assert inspect.isfunction(repro.simulate) and inspect.isfunction(repro.replay)
    assert repro.simulate.__module__ == "repro.sim.simulate"


@pytest.mark.parametrize("name,obj", list(_public_callables()), ids=[n for n, _ in _public_callables()])
def test_public_api_docstrings_have_numpydoc_sections(name, obj):
    sec = numpydoc_sections(obj.__doc__)
    assert any(line.strip() for line in sec["Summary"]), f"{name}: no summary line"
    target = obj.__init__ if inspect.isclass(obj) else obj
    if inspect.isclass(obj) and (target is object.__init__ or getattr(obj, "_is_protocol", False)):
        return  # a protocol or a class without its own constructor: the summary is the contract
    params = [p for p in inspect.signature(target).parameters.values()
              if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    if inspect.isclass(obj) and "__dataclass_fields__" in vars(obj):
        return  # dataclass fields are described in the class docstring's prose, per field group
    missing = {p.name for p in params} - documented_parameters(sec.get("Parameters", []))
    assert not missing, f"{name}: parameters {sorted(missing)} are not in its Parameters section"
    if not inspect.isclass(obj):
        ret = inspect.signature(obj).return_annotation
        if ret not in (None, "None"):
            assert "Returns" in sec, f"{name}: no Returns section"


def _readme_python_example() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert len(blocks) == 1, "README.md should hold exactly one ```python example block"
    return blocks[0]


def test_readme_python_example_runs(tmp_path):
    code = _readme_python_example()
    assert len([line for line in code.splitlines() if line.strip()]) <= 6
    # run from the repository root (the example names configs/ relatively), in a fresh interpreter
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    printed = out.stdout.split()
    # the example prints the run's smallest scaled pair distance: a finite number above 1 on this scenario
    assert float(printed[0]) > 1.0
