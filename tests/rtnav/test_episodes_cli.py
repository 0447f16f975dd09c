"""`rtnav episodes make|check`: a written file reads back; bad files and flags exit 2."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys


def _rtnav(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rtnav.cli.main", *args], capture_output=True, text=True, timeout=300
    )


def test_make_then_check_and_bad_inputs(tmp_path):
    f = tmp_path / "eps.json.gz"
    made = _rtnav("episodes", "make", str(f), "--count", "2")
    assert made.returncode == 0, made.stderr
    checked = _rtnav("episodes", "check", str(f))
    assert checked.returncode == 0 and checked.stdout.startswith("4 episodes"), checked.stderr

    bad_flag = _rtnav("episodes", "check", str(f), "--convention", "yup")
    assert bad_flag.returncode == 2
    assert "unknown coordinate convention 'yup'" in bad_flag.stderr.strip().splitlines()[-1]

    data = json.loads(gzip.open(f).read())
    broken_id = data["episodes"][1]["episode_id"]
    del data["episodes"][1]["goals"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    out = _rtnav("episodes", "check", str(bad))
    assert out.returncode == 2
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("rtnav: error:") and f"episode {broken_id}" in last and "goals" in last

    unknown = _rtnav("episodes", "make", str(tmp_path / "x.json"), "--family", "castle")
    assert unknown.returncode == 2 and not (tmp_path / "x.json").exists()


def test_eval_rejects_an_episodes_file_of_another_family(tmp_path):
    f = tmp_path / "aliased.json"
    assert _rtnav("episodes", "make", str(f), "--count", "1", "--family", "aliased").returncode == 0
    out = tmp_path / "run"
    proc = _rtnav("eval", "--episodes-file", str(f), "--family", "office", "--out", str(out))
    assert proc.returncode == 2
    last = proc.stderr.strip().splitlines()[-1]
    assert "scene family 'aliased'" in last and "'office'" in last
    assert not out.exists() or not (out / "manifest.json").exists()
