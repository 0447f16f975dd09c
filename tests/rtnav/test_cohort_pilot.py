"""The pilot cohort (rtnav.evaluation.cohort.pilot_select): candidates ranked by the observed
pilot Outbounds of the policy under test, on streams apart from the evaluation's Outbound."""

from __future__ import annotations

import numpy as np
import pytest

from rtnav.evaluation.cohort import pilot_select
from rtnav.evaluation.row_streams import OUTBOUND_STREAM, PILOT_STREAM, RETURN_STREAM


class _Episode:
    def __init__(self, episode_id: int):
        self.episode_id = episode_id


def _fake_outbound(outcomes: dict, calls: list):
    """run_outbound stand-in: outcomes[(episode_id, stream)] = (success, distance, infra)."""

    def run(batch, stream):
        calls.append((len(batch), stream))
        rows = [outcomes[(e.episode_id, stream)] for e in batch]
        return {
            "success": np.array([r[0] for r in rows]),
            "distance": np.array([r[1] for r in rows], np.float32),
            "infrastructure_failure": np.array([r[2] for r in rows]),
        }

    return run


def _outcomes(rng, n, pilots):
    return {
        (i, PILOT_STREAM + j): (bool(rng.random() < 0.5), float(rng.uniform(0, 10)), False)
        for i in range(n)
        for j in range(pilots)
    }


def _reference(outcomes, n, pilots, k):
    """Rank by success count, then mean distance, then pool order, written out row by row."""
    rows = []
    for i in range(n):
        got = [outcomes[(i, PILOT_STREAM + j)] for j in range(pilots)]
        ok = [g for g in got if not g[2]]
        rate = sum(g[0] for g in ok) / len(ok) if ok else -1.0
        dist = sum(g[1] for g in ok) / len(ok) if ok else float("inf")
        rows.append((-rate, dist, i))
    return [r[2] for r in sorted(rows)[:k]]


@pytest.mark.parametrize("batch", [1, 3, 20])
def test_chooses_the_most_successful_pilots_whatever_the_batch(batch):
    rng = np.random.default_rng(4)
    n, pilots, k = 20, 3, 6
    outcomes = _outcomes(rng, n, pilots)
    calls: list = []
    pool = [_Episode(i) for i in range(n)]
    chosen, record = pilot_select(_fake_outbound(outcomes, calls), pool, k, pilots, batch)
    assert list(chosen) == _reference(outcomes, n, pilots, k)
    assert record["chosen_episode_ids"] == list(chosen)
    # Every pilot runs on its own stream, never the evaluation's Outbound or Return stream.
    streams = {s for _, s in calls}
    assert streams == {PILOT_STREAM + j for j in range(pilots)}
    assert not streams & {OUTBOUND_STREAM, RETURN_STREAM}
    assert sum(b for b, _ in calls) == n * pilots


def test_infrastructure_pilots_count_for_nothing():
    outcomes = {
        (0, PILOT_STREAM): (True, 1.0, True),  # its only pilot failed on infrastructure
        (1, PILOT_STREAM): (False, 2.0, False),
        (2, PILOT_STREAM): (True, 5.0, False),
    }
    pool = [_Episode(i) for i in range(3)]
    chosen, record = pilot_select(_fake_outbound(outcomes, []), pool, 3, 1, 2)
    assert list(chosen) == [2, 1, 0]
    assert record["candidates"][0]["valid_pilots"] == 0
    assert record["candidates"][0]["mean_final_distance_m"] is None


def test_bad_sizes_are_refused():
    pool = [_Episode(0)]
    with pytest.raises(ValueError, match="episodes"):
        pilot_select(_fake_outbound({}, []), pool, 2)
    with pytest.raises(ValueError, match="pilots"):
        pilot_select(_fake_outbound({}, []), pool, 1, pilots=0)
