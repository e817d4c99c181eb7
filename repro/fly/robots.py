"""ROBOTS.toml: which vehicle flies which UAV, how to reach it, and its thrust map.

Format (every key but ``name``, ``uav`` and ``uri`` has a default; unknown keys are errors)::

    [[robot]]
    name = "cf1"                           # the motion-capture subject (rigid body) name
    uav = 1                                # the scenario's UAV id, 1-based
    uri = "radio://0/80/2M/E7E7E7E701"     # cflib URI (radio://, udp://, or emu:// for the emulator)
    mass_kg = 0.034
    thrust_coeffs = [0.0, 0.0, 0.743]      # F(c) = a0 + a1 c + a2 c^2 [N], c = command / 65535
    hover_trim = 44000                     # measured command at hover (docs/hardware.md)
    yaw_rate_sign = -1.0                   # cflib yawrate = sign * deg(psi_dot); check with --check-signs
    min_battery_v = 3.8                    # take-off is refused below this (pm.vbat)

With ``--link sim`` and no robots file, :func:`emulated_robots` makes one emulated vehicle per UAV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from pathlib import Path

from repro.errors import ConfigError
from repro.fly.setpoint import ThrustMap
from repro.io.config import read_toml

#: URI schemes each --link accepts
LINK_SCHEMES = {"radio": ("radio",), "udp": ("udp",), "sim": ("emu",)}


@dataclass(frozen=True)
class Robot:
    """One vehicle: subject name, UAV id (1-based), cflib URI, thrust map, yaw-rate sign, battery floor [V]."""

    name: str
    uav: int
    uri: str
    thrust: ThrustMap = field(default_factory=ThrustMap)
    yaw_rate_sign: float = -1.0
    min_battery_v: float = 3.8


_KEYS = {"name", "uav", "uri", "mass_kg", "thrust_coeffs", "hover_trim", "yaw_rate_sign", "min_battery_v"}


def _number(value, where: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or (
            positive and value <= 0):
        raise ConfigError(f"{where}: expected a {'positive ' if positive else ''}finite number, got {value!r}")
    return float(value)


def _robot(entry, where: str, n_agents: int) -> Robot:
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: expected a table, got {entry!r}")
    if extra := sorted(set(entry) - _KEYS):
        raise ConfigError(f"{where}: unknown keys {extra}; allowed: {sorted(_KEYS)}")
    for key in ("name", "uav", "uri"):
        if key not in entry:
            raise ConfigError(f"{where}: missing key {key!r}")
    name, uav, uri = entry["name"], entry["uav"], entry["uri"]
    if not isinstance(name, str) or not name or any(ch in name for ch in ":,;\"\t\r\n") or name != name.strip():
        raise ConfigError(f"{where}.name: expected a subject name without ':', ',', ';', quotes or spaces "
                          f"around it, got {name!r}")
    if isinstance(uav, bool) or not isinstance(uav, int) or not 1 <= uav <= n_agents:
        raise ConfigError(f"{where}.uav: expected a UAV id, an integer in 1..{n_agents}, got {uav!r}")
    if not isinstance(uri, str) or "://" not in uri:
        raise ConfigError(f"{where}.uri: expected a cflib URI such as 'radio://0/80/2M/E7E7E7E701', got {uri!r}")
    coeffs = entry.get("thrust_coeffs", list(ThrustMap().coeffs))
    if not isinstance(coeffs, list) or len(coeffs) != 3:
        raise ConfigError(f"{where}.thrust_coeffs: expected [a0, a1, a2] (N), got {coeffs!r}")
    coeffs = tuple(_number(c, f"{where}.thrust_coeffs") for c in coeffs)
    if coeffs[1] < 0 or coeffs[2] < 0 or coeffs[1] + coeffs[2] <= 0:
        raise ConfigError(f"{where}.thrust_coeffs: expected a fit increasing on [0, 1] (a1, a2 >= 0, not both 0), "
                          f"got {list(coeffs)}")
    trim = entry.get("hover_trim")
    if trim is not None and (isinstance(trim, bool) or not isinstance(trim, int) or not 1000 <= trim <= 60000):
        raise ConfigError(f"{where}.hover_trim: expected a motor command, an integer in 1000..60000, got {trim!r}")
    sign = entry.get("yaw_rate_sign", -1.0)
    if sign not in (1, -1):
        raise ConfigError(f"{where}.yaw_rate_sign: expected 1 or -1, got {sign!r}")
    tmap = ThrustMap(mass_kg=_number(entry.get("mass_kg", ThrustMap().mass_kg), f"{where}.mass_kg", positive=True),
                     coeffs=coeffs, hover_trim=trim)
    return Robot(name=name, uav=uav, uri=uri, thrust=tmap, yaw_rate_sign=float(sign),
                 min_battery_v=_number(entry.get("min_battery_v", 3.8), f"{where}.min_battery_v", positive=True))


def load_robots(path: str | Path, n_agents: int, link: str) -> list[Robot]:
    """Robots of ``path``, one per UAV 1..n_agents, sorted by UAV id; URIs must suit ``link``."""
    data = read_toml(path, "robots file")
    if extra := sorted(set(data) - {"robot"}):
        raise ConfigError(f"{path}: unknown keys {extra}; expected only [[robot]] tables")
    entries = data.get("robot")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: expected one [[robot]] table per UAV 1..{n_agents}, got none")
    robots = [_robot(e, f"{path}: robot[{k}]", n_agents) for k, e in enumerate(entries)]
    for key in ("uav", "name", "uri"):
        values = [getattr(r, key) for r in robots]
        if dup := sorted({v for v in values if values.count(v) > 1}, key=str):
            raise ConfigError(f"{path}: robot.{key}: expected each value once, got duplicates {dup}")
    if missing := sorted(set(range(1, n_agents + 1)) - {r.uav for r in robots}):
        raise ConfigError(f"{path}: expected a robot for every UAV 1..{n_agents}, got none for {missing}")
    schemes = LINK_SCHEMES[link]
    for k, r in enumerate(robots):
        if r.uri.split("://", 1)[0] not in schemes:
            raise ConfigError(f"{path}: robot[{k}].uri: --link {link} expects a {'/'.join(schemes)}:// URI, "
                              f"got {r.uri!r}")
    return sorted(robots, key=lambda r: r.uav)


def emulated_robots(n_agents: int) -> list[Robot]:
    """One emulated vehicle per UAV: subject ``cf<i>``, URI ``emu://<i>``, default thrust map."""
    return [Robot(name=f"cf{i}", uav=i, uri=f"emu://{i}") for i in range(1, n_agents + 1)]


def robot_table(r: Robot) -> dict:
    """``r`` as the ROBOTS.toml table it came from (for the flight's meta.json)."""
    out = {f.name: getattr(r, f.name) for f in fields(r) if f.name != "thrust"}
    out.update(mass_kg=r.thrust.mass_kg, thrust_coeffs=list(r.thrust.coeffs), hover_trim=r.thrust.hover_trim)
    return out
