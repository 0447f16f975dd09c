"""Every number of a study's report, computed from its files alone (study.json, cohorts.json
and the run directories' Parquet tables) and written to `tables.json`.

Per body: Table I (bootstrap CIs, common subset, McNemar against the partner row), the
continuous-Return deficit and the pilot pool, failure distances, the arbiter outcome table,
reason-code shares, post-hoc override correctness, reliability diagrams, the threshold sweep
and the four trajectory panels' episodes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from rtnav.evaluation.configurations import ESTIMATE_NONE, ESTIMATE_ONLINE
from rtnav.evaluation.results import write_json
from rtnav.reliability.guard import PAPER_THRESHOLDS
from rtnav.reproduce import bootstrap, decision_tables, findings, tables
from rtnav.reproduce import paper_figures as paper
from rtnav.reproduce.study import COHORTS, STUDY

TABLES = "tables.json"


def read_run(folder: Path, table: str) -> dict[str, np.ndarray]:
    """A run directory's `table` ("episodes" or "steps") over the batches its manifest lists
    (each batch's file as the manifest names it)."""
    manifest = json.loads((Path(folder) / "manifest.json").read_text())
    names = [
        v.get("file", f"batch-{int(k):05d}.parquet")
        for k, v in sorted(manifest["batches"].items(), key=lambda kv: int(kv[0]))
    ]
    if not names:
        raise ValueError(f"{folder} has no finished batch")
    t = pa.concat_tables([pq.read_table(Path(folder) / table / n) for n in names])
    return {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}


@dataclass
class BodyData:
    """A body's loaded tables and its aligned outcomes (kept for the figures)."""

    episodes: dict
    steps: dict
    oneway: dict
    outcomes: tables.Outcomes
    tables: dict


def jsonable(x):
    """NaN -> None, tuples -> lists, numpy scalars -> Python (for tables.json)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def stand_ins(study: dict, body: str) -> dict:
    """What ran for a body of the study (rtnav.build.stand_ins, recorded in study.json); for a
    study recorded before that, rebuilt from its policy name and reliability model name."""
    run = study["runs"][body]
    if "stand_ins" in run:
        return run["stand_ins"]
    policy = study["plan"]["settings"]["policy"]
    fitted = None
    if policy == "surrogate":
        from rtnav.policies.surrogate_params import SurrogateParams

        fitted = SurrogateParams.fitted_to()
    return {
        "policy": {"name": policy, "description": policy},
        "body": {"name": body, "controller": None, "description": body},
        "reliability_model": {"name": run.get("reliability_model"), "source": "not recorded"},
        "fitted": fitted,
    }


def analyse_body(out: Path, study: dict, cohorts: dict, body: str) -> BodyData:
    """The tables of one body's runs (module docstring)."""
    plan, cfg = study["plan"], study["plan"]["study"]
    dirs = study["runs"][body]["dirs"]
    episodes = read_run(out / dirs["main"], "episodes")
    steps = read_run(out / dirs["main"], "steps")
    oneway = read_run(out / dirs["oneway"], "episodes")
    by_name = {c["name"]: c for c in plan["configurations"] + plan["sweep"]}
    names = [c["name"] for c in plan["configurations"]]
    o = tables.outcomes(episodes, names)
    w = bootstrap.weights(len(o.ids), cfg["bootstrap"], cfg["seed"])
    pilot_ids = np.array([p["episode_id"] for p in cohorts["pilot"]], np.int64)
    w_pilot = (
        bootstrap.weights(len(pilot_ids), cfg["bootstrap"], cfg["seed"] + 1)
        if len(pilot_ids)
        else None
    )
    result = {
        "table_one": tables.table_one(o, cfg["compare_with"], w),
        "oneway": tables.oneway(o, oneway, cfg["oneway_configuration"], pilot_ids, w, w_pilot),
        "failures": tables.failures(o),
        "contrasts": tables.contrasts(o, [(c.a, c.b) for c in paper.CONTRASTS], w),
        "plan_contrasts": tables.contrasts(o, findings.plan_pairs(), w),
    }
    arbitrating = [n for n in o.names if by_name[n]["arbiter"]]
    online = [n for n in o.names if by_name[n]["estimate"] == ESTIMATE_ONLINE]
    result["arbiter"] = decision_tables.arbiter_outcomes(steps, _arbiter_columns(cfg, o.names))
    result["reasons"] = decision_tables.reason_shares(steps, o.names)
    result["overrides"] = decision_tables.override_correctness(steps, arbitrating)
    result["reliability"] = decision_tables.reliability(steps, online)
    result["sweep"] = _sweep(steps, episodes, plan, cfg, w)
    pair = tuple(cfg["trajectory_pair"])
    result["trajectories"] = decision_tables.trajectory_picks(steps, o, pair)
    result["findings"] = findings.evaluate(result, stand_ins(study, body).get("fitted"))
    result["memory_configurations"] = [
        n for n in o.names if by_name[n]["estimate"] != ESTIMATE_NONE
    ]
    return BodyData(episodes, steps, oneway, o, result)


def _arbiter_columns(cfg: dict, names: list[str]) -> list[tuple[str, str, bool]]:
    cols = []
    if cfg["arbiter_oracle"] in names:
        cols.append(("Oracle", cfg["arbiter_oracle"], False))
    for name in dict.fromkeys([cfg["arbiter_online"], "online_belief"]):
        if name in names:
            cols += [(name, name, False), (f"{name} (authorised)", name, True)]
    return cols


def _sweep(steps, episodes, plan, cfg, w) -> list[dict]:
    """The threshold sweep's rows: no_gate (no guard), the sweep base at the paper's
    thresholds, and every sweep row; sorted from the loosest guard to the strictest."""
    rows: list[tuple[str, tuple | None]] = []
    names_all = [c["name"] for c in plan["configurations"]]
    if "no_gate" in names_all:
        rows.append(("no_gate", None))
    if cfg["sweep_base"] in names_all:
        rows.append((cfg["sweep_base"], tuple(PAPER_THRESHOLDS)))
    rows += [(c["name"], (c["r_pose"], c["r_bearing"], c["r_distance"])) for c in plan["sweep"]]
    if len(rows) < 2:
        return []
    rows.sort(key=lambda r: -1.0 if r[1] is None else sum(r[1]))
    o = tables.outcomes(episodes, [r[0] for r in rows])
    t1 = {r["configuration"]: r for r in tables.table_one(o, {}, w)}
    return decision_tables.sweep(steps, rows, t1)


def analyse(out: Path) -> tuple[dict, dict[str, BodyData]]:
    """tables.json's content for every body that ran, and the loaded data per body."""
    out = Path(out)
    study = json.loads((out / STUDY).read_text())
    cohorts = json.loads((out / COHORTS).read_text())
    data = {body: analyse_body(out, study, cohorts, body) for body in study["runs"]}
    result = {"bodies": {b: d.tables for b, d in data.items()}}
    write_json(out / TABLES, jsonable(result))
    return result, data
