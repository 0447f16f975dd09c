"""CARMEN reader on small logs written here: round trip, beam convention, no-returns, and
malformed lines named by file and line."""

from __future__ import annotations

import gzip
import warnings

import numpy as np
import pytest

from rtnav.envs.lidar import LidarConfig
from rtnav.envs.lidar_logs.carmen import (
    CarmenFormatError,
    CarmenPartialLineWarning,
    ReaderConfig,
    read_carmen,
)
from rtnav.envs.lidar_logs.carmen_write import write_carmen
from rtnav.envs.lidar_logs.sensor import scan_points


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
    log = read_carmen(path, ReaderConfig(no_return=None))
    np.testing.assert_array_equal(log.ranges, ranges)
    np.testing.assert_array_equal(log.pose, pose)
    np.testing.assert_array_equal(log.odometry, odom)
    np.testing.assert_array_equal(log.timestamp, ts)
    np.testing.assert_array_equal(log.logger_timestamp, ts)
    np.testing.assert_array_equal(log.odom.pose, o_pose)
    np.testing.assert_array_equal(log.odom.timestamp, o_ts)
    assert log.valid.all() and log.no_return is None
    assert log.skipped == {"PARAM": 1}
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
    np.testing.assert_array_equal(read_carmen(packed).ranges, read_carmen(plain).ranges)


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
    return write_carmen(tmp_path / "m.log", r, np.zeros((10, 3))), r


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
    log = read_carmen(path)
    assert log.num_scans == 1 and log.skipped == {"PARAM": 1, "NEFF": 2}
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
    with pytest.raises(CarmenFormatError, match="no FLASER records"):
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
        log = read_carmen(cut_log)
    ref = read_carmen(whole)
    assert log.partial_line == 5 and ref.partial_line is None
    np.testing.assert_array_equal(log.ranges, ref.ranges)
    np.testing.assert_array_equal(log.line, ref.line)
    np.testing.assert_array_equal(log.odom.pose, ref.odom.pose)


def test_complete_last_line_without_line_end_is_kept(tmp_path):
    path = tmp_path / "noeol.log"
    path.write_text(_two_scan_text() + GOOD)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = read_carmen(path)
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
