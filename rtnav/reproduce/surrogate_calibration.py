"""Calibration of the behavioural surrogate VLA to the paper's language-only figures.

Only three figures are fitted (docs/method.md, "Headline results", language-only row): Outbound on
the selected cohort (band 0.85-0.95), Return | Outbound (0.22) and the standalone one-way
success of the reverse routes run directly from their own start (0.40). Every other
configuration's result is then a prediction of the calibrated surrogate.

Each evaluation runs the real batched runner (kinematic body, language-only configuration)
twice: the cohort's round trips give Outbound success and, from the continuous round trip,
Return | Outbound; the reverse episodes run as Outbound legs from their own start (no
preceding Outbound, no memory, the Return leg's time budget) give the standalone one-way
rate. Two blocks compile in all (an Outbound and a Return block; the one-way legs reuse
the Return block, whose budget they share), and the candidate parameters enter the
surrogate's per-row state at `init`, so the compiled blocks serve every evaluation.

The cohort. The paper's M50 was selected from 264 candidates for historical Outbound
reliability, while the reverse routes were not selected (its unselected pilot pool succeeded
Outbound in 45%, close to the 40% one-way). With the surrogate a route and its reverse draw
independent difficulty factors, so on an unselected pool Outbound and one-way would agree and
no parameters could give 0.90 and 0.40 together. We therefore select as the paper did, by the
surrogate's analogue of historical reliability: the cohort is the `episodes` routes with the
lowest difficulty factor (`route_factor_z`) among `episodes x candidate_ratio` candidates.
The selection does not depend on the parameters (only on the routes), so every evaluation sees
the same cohort, and `route_difficulty_spread` decides how much it raises Outbound.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import jax
import numpy as np

from rtnav.envs.bodies.kinematic import KinematicBody
from rtnav.envs.scenes import FAMILIES
from rtnav.evaluation.cohort import PAPER_CANDIDATE_RATIO, Cohort, episode_route_z, select_cohort
from rtnav.evaluation.configurations import BUILTIN, Configuration
from rtnav.evaluation.metrics import return_given_outbound
from rtnav.evaluation.runner import Engine, RunnerConfig, run_batch
from rtnav.policies.policy import Action, Observation
from rtnav.policies.surrogate import (
    SurrogateConfig,
    SurrogatePolicy,
    SurrogateState,
)
from rtnav.policies.surrogate_fit import (
    ERROR_SCALE,
    SCALED_BY_ERROR_SCALE,
    Knob,
    Target,
    apply_knobs,
    fit,
    target_loss,
)
from rtnav.policies.surrogate_params import PARAM_BOUNDS, SurrogateParams
from rtnav.protocol import ProtocolConfig
from rtnav.settings import EvalSettings

OUTBOUND_RATE = "outbound"
RETURN_RATE = "return_given_outbound"
ONE_WAY_RATE = "one_way"

PAPER_TARGETS: dict[str, Target] = {
    OUTBOUND_RATE: (0.85, 0.95),  # M50 Outbound counts 43-50 of 50 across configurations
    RETURN_RATE: 0.22,  # language-only SR_ret|out, 11/50
    ONE_WAY_RATE: 0.40,  # standalone one-way on the reverse routes, 20/50
}
"""The paper's language-only figures (fractions); a tuple is a band."""


@dataclass(frozen=True)
class SearchConfig:
    """The search: successive rounds of `surrogate_fit.fit`, each with a budget under 2**3 so
    that it is one coordinate pass (each knob +- a quarter of its range) from the current
    best, over knob ranges centred on that best. Round 0 is centred in the box below; a round
    without improvement halves the ranges.

    The knobs, in parameters' terms: error_scale multiplies the hand-chosen mix of error
    processes (SurrogateParams() defaults: drift rate, four hazards, missed-stop chance) and
    sets the unselected one-way level; route_difficulty_spread sets how much the cohort's
    selection raises Outbound above it; return_difficulty sets Return | Outbound. The box
    comes from pilot runs: an exploration on another pool (seed 0, 16 episodes), and a first
    search (seed 1, 48 episodes) in a box of spreads 1.5-5.0 in which the cohort's Outbound
    stayed at 0.98 (above the band) for every spread >= 3.25, hence the lower spread range.
    hint_compliance is never fitted (hints are predictions).
    """

    error_scale: tuple[float, float] = (1.0, 8.0)  # x the hand-chosen errors, log axis
    route_difficulty_spread: tuple[float, float] = (1.0, 3.5)  # linear axis
    return_difficulty: tuple[float, float] = (2.0, 12.0)  # log axis
    shrink: float = 0.5  # range factor after a round without improvement

    def __post_init__(self) -> None:
        for name in ("error_scale", "route_difficulty_spread", "return_difficulty"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise ValueError(f"SearchConfig.{name} must be 0 < low < high, got {lo}, {hi}")
        if not 0 < self.shrink < 1:
            raise ValueError(f"SearchConfig.shrink must be in (0, 1), got {self.shrink}")

    def centre(self) -> tuple[float, float, float]:
        """(error_scale, route_difficulty_spread, return_difficulty) at the box centre."""
        (e0, e1), (s0, s1), (r0, r1) = (
            self.error_scale,
            self.route_difficulty_spread,
            self.return_difficulty,
        )
        return math.sqrt(e0 * e1), 0.5 * (s0 + s1), math.sqrt(r0 * r1)

    def knobs(self, centre: SurrogateParams, width: float) -> tuple[Knob, ...]:
        """Knobs of a round around `centre` (error_scale relative to it), ranges x width."""
        e0, e1 = self.error_scale
        s0, s1 = self.route_difficulty_spread
        r0, r1 = self.return_difficulty
        fe = (e1 / e0) ** (0.5 * width)
        fr = (r1 / r0) ** (0.5 * width)
        hs = 0.5 * (s1 - s0) * width
        spread = centre.route_difficulty_spread
        lo_s, hi_s = PARAM_BOUNDS["route_difficulty_spread"]
        ret = centre.return_difficulty
        hi_r = PARAM_BOUNDS["return_difficulty"][1]
        return (
            Knob(ERROR_SCALE, 1.0 / fe, fe, log=True),
            Knob("route_difficulty_spread", max(lo_s, spread - hs), min(hi_s, spread + hs)),
            Knob("return_difficulty", ret / fr, min(hi_r, ret * fr), log=True),
        )


@dataclass(frozen=True)
class CalibrationConfig:
    """One calibration run's pool and search."""

    family: str = "office"  # scene family of the pool
    episodes: int = 16  # cohort size (forward routes); the batch holds twice as many rows
    seed: int = 0  # episode pool and runner seed
    budget: int = 10  # evaluations of the search
    candidate_ratio: float = PAPER_CANDIDATE_RATIO  # candidates drawn per cohort episode
    block_chunks: int = 20  # chunks per compiled block of the runner
    search: SearchConfig = field(default_factory=SearchConfig)
    targets: dict[str, Target] = field(default_factory=lambda: dict(PAPER_TARGETS))

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(
                f"unknown scene family {self.family!r}; choose from {', '.join(FAMILIES)}"
            )
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.budget < 1:
            raise ValueError(f"budget must be >= 1, got {self.budget}")
        if not (math.isfinite(self.candidate_ratio) and self.candidate_ratio >= 1.0):
            raise ValueError(f"candidate_ratio must be >= 1, got {self.candidate_ratio}")
        if self.block_chunks < 1:
            raise ValueError(f"block_chunks must be >= 1, got {self.block_chunks}")

    @property
    def candidates(self) -> int:
        return int(math.ceil(self.episodes * self.candidate_ratio - 1e-9))


# ----------------------------------------------------------------------------- evaluation


class CandidatePolicy:
    """The surrogate with its per-row parameters set from `params` at every init.

    act and reset are the surrogate's own (its parameters live in the state), so a runner's
    compiled blocks serve every candidate: assign `params` between runs, nothing recompiles.
    """

    name = "surrogate"
    jittable = True
    needs_rgb = False

    def __init__(self, surrogate: SurrogatePolicy, params: SurrogateParams):
        self.surrogate = surrogate
        self.params = params

    def init(self, batch: int, key: jax.Array) -> SurrogateState:
        return self.surrogate.with_params(self.surrogate.init(batch, key), self.params)

    def reset(self, state: SurrogateState, rows: jax.Array, key: jax.Array) -> SurrogateState:
        return self.surrogate.reset(state, rows, key)

    def act(
        self, state: SurrogateState, obs: Observation, key: jax.Array
    ) -> tuple[SurrogateState, Action]:
        return self.surrogate.act(state, obs, key)


@dataclass
class Measurement:
    """One evaluation: rates (fractions) and counts, the runner's episode tables, seconds.

    round_trips: the cohort's episode table (N rows, language-only round trips);
    one_way: the reverse routes' table (N rows; only its Outbound columns are meaningful).
    """

    rates: dict[str, float]
    round_trips: dict[str, np.ndarray]
    one_way: dict[str, np.ndarray]
    seconds: float


def rates_from_tables(
    round_trips: dict[str, np.ndarray], one_way: dict[str, np.ndarray]
) -> dict[str, float]:
    """The three calibration rates and their counts from the two episode tables.

    Return | Outbound is 0 when no Outbound succeeded (undefined; counted as a failure so the
    search moves away from such parameters).
    """
    out_ok = np.asarray(round_trips["outbound_success"], bool)
    rg = return_given_outbound(
        out_ok,
        np.asarray(round_trips["return_success"], bool),
        np.asarray(round_trips["return_arrival"], bool),
    )
    direct = np.asarray(one_way["outbound_success"], bool)
    return {
        OUTBOUND_RATE: float(out_ok.mean()),
        RETURN_RATE: rg.sr if rg.n_outbound else 0.0,
        ONE_WAY_RATE: float(direct.mean()),
        "return_arrival_given_outbound": rg.ar if rg.n_outbound else 0.0,
        "n_cohort": float(out_ok.shape[0]),
        "n_outbound_success": float(rg.n_outbound),
        "n_return_success": float(rg.n_success),
        "n_one_way": float(direct.shape[0]),
        "n_one_way_success": float(direct.sum()),
    }


def one_way_protocol(p: ProtocolConfig) -> ProtocolConfig:
    """The protocol of the standalone one-way runs: the reverse route as an Outbound leg with
    the Return leg's budget (the paper kept the one-way action budget consistent with the
    continuous Return), and a one-chunk Return budget, as that Return is never used."""
    return replace(p, outbound_budget_s=p.return_budget_s, return_budget_s=p.chunk_seconds)


@dataclass
class OneWayEngine(Engine):
    """Runs the reverse routes as one-way legs on `source`'s compiled Return blocks.

    A compiled block does not depend on its leg (phase and time budget are data: this
    protocol's budgets reach the rows through the runner's LegSpec), so `source.block` is the
    one-way block and nothing compiles again. The Return leg that the runner appends (never
    used) runs the same block, cut off after this protocol's one-chunk Return budget plus the
    confirmation scan: its rows' Return columns are meaningless.
    """

    source: Engine | None = None

    def __post_init__(self) -> None:
        src = self.source
        if src is None:
            raise ValueError("OneWayEngine needs a source Engine")
        if self.protocol != one_way_protocol(src.protocol):
            raise ValueError("OneWayEngine.protocol must be one_way_protocol(source.protocol)")
        same = ("body", "policy", "lidar", "memory", "tracker", "runner")
        for name in same:
            if getattr(self, name) is not getattr(src, name):
                raise ValueError(f"OneWayEngine.{name} must be the source Engine's own")

    def block(self, n_online: int, uses: tuple = (True, (True, True))):
        return self.source.block(n_online, uses)


class CohortEvaluator:
    """evaluate(params) -> rates on a fixed cohort.

    Round trips of the cohort (the paper's protocol) on one Engine, the reverse routes run
    directly as one-way legs on a OneWayEngine sharing its compiled block: one compile in all
    (every leg, language-only rows), reused by every evaluation.
    """

    def __init__(
        self,
        cohort: Cohort,
        seed: int = 0,
        block_chunks: int = 20,
        settings: EvalSettings | None = None,
        surrogate_config: SurrogateConfig | None = None,
    ):
        s = settings or EvalSettings()
        self.cohort = cohort
        self.seed = seed
        self.config: Configuration = BUILTIN["language_only"]
        shipped = SurrogateParams.load()
        self.policy = CandidatePolicy(SurrogatePolicy(shipped, surrogate_config), shipped)
        runner = RunnerConfig(
            batch_episodes=len(cohort.episodes), block_chunks=block_chunks, seed=seed
        )

        self.round_trip_engine = Engine(
            body=KinematicBody(s.kinematic),
            policy=self.policy,
            lidar=s.lidar,
            protocol=s.protocol,
            memory=s.memory,
            tracker=s.tracker,
            runner=runner,
        )
        rt = self.round_trip_engine
        self.one_way_engine = OneWayEngine(
            body=rt.body,
            policy=rt.policy,
            lidar=rt.lidar,
            protocol=one_way_protocol(rt.protocol),
            memory=rt.memory,
            tracker=rt.tracker,
            runner=rt.runner,
            source=rt,
        )

    def measure(self, params: SurrogateParams) -> Measurement:
        self.policy.params = params
        tic = time.perf_counter()
        c = self.cohort
        trips, _ = run_batch(self.round_trip_engine, c.episodes, c.scenes, [self.config], 0)
        # Another batch index: the one-way legs draw their own random streams.
        direct, _ = run_batch(self.one_way_engine, c.reverse, c.scenes, [self.config], 1)
        seconds = time.perf_counter() - tic
        return Measurement(rates_from_tables(trips, direct), trips, direct, seconds)

    def __call__(self, params: SurrogateParams) -> dict[str, float]:
        return self.measure(params).rates


# ----------------------------------------------------------------------------- orchestration


ROUND_BUDGET = 7
"""Evaluations of one round: its centre and one +- pass over three knobs (under 2**3, so
`fit` starts at the centre instead of laying a grid)."""


def search_params(
    evaluate: Callable[[SurrogateParams], Mapping[str, float]],
    targets: Mapping[str, Target],
    budget: int,
    search: SearchConfig,
    progress: Callable[[str], None] | None = None,
) -> tuple[SurrogateParams, dict[str, Any]]:
    """Rounds of `fit` (SearchConfig) from the hand-chosen error mix, SurrogateParams(), until
    `budget` distinct parameter sets were evaluated (repeats are answered from memory).

    Returns (best params, report: rounds, every evaluation's error scale, params, rates,
    loss and seconds, and the best of them; ties go to the earlier one).
    """
    if budget < 1:
        raise ValueError(f"budget must be >= 1, got {budget}")
    say = progress or (lambda _msg: None)
    base = SurrogateParams()
    evaluations: list[dict[str, Any]] = []
    memo: dict[tuple[float, ...], dict[str, float]] = {}
    scale_of: dict[tuple[float, ...], float] = {}

    def key(p: SurrogateParams) -> tuple[float, ...]:
        # 9 significant digits: a round's centre comes back through the knobs' unit axis
        # with float round-off, and must still be recognised as already evaluated.
        return tuple(float(f"{v:.9g}") for v in p.to_dict().values())

    def run(params: SurrogateParams) -> dict[str, float]:
        k = key(params)
        if k in memo:
            return memo[k]
        tic = time.perf_counter()
        r = {n: float(v) for n, v in evaluate(params).items()}
        seconds = time.perf_counter() - tic
        scale = centre_scale * _relative_scale(params, centre)
        scale_of[k] = scale
        loss = target_loss(r, targets)
        evaluations.append(
            {
                "round": rnd,
                "error_scale": scale,
                "params": params.to_dict(),
                "measured": r,
                "loss": loss,
                "seconds": seconds,
            }
        )
        rates = ", ".join(f"{n} {r[n]:.3f}" for n in targets)
        say(
            f"evaluation {len(evaluations)}/{budget} ({seconds:.0f} s): error_scale "
            f"{scale:.3g}, spread {params.route_difficulty_spread:.3g}, return_difficulty "
            f"{params.return_difficulty:.3g} -> {rates} (loss {loss:.4f})"
        )
        memo[k] = r
        return r

    centre_scale, spread, ret = search.centre()
    scaled = apply_knobs(
        base, (Knob(ERROR_SCALE, 0.5 * centre_scale, 2 * centre_scale),), (centre_scale,)
    )
    centre = replace(scaled, route_difficulty_spread=spread, return_difficulty=ret)
    width, rnd, rounds = 1.0, 0, []
    while len(evaluations) < budget and width > 1e-3:
        seen = 0 if key(centre) not in memo else 1
        knobs = search.knobs(centre, width)
        best, rep = fit(
            run, centre, targets, min(ROUND_BUDGET, budget - len(evaluations) + seen), knobs
        )
        rounds.append(
            {
                "round": rnd,
                "width": width,
                "centre_error_scale": centre_scale,
                "knobs": rep["knobs"],
                "best_loss": rep["best"]["loss"],
            }
        )
        if key(best) == key(centre):
            width *= search.shrink
        else:
            centre_scale, centre = scale_of[key(best)], best
        rnd += 1
    best_entry = min(evaluations, key=lambda x: x["loss"])
    report = {
        "method": f"rounds of rtnav.policies.surrogate_fit.fit ({ROUND_BUDGET} evaluations: a "
        "coordinate pass around the current best), ranges halved after a round without "
        "improvement; deterministic",
        "targets": {n: t if isinstance(t, int | float) else list(t) for n, t in targets.items()},
        "search": {
            "error_scale": list(search.error_scale),
            "route_difficulty_spread": list(search.route_difficulty_spread),
            "return_difficulty": list(search.return_difficulty),
            "shrink": search.shrink,
            "error_scale_fields": list(SCALED_BY_ERROR_SCALE),
        },
        "base": base.to_dict(),
        "budget": budget,
        "rounds": rounds,
        "evaluations": evaluations,
        "best": {k: best_entry[k] for k in ("error_scale", "params", "measured", "loss")},
    }
    return SurrogateParams.from_dict(best_entry["params"]), report


def calibrate(
    config: CalibrationConfig,
    progress: Callable[[str], None] | None = None,
) -> tuple[SurrogateParams, dict[str, Any]]:
    """Select the cohort, then `search_params` with closed-loop evaluations on it; returns
    (best params, report with the cohort, the selection and the search)."""
    say = progress or (lambda _msg: None)
    tic = time.perf_counter()
    cohort = select_cohort(config.family, config.episodes, config.seed, config.candidates)
    say(
        f"cohort: the {config.episodes} easiest of {config.candidates} {config.family} routes "
        f"(+ their {config.episodes} reverse routes as one-way legs)"
    )
    evaluator = CohortEvaluator(cohort, config.seed, config.block_chunks)
    best, report = search_params(evaluator, config.targets, config.budget, config.search, say)
    report.update(
        {
            "family": config.family,
            "seed": config.seed,
            "cohort": cohort.describe(),
            "selection": (
                f"cohort = the {config.episodes} routes with the lowest surrogate difficulty "
                f"factor among {config.candidates} candidates (ratio "
                f"{config.candidate_ratio:.3f}; the paper selected 50 of 264 for Outbound "
                "reliability); reverse routes unselected"
            ),
            "configuration": evaluator.config.name,
            "body": "kinematic",
            "one_way_budget_s": evaluator.one_way_engine.protocol.outbound_budget_s,
            "total_seconds": time.perf_counter() - tic,
        }
    )
    return best, report


def _relative_scale(params: SurrogateParams, centre: SurrogateParams) -> float:
    """The error scale of params relative to centre (first scaled field that is not clipped
    or zero; 1 when none is)."""
    for name in SCALED_BY_ERROR_SCALE:
        c, v = getattr(centre, name), getattr(params, name)
        lo, hi = PARAM_BOUNDS[name]
        if c > 0 and lo < v < hi:
            return v / c
    return 1.0


def provenance(report: dict[str, Any], command: str) -> dict[str, Any]:
    """The parameter file's provenance: command, pool, best rates against the targets, and a
    one-line summary of every evaluation (the full report is written beside the file)."""
    best = report["best"]["measured"]
    met = {}
    for name, target in report["targets"].items():
        lo, hi = (target, target) if isinstance(target, int | float) else target
        met[name] = {
            "target": target,
            "measured": best[name],
            "miss": max(lo - best[name], 0.0, best[name] - hi),
        }
    return {
        "method": "rtnav surrogate calibrate: " + report["method"],
        "command": command,
        "fitted_to": "the paper's language-only figures only; every other configuration is "
        "a prediction (hint_compliance not fitted)",
        "family": report["family"],
        "seed": report["seed"],
        "body": report["body"],
        "configuration": report["configuration"],
        "cohort": report["cohort"],
        "selection": report["selection"],
        "one_way_budget_s": report["one_way_budget_s"],
        "search": report["search"],
        "best_error_scale": report["best"]["error_scale"],
        "best_loss": report["best"]["loss"],
        "targets_vs_measured": met,
        "counts": {k: best[k] for k in best if k.startswith("n_")},
        "evaluations": [
            {
                "round": e["round"],
                "error_scale": e["error_scale"],
                "route_difficulty_spread": e["params"]["route_difficulty_spread"],
                "return_difficulty": e["params"]["return_difficulty"],
                **{k: e["measured"][k] for k in report["targets"]},
                "loss": e["loss"],
            }
            for e in report["evaluations"]
        ],
        "base": report["base"],
        "budget": report["budget"],
        "total_seconds": report["total_seconds"],
    }


__all__ = [
    "PAPER_CANDIDATE_RATIO",
    "PAPER_TARGETS",
    "SearchConfig",
    "CalibrationConfig",
    "CandidatePolicy",
    "Cohort",
    "CohortEvaluator",
    "Measurement",
    "calibrate",
    "search_params",
    "provenance",
    "episode_route_z",
    "OneWayEngine",
    "one_way_protocol",
    "rates_from_tables",
    "select_cohort",
]
