"""`rtnav logs info` on damaged logs: a truncated or corrupt gzip log is a one-line error
naming the file (exit 2); a plain log cut mid-write is read with a one-line warning; the
laser convention is printed with its source, set by flags, and a log whose convention cannot
be decided is a one-line error naming the flags (exit 2); `rtnav logs replay` records it in
the summary."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from rtnav.cli.main import app
from rtnav.envs.lidar_logs.carmen_write import write_carmen


def _log(path, n_scans=30, beams=180, **kw):
    rng = np.random.default_rng(0)
    pose = np.cumsum(rng.normal(0, 0.3, (n_scans, 3)), axis=0)
    return write_carmen(path, np.round(rng.uniform(0.5, 8.0, (n_scans, beams)), 2), pose, **kw)


def _info(path, *flags):
    return CliRunner().invoke(app, ["logs", "info", str(path), *flags])


def test_truncated_gzip_log_is_a_one_line_error(tmp_path):
    data = _log(tmp_path / "a.log.gz").read_bytes()
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(data[: len(data) // 2])
    res = _info(cut)
    assert res.exit_code == 2, res.output
    assert res.stdout == ""
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"rtnav: error: {cut}: truncated gzip")
    assert "Traceback" not in res.output and "Aborted" not in res.output


def test_plain_log_cut_mid_write_is_read_with_a_warning(tmp_path):
    whole = _log(tmp_path / "b.log")
    text = whole.read_text()
    cut = tmp_path / "b_cut.log"
    cut.write_text(text[: text.rindex("FLASER") + 40])  # inside the last scan's readings
    res, ref = _info(cut), _info(whole)
    assert res.exit_code == 0 and ref.exit_code == 0, res.output
    warning = res.stderr.splitlines()
    assert len(warning) == 1 and warning[0].startswith(f"rtnav: warning: {cut}:")
    assert "last line is incomplete" in warning[0]
    # The cut log is the whole log less its last scan.
    assert "29 scans x 180 readings" in res.stdout and "30 scans x 180 readings" in ref.stdout
    assert ref.stderr == ""


def test_malformed_line_inside_a_log_is_an_error_naming_its_line(tmp_path):
    lines = _log(tmp_path / "c.log").read_text().splitlines(keepends=True)
    n = next(i for i, ln in enumerate(lines) if ln.startswith("FLASER")) + 3
    lines[n] = lines[n][:30] + "\n"
    bad = tmp_path / "c_bad.log"
    bad.write_text("".join(lines))
    res = _info(bad)
    assert res.exit_code == 2
    assert res.stderr.splitlines() == [res.stderr.strip()]
    assert res.stderr.startswith(f"rtnav: error: {bad}:{n + 1}: FLASER")


def test_info_prints_the_laser_convention_and_its_source(tmp_path):
    res = _info(_log(tmp_path / "a.log", beams=181))
    assert res.exit_code == 0, res.output
    assert "beams -90 .. 90 deg, step 1 deg (reading count)" in res.stdout
    assert "laser offset 0 m (default); max range none (default)" in res.stdout
    params = {"robot_frontlaser_offset": "0.2", "robot_front_laser_max": "7.5"}
    res = _info(_log(tmp_path / "b.log", beams=180, params=params))
    assert "beams -90 .. 89 deg, step 1 deg (reading count)" in res.stdout
    assert "laser offset 0.2 m (PARAM); max range 7.5 m (PARAM)" in res.stdout
    res = _info(tmp_path / "b.log", "--exclusive", "--fov", "181", "--laser-offset", "0",
                "--laser-max-range", "30")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "beams -90.5 .. 89.4944 deg, step 1.00556 deg (override)" in res.stdout
    assert "laser offset 0 m (override); max range 30 m (override)" in res.stdout
    res = _info(tmp_path / "b.log", "--first-beam", "-80", "--beam-step", "0.5")
    assert "beams -80 .. 9.5 deg, step 0.5 deg (override)" in res.stdout


@pytest.mark.parametrize(
    "beams, flags, reason",
    [
        (541, [], "cannot decide the beam angles of 541 readings"),
        (1081, ["--first-beam", "-135"], "the beam step of 1081 readings cannot be decided"),
        (180, ["--beam-step", "0"], "ReaderConfig.beam_step_deg must be in (0, 360]"),
        (180, ["--laser-max-range", "-2"], "ReaderConfig.laser_max_range must be > 0"),
    ],
)
def test_undecidable_or_bad_convention_is_a_one_line_error(tmp_path, beams, flags, reason):
    path = _log(tmp_path / "w.log", n_scans=3, beams=beams)
    res = _info(path, *flags)
    assert res.exit_code == 2, res.output
    assert res.stdout == ""
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rtnav: error: ") and reason in lines[0]
    if not flags:
        assert lines[0].startswith(f"rtnav: error: {path}: ")
        for flag in ("--first-beam", "--beam-step", "--fov", "--inclusive"):
            assert flag in lines[0]
    # With the flags the log reads.
    ok = _info(path, "--fov", "270", "--inclusive")
    assert ok.exit_code == 0 and "beams -135 .. 135 deg" in ok.stdout


def test_replay_refuses_an_undecidable_log_before_writing(tmp_path):
    path = _log(tmp_path / "w.log", n_scans=3, beams=270)
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["logs", "replay", str(path), "--out", str(out)])
    assert res.exit_code == 2 and len(res.stderr.splitlines()) == 1
    assert "cannot decide the beam angles of 270 readings" in res.stderr
    assert not out.exists()


def test_replay_summary_records_the_laser_convention(tmp_path):
    """A short straight walk (no revisits): the summary's laser entry is the resolved
    convention."""
    n = 12
    pose = np.stack([0.4 * np.arange(n), np.zeros(n), np.zeros(n)], axis=1)
    ranges = np.full((n, 181), 3.0)
    ranges[:, ::7] = 4.0
    path = write_carmen(tmp_path / "walk.log", ranges, pose,
                        params={"robot_frontlaser_offset": "0.1"})  # fmt: skip
    out = tmp_path / "out"
    res = CliRunner().invoke(app, [
        "logs", "replay", str(path), "--out", str(out), "--no-heuristic", "--no-log-model",
        "--no-progress", "--no-return", "none",
    ])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "laser: beams -90 .. 90 deg, step 1 deg (reading count)" in res.stdout
    laser = json.loads((out / "walk_summary.json").read_text())["laser"]
    assert laser == dict(
        source="reading count", num_beams=181, first_beam_deg=-90.0, beam_step_deg=1.0,
        offset=0.1, offset_source="PARAM", max_range=None, max_range_source="default",
        last_beam_deg=90.0,
    )  # fmt: skip
