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
    land_battery_v = 3.2                   # in flight, the vehicle lands below this for 1 s

Physical bounds, each refused with one line: the motors at their clamp (60000) must lift at least
``MIN_THRUST_TO_WEIGHT`` times the vehicle's weight (``mass_kg = 34``, grams written as kilograms, cannot
fly), and the fit's force at the hover trim must be within ``TRIM_FORCE_BAND`` of the weight (a trim of
4400 never lifts a 34 g vehicle on the default fit).

A Crazyswarm2 ``crazyflies.yaml`` is accepted as well (:func:`load_crazyflies_yaml`, chosen by the
``.yaml``/``.yml`` suffix): every ``enabled`` robot of its ``robots`` mapping is a vehicle named by its key,
with its ``uri``; its UAV is the scenario UAV whose initial position is above the robot's
``initial_position`` (within :data:`MATCH_RADIUS_M` in x-y), and its battery floor is its type's
``battery.voltage_warning``. The toolkit's own keys (``uav`` and those above but ``name`` and ``uri``) may be
given under a ``repro`` mapping of the robot; Crazyswarm2 ignores keys it does not know.

With ``--link sim`` and no robots file, :func:`emulated_robots` makes one emulated vehicle per UAV.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from repro.core.fields import setting
from repro.fly.setpoint import THRUST_CLAMP, ThrustMap
from repro.io import schema

#: the motors at their clamp must lift this multiple of the weight (room to control; a Crazyflie 2.x has ~1.9)
MIN_THRUST_TO_WEIGHT = 1.3
#: the fitted force at the hover trim, as a fraction of the weight (a measured trim on a sane fit)
TRIM_FORCE_BAND = (0.7, 1.3)
#: standard gravity [m/s^2] (the bounds above are ratios; the NMPC's g is the scenario's)
G0 = 9.81

#: URI schemes each --link accepts
LINK_SCHEMES = {"radio": ("radio",), "udp": ("udp",), "sim": ("emu",)}
#: a crazyflies.yaml robot belongs to the scenario UAV whose initial x-y is within this of its initial_position [m]
MATCH_RADIUS_M = 0.25


@dataclass(frozen=True)
class Robot:
    """One vehicle: subject name, UAV id (1-based), cflib URI, thrust map, yaw-rate sign, battery floor [V]."""

    name: str
    uav: int
    uri: str
    thrust: ThrustMap = field(default_factory=ThrustMap)
    yaw_rate_sign: float = -1.0
    min_battery_v: float = 3.8
    land_battery_v: float = 3.2


@dataclass(frozen=True)
class RobotEntry:
    """A ``[[robot]]`` table as written (the module docstring)."""

    name: str = setting(nonempty=True, doc="the motion-capture subject name")
    uav: int = setting(ge=1, doc="the scenario's UAV id, 1-based")
    uri: str = setting(nonempty=True, doc="cflib URI (radio://, udp://, emu://)")
    mass_kg: float = setting(ThrustMap().mass_kg, gt=0, doc="vehicle mass [kg]")
    thrust_coeffs: tuple[float, ...] = setting(ThrustMap().coeffs, shape=(3,), doc="F(c) = a0 + a1 c + a2 c^2 [N]")
    hover_trim: int | None = setting(None, ge=1000, le=60000, doc="measured motor command at hover")
    yaw_rate_sign: float = setting(-1.0, choices=(1, -1), doc="cflib yawrate = sign * deg(psi_dot)")
    min_battery_v: float = setting(3.8, gt=0, doc="take-off is refused below this [V]")
    land_battery_v: float = setting(3.2, gt=0, doc="in flight, the vehicle lands below this for 1 s [V]")


@dataclass(frozen=True)
class RobotsFile:
    """ROBOTS.toml: one ``[[robot]]`` table per UAV."""

    robot: tuple[RobotEntry, ...] = setting(nonempty=True)


def _robot(e: RobotEntry, where: str, n_agents: int) -> Robot:
    """The cross-key checks of one entry: a clean subject name, an existing UAV, a URI, an increasing fit."""
    if any(ch in e.name for ch in ":,;\"\t\r\n") or e.name != e.name.strip():
        raise schema.expected(f"{where}.name", "a subject name without ':', ',', ';', quotes or spaces around it",
                              e.name)
    if e.uav > n_agents:
        raise schema.expected(f"{where}.uav", f"a UAV id in 1..{n_agents}", e.uav)
    if "://" not in e.uri:
        raise schema.expected(f"{where}.uri", "a cflib URI such as 'radio://0/80/2M/E7E7E7E701'", e.uri)
    _, a1, a2 = e.thrust_coeffs
    if a1 < 0 or a2 < 0 or a1 + a2 <= 0:
        raise schema.expected(f"{where}.thrust_coeffs", "a fit increasing on [0, 1] (a1, a2 >= 0, not both 0)",
                              list(e.thrust_coeffs))
    tmap = ThrustMap(mass_kg=e.mass_kg, coeffs=e.thrust_coeffs, hover_trim=e.hover_trim)
    weight = e.mass_kg * G0
    f_max = float(tmap.force(THRUST_CLAMP))
    if f_max < MIN_THRUST_TO_WEIGHT * weight:
        raise schema.expected(f"{where}.mass_kg", f"a mass the motors can lift with margin (the fit gives {f_max:.3f} N at "
                              f"{THRUST_CLAMP}, so at most {f_max / MIN_THRUST_TO_WEIGHT / G0:.3f} kg; grams written "
                              "as kilograms?)", e.mass_kg)
    if e.hover_trim is not None:
        ratio = float(tmap.force(e.hover_trim)) / weight
        if not TRIM_FORCE_BAND[0] <= ratio <= TRIM_FORCE_BAND[1]:
            raise schema.expected(f"{where}.hover_trim", f"a motor command whose fitted force is {TRIM_FORCE_BAND[0]:g}.."
                                  f"{TRIM_FORCE_BAND[1]:g} x the weight (it gives {ratio:.2f} x)", e.hover_trim)
    if e.land_battery_v >= e.min_battery_v:
        raise schema.expected(f"{where}.land_battery_v", f"a voltage below min_battery_v = {e.min_battery_v:g} V",
                              e.land_battery_v)
    return Robot(name=e.name, uav=e.uav, uri=e.uri, thrust=tmap, yaw_rate_sign=e.yaw_rate_sign,
                 min_battery_v=e.min_battery_v, land_battery_v=e.land_battery_v)


def load_robots(path: str | Path, n_agents: int, link: str, initial_positions=None) -> list[Robot]:
    """Robots of ``path`` (ROBOTS.toml, or a Crazyswarm2 crazyflies.yaml), one per UAV 1..n_agents, sorted by
    UAV id; URIs must suit ``link``. ``initial_positions`` (n_agents, 3) [m] match crazyflies.yaml robots to UAVs."""
    if Path(path).suffix.lower() in (".yaml", ".yml"):
        entries, wheres = load_crazyflies_yaml(path, initial_positions)
    else:
        entries = schema.load(RobotsFile, path, "robots file").robot
        wheres = [f"robot[{k}]" for k in range(len(entries))]
    with schema.naming(path):
        robots = [_robot(e, where, n_agents) for e, where in zip(entries, wheres, strict=True)]
        for key in ("uav", "name", "uri"):
            schema.require_unique([getattr(r, key) for r in robots], lambda k, key=key: f"robot[{k}].{key}",
                                  f"robot {key}")
        if missing := sorted(set(range(1, n_agents + 1)) - {r.uav for r in robots}):
            raise schema.expected("robot", f"a robot for every UAV 1..{n_agents}", found=f"none for {missing}")
        schemes = LINK_SCHEMES[link]
        for where, r in zip(wheres, robots, strict=True):
            if r.uri.split("://", 1)[0] not in schemes:
                raise schema.expected(f"{where}.uri", f"a {'/'.join(schemes)}:// URI for --link {link}", r.uri)
    return sorted(robots, key=lambda r: r.uav)


def load_crazyflies_yaml(path: str | Path, initial_positions=None) -> tuple[list[RobotEntry], list[str]]:
    """The enabled robots of a Crazyswarm2 ``crazyflies.yaml`` as entries (see the module docstring), with the
    key path of each (``robots.<name>``) for the messages."""
    from repro.io.tomlfile import read_yaml

    data = read_yaml(path, "robots file (crazyflies.yaml)")
    with schema.naming(path):
        robots = data.get("robots")
        if not isinstance(robots, dict) or not robots:
            raise schema.expected("robots", "a mapping of robot name -> {enabled, uri, initial_position, type}",
                                  robots)
        types = data.get("robot_types", {}) or {}
        if not isinstance(types, dict):
            raise schema.expected("robot_types", "a mapping of type name -> settings", types)
        entries, wheres, claimed = [], [], {}
        for name, r in robots.items():
            where = f"robots.{name}"
            if not isinstance(r, dict):
                raise schema.expected(where, "a mapping {enabled, uri, initial_position, type}", r)
            enabled = r.get("enabled", True)
            if not isinstance(enabled, bool):
                raise schema.expected(f"{where}.enabled", "true or false", enabled)
            if not enabled:
                continue
            if "uri" not in r:
                raise schema.missing(where, "uri", "a cflib URI such as 'radio://0/80/2M/E7E7E7E701'")
            own = r.get("repro") or {}
            if not isinstance(own, dict):
                raise schema.expected(f"{where}.repro", "a mapping of the toolkit's robot keys", own)
            allowed = [k for k in schema.file_keys(RobotEntry) if k not in ("name", "uri")]
            if extra := set(own) - set(allowed):
                raise schema.unknown(f"{where}.repro", extra, allowed)
            table = dict(own)
            table.update(name=str(name), uri=r["uri"])
            kind = r.get("type")
            battery = (types.get(kind) or {}).get("battery") if isinstance(types.get(kind), dict) else None
            if isinstance(battery, dict) and "voltage_warning" in battery and "min_battery_v" not in table:
                table["min_battery_v"] = battery["voltage_warning"]
            if "uav" not in table:
                table["uav"] = _match_uav(r.get("initial_position"), initial_positions, f"{where}.initial_position")
            entry = schema.build(RobotEntry, table, where)
            if entry.uav in claimed:
                raise schema.expected(f"{where}.initial_position", f"a start of its own (UAV {entry.uav} is "
                                      f"{claimed[entry.uav]}'s)", r.get("initial_position"))
            claimed[entry.uav] = name
            entries.append(entry)
            wheres.append(where)
        if not entries:
            raise schema.expected("robots", "at least one robot with enabled: true", found="none enabled")
    return entries, wheres


def _match_uav(position, initial_positions, where: str) -> int:
    """The 1-based UAV whose initial x-y is within MATCH_RADIUS_M of ``position`` (x, y, z) [m]."""
    if initial_positions is None:
        raise schema.expected(where, "a scenario to match it against, or repro.uav", position)
    try:
        xy = np.asarray(position, float).reshape(3)[:2]
    except (TypeError, ValueError):
        raise schema.expected(where, "[x, y, z] in metres", position) from None
    if not np.all(np.isfinite(xy)):
        raise schema.expected(where, "finite [x, y, z] in metres", position)
    d = np.linalg.norm(np.asarray(initial_positions, float)[:, :2] - xy, axis=1)
    k = int(np.argmin(d))
    if d[k] > MATCH_RADIUS_M:
        raise schema.expected(where, f"within {MATCH_RADIUS_M:g} m (x-y) of a UAV's initial position (nearest: "
                              f"UAV {k + 1} at {d[k]:.2f} m)", list(position))
    return k + 1


def emulated_robots(n_agents: int) -> list[Robot]:
    """One emulated vehicle per UAV: subject ``cf<i>``, URI ``emu://<i>``, default thrust map."""
    return [Robot(name=f"cf{i}", uav=i, uri=f"emu://{i}") for i in range(1, n_agents + 1)]


def robot_table(r: Robot) -> dict:
    """``r`` as the ROBOTS.toml table it came from (for the flight's meta.json)."""
    out = {f.name: getattr(r, f.name) for f in fields(r) if f.name != "thrust"}
    out.update(mass_kg=r.thrust.mass_kg, thrust_coeffs=list(r.thrust.coeffs), hover_trim=r.thrust.hover_trim)
    return out
