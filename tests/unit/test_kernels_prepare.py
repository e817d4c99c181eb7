"""repro.sim.kernels: the compiled kernels' first use happens before the control loop, and is said once."""

from __future__ import annotations

from repro.sim import kernels


def test_warm_covers_every_kernel_signature_a_run_uses():
    """After :func:`kernels.warm`, simulating compiles nothing new (no first use left inside a control loop)."""
    from repro.io.config import load_scenario
    from repro.sim.simulate import simulate

    kernels.warm()
    before = {d.__name__: len(d.signatures) for d in kernels.dispatchers()}
    from repro.solvers import daqp_native

    # used by it (the DAQP path's condensing and reduced problems from compiled code, where DAQP is called so)
    used = ("condense_and_solve",) if daqp_native.AVAILABLE else ("condense_into", "reduced_problems")
    assert before["linearise_into"] and all(before[k] for k in used)
    for over in ([], ['solver.backend="daqp"'], ["sim.batched=false"]):
        simulate(load_scenario("configs/scenarios/hexagon.toml", overrides=over), steps=3)
    after = {d.__name__: len(d.signatures) for d in kernels.dispatchers()}
    assert after == before
    assert not kernels.cold()  # the cache holds an index for every kernel now


def test_prepare_says_so_only_when_it_compiles(monkeypatch):
    said = []
    monkeypatch.setattr(kernels, "_WARM", False)
    monkeypatch.setattr(kernels, "warm", lambda: None)
    monkeypatch.setattr(kernels, "cold", lambda: False)
    kernels.prepare(said.append)
    assert said == []
    monkeypatch.setattr(kernels, "cold", lambda: True)
    kernels.prepare(said.append)
    assert len(said) == 2 and "compiling" in said[0] and "compiled" in said[1]
