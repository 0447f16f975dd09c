"""Reliability of the route state and the guard that authorises the interfaces with it.

guard                the ReliabilityModel interface, the heuristic stand-in, the joint guard
                     (the paper's thresholds) with its no-gate and per-component modes
learned              the trained model at inference: feature schema, normaliser, MLP, Platt
boosted_trees        gradient-boosted trees stored as arrays, scored in JAX
checkpoint           reading reliability checkpoints, the bundled models
calibration_metrics  AUROC, Brier, ECE, reliability diagrams, Platt fits (NumPy)
"""

from rtnav._exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "guard": (
            "DEFAULT_GUARD",
            "GATE_JOINT",
            "GATE_NONE",
            "GATE_PER_COMPONENT",
            "PAPER_RELOC_CONFIDENCE",
            "PAPER_THRESHOLDS",
            "GuardConfig",
            "GuardDecision",
            "GuardState",
            "HeuristicReliability",
            "ReliabilityModel",
            "all_trusted",
            "belief_guard",
            "decide",
            "init_guard",
            "record_promotion",
        ),
        "learned": ("FeatureSchema", "LearnedReliability", "SchemaMismatch"),
        "boosted_trees": ("TreeEnsemble",),
        "checkpoint": (
            "CheckpointError",
            "load_default_reliability",
            "load_log_reliability",
            "load_reliability",
            "online_model",
        ),
        "calibration_metrics": ("auroc", "brier", "ece", "reliability_diagram"),
    },
)
