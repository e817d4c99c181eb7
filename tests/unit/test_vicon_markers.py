"""Nexus marker trajectories read per (subject, marker), rigid-body fits, and qualified Tracker names.

Test files (written for this suite from the layout Nexus documents, not taken from any capture):

- ``nexus_marker_trajectories.csv``: a ``Trajectories`` section, 100 Hz, frames 101-120. Subject
  ``uav1`` carries 4 markers at body coordinates m1 (40, 0, 0), m2 (-20, 35, 0), m3 (-20, -35, 0),
  m4 (0, 0, 25) mm and moves as p = (1000 + 5k, 500, 800 + 2k) mm, yaw 0.02 k rad (k = frame -
  101); m2 is occluded in frames 105-108, m4 in 110-111, m1 and m3 in 115. ``uav2`` has two
  markers 100 mm apart (right occluded in frame 112); ``*12`` is an unlabelled trajectory. Cells
  are rounded to 0.01 mm.
- ``tracker_quaternion_qualified_names.csv``: a Tracker quaternion export whose name row reads
  ``Global Angle (Quaternion) NAME:NAME``.

Oracles: the generating motion above (independent of the reader), the file's cells read with the
csv module, and scipy's ``Rotation.align_vectors`` for the rigid-body fit.
"""

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from repro import cli
from repro.core.rigid_body import rigid_body_fit
from repro.io.vicon import read_vicon

DATA = Path(__file__).resolve().parents[1] / "data" / "vicon"
MARKERS = DATA / "nexus_marker_trajectories.csv"
LAYOUT_MM = np.array([[40, 0, 0], [-20, 35, 0], [-20, -35, 0], [0, 0, 25.0]])


def _truth(k):
    """Generating pose of uav1 at k = frame - 101: position [m] of the layout centroid and yaw [rad]."""
    psi = 0.02 * k
    rot = Rotation.from_euler("z", psi)
    p = np.array([1000 + 5 * k, 500, 800 + 2 * k]) / 1e3
    return p + rot.apply(LAYOUT_MM.mean(axis=0) / 1e3), psi


def test_every_marker_is_kept_with_the_file_values():
    log = read_vicon(MARKERS)
    rows = list(csv.reader(MARKERS.read_text().splitlines()))
    names = [n for n in rows[2][2:] if n]
    assert [f"{s}:{m}" if s else m for s, m in
            log.markers[["subject", "marker"]].drop_duplicates().itertuples(index=False)] == names
    for j, name in enumerate(names):  # every cell, occluded ones as NaN
        subject, _, marker = name.rpartition(":") if ":" in name else ("", "", name)
        got = log.markers[(log.markers["subject"] == subject) & (log.markers["marker"] == marker)]
        want = np.array([[float(c) if c else np.nan for c in (r[2 + 3 * j: 5 + 3 * j] + ["", "", ""])[:3]]
                         for r in rows[5:]]) / 1e3
        # mm -> m is one multiplication: equal to one rounding (2.2e-16 relative); NaN where occluded
        np.testing.assert_allclose(got[["x_m", "y_m", "z_m"]].to_numpy(), want, rtol=5e-16, atol=0)


def test_rigid_body_keeps_the_position_through_partial_occlusion():
    log = read_vicon(MARKERS)
    uav1 = log.frames[log.frames["subject"] == "uav1"]
    fits = log.rigid_bodies[log.rigid_bodies["subject"] == "uav1"]
    for (_, row), (_, fit) in zip(uav1.iterrows(), fits.iterrows(), strict=True):
        k = int(row["frame"]) - 101
        p, psi = _truth(k)
        if k == 14:  # frame 115: only 2 markers present, no pose can be fitted
            assert np.isnan(row[["x_m", "y_m", "z_m"]].to_numpy(float)).all() and fit["n_markers"] == 2
            continue
        # cells rounded to 0.01 mm: each coordinate is off by <= 5e-6 m, so the fitted centroid
        # by <= 5e-6 * sqrt(3) m; the angle by about that over the 35-40 mm lever arms (< 3e-4 rad)
        np.testing.assert_allclose(row[["x_m", "y_m", "z_m"]].to_numpy(float), p, atol=1e-5)
        q = fit[["qw", "qx", "qy", "qz"]].to_numpy(float)
        yaw = Rotation.from_quat(q[[1, 2, 3, 0]]).as_euler("ZYX")[0]
        assert abs(yaw - psi) < 1e-3
        assert fit["rms_residual_m"] < 1e-5
    assert log.gaps.set_index("subject").loc["uav1", "missing_fraction"] == pytest.approx(1 / 20)


def test_mean_mode_loses_the_frames_with_an_occluded_marker():
    frames = read_vicon(MARKERS, marker_pose="mean").frames
    missing = frames[(frames["subject"] == "uav1") & frames["x_m"].isna()]["frame"].tolist()
    assert missing == [105, 106, 107, 108, 110, 111, 115]  # every frame with any marker occluded


def test_two_markers_give_their_mean_where_both_are_present():
    frames = read_vicon(MARKERS).frames
    uav2 = frames[frames["subject"] == "uav2"].set_index("frame")
    np.testing.assert_allclose(uav2.loc[101, ["x_m", "y_m", "z_m"]].to_numpy(float), [-0.8, 0.3, 1.2])
    assert uav2.loc[[112], "x_m"].isna().all()


def _random_case(rng, n_markers, t):
    layout = rng.normal(size=(n_markers, 3)) * 0.05
    rots = Rotation.random(t, random_state=rng)
    p = rng.normal(size=(t, 3))
    y = p[None] + np.stack([rots.apply(m) for m in layout])  # (M, T, 3)
    return layout, rots, p, y


def test_fit_agrees_with_scipy_align_vectors_under_occlusion_and_noise():
    rng = np.random.default_rng(7)
    layout, rots, p, y = _random_case(rng, 5, 60)
    y = y + rng.normal(scale=1e-4, size=y.shape)
    y[rng.random(y.shape[:2]) < 0.3] = np.nan
    pos, quat, rms, n_used, ref = rigid_body_fit(y)
    present = np.isfinite(y).all(axis=-1)
    use = present[:, ref]
    body = y[use, ref] - y[use, ref].mean(axis=0)  # the reference layout, as documented
    checked = 0
    for t in range(y.shape[1]):
        k = present[use, t]
        if k.sum() < 3:
            assert np.isnan(quat[t]).all() or k.sum() == use.sum()
            continue
        yt, mt = y[use][k, t], body[k]
        r, _ = Rotation.align_vectors(yt - yt.mean(axis=0), mt - mt.mean(axis=0))
        p_ref = yt.mean(axis=0) - r.apply(mt.mean(axis=0))
        q_ref = r.as_quat()[[3, 0, 1, 2]]
        q_ref *= np.sign(q_ref[0])
        # two SVD-based least-squares solvers of the same problem: equal to rounding (1e-9 is
        # ~1e4 times the float error of 3x3 SVDs of well-conditioned 5-cm layouts)
        np.testing.assert_allclose(quat[t], q_ref, atol=1e-9)
        np.testing.assert_allclose(pos[t], p_ref, atol=1e-9)
        resid = yt - (p_ref + r.apply(mt))
        assert rms[t] == pytest.approx(np.sqrt((resid ** 2).sum(axis=1).mean()), rel=1e-6, abs=1e-12)
        checked += 1
    assert checked > 20


@pytest.mark.parametrize("planar", [False, True])
def test_noise_free_fit_recovers_the_motion_exactly(planar):
    """Also for a planar layout, whose cross-covariance has rank 2: there the unconstrained
    orthogonal fit may be a reflection, which the det correction must turn into the rotation."""
    rng = np.random.default_rng(3)
    layout, rots, p, y = _random_case(rng, 4, 30)
    if planar:
        layout[:, 2] = 0.0
        y = p[None] + np.stack([rots.apply(m) for m in layout])
    pos, quat, rms, _, ref = rigid_body_fit(y)
    # body frame = world axes at the reference frame, origin at the layout centroid
    rel = rots * rots[ref].inv()
    truth_pos = p + rots.apply(layout.mean(axis=0))
    np.testing.assert_allclose(pos, truth_pos, atol=1e-12)
    q = quat[:, [1, 2, 3, 0]]
    assert np.all((Rotation.from_quat(q) * rel.inv()).magnitude() < 1e-9)
    assert np.nanmax(rms) < 1e-12


def test_collinear_markers_fix_no_orientation():
    y = np.zeros((3, 4, 3))
    y[:, :, 0] = np.array([0.0, 0.05, 0.1])[:, None]  # three markers on the x axis
    pos, quat, rms, _, _ = rigid_body_fit(y)
    assert np.isnan(quat).all() and np.isnan(rms).all()
    np.testing.assert_allclose(pos, np.tile([0.05, 0, 0], (4, 1)))  # all present: their mean


def test_qualified_tracker_names_give_the_subject_name():
    log = read_vicon(DATA / "tracker_quaternion_qualified_names.csv")
    assert log.subjects == ("cf7", "drone B") and log.rotation == "quaternion"
    first = log.frames[log.frames["subject"] == "drone B"].iloc[0]
    np.testing.assert_allclose(first[["qw", "qz"]].to_numpy(float), [2 ** -0.5, 2 ** -0.5], atol=1e-7)


def test_replay_writes_markers_and_the_fit_residual(tmp_path, capsys):
    assert cli.main(["replay", str(MARKERS), "--out", str(tmp_path), "--no-figures"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    fit = summary["log"]["rigid_bodies"]["uav1"]
    assert fit["frames_fitted"] == 19 and fit["max_rms_residual_m"] < 1e-5 and fit["reference_frame"] == 101
    assert {m["marker"] for m in summary["log"]["markers"]} == {"m1", "m2", "m3", "m4", "left", "right", "*12"}
    assert (tmp_path / "markers.csv").read_text().count("\n") == 1 + 7 * 20
    assert "rigid_bodies.csv" in summary["files"]
