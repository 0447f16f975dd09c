"""The run directory's recovery: checksummed batches, what --resume keeps and reruns (and why),
settings mismatches named by key, read-only opening and the safe removal behind --overwrite.
Synthetic tables only (no engine)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from rtnav.evaluation.results import RunDir, is_run_dir, remove_run, settings_diff

CONFIG = {"seed": 0, "runner": {"batch_episodes": 2, "block_chunks": 25}, "family": "office"}


def _tables(batch: int, infra: int = 0):
    n = 4
    episodes = {
        "batch": np.full(n, batch, np.int32),
        "episode_id": np.arange(n, dtype=np.int64) + 10 * batch,
        "configuration": np.array(["a", "a", "b", "b"]),
        "return_distance": np.linspace(0.5, 3.0, n),
        "infrastructure_failure": np.arange(n) < infra,
    }
    steps = {"batch": np.full(3, batch, np.int32), "t": np.arange(3, dtype=np.int32)}
    return episodes, steps


def _run(root, batches=(0, 1, 2, 3), infra=None):
    rd = RunDir(root, CONFIG, resume=False)
    for i in batches:
        rd.commit_batch(i, *_tables(i, (infra or {}).get(i, 0)), {"episodes": 2})
    return rd


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_commit_records_each_files_sha256_and_size(tmp_path):
    _run(tmp_path, batches=(0,))
    entry = json.loads((tmp_path / "manifest.json").read_text())["batches"]["0"]
    for table in ("episodes", "steps"):
        path = tmp_path / table / entry["file"]
        assert entry["sha256"][table] == _sha(path)
        assert entry["bytes"][table] == path.stat().st_size


def test_resume_keeps_intact_batches_and_names_why_the_others_rerun(tmp_path):
    _run(tmp_path, infra={3: 1})
    files = RunDir(tmp_path, CONFIG, resume=True).files()
    (tmp_path / "steps" / files[0]).unlink()  # deleted
    flipped = tmp_path / "episodes" / files[1]  # same size, one byte changed
    data = bytearray(flipped.read_bytes())
    data[len(data) // 2] ^= 0xFF
    flipped.write_bytes(bytes(data))
    cut = tmp_path / "steps" / files[2]  # truncated
    cut.write_bytes(cut.read_bytes()[:-7])
    resumed = RunDir(tmp_path, CONFIG, resume=True)
    assert resumed.clean() == set()
    kept, todo = resumed.resume_plan(5)
    assert kept == []
    assert "steps/batch-00000.parquet is missing" == todo[0]
    assert "episodes/batch-00001.parquet" in todo[1] and "SHA-256" in todo[1]
    assert "bytes" in todo[2] and "steps/batch-00002.parquet" in todo[2]
    assert todo[3] == "saved with 1 infrastructure failure row(s)"
    assert todo[4] == "not saved"
    # A rerun batch replaces the damaged one (new file name, old files gone) and is clean.
    for i in (0, 1):
        resumed.commit_batch(i, *_tables(i), {"episodes": 2})
    assert resumed.clean() == {0, 1}
    assert not (tmp_path / "episodes" / files[1]).exists()
    again = RunDir(tmp_path, CONFIG, resume=True)
    assert again.resume_plan(5)[0] == [0, 1]
    np.testing.assert_array_equal(
        RunDir.open(tmp_path).episode_table()["episode_id"][:8],
        np.concatenate([_tables(0)[0]["episode_id"], _tables(1)[0]["episode_id"]]),
    )


def test_an_old_manifest_without_checksums_is_verified_by_reading_the_files(tmp_path):
    _run(tmp_path, batches=(0, 1))
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    for entry in manifest["batches"].values():
        entry.pop("sha256")
        entry.pop("bytes")
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    bad = tmp_path / "episodes" / manifest["batches"]["1"]["file"]
    bad.write_bytes(bad.read_bytes()[:40])
    resumed = RunDir(tmp_path, CONFIG, resume=True)
    assert resumed.clean() == {0}
    assert "cannot be read as Parquet" in resumed.rerun_reasons()[1]


def test_a_settings_mismatch_names_each_differing_key(tmp_path):
    _run(tmp_path, batches=(0,))
    before = (tmp_path / "config.json").read_text()
    other = {**CONFIG, "runner": {"batch_episodes": 8, "block_chunks": 25}, "body": "go2"}
    with pytest.raises(ValueError) as err:
        RunDir(tmp_path, other, resume=True)
    text = str(err.value)
    assert "\n" not in text and "another configuration" in text
    assert "runner.batch_episodes: 2 -> 8" in text and 'body: (absent) -> "go2"' in text
    assert "block_chunks" not in text and "--overwrite" in text
    assert (tmp_path / "config.json").read_text() == before
    assert settings_diff({"a": [1, 2], "b": {"c": 1.5}}, {"a": [1, 2], "b": {"c": 2}}) == [
        "b.c: 1.5 -> 2"
    ]


def test_an_existing_run_needs_resume_or_overwrite(tmp_path):
    _run(tmp_path, batches=(0,))
    with pytest.raises(ValueError, match="--resume.*--overwrite"):
        RunDir(tmp_path, CONFIG, resume=False)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    for resume in (False, True):
        with pytest.raises(ValueError, match="not an rtnav run directory"):
            RunDir(other, CONFIG, resume=resume)
    assert [p.name for p in other.iterdir()] == ["notes.txt"]


def test_open_reads_a_run_without_writing(tmp_path):
    _run(tmp_path, batches=(0, 1))
    before = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in tmp_path.rglob("*") if p.is_file()}
    rd = RunDir.open(tmp_path)
    assert rd.clean() == {0, 1} and rd.config == CONFIG
    assert len(rd.step_table()["t"]) == 6
    after = {p: (p.stat().st_mtime_ns, p.read_bytes()) for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before
    (tmp_path / "x").mkdir()
    with pytest.raises(ValueError, match="not an rtnav run directory"):
        RunDir.open(tmp_path / "x")
    (tmp_path / "x" / "manifest.json").write_text("{not json")
    (tmp_path / "x" / "config.json").write_text("{}")
    with pytest.raises(ValueError, match="manifest cannot be read"):
        RunDir.open(tmp_path / "x")


def test_remove_run_removes_a_run_and_refuses_anything_else(tmp_path):
    run = tmp_path / "run"
    _run(run, batches=(0, 1))
    for extra in ("table1.md", "summary.json", "manifest.json.tmp"):
        (run / extra).write_text("x")
    (run / "staged" / "batch-00002").mkdir(parents=True)
    (run / "staged" / "batch-00002" / "info.json").write_text("{}")
    (run / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="notes.txt"):
        remove_run(run)
    assert is_run_dir(run) and (run / "episodes").is_dir()  # nothing removed
    (run / "notes.txt").unlink()
    remove_run(run)
    assert run.is_dir() and list(run.iterdir()) == []
    fresh = RunDir(run, CONFIG, resume=False)  # the folder takes a new run
    assert fresh.finished() == set()
    plain = tmp_path / "plain"
    plain.mkdir()
    (plain / "data.csv").write_text("1,2")
    with pytest.raises(ValueError, match="not an rtnav run directory"):
        remove_run(plain)
    assert (plain / "data.csv").exists()


def test_a_run_killed_before_its_manifest_starts_afresh(tmp_path):
    # What RunDir writes before its manifest: the table folders and config.json.
    (tmp_path / "episodes").mkdir()
    (tmp_path / "steps").mkdir()
    (tmp_path / "config.json").write_text("{}")
    assert not is_run_dir(tmp_path)
    rd = RunDir(tmp_path, CONFIG, resume=False)
    assert rd.finished() == set() and is_run_dir(tmp_path)
