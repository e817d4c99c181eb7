"""Figures of the paper, drawn from saved runs (I/O edge: imports matplotlib, never simulates).

- :mod:`repro.plotting.style`: the Agg backend, one rcParams dict, paper sizes, UAV colours, ``save``;
- :mod:`repro.plotting.figures`: one function per paper figure, taking
  (:class:`~repro.io.config.Scenario`, :class:`~repro.sim.simulate.SimResult`,
  :class:`~repro.core.analysis.RunMetrics`) and returning a :class:`~repro.plotting.figures.Plot`.

The numerical core never imports this package.
"""
