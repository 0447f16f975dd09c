"""The rows file: round trip, directory reading, and clear errors on bad files."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from rtnav.reliability.learned import FeatureSchema
from rtnav.train_reliability.rows import (
    META_KEY,
    make_rows,
    read_rows,
    rows_fingerprint,
    write_rows,
)
from rtnav.train_reliability.synthetic import synthetic_rows


@pytest.fixture(scope="module")
def rows():
    return synthetic_rows(300, 9, seed=2)


def test_round_trip(tmp_path, rows):
    path = write_rows(tmp_path / "r.parquet", rows)
    back = read_rows(path)
    assert back.schema == rows.schema
    np.testing.assert_array_equal(back.features, rows.features)  # NaN in the same places
    assert np.isnan(back.features).any()
    for name in ("bad", "bearing_error_deg", "distance_error_m", "episode_id", "scene_seed",
                 "family", "config", "step"):  # fmt: skip
        np.testing.assert_array_equal(getattr(back, name), getattr(rows, name))
    assert rows_fingerprint(back) == rows_fingerprint(rows)
    assert rows_fingerprint(rows.take(np.arange(299))) != rows_fingerprint(rows)


def test_directory_concatenates(tmp_path, rows):
    write_rows(tmp_path / "a.parquet", rows.take(np.arange(100)))
    write_rows(tmp_path / "b.parquet", rows.take(np.arange(100, 300)))
    back = read_rows(tmp_path)
    np.testing.assert_array_equal(back.episode_id, rows.episode_id)
    other = synthetic_rows(10, 8, seed=0)
    write_rows(tmp_path / "c.parquet", other)
    with pytest.raises(ValueError, match="cannot join"):
        read_rows(tmp_path)


def _rewrite(src, dst, edit):
    table = pq.read_table(src)
    pq.write_table(edit(table), dst)


def test_clear_errors(tmp_path, rows):
    src = write_rows(tmp_path / "r.parquet", rows)
    bad = tmp_path / "bad.parquet"
    cases = [
        (lambda t: t.drop(["episode_id"]), "missing column\\(s\\) \\['episode_id'\\]"),
        (lambda t: t.drop(["feat_003"]), "feat_003"),
        (
            lambda t: t.set_column(
                t.schema.get_field_index("feat_001"),
                "feat_001",
                t.column("feat_001").cast(pa.float64()),
            ),
            "'feat_001' must be float32",
        ),  # fmt: skip
        (
            lambda t: t.set_column(
                t.schema.get_field_index("bad_bearing"),
                "bad_bearing",
                pa.array(~t.column("bad_bearing").to_numpy()),
            ),
            "'bad_bearing' disagrees with the errors",
        ),  # fmt: skip
        (
            lambda t: t.set_column(
                t.schema.get_field_index("family"), "family", pa.array(np.arange(t.num_rows))
            ),
            "'family' must be str",
        ),  # fmt: skip
        (lambda t: t.replace_schema_metadata({}), "not written by write_rows"),
        (
            lambda t: t.replace_schema_metadata(
                {META_KEY: json.dumps({"format_version": 99}).encode()}
            ),
            "format version 99",
        ),
    ]
    for edit, message in cases:
        _rewrite(src, bad, edit)
        with pytest.raises(ValueError, match=message):
            read_rows(bad)
    (tmp_path / "junk.parquet").write_bytes(b"not parquet")
    with pytest.raises(ValueError, match="not a readable Parquet"):
        read_rows(tmp_path / "junk.parquet")
    with pytest.raises(FileNotFoundError):
        read_rows(tmp_path / "absent.parquet")


def test_make_rows_checks():
    schema = FeatureSchema(("a", "b"), "v1")
    kw = dict(bearing_error_deg=[1.0], distance_error_m=[0.1], episode_id=[0], scene_seed=[0],
              family=["office"], config=["online"], step=[0])  # fmt: skip
    r = make_rows(np.zeros((1, 2)), schema, **kw)
    assert r.bad.tolist() == [[False, False, False]]
    with pytest.raises(ValueError, match="features must be \\[N, 2\\]"):
        make_rows(np.zeros((1, 3)), schema, **kw)
    with pytest.raises(ValueError, match="step must be"):
        make_rows(np.zeros((1, 2)), schema, **{**kw, "step": [0, 1]})
    with pytest.raises(ValueError, match="duplicate"):
        FeatureSchema(("a", "a"), "v1")
    with pytest.raises(ValueError, match="reserved"):
        write_rows(
            "unused.parquet", make_rows(np.zeros((1, 1)), FeatureSchema(("step",), "v"), **kw)
        )
