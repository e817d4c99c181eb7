"""Independent oracles shared by the test suite: each is written from the paper (or a standard library),
never through the repro function it checks.

- :func:`rot_zyx` and :func:`f_eq1`: eq. (1) for one sample, the rotation from three elementary
  matrices (ZYX: R = Rz(psi) Ry(theta) Rx(phi), body-z thrust);
- :data:`PAPER_GRAPHS`, :data:`HEXAGON_OFFSETS`: the scenarios' topologies and the hexagon's offsets,
  typed in from the scenario design (``docs/scenarios.md``), not read from the configs;
- :func:`dump_toml`: a minimal TOML writer for test configs (the standard library only reads TOML).

Imported by test modules (``tests/`` is on pytest's ``pythonpath``) and exposed as fixtures by
``tests/conftest.py``.
"""

from __future__ import annotations

import json

import numpy as np

E3 = np.array([0.0, 0.0, 1.0])


def rot_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rz(psi) @ Ry(theta) @ Rx(phi) (3, 3) from the three elementary rotation matrices."""
    c, s = np.cos, np.sin
    rx = np.array([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    ry = np.array([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    rz = np.array([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    return rz @ ry @ rx


def acceleration_eq1b(phi, theta, psi, thrust, v, prm) -> np.ndarray:
    """(1b): R e3 T - g e3 - D_a v [m/s^2] for one sample."""
    return rot_zyx(phi, theta, psi) @ E3 * thrust - prm.g * E3 - np.asarray(prm.drag) * np.asarray(v)


def f_eq1(x, u, prm) -> np.ndarray:
    """Eq. (1) for one sample: x (9,) = [p, v, phi, theta, psi], u (4,) = [T, phi_ref, theta_ref, psi_rate]."""
    x = np.asarray(x, float)
    vdot = acceleration_eq1b(*x[6:9], u[0], x[3:6], prm)
    att = [(prm.k_phi * u[1] - x[6]) / prm.tau_phi, (prm.k_theta * u[2] - x[7]) / prm.tau_theta, u[3]]
    return np.concatenate([x[3:6], vdot, att])


#: (n, edges) of the scenario topologies; an edge (src, dst) means dst listens to src (1-based)
PAPER_GRAPHS: dict[str, tuple[int, list[tuple[int, int]]]] = {
    "hexagon": (7, [(4, 1), (4, 2), (4, 3), (4, 5), (4, 6), (4, 7),
                    (2, 1), (1, 3), (3, 6), (6, 7), (7, 5), (5, 2)]),
    "M": (9, [(5, 3), (3, 1), (1, 7), (7, 8), (5, 4), (4, 2), (2, 6), (6, 9),
              (5, 1), (5, 2), (5, 6), (5, 7), (5, 8), (5, 9)]),
    "A": (9, [(5, 7), (7, 3), (3, 1), (7, 8), (5, 6), (6, 4), (4, 2), (6, 9), (1, 2), (2, 1),
              (5, 1), (5, 2), (5, 3), (5, 4), (5, 8), (5, 9)]),
    "S": (9, [(5, 3), (3, 1), (1, 2), (2, 4), (5, 6), (6, 9), (9, 8), (8, 7),
              (5, 1), (5, 2), (5, 4), (5, 7), (5, 8), (5, 9)]),
}
HEXAGON_EDGES = PAPER_GRAPHS["hexagon"][1]
_S3 = 1.2990381  # 1.5 cos 30 deg, as the scenario design prints it
#: (7, 3) hexagon offsets relative to the root UAV 4 [m]
HEXAGON_OFFSETS = np.array([[0, 1.5, 0], [_S3, 0.75, 0], [-_S3, 0.75, 0], [0, 0, 0],
                            [_S3, -0.75, 0], [-_S3, -0.75, 0], [0, -1.5, 0]])


def paper_digraph(name: str):
    """The named topology as a :class:`repro.core.topology.Digraph` (built from the typed-in edges above)."""
    from repro.core.topology import Digraph

    n, edges = PAPER_GRAPHS[name]
    return Digraph.from_edges(n, edges)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table (e.g. plant.params)
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"dump_toml: cannot write {type(v).__name__}")


def dump_toml(data: dict) -> str:
    """TOML text of ``data``: top-level scalars and lists, tables of scalars, and arrays of tables."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in data.items()
             if not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict))]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines.append(f"\n[[{k}]]")
                lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
    return "\n".join(lines) + "\n"
