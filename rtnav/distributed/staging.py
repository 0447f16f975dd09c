"""Per-batch results of shard tasks in the shared run directory, and their commit.

Layout under the run directory (beside the RunDir files, rtnav.evaluation.results):

    staged/batch-NNNNN/episodes.parquet, steps.parquet, info.json
        one finished batch, written by a worker. The folder is filled under a temporary name
        and renamed into place, so it exists complete or not at all; if two attempts of a
        shard finish the same batch (a worker thought dead that was not), the first rename
        wins and the other copy is dropped (the two are identical: same seeds, same inputs).
    shards/shard-KKKKK/attempt-*.json
        one record per attempt of shard K (node, pid, start time): how often Ray retried it.

The driver is the only writer of the RunDir manifest: it commits a staged batch with
`RunDir.commit_batch` (the same files and manifest entry a local run writes) and then removes
the staged folder. A driver killed between the two leaves the batch both committed and staged;
the next run sees it clean in the manifest and drops the staged copy.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from pathlib import Path

import pyarrow.parquet as pq

from rtnav.evaluation.results import RunDir, write_json, write_parquet

STAGED = "staged"
SHARDS = "shards"


def staged_dir(root: Path, batch: int) -> Path:
    return Path(root) / STAGED / f"batch-{batch:05d}"


def stage_batch(root: Path, batch: int, episodes: dict, steps: dict, info: dict) -> bool:
    """Write one finished batch atomically; False when another attempt staged it first (this
    copy is then discarded)."""
    final = staged_dir(root, batch)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f".{final.name}.{uuid.uuid4().hex}.tmp"
    tmp.mkdir()
    try:
        write_parquet(tmp / "episodes.parquet", episodes)
        write_parquet(tmp / "steps.parquet", steps)
        write_json(tmp / "info.json", info)
        try:
            os.rename(tmp, final)  # atomic; fails if `final` exists (and is not empty)
        except OSError:
            if final.is_dir():
                return False
            raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return True


def staged_batches(root: Path) -> list[int]:
    """Indices of the batches staged complete under `root`."""
    folder = Path(root) / STAGED
    if not folder.is_dir():
        return []
    return sorted(
        int(p.name.split("-")[1])
        for p in folder.iterdir()
        if p.is_dir() and p.name.startswith("batch-")
    )


def _columns(path: Path) -> dict:
    table = pq.read_table(path)
    return {name: table.column(name).to_numpy() for name in table.column_names}


def read_staged(root: Path, batch: int) -> tuple[dict, dict, dict]:
    """(episode columns, decision columns, info) of a staged batch."""
    folder = staged_dir(root, batch)
    info = json.loads((folder / "info.json").read_text())
    return _columns(folder / "episodes.parquet"), _columns(folder / "steps.parquet"), info


def commit_staged(run_dir: RunDir, batch: int) -> None:
    """Move a staged batch into the run directory's tables and manifest (then unstage it)."""
    episodes, steps, info = read_staged(run_dir.root, batch)
    # The manifest entry a local run writes; where it ran is in the driver's shard manifest.
    run_dir.commit_batch(batch, episodes, steps, {"episodes": int(info["episodes"])})
    shutil.rmtree(staged_dir(run_dir.root, batch))


def drop_staged(root: Path, batch: int) -> None:
    shutil.rmtree(staged_dir(root, batch), ignore_errors=True)


def record_attempt(root: Path, shard: int, node: str, pid: int) -> Path:
    """Note that an attempt of `shard` started on `node` (process `pid`)."""
    folder = Path(root) / SHARDS / f"shard-{shard:05d}"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"attempt-{node}-{pid}-{uuid.uuid4().hex[:8]}.json"
    write_json(path, {"shard": shard, "node": node, "pid": pid, "started": time.time()})
    return path


def attempts(root: Path, shard: int) -> list[dict]:
    """The attempt records of `shard`, oldest first."""
    folder = Path(root) / SHARDS / f"shard-{shard:05d}"
    if not folder.is_dir():
        return []
    records = [json.loads(p.read_text()) for p in folder.glob("attempt-*.json")]
    return sorted(records, key=lambda r: r["started"])
