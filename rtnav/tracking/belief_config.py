"""Settings of the temporal route belief (rtnav.tracking.belief) and its tracker
(rtnav.tracking.belief_tracker). Nothing here is from the paper: its online tracker kept one route
state; every value below is ours and says why it exists."""

from __future__ import annotations

from dataclasses import dataclass

BELIEF_COLUMNS = (
    "belief_mode_mass", "belief_entropy", "belief_modes", "belief_agreement", "belief_gate",
    "belief_stale",
)  # fmt: skip
"""Columns of `RouteEstimate.belief` (and of the decision table): the mode's probability, the
normalised entropy, the number of modes, the mass within agreement_radius of the mode, the
belief gate (1 authorised, 0 not) and decisions since the mode was last registered."""


@dataclass(frozen=True)
class BeliefConfig:
    """Route-belief settings (a field of TrackerConfig, so `[tracker.belief]` in a TOML run file
    tunes them)."""

    # Motion model.
    motion_noise: float = 0.10
    """m per sqrt(m): std of the along-route position error added by one metre of travel."""
    progress_std_min: float = 0.05
    """m: the motion kernel's std at zero travel (keeps the Gaussian proper)."""
    cell_lead: float = 0.35
    """m: the cell of anchor k runs from this far before k to this far before k - 1, so the
    hypothesis "current = k, target = k - 1" matches the oracle's target rule (a target is
    reached within 0.35 m, route_oracle.OracleTargetConfig.reach)."""
    floor: float = 1e-3
    """Total mass mixed in uniformly over recorded anchors after every step (no hypothesis
    dies, so a wrong belief can recover)."""

    progress_on_arrival_edge: bool = True
    """A hypothesis before its anchor measures its progress along the edge arriving at the
    anchor (from k + 1), past it along the edge leaving it (towards k - 1); the robot is past
    where it lies on the leaving side of the corner's bisector. False: along the leaving edge
    throughout, which at a corner of angle a puts a robot still arriving d m before the
    anchor at -d cos(a) of progress: inside the anchor's cell (whose target is the next
    anchor) from 0.35 / cos(a) m before it, 0.5 m at 45 degrees, anywhere at 90. There the
    target moved on early and the robot, aimed across the corner at a wall, turned left and
    right in front of it until the Return budget ran out. The A/B on the same episodes:
    benchmarks/results/belief_corner_ab_cpu.json."""
    arrival_min_edge: float = 0.1
    """m: an arriving edge shorter than this (a stuck run's anchors, measured onto one
    place) has no direction of its own; the leaving edge's is used."""

    scan_odometry: bool = True
    """Measure the motion between decisions by registering the scan onto the previous
    decision's scan (seeded at the odometry increment, at no motion and at its rotation alone)
    and use it instead of the odometry increment when the fit is good: commanded dead
    reckoning keeps integrating while a robot pushes against a wall, which would walk the
    belief ahead of the robot (the paper's lead-lock)."""
    odometry_min_confidence: float = 0.6
    """Scan-odometry fit confidence (overlap x residual term, as the candidates') needed to
    replace the odometry increment."""

    refine_edges: bool = True
    """Measure the memory's edges from the anchors' own scans before the first decision and
    read the anchors through them (rtnav.tracking.edge_refinement): dead reckoning records an anchor
    per metre of odometry even where the Outbound robot stood against a wall, so runs of
    recorded edges are ~1 m long where the true ones are ~0. False: the recorded memory."""
    edge_min_confidence: float = 0.9
    """Fit confidence a measured edge needs to replace the recorded one (consecutive anchors
    overlap almost entirely: a correct fit reaches ~1; the few wrong ones seen stayed <= 0.88)."""
    edge_max_translation: float = 1.3
    """m: a measured edge may move the recorded one by at most this (a stuck run's correction
    is a whole anchor spacing, 1 m) ..."""
    edge_max_rotation_deg: float = 30.0
    """... and turn it by at most this."""

    # Candidate window and registration.
    window: int = 5
    """W, candidate anchors registered per decision (`window_top_mass`)."""
    window_ahead: int = 3
    """`window_around_mode`: of the W, anchors ahead of the mode (lower index, towards home)."""
    window_locality: float = 0.01
    """`window_top_mass` ranks anchors by log-mass minus this x their index distance from the
    mode: anchors of equal mass (the floor) are taken nearest the mode first, while any
    anchor holding real mass (a second mode) still wins over the floor."""
    window_includes_target: bool = False
    """The window always holds the predicted mode's target (mode - 1), in place of its
    lowest-ranked anchor: floor anchors with a little evidence can outrank the target, whose
    own registration the estimate reads (`target_from_own_registration`). Off by default: it
    lowered the bearing error's tail but not override correctness, and SR moved the wrong way
    (not significantly) on the seeds it was measured on."""
    yaw_offsets_deg: tuple[float, ...] = (-10.0, 0.0, 10.0)
    """Seeds per candidate while tracking: yaw offsets around the hypothesis' predicted pose
    (its offset is corrected by every accepted registration, so a narrow fan suffices)."""
    recovery_after: int = 3
    """Consecutive decisions without a good registration near the mode that put a row into
    recovery (every yaw seed on the window)."""
    recovery_fraction: float = 0.25
    """Rows registered with every yaw seed per decision: ceil(B x this), oldest attempt first."""
    good_confidence: float = 0.7
    """A registration near the mode ends a failure streak (and refreshes the gate) only with at
    least this confidence: in cluttered rooms wrong fits from a wrong prediction still reach
    ~0.5-0.6, so weaker consistent fits correct the offsets but a run of them starts
    recovery instead of locking onto a wrong local fit (the paper tracker's 0.7)."""
    consistency_translation: float = 0.5
    """m: a registration counts only within this of its hypothesis' predicted robot pose ..."""
    consistency_rotation_deg: float = 20.0
    """... and within this yaw (outside recovery; the paper tracker's bounds)."""

    # Measurement model.
    temperature: float = 1.0
    """Likelihood temperature at full reliability (log-likelihoods are divided by it)."""
    min_reliability: float = 0.1
    """Reliability clip in `temperature_from_reliability`: temperature <= temperature / this."""
    null_score: float = 0.5
    """Registration score of an anchor the robot is not at (a typical aliasing match):
    candidates scoring above it are evidence for, below against. In the procedural offices a
    wrong anchor registered from a wrong prediction still scores ~0.5-0.6 (the right one
    ~1), so a lower value would reward every registered window anchor over the anchors
    outside the window."""
    score_epsilon: float = 0.05
    """Added to scores in the log-likelihood so a rejected candidate is finite evidence."""
    inlier_scale: float = 40.0
    """Inliers at which a registration's score saturates."""

    # Reliability of the belief.
    mode_threshold: float = 0.1
    """A local maximum of the mass counts as a mode when it holds at least this much."""
    agreement_radius: int = 1
    """Anchors either side of the mode whose mass counts as agreeing with it."""
    gate_agreement: float = 0.8
    """`gate`: the mass within agreement_radius of the mode must reach this..."""
    gate_entropy: float = 0.5
    """... the normalised entropy must stay at or below this, and there must be one mode..."""
    gate_stale: int = 2
    """... and (belief tracker) an anchor within agreement_radius of the mode must have been
    registered with good confidence within this many decisions: the bearing comes from the
    mode's offset, which only dead reckoning moves in between."""
    override_needs_pose: bool = True
    """The arbiter's override also needs this decision's pose reliability over the row's pose
    threshold (`reliability.belief_guard`): the replacement action is read off the mode's
    continuous pose alone, and on a degenerate stretch the index can be certain while the
    offset is wrong (the model's r_pose says so). False: the belief's gate alone."""
    target_from_own_registration: bool = True
    """Read the bearing and distance to the target anchor (mode - 1) off the target's own
    hypothesis when this decision registered it: the robot is then placed against the
    target's own scan, where through the mode's offset it is placed against the mode's scan
    and the recorded (dead-reckoned) edge mode -> target, whose execution error at a turn
    between the two anchors puts 10-20 degree errors on the bearing at 0.5-1 m. Only where it
    places the robot within the consistency bounds of the mode's placement: a target
    hypothesis that slid along a corridor during a recovery stays consistent with its own
    fits, 1-2 m or 180 degrees from the truth. False: always the mode's offset."""
    target_by_projection: bool = True
    """The target is chosen by the Oracle rows' progress rule applied to the mode's robot
    (route_oracle.progress_target: the end of the nearest segment ahead of the mode, the next
    one once it is within reach or passed), never behind mode - 1. The belief's cells are
    along-route progress past each anchor; a robot that cut a corner or was pushed off the
    route sideways stays in the cell whose anchor it passed beside, so the plain mode - 1 would
    send it back to an anchor the Oracle counts as passed. False: mode - 1."""
    target_reach: float = 0.35
    """m: the read-out's progress rule counts the target reached this close (the Oracle rows'
    rule: route_oracle.OracleTargetConfig.reach, 0.35 m). Smaller would keep the estimate's position
    error from advancing the target before the robot is there (at a corner, an early advance
    aims the robot across it). 0.25 m changed no outcome where measured: with 0.75 m strides
    the robot seldom decides within 0.35 m of its target, so the target mostly moves on by
    being passed."""
    target_regress_after: int = 2
    """Hysteresis of the read-out's progress, as the Oracle rows' target never goes back: the
    target's search starts from the anchor the previous decision reached (`current`) unless the
    mode is ahead of it or this many anchors or more behind it (a real step back or a wrong
    advance the evidence has undone). Without it stuck recovery's 0.8 m drive back, and a mode
    alternating between two cells at a cell boundary, send the target back to an anchor
    already reached. The A/B on the same episodes:
    benchmarks/results/belief_hysteresis_ab_cpu.json. 0: the search starts from the mode."""
    target_skips_consistency: bool = True
    """For that read-out only, the target's registration counts without the consistency check
    when it is confident (>= good_confidence) and unimodal: the target hypothesis' prediction
    comes through the same dead-reckoned edge, so a bad edge makes its correct fit look
    inconsistent at every decision (episode 458 of the office benchmark: confidence 1.0, 0.5
    deg of yaw but 0.7-0.8 m of translation from the prediction, rejected for 30 decisions).
    The belief itself (masses, offsets) still takes only consistent registrations."""

    def __post_init__(self) -> None:
        positive = (
            "progress_std_min", "temperature", "min_reliability", "score_epsilon",
            "consistency_translation", "consistency_rotation_deg", "edge_max_translation",
            "edge_max_rotation_deg", "target_reach",
        )  # fmt: skip
        for name in positive + ("inlier_scale",):
            if not getattr(self, name) > 0:
                raise ValueError(f"BeliefConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("motion_noise", "cell_lead", "window_locality", "arrival_min_edge"):
            if getattr(self, name) < 0:
                raise ValueError(f"BeliefConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.floor < 1:
            raise ValueError(f"BeliefConfig.floor must be in [0, 1), got {self.floor}")
        if self.window < 1 or not 0 <= self.window_ahead < self.window:
            raise ValueError(
                f"BeliefConfig needs window >= 1 and 0 <= window_ahead < window, got "
                f"window={self.window}, window_ahead={self.window_ahead}"
            )
        if not 0 < self.min_reliability <= 1:
            raise ValueError(f"min_reliability must be in (0, 1], got {self.min_reliability}")
        if self.null_score < 0 or self.agreement_radius < 0:
            raise ValueError("BeliefConfig.null_score and agreement_radius must be >= 0")
        for name in (
            "mode_threshold", "gate_agreement", "gate_entropy", "good_confidence",
            "odometry_min_confidence", "edge_min_confidence",
        ):  # fmt: skip
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"BeliefConfig.{name} must be in [0, 1]")
        if len(self.yaw_offsets_deg) < 1:
            raise ValueError("BeliefConfig.yaw_offsets_deg must hold at least one offset")
        if self.target_regress_after < 0:
            raise ValueError(
                f"BeliefConfig.target_regress_after must be >= 0, got {self.target_regress_after}"
            )
        if self.recovery_after < 1 or self.gate_stale < 0:
            raise ValueError("BeliefConfig needs recovery_after >= 1 and gate_stale >= 0")
        if not 0.0 < self.recovery_fraction <= 1.0:
            raise ValueError(
                f"BeliefConfig.recovery_fraction must be in (0, 1], got {self.recovery_fraction}"
            )


DEFAULT_BELIEF = BeliefConfig()
