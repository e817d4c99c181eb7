"""The logs shipped in ``data/`` (``data/logs.toml``): how each was flown and exported, whether the current code
would fly it differently, and regenerating the ones it would (``repro data``, ``make data``).

Each log ``data/<file>`` has a provenance file ``data/<file>.json`` (Vicon files hold no comments) recording the
sha256 of the log, the code digest of the flight (:func:`repro.io.results.code_digest`: the numerical core and
the flight libraries' versions), the digest and resolved form of the scenario config, the export options and the
digest of the export code, the git revision, the versions, the occlusion gaps and the flight's summary numbers.
A log is **current** when all of these match what the code and configs give now; otherwise it is stale and
:func:`make_log` flies it again (reusing a finished run of the same config and code under the results folder)
and exports it. Nothing is rebuilt that is provably complete.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from repro.errors import ConfigError

__all__ = ["LogSpec", "EXPORT_SOURCES", "SUMMARY_KEYS", "load_log_manifest", "expected_provenance", "stale_reason",
           "make_log", "provenance_path"]

#: the modules that turn a saved run into a log file (relative to repro/): their source is part of a log's identity
EXPORT_SOURCES = ("replays/simulated.py", "io/vicon_write.py")
#: the flight's summary numbers recorded beside a log (what data/README.md and docs/ may quote)
SUMMARY_KEYS = ("min_dij", "min_dim", "final_eps_f_per_edge", "final_max_eps_v", "failed_solves",
                "input_saturation_fraction", "collisions_uav", "collisions_obstacle")

_KEYS = {"file", "config", "format", "noise_mm", "gaps", "seed", "rate_hz", "lead_in_s", "resolution_mm"}


@dataclass(frozen=True)
class LogSpec:
    """One shipped log: ``file`` in the manifest's folder, flown by ``config``, exported with these options."""

    file: Path
    config: Path
    format: str = "tracker"
    noise_mm: float = 1.0
    gaps: int = 3
    seed: int = 0
    rate_hz: float = 100.0
    lead_in_s: float = 0.0
    resolution_mm: float = 1e-3

    def export_options(self) -> dict:
        return {k: v for k, v in asdict(self).items() if k not in ("file", "config")}


def load_log_manifest(path: str | Path) -> list[LogSpec]:
    """The ``[[logs]]`` of ``path`` (paths relative to its folder); ConfigError in one line on a bad entry."""
    from repro.io.tomlfile import read_toml

    path = Path(path)
    data = read_toml(path, "log manifest")
    if set(data) - {"logs"} or not isinstance(data.get("logs"), list):
        raise ConfigError(f"{path}: expected only [[logs]] tables, got keys {sorted(data)}")
    out = []
    for k, entry in enumerate(data["logs"]):
        if unknown := sorted(set(entry) - _KEYS):
            raise ConfigError(f"{path}: logs[{k}]: unknown key {unknown[0]!r}; allowed: {', '.join(sorted(_KEYS))}")
        if "file" not in entry or "config" not in entry:
            raise ConfigError(f"{path}: logs[{k}]: expected keys 'file' and 'config'")
        spec = LogSpec(**{**entry, "file": path.parent / entry["file"], "config": path.parent / entry["config"]})
        if spec.format not in ("tracker", "nexus"):
            raise ConfigError(f"{path}: logs[{k}].format: expected 'tracker' or 'nexus', got {spec.format!r}")
        out.append(spec)
    return out


def provenance_path(spec: LogSpec) -> Path:
    return spec.file.with_name(spec.file.name + ".json")


def _export_digest() -> str:
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for rel in EXPORT_SOURCES:
        h.update(rel.encode() + b"\0" + (root / rel).read_bytes())
    return h.hexdigest()[:16]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def expected_provenance(spec: LogSpec) -> dict:
    """What the provenance of ``spec``'s log must say for the log to be current (code, config, export)."""
    from repro.io.config import load_scenario
    from repro.io.results import code_digest

    return {"code_digest": code_digest(), "config_digest": load_scenario(spec.config).digest(),
            "export": spec.export_options(), "export_digest": _export_digest()}


def stale_reason(spec: LogSpec) -> str | None:
    """Why the shipped log is not what the current code and configs make (one line), or None when it is."""
    name = spec.file.name
    prov = provenance_path(spec)
    if not spec.file.is_file():
        return f"{name} is missing"
    if not prov.is_file():
        return f"{name} has no provenance file {prov.name}"
    try:
        have = json.loads(prov.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return f"{prov.name} is unreadable ({exc})"
    if have.get("sha256") != _sha256(spec.file):
        return f"{name} is not the file its provenance describes (sha256 differs)"
    for key, want in expected_provenance(spec).items():
        if have.get(key) != want:
            return f"{name} was made with {key} {have.get(key)!r}, the current code and configs give {want!r}"
    return None


def make_log(spec: LogSpec, results_root: str | Path) -> tuple[Path, str | None]:
    """Fly and export ``spec``'s log unless it is current; returns ``(log path, why it was rebuilt or None)``."""
    from repro.io.atomic import atomic_write_text
    from repro.io.config import load_scenario
    from repro.io.results import git_revision, read_meta, versions
    from repro.io.runner import run_scenario
    from repro.replays.simulated import export_run_to_vicon

    why = stale_reason(spec)
    if why is None:
        return spec.file, None
    s = load_scenario(spec.config)
    run_dir, _ = run_scenario(s, Path(results_root) / spec.file.stem, progress=False)
    info = export_run_to_vicon(run_dir, spec.file, format=spec.format, noise_mm=spec.noise_mm, n_gaps=spec.gaps,
                               seed=spec.seed, rate_hz=spec.rate_hz, resolution_mm=spec.resolution_mm,
                               lead_in_s=spec.lead_in_s)
    meta = read_meta(run_dir)
    prov = {**expected_provenance(spec), "file": spec.file.name, "sha256": _sha256(spec.file),
            "bytes": spec.file.stat().st_size, "simulated": True, "scenario": s.name,
            "config_file": spec.config.name, "config": s.to_dict(),
            # the code's revision: the logs being rewritten in data/ do not make the code dirty
            "git_revision": git_revision(ignore=(spec.file.parent.name,)),
            "run_git_revision": meta.get("git_revision"), "versions": versions(), "frames": info["frames"],
            "gaps": info["gaps"], "summary": {k: meta["summary"].get(k) for k in SUMMARY_KEYS},
            "command": "make data"}
    atomic_write_text(provenance_path(spec), json.dumps(prov, indent=1, sort_keys=True) + "\n")
    return spec.file, why
