"""Digests of a run's tables, column by column, to pin a seeded run's results.

Floats are rounded to `decimals` before hashing so that a pin holds across machines whose
last-bit float results differ; any change of a decision (an action, a code, an outcome) still
changes its column's digest. Regenerate a pin only for a deliberate behaviour change:
`RTNAV_WRITE_PINS=1 python -m pytest <test>` writes the file and the test then fails, so a
rewrite is never silent.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

PINS = Path(__file__).with_name("pinned")


def column_digest(values: np.ndarray, decimals: int = 4) -> str:
    a = np.asarray(values)
    if a.dtype.kind == "f":
        data = np.round(a.astype(np.float64), decimals)
        data[data == 0] = 0.0  # -0.0 and 0.0 alike
        raw = data.tobytes()
    elif a.dtype.kind in "biu":
        raw = a.astype(np.int64).tobytes()
    else:
        raw = "\x1f".join(str(v) for v in a.tolist()).encode()
    return hashlib.sha256(raw).hexdigest()[:16]


def table_digests(table: dict[str, np.ndarray]) -> dict[str, str]:
    return {k: column_digest(v) for k, v in sorted(table.items())}


def check_pin(name: str, tables: dict[str, dict[str, np.ndarray]]) -> None:
    """Assert the tables' digests equal the pin `name` (see the module docstring)."""
    got = {t: table_digests(v) for t, v in sorted(tables.items())}
    path = PINS / f"{name}.json"
    if os.environ.get("RTNAV_WRITE_PINS"):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
        raise AssertionError(f"pin {path.name} written; rerun without RTNAV_WRITE_PINS")
    want = json.loads(path.read_text())
    diff = [
        f"{t}.{c}"
        for t in sorted(set(want) | set(got))
        for c in sorted(set(want.get(t, {})) | set(got.get(t, {})))
        if want.get(t, {}).get(c) != got.get(t, {}).get(c)
    ]
    assert not diff, f"pinned run {name} changed in {len(diff)} columns: {', '.join(diff[:12])}"
