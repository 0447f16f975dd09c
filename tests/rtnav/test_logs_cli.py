"""`rtnav logs info` on damaged logs: a truncated or corrupt gzip log is a one-line error
naming the file (exit 2); a plain log cut mid-write is read with a one-line warning."""

from __future__ import annotations

import numpy as np
from typer.testing import CliRunner

from rtnav.cli.main import app
from rtnav.envs.lidar_logs.carmen_write import write_carmen


def _log(path, n_scans=30):
    rng = np.random.default_rng(0)
    pose = np.cumsum(rng.normal(0, 0.3, (n_scans, 3)), axis=0)
    return write_carmen(path, np.round(rng.uniform(0.5, 8.0, (n_scans, 90)), 2), pose)


def _info(path):
    return CliRunner().invoke(app, ["logs", "info", str(path)])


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
    assert "29 scans x 90 readings" in res.stdout and "30 scans x 90 readings" in ref.stdout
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
