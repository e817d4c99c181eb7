"""``repro data [--check]``: regenerate the shipped logs of ``data/`` that the current code would fly differently
(:mod:`repro.experiments.shipped_logs`); ``--check`` only says which are stale (exit 1 if any)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def add_parser(sub):
    p = sub.add_parser("data", help="regenerate the shipped logs of data/ whose code or config changed")
    p.add_argument("--manifest", default=str(ROOT / "data" / "logs.toml"), help="the log manifest (data/logs.toml)")
    p.add_argument("--results", default=str(ROOT / "results" / "data"),
                   help="where the flights are saved (finished ones of the same config and code are reused)")
    p.add_argument("--check", action="store_true", help="only report stale logs; exit 1 if any")
    p.set_defaults(func=run)


def run(args) -> int:
    from repro.experiments import shipped_logs as logs
    from repro.io.paths import output_file

    specs = logs.load_log_manifest(args.manifest)
    stale = 0
    for spec in specs:
        if args.check:
            why = logs.stale_reason(spec)
            stale += why is not None
            print(f"{spec.file.name}: " + ("current" if why is None else f"STALE: {why}; run `make data`"))
            continue
        output_file(spec.file, "data/logs.toml file")
        _, why = logs.make_log(spec, args.results)
        print(f"{spec.file.name}: " + ("current, kept" if why is None else f"regenerated ({why})"))
    return 1 if stale else 0
