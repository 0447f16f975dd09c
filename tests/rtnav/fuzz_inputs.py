"""Shared pieces of the fuzz tests: damaged bytes and JSON, the two run profiles, and
KnownDefect, how a fuzz test lists a defect reported in a reader owned elsewhere (so a fuzz
run still fails on every other one).

Profiles: FAST (the default suite, derandomised so it is the same run every time) and SLOW
(`pytest -m slow`: many more examples, a fresh random draw each run).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

FAST = settings(
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.function_scoped_fixture,
    ],
)
SLOW = settings(
    deadline=None,
    database=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.data_too_large,
        HealthCheck.function_scoped_fixture,
    ],
)


@st.composite
def damaged(draw, data: bytes, max_ops: int = 3) -> bytes:
    """data after 1..max_ops of: cut at a byte, flip a byte, insert bytes, delete a run."""
    b = bytearray(data)
    for op in draw(st.lists(st.sampled_from("cfid"), min_size=1, max_size=max_ops)):
        n = len(b)
        if op == "c":
            del b[draw(st.integers(0, max(n - 1, 0))) :]
        elif op == "f" and n:
            i = draw(st.integers(0, n - 1))
            b[i] ^= draw(st.integers(1, 255))
        elif op == "i":
            i = draw(st.integers(0, n))
            b[i:i] = draw(st.binary(min_size=1, max_size=24))
        elif op == "d" and n:
            i = draw(st.integers(0, n - 1))
            del b[i : draw(st.integers(i + 1, min(n, i + 64)))]
    return bytes(b)


JSON_LEAF = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)
JSON_VALUE = st.recursive(
    JSON_LEAF,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=8,
)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, (*prefix, i))


@st.composite
def mutated_json(draw, doc):
    """A deep copy of doc with 1..3 nodes replaced by random JSON values, deleted, or given a
    random extra key."""
    doc = json.loads(json.dumps(doc))
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p]
        if not paths:
            return draw(JSON_VALUE)
        path = draw(st.sampled_from(paths))
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        op = draw(st.sampled_from(["replace", "delete", "extra"]))
        if op == "replace":
            parent[path[-1]] = draw(JSON_VALUE)
        elif op == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = draw(JSON_VALUE)
    return doc


@dataclass(frozen=True)
class KnownDefect:
    """A defect the fuzz tests found in a reader owned elsewhere, reported, not yet fixed:
    an exception of `kind` whose message matches `message`, raised by `where` on `input`."""

    where: str
    input: str
    kind: type
    message: str

    def matches(self, err: BaseException) -> bool:
        return isinstance(err, self.kind) and re.search(self.message, str(err)) is not None


def known(err: BaseException, defects: tuple[KnownDefect, ...]) -> bool:
    """True when err is one of the reported defects."""
    return any(d.matches(err) for d in defects)
