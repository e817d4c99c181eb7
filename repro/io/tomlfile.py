"""Reading a TOML (or YAML) file as data: file checks, size and nesting limits, one-line errors naming the file.

Every TOML file of the toolkit goes through :func:`read_toml` before :mod:`repro.io.schema` checks its keys. The
file is parsed, never executed. :func:`read_yaml` does the same for the one YAML file the toolkit reads, a
Crazyswarm2 ``crazyflies.yaml`` (``yaml.safe_load`` only: plain data, no tags that build objects).
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from repro.errors import ConfigError
from repro.io.paths import input_file

#: a scenario file is a few kB; this refuses a wrong file (a log, an image) before reading it
MAX_CONFIG_BYTES = 10_000_000
#: tables and arrays nest a few levels in any real config; deeper is corrupt or hostile input
MAX_CONFIG_DEPTH = 32


def _depth_exceeds(value, limit: int) -> bool:
    """Whether tables/arrays nest deeper than ``limit`` (iterative: no recursion on hostile input)."""
    stack = [(value, 0)]
    while stack:
        v, d = stack.pop()
        if d > limit:
            return True
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)
    return False


def read_toml(path: str | Path, what: str = "config file") -> dict:
    """Parse a TOML file (data only: never executed); ConfigError naming the file if missing or invalid.

    One line for every way a file can be wrong: missing, a directory or device, too large, not
    UTF-8, not TOML, or nested deeper than :data:`MAX_CONFIG_DEPTH` levels.
    """
    path = input_file(path, what, max_bytes=MAX_CONFIG_BYTES)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(f"{path}:{line}: expected UTF-8 text, got the byte {raw[exc.start]:#04x}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except RecursionError:
        data = None
    if data is None or _depth_exceeds(data, MAX_CONFIG_DEPTH):
        raise ConfigError(f"{path}: expected tables and arrays nested at most {MAX_CONFIG_DEPTH} levels deep, "
                          "got deeper nesting")
    return data




def read_yaml(path: str | Path, what: str = "YAML file") -> dict:
    """Parse a YAML file with ``yaml.safe_load`` (data only); ConfigError naming the file (and line) if wrong."""
    try:
        import yaml
    except ImportError:
        raise ConfigError(f"{path}: reading a {what} needs PyYAML: pip install 'mracon-repro[fly]'") from None
    path = input_file(path, what, max_bytes=MAX_CONFIG_BYTES)
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: expected UTF-8 text, got the byte {exc.object[exc.start]:#04x}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise ConfigError(f"{where}: not valid YAML ({problem})") from None
    except RecursionError:
        data = None
    if data is None or not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a YAML mapping at the top, got {type(data).__name__}")
    if _depth_exceeds(data, MAX_CONFIG_DEPTH):
        raise ConfigError(f"{path}: expected mappings and lists nested at most {MAX_CONFIG_DEPTH} levels deep, "
                          "got deeper nesting")
    return data
