"""Evaluation configurations as data: each one a row of flags and thresholds.

A run evaluates any list of configurations side by side; every configuration's Return leg
starts from the same Outbound end state (the Outbound fork). A threshold sweep is more
configurations in the same run (`with_thresholds`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from rtnav.reliability.guard import (
    GATE_JOINT,
    GATE_NONE,
    GATE_PER_COMPONENT,
    PAPER_RELOC_CONFIDENCE,
    PAPER_THRESHOLDS,
)

ESTIMATE_NONE = 0  # no route memory in Return
ESTIMATE_ORACLE = 1  # anchor bearing/distance from simulator pose
ESTIMATE_ONLINE = 2  # 2-D ICP route tracking

__all__ = [
    "BUILTIN", "ESTIMATE_NONE", "ESTIMATE_ONLINE", "ESTIMATE_ORACLE", "GATE_JOINT", "GATE_NONE",
    "GATE_PER_COMPONENT", "PAPER_TABLE", "Configuration", "resolve", "row_arrays",
    "with_thresholds",
]  # fmt: skip


@dataclass(frozen=True)
class Configuration:
    """One evaluated configuration (docs/method.md, "Headline results" rows and ablations)."""

    name: str
    estimate: int = ESTIMATE_NONE
    hint: bool = False  # D1: structured route hint
    arbiter: bool = False  # D2: action arbitration
    verifier: bool = False  # D3: terminal verification
    stuck_recovery: bool = False  # Return-only fallback of the online system
    follower: bool = False  # geometry-only: the VLA is replaced in Return by the route follower
    gate: int = GATE_JOINT
    reloc_confidence: float = PAPER_RELOC_CONFIDENCE  # hint/arbiter authorised above this
    r_pose: float = PAPER_THRESHOLDS[0]  # reliability thresholds of the guard
    r_bearing: float = PAPER_THRESHOLDS[1]
    r_distance: float = PAPER_THRESHOLDS[2]
    belief: bool = False  # ours: the online estimate comes from the temporal route belief
    # Ours (paper: 0): the arbiter's dead band inside the forward class for turn proposals
    # (action_arbiter.ArbiterConfig.turn_margin_deg), degrees.
    turn_margin_deg: float = 0.0
    # Ablation (our reading of the paper: off): the verifier's anchor-close streak reads the
    # distance to the target anchor instead of the estimated home distance. The paper's
    # "distance" admits both; the home reading reproduces its full-Oracle row, the anchor
    # reading forces STOPs up to twice the radius from s0 (docs/method.md, "Interfaces";
    # benchmarks/results/paper_rules_ab_cpu.json).
    streak_anchor: bool = False
    # Ablation (paper's text: off): the stuck detector measures motion by commanded dead
    # reckoning, so a robot pushing into a wall "moves"; off: the body's measured motion.
    stuck_commanded: bool = False
    # Ablation (paper's text: off): after max_defers deferrals a weak STOP is accepted, the
    # original system's defect (DEFER acting as ACCEPT).
    defer_accepts: bool = False

    def __post_init__(self) -> None:
        if self.estimate not in (ESTIMATE_NONE, ESTIMATE_ORACLE, ESTIMATE_ONLINE):
            raise ValueError(f"configuration {self.name!r}: unknown estimate {self.estimate}")
        if self.gate not in (GATE_JOINT, GATE_NONE, GATE_PER_COMPONENT):
            raise ValueError(f"configuration {self.name!r}: unknown gate {self.gate}")
        if self.belief and self.estimate != ESTIMATE_ONLINE:
            raise ValueError(f"configuration {self.name!r}: the route belief is an online estimate")
        uses_memory = self.hint or self.arbiter or self.verifier or self.follower
        if uses_memory and self.estimate == ESTIMATE_NONE:
            raise ValueError(f"configuration {self.name!r}: its interfaces need an estimate")
        if not 0.0 <= self.turn_margin_deg <= 15.0:
            raise ValueError(
                f"configuration {self.name!r}: turn_margin_deg must be in [0, 15], got "
                f"{self.turn_margin_deg}"
            )
        for field in ("reloc_confidence", "r_pose", "r_bearing", "r_distance"):
            v = getattr(self, field)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"configuration {self.name!r}: {field} must be in [0, 1], got {v}")

    def to_dict(self) -> dict:
        return asdict(self)


BUILTIN: dict[str, Configuration] = {
    c.name: c
    for c in (
        Configuration("language_only"),
        Configuration("oracle_hint", estimate=ESTIMATE_ORACLE, hint=True),
        Configuration("oracle_hint_action", estimate=ESTIMATE_ORACLE, hint=True, arbiter=True),
        Configuration(
            "full_oracle", estimate=ESTIMATE_ORACLE, hint=True, arbiter=True, verifier=True
        ),
        Configuration(
            "online",
            estimate=ESTIMATE_ONLINE,
            hint=True,
            arbiter=True,
            verifier=True,
            stuck_recovery=True,
        ),
        # No stuck recovery (the paper's online row has it; full Oracle has not): with the
        # belief authorising nearly every Return decision, recovery fires where the VLA
        # dithers, not where the robot is lost, and its 180-degree turn and 0.8 m drive back
        # cost the Return budget (the A/B: benchmarks/results/belief_stuck_ab_cpu.json).
        Configuration(
            "online_belief",
            estimate=ESTIMATE_ONLINE,
            hint=True,
            arbiter=True,
            verifier=True,
            belief=True,
            turn_margin_deg=2.0,
        ),
        Configuration(
            "no_gate",
            estimate=ESTIMATE_ONLINE,
            hint=True,
            arbiter=True,
            verifier=True,
            stuck_recovery=True,
            gate=GATE_NONE,
        ),
        Configuration("geometry_only", estimate=ESTIMATE_ONLINE, verifier=True, follower=True),
    )
}
"""The paper's configurations (Table I), the no-gate ablation, and `online_belief` (ours: the
online system with the temporal route belief as its estimate and gate,
rtnav.tracking.belief_tracker, and without the stuck recovery)."""

PAPER_TABLE = (
    "language_only",
    "oracle_hint",
    "oracle_hint_action",
    "full_oracle",
    "online",
    "geometry_only",
)


_ESTIMATES = {"none": ESTIMATE_NONE, "oracle": ESTIMATE_ORACLE, "online": ESTIMATE_ONLINE}
_GATES = {"joint": GATE_JOINT, "none": GATE_NONE, "per_component": GATE_PER_COMPONENT}
_TRUE, _FALSE = ("true", "on", "yes", "1"), ("false", "off", "no", "0")


def _field_value(name: str, key: str, text: str, kind: type):
    """One `key=value` of an override, parsed to the field's type (one-line ValueError)."""
    t = text.strip().lower()
    if key in ("estimate", "gate"):
        table = _ESTIMATES if key == "estimate" else _GATES
        if t in table:
            return table[t]
        raise ValueError(f"configuration {name!r}: {key} must be one of {', '.join(table)}")
    if kind is bool:
        if t in _TRUE or t in _FALSE:
            return t in _TRUE
        raise ValueError(f"configuration {name!r}: {key} must be true or false, got {text!r}")
    try:
        return float(t)
    except ValueError:
        raise ValueError(f"configuration {name!r}: {key} must be a number, got {text!r}") from None


def _overrides(name: str, base: Configuration, items: list[str]) -> Configuration:
    """base with `key=value` field overrides (a one-off ablation row), named `name`."""
    kinds = {f: type(v) for f, v in asdict(base).items() if f != "name"}
    changes: dict = {}
    for item in items:
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or key not in kinds:
            raise ValueError(
                f"configuration {name!r}: {item!r} is not key=value with key one of "
                f"{', '.join(kinds)}"
            )
        changes[key] = _field_value(name, key, value, kinds[key])
    return replace(base, name=name, **changes)


def _one(name: str) -> Configuration:
    """A built-in name, base@p/b/d: the base with guard thresholds (r_pose, r_bearing,
    r_distance), as `with_thresholds` names its copies, and either followed by `:key=value`
    field overrides (`online_belief:stuck_recovery=off:turn_margin_deg=0`)."""
    head, *items = name.split(":")
    base, sep, thr = head.partition("@")
    if base not in BUILTIN:
        raise ValueError(f"unknown configuration {base!r}; choose from {', '.join(BUILTIN)}")
    if not sep:
        row = BUILTIN[base]
    else:
        try:
            p, b, d = (float(v) for v in thr.split("/"))
        except ValueError:
            raise ValueError(
                f"configuration {name!r}: thresholds must be @r_pose/r_bearing/r_distance, "
                "e.g. online@0.7/0.68/0.74"
            ) from None
        row = with_thresholds(BUILTIN[base], [(p, b, d)])[0]
    return _overrides(name, row, items) if items else row


def resolve(names: str | list[str]) -> list[Configuration]:
    """'a,b,c' or [a, b, c] -> configurations; unknown names raise a one-line ValueError.

    A name may carry guard thresholds, `online@0.8/0.6/0.74`, so a closed-loop threshold
    sweep is a list of names in one run (every row returns from the same Outbound), and field
    overrides, `full_oracle:stuck_recovery=on`, so an ablation is a row too.
    """
    items = [n.strip() for n in names.split(",")] if isinstance(names, str) else list(names)
    items = [n for n in items if n]
    if not items:
        raise ValueError("no configuration named")
    out = [_one(n) for n in items]
    if len({c.name for c in out}) != len(out):
        raise ValueError(f"configuration named twice in {','.join(items)}")
    return out


def with_thresholds(base: Configuration, grid: list[tuple[float, float, float]]) -> list:
    """Copies of base, one per (r_pose, r_bearing, r_distance), named base@p/b/d."""
    return [
        replace(base, name=f"{base.name}@{p:g}/{b:g}/{d:g}", r_pose=p, r_bearing=b, r_distance=d)
        for p, b, d in grid
    ]


def row_arrays(configs: list[Configuration], index: np.ndarray) -> dict[str, np.ndarray]:
    """Per-row flag and threshold arrays for rows whose configuration is configs[index[i]]."""
    fields = (
        "estimate", "hint", "arbiter", "verifier", "stuck_recovery", "follower", "gate", "belief",
        "streak_anchor", "stuck_commanded", "defer_accepts",
    )  # fmt: skip
    out = {f: np.array([getattr(configs[i], f) for i in index]) for f in fields}
    out["reloc_confidence"] = np.array([configs[i].reloc_confidence for i in index], np.float32)
    out["turn_margin_deg"] = np.array([configs[i].turn_margin_deg for i in index], np.float32)
    out["thresholds"] = np.array(
        [[configs[i].r_pose, configs[i].r_bearing, configs[i].r_distance] for i in index],
        np.float32,
    ).reshape(len(index), 3)
    return out
