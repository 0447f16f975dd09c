"""The `ours` preset restores the project's behaviour from before the paper preset became the
default: the seeded runs of test_runner and test_belief_runner, every row under the project's
rules and named as before, reproduce the pins taken then (pinned/*_ours.json, written at commit
7e2d977 as runner_office_seed3.json and belief_office_seed3.json). Slow: two runner runs."""

from __future__ import annotations

from dataclasses import replace

import pytest

from rtnav.build import make_engine
from rtnav.evaluation import configurations
from rtnav.evaluation.episode_pool import episode_pool
from rtnav.evaluation.results import RunDir, read_tables
from rtnav.evaluation.runner import RunnerConfig, run, run_batch
from rtnav.policies.oracle_expert import OracleExpert
from rtnav.settings import EvalSettings
from tests.rtnav.table_digest import check_pin


def ours(names: str) -> list:
    """The rows under the `ours` preset, keeping their plain names (the pins hold names)."""
    rows = configurations.resolve([f"{n}:rules=ours" for n in names.split(",")])
    return [replace(r, name=n) for r, n in zip(rows, names.split(","), strict=True)]


@pytest.mark.slow
def test_ours_reproduces_the_runner_pin(tmp_path):
    engine = make_engine(
        EvalSettings(), OracleExpert(), RunnerConfig(batch_episodes=2, block_chunks=25)
    )
    episodes, scenes = episode_pool("office", 4, seed=3)
    run(engine, episodes, scenes, ours("language_only,full_oracle,online"),
        RunDir(tmp_path, {"test": 1}, resume=False))  # fmt: skip
    batches = sorted(int(p.stem.split("-")[1]) for p in (tmp_path / "episodes").glob("*.parquet"))
    eps = read_tables(tmp_path / "episodes", batches)
    steps = read_tables(tmp_path / "steps", batches)
    check_pin("runner_office_seed3_ours", {"episodes": eps, "steps": steps})


@pytest.mark.slow
def test_ours_reproduces_the_belief_pin():
    engine = make_engine(EvalSettings(), OracleExpert(), RunnerConfig(batch_episodes=2))
    episodes, scenes = episode_pool("office", 2, seed=3)
    eps, steps = run_batch(engine, episodes, scenes, ours("full_oracle,online,online_belief"), 0)
    check_pin("belief_office_seed3_ours", {"episodes": eps, "steps": steps})
