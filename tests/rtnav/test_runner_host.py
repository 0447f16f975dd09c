"""The runner's host path (policies with jittable False): the oracle expert behind act_host
gives the jittable oracle's tables (decisions identical, floats to rounding); infrastructure
failures end only their rows, are left out of Table I and rerun on resume; frame providers
see the deciding rows; the real RemotePolicy against a served oracle. Two oracle-estimate
configurations (no ICP compile) and one jittable and one host engine per module."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from rtnav.build import make_engine
from rtnav.evaluation import configurations, metrics, table1
from rtnav.evaluation.episode_pool import episode_pool
from rtnav.evaluation.results import RunDir
from rtnav.evaluation.runner import Engine, RunnerConfig, run, run_batch
from rtnav.policies.oracle_expert import OracleExpert
from rtnav.policies.policy import OUTBOUND, RETURN
from rtnav.policies.remote.reasons import RemoteReason, is_infrastructure
from rtnav.protocol import END_INFRASTRUCTURE, END_NOT_STARTED
from rtnav.reason_codes import Reason
from rtnav.settings import EvalSettings
from tests.rtnav.host_policies import HostOracle, RecordingFrames

PER_BATCH = 2
CONFIGS = configurations.resolve("language_only,full_oracle")
RUNNER = RunnerConfig(batch_episodes=PER_BATCH, block_chunks=25)


@pytest.fixture(scope="module")
def pool():
    episodes, scenes = episode_pool("office", 2 * PER_BATCH, seed=3)
    texts = [t for e in episodes for t in (e.instruction, e.reverse().instruction)]
    assert len(set(texts)) == len(texts)  # the fault schedule names legs by their text
    return episodes, scenes


@pytest.fixture(scope="module")
def host_engine() -> Engine:
    return make_engine(EvalSettings(), HostOracle(), RUNNER)


@pytest.fixture(scope="module")
def jit_run(pool, tmp_path_factory) -> RunDir:
    episodes, scenes = pool
    engine = make_engine(EvalSettings(), OracleExpert(), RUNNER)
    rd = RunDir(tmp_path_factory.mktemp("jit"), {"test": 1}, resume=False)
    run(engine, episodes, scenes, CONFIGS, rd)
    return rd


@pytest.fixture(scope="module")
def host_run(host_engine, pool, tmp_path_factory):
    episodes, scenes = pool
    host_engine.policy.calls.clear()
    rd = RunDir(tmp_path_factory.mktemp("host"), {"test": 1}, resume=False)
    run(host_engine, episodes, scenes, CONFIGS, rd)
    return rd, list(host_engine.policy.calls)


def _equal(got: dict, want: dict, rows=None, want_rows=None):
    """Same columns; discrete ones identical, float ones to 1e-3 (float32 rounding accumulated
    along a leg: the host path's two compiled halves fuse apart from the jittable chunk)."""
    assert set(got) == set(want)
    for k in want:
        g = got[k] if rows is None else got[k][rows]
        w = want[k] if want_rows is None else want[k][want_rows]
        if np.asarray(w).dtype.kind == "f":
            np.testing.assert_allclose(g, w, rtol=1e-3, atol=1e-3, err_msg=k)
        else:
            np.testing.assert_array_equal(g, w, err_msg=k)


def test_host_oracle_gives_the_jittable_oracles_tables(jit_run, host_run, pool):
    rd, calls = host_run
    _equal(rd.episode_table(), jit_run.episode_table())
    _equal(rd.step_table(), jit_run.step_table())
    eps = rd.episode_table()
    assert not eps["infrastructure_failure"].any()
    assert eps["return_success"].any()
    # The gather/scatter was exercised: calls on strict, non-contiguous sub-batches too.
    sizes = {OUTBOUND: PER_BATCH, RETURN: PER_BATCH * len(CONFIGS)}
    strict = [c for c in calls if len(c["rows"]) < sizes[int(c["phase"][0])]]
    assert strict and any(np.any(np.diff(c["rows"]) > 1) for c in calls)
    # One call per chunk with deciding rows: as many decisions as the decision table.
    assert sum(len(c["rows"]) for c in calls) == len(rd.step_table()["t"])


def test_host_calls_get_the_legs_instructions_and_the_exact_hints(host_run, pool):
    rd, calls = host_run
    episodes, _ = pool
    steps = rd.step_table()
    shown_texts = []
    for c in calls:
        assert len(set(c["phase"].tolist())) == 1
        leg = int(c["phase"][0])
        for i, text in enumerate(c["instructions"]):
            local = int(c["instruction_id"][i])
            assert local % 2 == (leg == RETURN)
            candidates = [episodes[PER_BATCH * b + local // 2] for b in range(2)]
            texts = [
                e.instruction if leg == OUTBOUND else e.reverse().instruction for e in candidates
            ]
            assert text in texts
            assert (c["hints"][i] is not None) == bool(c["shown"][i])
            if c["hints"][i] is not None:
                shown_texts.append(c["hints"][i])
    # Hints only where the decision table shows them (Return of full_oracle), same count.
    ret_fo = (steps["leg"] == "return") & (steps["configuration"] == "full_oracle")
    assert not steps["hint_shown"][~ret_fo].any()
    assert len(shown_texts) == int(steps["hint_shown"].sum()) > 0
    pattern = re.compile(
        r"\[System Hint: route anchor A\d+ is -?\d+\.\d\d m away, (ahead|turn left|turn right); "
        r"remaining route via anchor is -?\d+\.\d\d m; "
        r"vector dx=-?\d+\.\d\d m, dy=-?\d+\.\d\d m\.\]"
    )
    assert all(pattern.fullmatch(t) for t in shown_texts)
    # The shown anchors and distances are the decision table's.
    logged = sorted(
        f"A{a} is {d:.2f} m"
        for a, d in zip(
            steps["anchor_index"][steps["hint_shown"]],
            steps["distance"][steps["hint_shown"]],
            strict=True,
        )
    )
    said = sorted(re.search(r"A\d+ is -?\d+\.\d\d m", t).group(0) for t in shown_texts)
    assert said == logged


def _key_rows(eps: dict) -> list[tuple[int, str]]:
    return list(zip(eps["episode_id"].tolist(), eps["configuration"].tolist(), strict=True))


def test_infrastructure_failures_end_their_rows_and_resume_reruns_the_batch(
    host_engine, host_run, pool, tmp_path
):
    episodes, scenes = pool
    policy = host_engine.policy
    clean, _ = host_run
    ref_e, ref_s = clean.episode_table(), clean.step_table()
    e2, e3 = episodes[2], episodes[3]
    # Batch 1: episode 3's Outbound (row 1) fails at its 3rd decision; episode 2's Return
    # under full_oracle (Return row 2: configuration 1, local episode 0) at its 4th.
    policy.faults = {(e3.instruction, 1, 2), (e2.reverse().instruction, 2, 3)}
    out = tmp_path / "faulty"
    try:
        rd = RunDir(out, {"test": 1}, resume=False)
        run(host_engine, episodes, scenes, CONFIGS, rd)
    finally:
        policy.faults = set()
    eps, steps = rd.episode_table(), rd.step_table()
    keys = _key_rows(eps)
    assert keys == _key_rows(ref_e)
    failed = {(e3.episode_id, "language_only"), (e3.episode_id, "full_oracle")}
    failed.add((e2.episode_id, "full_oracle"))
    infra = np.array([k in failed for k in keys])
    np.testing.assert_array_equal(eps["infrastructure_failure"], infra)
    r3 = eps["episode_id"] == e3.episode_id
    assert (eps["outbound_end_reason"][r3] == END_INFRASTRUCTURE).all()
    assert (eps["return_end_reason"][r3] == END_NOT_STARTED).all()
    assert (eps["outbound_decisions"][r3] == 2).all() and not eps["outbound_success"][r3].any()
    r2 = (eps["episode_id"] == e2.episode_id) & (eps["configuration"] == "full_oracle")
    assert r2.sum() == 1
    assert eps["return_end_reason"][r2][0] == END_INFRASTRUCTURE
    assert eps["return_decisions"][r2][0] == 3
    assert not eps["return_success"][r2].any()
    # Every other row, and the failed rows' Outbound of episode 2, is the clean run's.
    _equal(eps, ref_e, ~infra, ~infra)
    out_cols = {k: v for k, v in eps.items() if k.startswith("outbound_")}
    _equal(out_cols, {k: ref_e[k] for k in out_cols}, r2, r2)

    # Decision table: the clean run's rows, less those after each failure.
    def cut(tab):
        leg, eid, cfg = tab["leg"], tab["episode_id"], tab["configuration"]
        late3 = (leg == "outbound") & (eid == e3.episode_id)
        late3 &= np.cumsum(late3) > 2  # the Outbound's first 2 decisions stay
        ret3 = (leg == "return") & (eid == e3.episode_id)
        late2 = (leg == "return") & (eid == e2.episode_id) & (cfg == "full_oracle")
        late2 &= np.cumsum(late2) > 3
        return ~(late3 | ret3 | late2)

    # Each failed call keeps its step row, naming the fault; nothing was decided there.
    failed_call = is_infrastructure(steps["policy_reason"])
    assert failed_call.sum() == 2
    assert (steps["policy_reason"][failed_call] == RemoteReason.TIMEOUT).all()
    got = {
        (lg, e, c)
        for lg, e, c in zip(
            steps["leg"][failed_call],
            steps["episode_id"][failed_call],
            steps["configuration"][failed_call],
            strict=True,
        )
    }
    assert got == {("outbound", e3.episode_id, "shared_outbound"),
                   ("return", e2.episode_id, "full_oracle")}  # fmt: skip
    assert not steps["stop"][failed_call].any() and not steps["overridden"][failed_call].any()
    assert (steps["chunks"][failed_call] == 0).all()
    assert (steps["arbiter_reason"][failed_call] == Reason.NONE).all()
    _equal({k: v[~failed_call] for k, v in steps.items()}, ref_s, None, cut(ref_s))
    assert rd.clean() == {0} and rd.finished() == {0, 1} and rd.infrastructure_failures() == 3

    # Table I leaves the failed rows out and says how many.
    rows = {r["configuration"]: r for r in table1.table_one(eps, [c.name for c in CONFIGS])}
    assert rows["language_only"]["infrastructure_failures"] == 1
    assert rows["full_oracle"]["infrastructure_failures"] == 2
    for name, row in rows.items():
        keep = (ref_e["configuration"] == name) & ~infra
        assert row["episodes"] == keep.sum()
        out_ok = ref_e["outbound_success"][keep]
        assert row["outbound"] == out_ok.sum()
        want_sr = (ref_e["return_success"][keep] & out_ok).sum() / out_ok.sum()
        assert row["sr"] == pytest.approx(want_sr)
    assert "infra. failures" in table1.format_table(list(rows.values()))

    # --resume: batch 0 (clean) is kept untouched; batch 1 is rerun, now without failures.
    b0 = {f: (out / f / "batch-00000.parquet").stat().st_mtime_ns for f in ("episodes", "steps")}
    entry0 = dict(rd.manifest["batches"]["0"])
    policy.calls.clear()
    resumed = RunDir(out, {"test": 1}, resume=True)
    run(host_engine, episodes, scenes, CONFIGS, resumed)
    asked = {t for c in policy.calls for t in c["instructions"]}
    batch1 = {t for e in (e2, e3) for t in (e.instruction, e.reverse().instruction)}
    assert asked == batch1
    assert {f: (out / f / "batch-00000.parquet").stat().st_mtime_ns for f in b0} == b0
    assert resumed.manifest["batches"]["0"] == entry0
    entry1 = resumed.manifest["batches"]["1"]
    assert entry1["attempt"] == 1 and entry1["infrastructure_failures"] == 0
    for f in ("episodes", "steps"):
        assert not (out / f / "batch-00001.parquet").exists()
        assert (out / f / entry1["file"]).exists()
    assert resumed.clean() == {0, 1}
    _equal(resumed.episode_table(), ref_e)
    _equal(resumed.step_table(), ref_s)
    # A clean run directory resumes to nothing.
    policy.calls.clear()
    run(host_engine, episodes, scenes, CONFIGS, RunDir(out, {"test": 1}, resume=True))
    assert policy.calls == []


def test_metrics_leave_infrastructure_rows_out():
    rng = np.random.default_rng(1)
    n = 40
    d = rng.uniform(0, 8, n)
    stopped = rng.random(n) < 0.7
    plen, short, mind = rng.uniform(5, 20, n), rng.uniform(5, 15, n), d * rng.uniform(0, 1, n)
    infra = rng.random(n) < 0.25
    got = metrics.leg_metrics(d, stopped, plen, short, mind, infrastructure_failure=infra)
    k = ~infra
    want = metrics.leg_metrics(d[k], stopped[k], plen[k], short[k], mind[k])
    # astuple + assert_equal: nan fields (ndtw without values) compare equal
    np.testing.assert_equal(
        dataclasses.astuple(got),
        dataclasses.astuple(dataclasses.replace(want, n_infrastructure=int(infra.sum()))),
    )
    out = rng.random(n) < 0.8
    succ = rng.random(n) < 0.5
    rg = metrics.return_given_outbound(out, succ & out, succ & out, infra)
    assert rg.n_outbound == (out & k).sum() and rg.n_success == (succ & out & k).sum()
    assert rg.n_infrastructure == infra.sum()
    other = rng.random(n) < 0.5
    t = metrics.paired_return_test(out, succ, out, other, infra, None)
    assert t == metrics.paired_return_test(out[k], succ[k], out[k], other[k])
    with pytest.raises(ValueError, match="infrastructure_failure has"):
        metrics.return_given_outbound(out, succ & out, succ & out, infra[:-1])


def test_frame_providers_see_the_deciding_rows(host_engine, host_run, pool):
    episodes, scenes = pool
    policy = HostOracle(needs_rgb=True)
    # The host path's compiled halves do not depend on the policy: share them.
    engine = dataclasses.replace(host_engine, policy=policy, frames=None)
    with pytest.raises(ValueError, match="needs RGB frames"):
        run_batch(engine, episodes[:PER_BATCH], scenes, CONFIGS, 0)
    frames = RecordingFrames()
    policy = HostOracle(needs_rgb=True)
    engine = dataclasses.replace(host_engine, policy=policy, frames=frames)
    eps, steps = run_batch(engine, episodes[:PER_BATCH], scenes, CONFIGS, 0)
    clean, _ = host_run
    ref_e, ref_s = clean.episode_table(), clean.step_table()
    _equal(eps, ref_e, None, ref_e["batch"] == 0)
    _equal(steps, ref_s, None, ref_s["batch"] == 0)
    seeds = np.array([e.scene_seed for e in episodes[:PER_BATCH]])
    assert [leg for _, leg in frames.legs] == [OUTBOUND, RETURN]
    np.testing.assert_array_equal(frames.legs[0][0], seeds)
    np.testing.assert_array_equal(frames.legs[1][0], np.tile(seeds, len(CONFIGS)))
    # One provider call per policy call, on its rows, with its poses; a row's first decision
    # of a leg is a phase change; the policy got the provider's images.
    assert len(frames.calls) == len(policy.calls)
    for f, c, images in zip(frames.calls, policy.calls, policy.images, strict=True):
        np.testing.assert_array_equal(f["rows"], c["rows"])
        np.testing.assert_array_equal(f["changed"], c["rows"][c["leg_step"] == 0])
        assert images == [("frame", int(r), f["t"]) for r in c["rows"]]
        assert f["t"] % 0.5 == 0
    # Captures cover the active rows that do not decide, never a deciding one.
    assert frames.captures
    by_t = {}
    for f in frames.calls:
        by_t.setdefault((f["leg"], f["t"]), []).append(set(f["rows"].tolist()))
    for cap in frames.captures:
        deciding = by_t.get((cap["leg"], cap["t"]), [])
        assert all(not (set(cap["rows"].tolist()) & rows) for rows in deciding)
    assert {c["leg"] for c in frames.captures} == {0, 1}


def test_remote_policy_against_a_served_oracle(host_engine, host_run, pool):
    pytest.importorskip("vla_eval")
    from rtnav.policies.remote.remote_policy import RemoteConfig, RemotePolicy
    from rtnav.policies.remote.serve import BackgroundServer, PolicyModelServer

    episodes, scenes = pool
    clean, _ = host_run
    ref_e, ref_s = clean.episode_table(), clean.step_table()
    with BackgroundServer(PolicyModelServer(OracleExpert(), max_batch_size=1)) as url:
        cfg = RemoteConfig(servers=(url,), protocol="vla-eval", needs_rgb=False)
        with RemotePolicy(cfg) as remote:
            engine = dataclasses.replace(host_engine, policy=remote)
            eps, steps = run_batch(engine, episodes[:PER_BATCH], scenes, CONFIGS, 0)
    _equal(eps, ref_e, None, ref_e["batch"] == 0)
    # The remote path reports its parser's code per decision (the oracle's replies parse).
    assert set(steps.pop("policy_reason").tolist()) == {Reason.PARSE_OK}
    ref_s = {k: v for k, v in ref_s.items() if k != "policy_reason"}
    _equal(steps, ref_s, None, ref_s["batch"] == 0)
