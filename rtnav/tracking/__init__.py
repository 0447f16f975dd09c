"""Route-state tracking over the reversed anchors, one call per Return decision, behind one
protocol (`Tracker`): the paper's tracker and the route belief (ours), plus the oracle estimate.

  tracker            the Tracker protocol both trackers follow, and the scan checks they share
  paper_tracker      the paper's online tracker: current/next anchor, multi-seed ICP, closure,
                     promotion votes, consistency, bounded recovery
  tracker_config     its settings (registration, seeds, windows, recovery)
  tracker_state      per-row tracker state;  candidates, rules: candidate anchors and the
                     per-decision rules on them;  tracker_features, feature_windows: features
  belief, belief_config, belief_readout, belief_features, belief_tracker, progress,
  edge_refinement    the temporal route belief (ours) and its read-outs
  oracle             the Oracle rows' estimate from the simulator's pose (the target rule)
  estimate           RouteEstimate: what the Return interfaces consume
"""

from rtnav._exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "tracker": ("Tracker", "check_scan"),
        "paper_tracker": ("init_tracker",),
        "tracker_config": ("DEFAULT_TRACKER", "TrackerConfig"),
        "tracker_state": ("TrackerState",),
        "belief_config": ("BELIEF_COLUMNS", "BeliefConfig", "DEFAULT_BELIEF"),
        "estimate": ("RouteEstimate", "TrackOutcome"),
        "oracle": ("DEFAULT_ORACLE_TARGET", "OracleTargetConfig", "oracle_estimate"),
        "tracker_features": ("FEATURE_SCHEMA_VERSION", "decision_names", "decision_schema"),
        "edge_refinement": ("measure_edges",),
    },
)
