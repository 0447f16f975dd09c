"""The Return interfaces around the policy, each a pure batched function that leaves a reason
code, and the decision step that chains them.

  hint            D1: the structured route hint (the paper's template)
  arbiter         D2: action arbitration (a STOP is never overridden into motion)
  verifier        D3: terminal verification of STOP requests
  stuck_recovery  the online system's Return-only fallback
  follower        the geometry-only baseline's reverse-polyline follower
  decision        one Return decision for every row: gate, hint, policy, follow, arbitrate,
                  recover, verify
"""

from rtnav._exports import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "hint": (
            "DEFAULT_HINT",
            "HintConfig",
            "HintFields",
            "format_hint",
            "format_hints",
            "hint_fields",
        ),
        "arbiter": ("DEFAULT_ARBITER", "ArbiterConfig", "ArbiterDecision", "arbitrate"),
        "verifier": (
            "DEFAULT_VERIFIER",
            "VerifierConfig",
            "VerifierDecision",
            "VerifierState",
            "verify",
        ),
        "stuck_recovery": (
            "DEFAULT_STUCK",
            "StuckConfig",
            "StuckDecision",
            "StuckState",
            "recover",
        ),
        "follower": (
            "DEFAULT_FOLLOWER",
            "FollowerConfig",
            "FollowerDecision",
            "FollowerState",
            "follow",
        ),
        "decision": ("InterfaceStates", "Outcome", "RowConfig", "after_policy", "init_interfaces"),
    },
)
