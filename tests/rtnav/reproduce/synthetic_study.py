"""A study directory written by hand (no simulation): study.json, cohorts.json and the main and
one-way run directories with seeded episode and decision tables, so the report stage runs in
seconds on every kind of row (online and sweep rows included)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rtnav import build
from rtnav.envs.bodies.kinematic import KinematicBody
from rtnav.evaluation.results import RunDir, write_json
from rtnav.reason_codes import Reason as R
from rtnav.reproduce.environment import environment
from rtnav.reproduce.study import COHORTS, STUDY, make_policy, plan_record, study_settings
from rtnav.reproduce.study_plan import StudyConfig, resolve_plan

CONFIGS = (
    "language_only", "oracle_hint", "oracle_hint_action", "full_oracle", "online", "no_gate",
    "no_such_row",
)  # fmt: skip
SCENE_SEED = 0  # an office scene; the trajectory panels draw it
DECISIONS = 12  # Return decisions per episode and configuration


def config(episodes: int = 12, policy: str = "oracle_expert") -> StudyConfig:
    return StudyConfig(
        configurations=CONFIGS, families=("office",), episodes=episodes, batch_episodes=episodes,
        sweep_offsets=(-0.3, 0.2), bootstrap=300, policy=policy,
    )  # fmt: skip


def _codes(rng, name: str, n: int) -> dict[str, np.ndarray]:
    """Reason codes of n Return decisions of a configuration (consistent with its interfaces)."""
    online = name.startswith(("online", "no_gate"))
    memory = name != "language_only"
    withheld = rng.random(n) < (0.6 if name == "online" else 0.2 if online else 0.0)
    hint = np.where(withheld, R.HINT_WITHHELD_LOW_CONFIDENCE, R.HINT_SHOWN)
    hint = np.where(memory, hint, R.HINT_NO_MEMORY)
    arbitrates = name not in ("language_only", "oracle_hint")
    pick = rng.choice(
        [R.ARB_CONSISTENT, R.ARB_OVERRIDDEN, R.ARB_CONFLICT_NOT_TRAVERSABLE, R.ARB_TOO_CLOSE,
         R.ARB_GUARD_BLOCKED if online else R.ARB_CONSISTENT], n,
    )  # fmt: skip
    arb = np.where(withheld, R.ARB_WITHHELD, pick)
    arb = np.where(arbitrates, arb, R.ARB_OFF)
    verifies = name in ("full_oracle", "online", "no_gate") or "@" in name
    ver = rng.choice([R.VER_NO_STOP_REQUEST, R.VER_FORCE, R.VER_DEFER, R.VER_VETO, R.VER_ACCEPT], n)
    ver = np.where(verifies, ver, R.VER_OFF)
    return {
        "hint_reason": hint.astype(np.int32),
        "arbiter_reason": arb.astype(np.int32),
        "verifier_reason": ver.astype(np.int32),
        "track_outcome": np.full(n, R.TRACK_LOCALISED if online else R.TRACK_ORACLE, np.int32),
    }


def _part(leg, name, e, x, y, yaw, codes, tb, td, bearing, distance, rel) -> dict:
    n = len(x)
    return {
        "leg": np.full(n, leg), "configuration": np.full(n, name),
        "episode_id": np.full(n, e, np.int64), "t": np.arange(n), "x": x, "y": y, "yaw": yaw,
        "true_bearing": tb, "true_distance": td, "bearing": bearing, "distance": distance,
        "true_target_bearing": tb + 0.3,
        "anchor_index": (n - 1 - np.arange(n)) // 2, "r_pose": rel, "r_bearing": rel,
        "r_distance": rel, **codes,
        "confidence": np.where(codes["hint_reason"] == R.HINT_SHOWN, 0.95, 0.5),
        "overridden": codes["arbiter_reason"] == R.ARB_OVERRIDDEN,
    }  # fmt: skip


def _steps(rng, names: list[str], ids: np.ndarray, online: set[str]) -> dict:
    n = DECISIONS
    t = np.arange(n)
    nan = np.full(n, np.nan)
    parts = []
    for e in ids:  # the shared Outbound: a straight walk east from s0
        parts.append(_part("outbound", "", e, 3.0 + 0.5 * t, np.full(n, 3.0), np.zeros(n),
                           _codes(rng, "language_only", n), nan, nan, nan, nan, nan))  # fmt: skip
    for name in names:
        noisy = name in online
        for e in ids:
            tb = rng.uniform(-np.pi, np.pi, n)
            td = rng.uniform(0.5, 2.0, n)
            err = rng.normal(0, 0.6 if noisy else 0.0, n)
            rel = np.clip(1 - np.abs(err) + rng.normal(0, 0.1, n), 0, 1) if noisy else np.ones(n)
            x = 3.0 + 0.5 * (n - 1 - t) + rng.normal(0, 0.2, n)
            y = 3.0 + rng.normal(0, 0.2, n)
            d = td + rng.normal(0, 0.4 if noisy else 0.0, n)
            parts.append(_part("return", name, e, x, y, np.full(n, np.pi), _codes(rng, name, n),
                               tb, td, tb + err, d, rel))  # fmt: skip
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _episodes(rng, names: list[str], ids: np.ndarray) -> dict:
    n = len(ids)
    out = rng.random(n) < 0.85
    cols = {k: [] for k in ("episode_id", "configuration", "outbound_success", "return_success",
                            "return_arrival", "return_distance", "return_end_reason",
                            "outbound_distance", "outbound_end_reason",
                            "infrastructure_failure")}  # fmt: skip
    for k, name in enumerate(names):
        arr = out & (rng.random(n) < 0.2 + 0.1 * min(k, 6))
        succ = arr & (rng.random(n) < 0.85)
        dist = np.where(arr, rng.uniform(0, 3, n), rng.uniform(3.1, 14, n))
        for col, v in (("episode_id", ids), ("configuration", [name] * n),
                       ("outbound_success", out), ("return_success", succ),
                       ("return_arrival", arr), ("return_distance", dist),
                       ("return_end_reason", np.where(succ | (dist > 8), 1, 2)),
                       ("outbound_distance", rng.uniform(0, 4, n)),
                       ("outbound_end_reason", np.ones(n, np.int32)),
                       ("infrastructure_failure", np.zeros(n, bool))):  # fmt: skip
            cols[col].append(np.asarray(v))
    return {k: np.concatenate(v) for k, v in cols.items()}


class _SyntheticReliability:
    name = "synthetic"


def write_study(out: Path, seed: int = 0, policy: str = "oracle_expert") -> dict:
    """Write the synthetic study to `out`; returns its plan (study.json's "plan"). The run
    records the stand-ins of `policy` (built as a study builds it), the kinematic body and a
    reliability model called "synthetic", as a real study records them."""
    rng = np.random.default_rng(seed)
    c = config(policy=policy)
    resolved = resolve_plan(c)
    bodies = {"kinematic": {"unavailable": None}, "go2": {"unavailable": "no trained policy"}}
    s = study_settings(c)
    plan = plan_record(c, resolved, s, bodies)
    dirs = {"main": "kinematic/main", "oneway": "kinematic/oneway"}
    ran = build.stand_ins(
        s, build.describe_policy(make_policy(policy)), KinematicBody(), _SyntheticReliability()
    )
    study = {"plan": plan, "environment": environment(), "timings": {"cohorts_s": 0.1},
             "runs": {"kinematic": {"dirs": dirs, "reliability_model": "synthetic",
                                    "stand_ins": ran}}}  # fmt: skip
    n, n_pilot = c.cohort_size, 4
    ids = 2 * np.arange(n)
    pilot_ids = 2 * np.arange(n, n + n_pilot)
    entry = {"family": "office", "scene_seed": SCENE_SEED, "route_z": 0.0, "geodesic_m": 10.0}
    cohorts = {
        "families": {"office": {"candidates": 3 * n, "pilot": n_pilot, "chosen": [],
                                "candidate_route_z": [], "cohort_route_z_max": 0.5}},
        "cohort": [{"episode_id": int(e), **entry} for e in ids],
        "pilot": [{"episode_id": int(e), **entry} for e in pilot_ids],
    }  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / STUDY, study)
    write_json(out / COHORTS, cohorts)
    names = resolved.names()
    online = {x.name for x in resolved.run if x.estimate == 2}
    main = RunDir(out / dirs["main"], {"synthetic": seed}, resume=False)
    main.commit_batch(0, _episodes(rng, names, ids), _steps(rng, names, ids, online), {})
    one = _episodes(rng, ["language_only"], np.concatenate([ids ^ 1, pilot_ids]))
    oneway = RunDir(out / dirs["oneway"], {"synthetic": seed}, resume=False)
    oneway.commit_batch(0, one, _steps(rng, [], ids[:1], set()), {})
    return plan
