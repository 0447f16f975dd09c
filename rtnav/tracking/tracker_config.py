"""Settings of the online route-state tracker (docs/method.md, "Registration and route state")
and its per-row rule switches (`TrackerRules`).

Values marked "ours" are not in the paper; each says why it exists. A value that belongs to
one of the project's own rules (the 5 near-prior seeds, the 0.7 confidence floor, the trend
cap) is read only by rows whose configuration switches that rule on
(rtnav.evaluation.configurations, the `ours` preset); the paper's rows follow the paper's text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels.icp import DEFAULT_ICP
from rtnav.kernels.icp_config import ICPConfig
from rtnav.tracking.belief_config import BeliefConfig


@dataclass(frozen=True)
class TrackerConfig:
    """Online route-state tracking over the reversed anchor sequence."""

    icp: ICPConfig = field(default_factory=lambda: DEFAULT_ICP)
    """Registration settings (16 iterations, 0.45 m, basins, multimodality)."""

    # Seeds and candidates.
    tracking_yaw_seeds: int = 24
    """Paper: yaw seeds of every tracking registration, evenly spaced over the full turn
    (24: offsets -180..165 deg every 15 deg). Our reading: the grid is centred on the prior's
    yaw and keeps the prior's translation (the paper gives yaws, not positions)."""
    tracking_yaw_offsets_deg: tuple[float, ...] = (-15.0, -7.5, 0.0, 7.5, 15.0)
    """Ours (rows with the `near_seeds` rule): yaw offsets of the seeds around the prior while
    tracking; 5 near the prior keep every decision cheap, the full grid runs in recovery."""
    recovery_yaw_seeds: int = 24
    """Evenly spaced yaw seeds on recovery (-180..165 deg every 15 deg), plus the prior."""
    recovery_after: int = 3
    """Consecutive failed decisions that put a row into recovery (ours)."""
    good_confidence: float = 0.7
    """Ours (rows with the `confidence_floor` rule): a decision fails unless it localised with
    at least this confidence, so a run of weak but consistent fits starts recovery instead of
    locking onto a wrong local fit. Paper rows: a decision fails when it did not localise."""
    recovery_behind: int = 1
    """Recovery window: anchors current + recovery_behind ..."""
    recovery_ahead: int = 2
    """... down to current - recovery_ahead (reverse order), so C = 4 candidates."""
    recovery_place: bool = False
    """Ours (off: the paper's window alone): recovery also registers a second window of the
    same shape centred on the anchor whose Scan Context best matches the scan at any yaw, over
    every recorded anchor (place recognition, as the real-log relocalisation does), so a
    state that slid far from the robot can be found again; its anchors already in the first
    window are left out."""
    recovery_fraction: float = 0.25
    """Rows registered in recovery per decision: ceil(B x this), oldest attempt first (ours:
    bounds the wide registration's cost; waiting rows keep tracking meanwhile)."""

    jump_ratio: float = 1.25
    """In recovery another window anchor replaces current only if its quality is this much
    higher (ours: keeps near-ties in repeated structure from moving the state)."""

    # Candidate rejection.
    min_inliers: int = 12
    min_overlap: float = 0.12
    min_confidence: float = 0.15
    min_confidence_recovery: float = 0.35
    """The paper's stricter floor, applied to the wider, more aliasing-prone recovery search."""

    # Closure check between current and next.
    closure_translation: float = 0.75
    """m: next reprojected from current must agree within this ..."""
    closure_bearing_deg: float = 30.0
    """... and within this bearing (checked only when next is >= closure_translation away)."""
    rebuild_ratio: float = 1.5
    """Rebuild the weaker side when the other's quality (conf x sqrt(inliers)) is this much
    higher."""

    # Promotion votes.
    vote_quality_ratio: float = 0.85
    vote_near: float = 0.75
    trend_samples: int = 5
    """Distances to next kept for the approach trend (4 steps)."""
    trend_decreases: int = 3
    """Decreasing steps needed among them (our reading of "the last 3 of 4")."""
    trend_min_drop: float = 0.05
    """m, net decrease over the trend samples."""
    trend_max_distance: float = 1.0
    """m, ours (rows with the `trend_cap` rule): the trend clause votes only this close to
    next, so a steady approach from far away cannot promote early (the authors' lead-lock
    cascade). Paper rows: the trend votes at any distance."""
    votes_needed: int = 3
    votes_window: int = 5
    similar_votes_needed: int = 5
    similar_votes_window: int = 8
    """Self-similar anchors (registered multimodal, or weakly localizable geometry such as a
    bare corridor) need 5 passing votes of the last 8."""

    # Multi-frame consistency and ambiguity (ours: the paper gives no numbers).
    consistency_translation: float = 0.5
    """m: a localisation within this of the belief is consistent ..."""
    consistency_rotation_deg: float = 20.0
    """... and within this yaw; otherwise it must be confirmed by the next frames."""
    consistency_frames: int = 2
    """Agreeing frames that confirm an inconsistent localisation (or a relocalisation jump)."""
    ambiguous_factor: float = 0.5
    """Relocalisation confidence multiplier when the used registration is multimodal."""
    confidence_decay: float = 0.5
    """Per decision without a localisation, the confidence decays by this factor."""
    basin_scale_translation: float = 0.75
    basin_scale_rotation_deg: float = 45.0
    """Near-tie basins are ranked by dt / this + dyaw / that from the prior."""

    # Temporal feature windows (attempts).
    windows: tuple[int, ...] = (4, 8, 16, 32)

    belief: BeliefConfig = field(default_factory=BeliefConfig)
    """The temporal route belief of the belief tracker (rtnav.tracking.belief_tracker; ours). The
    paper's tracker does not read it."""

    def __post_init__(self) -> None:
        positive = (
            "closure_translation",
            "rebuild_ratio",
            "vote_near",
            "consistency_translation",
            "jump_ratio",
        )
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"TrackerConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.tracking_yaw_seeds < 1:
            raise ValueError(
                f"TrackerConfig.tracking_yaw_seeds must be >= 1, got {self.tracking_yaw_seeds}"
            )
        if len(self.tracking_yaw_offsets_deg) < 1:
            raise ValueError("TrackerConfig.tracking_yaw_offsets_deg must hold at least one offset")
        if self.recovery_yaw_seeds < 1:
            raise ValueError(
                f"TrackerConfig.recovery_yaw_seeds must be >= 1, got {self.recovery_yaw_seeds}"
            )
        if self.recovery_after < 1:
            raise ValueError(
                f"TrackerConfig.recovery_after must be >= 1, got {self.recovery_after}"
            )
        if self.recovery_behind < 0 or self.recovery_ahead < 1:
            raise ValueError(
                "TrackerConfig recovery window needs recovery_behind >= 0, recovery_ahead >= 1"
            )
        if not 0.0 < self.recovery_fraction <= 1.0:
            raise ValueError(
                f"TrackerConfig.recovery_fraction must be in (0, 1], got {self.recovery_fraction}"
            )
        if not 0 < self.votes_needed <= self.votes_window:
            raise ValueError("TrackerConfig needs 0 < votes_needed <= votes_window")
        if not 0 < self.similar_votes_needed <= self.similar_votes_window:
            raise ValueError("TrackerConfig needs 0 < similar_votes_needed <= similar_votes_window")
        if not 1 <= self.trend_decreases < self.trend_samples:
            raise ValueError("TrackerConfig needs 1 <= trend_decreases < trend_samples")
        if self.consistency_frames < 1:
            raise ValueError(
                f"TrackerConfig.consistency_frames must be >= 1, got {self.consistency_frames}"
            )
        if not self.windows or min(self.windows) < 2:
            raise ValueError(f"TrackerConfig.windows must be sizes >= 2, got {self.windows}")

    @property
    def recovery_window(self) -> int:
        """C of the recovery registration."""
        return self.recovery_behind + 1 + self.recovery_ahead

    @property
    def recovery_candidates(self) -> int:
        """Candidates of a recovery registration: the window, twice with `recovery_place`."""
        return self.recovery_window * (2 if self.recovery_place else 1)

    @property
    def vote_memory(self) -> int:
        """Votes kept per row."""
        return max(self.votes_window, self.similar_votes_window)

    @property
    def grid_offsets_deg(self) -> tuple[float, ...]:
        """The paper's tracking seeds as yaw offsets from the prior, degrees (-180 ... )."""
        n = self.tracking_yaw_seeds
        return tuple(-180.0 + 360.0 * i / n for i in range(n))

    def recovery_rows(self, batch: int) -> int:
        """Rows registered in recovery per decision for a batch of `batch` rows."""
        return min(batch, max(1, math.ceil(batch * self.recovery_fraction)))


DEFAULT_TRACKER = TrackerConfig()


@struct.dataclass
class TrackerRules:
    """Per-row switches of the project's own tracker rules, all [B] bool; False everywhere is
    the paper's text (docs/method.md, "Departures from the paper"). A row's values come from
    its configuration (rtnav.evaluation.configurations, `Configuration` rule fields).

    near_seeds: tracking registers `tracking_yaw_offsets_deg` near the prior instead of the
        `tracking_yaw_seeds` grid;
    confidence_floor: a decision fails unless it localised with >= `good_confidence`;
    trend_cap: the approach trend votes only within `trend_max_distance` of next;
    passed_votes: a vote also passes once the robot is beyond next along the route;
    strict_votes: a vote also needs a localised, unambiguous frame whose next anchor was
        measured, not rebuilt (paper: the closure did not fail and the quality rule holds);
    closure_far_bearing: the closure's bearing is checked only when next is at least
        `closure_translation` away (paper: always);
    failopen_jumps: refused relocalisation jumps count towards the guard's fail-open (paper:
        only refused promotions).
    """

    near_seeds: jax.Array
    confidence_floor: jax.Array
    trend_cap: jax.Array
    passed_votes: jax.Array
    strict_votes: jax.Array
    closure_far_bearing: jax.Array
    failopen_jumps: jax.Array

    @classmethod
    def uniform(cls, batch: int, ours: bool = False) -> TrackerRules:
        """Every row the paper's rules (ours=False) or every row the project's."""
        v = jnp.full((batch,), ours, bool)
        return cls(**{f: v for f in TRACKER_RULES})


TRACKER_RULES = (
    "near_seeds", "confidence_floor", "trend_cap", "passed_votes", "strict_votes",
    "closure_far_bearing", "failopen_jumps",
)  # fmt: skip
"""TrackerRules' fields, in order."""
