"""The study's episode-level tables from the runs' episode tables (rtnav.evaluation.leg_tables
columns):
Table I with paired-bootstrap CIs, SR on the all-configuration common subset and exact McNemar
p against a partner row; the continuous-Return deficit (standalone one-way vs Return on the
same routes, paired) and the pilot pool; failure distances.

Every statistic leaves out infrastructure failures (rtnav.evaluation.metrics). Rates are fractions;
CIs are (lo, hi) fractions from rtnav.reproduce.bootstrap. With the Outbound fork every
configuration of an episode shares its Outbound, so paired tests use every episode whose
Outbound succeeded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtnav import protocol
from rtnav.evaluation import metrics
from rtnav.protocol import END_BUDGET, END_MOTIONLESS, END_STOP
from rtnav.reproduce import bootstrap

FAR_FAILURE_M = 10.0  # the paper counts online failures ending beyond 10 m
# No policy server answered (rtnav.protocol.END_INFRASTRUCTURE where this build has it).
_END_INFRA = getattr(protocol, "END_INFRASTRUCTURE", None)


@dataclass(frozen=True)
class Outcomes:
    """Per configuration x cohort episode outcomes, aligned on episode id.

    ids: [N] cohort episode ids (sorted); names: the C configurations with rows;
    outbound, success, arrival, infra: [C, N] bool (success/arrival of the Return leg);
    distance: [C, N] m, Return final distance to s0; end_reason: [C, N] Return end reason.
    """

    ids: np.ndarray
    names: list[str]
    outbound: np.ndarray
    success: np.ndarray
    arrival: np.ndarray
    infra: np.ndarray
    distance: np.ndarray
    end_reason: np.ndarray

    def index(self, name: str) -> int:
        return self.names.index(name)

    @property
    def common(self) -> np.ndarray:
        """[N] episodes whose Outbound succeeded under every configuration (no infra rows)."""
        return np.all(self.outbound & ~self.infra, axis=0)


def outcomes(episodes: dict[str, np.ndarray], names: list[str]) -> Outcomes:
    """Align the episode table's rows of `names` (those without rows are skipped) on episode
    id. Raises ValueError when two configurations cover different episodes."""
    present, cols, ids = [], {k: [] for k in Outcomes.__dataclass_fields__}, None
    infra_all = episodes.get("infrastructure_failure")
    for name in names:
        sel = np.flatnonzero(episodes["configuration"] == name)
        if sel.size == 0:
            continue
        sel = sel[np.argsort(episodes["episode_id"][sel], kind="stable")]
        these = episodes["episode_id"][sel]
        if len(np.unique(these)) != len(these):
            raise ValueError(f"configuration {name!r} has an episode twice")
        if ids is None:
            ids = these
        elif not np.array_equal(ids, these):
            raise ValueError(f"configuration {name!r} covers other episodes than {present[0]!r}")
        present.append(name)
        cols["outbound"].append(episodes["outbound_success"][sel].astype(bool))
        cols["success"].append(episodes["return_success"][sel].astype(bool))
        cols["arrival"].append(episodes["return_arrival"][sel].astype(bool))
        infra = np.zeros(sel.shape, bool) if infra_all is None else infra_all[sel].astype(bool)
        cols["infra"].append(infra)
        cols["distance"].append(episodes["return_distance"][sel].astype(np.float64))
        cols["end_reason"].append(episodes["return_end_reason"][sel].astype(np.int64))
    if ids is None:
        raise ValueError("the episode table has no row of any study configuration")
    stacked = {k: np.stack(v) for k, v in cols.items() if v}
    return Outcomes(ids=ids, names=present, **stacked)


def _rate(k: int, n: int) -> float:
    return k / n if n else float("nan")


def partner_of(name: str, names: list[str], compare_with: dict[str, str]) -> str | None:
    """The row a row is tested against: compare_with[name] when that row exists, else the
    preceding row; None for the first row."""
    want = compare_with.get(name)
    if want in names and want != name:
        return want
    i = names.index(name)
    return names[i - 1] if i > 0 else None


def table_one(o: Outcomes, compare_with: dict[str, str], w: np.ndarray) -> list[dict]:
    """Table I rows in o.names order. w: bootstrap weights [R, N] over o.ids.

    Per row: episodes (with an outcome), outbound, successes, arrivals, sr, ar (+ _ci),
    n_common / successes_common / sr_common (+ _ci), compared_with, p, the McNemar counts
    (only_partner, only_this) and sr_delta (this - partner on their pairs, + _ci)."""
    common = o.common
    rows = []
    for i, name in enumerate(o.names):
        out = o.outbound[i] & ~o.infra[i]
        succ, arr = o.success[i] & out, o.arrival[i] & out
        rg = metrics.return_given_outbound(out, succ, arr)
        row = {
            "configuration": name,
            "episodes": int((~o.infra[i]).sum()),
            "infrastructure_failures": int(o.infra[i].sum()),
            "outbound": rg.n_outbound,
            "successes": rg.n_success,
            "arrivals": rg.n_arrival,
            "sr": rg.sr,
            "ar": rg.ar,
            "deficit": rg.deficit,
            "sr_ci": bootstrap.rate_ci(w, succ, out),
            "ar_ci": bootstrap.rate_ci(w, arr, out),
            "n_common": int(common.sum()),
            "successes_common": int((succ & common).sum()),
            "sr_common": _rate(int((succ & common).sum()), int(common.sum())),
            "sr_common_ci": bootstrap.rate_ci(w, succ, common),
            "median_failure_distance": _median(o.distance[i][out & ~succ]),
        }
        partner = partner_of(name, o.names, compare_with)
        row.update(_paired(o, partner, i, w))
        rows.append(row)
    return rows


def _paired(o: Outcomes, partner: str | None, i: int, w: np.ndarray) -> dict:
    if partner is None:
        return {
            "compared_with": None, "p": float("nan"), "pairs": 0, "only_partner": 0,
            "only_this": 0, "sr_delta": float("nan"), "sr_delta_ci": (float("nan"),) * 2,
        }  # fmt: skip
    j = o.index(partner)
    # Infrastructure rows have no outcome: they leave the pair out like a failed Outbound.
    test = metrics.paired_return_test(
        o.outbound[j] & ~o.infra[j], o.success[j], o.outbound[i] & ~o.infra[i], o.success[i]
    )
    pairs = o.outbound[j] & o.outbound[i] & ~o.infra[j] & ~o.infra[i]
    return {
        "compared_with": partner,
        "p": test.p_value,
        "pairs": test.n,
        "only_partner": test.only_a,
        "only_this": test.only_b,
        "sr_delta": test.rate_b - test.rate_a if test.n else float("nan"),
        "sr_delta_ci": bootstrap.difference_ci(w, o.success[j], o.success[i], pairs),
    }


def _median(x: np.ndarray) -> float:
    return float(np.median(x)) if x.size else float("nan")


def oneway(
    o: Outcomes,
    oneway_episodes: dict[str, np.ndarray],
    configuration: str,
    pilot_ids: np.ndarray,
    w: np.ndarray,
    w_pilot: np.ndarray | None,
) -> dict:
    """Standalone one-way runs of the cohort's reverse routes (odd ids, the reverse episode of
    cohort episode i is i ^ 1) and the pilot pool (forward episodes), from the one-way run's
    episode table (its Outbound columns are the one-way run; a pilot's Return is a round trip).

    Returns standalone (SR over every cohort route), per-configuration paired comparisons with
    the Return on the same routes (pairs: cohort episodes whose Outbound succeeded), pilot."""
    sel = oneway_episodes["configuration"] == configuration
    ids = oneway_episodes["episode_id"][sel]
    by_id = {int(e): k for k, e in enumerate(ids)}
    col = {c: oneway_episodes[c][sel] for c in oneway_episodes}
    missing = [int(e) ^ 1 for e in o.ids if int(e) ^ 1 not in by_id]
    if missing:
        raise ValueError(f"the one-way run lacks {len(missing)} reverse routes, e.g. {missing[:3]}")
    rows = np.array([by_id[int(e) ^ 1] for e in o.ids])
    alone = col["outbound_success"][rows].astype(bool)
    # Only the one-way leg (the run's Outbound) counts: an unreachable policy there is no outcome.
    valid = np.ones(rows.shape, bool)
    if _END_INFRA is not None:
        valid = col["outbound_end_reason"][rows] != _END_INFRA
    n_valid = int(valid.sum())
    result = {
        "configuration": configuration,
        "routes": int(len(o.ids)),
        "standalone_successes": int((alone & valid).sum()),
        "standalone_episodes": n_valid,
        "standalone_sr": _rate(int((alone & valid).sum()), n_valid),
        "standalone_sr_ci": bootstrap.rate_ci(w, alone & valid, valid),
        "median_standalone_distance": _median(col["outbound_distance"][rows][valid]),
        "pairs": [],
    }
    for i, name in enumerate(o.names):
        mask = o.outbound[i] & ~o.infra[i] & valid
        test = metrics.mcnemar_exact(alone[mask], o.success[i][mask])
        result["pairs"].append(
            {
                "configuration": name,
                "pairs": test.n,
                "standalone_sr": test.rate_a,
                "return_sr": test.rate_b,
                "deficit": test.rate_a - test.rate_b if test.n else float("nan"),
                "deficit_ci": bootstrap.difference_ci(w, o.success[i], alone, mask),
                "standalone_only": test.only_a,
                "return_only": test.only_b,
                "p": test.p_value,
            }
        )
    result["pilot"] = _pilot(col, by_id, pilot_ids, w_pilot)
    return result


def _pilot(col: dict, by_id: dict, pilot_ids: np.ndarray, w: np.ndarray | None) -> dict | None:
    if len(pilot_ids) == 0 or w is None:
        return None
    missing = [int(e) for e in pilot_ids if int(e) not in by_id]
    if missing:
        raise ValueError(f"the one-way run lacks {len(missing)} pilot episodes")
    rows = np.array([by_id[int(e)] for e in pilot_ids])
    infra = col.get("infrastructure_failure", np.zeros(len(by_id), bool))[rows].astype(bool)
    valid = ~infra
    out = col["outbound_success"][rows].astype(bool) & valid
    ret = col["return_success"][rows].astype(bool) & out
    return {
        "episodes": int(valid.sum()),
        "outbound_successes": int(out.sum()),
        "outbound_sr": _rate(int(out.sum()), int(valid.sum())),
        "outbound_sr_ci": bootstrap.rate_ci(w, out, valid),
        "return_successes": int(ret.sum()),
        "return_sr": _rate(int(ret.sum()), int(out.sum())),
        "return_sr_ci": bootstrap.rate_ci(w, ret, out),
    }


def failures(o: Outcomes) -> dict[str, dict]:
    """Per configuration, Returns that failed after a successful Outbound: their final
    distances to s0 (m) and how they ended."""
    out = {}
    for i, name in enumerate(o.names):
        fail = o.outbound[i] & ~o.infra[i] & ~o.success[i]
        d = o.distance[i][fail]
        ends = o.end_reason[i][fail]
        out[name] = {
            "n": int(fail.sum()),
            "distances": [float(v) for v in d],
            "median": _median(d),
            "max": float(d.max()) if d.size else float("nan"),
            "beyond_10m": int((d > FAR_FAILURE_M).sum()),
            "arrived_without_valid_stop": int((d <= metrics.SUCCESS_RADIUS).sum()),
            "stop_outside_radius": int(((ends == END_STOP) & (d > metrics.SUCCESS_RADIUS)).sum()),
            "budget": int((ends == END_BUDGET).sum()),
            "motionless": int((ends == END_MOTIONLESS).sum()),
        }
    return out


def contrasts(o: Outcomes, pairs: list[tuple[str, str]], w: np.ndarray) -> list[dict]:
    """Paired Return SR of (a, b) on their common-Outbound episodes with the exact McNemar p,
    for every pair whose two configurations ran (others are listed with `ran` False)."""
    out = []
    for a, b in pairs:
        if a not in o.names or b not in o.names:
            out.append({"a": a, "b": b, "ran": False})
            continue
        i, j = o.index(a), o.index(b)
        pairs_mask = o.outbound[i] & o.outbound[j] & ~o.infra[i] & ~o.infra[j]
        test = metrics.mcnemar_exact(o.success[i][pairs_mask], o.success[j][pairs_mask])
        out.append(
            {
                "a": a, "b": b, "ran": True, "pairs": test.n, "sr_a": test.rate_a,
                "sr_b": test.rate_b, "only_a": test.only_a, "only_b": test.only_b,
                "p": test.p_value,
                "delta_ci": bootstrap.difference_ci(w, o.success[i], o.success[j], pairs_mask),
            }
        )  # fmt: skip
    return out
