"""The batched runner end to end (kinematic body, oracle expert): Outbound fork, oracle-expert
round trips, determinism, resume, run-directory errors. One engine is compiled per module."""

from __future__ import annotations

import numpy as np
import pytest

from rtnav.build import make_engine
from rtnav.evaluation import configurations
from rtnav.evaluation.episode_pool import episode_pool
from rtnav.evaluation.results import RunDir, read_tables
from rtnav.evaluation.runner import Engine, RunnerConfig, run, run_batch
from rtnav.policies.oracle_expert import OracleExpert
from rtnav.settings import EvalSettings
from tests.rtnav.table_digest import check_pin

PER_BATCH = 2
CONFIGS = configurations.resolve("language_only,full_oracle,online")


@pytest.fixture(scope="module")
def engine() -> Engine:
    runner = RunnerConfig(batch_episodes=PER_BATCH, block_chunks=25)
    return make_engine(EvalSettings(), OracleExpert(), runner)


@pytest.fixture(scope="module")
def pool():
    return episode_pool("office", 2 * PER_BATCH, seed=3)


@pytest.fixture(scope="module")
def full_run(engine, pool, tmp_path_factory):
    episodes, scenes = pool
    out = tmp_path_factory.mktemp("full")
    run(engine, episodes, scenes, CONFIGS, RunDir(out, {"test": 1}, resume=False))
    return out


def _tables(root):
    rd_batches = sorted(int(p.stem.split("-")[1]) for p in (root / "episodes").glob("*.parquet"))
    return read_tables(root / "episodes", rd_batches), read_tables(root / "steps", rd_batches)


def test_oracle_expert_completes_round_trips(full_run):
    eps, _ = _tables(full_run)
    lang = eps["configuration"] == "language_only"
    both = eps["outbound_success"][lang] & eps["return_success"][lang]
    assert both.mean() >= 0.95
    # Every leg that succeeded ended on a STOP inside the radius.
    ok = eps["return_success"]
    assert np.all(eps["return_distance"][ok] <= 3.0)
    assert np.all(eps["return_end_reason"][ok] == 1)


def test_seeded_run_is_pinned(full_run):
    # The same seeded run gives the same tables, release to release, unless a change of
    # behaviour is meant (then the pin is rewritten with it, see table_digest).
    eps, steps = _tables(full_run)
    check_pin("runner_office_seed3", {"episodes": eps, "steps": steps})


def test_tables_decode_without_rtnav(full_run):
    import json

    import pyarrow.parquet as pq

    codes = json.loads((full_run / "codes.json").read_text())
    _, steps = _tables(full_run)
    for col in codes["reason_columns"]:
        assert {str(int(c)) for c in steps[col]} <= set(codes["reason"]), col
    assert codes["end_reason"]["1"] == "stop"
    schema = pq.read_schema(next((full_run / "steps").glob("*.parquet")))
    assert schema.field("t").metadata[b"unit"].startswith(b"chunk")
    assert schema.field("x").metadata[b"unit"].startswith(b"m")
    assert np.all(np.abs(steps["yaw"]) <= np.pi + 1e-6)
    # No configuration of this run follows the route: the follower column stays empty.
    assert np.all(steps["follower_reason"] == 0)


def test_outbound_is_shared_by_every_configuration(full_run):
    eps, steps = _tables(full_run)
    out_cols = [c for c in eps if c.startswith("outbound_")]
    for eid in np.unique(eps["episode_id"]):
        rows = eps["episode_id"] == eid
        for c in out_cols:
            vals = eps[c][rows]
            assert np.all(vals == vals[0]) or np.all(np.isnan(vals.astype(float))), c
        # Each configuration's Return starts from the same pose, bit for bit.
        ret = (steps["leg"] == "return") & (steps["episode_id"] == eid) & (steps["t"] == 0)
        starts = np.stack([steps["x"][ret], steps["y"][ret], steps["yaw"][ret]], axis=1)
        if len(starts):
            assert len(starts) == len(CONFIGS)
            assert np.all(starts == starts[0])
    # The decision log holds the Outbound leg once, not once per configuration.
    out_steps = steps["leg"] == "outbound"
    assert set(steps["configuration"][out_steps]) == {"shared_outbound"}


def test_same_seeds_give_identical_logs(engine, pool, full_run):
    episodes, scenes = pool
    eps, steps = run_batch(engine, episodes[:PER_BATCH], scenes, CONFIGS, 0)
    ref_eps, ref_steps = _tables(full_run)
    first = ref_steps["batch"] == 0
    for k, v in steps.items():
        np.testing.assert_array_equal(v, ref_steps[k][first], err_msg=k)
    first_e = ref_eps["batch"] == 0
    for k, v in eps.items():
        np.testing.assert_array_equal(v, ref_eps[k][first_e], err_msg=k)


def test_resume_after_a_kill_equals_an_uninterrupted_run(engine, pool, full_run, tmp_path):
    episodes, scenes = pool
    out = tmp_path / "resumed"
    # A run killed after its first batch has exactly that batch in its manifest.
    run(engine, episodes[:PER_BATCH], scenes, CONFIGS, RunDir(out, {"test": 1}, resume=False))
    with pytest.raises(ValueError, match="--resume"):
        RunDir(out, {"test": 1}, resume=False)
    with pytest.raises(ValueError, match="another configuration"):
        RunDir(out, {"test": 2}, resume=True)
    resumed = RunDir(out, {"test": 1}, resume=True)
    assert resumed.finished() == {0}
    run(engine, episodes, scenes, CONFIGS, resumed)
    got_e, got_s = _tables(out)
    ref_e, ref_s = _tables(full_run)
    for k in ref_e:
        np.testing.assert_array_equal(got_e[k], ref_e[k], err_msg=k)
    for k in ref_s:
        np.testing.assert_array_equal(got_s[k], ref_s[k], err_msg=k)


def test_full_oracle_interfaces_leave_reason_codes(full_run):
    _, steps = _tables(full_run)
    ret = steps["leg"] == "return"
    fo = ret & (steps["configuration"] == "full_oracle")
    lang = ret & (steps["configuration"] == "language_only")
    from rtnav.reason_codes import name_of

    fo_hints = {name_of(int(c)) for c in steps["hint_reason"][fo]}
    assert "HINT_SHOWN" in fo_hints
    assert {name_of(int(c)) for c in steps["verifier_reason"][lang]} == {"VER_OFF"}
    assert not steps["hint_shown"][lang].any()
    on = ret & (steps["configuration"] == "online")
    assert steps["registrations"][on].sum() > 0
    assert steps["registrations"][fo].sum() == 0
