"""Structure tests of the figure functions and of ``repro figures`` (artists, not pixels).

One tiny closed loop (the short hexagon, 2 s) is simulated once for the module; the figures are
checked against the arrays they were drawn from and against facts of docs/scenarios.md#topologies (roots, edge
counts), never against stored images.
"""

import dataclasses
import subprocess
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

from repro.cli import main  # noqa: E402
from repro.core.analysis import RunMetrics, run_metrics  # noqa: E402
from repro.errors import ConfigError  # noqa: E402
from repro.experiments.claims_report import write_report  # noqa: E402
from repro.io.config import load_scenario
from repro.io.manifest import load_manifest, select  # noqa: E402
from repro.io.results import save_run  # noqa: E402
from repro.plotting import figures as F  # noqa: E402
from repro.plotting import style  # noqa: E402
from repro.plotting.kinds import KINDS, PER_RUN  # noqa: E402
from repro.sim.simulate import simulate  # noqa: E402
from repro.solvers.osqp_backend import make_backend  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TINY = {"sim.duration": 2.0, "scenario.snapshot_times": [0.0, 1.0, 2.0]}


@pytest.fixture(scope="module")
def tiny():
    s = load_scenario(CONFIGS / "hexagon_short.toml", overrides=TINY)
    res = simulate(s, make_backend)
    return s, res, run_metrics(s, res.t, res.x, res.z, res.z_v, res.phase)


@pytest.fixture(scope="module")
def paper_scenarios():
    return tuple(load_scenario(CONFIGS / f"scenarios/{name}.toml") for name in ("hexagon", "letters"))


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _xy(line):
    return np.column_stack([line.get_xdata(), line.get_ydata()])


# --------------------------------------------------------------------------------------------------
# style


def test_save_writes_pdf_and_png_and_no_temporaries(tmp_path):
    fig, ax = style.new_figure()
    ax.plot([0, 1], [0, 1])
    paths = style.save(fig, tmp_path / "out", "stem")
    assert [p.name for p in paths] == ["stem.pdf", "stem.png"]
    assert paths[0].read_bytes()[:5] == b"%PDF-"
    assert paths[1].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(paths[1]) as im:  # 3.5 in wide at 200 dpi, minus the tight bounding box
        assert 0.6 * 3.5 * style.PNG_DPI < im.size[0] <= 3.5 * style.PNG_DPI
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["stem.pdf", "stem.png"]


def test_uav_colours_are_fixed_and_distinct():
    # "fixed": UAV index 3 is tab10's fourth colour (#d62728) in every figure, and the cycle wraps after 10
    np.testing.assert_allclose(style.uav_color(3)[:3], matplotlib.colors.to_rgb("#d62728"), atol=1e-12)
    assert style.uav_color(13) == style.uav_color(3) and style.uav_colors(9)[3] == style.uav_color(3)
    assert len(set(style.uav_colors(10))) == 10
    assert matplotlib.get_backend().lower() == "agg"


# --------------------------------------------------------------------------------------------------
# fig:Topology


def test_topology_has_one_arrow_per_edge_and_the_spec_roots(paper_scenarios):
    hexagon, letters = paper_scenarios
    plot = F.topology([hexagon, letters])
    assert [ax.get_title().split()[0] for ax in plot.axes] == ["hexagon", "M", "A", "S"]
    phases = [hexagon.phases[0], *letters.phases]
    for ax, ph in zip(plot.axes, phases, strict=True):
        gids = sorted(p.get_gid() for p in ax.patches if (p.get_gid() or "").startswith("edge"))
        assert gids == sorted(f"edge {s}->{d}" for s, d in ph.edges)
    assert len(plot.artists["arrows"]) == 12 + 14 + 16 + 14  # docs/scenarios.md#topologies edge lists
    # docs/scenarios.md#topologies: the root is UAV 4 (hexagon centre) and UAV 5 in every letter, at offset (0, 0)
    roots = plot.artists["roots"]
    assert len(roots) == 4
    assert all(np.allclose(_xy(r), 0.0) for r in roots)
    assert [r.get_color() for r in roots] == [style.uav_color(3)] + [style.uav_color(4)] * 3
    assert len(plot.artists["labels"]) == 7 + 3 * 9
    assert "docs/scenarios.md#topologies" in plot.artists["note"][0].get_text()


# --------------------------------------------------------------------------------------------------
# fig:UAV_Traj


def test_trajectories_draw_each_path_obstacle_and_snapshot(tiny):
    s, res, m = tiny
    plot = F.trajectories(s, res, m)
    ax = plot.axes[0]
    assert len(plot.artists["paths"]) == s.n_agents
    for i, line in enumerate(plot.artists["paths"]):
        np.testing.assert_array_equal(_xy(line), res.x[:, i, :2])
        assert line.get_color() == style.uav_color(i)
    obs = s.obstacles_array()
    assert [c.get_radius() for c in plot.artists["obstacles"]] == list(obs[:, 2])
    inflated = [c.get_radius() for c in plot.artists["inflated"]]
    np.testing.assert_allclose(inflated, obs[:, 2] + s.scenario.r_uav)
    bodies = plot.artists["bodies"]
    assert len(bodies) == 3 * s.n_agents  # snapshots at 0, 1 and 2 s
    # Theta/2 bodies: two of them overlap exactly when d_ij < 1
    assert (bodies[0].width, bodies[0].height) == pytest.approx(s.nmpc.theta[:2])
    np.testing.assert_allclose([b.center for b in bodies[-s.n_agents:]], res.x[-1, :, :2])
    assert len(plot.artists["shapes"]) == 3 * len(s.phases[0].polylines)
    assert ax.get_aspect() == 1.0
    assert ax.get_xlabel() == "$x$ [m]" and ax.get_ylabel() == "$y$ [m]"


def test_paper_trajectories_wraps_a_long_run_into_rows(tiny):
    s, res, m = tiny
    stretched = dataclasses.replace(res, x=res.x * np.array([60.0, 1, 1, 1, 1, 1, 1, 1, 1]))  # > 100 m
    wide = dataclasses.replace(s, scenario=dataclasses.replace(s.scenario, p_max=(200.0, 7.0, 3.5)))
    plot = F.paper_trajectories([(s, res, m), (wide, stretched, m)])
    x, obs = stretched.x[..., 0], s.obstacles_array()
    right = max(x.max(), (obs[:, 0] + obs[:, 2]).max() + s.scenario.r_uav)
    extent = right - min(x.min(), 0) + 2  # 1 m margins on both sides
    rows = int(np.ceil(extent / 50.0))  # wrapped into rows of at most 50 m
    assert rows >= 2 and len(plot.axes) == 1 + rows
    assert f"part {rows}/{rows}" in plot.axes[-1].get_title(loc="left")
    assert plot.axes[1].get_xlim()[0] == pytest.approx(min(x.min(), 0) - 1)


# --------------------------------------------------------------------------------------------------
# time series


def test_safe_distance_thresholds_and_data(tiny):
    s, res, m = tiny
    plot = F.safe_distance(s, res, m)
    (pair,), (obs,), (clear,) = plot.artists["pair"], plot.artists["obs"], plot.artists["clearance"]
    np.testing.assert_array_equal(pair.get_ydata(), m.min_dij)
    np.testing.assert_array_equal(obs.get_ydata(), m.min_dim)
    np.testing.assert_array_equal(clear.get_ydata(), m.min_clearance)
    assert list(plot.artists["pair_threshold"][0].get_ydata()) == [1.0, 1.0]
    assert list(plot.artists["obs_threshold"][0].get_ydata()) == [0.0, 0.0]
    assert plot.artists["pair_threshold"][0].get_linestyle() == "--"
    assert plot.axes[1].get_xlabel() == "time $t$ [s]"
    assert "[m]" in plot.axes[1].get_ylabel()


def test_formation_error_is_eps_f_on_a_log_axis(tiny):
    s, res, m = tiny
    plot = F.formation_error(s, res, m)
    np.testing.assert_array_equal(plot.artists["eps_f"][0].get_ydata(), m.eps_f)
    assert plot.axes[0].get_yscale() == "log"
    # C8 tolerance: 0.05 m per edge of the active graph (12 hexagon edges)
    np.testing.assert_allclose(plot.artists["tolerance"][0].get_ydata(), 0.05 * 12)


def test_velocity_error_has_one_line_per_uav(tiny):
    s, res, m = tiny
    plot = F.velocity_error(s, res, m)
    lines = plot.artists["uav_lines"]
    assert len(lines) == s.n_agents
    for i, line in enumerate(lines):
        eps_v = np.linalg.norm(res.x[:, i, 3:6] - s.scenario.v_star, axis=1)  # recomputed from the states
        np.testing.assert_array_equal(line.get_ydata(), eps_v)
        assert line.get_label() == f"UAV {i + 1}" and line.get_color() == style.uav_color(i)


def _synthetic_metrics(s, t, min_dim):
    n = s.n_agents
    z1, zn = np.zeros_like(t), np.zeros((t.size, n))
    return RunMetrics(t=t, min_dij=z1 + 2, min_dim=min_dim, min_clearance=min_dim + 0.3, eps_f=z1 + 1,
                        eps_f_per_edge=z1 + 0.1, eps_v=zn + 0.1, track_p=zn, track_v=zn,
                        max_pair_offset_error=z1, speed=zn)


def test_contact_windows_and_phase_switches_are_marked(paper_scenarios):
    _, letters = paper_scenarios
    t = np.round(np.arange(0, 1801) * 0.05, 10)
    # d_im below 1.5 m exactly on [10, 20] and [40, 45] s
    min_dim = np.where(((t >= 10) & (t <= 20)) | ((t >= 40) & (t <= 45)), 0.2, 5.0)
    m = _synthetic_metrics(letters, t, min_dim)
    assert F.contact_windows(m) == [(10.0, 20.0), (40.0, 45.0)]
    fig, ax = plt.subplots()
    marks = F.mark_events(ax, letters, m)
    assert len(marks["windows"]) == 2
    vlines = [a for a in marks["switches"] if isinstance(a, matplotlib.lines.Line2D)]
    assert [v.get_xdata()[0] for v in vlines] == [27.0, 54.0]  # docs/scenarios.md#timeline switch times M->A, A->S
    no_obstacles = _synthetic_metrics(letters, t, np.full(t.size, np.inf))
    assert F.contact_windows(no_obstacles) == []


# --------------------------------------------------------------------------------------------------
# crossing ablation, animation


def test_crossing_ablation_title_states_the_finding(tiny):
    s, res, m = tiny
    colliding = dataclasses.replace(m, min_dij=np.minimum(m.min_dij, 0.5))
    res_all = dataclasses.replace(res, n_reciprocal=res.n_reciprocal + 2)
    plot = F.crossing_ablation({"first": (s, res, colliding), "all": (s, res_all, m)})
    assert len(plot.artists["min_dij"]) == 2 and len(plot.artists["reciprocal"]) == 2
    assert list(plot.artists["threshold"][0].get_ydata()) == [1.0, 1.0]
    title = plot.artists["title"][0].get_text()
    assert "but collides (min $d_{ij}$ 0.50)" in title
    assert f'"all" stays safe ({m.min_dij.min():.2f})' in title
    mean_first, mean_all = res.n_reciprocal.mean(), res.n_reciprocal.mean() + 2
    assert (f"{mean_all / mean_first:.1f}× fewer" if mean_first > 0 else "uses no reciprocal") in title
    np.testing.assert_allclose(plot.artists["reciprocal"][1].get_ydata(), res_all.n_reciprocal.mean(axis=1))


def test_animate_writes_a_gif_with_the_requested_frames(tiny, tmp_path):
    s, res, _ = tiny
    paths = F.animate(s, res, tmp_path / "anim.gif", max_frames=5)
    assert paths[0] == tmp_path / "anim.gif"
    with Image.open(paths[0]) as im:
        assert im.n_frames == 5
    assert not list(tmp_path.glob(".*"))  # no temporary left behind


def _frames(path):
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB"), dtype=int))
    return out


@pytest.mark.parametrize("window_m", [1e3, 3.0])  # a still camera (blitted frames) and a moving one
def test_animation_frames_are_the_drawing_of_each_step(tiny, tmp_path, window_m):
    """Frames drawn by blitting equal full redraws, pixel for pixel (a panning window redraws only what moves, in
    matplotlib's order); every frame of a moving window differs from the last (the UAVs move)."""
    import matplotlib.pyplot as plt

    s, res, _ = tiny
    fast = _frames(F.animate(s, res, tmp_path / "fast.gif", max_frames=6, window_m=window_m)[0])
    full = _frames(F.animate(s, res, tmp_path / "full.gif", max_frames=6, window_m=window_m, blit=False)[0])
    assert len(fast) == len(full) == 6
    for a, b in zip(fast, full, strict=True):
        np.testing.assert_array_equal(a, b)
    assert all(np.abs(fast[k + 1] - fast[k]).max() > 100 for k in range(5))
    assert fast[0][2, 2].min() >= 250  # the background stays white
    plt.close("all")


# --------------------------------------------------------------------------------------------------
# manifest and command


def test_the_real_manifest_loads_and_resolves(tmp_path):
    man = load_manifest(CONFIGS / "figures.toml")
    assert set(man.runs) == {"hexagon", "letters", "letters_first", "hardware", "crossing_first",
                             "crossing_all"}
    stems = {f.stem for f in man.figures}
    assert {"fig_Topology", "fig_UAV_Traj", "fig_safe_distance", "fig_formation_error",
            "fig_velocity_tracking_error", "fig_crossing_ablation", "anim_hexagon", "anim_letters"} <= stems
    spec = man.runs
    modes = {name: load_scenario(spec[name].config, overrides=list(spec[name].overrides)).nmpc.reciprocal_mode
             for name in ("crossing_first", "crossing_all", "letters_first")}
    assert modes == {"crossing_first": "first", "crossing_all": "all", "letters_first": "first"}
    figs, runs = select(man, ["fig_crossing_ablation"])
    assert [f.stem for f in figs] == ["fig_crossing_ablation"] and runs == {"crossing_first", "crossing_all"}
    figs, runs = select(man, ["hexagon"])
    assert {f.stem for f in figs} == {"anim_hexagon"} and runs == {"hexagon"}
    (replay,) = [f for f in man.figures if f.uses == "log"]  # the hardware figures come from the replayed log
    assert replay.log.is_file() and replay.replay_config.is_file() and replay.runs == ()


@pytest.mark.parametrize("figure, message", [
    ('kind = "nope"\nruns = ["a"]', r"m\.toml: figures\[0\]\.kind: expected one of 'topology', .*, got 'nope'"),
    ('kind = "trajectories"\nruns = ["b"]',
     r"figures\[0\]\.runs: expected names defined in \[\[runs\]\] \(a\), got \['b'\]"),
    ('kind = "trajectories"\nruns = ["a"]\ncolour = "red"',
     r"m\.toml: figures\[0\]: unknown key 'colour'; allowed: about, kind"),
])
def test_manifest_errors_name_the_problem(tmp_path, figure, message):
    text = f'[[runs]]\nname = "a"\nconfig = "x.toml"\n\n[[figures]]\nstem = "f"\n{figure}\n'
    (tmp_path / "m.toml").write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_manifest(tmp_path / "m.toml")


def test_cli_draws_the_per_run_figures_of_a_saved_run(tiny, tmp_path, capsys):
    s, res, _ = tiny
    run_dir = save_run(tmp_path / "tiny", res, s)
    out = tmp_path / "figs"
    assert main(["figures", str(run_dir), "--out", str(out), "--no-anim"]) == 0
    written = sorted(p.name for p in out.iterdir())
    expected = sorted(f"tiny_{suffix}.{ext}" for suffix, kind in PER_RUN if kind != "animation"
                      for ext in ("pdf", "png"))
    assert written == expected
    text = capsys.readouterr().out
    assert "tiny_traj" in text and "total wall time" in text


def test_cli_all_reuses_a_finished_run_from_the_manifest(tiny, tmp_path, capsys):
    s, res, _ = tiny
    save_run(tmp_path / "results" / "tiny", res, s)  # the same resolved config: nothing is simulated
    sets = ", ".join(f'"{k}={v}"' for k, v in TINY.items())
    config = (CONFIGS / "hexagon_short.toml").as_posix()
    (tmp_path / "m.toml").write_text(
        f'[[runs]]\nname = "tiny"\nconfig = "{config}"\nset = [{sets}]\n\n'
        '[[figures]]\nstem = "fig_safe_distance"\nkind = "safe_distance"\nruns = ["tiny"]\n')
    code = main(["figures", "--all", "--manifest", str(tmp_path / "m.toml"), "--out", str(tmp_path / "figs"),
                 "--results", str(tmp_path / "results"), "--no-progress"])
    assert code == 0
    assert "reused" in capsys.readouterr().out
    written = {p.name for p in (tmp_path / "figs").iterdir()}
    assert written == {"fig_safe_distance.pdf", "fig_safe_distance.png"}


def test_cli_all_draws_figures_on_worker_processes_in_manifest_order(tiny, tmp_path, capsys):
    """With --jobs 2 the figures are drawn by two worker processes; the table lists them in the
    manifest's order (not the order they finish in) and every file is written."""
    s, res, _ = tiny
    save_run(tmp_path / "results" / "tiny", res, s)
    sets = ", ".join(f'"{k}={v}"' for k, v in TINY.items())
    config = (CONFIGS / "hexagon_short.toml").as_posix()
    (tmp_path / "m.toml").write_text(
        f'[[runs]]\nname = "tiny"\nconfig = "{config}"\nset = [{sets}]\n\n'
        '[[figures]]\nstem = "fig_z_formation"\nkind = "formation_error"\nruns = ["tiny"]\n\n'
        '[[figures]]\nstem = "fig_a_safe"\nkind = "safe_distance"\nruns = ["tiny"]\n')
    code = main(["figures", "--all", "--manifest", str(tmp_path / "m.toml"), "--out", str(tmp_path / "figs"),
                 "--results", str(tmp_path / "results"), "--no-progress", "--jobs", "2"])
    assert code == 0
    text = capsys.readouterr().out
    assert text.index("fig_z_formation ") < text.index("fig_a_safe ")
    written = {p.name for p in (tmp_path / "figs").iterdir()}
    assert written == {f"{stem}.{ext}" for stem in ("fig_z_formation", "fig_a_safe") for ext in ("pdf", "png")}


def test_report_is_written_through_the_claims_module(tmp_path):
    # no saved runs under results_root: the run-based claims are reported as not evaluated, the rest are
    path = write_report(tmp_path / "REPORT.md", {}, config_root=CONFIGS, results_root=tmp_path / "no_runs",
                            claims_path=CONFIGS.parent / "paper_check" / "claims.toml")
    text = path.read_text()
    assert "| C1 |" in text and "| C6 |" in text and "| C20 |" in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["REPORT.md"]


def test_cli_needs_either_a_run_dir_or_all(tmp_path, capsys):
    assert main(["figures", "--out", str(tmp_path)]) == 2
    assert "either a RUN_DIR" in capsys.readouterr().err


def test_command_module_does_not_import_matplotlib():
    # repro.cli imports every command to build its parser: `repro check` must not pay for matplotlib
    code = "import sys, repro.cli.figures; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def _stacked_in_z(s, res):
    """The tiny run with UAVs alternately 0.45 m above and below, and offsets that say so."""
    dz = np.where(np.arange(s.n_agents) % 2 == 0, 0.45, -0.45)
    phases = tuple(dataclasses.replace(ph, offsets=tuple((ox, oy, oz + dz[i]) for i, (ox, oy, oz)
                                                         in enumerate(ph.offsets))) for ph in s.phases)
    x = res.x.copy()
    x[..., 2] += dz
    return dataclasses.replace(s, phases=phases), dataclasses.replace(res, x=x)


def test_trajectories_add_a_side_view_for_formations_with_z_offsets(tiny):
    s, res, m = tiny
    assert not F.has_z_offsets(s) and len(F.trajectories(s, res, m).axes) == 1  # flat: top view only
    s3, res3 = _stacked_in_z(s, res)
    assert F.has_z_offsets(s3)
    plot = F.trajectories(s3, res3, m)
    top, side = plot.axes
    assert side.get_ylabel() == "$z$ [m]" and side.get_xlabel() == "$x$ [m]"
    for i, line in enumerate(plot.artists["side_paths"]):
        np.testing.assert_array_equal(_xy(line), res3.x[:, i, [0, 2]])
    bodies = plot.artists["side_bodies"]
    assert len(bodies) == 3 * s.n_agents
    assert (bodies[0].width, bodies[0].height) == pytest.approx((s.nmpc.theta[0], s.nmpc.theta[2]))
    np.testing.assert_allclose([b.center for b in bodies[-s.n_agents:]], res3.x[-1][:, [0, 2]])
    # a pair 0.9 m apart in z: the x-z sections of the Theta/2 bodies (half-height 0.36 m) are apart
    centers = np.array([b.center for b in bodies[-s.n_agents:]])
    assert abs(centers[0, 1] - centers[1, 1]) > s.nmpc.theta[2]


def test_paper_trajectories_add_a_side_row_for_z_offsets(tiny):
    s, res, m = tiny
    s3, res3 = _stacked_in_z(s, res)
    plot = F.paper_trajectories([(s3, res3, m)])
    assert len(plot.axes) == 2 and plot.axes[1].get_title(loc="left") == "side view"
    assert len(plot.artists["side_paths"]) == s.n_agents


def test_every_manifest_kind_has_a_drawing_routine_and_no_more():
    # the manifest (repro.io.manifest) validates kinds by name; repro.plotting.kinds holds the routines: the two
    # must agree
    from repro.io.manifest import FIGURE_KINDS

    assert set(KINDS) == set(FIGURE_KINDS) and len(FIGURE_KINDS) == len(set(FIGURE_KINDS))
