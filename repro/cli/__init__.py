"""Command-line entry point ``repro``: the only module that prints or exits.

Each subcommand lives in ``repro.cli.<name>`` and exposes ``add_parser(subparsers)`` and
``run(args) -> int``. Commands are imported only when listed, so ``repro check`` does not pay for
matplotlib. Any :class:`~repro.errors.ReproError` becomes a one-line message and exit status 2
(``--debug`` shows the traceback); so do, as a last resort, an ``OSError``, ``RecursionError`` or
``MemoryError`` that a command did not turn into a ReproError itself.
``repro simulate`` also returns 3 (``--strict``, unsafe verdict) and 4 (aborted run, or every QP
failed): :mod:`repro.core.verdict`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from repro.errors import ReproError

#: what ``repro --help`` tells a user (the module docstring above is for developers)
DESCRIPTION = ("Reproduce, check and extend 'NMPC for leaderless UAV formation flying with collision avoidance "
               "under directed graphs': simulate scenarios, draw the paper's figures, check graphs against "
               "Theorem 3.1, replay motion-capture logs, run sweeps and benchmarks.")
EPILOG = ("'repro COMMAND --help' documents each command. Bad input ends in one line naming the file, line or "
          "key, with exit status 2 (--debug shows the traceback).")

#: subcommand name -> module under repro.cli
COMMANDS = {
    "check": "check",
    "simulate": "simulate",
    "figures": "figures",
    "replay": "replay",
    "export-vicon": "export_vicon",
    "sweep": "sweep",
    "bench": "bench",
    "fly": "fly",
    "steptest": "steptest",
    "identify": "identify",
    "data": "data",
    "trace": "trace",
}


def _available_commands():
    for name, module in COMMANDS.items():
        try:
            yield name, importlib.import_module(f"repro.cli.{module}")
        except ModuleNotFoundError as exc:
            if exc.name != f"repro.cli.{module}":
                raise  # a real missing dependency inside an existing command


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="repro", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for _name, module in _available_commands():
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # inside the try: a closed pipe surfaces here, not in the interpreter's exit
        return code
    except ReproError as exc:
        if args.debug:
            raise
        print(f"repro {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader of our output went away (`repro check | head`): nothing left to tell it; point stdout
        # at /dev/null so the interpreter's final flush does not print a traceback either
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a command killed by a closed pipe
    except (OSError, RecursionError, MemoryError) as exc:
        # a last resort: the commands check their files first, so reaching here is a gap in those
        # checks; the user still gets one line and exit 2, never a traceback
        if args.debug:
            raise
        print(f"repro {args.command}: error: {_last_resort(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"repro {args.command}: interrupted; finished results are kept", file=sys.stderr)
        return 130


def _last_resort(exc: BaseException) -> str:
    """One line for an error class no command turned into a ReproError (run with --debug to see where)."""
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc} (an operating-system error; rerun with --debug for details)"
    if isinstance(exc, RecursionError):
        return "input nested too deeply to process (RecursionError); rerun with --debug for details"
    return "out of memory; reduce the input size (MemoryError); rerun with --debug for details"

