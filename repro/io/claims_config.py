"""The claims table (``paper_check/claims.toml``): one ``[[claim]]`` per checkable statement of the paper.

Each entry names the claim (``id``), where the paper makes it, the statement, its tolerance and what it needs; the
evaluators that check them are registered in :mod:`repro.experiments.claims`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from repro.core.fields import setting
from repro.io import schema


@dataclass(frozen=True)
class ClaimSpec:
    """One claim of ``claims.toml``."""

    id: str = setting(nonempty=True, doc="short id, e.g. C8")
    where: str = setting(nonempty=True, doc="where the paper makes it")
    statement: str = setting(nonempty=True, doc="what the paper says")
    tolerance: float | str | None = setting(None, ge=0, doc="a number >= 0, or a text saying how it is judged")
    needs: str = setting("", doc="what the evaluator needs (a run, a log, ...)")


@dataclass(frozen=True)
class ClaimsFile:
    """The claims file: a list of ``[[claim]]`` tables."""

    claim: tuple[ClaimSpec, ...] = setting(nonempty=True)


def load_claims(path: Path | str = "paper_check/claims.toml") -> list[ClaimSpec]:
    """Read the claims table (``[[claim]]`` entries: id, where, statement, tolerance, needs).

    Raises
    ------
    ConfigError
        On a missing file, invalid TOML, unknown or missing keys, or duplicate ids.
    """
    path = Path(path)
    claims = schema.load(ClaimsFile, path, "claims file").claim
    schema.require_unique([c.id for c in claims], lambda k: f"{path}: claim[{k}].id", "claim id")
    return list(claims)
