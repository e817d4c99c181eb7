"""The documentation in docs/ is checked, not trusted: every demonstration command runs and prints what the
page shows, every function the equation index names exists, and every relative link resolves to a file
and heading of the repository."""

from __future__ import annotations

import importlib
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
PAGES = sorted(DOCS.glob("*.md"))


def console_commands(text: str) -> list[tuple[str, list[str], int]]:
    """``(command, expected output lines, expected exit status)`` for each ``$ `` line of ``console`` blocks.

    Output lines follow their command up to the next command or the end of the block; a final
    ``[exit status N]`` line sets the status (default 0).
    """
    out = []
    for block in re.findall(r"```console\n(.*?)```", text, re.S):
        for chunk in re.split(r"^\$ ", block, flags=re.M)[1:]:
            command, *lines = chunk.rstrip("\n").split("\n")
            status = 0
            if lines and (m := re.fullmatch(r"\[exit status (\d+)\]", lines[-1].strip())):
                status, lines = int(m.group(1)), lines[:-1]
            out.append((command, lines, status))
    return out


def _argv(command: str) -> list[str]:
    argv = shlex.split(command)
    if argv[0] == "python":
        return [sys.executable, *argv[1:]]
    if argv[0] == "repro":
        return [sys.executable, "-m", "repro.cli", *argv[1:]]
    raise AssertionError(f"a docs command runs python or repro, got {argv[0]!r}")


def output_matches(expected: list[str], actual: list[str]) -> bool:
    """Each expected line equals the actual one, or is its prefix when it ends in "…"."""
    if len(actual) < len(expected):
        return False
    for want, got in zip(expected, actual, strict=False):
        if want.endswith("…"):
            if not got.startswith(want[:-1].rstrip()):
                return False
        elif want.rstrip() != got.rstrip():
            return False
    return True


def test_the_command_parser_and_matcher_can_fail():
    text = "```console\n$ python -c 'print(1)'\n1\n$ repro check --bad\nerr …\n[exit status 2]\n```\n"
    assert console_commands(text) == [("python -c 'print(1)'", ["1"], 0), ("repro check --bad", ["err …"], 2)]
    assert output_matches(["err …"], ["err: long"]) and not output_matches(["1"], ["2"])
    assert not output_matches(["a", "b"], ["a"])


COMMANDS = [(page.name, *c) for page in PAGES for c in console_commands(page.read_text(encoding="utf-8"))]


def test_the_errata_page_demonstrates_every_erratum():
    text = (DOCS / "errata.md").read_text(encoding="utf-8")
    headings = set(re.findall(r"^## (E\d+)$", text, re.M)) | set(re.findall(r"^### (A\d)$", text, re.M))
    assert headings == {f"E{k}" for k in range(1, 19)} | {f"A{k}" for k in range(1, 8)}
    assert len([c for c in COMMANDS if c[0] == "errata.md"]) >= 12


@pytest.mark.parametrize("page,command,expected,status", COMMANDS,
                         ids=[f"{c[0]}:{k}" for k, c in enumerate(COMMANDS)])
def test_docs_command_runs_and_prints_what_the_page_shows(page, command, expected, status):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(_argv(command), cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == status, proc.stderr
    actual = (proc.stdout + proc.stderr).splitlines()
    assert output_matches(expected, actual), f"{page}: {command}\nshown: {expected}\nprinted: {actual}"


def _index_functions() -> list[str]:
    text = (DOCS / "model.md").read_text(encoding="utf-8")
    index = text[text.index("## Equation index"):text.index("## Dynamics")]
    return sorted(set(re.findall(r"`(repro\.[A-Za-z_][\w.]*)`", index)))


@pytest.mark.parametrize("dotted", _index_functions())
def test_every_function_of_the_equation_index_exists(dotted):
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):  # longest importable module prefix, then attributes
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        assert callable(obj) or isinstance(obj, property), dotted
        return
    raise AssertionError(f"{dotted}: no module")


def github_anchor(heading: str) -> str:
    """The fragment GitHub gives a Markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = path.read_text(encoding="utf-8")
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return {github_anchor(h) for h in re.findall(r"^#{1,6} (.+)$", text, re.M)}


def _links():
    for page in [*PAGES, ROOT / "README.md"]:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text(encoding="utf-8")):
            if "://" not in target and not target.startswith("mailto:"):
                yield page, target


@pytest.mark.parametrize("page,target", list(_links()), ids=[f"{p.name}->{t}" for p, t in _links()])
def test_relative_links_resolve_to_a_file_and_heading(page, target):
    path, _, anchor = target.partition("#")
    file = (page.parent / path).resolve() if path else page
    assert file.exists(), f"{page.name}: {target}: no file {file}"
    if anchor and file.suffix == ".md":
        assert anchor in _anchors(file), f"{page.name}: {target}: no heading with anchor #{anchor}"


def test_github_anchor_rule():
    assert github_anchor("Theorem 3.1") == "theorem-31"
    assert github_anchor("Speeds, bounds and timeline") == "speeds-bounds-and-timeline"
    assert github_anchor("E5") == "e5"
