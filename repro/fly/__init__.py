"""Flying real (or emulated) Crazyflies with the toolkit's controller: ``repro fly``.

One small module per concept:

- :mod:`~repro.fly.setpoint` -- the command mapper: NMPC input -> Crazyflie attitude setpoint (the one
  place that owns units, signs, the thrust inverse and the clamps), and the CRTP bytes it becomes;
- :mod:`~repro.fly.robots` -- ROBOTS.toml: which vehicle is which UAV, its radio URI and its thrust map;
- :mod:`~repro.fly.link` -- a thin layer over cflib for the swarm (connect, send, watch the link, stop);
- :mod:`~repro.fly.emulator` -- a fake Crazyflie firmware speaking CRTP, registered as a cflib driver;
- :mod:`~repro.fly.poses` -- pose sources shaped like ``motioncapture`` (real systems, a replayed Vicon
  log with injectable faults, the emulated vehicles);
- :mod:`~repro.fly.supervisor` -- the pure safety supervisor;
- :mod:`~repro.fly.clock` -- the wall clock and a virtual clock for tests;
- :mod:`~repro.fly.flightlog` -- the log written as the flight goes;
- :mod:`~repro.fly.plant` -- the :class:`~repro.core.plant.Plant` that is the swarm of Crazyflies;
- :mod:`~repro.fly.flight` -- one flight: build the pieces, run :func:`repro.sim.simulate.simulate` on them.

cflib and motioncapture are optional (the ``[fly]`` extra); only the link, the emulator's driver and
the real pose backends import them, and only when used.
"""
