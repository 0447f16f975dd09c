"""What a reproduction study runs: its configurations (names, resolved through
rtnav.evaluation.configurations), the threshold sweep, cohort sizes and the analysis settings.

Configurations are data: a name this build does not define (e.g. a configuration another
release adds) is kept in the plan and reported as "not available in this build", never dropped
or replaced. Adding a row is adding its name to `STUDY_CONFIGURATIONS`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

from rtnav.evaluation.configurations import Configuration, resolve
from rtnav.reliability.guard import PAPER_THRESHOLDS

STUDY_CONFIGURATIONS: tuple[str, ...] = (
    "language_only",
    "oracle_hint",
    "oracle_hint_action",
    "full_oracle",
    "online",
    "online_belief",
    "online_ours",
    "geometry_only",
    "no_gate",
)
"""Table I rows, in order (the paper's ladder, then the online variants and ablations)."""

COMPARE_WITH: dict[str, str] = {
    # Paired McNemar partner of a row when it is not the preceding row (the paper compares
    # geometry-only with online; the online variants are read against the online row).
    "online_belief": "online",
    "online_ours": "online",
    "geometry_only": "online",
    "no_gate": "online",
}

FAMILIES: tuple[str, ...] = ("office", "aliased", "degenerate", "cluttered")
CANDIDATE_RATIO = 264 / 50  # M50 was chosen from 264 candidates
PILOT_RATIO = 38 / 50  # the paper's pilot pool had 38 episodes beside M50

COHORT_RULES: tuple[str, ...] = ("selected", "route_factor")
"""How the M-cohort is chosen from its candidates (StudyConfig.cohort)."""

SWEEP_OFFSETS: tuple[float, ...] = (-0.3, 0.15)
"""Guard-threshold sweep: offsets added to all three paper thresholds (0.70/0.68/0.74), each a
`online@p/b/d` row of the same run; the paper's point is the `online` row itself and `no_gate`
the unguarded end. Each sweep row is an online (ICP) row on every cohort episode, the run's most
expensive kind, so the default sweep is short; `--sweep` sets another."""


@dataclass(frozen=True)
class StudyConfig:
    """A study's sizes and settings (defaults: the full study, >= 500 cohort episodes)."""

    configurations: tuple[str, ...] = STUDY_CONFIGURATIONS
    compare_with: dict[str, str] = field(default_factory=lambda: dict(COMPARE_WITH))
    sweep_base: str = "online"
    sweep_offsets: tuple[float, ...] = SWEEP_OFFSETS
    families: tuple[str, ...] = FAMILIES
    episodes: int = 512  # M-cohort size (split evenly over the families)
    candidate_ratio: float = CANDIDATE_RATIO
    pilot_ratio: float = PILOT_RATIO
    batch_episodes: int = 128
    block_chunks: int = 20
    policy: str = "surrogate"
    seed: int = 0
    bootstrap: int = 2000  # paired bootstrap resamples of the cohort
    oneway_configuration: str = "language_only"  # standalone and pilot runs
    arbiter_oracle: str = "oracle_hint_action"  # the paper's Table II Oracle column
    arbiter_online: str = "online"
    trajectory_pair: tuple[str, str] = ("language_only", "oracle_hint")
    workers: int | None = None  # candidate-pool processes (None: from the pool size)
    cohort: str = "selected"  # "selected": a pilot Outbound of the policy under test chooses
    # the cohort (rtnav.evaluation.cohort.pilot_select); "route_factor": the surrogate's
    # private route difficulty, the former rule (the cohort the surrogate was fitted on)
    cohort_pilots: int = 1  # pilot Outbounds per candidate ("selected")

    def __post_init__(self) -> None:
        if not self.families:
            raise ValueError("a study needs at least one scene family")
        if self.episodes < len(self.families):
            raise ValueError(
                f"episodes ({self.episodes}) must be >= the number of families "
                f"({len(self.families)})"
            )
        if self.batch_episodes < 1 or self.block_chunks < 1 or self.bootstrap < 1:
            raise ValueError("batch_episodes, block_chunks and bootstrap must be >= 1")
        if self.candidate_ratio < 1:
            raise ValueError(f"candidate_ratio must be >= 1, got {self.candidate_ratio}")
        if self.pilot_ratio < 0:
            raise ValueError(f"pilot_ratio must be >= 0, got {self.pilot_ratio}")
        if self.cohort not in COHORT_RULES:
            raise ValueError(
                f"unknown cohort rule {self.cohort!r}; choose from {', '.join(COHORT_RULES)}"
            )
        if self.cohort_pilots < 1:
            raise ValueError(f"cohort_pilots must be >= 1, got {self.cohort_pilots}")
        if len(set(self.configurations)) != len(self.configurations):
            raise ValueError("a configuration is listed twice")

    @property
    def per_family(self) -> int:
        """Cohort episodes per family (the cohort is rounded up to a multiple of families)."""
        return math.ceil(self.episodes / len(self.families))

    @property
    def cohort_size(self) -> int:
        return self.per_family * len(self.families)

    @property
    def candidates_per_family(self) -> int:
        return max(self.per_family, int(round(self.per_family * self.candidate_ratio)))

    @property
    def pilot_size(self) -> int:
        """Pilot episodes: about pilot_ratio x the cohort, in whole batches (and whole rounds
        of the families), so the one-way run adds no batch shape of its own."""
        if self.pilot_ratio == 0:
            return 0
        step = math.lcm(len(self.families), self.batch_size)
        return max(1, round(self.cohort_size * self.pilot_ratio / step)) * step

    @property
    def batch_size(self) -> int:
        return min(self.batch_episodes, self.cohort_size)

    def sweep_names(self) -> list[str]:
        """`base@p/b/d` names of the sweep rows (thresholds clipped to [0, 1])."""
        names = []
        for off in self.sweep_offsets:
            p, b, d = (min(1.0, max(0.0, round(t + off, 4))) for t in PAPER_THRESHOLDS)
            names.append(f"{self.sweep_base}@{p:g}/{b:g}/{d:g}")
        return list(dict.fromkeys(names))

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(
            cohort_size=self.cohort_size,
            per_family=self.per_family,
            candidates_per_family=self.candidates_per_family,
            pilot_size=self.pilot_size,
            batch_size=self.batch_size,
            sweep=self.sweep_names(),
        )
        return d


def small(config: StudyConfig | None = None) -> StudyConfig:
    """The `--small` variant: the same study at CPU size (one cohort episode per family, one
    sweep point, fewer bootstrap resamples). On 2 CPU cores the online rows' Return dominates
    (registrations on every decision), so its size is set by them."""
    c = config or StudyConfig()
    n = len(c.families)
    return replace(c, episodes=n, batch_episodes=n, sweep_offsets=(-0.3,), bootstrap=500)


@dataclass(frozen=True)
class Resolved:
    """The plan's names resolved: available configurations in order, and the names this build
    does not define with the reason (`unavailable`)."""

    table: list[Configuration]  # Table I rows that exist, in plan order
    sweep: list[Configuration]  # threshold-sweep rows that exist
    unavailable: dict[str, str]  # name -> why (e.g. "unknown configuration ...")

    @property
    def run(self) -> list[Configuration]:
        """Every configuration of the batched run (table rows, then sweep rows)."""
        return self.table + self.sweep

    def names(self) -> list[str]:
        return [c.name for c in self.run]


def resolve_one(name: str) -> Configuration | str:
    """The configuration of `name`, or the reason it is not available in this build."""
    try:
        return resolve([name])[0]
    except ValueError as err:
        return str(err).splitlines()[0]


def resolve_plan(config: StudyConfig) -> Resolved:
    """Resolve the plan's Table I and sweep names (no name is dropped: see `unavailable`)."""
    table, sweep, missing = [], [], {}
    for name in config.configurations:
        got = resolve_one(name)
        if isinstance(got, str):
            missing[name] = got
        else:
            table.append(got)
    if config.sweep_offsets:
        for name in config.sweep_names():
            got = resolve_one(name)
            if isinstance(got, str):
                missing[name] = got
            else:
                sweep.append(got)
    oneway = resolve_one(config.oneway_configuration)
    if isinstance(oneway, str):
        raise ValueError(f"the one-way configuration is not available: {oneway}")
    if not table:
        raise ValueError("none of the study's configurations is available in this build")
    return Resolved(table, sweep, missing)
