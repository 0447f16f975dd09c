"""Paper defaults of the online route-state tracker (docs/method.md, "Registration and route
state").

Values marked "ours" are not in the paper; each says why it exists.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from rtnav.kernels.icp import DEFAULT_ICP
from rtnav.kernels.icp_config import ICPConfig
from rtnav.tracking.belief_config import BeliefConfig


@dataclass(frozen=True)
class TrackerConfig:
    """Online route-state tracking over the reversed anchor sequence."""

    icp: ICPConfig = field(default_factory=lambda: DEFAULT_ICP)
    """Registration settings (16 iterations, 0.45 m, basins, multimodality)."""

    # Seeds and candidates.
    tracking_yaw_offsets_deg: tuple[float, ...] = (-15.0, -7.5, 0.0, 7.5, 15.0)
    """Yaw offsets of the seeds around the prior while tracking (ours: the paper's code ran
    all 24 seeds every decision; 5 near the prior keep tracking cheap)."""
    recovery_yaw_seeds: int = 24
    """Evenly spaced yaw seeds on recovery (-180..165 deg every 15 deg), plus the prior."""
    recovery_after: int = 3
    """Consecutive failed decisions that put a row into recovery (ours)."""
    good_confidence: float = 0.7
    """A decision fails unless it localised with at least this confidence (ours): weak but
    consistent fits still correct the belief, yet a run of them starts recovery instead of
    locking onto a wrong local fit."""
    recovery_behind: int = 1
    """Recovery window: anchors current + recovery_behind ..."""
    recovery_ahead: int = 2
    """... down to current - recovery_ahead (reverse order), so C = 4 candidates."""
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
    """m (ours): the trend clause votes only this close to next, so a steady approach from far
    away cannot promote early (the authors' lead-lock cascade). math.inf: the paper's rule."""
    vote_when_passed: bool = True
    """Ours: a vote also passes once the robot is beyond next along the route, so a state
    that lagged (e.g. ambiguous frames near next) catches up instead of locking."""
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
    def vote_memory(self) -> int:
        """Votes kept per row."""
        return max(self.votes_window, self.similar_votes_window)

    def recovery_rows(self, batch: int) -> int:
        """Rows registered in recovery per decision for a batch of `batch` rows."""
        return min(batch, max(1, math.ceil(batch * self.recovery_fraction)))


DEFAULT_TRACKER = TrackerConfig()
