"""A run directory: resolved config, per-batch Parquet tables, a manifest for --resume.

Layout of `out/`:
    config.json              the run's full resolved configuration
    codes.json               the names of the integer codes the tables store (reason codes,
                             end reasons), so the tables decode without rtnav
    manifest.json            config hash and the finished batches (per batch: its file name,
                             the SHA-256 and size of both of its Parquet files, its
                             infrastructure failures, its attempt number)
    episodes/batch-NNNNN.parquet   one row per (episode, configuration)
    steps/batch-NNNNN.parquet      one row per decision (the per-step decision log)
Columns with a unit carry it as Parquet field metadata (`unit`). Every file is written under a
temporary name and renamed, and a batch enters the manifest
only after both of its tables are on disk, so a killed run loses at most its current batch.

Infrastructure failures (rows that ended with protocol.END_INFRASTRUCTURE: no policy server
answered) are counted per batch in the manifest (`infrastructure_failures`). On --resume, the
runner reruns every batch that is not `clean()` and keeps the clean ones. A batch is clean when
it was saved without such rows and both of its files are intact: present, of the size and
SHA-256 the manifest recorded (a manifest written before checksums were kept: readable as
Parquet). `rerun_reasons()` says why each other saved batch is rerun. A rerun batch is replaced
atomically: its new tables are written under new
names (batch-NNNNN-rK.parquet, K the attempt), the manifest (the one commit point: readers take
each batch's file name from it) then names them, and only then are the old files removed, so
a kill at any point leaves either the old or the new batch, never a mix.

A run directory is only reused on purpose: an existing one is resumed (same settings, or a
ValueError naming each setting that differs) or removed whole by `remove_run` (only a folder
that holds a run and nothing else).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

MANIFEST = "manifest.json"
CONFIG = "config.json"
CODES = "codes.json"
TABLES = ("episodes", "steps")

# What a run directory may hold besides its tables: the files `rtnav eval` and `rtnav report`
# write beside them, and the distributed driver's folders (rtnav.distributed: staged batches,
# shard attempts). `remove_run` removes these and refuses a folder holding anything else.
RUN_FILES = (
    CONFIG, CODES, MANIFEST, "table1.md", "table2.txt", "summary.json", "shards.json", "cohort.json"
)  # fmt: skip
RUN_FOLDERS = (*TABLES, "staged", "shards", "figures")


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


def file_digest(path: Path) -> tuple[str, int]:
    """(SHA-256 hex digest, size in bytes) of a file, read in 1 MiB pieces."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for piece in iter(lambda: f.read(1 << 20), b""):
            h.update(piece)
    return h.hexdigest(), Path(path).stat().st_size


def check_batch(root: Path, entry: dict) -> str | None:
    """None when both table files of a manifest entry are intact, else why not (one line).
    Intact: present and, where the manifest kept them, of its size and SHA-256; an entry
    without checksums (an older manifest) is checked by reading the file as Parquet."""
    for table in TABLES:
        rel = f"{table}/{entry['file']}"
        path = Path(root) / table / entry["file"]
        if not path.is_file():
            return f"{rel} is missing"
        want = entry.get("sha256", {}).get(table)
        if want is None:
            try:
                pq.read_table(path)
            except Exception as err:  # any reader failure means the file is not usable
                return f"{rel} cannot be read as Parquet ({type(err).__name__})"
            continue
        digest, size = file_digest(path)
        recorded = entry.get("bytes", {}).get(table)
        if recorded is not None and size != recorded:
            return f"{rel} has {size} bytes, the manifest recorded {recorded}"
        if digest != want:
            return f"{rel} does not match its SHA-256 in the manifest"
    return None


def _flat(obj, prefix: str = "") -> dict[str, object]:
    """Nested dicts as {dotted key: leaf value} (lists are leaves)."""
    if isinstance(obj, dict) and obj:
        out: dict[str, object] = {}
        for k, v in obj.items():
            out.update(_flat(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: obj}


_ABSENT = object()


def _shown(v, width: int = 48) -> str:
    if v is _ABSENT:
        return "(absent)"
    text = json.dumps(v, sort_keys=True)
    return text if len(text) <= width else text[: width - 3] + "..."


def settings_diff(saved: dict, new: dict) -> list[str]:
    """`key: saved -> new` per dotted setting key whose value differs (the new config's key
    order, then keys only the saved one has). Both are compared as their JSON."""
    a = _flat(json.loads(json.dumps(strict(saved))))
    b = _flat(json.loads(json.dumps(strict(new))))
    keys = list(b) + [k for k in a if k not in b]
    return [
        f"{k}: {_shown(a.get(k, _ABSENT))} -> {_shown(b.get(k, _ABSENT))}"
        for k in keys
        if a.get(k, _ABSENT) != b.get(k, _ABSENT)
    ]


def _read_json(path: Path, what: str) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        why = type(err).__name__
        raise ValueError(f"{path}: the run's {what} cannot be read ({why})") from None


def is_run_dir(root: Path) -> bool:
    """Whether root holds a run (its manifest and config)."""
    return (Path(root) / MANIFEST).is_file() and (Path(root) / CONFIG).is_file()


def foreign_entries(root: Path) -> list[str]:
    """Entries of the folder root that are no part of a run (atomic writes' *.tmp leftovers
    are part of one)."""
    known = set(RUN_FILES) | set(RUN_FOLDERS)
    return sorted(
        p.name for p in Path(root).iterdir() if p.name not in known and not p.name.endswith(".tmp")
    )


def remove_run(root: Path, dry_run: bool = False) -> None:
    """Remove the run in root (`rtnav eval --overwrite`), leaving the empty folder. Only a
    folder that holds a run and nothing else: anything else raises ValueError and nothing is
    removed. The manifest goes last, so a removal cut short leaves a run whose missing
    batches --resume reruns and that --overwrite removes again. dry_run: only the checks."""
    root = Path(root)
    if not is_run_dir(root):
        raise ValueError(
            f"{root} is not an rtnav run directory (no {MANIFEST} and {CONFIG}); nothing removed"
        )
    foreign = foreign_entries(root)
    if foreign:
        shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise ValueError(
            f"{root} holds files that are no part of a run ({shown}); nothing removed: move "
            "them or choose another --out"
        )
    if dry_run:
        return
    for p in sorted(root.iterdir(), key=lambda p: p.name == MANIFEST):
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


class RunDir:
    """A run's output directory (see the module docstring).

    RunDir(root, config, resume) starts a run in root (absent or empty) or, with resume,
    continues the run there of the same config. `RunDir.open(root)` reads an existing run
    without writing anything."""

    def __init__(self, root: Path, config: dict, resume: bool):
        self.root = Path(root)
        self.config = config
        self.hash = config_hash(config)
        self._checks: dict[int, str | None] | None = None
        manifest_path = self.root / MANIFEST
        if manifest_path.exists():
            manifest = _read_json(manifest_path, "manifest")
            if not resume:
                raise ValueError(
                    f"{self.root} already holds a run; pass --resume to continue it (or "
                    "--overwrite to replace it) or choose another --out"
                )
            if manifest.get("config_hash") != self.hash:
                raise ValueError(self._mismatch(manifest.get("config_hash")))
            self.manifest = manifest
        else:
            # A folder holding only a run's files but no manifest is a run killed before its
            # first write: it starts afresh (the manifest is the commit point).
            if self.root.exists() and (not self.root.is_dir() or foreign_entries(self.root)):
                raise ValueError(f"{self.root} exists and is not an rtnav run directory")
            self.manifest = {"config_hash": self.hash, "batches": {}}
        for table in TABLES:
            (self.root / table).mkdir(parents=True, exist_ok=True)
        write_json(self.root / CONFIG, config)
        write_json(self.root / CODES, code_names())
        write_json(manifest_path, self.manifest)

    @classmethod
    def open(cls, root: Path) -> RunDir:
        """The run in root, read only (nothing is written). A folder without a run, or whose
        manifest or config cannot be read, raises a one-line ValueError."""
        root = Path(root)
        if not is_run_dir(root):
            raise ValueError(f"{root} is not an rtnav run directory (no {MANIFEST} and {CONFIG})")
        self = cls.__new__(cls)
        self.root = root
        self.config = _read_json(root / CONFIG, "config")
        self.manifest = _read_json(root / MANIFEST, "manifest")
        if not isinstance(self.manifest.get("batches"), dict):
            raise ValueError(f"{root / MANIFEST}: no batches table; not an rtnav manifest")
        self.hash = self.manifest.get("config_hash")
        self._checks = None
        return self

    def _mismatch(self, saved_hash) -> str:
        """The one-line error of a resume with other settings: each differing setting."""
        head = f"{self.root} holds a run of another configuration"
        tail = "nothing was changed (--overwrite replaces the run)"
        try:
            saved = json.loads((self.root / CONFIG).read_text())
        except (OSError, ValueError):
            return f"{head} (hash {saved_hash} != {self.hash}); {tail}"
        diff = settings_diff(saved, self.config)
        if not diff:  # same values, other hash: a config.json edited by hand
            return f"{head} (hash {saved_hash} != {self.hash}, same {CONFIG}); {tail}"
        shown = "; ".join(diff[:8]) + (f"; and {len(diff) - 8} more" if len(diff) > 8 else "")
        return f"{head}, {len(diff)} setting(s) differ (saved -> now): {shown}; {tail}"

    def finished(self) -> set[int]:
        """Indices of the batches saved (clean or not)."""
        return {int(k) for k in self.manifest["batches"]}

    def checks(self) -> dict[int, str | None]:
        """Per saved batch: None when its files are intact, else why not (`check_batch`).
        Checked once per RunDir (the files are hashed), then kept up to date by commits."""
        if self._checks is None:
            self._checks = {
                int(k): check_batch(self.root, v) for k, v in self.manifest["batches"].items()
            }
        return self._checks

    def rerun_reasons(self) -> dict[int, str]:
        """Saved batches that are not clean, each with why (a damaged file first)."""
        out = {}
        for k, v in self.manifest["batches"].items():
            damaged = self.checks()[int(k)]
            failures = int(v.get("infrastructure_failures", 0))
            if damaged:
                out[int(k)] = damaged
            elif failures:
                out[int(k)] = f"saved with {failures} infrastructure failure row(s)"
        return out

    def clean(self) -> set[int]:
        """Indices of the saved batches without infrastructure failures whose files are intact
        (kept on --resume)."""
        return self.finished() - set(self.rerun_reasons())

    def resume_plan(self, n_batches: int) -> tuple[list[int], dict[int, str]]:
        """(batches kept, {batch: why it runs}) of a run of n_batches batches."""
        reasons = self.rerun_reasons()
        kept = sorted(i for i in self.clean() if i < n_batches)
        todo = {i: reasons.get(i, "not saved") for i in range(n_batches) if i not in kept}
        return kept, todo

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
        docstring) with their checksums. Its infrastructure failures are counted from the
        episode table's `infrastructure_failure` column (0 without one)."""
        old = self.manifest["batches"].get(str(index))
        attempt = 0 if old is None else int(old.get("attempt", 0)) + 1
        name = (
            f"batch-{index:05d}.parquet"
            if attempt == 0
            else f"batch-{index:05d}-r{attempt}.parquet"
        )
        failures = int(np.count_nonzero(episodes.get("infrastructure_failure", ())))
        from rtnav.evaluation.leg_tables import UNITS

        digests = {}
        for table, columns in zip(TABLES, (episodes, steps), strict=True):
            write_parquet(self.root / table / name, columns, UNITS)
            digests[table] = file_digest(self.root / table / name)
        self.manifest["batches"][str(index)] = {
            "file": name,
            **info,
            "infrastructure_failures": failures,
            "attempt": attempt,
            "sha256": {t: d[0] for t, d in digests.items()},
            "bytes": {t: d[1] for t, d in digests.items()},
        }
        write_json(self.root / MANIFEST, self.manifest)
        if self._checks is not None:
            self._checks[index] = None
        if old is not None and old["file"] != name:
            for table in TABLES:
                (self.root / table / old["file"]).unlink(missing_ok=True)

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
