"""The study's decision-level tables from the main run's decision table (rtnav.evaluation.leg_tables
LOG_FIELDS, one row per decision, Return rows only): the arbiter outcome table (the paper's
Table II: Oracle / online / online-authorised), reason-code shares, post-hoc override
correctness, reliability diagrams and the guard-threshold sweep.

Post-hoc truth is the simulator's: `true_bearing` / `true_distance` are from the true pose to
the true pose of the estimate's target anchor (never shown to the controller). Bearings are
radians, body frame, + left. Shares are fractions of the column's Return decisions.
"""

from __future__ import annotations

import numpy as np

from rtnav.evaluation import metrics
from rtnav.interfaces.arbiter import DEFAULT_ARBITER
from rtnav.policies.actions import bearing_class
from rtnav.reason_codes import Reason
from rtnav.reliability import calibration_metrics
from rtnav.reliability.guard import BEARING_BAD_DEG, DISTANCE_BAD_M

FORWARD_DEG = DEFAULT_ARBITER.forward_deg  # the arbiter's forward class

NOT_AUTHORISED = (Reason.ARB_OFF, Reason.ARB_WITHHELD, Reason.ARB_TOO_CLOSE)
"""Arbiter codes outside the paper's "online (authorised)" column: no authorised bearing
evidence, or the target anchor inside the near-anchor exclusion zone."""

REASON_SHARES: tuple[tuple[str, str, tuple[Reason, ...]], ...] = (
    ("hint withheld (confidence)", "hint_reason", (Reason.HINT_WITHHELD_LOW_CONFIDENCE,)),
    ("hint withheld (guard)", "hint_reason", (Reason.HINT_WITHHELD_GUARD,)),
    ("arbiter withheld (confidence)", "arbiter_reason", (Reason.ARB_WITHHELD,)),
    ("override guard blocked", "arbiter_reason", (Reason.ARB_GUARD_BLOCKED,)),
    (
        "route update guard blocked",
        "track_outcome",
        (Reason.TRACK_PROMOTION_GUARD_BLOCKED, Reason.TRACK_JUMP_GUARD_BLOCKED),
    ),
    ("STOP deferred", "verifier_reason", (Reason.VER_DEFER,)),
    ("STOP vetoed", "verifier_reason", (Reason.VER_VETO,)),
    (
        "veto guard blocked",
        "verifier_reason",
        (Reason.VER_VETO_GUARD_BLOCKED, Reason.VER_VETO_GUARD_STOP),
    ),
    ("STOP forced", "verifier_reason", (Reason.VER_FORCE,)),
    ("forced stop guard blocked", "verifier_reason", (Reason.VER_FORCE_GUARD_BLOCKED,)),
    ("STOP accepted", "verifier_reason", (Reason.VER_ACCEPT, Reason.VER_DEFER_EXHAUSTED)),
)
"""(label, decision-table column, codes) of the reason-code shares table."""


def return_rows(steps: dict[str, np.ndarray], name: str) -> np.ndarray:
    """[D] bool: the Return decisions of configuration `name`."""
    return (steps["leg"] == "return") & (steps["configuration"] == name)


def _share(k: int, n: int) -> float:
    return k / n if n else float("nan")


def arbiter_outcomes(steps: dict[str, np.ndarray], columns: list[tuple[str, str, bool]]) -> dict:
    """Arbiter code counts and shares per column. columns: (label, configuration,
    authorised_only); authorised_only keeps the decisions outside NOT_AUTHORISED."""
    out = {}
    for label, name, authorised_only in columns:
        sel = return_rows(steps, name)
        codes = steps["arbiter_reason"][sel].astype(np.int64)
        if authorised_only:
            codes = codes[~np.isin(codes, [int(c) for c in NOT_AUTHORISED])]
        table = metrics.reason_table(codes, None, family="arbiter")["all"]
        out[label] = {
            "configuration": name,
            "authorised_only": authorised_only,
            "n": int(codes.size),
            "codes": {code: {"count": c, "share": s} for code, (c, s) in table.items()},
        }
    return out


def reason_shares(steps: dict[str, np.ndarray], names: list[str]) -> dict:
    """Per configuration: Return decisions, REASON_SHARES counts/shares, median confidence."""
    out = {}
    for name in names:
        sel = return_rows(steps, name)
        n = int(sel.sum())
        cols = {}
        for label, column, codes in REASON_SHARES:
            k = int(np.isin(steps[column][sel], [int(c) for c in codes]).sum())
            cols[label] = {"count": k, "share": _share(k, n)}
        conf = steps["confidence"][sel].astype(np.float64)
        conf = conf[np.isfinite(conf)]
        out[name] = {
            "decisions": n,
            "shares": cols,
            "median_confidence": float(np.median(conf)) if conf.size else float("nan"),
        }
    return out


def _classes_agree(bearing: np.ndarray, true_bearing: np.ndarray) -> np.ndarray:
    """[D] bool: the directional class of the estimated bearing (the arbiter's replacement)
    equals the class of the true bearing."""
    est = np.asarray(bearing_class(np.nan_to_num(bearing), FORWARD_DEG))
    true = np.asarray(bearing_class(np.nan_to_num(true_bearing), FORWARD_DEG))
    return (est == true) & np.isfinite(bearing) & np.isfinite(true_bearing)


def override_correctness(steps: dict[str, np.ndarray], names: list[str]) -> dict:
    """Per arbitrating configuration: executed overrides and how many were in the simulator's
    true directional class of the estimate's target anchor (and, where the table has
    `true_target_bearing`, of the anchor the robot truly was at: `strict`); overrides the
    reliability guard refused and whether they would have been correct; the median per-episode
    override rate (overrides / Return decisions)."""
    out = {}
    for name in names:
        sel = return_rows(steps, name)
        agree = _classes_agree(steps["bearing"][sel], steps["true_bearing"][sel])
        over = steps["overridden"][sel].astype(bool)
        n, k, share = metrics.override_correctness(over, agree)
        blocked = steps["arbiter_reason"][sel] == int(Reason.ARB_GUARD_BLOCKED)
        _, episode = np.unique(steps["episode_id"][sel], return_inverse=True)
        per_episode = np.bincount(episode, weights=steps["overridden"][sel].astype(float))
        rates = per_episode / np.maximum(np.bincount(episode), 1)
        strict = None
        if "true_target_bearing" in steps:  # the target by true progress (newer tables)
            true_target = _classes_agree(steps["bearing"][sel], steps["true_target_bearing"][sel])
            strict = metrics.override_correctness(over, true_target)
        out[name] = {
            "decisions": int(sel.sum()),
            "executed": n,
            "executed_correct": k,
            "executed_correct_share": share,
            "executed_strict_correct": None if strict is None else strict[1],
            "executed_strict_correct_share": None if strict is None else strict[2],
            "guard_blocked": int(blocked.sum()),
            "blocked_would_be_correct": int((blocked & agree).sum()),
            "blocked_would_be_wrong": int((blocked & ~agree).sum()),
            "median_episode_override_rate": float(np.median(rates)) if rates.size else float("nan"),
        }
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def reliability_labels(steps: dict[str, np.ndarray], sel: np.ndarray) -> dict[str, tuple]:
    """Per head (pose, bearing, distance): (reliability [M], good [M] bool) over the selected
    decisions with finite estimate, truth and reliability in [0, 1]."""
    b, tb = steps["bearing"][sel].astype(np.float64), steps["true_bearing"][sel].astype(np.float64)
    d = steps["distance"][sel].astype(np.float64)
    td = steps["true_distance"][sel].astype(np.float64)
    good_b = np.abs(np.degrees(_wrap(b - tb))) <= BEARING_BAD_DEG
    good_d = np.abs(d - td) <= DISTANCE_BAD_M
    finite = np.isfinite(b) & np.isfinite(tb) & np.isfinite(d) & np.isfinite(td)
    out = {}
    for head, good in (("pose", good_b & good_d), ("bearing", good_b), ("distance", good_d)):
        r = steps[f"r_{head}"][sel].astype(np.float64)
        keep = finite & np.isfinite(r) & (r >= 0) & (r <= 1)
        out[head] = (r[keep], good[keep])
    return out


def reliability(steps: dict[str, np.ndarray], names: list[str], bins: int = 10) -> dict:
    """Per online-estimate configuration and head: decisions scored, share good, AUROC, Brier,
    ECE and the reliability diagram (rtnav.reliability.calibration_metrics) of r_head against
    good."""
    out = {}
    for name in names:
        heads = {}
        for head, (r, good) in reliability_labels(steps, return_rows(steps, name)).items():
            heads[head] = {
                "n": int(r.size),
                "good_share": float(good.mean()) if r.size else float("nan"),
                "auroc": calibration_metrics.auroc(r, good),
                "brier": calibration_metrics.brier(r, good),
                "ece": calibration_metrics.ece(r, good, bins),
                "diagram": calibration_metrics.reliability_diagram(r, good, bins),
            }
        out[name] = heads
    return out


def sweep(
    steps: dict[str, np.ndarray], rows: list[tuple[str, tuple | None]], table_one: dict
) -> list[dict]:
    """The guard-threshold sweep: per row (name, (r_pose, r_bearing, r_distance) or None for
    no guard), the authorised fraction (Return decisions showing the hint, i.e. bearing
    evidence past the confidence gate and the guard), executed overrides, the wrong ones
    (post hoc) and SR (from table_one: name -> Table I row); `pareto` marks the rows no
    other row beats on both authorised fraction (higher) and wrong-override share (lower)."""
    out = []
    for name, thresholds in rows:
        sel = return_rows(steps, name)
        n = int(sel.sum())
        shown = int((steps["hint_reason"][sel] == int(Reason.HINT_SHOWN)).sum())
        agree = _classes_agree(steps["bearing"][sel], steps["true_bearing"][sel])
        over = steps["overridden"][sel].astype(bool)
        wrong = int((over & ~agree).sum())
        t1 = table_one.get(name, {})
        out.append(
            {
                "configuration": name,
                "thresholds": None if thresholds is None else [float(v) for v in thresholds],
                "decisions": n,
                "authorised": shown,
                "authorised_share": _share(shown, n),
                "overrides": int(over.sum()),
                "wrong_overrides": wrong,
                "wrong_override_share": _share(wrong, int(over.sum())),
                "wrong_per_decision": _share(wrong, n),
                "sr": t1.get("sr", float("nan")),
                "sr_ci": t1.get("sr_ci", (float("nan"), float("nan"))),
            }
        )
    for r in out:
        x, y = r["authorised_share"], r["wrong_override_share"]
        r["pareto"] = bool(np.isfinite(x) and np.isfinite(y)) and not any(
            o is not r
            and o["authorised_share"] >= x
            and o["wrong_override_share"] <= y
            and (o["authorised_share"] > x or o["wrong_override_share"] < y)
            for o in out
        )
    return out


OUTCOMES = ((True, True), (True, False), (False, True), (False, False))
"""(first succeeds, second succeeds) of the four trajectory panels."""


def return_path(steps: dict[str, np.ndarray], name: str, episode_id: int) -> np.ndarray:
    """[T, 2] Return decision positions (world m) of one configuration and episode."""
    sel = return_rows(steps, name) & (steps["episode_id"] == episode_id)
    order = np.argsort(steps["t"][sel], kind="stable")
    return np.stack([steps["x"][sel][order], steps["y"][sel][order]], axis=1)


def divergence(a: np.ndarray, b: np.ndarray) -> float:
    """Mean distance (m) of b's points [Tb, 2] to the nearest of a's [Ta, 2] (nan if empty)."""
    if len(a) == 0 or len(b) == 0:
        return float("nan")
    return float(np.linalg.norm(b[:, None] - a[None], axis=-1).min(axis=1).mean())


def return_paths(steps: dict[str, np.ndarray], name: str) -> dict[int, np.ndarray]:
    """{episode id: [T, 2] Return decision positions} of one configuration, in one pass."""
    sel = np.flatnonzero(return_rows(steps, name))
    sel = sel[np.lexsort((steps["t"][sel], steps["episode_id"][sel]))]
    ids = steps["episode_id"][sel]
    xy = np.stack([steps["x"][sel], steps["y"][sel]], axis=1)
    uniq, first = np.unique(ids, return_index=True)
    return {int(e): p for e, p in zip(uniq, np.split(xy, first[1:]), strict=True)}


def trajectory_picks(steps: dict[str, np.ndarray], o, pair: tuple[str, str]) -> list[dict]:
    """One cohort episode per outcome combination of the pair's Returns (OUTCOMES order):
    among the episodes whose Outbound succeeded, the one whose Return paths diverge most
    (`divergence`), so a panel shows what the difference in configuration changed."""
    a, b = pair
    picks = []
    if a not in o.names or b not in o.names:
        return picks
    ia, ib = o.index(a), o.index(b)
    paths_a, paths_b = return_paths(steps, a), return_paths(steps, b)
    empty = np.zeros((0, 2))
    ok = o.outbound[ia] & ~o.infra[ia] & ~o.infra[ib]
    for sa, sb in OUTCOMES:
        cand = np.flatnonzero(ok & (o.success[ia] == sa) & (o.success[ib] == sb))
        best, best_d = None, -1.0
        for k in cand:
            e = int(o.ids[k])
            d = divergence(paths_a.get(e, empty), paths_b.get(e, empty))
            if np.isfinite(d) and d > best_d:
                best, best_d = e, d
        picks.append(
            {
                "outcome": [sa, sb],
                "candidates": int(cand.size),
                "episode_id": best,
                "divergence_m": best_d if best is not None else float("nan"),
            }
        )
    return picks


def anchor_positions(
    steps: dict[str, np.ndarray], episode_id: int, names: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """(indices [K], positions [K, 2] world m) of the episode's route-memory anchors that some
    Return decision of `names` (configurations with a route estimate) targeted: the anchor's
    true position is the decision's true pose plus its true bearing and distance. Every
    configuration of an episode shares one memory (the Outbound fork)."""
    sel = (steps["leg"] == "return") & (steps["episode_id"] == episode_id)
    sel &= np.isin(steps["configuration"], names)
    sel &= np.isfinite(steps["true_bearing"]) & np.isfinite(steps["true_distance"])
    k = steps["anchor_index"][sel].astype(np.int64)
    heading = steps["yaw"][sel] + steps["true_bearing"][sel]
    x = steps["x"][sel] + steps["true_distance"][sel] * np.cos(heading)
    y = steps["y"][sel] + steps["true_distance"][sel] * np.sin(heading)
    idx, first = np.unique(k, return_index=True)
    return idx, np.stack([x[first], y[first]], axis=1).reshape(-1, 2)
