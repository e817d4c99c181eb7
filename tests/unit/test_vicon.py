"""Tests of the Vicon reader and writer (repro.io.vicon, vicon_sections, vicon_poses, vicon_write): layouts and
quirks, error messages, gap filling, and the write -> read round trip. The orientation conversions are tested in
test_rotations.py."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.spatial.transform import Rotation

from repro.core.rotations import quaternion_from_rotvec
from repro.errors import ConfigError, DataFormatError, ShapeError
from repro.io import vicon_sections
from repro.io.vicon import FRAME_COLUMNS, GAP_COLUMNS, TRAJECTORY_CSV_COLUMNS, interpolate_gaps, read_vicon
from repro.io.vicon_write import gaps_to_csv, to_trajectories_csv, write_vicon

DATA = Path(__file__).resolve().parents[1] / "data" / "vicon"
TRACKER_DEG = DATA / "tracker_helical_deg.csv"
TRACKER_QUAT = DATA / "tracker_quaternion.csv"
TRACKER_1234 = DATA / "tracker_single_start1234.csv"
NEXUS = DATA / "nexus_devices_trajectories_segments.csv"

# The fixtures hold decimal numbers such as 1500.25 mm. Parsing and the mm -> m scaling are
# exact to within a few ulp, and sin/cos of 45 deg come out to within 1e-16, so 1e-12 is loose.
EXACT = 1e-12
# write_vicon writes 10 significant digits, a relative error of at most 5e-10. Positions up to
# 10 m (1e4 mm) are then off by at most 5e-9 m. Helical components up to pi rad (180 deg) are
# off by at most 1.6e-9 rad, which moves a quaternion by at most half that. Quaternion
# components (|.| <= 1) are off by at most 5e-10. So 1e-8 bounds every case.
ROUND_TRIP = 1e-8


def _write(tmp_path: Path, text: str | bytes, name: str = "export.csv") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_bytes(text.encode("utf-8"))
    return path


def _quat_close(a, b, tol):
    """Quaternions equal up to sign (q and -q are the same rotation), row-wise."""
    a, b = np.asarray(a), np.asarray(b)
    err = np.minimum(np.abs(a - b).max(axis=-1), np.abs(a + b).max(axis=-1))
    return bool((err <= tol).all())


def _subject(log, name):
    return log.frames[log.frames["subject"] == name].reset_index(drop=True)


# --------------------------------------------------------------------------------------------------
# The fixture files, values worked out by hand


def test_tracker_helical_degrees_fixture():
    log = read_vicon(TRACKER_DEG)
    assert (log.format, log.rate_hz) == ("tracker", 100.0)
    assert (log.pose_section, log.rotation) == ("Objects", "helical")
    assert log.section_names == ("Objects",)
    assert log.subjects == ("cf1", "cf2")
    assert list(log.frames.columns) == list(FRAME_COLUMNS)
    cf1, cf2 = _subject(log, "cf1"), _subject(log, "cf2")
    np.testing.assert_array_equal(cf1["frame"], [1, 2, 3, 4, 5])
    np.testing.assert_allclose(cf1["time_s"], [0.01, 0.02, 0.03, 0.04, 0.05], atol=EXACT)
    np.testing.assert_allclose(cf1[["x_m", "y_m", "z_m"]].iloc[0], [-1.0005, 1.50025, 1.0], atol=EXACT)
    # RZ = 90 deg helical: a quarter turn about z, q = (cos 45, 0, 0, sin 45)
    h = math.sqrt(0.5)
    np.testing.assert_allclose(cf1[["qw", "qx", "qy", "qz"]], np.tile([h, 0, 0, h], (5, 1)), atol=EXACT)
    # cf2: empty cells in frames 2-3 are occlusions; RX = 10 deg afterwards
    assert cf2[["x_m", "qw"]].iloc[1:3].isna().all().all()
    a = math.radians(5.0)
    np.testing.assert_allclose(cf2[["qw", "qx", "qy", "qz"]].iloc[3], [math.cos(a), math.sin(a), 0, 0],
                               atol=EXACT)
    gaps = log.gaps.set_index("subject")
    assert list(log.gaps.columns) == list(GAP_COLUMNS)
    assert gaps.loc["cf1", "n_gaps"] == 0 and gaps.loc["cf1", "missing_s"] == 0
    assert gaps.loc["cf2", "n_gaps"] == 1
    assert gaps.loc["cf2", "longest_gap_s"] == pytest.approx(0.02, abs=EXACT)
    assert gaps.loc["cf2", "missing_s"] == pytest.approx(0.02, abs=EXACT)
    assert gaps.loc["cf2", "missing_fraction"] == pytest.approx(0.4, abs=EXACT)


def test_nexus_prefers_segments_and_skips_devices_at_ten_times_the_rate():
    log = read_vicon(NEXUS)
    assert log.format == "nexus"
    assert log.section_names == ("Devices", "Trajectories", "Segments")
    assert log.pose_section == "Segments" and log.rotation == "helical"
    assert log.subjects == ("cf1", "cf2")
    cf1, cf2 = _subject(log, "cf1"), _subject(log, "cf2")
    np.testing.assert_array_equal(cf1["frame"], [1, 2, 3])  # the Devices rows (30 of them) are skipped
    np.testing.assert_allclose(cf1["x_m"], [1.0, 1.001, 1.002], atol=EXACT)
    h = math.sqrt(0.5)
    np.testing.assert_allclose(cf2[["qw", "qx", "qy", "qz"]].iloc[2], [h, h, 0, 0], atol=EXACT)
    assert cf2.iloc[1][["x_m", "y_m", "z_m", "qw"]].isna().all()


def test_nexus_without_segments_uses_marker_means(tmp_path):
    text = NEXUS.read_text()
    text = text[: text.index("\nSegments")]  # drop the Segments section
    log = read_vicon(_write(tmp_path, text))
    assert log.pose_section == "Trajectories" and log.rotation == "none"
    assert log.subjects == ("cf1", "cf2")  # the unlabelled trajectory '*7' is not a subject
    cf1, cf2 = _subject(log, "cf1"), _subject(log, "cf2")
    # cf1 = mean of m1 and m2 where both are present; m2 is occluded at frame 3
    np.testing.assert_allclose(cf1[["x_m", "y_m", "z_m"]].iloc[:2], [[1.0, 1.5, 1.0], [1.001, 1.5, 1.0]],
                               atol=EXACT)
    assert cf1.iloc[2][["x_m", "y_m", "z_m"]].isna().all()
    np.testing.assert_allclose(cf2["x_m"].iloc[[0, 2]], [-1.0, -0.998], atol=EXACT)
    assert log.frames[["qw", "qx", "qy", "qz"]].isna().all().all()  # markers carry no orientation


def test_tracker_quaternion_fixture_is_reordered_normalised_and_canonical():
    log = read_vicon(TRACKER_QUAT)
    assert log.rotation == "quaternion"
    q = log.frames[["qw", "qx", "qy", "qz"]].to_numpy()
    h = math.sqrt(0.5)
    # file order RX,RY,RZ,RW = (x, y, z, w); row 2 is (0,0,0,2), row 3 is minus row 1
    np.testing.assert_allclose(q, [[h, 0, 0, h], [1, 0, 0, 0], [h, 0, 0, h]], atol=EXACT)


def test_export_starting_at_frame_1234_with_frame_number_only_rows():
    log = read_vicon(TRACKER_1234)
    assert log.start_frame == 1234 and log.n_frames == 5
    assert log.t0 == pytest.approx(12.34, abs=EXACT)
    np.testing.assert_allclose(log.frames["time_s"], [12.34, 12.35, 12.36, 12.37, 12.38], atol=EXACT)
    np.testing.assert_allclose(log.times(from_t0=True), [0, 0.01, 0.02, 0.03, 0.04], atol=EXACT)
    np.testing.assert_allclose(log.frames_from_t0()["time_s"], [0, 0.01, 0.02, 0.03, 0.04], atol=EXACT)
    assert log.frames["x_m"].isna().tolist() == [False, True, True, False, False]
    assert log.gaps.loc[0, "n_gaps"] == 1
    assert log.gaps.loc[0, "longest_gap_s"] == pytest.approx(0.02, abs=EXACT)
    t, pos, quat = log.to_arrays(from_t0=True)
    assert pos.shape == (5, 1, 3) and quat.shape == (5, 1, 4) and t.shape == (5,)
    np.testing.assert_allclose(pos[0, 0], [0.1, 0.2, 0.3], atol=EXACT)
    # RZ = 0.5 rad helical
    np.testing.assert_allclose(quat[0, 0], [math.cos(0.25), 0, 0, math.sin(0.25)], atol=EXACT)


def test_frames_absent_from_the_file_count_as_missing(tmp_path):
    lines = TRACKER_1234.read_text().splitlines()
    text = "\n".join(lines[:5] + ["10,0,0,0,0,1,2,3", "13,0,0,0,0,4,5,6"]) + "\n"
    log = read_vicon(_write(tmp_path, text))
    np.testing.assert_array_equal(log.frames["frame"], [10, 11, 12, 13])
    assert log.frames["x_m"].isna().tolist() == [False, True, True, False]


def test_subjects_with_several_segments_are_keyed_subject_colon_segment(tmp_path):
    text = "\n".join([
        "Segments",
        "100",
        ",,Body:Root,,,,,,Body:Arm,,,,,,cf1:cf1,,,,,,",
        "Frame,Sub Frame" + ",RX,RY,RZ,TX,TY,TZ" * 3,
        "," + ",deg,deg,deg,mm,mm,mm" * 3,
        "1,0" + ",0,0,0,1,2,3" * 3,
        "",
    ])
    assert read_vicon(_write(tmp_path, text)).subjects == ("Body:Root", "Body:Arm", "cf1")
    duplicated = text.replace("Body:Arm", "Body:Root")
    with pytest.raises(DataFormatError, match=r":3: expected unique subject names, got 'Body:Root' twice"):
        read_vicon(_write(tmp_path, duplicated, "duplicated.csv"))


def test_subject_selection_keeps_file_order():
    log = read_vicon(TRACKER_DEG, subjects=["cf2"])
    assert log.subjects == ("cf2",) and set(log.frames["subject"]) == {"cf2"}


# --------------------------------------------------------------------------------------------------
# Real-world quirks: each variant must read exactly like the clean file


def _trailing_commas(t, delim=","):
    return "\n".join(line + delim for line in t.split("\n"))


QUIRKS = {
    "utf8_bom": lambda t: "\ufeff" + t,
    "crlf": lambda t: t.replace("\n", "\r\n"),
    "cr_only": lambda t: t.replace("\n", "\r"),
    "trailing_commas": _trailing_commas,
    "blank_last_lines": lambda t: t + "\n\n",
    "blank_first_lines": lambda t: "\n\n" + t,
    "semicolon": lambda t: t.replace(",", ";"),
    "semicolon_decimal_comma": lambda t: t.replace(",", ";").replace(".", ","),
    "tab": lambda t: t.replace(",", "\t"),
    "frame_and_sub_frame_only_rows": lambda t: t.replace("2,0,0,0,90,-999.5,1500.25,1000,,,,,,", "2,0"),
    "all_at_once": lambda t: (
        "\ufeff" + _trailing_commas(t.replace(",", ";"), ";").replace("\n", "\r\n") + "\r\n"
    ),
}


@pytest.mark.parametrize("quirk", sorted(QUIRKS))
def test_quirk_variants_read_like_the_clean_tracker_file(tmp_path, quirk):
    clean = read_vicon(TRACKER_DEG)
    text = QUIRKS[quirk](TRACKER_DEG.read_text())
    if quirk == "frame_and_sub_frame_only_rows":
        assert "\n2,0\n" in text  # the transform did apply; cf1 is then missing at frame 2
    log = read_vicon(_write(tmp_path, text))
    expected = clean.frames.copy()
    if quirk == "frame_and_sub_frame_only_rows":
        expected.loc[(expected["subject"] == "cf1") & (expected["frame"] == 2), FRAME_COLUMNS[3:]] = np.nan
    pd.testing.assert_frame_equal(log.frames, expected, check_exact=False, atol=EXACT, rtol=0)


@pytest.mark.parametrize("quirk", ["utf8_bom", "crlf", "trailing_commas", "blank_last_lines", "semicolon"])
def test_quirk_variants_read_like_the_clean_nexus_file(tmp_path, quirk):
    clean = read_vicon(NEXUS)
    log = read_vicon(_write(tmp_path, QUIRKS[quirk](NEXUS.read_text())))
    assert log.section_names == clean.section_names
    pd.testing.assert_frame_equal(log.frames, clean.frames, check_exact=False, atol=EXACT, rtol=0)


def test_euler_reading_is_opt_in(tmp_path):
    lines = TRACKER_1234.read_text().splitlines()
    text = "\n".join(lines[:5] + ["1,0,0.1,0.2,0.3,0,0,0"]) + "\n"
    path = _write(tmp_path, text)
    helical = read_vicon(path).frames[["qw", "qx", "qy", "qz"]].to_numpy()[0]
    euler = read_vicon(path, rotation="euler_xyz").frames[["qw", "qx", "qy", "qz"]].to_numpy()[0]
    assert _quat_close(helical, Rotation.from_rotvec([0.1, 0.2, 0.3]).as_quat(scalar_first=True), EXACT)
    assert _quat_close(euler, Rotation.from_euler("XYZ", [0.1, 0.2, 0.3]).as_quat(scalar_first=True), EXACT)
    with pytest.raises(ConfigError):
        read_vicon(path, rotation="zyx")


# --------------------------------------------------------------------------------------------------
# Bad input: one-line "<file>:<line>: expected ..., got ..." messages


def _lines(path=TRACKER_DEG):
    return path.read_text().splitlines()


def _join(lines):
    return "\n".join(lines) + "\n"


def _replace_line(k, new, path=TRACKER_DEG):
    lines = _lines(path)
    lines[k - 1] = new
    return _join(lines)


_DEVICES = ["Devices", "150", ",,Force Plate 1 - Force,,", "Frame,Sub Frame,Fx,Fy,Fz", ",,N,N,N", "1,0,1,2,3",
            ""]

ERROR_CASES = {
    # name: (file text, line named in the message, fragments the message must contain)
    "not_vicon": ("time,x,y,z\n0,1,2,3\n", 1, ["section name", "'time,x,y,z'"]),
    "empty_file": ("", 1, ["section name", "an empty file"]),
    "truncated_in_header": (_join(_lines()[:4]), 5, ["units row", "end of file"]),
    "truncated_before_data": (_join(_lines()[:5]), 6, ["data rows", "end of file"]),
    "blank_line_in_header": (_join(_lines()[:3] + [""] + _lines()[3:]), 4, ["component row", "a blank line"]),
    "bad_rate": (_replace_line(2, "fast"), 2, ["rate", "Hz", "'fast'"]),
    "no_frame_column": (_replace_line(4, "Time,Sub Frame,RX,RY,RZ,TX,TY,TZ,RX,RY,RZ,TX,TY,TZ"), 4,
                        ["Frame,Sub Frame"]),
    "extra_field": (_replace_line(6, "1,0,0,0,90,-1000.5,1500.25,1000,0,0,0,-1000,1000,1000,42"), 6,
                    ["14 fields", "got 15 fields"]),
    "short_row": (_replace_line(7, "2,0,0,0,90"), 7, ["14 fields", "got 5 fields"]),
    "non_numeric": (_replace_line(8, "3,0,0,0,90,-998.5,abc,1000,,,,,,"), 8,
                    ["column 7", "Global Angle cf1:cf1 TY", "a number", "'abc'"]),
    "non_integer_frame": (_replace_line(8, "2.5,0,0,0,90,-998.5,1500.25,1000,,,,,,"), 8, ["integer frame"]),
    "repeated_frame": (_replace_line(8, "2,0,0,0,90,-998.5,1500.25,1000,,,,,,"), 8,
                       ["increase", "line 7", "frame 2"]),
    "decreasing_frame": (_replace_line(9, "1,0,0,0,90,-997.5,1500.25,1000,,,,,,"), 9,
                         ["increase", "frame 1"]),
    "unknown_length_unit": (_replace_line(5, ",,deg,deg,deg,in,mm,mm,deg,deg,deg,mm,mm,mm"), 5,
                            ["column 6", "TX", "'mm'", "'m'", "got 'in'"]),
    "unknown_angle_unit": (_replace_line(5, ",,deg,grad,deg,mm,mm,mm,deg,deg,deg,mm,mm,mm"), 5,
                           ["column 4", "'deg'", "'rad'", "got 'grad'"]),
    "missing_unit": (_replace_line(5, ",,deg,deg,deg,mm,mm,mm,deg,deg,deg,mm,mm"), 5,
                     ["column 14", "got ''"]),
    "no_subjects": (_replace_line(3, ",,,,,,,,,,,,,,"), 3, ["subject name", "got none"]),
    "unknown_components": (_replace_line(4, "Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ,RX,RY,RZ,TX,TY,QQ"), 4,
                           ["columns 9-14", "RX,RY,RZ,TX,TY,TZ", "got RX,RY,RZ,TX,TY,QQ"]),
    "junk_after_blank_line": (_join(_lines() + ["", "this is not a section"]), 12,
                              ["section name", "'this is not a section'"]),
    "duplicate_section": (_join(_lines() + [""] + _lines()), 12, ["each section once"]),
    "unknown_subject_requested": (None, 3, ["['cf9']", "['cf1', 'cf2']"]),
    "devices_rate_not_a_multiple": (_join(_DEVICES + _lines()), 2, ["integer multiple", "150 Hz"]),
    "devices_sub_frame_too_large": (_join(["Devices", "200", ",,FP,,", "Frame,Sub Frame,Fx,Fy,Fz", ",,N,N,N",
                                           "1,0,1,2,3", "1,1,1,2,3", "1,2,1,2,3", ""] + _lines()), 8,
                                    ["Sub Frame", "below 2", "got 2"]),
    "zero_quaternion": (_replace_line(7, "2,0,0,0,0,0,0,0,1000", TRACKER_QUAT), 7, ["non-zero quaternion"]),
}


@pytest.mark.parametrize("case", sorted(ERROR_CASES))
def test_bad_input_names_file_line_expected_and_got(tmp_path, case):
    text, line, fragments = ERROR_CASES[case]
    path = _write(tmp_path, text if text is not None else TRACKER_DEG.read_text(), f"{case}.csv")
    with pytest.raises(DataFormatError) as info:
        read_vicon(path, subjects=["cf9"] if case == "unknown_subject_requested" else None)
    message = str(info.value)
    assert message.startswith(f"{path}:{line}: expected"), message
    assert ", got " in message and "\n" not in message, message
    for fragment in fragments:
        assert fragment in message, (fragment, message)


def test_undecodable_bytes_are_reported_with_their_line(tmp_path):
    path = _write(tmp_path, b"Objects\n100\n,,Global Angle cf\xff1:cf1,,,,,,\n")
    with pytest.raises(DataFormatError, match=rf"^{path}:3: expected UTF-8 text, got the byte 0xff$"):
        read_vicon(path)


# --------------------------------------------------------------------------------------------------
# Streaming: the file is decoded block by block; tiny blocks must read exactly like one block


LINE_ENDS = {"lf": "\n", "crlf": "\r\n", "cr": "\r"}


@pytest.mark.parametrize("fixture", sorted(DATA.glob("*.csv")), ids=lambda p: p.stem)
@pytest.mark.parametrize("ending", sorted(LINE_ENDS))
def test_tiny_blocks_read_like_one_block(tmp_path, monkeypatch, fixture, ending):
    # a BOM, two-byte UTF-8 characters in the subject names, and every line end split across blocks of 7
    # bytes (a CR at a block's end is the first half of a CRLF until the next block says otherwise)
    text = fixture.read_text(encoding="utf-8").replace("\r\n", "\n").replace("\n", LINE_ENDS[ending])
    path = _write(tmp_path, "\ufeff".encode() + text.replace("cf", "c\u00e9f").encode())
    whole = read_vicon(path)
    monkeypatch.setattr(vicon_sections, "_BLOCK_BYTES", 7)
    small = read_vicon(path)
    pd.testing.assert_frame_equal(small.frames, whole.frames)
    pd.testing.assert_frame_equal(small.gaps, whole.gaps)
    assert small.section_names == whole.section_names
    pd.testing.assert_frame_equal(read_vicon(fixture).frames.drop(columns="subject"),
                                  whole.frames.drop(columns="subject"))


@pytest.mark.parametrize("block", [3, 5, 1 << 20])
def test_undecodable_bytes_deep_in_the_file_name_their_line(tmp_path, monkeypatch, block):
    good = TRACKER_DEG.read_bytes().replace(b"\r\n", b"\n")
    lines = good.split(b"\n")
    lines[6] = lines[6][:4] + "\u00e9".encode()[:1] + lines[6][4:]  # half of a two-byte character
    path = _write(tmp_path, b"\n".join(lines))
    monkeypatch.setattr(vicon_sections, "_BLOCK_BYTES", block)
    with pytest.raises(DataFormatError, match=rf"^{path}:7: expected UTF-8 text, got the byte 0xc3$"):
        read_vicon(path)


def test_a_file_that_shrinks_between_the_two_passes_is_one_line(tmp_path, monkeypatch):
    text = TRACKER_DEG.read_text(encoding="utf-8")
    path, shorter = _write(tmp_path, text), _write(tmp_path, "\n".join(text.splitlines()[:-2]) + "\n", "short.csv")
    opened = vicon_sections._DataRows.__init__
    monkeypatch.setattr(vicon_sections._DataRows, "__init__", lambda self, p, src: opened(self, shorter, src))
    n = len(text.splitlines())
    with pytest.raises(DataFormatError, match=rf"^{path}:{n - 1}: expected the file not to change while it is read, "
                                              "got fewer lines than on the first pass$"):
        read_vicon(path)


# --------------------------------------------------------------------------------------------------
# Gap filling


def _log_with_gaps(tmp_path, rate=100.0):
    """Straight line at 0.5 m/s, yaw at 1 rad/s; missing: frame 0, 10-11 (0.02 s), 20-29 (0.1 s)."""
    n = 40
    t = np.arange(n) / rate
    pos = np.stack([0.5 * t, -0.2 * t, 1.0 + 0 * t], axis=1)
    quat = quaternion_from_rotvec(np.stack([0 * t, 0 * t, 1.0 * t], axis=1))
    mask = np.zeros(n, dtype=bool)
    mask[[0, 10, 11]] = True
    mask[20:30] = True
    path = tmp_path / "gaps.csv"
    write_vicon(path, t, {"cf1": (pos, quat)}, rate_hz=rate, missing_mask={"cf1": mask})
    return read_vicon(path), pos, quat, mask


def test_interpolate_fills_only_short_interior_gaps(tmp_path):
    log, pos, quat, mask = _log_with_gaps(tmp_path)
    assert log.gaps.loc[0, "n_gaps"] == 3
    filled = interpolate_gaps(log, max_gap_s=0.05)
    flags = filled.frames["interpolated"].to_numpy()
    expected = np.zeros(40, dtype=bool)
    expected[[10, 11]] = True
    np.testing.assert_array_equal(flags, expected)
    _, p, q = filled.to_arrays()
    # the motion is linear in position and at constant angular rate about z, so linear
    # interpolation and slerp reproduce it; only the 10-digit writing error remains
    np.testing.assert_allclose(p[[10, 11], 0], pos[[10, 11]], atol=ROUND_TRIP)
    assert _quat_close(q[[10, 11], 0], quat[[10, 11]], ROUND_TRIP)
    assert np.isnan(p[0, 0]).all() and np.isnan(p[20:30, 0]).all()  # leading and long gaps stay
    assert filled.gaps.loc[0, "n_gaps"] == 2
    assert filled.gaps.loc[0, "longest_gap_s"] == pytest.approx(0.1, abs=EXACT)
    assert log.frames["x_m"].isna().sum() == 13  # the input log is left as it was


def test_interpolate_fills_a_gap_exactly_max_gap_long(tmp_path):
    log, *_ = _log_with_gaps(tmp_path)
    filled = interpolate_gaps(log, max_gap_s=0.10)  # the 10-sample gap lasts 10 / 100 Hz = 0.10 s
    assert filled.frames["interpolated"].sum() == 12
    again = interpolate_gaps(filled, max_gap_s=0.0)
    assert again.frames["interpolated"].sum() == 12  # earlier fills stay flagged


@pytest.mark.parametrize("bad", [-0.1, math.nan, "soon"])
def test_interpolate_rejects_bad_max_gap(tmp_path, bad):
    log, *_ = _log_with_gaps(tmp_path)
    with pytest.raises(ConfigError, match="max_gap_s"):
        interpolate_gaps(log, bad)


# --------------------------------------------------------------------------------------------------
# Writing


def test_written_tracker_file_has_the_exported_layout(tmp_path):
    path = tmp_path / "out.csv"
    pos = np.array([[1.0, 2.0, 3.0], [np.nan, 0, 0]])
    quat = np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    write_vicon(path, np.array([5, 6]), {"cf1": (pos, quat)})
    assert path.read_text().splitlines() == [
        "Objects",
        "100",
        ",,Global Angle cf1:cf1,,,,,,",
        "Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ",
        ",,rad,rad,rad,mm,mm,mm",
        "5,0,0,0,0,1000,2000,3000",
        "6,0,,,,,,",
    ]


def test_written_nexus_file_without_orientation_is_trajectories(tmp_path):
    path = tmp_path / "out.csv"
    write_vicon(path, np.arange(3) / 100, {"a": (np.zeros((3, 3)), None)}, format="nexus")
    log = read_vicon(path)
    assert log.pose_section == "Trajectories" and log.frames["qw"].isna().all()


def test_write_is_atomic_and_cleans_up_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "out.csv"
    path.write_text("previous contents")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        write_vicon(path, np.arange(2), {"cf1": (np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))})
    assert path.read_text() == "previous contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]  # no temporary file left


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"subjects": {"cf:1": (np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))}}, ConfigError),
        ({"subjects": {"cf1": (np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)))}}, ShapeError),
        ({"subjects": {"cf1": (np.zeros((2, 3)), None)}}, ConfigError),  # Tracker needs orientation
        ({"subjects": {"cf1": (np.zeros((2, 3)), np.zeros((2, 4)))}}, ConfigError),
        ({"times_or_frames": np.array([0.0, 0.013])}, ConfigError),  # off the 1/100 s grid
        ({"times_or_frames": np.array([2, 1])}, ConfigError),
        ({"format": "c3d"}, ConfigError),
        ({"format": "nexus", "rotation": "quaternion"}, ConfigError),
        ({"missing_mask": np.zeros((2, 2), dtype=bool)}, ShapeError),
    ],
)
def test_write_rejects_bad_arguments(tmp_path, kwargs, error):
    args = {"times_or_frames": np.array([0.0, 0.01]),
            "subjects": {"cf1": (np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)))}}
    args.update(kwargs)
    with pytest.raises(error):
        write_vicon(tmp_path / "out.csv", args.pop("times_or_frames"), args.pop("subjects"), **args)
    assert not (tmp_path / "out.csv").exists()


def test_trajectories_and_gaps_csv(tmp_path):
    log = read_vicon(TRACKER_DEG)
    to_trajectories_csv(log, tmp_path / "traj.csv")
    gaps_to_csv(log, tmp_path / "gaps.csv")
    text = (tmp_path / "traj.csv").read_text().splitlines()
    assert text[0] == ",".join(TRAJECTORY_CSV_COLUMNS)
    assert text[7] == "0.02,cf2,,,,,,,"  # missing sample: empty cells
    traj = pd.read_csv(tmp_path / "traj.csv")
    np.testing.assert_allclose(traj[["x_m", "qz"]].to_numpy(), log.frames[["x_m", "qz"]].to_numpy(),
                               atol=0, equal_nan=True)  # written at full precision
    gaps = pd.read_csv(tmp_path / "gaps.csv")
    assert list(gaps.columns) == list(GAP_COLUMNS) and gaps["n_gaps"].tolist() == [0, 1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gaps.csv", "traj.csv"]


# --------------------------------------------------------------------------------------------------
# Round trip and speed


def _runs(mask):
    """Number of runs of True, counted the slow way (independent of the code under test)."""
    return sum(1 for k, m in enumerate(mask) if m and (k == 0 or not mask[k - 1]))


@st.composite
def _exports(draw):
    n = draw(st.integers(1, 25))
    s = draw(st.integers(1, 3))
    fmt = draw(st.sampled_from(["tracker", "nexus"]))
    with_rotation = fmt == "tracker" or draw(st.booleans())
    rotation = draw(st.sampled_from(["helical", "quaternion"])) if fmt == "tracker" else "helical"
    finite = st.floats(-10, 10, allow_nan=False, allow_subnormal=False)
    subjects, masks = {}, []
    for name in ["cf1", "Drone B", "uav_3"][:s]:
        pos = draw(hnp.arrays(float, (n, 3), elements=finite))
        quat = None
        if with_rotation:
            quat = draw(hnp.arrays(float, (n, 4), elements=st.floats(-1, 1, allow_subnormal=False)))
            quat[np.linalg.norm(quat, axis=1) < 0.1] = [0.0, 0.6, 0.0, 0.8]
            quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        subjects[name] = (pos, quat)
        masks.append(draw(hnp.arrays(bool, (n,))))
    return {
        "rate": draw(st.sampled_from([50.0, 100.0, 120.0, 200.0, 360.0])),
        "start": draw(st.integers(0, 10**6)),
        "fmt": fmt,
        "rotation": rotation,
        "subjects": subjects,
        "mask": np.stack(masks, axis=1),
    }


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=_exports())
def test_write_then_read_round_trips(tmp_path, case):
    path = tmp_path / "round_trip.csv"
    n = case["mask"].shape[0]
    write_vicon(path, np.arange(n) / case["rate"], case["subjects"], rate_hz=case["rate"], format=case["fmt"],
                start_frame=case["start"], missing_mask=case["mask"], rotation=case["rotation"])
    log = read_vicon(path)
    assert log.format == case["fmt"] and log.rate_hz == case["rate"]
    assert log.subjects == tuple(case["subjects"])
    np.testing.assert_array_equal(log.frames["frame"].to_numpy()[:n], case["start"] + np.arange(n))
    np.testing.assert_allclose(log.times(from_t0=True), np.arange(n) / case["rate"], atol=EXACT)
    _, pos, quat = log.to_arrays()
    for k, (name, (p_in, q_in)) in enumerate(case["subjects"].items()):
        m = case["mask"][:, k]
        np.testing.assert_array_equal(np.isnan(pos[:, k, 0]), m)
        np.testing.assert_allclose(pos[~m, k], p_in[~m], atol=ROUND_TRIP, rtol=0)
        if q_in is None:
            assert np.isnan(quat[:, k]).all()
        else:
            assert _quat_close(quat[~m, k], q_in[~m], ROUND_TRIP)
        row = log.gaps.set_index("subject").loc[name]
        assert row["n_gaps"] == _runs(m)
        assert row["missing_s"] == pytest.approx(m.sum() / case["rate"], abs=EXACT)


def test_thirty_seconds_of_seven_subjects_read_well_under_a_second(tmp_path):
    rng = np.random.default_rng(6)
    n = 3000  # 30 s at 100 Hz
    subjects = {f"cf{i}": (rng.uniform(-2, 2, (n, 3)), Rotation.random(n, rng=rng).as_quat(scalar_first=True))
                for i in range(1, 8)}
    path = tmp_path / "flight.csv"
    write_vicon(path, np.arange(n) / 100.0, subjects, missing_mask=rng.random((n, 7)) < 0.01)
    start = time.perf_counter()
    log = read_vicon(path)
    elapsed = time.perf_counter() - start
    assert len(log.frames) == 7 * n
    # the requirement is "well under a second"; a read takes about 0.03 s here, so the margin
    # absorbs a loaded machine without hiding a per-cell Python parser (several seconds)
    assert elapsed < 1.0, elapsed
