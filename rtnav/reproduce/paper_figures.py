"""The paper's published figures that the reproduction report sets beside its own, written once.

Source: docs/method.md "Headline results" (M50, conditional on Outbound success) and the
paper's results section (Table I "Conditional Return results on M50", Table II "Arbiter outcomes
over Return decisions", Sec. "Continuous Return Introduces an Execution Deficit", Sec. "Online
Reliability Deficit", Sec. "Alternative Controller: Geometry-Only Route Following"). Rates are
percentages as printed; None where the paper gives no number. These are the authors' numbers
(Isaac Sim, Matterport3D, NaVILA, simulated Go2), never ours.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperRow:
    """One Table I row: Outbound episodes, AR_ret|out, SR_ret|out (%), successes, SR on the
    all-configuration common subset (n = 31), paired p against `compared_with`."""

    configuration: str
    outbound: int
    ar: float | None
    sr: float
    successes: int
    sr_common: float | None
    p: float | None
    compared_with: str | None


TABLE_ONE_SOURCE = 'docs/method.md, "Headline results"; paper Table I (tab:main_results)'
TABLE_ONE: tuple[PaperRow, ...] = (
    PaperRow("language_only", 50, 24.0, 22.0, 11, 25.8, None, None),
    PaperRow("oracle_hint", 43, 39.5, 37.2, 16, 38.7, 0.180, "language_only"),
    PaperRow("oracle_hint_action", 44, 81.8, 70.5, 31, 67.7, 0.008, "oracle_hint"),
    PaperRow("full_oracle", 43, 90.7, 86.0, 37, 83.9, 0.125, "oracle_hint_action"),
    PaperRow("online", 49, 59.2, 55.1, 27, 61.3, 0.027, "full_oracle"),
    PaperRow("geometry_only", 46, None, 23.9, 11, None, 0.009, "online"),
)
COMMON_SUBSET_N = 31  # episodes succeeding Outbound under all five configurations
COHORT_EPISODES = 50  # M50
COHORT_CANDIDATES = 264
PILOT_EPISODES = 38


@dataclass(frozen=True)
class PaperContrast:
    """A paired contrast quoted in the text: SR of a and b (%) on n common episodes, exact
    McNemar p."""

    a: str
    b: str
    n: int | None
    sr_a: float
    sr_b: float
    p: float


CONTRASTS_SOURCE = "paper Sec. Results (Oracle analysis, online deficit, geometry-only)"
CONTRASTS: tuple[PaperContrast, ...] = (
    PaperContrast("language_only", "oracle_hint", 43, 23.3, 37.2, 0.180),
    PaperContrast("oracle_hint", "oracle_hint_action", None, 32.4, 64.9, 0.008),
    PaperContrast("oracle_hint", "full_oracle", None, 41.7, 83.3, 0.0003),
    PaperContrast("full_oracle", "online", 42, 85.7, 59.5, 0.027),
    PaperContrast("language_only", "online", 49, 22.4, 55.1, 0.0015),
    PaperContrast("online", "geometry_only", 46, 54.3, 23.9, 0.009),
    PaperContrast("language_only", "geometry_only", 46, 17.4, 23.9, 0.648),
)

ONE_WAY_SOURCE = 'docs/method.md, "Headline results"; paper Sec. "Continuous Return Introduces ..."'
STANDALONE_SUCCESSES = 20  # of 50 reverse routes run as standalone one-way episodes
STANDALONE_SR = 40.0
RETURN_LANGUAGE_ONLY_SR = 22.0  # 11/50, the same routes as the Return leg
MATCHED_PAIRS = 24  # geometrically matched pairs whose round trip entered Return
MATCHED_STANDALONE_SR = 45.8  # 11/24
MATCHED_RETURN_SR = 12.5  # 3/24
MATCHED_P = 0.021
PILOT_OUTBOUND_SR = 44.7  # 17/38
PILOT_RETURN_SR = 29.4  # 5/17

ARBITER_SOURCE = "paper Table II (tab:arbiter)"
ARBITER_N = {"oracle": 1604, "online": 1579, "online_authorised": 492}
ARBITER: dict[str, dict[str, float | None]] = {
    # reason-code name -> share (%) per column
    "ARB_CONSISTENT": {"oracle": 60.8, "online": 14.9, "online_authorised": 48.0},
    "ARB_CONFLICT_NOT_TRAVERSABLE": {"oracle": 15.6, "online": 7.2, "online_authorised": 25.6},
    "ARB_OVERRIDDEN": {"oracle": 17.3, "online": 8.2, "online_authorised": 26.4},
    "ARB_TOO_CLOSE": {"oracle": 6.3, "online": 6.8, "online_authorised": None},
    "ARB_WITHHELD": {"oracle": None, "online": 62.0, "online_authorised": None},
    "ARB_GUARD_BLOCKED": {"oracle": None, "online": 0.8, "online_authorised": None},
}

ONLINE_SOURCE = 'paper Sec. "Online Reliability Deficit"'
OVERRIDES_EXECUTED = 130  # online overrides executed from online estimates
OVERRIDES_CORRECT = 124  # of them in the true directional class (95.4%)
GUARD_REJECTED = 12  # candidate overrides the reliability guard refused
GUARD_REJECTED_WRONG = 10  # of them post-hoc incorrect
AUTHORISED_STEPS = 600  # online Return decisions with authorised bearing evidence (of 1,579)
WITHHELD_SHARE = 62.0  # % of online Return decisions withholding hint and arbiter
MEDIAN_EPISODE_OVERRIDE_RATE = {"oracle": 12.6, "online": 6.9}  # % of an episode's decisions
MEDIAN_CONFIDENCE = 0.667  # over all online Return decisions
ONLINE_FAILURES = 22
ONLINE_FAILURE_MEDIAN_M = 5.59
ONLINE_FAILURE_MAX_M = 17.91
ONLINE_FAILURES_BEYOND_10M = 3
ONLINE_FAILURES_ACCEPTED_STOP = 18  # failed Returns ending on an accepted STOP outside 3 m
ORACLE_HINT_FAILURE_MEDIAN_M = 5.37
WIDER_RUN_ONLINE_SR = 46.2  # their 100-episode run

RELIABILITY_SOURCE = 'docs/method.md, "Reliability model" (offline, one row per ICP candidate)'
RELIABILITY = {  # head -> (AUROC, Brier, ECE)
    "bearing": (0.914, 0.113, 0.013),
    "distance": (0.969, 0.059, 0.015),
    "pose": (0.985, 0.039, 0.008),
}

SETUP_SOURCE = 'docs/method.md, "Headline results"'
SETUP = (
    "Isaac Sim with Matterport3D scenes, NaVILA (8-bit) as the policy, a simulated Unitree Go2 "
    "with its locomotion policy, one episode at a time (~45 h for 100 episodes on one RTX 4090)"
)


def table_one_row(name: str) -> PaperRow | None:
    """The paper's Table I row of a configuration name, None when it has none."""
    return next((r for r in TABLE_ONE if r.configuration == name), None)
