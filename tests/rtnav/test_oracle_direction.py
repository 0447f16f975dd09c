"""Direction of the Oracle ladder with the embedded surrogate: full Oracle (hint + arbiter +
verifier from simulator pose) returns home more often than language-only on the same Outbound
end states. A direction, not a fitted number; slow (one surrogate engine compile)."""

from __future__ import annotations

import numpy as np
import pytest

from rtnav.build import make_engine
from rtnav.evaluation import configurations
from rtnav.evaluation.cohort import selected_pool
from rtnav.evaluation.runner import RunnerConfig, run_batch
from rtnav.policies.surrogate import SurrogatePolicy
from rtnav.settings import EvalSettings

EPISODES = 12


@pytest.mark.slow
def test_full_oracle_beats_language_only():
    engine = make_engine(
        EvalSettings(), SurrogatePolicy(), RunnerConfig(batch_episodes=EPISODES, block_chunks=25)
    )
    pool, scenes = selected_pool("office", EPISODES, seed=0)
    configs = configurations.resolve("language_only,full_oracle")
    eps, _ = run_batch(engine, pool, scenes, configs, 0)
    name = np.asarray(eps["configuration"])
    ok = np.asarray(eps["outbound_success"])
    ret = np.asarray(eps["return_success"])
    lang, full = name == "language_only", name == "full_oracle"
    assert np.array_equal(ok[lang], ok[full])  # the Outbound fork: same Outbound outcomes
    assert ok[lang].sum() >= EPISODES // 2  # enough Return legs to compare
    assert ret[full & ok].sum() > ret[lang & ok].sum()
