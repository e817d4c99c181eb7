"""Shared fixtures: the independent oracles of :mod:`oracles` (eq. (1), the scenario graphs, a TOML
writer), a seeded random generator, and the repository root.

The oracles are plain functions in ``tests/oracles.py`` so that test modules can also use them at
import time (in ``parametrize`` lists); the fixtures below are the same objects.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import oracles
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def repo_root() -> Path:
    """The repository root (configs/, data/ and docs/ are read relative to it)."""
    return ROOT


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh generator with a fixed seed: every test that draws gets the same numbers on every run."""
    return np.random.default_rng(20240917)


@pytest.fixture
def eq1():
    """Eq. (1) for one sample, ``f(x (9,), u (4,), params) -> xdot (9,)``, independent of repro.core.dynamics."""
    return oracles.f_eq1


@pytest.fixture
def paper_graph():
    """``paper_graph(name) -> Digraph`` for "hexagon", "M", "A" and "S", from typed-in edge lists."""
    return oracles.paper_digraph


@pytest.fixture
def write_toml(tmp_path):
    """``write_toml(data, name="cfg.toml") -> Path``: ``data`` written as TOML into the test's tmp_path."""

    def write(data: dict, name: str = "cfg.toml") -> Path:
        path = tmp_path / name
        path.write_text(oracles.dump_toml(data), encoding="utf-8")
        return path

    return write


# --------------------------------------------------------------------------------------------------
# Leaving the test process


def pytest_sessionfinish(session, exitstatus):
    session.config.stash[_EXIT_STATUS] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    """Leave right after pytest is done, without the interpreter's teardown.

    Why: one full run in three on this project's machine printed "1161 passed", then "terminate called without an
    active exception" and exited 134: a C++ extension loaded by the suite (casadi, motioncapture, ...) aborting in
    its static destructors at interpreter exit, after every test and the summary. The status pytest computed is
    the result; a crash in a third-party destructor after it says nothing about the code under test. Every other
    plugin's unconfigure has run (trylast), and the streams are flushed first.
    """
    status = config.stash.get(_EXIT_STATUS, None)
    if status is not None and os.environ.get("REPRO_TEST_TEARDOWN") != "1":  # =1: the normal interpreter exit
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)


_EXIT_STATUS = pytest.StashKey[int]()
