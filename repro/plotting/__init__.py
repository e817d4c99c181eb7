"""Every figure of the toolkit, drawn from saved results or from numbers handed in (I/O edge: imports matplotlib,
never simulates or measures).

- :mod:`repro.plotting.style`: the Agg backend, one rcParams dict, paper sizes, UAV colours, ``save``;
- :mod:`repro.plotting.figures`: the index of the paper's simulation figures, one function per figure, taking
  (:class:`~repro.core.scenario.Scenario`, :class:`~repro.sim.simulate.SimResult`,
  :class:`~repro.core.analysis.RunMetrics`) and returning a :class:`~repro.plotting.plot.Plot`; they live in
  one module per family (``plot``, ``events``, ``topology``, ``trajectories``, ``timeseries``, ``crossing``,
  ``animation``);
- :mod:`repro.plotting.replay_figures`: the hardware figures of a replayed motion-capture log;
- :mod:`repro.plotting.kinds`: the figure manifest's kinds -> drawing routines;
- :mod:`repro.plotting.sweep`: a sweep's figures from its summary table;
- :mod:`repro.plotting.bench`: the benchmark figures from ``benchmarks.json``'s numbers.

The numerical core never imports this package, and no module outside it imports matplotlib.
"""
