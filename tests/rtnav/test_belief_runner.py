"""online_belief in the batched runner (kinematic body, oracle expert): its rows carry the
belief's estimate, codes and summary columns, the other rows do not, and the labels for the
targets (true anchor index, true target bearing) are logged. Slow: compiles both trackers."""

from __future__ import annotations

import numpy as np
import pytest

from rtnav.build import make_engine
from rtnav.evaluation import configurations
from rtnav.evaluation.episode_pool import episode_pool
from rtnav.evaluation.runner import RunnerConfig, run_batch
from rtnav.policies.oracle_expert import OracleExpert
from rtnav.reason_codes import family_of, name_of
from rtnav.settings import EvalSettings
from rtnav.tracking.belief_config import BELIEF_COLUMNS
from tests.rtnav.table_digest import check_pin

CONFIGS = configurations.resolve("full_oracle,online,online_belief")


@pytest.fixture(scope="module")
def tables():
    engine = make_engine(EvalSettings(), OracleExpert(), RunnerConfig(batch_episodes=2))
    episodes, scenes = episode_pool("office", 2, seed=3)
    return run_batch(engine, episodes, scenes, CONFIGS, 0)


@pytest.mark.slow
def test_belief_run_is_pinned(tables):
    eps, steps = tables
    check_pin("belief_office_seed3", {"episodes": eps, "steps": steps})


@pytest.mark.slow
def test_belief_rows_in_the_decision_table(tables):
    eps, steps = tables
    ret = steps["leg"] == "return"
    bel = ret & (steps["configuration"] == "online_belief")
    on = ret & (steps["configuration"] == "online")
    fo = ret & (steps["configuration"] == "full_oracle")
    assert bel.any() and on.any()
    for col in BELIEF_COLUMNS:
        assert np.isfinite(steps[col][bel]).all(), col
        assert np.isnan(steps[col][on | fo]).all(), col
    tracks = {name_of(int(c)) for c in steps["track_outcome"][bel]}
    assert tracks <= {"TRACK_BELIEF_UPDATED", "TRACK_BELIEF_PREDICTED", "TRACK_BELIEF_RECOVERY"}
    assert not {name_of(int(c)) for c in steps["track_outcome"][on]} & tracks
    assert all(family_of(int(c)) == "track" for c in steps["track_outcome"][ret])
    # The oracle's target is the target by true progress (the label's rule) by construction.
    np.testing.assert_array_equal(steps["anchor_index"][fo], steps["true_anchor_index"][fo])
    np.testing.assert_allclose(steps["bearing"][fo], steps["true_target_bearing"][fo], atol=1e-4)
    # With the oracle expert on the route, the belief's target is the true one almost always.
    err = steps["anchor_index"][bel] - steps["true_anchor_index"][bel]
    assert (err == 0).mean() > 0.9
    assert np.median(steps["confidence"][bel]) > 0.9
    ok = eps["configuration"] == "online_belief"
    assert eps["return_success"][ok].all()
