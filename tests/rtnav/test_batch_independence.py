"""A row's outcome depends only on what it is (seed, episode, configuration): the same episodes
run one per batch with two configurations, and all in one batch with a third configuration
added in the middle, give bit-identical episode and decision tables on the rows they share.
The surrogate (random draws every decision), the kinematic body and the LiDAR (noise every
chunk) and the online tracker all run; budgets are cut short so the legs are quick."""

from __future__ import annotations

import numpy as np
import pytest

from rtnav.build import make_engine
from rtnav.evaluation import configurations
from rtnav.evaluation.episode_pool import episode_pool
from rtnav.evaluation.runner import RunnerConfig, run_batch
from rtnav.policies.surrogate import SurrogatePolicy
from rtnav.protocol import ProtocolConfig
from rtnav.settings import EvalSettings

EPISODES = 2
SETTINGS = EvalSettings(
    protocol=ProtocolConfig(outbound_budget_s=15.0, return_budget_s=20.0, motionless_s=10.0)
)
NARROW = configurations.resolve("language_only,online")
WIDE = configurations.resolve("language_only,full_oracle,online")  # one more row in between


def _engine(batch: int):
    runner = RunnerConfig(batch_episodes=batch, block_chunks=10, seed=5)
    return make_engine(SETTINGS, SurrogatePolicy(), runner)


@pytest.fixture(scope="module")
def pool():
    return episode_pool("office", EPISODES, seed=7)


def _rows(episodes: dict, steps: dict, keep: set[str]):
    """{(episode_id, configuration): episode row} and the decision rows keyed likewise."""
    skip = {"batch"}
    ep = {
        (int(i), str(c)): {k: v[n] for k, v in episodes.items() if k not in skip}
        for n, (i, c) in enumerate(
            zip(episodes["episode_id"], episodes["configuration"], strict=True)
        )
        if str(c) in keep
    }
    st: dict = {}
    for n, (i, c, leg) in enumerate(
        zip(steps["episode_id"], steps["configuration"], steps["leg"], strict=True)
    ):
        if str(c) in keep or str(c) == "shared_outbound":
            row = {k: v[n] for k, v in steps.items() if k not in skip}
            st.setdefault((int(i), str(c), str(leg)), []).append(row)
    return ep, st


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind == "f":
        return a.tobytes() == b.tobytes()  # bit for bit, NaNs included
    return bool(np.array_equal(a, b))


def test_batch_size_and_other_rows_change_no_row(pool):
    episodes, scenes = pool
    one = _engine(1)
    per_episode = [run_batch(one, [e], scenes, NARROW, i) for i, e in enumerate(episodes)]
    together = run_batch(_engine(EPISODES), episodes, scenes, WIDE, 0)

    keep = {c.name for c in NARROW}
    got_ep, got_st = {}, {}
    for eps, steps in per_episode:
        e, s = _rows(eps, steps, keep)
        got_ep.update(e)
        for k, v in s.items():
            got_st.setdefault(k, []).extend(v)
    want_ep, want_st = _rows(*together, keep)

    assert set(got_ep) == set(want_ep) and len(got_ep) == EPISODES * len(NARROW)
    for key, row in want_ep.items():
        bad = [k for k, v in row.items() if not _same(v, got_ep[key][k])]
        assert not bad, f"episode row {key}: columns {bad} differ"
    assert set(got_st) == set(want_st)
    for key, rows in want_st.items():
        assert len(rows) == len(got_st[key]), f"decisions of {key}"
        for r, (w, g) in enumerate(zip(rows, got_st[key], strict=True)):
            bad = [k for k, v in w.items() if not _same(v, g[k])]
            assert not bad, f"decision {r} of {key}: columns {bad} differ"
