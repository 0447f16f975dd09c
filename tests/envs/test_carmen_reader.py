"""CARMEN reader on small logs written here: round trip, beam conventions (reading count,
ROBOTLASER1 / RAWLASER1 fields, PARAM keys, overrides, refusals), the laser's mounting offset,
no-returns, and malformed lines named by file and line; the public logs read as before when
RTNAV_CARMEN_DIR names their folder."""

from __future__ import annotations

import gzip
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

from rtnav.envs.lidar import LidarConfig
from rtnav.envs.lidar_logs.carmen import (
    CarmenFormatError,
    CarmenPartialLineWarning,
    ReaderConfig,
    read_carmen,
)
from rtnav.envs.lidar_logs.carmen_write import LaserFields, write_carmen
from rtnav.envs.lidar_logs.sensor import scan_points, sensor_config

ANY = ReaderConfig(fov_deg=180.0)
"""Small synthetic logs (counts no rule decides): readings spread over 180 deg."""


def _random_log(rng, n_scans=6, beams=12):
    ranges = np.round(rng.uniform(0.3, 9.0, (n_scans, beams)), 2)
    pose = rng.normal(0, 3, (n_scans, 3))
    odom = pose + rng.normal(0, 0.1, (n_scans, 3))
    ts = 100.0 + np.cumsum(rng.uniform(0.1, 1.0, n_scans))
    return ranges, pose, odom, ts


@pytest.mark.parametrize("suffix", [".log", ".log.gz"])
def test_round_trip(tmp_path, suffix):
    rng = np.random.default_rng(0)
    ranges, pose, odom, ts = _random_log(rng)
    o_pose = rng.normal(0, 3, (9, 3))
    o_ts = np.sort(rng.uniform(ts[0] - 1, ts[-1] + 1, 9))
    path = write_carmen(
        tmp_path / f"a{suffix}", ranges, pose, odometry=odom, timestamp=ts,
        odom_pose=o_pose, odom_timestamp=o_ts, params={"robot_front_laser_max": "50"},
    )  # fmt: skip
    log = read_carmen(path, ReaderConfig(fov_deg=180.0, no_return=None))
    np.testing.assert_array_equal(log.ranges, ranges)
    np.testing.assert_array_equal(log.pose, pose)
    np.testing.assert_array_equal(log.odometry, odom)
    np.testing.assert_array_equal(log.timestamp, ts)
    np.testing.assert_array_equal(log.logger_timestamp, ts)
    np.testing.assert_array_equal(log.odom.pose, o_pose)
    np.testing.assert_array_equal(log.odom.timestamp, o_ts)
    assert log.valid.all() and log.no_return is None
    assert log.skipped == {} and log.params == {"robot_front_laser_max": "50"}
    assert log.geometry.max_range == 50.0 and log.geometry.max_range_source == "PARAM"
    assert log.name == "a" and log.num_scans == 6 and log.num_beams == 12
    # FLASER lines sit after the comment and PARAM header lines, in file order.
    assert np.all(np.diff(log.line) > 0) and log.line[0] > 3


def test_gzip_detected_by_content(tmp_path):
    """A gzip file is read as such whatever its name."""
    rng = np.random.default_rng(1)
    ranges, pose, _, _ = _random_log(rng)
    plain = write_carmen(tmp_path / "b.log", ranges, pose)
    packed = tmp_path / "b_packed.log"
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    np.testing.assert_array_equal(read_carmen(packed, ANY).ranges, read_carmen(plain, ANY).ranges)


def test_beam_convention_reading_i_points_at_minus_90_plus_i_ccw(tmp_path):
    """Walls y = +1.5 (left), y = -3 (right), x = 4 (ahead): ranges cast here at -90 + i deg
    must come back as points on those walls, the left wall only from readings i > 90."""
    a = np.deg2rad(np.arange(-90, 90, dtype=np.float64))
    with np.errstate(divide="ignore"):
        cand = np.stack(
            [
                np.where(np.cos(a) > 1e-12, 4.0 / np.cos(a), np.inf),
                np.where(np.sin(a) > 1e-12, 1.5 / np.sin(a), np.inf),
                np.where(np.sin(a) < -1e-12, -3.0 / np.sin(a), np.inf),
            ]
        )
    r = cand.min(axis=0)
    wall = cand.argmin(axis=0)
    path = write_carmen(tmp_path / "walls.log", r[None], np.zeros((1, 3)))
    log = read_carmen(path, ReaderConfig(no_return=None))
    pts, mask = scan_points(log, LidarConfig(num_beams=180, fov_deg=180, max_range=50.0))
    assert mask.all()
    p = pts[0]
    on_front = np.abs(p[:, 0] - 4.0) < 1e-9
    on_left = np.abs(p[:, 1] - 1.5) < 1e-9
    on_right = np.abs(p[:, 1] + 3.0) < 1e-9
    assert np.all(on_front | on_left | on_right)
    np.testing.assert_array_equal(np.nonzero(wall == 1)[0], np.nonzero(on_left & ~on_front)[0])
    assert np.all(np.nonzero(on_left)[0] > 90) and np.all(np.nonzero(on_right)[0] < 90)
    assert on_front[90] and abs(p[90, 1]) < 1e-9  # reading 90 is straight ahead
    np.testing.assert_allclose(np.rad2deg(log.angles), np.arange(-90, 90), atol=1e-12)


def test_field_of_view_sets_the_beam_spacing(tmp_path):
    path = write_carmen(tmp_path / "fov.log", np.ones((1, 100)), np.zeros((1, 3)))
    log = read_carmen(path, ReaderConfig(fov_deg=100.0, first_beam_deg=-40.0))
    np.testing.assert_allclose(np.rad2deg(log.angles), -40.0 + np.arange(100), atol=1e-12)


def _marker_log(tmp_path, marker, count):
    r = np.full((10, 40), 3.0)
    r.flat[:count] = marker
    r[5, 7] = 0.0  # a zero reading: no return in any case
    params = {"laser_front_laser_fov": "180", "laser_front_laser_resolution": "4.5"}
    return write_carmen(tmp_path / "m.log", r, np.zeros((10, 3)), params=params), r


def test_no_return_marker_detected_and_masked(tmp_path):
    path, r = _marker_log(tmp_path, 81.83, 12)  # 12 of 400 readings: >= 10 and 0.1 %
    log = read_carmen(path)
    assert log.no_return == 81.83
    np.testing.assert_array_equal(log.valid, (r != 81.83) & (r > 0))
    np.testing.assert_array_equal(log.ranges, r)  # ranges kept as read


def test_no_return_none_threshold_and_rare_maximum(tmp_path):
    path, r = _marker_log(tmp_path, 51.16, 12)
    assert read_carmen(path, ReaderConfig(no_return=None)).valid.sum() == r.size - 1
    log = read_carmen(path, ReaderConfig(no_return=40.0))
    np.testing.assert_array_equal(log.valid, (r < 40.0) & (r > 0))
    rare = read_carmen(path, ReaderConfig(marker_min_fraction=0.05))  # 12 / 400 < 5 %
    assert rare.no_return is None and rare.valid.sum() == r.size - 1
    few, _ = _marker_log(tmp_path, 51.16, 9)  # a maximum read 9 times is a real return
    assert read_carmen(few).no_return is None


def test_comments_param_neff_skipped(tmp_path):
    path = tmp_path / "skip.log"
    path.write_text(
        "# a comment\n"
        "PARAM robot_frontlaser_offset 0.0 nohost 0\n"
        "\n"
        "FLASER 3 1 2 3 0 0 0 0 0 0 5.5 host 5.5\n"
        "NEFF 30\n"
        "NEFF 29.9\n"
        "ODOM 1 2 0.5 0.1 0.2 0 6.0 host 6.0\n"
        "   # indented comment\n"
    )
    log = read_carmen(path, ANY)
    assert log.num_scans == 1 and log.skipped == {"NEFF": 2}
    assert log.params == {"robot_frontlaser_offset": "0.0"} and log.geometry.offset == 0.0
    np.testing.assert_array_equal(log.odom.pose, [[1.0, 2.0, 0.5]])
    np.testing.assert_array_equal(log.odom.tv, [0.1])
    np.testing.assert_array_equal(log.line, [4])


GOOD = "FLASER 3 1 2 3 0 0 0 0 0 0 5.5 host 5.5"


@pytest.mark.parametrize(
    "bad, reason",
    [
        ("FLASER 3 1 2 0 0 0 0 0 0 5.5 host 5.5", "needs 14 fields"),
        ("FLASER 3 1 x 3 0 0 0 0 0 0 5.5 host 5.5", "'x' is not a number"),
        ("FLASER three 1 2 3 0 0 0 0 0 0 5.5 host 5.5", "is not an integer"),
        ("FLASER 0 0 0 0 0 0 0 5.5 host 5.5", "positive beam count"),
        ("FLASER 2 1 2 0 0 0 0 0 0 5.5 host 5.5", "the first scan had 3"),
        ("FLASER 3 1 nan 3 0 0 0 0 0 0 5.5 host 5.5", "non-finite"),
        ("ODOM 1 2 0.5 0.1 0.2 0 6.0 host", "ODOM needs 10 fields"),
        ("ODOM 1 2 0.5 0.1 zz 0 6.0 host 6.0", "'zz' is not a number"),
        ("1.25 3.5 7", "not a CARMEN record"),
    ],
)
def test_malformed_line_names_file_and_line(tmp_path, bad, reason):
    path = tmp_path / "bad.log"
    path.write_text(f"# header\n{GOOD}\n{bad}\n{GOOD}\n")
    with pytest.raises(CarmenFormatError, match=reason) as err:
        read_carmen(path)
    assert str(err.value).startswith(f"{path}:3:")


def test_empty_and_missing_logs(tmp_path):
    path = tmp_path / "empty.log"
    path.write_text("# nothing\nPARAM a b nohost 0\n")
    with pytest.raises(CarmenFormatError, match="no FLASER or ROBOTLASER1 records"):
        read_carmen(path)
    with pytest.raises(FileNotFoundError):
        read_carmen(tmp_path / "absent.log")
    with pytest.raises(ValueError, match="no_return"):
        ReaderConfig(no_return="sometimes")


def _two_scan_text() -> str:
    return f"# header\n{GOOD}\nODOM 1 2 0.5 0.1 0.2 0 6.0 host 6.0\n{GOOD}\n"


@pytest.mark.parametrize("cut", [2, 5, 9, len(GOOD) - 3])
def test_partial_last_line_is_dropped_with_a_warning(tmp_path, cut):
    """A log cut mid-write (last line without its line end, not parseable) reads as the
    log without that line; the warning names the file and line."""
    whole = tmp_path / "whole.log"
    whole.write_text(_two_scan_text())
    cut_log = tmp_path / "cut.log"
    cut_log.write_text(_two_scan_text() + GOOD[:cut])
    with pytest.warns(CarmenPartialLineWarning, match=f"^{cut_log}:5: last line is incomplete"):
        log = read_carmen(cut_log, ANY)
    ref = read_carmen(whole, ANY)
    assert log.partial_line == 5 and ref.partial_line is None
    np.testing.assert_array_equal(log.ranges, ref.ranges)
    np.testing.assert_array_equal(log.line, ref.line)
    np.testing.assert_array_equal(log.odom.pose, ref.odom.pose)


def test_complete_last_line_without_line_end_is_kept(tmp_path):
    path = tmp_path / "noeol.log"
    path.write_text(_two_scan_text() + GOOD)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = read_carmen(path, ANY)
    assert log.num_scans == 3 and log.partial_line is None


def test_malformed_last_line_with_its_line_end_is_refused(tmp_path):
    """A line end means the line was written whole: a bad one is a format error."""
    path = tmp_path / "bad_last.log"
    path.write_text(_two_scan_text() + GOOD[:9] + "\n")
    with pytest.raises(CarmenFormatError, match=f"^{path}:5: FLASER"):
        read_carmen(path)


def test_partial_line_before_the_end_is_refused(tmp_path):
    """Cut lines in the middle of a log (a bad concatenation) are malformed lines."""
    path = tmp_path / "mid.log"
    path.write_text(f"{GOOD}\n{GOOD[:9]}\n{GOOD}\n")
    with pytest.raises(CarmenFormatError, match=f"^{path}:2:"):
        read_carmen(path)


@pytest.mark.parametrize("keep", [0.3, 0.6, 0.95])
def test_truncated_gzip_names_the_file(tmp_path, keep):
    rng = np.random.default_rng(2)
    ranges, pose, _, _ = _random_log(rng, n_scans=40, beams=60)
    whole = write_carmen(tmp_path / "c.log.gz", ranges, pose)
    data = whole.read_bytes()
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(data[: max(int(keep * len(data)), 11)])
    with pytest.raises(CarmenFormatError, match=f"^{cut}: truncated gzip file"):
        read_carmen(cut)


def test_corrupt_gzip_names_the_file(tmp_path):
    rng = np.random.default_rng(3)
    ranges, pose, _, _ = _random_log(rng, n_scans=40, beams=60)
    data = bytearray(write_carmen(tmp_path / "d.log.gz", ranges, pose).read_bytes())
    data[-6] ^= 0xFF  # a byte of the CRC / length trailer
    bad = tmp_path / "crc.log.gz"
    bad.write_bytes(bytes(data))
    with pytest.raises(CarmenFormatError, match=f"^{bad}: corrupt gzip data"):
        read_carmen(bad)
    data = bytearray(write_carmen(tmp_path / "e.log.gz", ranges, pose).read_bytes())
    data[20:40] = b"\xff" * 20  # inside the deflate stream
    bad.write_bytes(bytes(data))
    with pytest.raises(CarmenFormatError, match=f"^{bad}: "):
        read_carmen(bad)


# ---------------------------------------------------------------------------- beam conventions


def _flat_log(tmp_path, n, name="n.log", **kw):
    return write_carmen(tmp_path / name, np.full((2, n), 3.0), np.zeros((2, 3)), **kw)


@pytest.mark.parametrize("n", [180, 181, 360, 361])
def test_reading_count_decides_180_181_360_361(tmp_path, n):
    """180 / 360: -90 deg then 180/n apart (one step short of +90); 181 / 361: -90 .. +90
    inclusive."""
    log = read_carmen(_flat_log(tmp_path, n))
    if n % 2 == 0:
        expect = -90.0 + (180.0 / n) * np.arange(n)
    else:
        expect = np.linspace(-90.0, 90.0, n)
    np.testing.assert_allclose(log.angles, np.deg2rad(expect), rtol=0, atol=1e-12)
    g = log.geometry
    assert g.source == "reading count" and g.first_beam_deg == -90.0
    assert g.offset == 0.0 and g.offset_source == "default" and g.max_range is None
    assert np.isclose(g.last_beam_deg, 90.0 if n % 2 else 90.0 - 180.0 / n)


@pytest.mark.parametrize("n", [270, 541, 1081, 12])
def test_undecidable_count_is_refused_naming_the_options(tmp_path, n):
    path = _flat_log(tmp_path, n)
    with pytest.raises(CarmenFormatError) as err:
        read_carmen(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: cannot decide the beam angles of {n} readings")
    assert "\n" not in msg
    for option in ("first_beam_deg", "beam_step_deg", "fov_deg", "inclusive", "--first-beam",
                   "--beam-step", "--fov", "--inclusive"):  # fmt: skip
        assert option in msg


def test_robotlaser1_fields_give_the_angles_range_and_poses(tmp_path):
    """A ROBOTLASER1-only log (a 1081-reading 270 deg scanner): reading i at start_angle +
    i * angular_resolution; readings at or above maximum_range are no returns; the scans'
    pose is the robot pose."""
    n = 1081
    fields = LaserFields(start_angle=-2.356194, fov=4.712389, resolution=0.004363323,
                         maximum_range=30.0)  # fmt: skip
    rng = np.random.default_rng(4)
    ranges = np.round(rng.uniform(0.5, 29.0, (3, n)), 3)
    ranges[1, 7] = 30.0
    robot = rng.normal(0, 2, (3, 3))
    laser = robot + np.array([0.1, 0.0, 0.0])
    path = write_carmen(tmp_path / "r.log", ranges, robot, record="ROBOTLASER1", laser=fields,
                        laser_pose=laser)  # fmt: skip
    log = read_carmen(path)
    expect = -2.356194 + 0.004363323 * np.arange(n)
    np.testing.assert_allclose(log.angles, expect, rtol=0, atol=1e-12)
    g = log.geometry
    assert (g.source, g.max_range, g.max_range_source) == ("ROBOTLASER1", 30.0, "ROBOTLASER1")
    assert log.scan_record == "ROBOTLASER1" and log.num_scans == 3
    np.testing.assert_array_equal(log.pose, robot)
    np.testing.assert_array_equal(log.ranges, ranges)
    assert not log.valid[1, 7] and log.valid.sum() == ranges.size - 1
    # An override still wins.
    over = read_carmen(path, ReaderConfig(first_beam_deg=-135.0, beam_step_deg=0.25))
    np.testing.assert_allclose(over.angles, np.deg2rad(-135.0 + 0.25 * np.arange(n)), atol=1e-12)
    assert over.geometry.source == "override"


def test_rawlaser1_fields_beside_flaser_scans(tmp_path):
    n = 541
    fields = LaserFields(start_angle=-np.pi * 0.75, fov=np.pi * 1.5, resolution=np.pi / 360)
    path = _flat_log(tmp_path, n, laser=fields, rawlaser=True)
    log = read_carmen(path)
    assert log.scan_record == "FLASER" and log.geometry.source == "RAWLASER1"
    assert log.skipped == {"RAWLASER1": 2}
    np.testing.assert_allclose(
        log.angles, -np.pi * 0.75 + np.pi / 360 * np.arange(n), rtol=0, atol=1e-12
    )
    assert np.isclose(log.geometry.last_beam_deg, 135.0)


def test_robotlaser1_records_that_disagree_are_refused(tmp_path):
    fields = LaserFields(start_angle=-np.pi / 2, fov=np.pi, resolution=np.pi / 180)
    path = _flat_log(tmp_path, 181, record="ROBOTLASER1", laser=fields)
    lines = path.read_text().splitlines(keepends=True)
    k = max(i for i, ln in enumerate(lines) if ln.startswith("ROBOTLASER1"))
    tok = lines[k].split(" ")
    tok[4] = repr(np.pi / 181)  # another angular resolution
    lines[k] = " ".join(tok)
    path.write_text("".join(lines))
    with pytest.raises(CarmenFormatError, match=f"^{path}:{k + 1}: ROBOTLASER1 laser config"):
        read_carmen(path)


@pytest.mark.parametrize(
    "n, fov, res, first, step",
    [(541, "270", "0.5", -135.0, 0.5), (540, "270", "0.5", -135.0, 0.5),
     (101, "100", "1", -50.0, 1.0), (100, "100", "1.0", -50.0, 1.0)],
)  # fmt: skip
def test_param_fov_and_resolution_decide_any_count(tmp_path, n, fov, res, first, step):
    params = {"laser_front_laser_fov": fov, "laser_front_laser_resolution": res}
    log = read_carmen(_flat_log(tmp_path, n, params=params))
    np.testing.assert_allclose(log.angles, np.deg2rad(first + step * np.arange(n)), atol=1e-12)
    assert log.geometry.source == "PARAM"


def test_param_alone_adjusts_the_count_rule_and_a_mismatch_is_refused(tmp_path):
    log = read_carmen(_flat_log(tmp_path, 181, params={"laser_front_laser_fov": "100"}))
    np.testing.assert_allclose(log.angles, np.deg2rad(np.linspace(-50, 50, 181)), atol=1e-12)
    log = read_carmen(_flat_log(tmp_path, 360, params={"laser_front_laser_resolution": "0.25"}))
    np.testing.assert_allclose(log.angles, np.deg2rad(-45 + 0.25 * np.arange(360)), atol=1e-12)
    bad = _flat_log(tmp_path, 541, params={"laser_front_laser_fov": "180",
                                           "laser_front_laser_resolution": "0.5"})  # fmt: skip
    with pytest.raises(CarmenFormatError) as err:
        read_carmen(bad)
    msg = str(err.value)
    assert msg.startswith(f"{bad}: PARAM laser_front_laser_fov 180 and ") and "\n" not in msg
    assert "--beam-step" in msg
    assert read_carmen(bad, ReaderConfig(beam_step_deg=0.5)).geometry.source == "override"


@pytest.mark.parametrize(
    "value, reason",
    [("abc", "'abc' is not a number"), ("-1", "must be > 0"), ("nan", "non-finite")],
)
def test_bad_param_values_are_refused_with_their_line(tmp_path, value, reason):
    path = _flat_log(tmp_path, 180, params={"robot_front_laser_max": value})
    with pytest.raises(CarmenFormatError, match=reason) as err:
        read_carmen(path)
    assert str(err.value).startswith(f"{path}:3: PARAM robot_front_laser_max")


def test_overrides(tmp_path):
    path = _flat_log(tmp_path, 181)
    exclusive = read_carmen(path, ReaderConfig(inclusive=False))  # 180 / 181 apart from -90
    np.testing.assert_allclose(
        exclusive.angles, np.deg2rad(-90 + 180 / 181 * np.arange(181)), atol=1e-12
    )
    moved = read_carmen(path, ReaderConfig(first_beam_deg=-80.0))  # the log's step kept
    np.testing.assert_allclose(moved.angles, np.deg2rad(-80 + np.arange(181)), atol=1e-12)
    wide = read_carmen(
        _flat_log(tmp_path, 541, "w.log"), ReaderConfig(fov_deg=270.0, inclusive=True)
    )
    np.testing.assert_allclose(wide.angles, np.deg2rad(np.linspace(-135, 135, 541)), atol=1e-12)
    assert {exclusive.geometry.source, moved.geometry.source, wide.geometry.source} == {"override"}
    with pytest.raises(CarmenFormatError, match="beam step of 541 readings cannot be decided"):
        read_carmen(_flat_log(tmp_path, 541, "w.log"), ReaderConfig(first_beam_deg=-135.0))
    with pytest.raises(ValueError, match="beam_step_deg"):
        ReaderConfig(beam_step_deg=0.0)


def _room_ranges(origin: np.ndarray, heading: float, angles: np.ndarray, room) -> np.ndarray:
    """Ranges from origin [2] at heading + angles [n] to the walls of the axis-aligned room
    (x0, y0, x1, y1) around it."""
    x0, y0, x1, y1 = room
    d = np.stack([np.cos(heading + angles), np.sin(heading + angles)], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(d[:, 0] > 0, (x1 - origin[0]) / d[:, 0], (x0 - origin[0]) / d[:, 0])
        ty = np.where(d[:, 1] > 0, (y1 - origin[1]) / d[:, 1], (y0 - origin[1]) / d[:, 1])
    return np.minimum(np.where(np.isfinite(tx) & (tx > 0), tx, np.inf),
                      np.where(np.isfinite(ty) & (ty > 0), ty, np.inf))  # fmt: skip


ROOM = (-3.0, -2.0, 5.0, 4.0)


def _wall_distance(world: np.ndarray) -> np.ndarray:
    x0, y0, x1, y1 = ROOM
    x, y = world[..., 0], world[..., 1]
    return np.min(np.stack([abs(x - x0), abs(x - x1), abs(y - y0), abs(y - y1)]), axis=0)


def _to_world(pts: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = np.cos(pose[:, None, 2]), np.sin(pose[:, None, 2])
    x, y = pts[..., 0], pts[..., 1]
    return np.stack([pose[:, None, 0] + c * x - s * y, pose[:, None, 1] + s * x + c * y], -1)


def _room_log(tmp_path, angles, offset=0.0, params=None):
    pose = np.array([[0.5, 0.3, 0.4], [1.0, 1.5, -2.0], [-1.2, 0.0, 2.5]])
    laser = pose[:, :2] + offset * np.stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])], -1)
    r = np.stack([_room_ranges(laser[i], pose[i, 2], angles, ROOM) for i in range(len(pose))])
    return write_carmen(tmp_path / "room.log", r, pose, params=params), pose


def test_181_readings_land_on_the_walls_only_with_the_inclusive_convention(tmp_path):
    a = np.deg2rad(np.linspace(-90.0, 90.0, 181))  # the scanner's -90 .. +90 deg
    path, pose = _room_log(tmp_path, a)
    for config, on_walls in [(ReaderConfig(), True), (ReaderConfig(inclusive=False), False)]:
        log = read_carmen(path, config)
        pts, mask = scan_points(log, sensor_config(log, max_range=50.0))
        assert mask.all()
        far = _wall_distance(_to_world(pts, pose)).max()
        assert (far < 1e-9) if on_walls else (far > 0.02), far


def test_param_laser_offset_puts_the_points_on_the_walls(tmp_path):
    """The laser 0.3 m ahead of the robot (PARAM robot_frontlaser_offset): scan points are in
    the robot frame, the log's pose is the robot pose."""
    a = np.deg2rad(-90.0 + np.arange(180))
    path, pose = _room_log(tmp_path, a, 0.3, params={"robot_frontlaser_offset": "0.3"})
    log = read_carmen(path)
    g = log.geometry
    assert (g.offset, g.offset_source) == (0.3, "PARAM")
    cfg = sensor_config(log, max_range=50.0)
    assert cfg.mount[:2] == (0.3, 0.0)
    pts, _ = scan_points(log, cfg)
    assert _wall_distance(_to_world(pts, pose)).max() < 1e-9
    unmounted = read_carmen(path, ReaderConfig(laser_offset=0.0))
    assert unmounted.geometry.offset_source == "override"
    pts, _ = scan_points(unmounted, sensor_config(unmounted, max_range=50.0))
    assert _wall_distance(_to_world(pts, pose)).max() > 0.1
    with pytest.raises(ValueError, match="0.3 m ahead"):
        scan_points(log, LidarConfig(num_beams=180, fov_deg=180, max_range=50.0))


# ---------------------------------------------------------------------------- the public logs

PUBLIC = os.environ.get("RTNAV_CARMEN_DIR", "")
PUBLIC_LOGS = {"intel": (910, 81.83), "aces": (440, 50.0), "infinite-corridor": (1941, None)}


@pytest.mark.skipif(
    not PUBLIC or not Path(PUBLIC).is_dir(),
    reason="set RTNAV_CARMEN_DIR to the folder of <name>-corrected.log.gz",
)
@pytest.mark.parametrize("name", sorted(PUBLIC_LOGS))
def test_public_logs_read_as_before(name):
    """Same angles as always (-90 + i deg, by the reading count), offset 0.0, no maximum
    range, the documented markers and scan counts."""
    path = Path(PUBLIC) / f"{name}-corrected.log.gz"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    log = read_carmen(path)
    scans, marker = PUBLIC_LOGS[name]
    assert (log.num_scans, log.num_beams, log.no_return) == (scans, 180, marker)
    np.testing.assert_array_equal(log.angles, np.deg2rad(-90.0 + np.arange(180.0)))
    g = log.geometry
    assert (g.source, g.offset, g.max_range) == ("reading count", 0.0, None)
    pts, mask = scan_points(log, sensor_config(log, max_range=20.0))
    a = log.angles
    r = np.where(mask, log.ranges, 0.0)
    np.testing.assert_array_equal(pts, np.stack([r * np.cos(a), r * np.sin(a)], -1))
