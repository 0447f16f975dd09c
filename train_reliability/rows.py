"""The rows file: one row per reliability decision, Parquet, the input of training.

Columns (one row per decision of an episode's Return leg):
  <feature names>      float32, one column per tracker decision feature, in schema order;
                       NaN = missing (the model handles it). Any names not listed below.
  bad_pose, bad_bearing, bad_distance   bool labels (`labels.labels_from_errors`)
  bearing_error_deg    float, the route estimate's bearing error against the simulator
  distance_error_m     float, its distance error (m)
  episode_id           int, the physical episode (sample weights balance these)
  scene_seed           int, with `family` the scene: splits are grouped by (family, scene_seed)
  family               str, scene family (held-out families test generalisation)
  config               str, the configuration whose Return produced the row
  step                 int, decision index within the leg
File metadata (Parquet key-value, key `rtnav.reliability_rows`, JSON): `format_version`,
`schema` {"version", "names"} (the feature columns, in order), and the label tolerances
`bearing_bad_deg`, `distance_bad_m`. `read_rows` checks all of it and that the labels follow
from the errors under those tolerances, and says which column is wrong. A directory of such
files (same schema) reads as their concatenation, in file-name order.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from rtnav.reliability.learned import FeatureSchema
from rtnav.train_reliability.labels import (
    BEARING_BAD_DEG,
    DISTANCE_BAD_M,
    LABEL_COLUMNS,
    labels_from_errors,
)

ROWS_FORMAT_VERSION = 1
META_KEY = b"rtnav.reliability_rows"
ERROR_COLUMNS = ("bearing_error_deg", "distance_error_m")
ID_COLUMNS = ("episode_id", "scene_seed", "family", "config", "step")
RESERVED = LABEL_COLUMNS + ERROR_COLUMNS + ID_COLUMNS


@dataclass(frozen=True)
class Rows:
    """Decisions in memory. features [N, F] float32 (NaN = missing); bad [N, 3] bool
    (pose, bearing, distance); errors and ids [N]."""

    schema: FeatureSchema
    features: np.ndarray
    bad: np.ndarray
    bearing_error_deg: np.ndarray
    distance_error_m: np.ndarray
    episode_id: np.ndarray
    scene_seed: np.ndarray
    family: np.ndarray
    config: np.ndarray
    step: np.ndarray

    def __len__(self) -> int:
        return int(self.features.shape[0])

    def take(self, index: np.ndarray) -> Rows:
        """The rows at index (int indices or a boolean mask)."""
        return Rows(
            schema=self.schema,
            **{k: getattr(self, k)[index] for k in _ARRAY_FIELDS},
        )

    def without_columns(self, names: tuple[str, ...]) -> Rows:
        """The rows with feature columns `names` left out (the schema keeps the rest, in
        order); a name the schema lacks is a ValueError."""
        names = tuple(names)
        unknown = [n for n in names if n not in set(self.schema.names)]
        if unknown:
            raise ValueError(
                f"{len(unknown)} excluded column(s) are not in the rows' schema, e.g. {unknown[:5]}"
            )
        drop = set(names)
        keep = [i for i, n in enumerate(self.schema.names) if n not in drop]
        if not keep:
            raise ValueError("every feature column is excluded: nothing left to train on")
        schema = FeatureSchema(
            names=tuple(self.schema.names[i] for i in keep), version=self.schema.version
        )
        return replace(self, schema=schema, features=self.features[:, keep])

    def scene_keys(self) -> np.ndarray:
        """[N] str `family/scene_seed`: the grouping unit of every split."""
        return np.char.add(np.char.add(self.family.astype(str), "/"), self.scene_seed.astype(str))


_ARRAY_FIELDS = (
    "features", "bad", "bearing_error_deg", "distance_error_m", "episode_id", "scene_seed",
    "family", "config", "step",
)  # fmt: skip


def make_rows(
    features: np.ndarray,
    schema: FeatureSchema,
    *,
    bearing_error_deg: np.ndarray,
    distance_error_m: np.ndarray,
    episode_id: np.ndarray,
    scene_seed: np.ndarray,
    family: np.ndarray,
    config: np.ndarray,
    step: np.ndarray,
) -> Rows:
    """Rows with labels computed from the errors (paper tolerances); shapes checked."""
    feats = np.asarray(features, np.float32)
    if feats.ndim != 2 or feats.shape[1] != len(schema.names):
        raise ValueError(f"features must be [N, {len(schema.names)}], got {feats.shape}")
    n = feats.shape[0]
    cols = {
        "bearing_error_deg": np.asarray(bearing_error_deg, np.float64),
        "distance_error_m": np.asarray(distance_error_m, np.float64),
        "episode_id": np.asarray(episode_id, np.int64),
        "scene_seed": np.asarray(scene_seed, np.int64),
        "family": np.asarray(family, str),
        "config": np.asarray(config, str),
        "step": np.asarray(step, np.int64),
    }
    for k, v in cols.items():
        if v.shape != (n,):
            raise ValueError(f"{k} must be [{n}], got shape {v.shape}")
    bad = labels_from_errors(cols["bearing_error_deg"], cols["distance_error_m"])
    return Rows(schema=schema, features=feats, bad=bad, **cols)


def rows_fingerprint(rows: Rows) -> str:
    """16 hex digits of SHA-256 over the schema and every column (identifies a rows set)."""
    h = hashlib.sha256(rows.schema.fingerprint().encode())
    for name in _ARRAY_FIELDS:
        a = getattr(rows, name)
        a = a.astype("U") if a.dtype.kind in "OU" else np.ascontiguousarray(a)
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def write_rows(path: str | Path, rows: Rows) -> Path:
    """Write rows as one Parquet file (atomically: temporary name, then rename)."""
    clash = sorted(set(rows.schema.names) & set(RESERVED))
    if clash:
        raise ValueError(f"feature names clash with reserved columns: {clash}")
    arrays = {n: pa.array(rows.features[:, i]) for i, n in enumerate(rows.schema.names)}
    for i, name in enumerate(LABEL_COLUMNS):
        arrays[name] = pa.array(rows.bad[:, i])
    for name in ERROR_COLUMNS + ID_COLUMNS:
        arrays[name] = pa.array(getattr(rows, name))
    meta = {
        "format_version": ROWS_FORMAT_VERSION,
        "schema": {"version": rows.schema.version, "names": list(rows.schema.names)},
        "bearing_bad_deg": BEARING_BAD_DEG,
        "distance_bad_m": DISTANCE_BAD_M,
    }
    table = pa.table(arrays).replace_schema_metadata({META_KEY: json.dumps(meta).encode()})
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def _fail(path: Path, message: str) -> None:
    raise ValueError(f"rows file {str(path)!r}: {message}")


def _read_one(path: Path) -> Rows:
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as err:
        _fail(path, f"not a readable Parquet file ({str(err).splitlines()[0]})")
    raw = (table.schema.metadata or {}).get(META_KEY)
    if raw is None:
        _fail(path, f"no {META_KEY.decode()!r} metadata: not written by write_rows")
    meta = json.loads(raw)
    if meta.get("format_version") != ROWS_FORMAT_VERSION:
        got = meta.get("format_version")
        _fail(path, f"format version {got!r}, expected {ROWS_FORMAT_VERSION}")
    schema = FeatureSchema(tuple(meta["schema"]["names"]), meta["schema"]["version"])
    have = set(table.column_names)
    missing = [c for c in (*schema.names, *RESERVED) if c not in have]
    if missing:
        _fail(path, f"missing column(s) {missing[:5]}")

    def col(name: str, kinds: str, what: str) -> np.ndarray:
        c = table.column(name)
        if c.null_count:
            _fail(path, f"column {name!r} has {c.null_count} null(s)")
        a = c.to_numpy(zero_copy_only=False)
        if a.dtype.kind not in kinds:
            _fail(path, f"column {name!r} must be {what}, got {c.type}")
        return a

    feats = np.empty((table.num_rows, len(schema.names)), np.float32)
    for i, name in enumerate(schema.names):
        kind = table.schema.field(name).type
        if kind != pa.float32():
            _fail(path, f"feature column {name!r} must be float32, got {kind}")
        feats[:, i] = table.column(name).fill_null(np.nan).to_numpy()
    bad = np.stack([col(c, "b", "bool") for c in LABEL_COLUMNS], axis=-1)
    bearing = col("bearing_error_deg", "f", "float").astype(np.float64)
    distance = col("distance_error_m", "f", "float").astype(np.float64)
    try:
        expect = labels_from_errors(
            bearing, distance, meta.get("bearing_bad_deg"), meta.get("distance_bad_m")
        )
    except (ValueError, TypeError) as err:
        _fail(path, str(err))
    wrong = (bad != expect).sum(axis=0)
    for name, w in zip(LABEL_COLUMNS, wrong, strict=True):
        if w:
            _fail(path, f"column {name!r} disagrees with the errors in {int(w)} row(s)")
    return Rows(
        schema=schema,
        features=feats,
        bad=bad,
        bearing_error_deg=bearing,
        distance_error_m=distance,
        episode_id=col("episode_id", "iu", "int").astype(np.int64),
        scene_seed=col("scene_seed", "iu", "int").astype(np.int64),
        family=col("family", "OUS", "str").astype(str),
        config=col("config", "OUS", "str").astype(str),
        step=col("step", "iu", "int").astype(np.int64),
    )


def concat_rows(parts: list[Rows]) -> Rows:
    """Rows of several files of one schema, in order."""
    if not parts:
        raise ValueError("no rows to concatenate")
    schema = parts[0].schema
    for p in parts[1:]:
        if p.schema != schema:
            raise ValueError(
                f"rows of feature schema {p.schema.version!r} ({len(p.schema.names)} names) "
                f"cannot join rows of {schema.version!r} ({len(schema.names)} names)"
            )
    return Rows(
        schema=schema,
        **{k: np.concatenate([getattr(p, k) for p in parts]) for k in _ARRAY_FIELDS},
    )


def read_rows(path: str | Path) -> Rows:
    """Rows from a file written by `write_rows`, or from a directory of them (*.parquet)."""
    path = Path(path)
    if path.is_dir():
        files = sorted(path.glob("*.parquet"))
        if not files:
            raise FileNotFoundError(f"no *.parquet rows files in {str(path)!r}")
        return concat_rows([_read_one(f) for f in files])
    if not path.exists():
        raise FileNotFoundError(f"rows file {str(path)!r} does not exist")
    rows = _read_one(path)
    if len(rows) == 0:
        _fail(path, "no rows")
    return rows


__all__ = [
    "ERROR_COLUMNS",
    "ID_COLUMNS",
    "LABEL_COLUMNS",
    "RESERVED",
    "ROWS_FORMAT_VERSION",
    "Rows",
    "concat_rows",
    "make_rows",
    "read_rows",
    "rows_fingerprint",
    "write_rows",
]
