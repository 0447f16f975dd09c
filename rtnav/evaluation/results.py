"""A run directory: resolved config, per-batch Parquet tables, a manifest for --resume.

Layout of `out/`:
    config.json              the run's full resolved configuration
    codes.json               the names of the integer codes the tables store (reason codes,
                             end reasons), so the tables decode without rtnav
    manifest.json            config hash and the finished batches
    episodes/batch-NNNNN.parquet   one row per (episode, configuration)
    steps/batch-NNNNN.parquet      one row per decision (the per-step decision log)
Columns with a unit carry it as Parquet field metadata (`unit`). Every file is written under a
temporary name and renamed, and a batch enters the manifest
only after both of its tables are on disk, so a killed run loses at most its current batch.

Infrastructure failures (rows that ended with protocol.END_INFRASTRUCTURE: no policy server
answered) are counted per batch in the manifest (`infrastructure_failures`). On --resume, the
runner reruns every batch that is not `clean()` (missing, or saved with such rows) and keeps
the clean ones. A rerun batch is replaced atomically: its new tables are written under new
names (batch-NNNNN-rK.parquet, K the attempt), the manifest (the one commit point: readers take
each batch's file name from it) then names them, and only then are the old files removed, so
a kill at any point leaves either the old or the new batch, never a mix.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

MANIFEST = "manifest.json"
CONFIG = "config.json"
CODES = "codes.json"


def code_names() -> dict:
    """codes.json: {"reason": {code: name}, "end_reason": {code: name}}; the step table's
    *_reason and track_outcome columns hold reason codes, the episode table's *_end_reason
    columns end reasons."""
    from rtnav.protocol import END_NAMES
    from rtnav.reason_codes import names_table

    return {
        "reason": {str(k): v for k, v in sorted(names_table().items())},
        "end_reason": {str(i): name for i, name in enumerate(END_NAMES)},
        "reason_columns": [
            "policy_reason", "hint_reason", "arbiter_reason", "stuck_reason",
            "verifier_reason", "follower_reason", "track_outcome",
        ],
        "end_reason_columns": ["outbound_end_reason", "return_end_reason"],
    }  # fmt: skip


def _atomic_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def strict(obj):
    """obj with every non-finite float (NaN, inf) as None, so the JSON is strict: readers that
    follow the JSON standard reject a bare NaN."""
    if isinstance(obj, dict):
        return {k: strict(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path: Path, obj) -> None:
    """Strict JSON (non-finite numbers as null), written atomically."""
    text = json.dumps(strict(obj), indent=2, sort_keys=True, allow_nan=False) + "\n"
    _atomic_bytes(Path(path), text.encode())


def write_parquet(
    path: Path, columns: dict[str, np.ndarray], units: dict[str, str] | None = None
) -> None:
    """columns: name -> 1-D array (all the same length); written atomically. units: column ->
    unit, stored as the field's metadata (`unit`), so a reader sees it without rtnav."""
    units = units or {}
    arrays = {k: pa.array(np.asarray(v)) for k, v in columns.items()}
    schema = pa.schema(
        [
            pa.field(k, a.type, metadata={"unit": units[k]} if k in units else None)
            for k, a in arrays.items()
        ]
    )
    table = pa.table(arrays, schema=schema)
    tmp = Path(path).with_name(Path(path).name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def config_hash(config: dict) -> str:
    blob = json.dumps(config, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


class RunDir:
    """A run's output directory (see the module docstring)."""

    def __init__(self, root: Path, config: dict, resume: bool):
        self.root = Path(root)
        self.config = config
        self.hash = config_hash(config)
        manifest_path = self.root / MANIFEST
        if manifest_path.exists():
            manifest = json.loads(manifest_path.read_text())
            if not resume:
                raise ValueError(
                    f"{self.root} already holds a run; pass --resume to continue it or "
                    "choose another --out"
                )
            if manifest.get("config_hash") != self.hash:
                raise ValueError(
                    f"{self.root} holds a run of another configuration "
                    f"(hash {manifest.get('config_hash')} != {self.hash}); nothing was changed"
                )
            self.manifest = manifest
        else:
            if self.root.exists() and any(self.root.iterdir()) and not resume:
                raise ValueError(f"{self.root} exists and is not an rtnav run directory")
            self.manifest = {"config_hash": self.hash, "batches": {}}
        (self.root / "episodes").mkdir(parents=True, exist_ok=True)
        (self.root / "steps").mkdir(parents=True, exist_ok=True)
        write_json(self.root / CONFIG, config)
        write_json(self.root / CODES, code_names())
        write_json(manifest_path, self.manifest)

    def finished(self) -> set[int]:
        """Indices of the batches saved (clean or not)."""
        return {int(k) for k in self.manifest["batches"]}

    def clean(self) -> set[int]:
        """Indices of the saved batches without infrastructure failures (kept on --resume)."""
        return {
            int(k)
            for k, v in self.manifest["batches"].items()
            if int(v.get("infrastructure_failures", 0)) == 0
        }

    def infrastructure_failures(self) -> int:
        """Episode x configuration rows of the saved batches that are infrastructure failures."""
        return sum(
            int(v.get("infrastructure_failures", 0)) for v in self.manifest["batches"].values()
        )

    def files(self) -> dict[int, str]:
        """Each saved batch's table file name (the same in episodes/ and steps/)."""
        return {int(k): v["file"] for k, v in self.manifest["batches"].items()}

    def commit_batch(self, index: int, episodes: dict, steps: dict, info: dict) -> None:
        """Save one batch's tables (replacing an earlier save of it atomically, see the module
        docstring). Its infrastructure failures are counted from the episode table's
        `infrastructure_failure` column (0 without one)."""
        old = self.manifest["batches"].get(str(index))
        attempt = 0 if old is None else int(old.get("attempt", 0)) + 1
        name = (
            f"batch-{index:05d}.parquet"
            if attempt == 0
            else f"batch-{index:05d}-r{attempt}.parquet"
        )
        failures = int(np.count_nonzero(episodes.get("infrastructure_failure", ())))
        from rtnav.evaluation.leg_tables import UNITS

        write_parquet(self.root / "episodes" / name, episodes, UNITS)
        write_parquet(self.root / "steps" / name, steps, UNITS)
        self.manifest["batches"][str(index)] = {
            "file": name,
            **info,
            "infrastructure_failures": failures,
            "attempt": attempt,
        }
        write_json(self.root / MANIFEST, self.manifest)
        if old is not None and old["file"] != name:
            for folder in ("episodes", "steps"):
                (self.root / folder / old["file"]).unlink(missing_ok=True)

    def episode_table(self) -> dict[str, np.ndarray]:
        """All saved batches' episode rows, concatenated, in batch order."""
        return read_tables(self.root / "episodes", sorted(self.finished()), self.files())

    def step_table(self) -> dict[str, np.ndarray]:
        """All saved batches' decision rows, concatenated, in batch order."""
        return read_tables(self.root / "steps", sorted(self.finished()), self.files())


def read_tables(
    folder: Path, batches: list[int], files: dict[int, str] | None = None
) -> dict[str, np.ndarray]:
    """The batches' tables in `folder`, concatenated. files: batch -> file name (a RunDir's
    `files()`; needed for batches that were rerun); default batch-NNNNN.parquet."""
    names = [files[i] if files is not None else f"batch-{i:05d}.parquet" for i in batches]
    tables = [pq.read_table(Path(folder) / name) for name in names]
    if not tables:
        return {}
    table = pa.concat_tables(tables)
    return {name: table.column(name).to_numpy() for name in table.column_names}
