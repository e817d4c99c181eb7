"""Structure of the figures drawn from numbers handed in (benchmarks, sweeps): what each artist shows is the number
it was given, checked on the artists (bar heights, line data, scatter offsets), not on pixels.

Oracles: the input dicts and tables themselves, and rates / ratios computed here by hand.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from repro.plotting import bench, sweep  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _bar_heights(ax) -> list[float]:
    return [p.get_height() for p in ax.patches]


def test_solver_comparison_bars_are_the_medians_and_p95s():
    comp = {case: {"rti": {"median_ms": 0.5 * k, "p95_ms": 0.9 * k}, "ipopt": {"median_ms": 9.0 * k,
                                                                                "p95_ms": 12.0 * k}}
            for k, case in ((1, "single"), (2, "hexagon"))}
    fig = bench.solver_comparison_figure(comp)
    for ax, k in zip(fig.axes, (1, 2), strict=True):
        assert _bar_heights(ax) == pytest.approx([0.5 * k, 9.0 * k, 0.9 * k, 12.0 * k])  # medians, then p95s
        assert ax.get_yscale() == "log"


def test_horizon_scaling_costs_are_relative_to_the_converged_solver():
    rows = [{"horizon": n, "solver": s, "median_ms": m, "cost": c}
            for n, s, m, c in ((5, "rti", 0.3, 110.0), (5, "ipopt", 4.0, 100.0),
                               (10, "rti", 0.5, 105.0), (10, "ipopt", 6.0, 100.0))]
    fig = bench.horizon_scaling_figure(rows)
    time_ax, cost_ax = fig.axes
    lines = {ln.get_label(): ln for ln in cost_ax.get_lines()}
    assert lines["ipopt"].get_ydata().tolist() == [1.0, 1.0]
    assert lines["rti"].get_ydata().tolist() == pytest.approx([1.10, 1.05])
    assert [ln.get_ydata().tolist() for ln in time_ax.get_lines()] == [[0.3, 0.5], [4.0, 6.0]]
    assert "ipopt's" in cost_ax.get_ylabel()


def test_reciprocal_mode_bars_and_the_distance_threshold():
    rows = [{"mode": "first", "constraints_per_qp_mean": 1.5, "median_ms": 0.4, "min_dij": 0.8},
            {"mode": "all", "constraints_per_qp_mean": 4.0, "median_ms": 0.6, "min_dij": 1.1}]
    fig = bench.reciprocal_modes_figure(rows)
    assert [_bar_heights(ax) for ax in fig.axes] == [[1.5, 4.0], [0.4, 0.6], [0.8, 1.1]]
    assert [ln.get_ydata()[0] for ln in fig.axes[2].get_lines()] == [1.0]


def test_scale_figure_draws_the_target_it_is_given(tmp_path):
    result = {"rows": [{"n": n, "median_ms_per_step": 0.3 * n, "p95_ms_per_step": 0.4 * n,
                        "median_nmpc_ms_per_step": 0.2 * n, "median_ms_per_uav": 0.3} for n in (7, 25)]}
    paths = bench.scale_figure(result, tmp_path, target_ms=50.0 / 3.0)
    assert sorted(p.name for p in paths) == ["bench_scale.pdf", "bench_scale.png"]
    assert all(p.stat().st_size > 0 for p in paths)


def test_scale_target_label_states_the_target(monkeypatch):
    # the label is computed from the target handed in (plotting cannot import the benchmark's constant)
    result = {"rows": [{"n": 7, "median_ms_per_step": 2.0, "p95_ms_per_step": 3.0, "median_nmpc_ms_per_step": 1.0,
                        "median_ms_per_uav": 0.3}]}
    monkeypatch.setattr(bench.style, "save", lambda fig, *a, **k: [fig])  # hand the figure back, unsaved
    (fig,) = bench.scale_figure(result, ".", target_ms=50.0 / 3.0)
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "target 16.7 ms (3x real time)" in labels
    (target,) = [ln for ln in fig.axes[0].get_lines() if ln.get_label().startswith("target")]
    assert target.get_ydata()[0] == pytest.approx(50.0 / 3.0)


def _sweep_table():
    return pd.DataFrame({"faults.delay_steps": [0, 0, 1, 1, 1], "safe": [True, True, True, False, True],
                         "success": [True, False, True, False, False],
                         "min_dij": [1.2, 1.1, 1.05, 0.9, 1.3], "min_dim": [0.3, np.nan, 0.1, 0.2, 0.4]})


def test_sweep_success_bars_are_the_rates_of_each_level():
    df = _sweep_table()
    d = df["faults.delay_steps"].to_numpy()
    bins = {"faults.delay_steps": [("0", d == 0), ("1", d == 1)]}
    fig = sweep.success_rates(df, ["faults.delay_steps"], bins)
    ax = fig.axes[0]
    # safe at 0: 2/2, at 1: 2/3; safe and converged at 0: 1/2, at 1: 1/3
    assert _bar_heights(ax) == pytest.approx([1.0, 2 / 3, 0.5, 1 / 3])
    assert sorted(t.get_text() for t in ax.texts) == ["n=2", "n=3"]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0", "1"]


def test_sweep_margins_scatter_every_run():
    df = _sweep_table()
    x = df["faults.delay_steps"].to_numpy(dtype=float)
    fig = sweep.margins(df, ["faults.delay_steps"], {"faults.delay_steps": (x, None)})
    uav, obstacle = fig.axes[0].collections
    np.testing.assert_allclose(uav.get_offsets(), np.c_[x, df["min_dij"] - 1.0])
    np.testing.assert_allclose(np.asarray(obstacle.get_offsets())[:, 1], df["min_dim"])  # NaN where none


def test_save_with_close_closes_the_figure_even_when_a_write_fails(tmp_path):
    from repro.plotting import style

    fig, ax = style.new_figure()
    style.save(fig, tmp_path, "ok", formats=("png",), close=True)
    assert fig.number not in plt.get_fignums()
    fig, ax = style.new_figure()
    with pytest.raises(ValueError):
        style.save(fig, tmp_path, "bad", formats=("png", "no-such-format"), close=True)
    assert fig.number not in plt.get_fignums() and not list(tmp_path.glob("bad.no-such-format*"))
