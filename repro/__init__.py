"""mracon-repro: reproduce the MRACon-NMPC leaderless UAV formation paper.

Array conventions (used everywhere, checked at the edges):

- states ``x[k, i, :]`` have shape ``(n_steps + 1, n_agents, 9)``: ``[p(3), v(3), phi, theta, psi]``;
- inputs ``u[k, i, :]`` have shape ``(n_steps, n_agents, 4)``: ``[T, phi_ref, theta_ref, psi_rate]``;
- UAV ids are 1-based in configs and edge lists, 0-based as array indices;
- an edge ``(src, dst)`` means "dst receives from src", giving ``a[dst-1, src-1] = 1``;
- everything is SI: metres, seconds, radians, mass-normalised thrust in m/s^2.

The numerical core (dynamics, flatness, ellipsoid, topology, reference, theory, qp, rti, agent,
faults, simulate, metrics, analysis) does no file I/O and never imports matplotlib, pandas or a
QP solver; the edges do: config (TOML), results and atomic (run directories), vicon and replay
(motion-capture logs), sweep, plotting, solvers (the only modules that import osqp or clarabel),
claims, bench, and cli with commands/.
"""

__version__ = "0.1.0"
