"""The claims table (``paper_check/claims.toml``): one ``[[claim]]`` per checkable statement of the paper.

Each entry names the claim (``id``), where the paper makes it, the statement, its tolerance and what it needs; the
evaluators that check them are registered in :mod:`repro.experiments.claims`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from repro.errors import ConfigError
from repro.io.config import read_toml

_SPEC_FIELDS = {"id", "where", "statement", "tolerance", "needs"}
_REQUIRED_FIELDS = ("id", "where", "statement")


@dataclass(frozen=True)
class ClaimSpec:
    """One claim of ``claims.toml``."""

    id: str
    where: str
    statement: str
    tolerance: float | str | None = None
    needs: str = ""


def load_claims(path: Path | str = "paper_check/claims.toml") -> list[ClaimSpec]:
    """Read the claims table (``[[claim]]`` entries: id, where, statement, tolerance, needs).

    Raises
    ------
    ConfigError
        On a missing file, invalid TOML, unknown or missing keys, or duplicate ids.
    """
    path = Path(path)
    data = read_toml(path, "claims file")
    if set(data) - {"claim"} or not isinstance(data.get("claim"), list):
        raise ConfigError(f"{path}: expected only [[claim]] tables, got top-level keys {sorted(data)}")
    specs, seen = [], set()
    for k, item in enumerate(data["claim"]):
        where = f"{path}: claim[{k}]"
        if extra := sorted(set(item) - _SPEC_FIELDS):
            raise ConfigError(f"{where}: unknown keys {extra}; allowed: {sorted(_SPEC_FIELDS)}")
        for key in _REQUIRED_FIELDS:
            if not isinstance(item.get(key), str) or not item[key].strip():
                raise ConfigError(f"{where}.{key}: required text is missing")
        tol = item.get("tolerance")
        if tol is not None and (isinstance(tol, bool) or not isinstance(tol, int | float | str)):
            raise ConfigError(f"{where}.tolerance: expected a number or a text, got {tol!r}")
        if item["id"] in seen:
            raise ConfigError(f"{where}.id: duplicate claim id {item['id']!r}")
        seen.add(item["id"])
        specs.append(ClaimSpec(item["id"], item["where"], item["statement"],
                               float(tol) if isinstance(tol, int | float) else tol, item.get("needs", "")))
    return specs
