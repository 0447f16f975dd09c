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

OURS_RULES = (
    # tracker (rtnav.tracking.tracker_config.TrackerRules)
    "near_seeds", "confidence_floor", "trend_cap", "passed_votes", "strict_votes",
    "closure_far_bearing", "failopen_jumps",
    # verifier (rtnav.interfaces.verifier; rtnav.interfaces.decision.VERIFIER_RULES)
    "support_accepts", "defer_scan", "veto_defers", "drive_route",
)  # fmt: skip
"""The project's own rules a row may switch on, each a departure from the paper's text
(docs/method.md, "Departures from the paper"); a row with none of them on follows the paper."""

PRESETS: dict[str, frozenset[str]] = {"paper": frozenset(), "ours": frozenset(OURS_RULES)}
"""Rule presets: `NAME:rules=paper|ours` (and `rules` in the settings file) switch every rule
of OURS_RULES off or on at once; single rules stay overridable (`online:trend_cap=on`)."""

__all__ = [
    "BUILTIN", "ESTIMATE_NONE", "ESTIMATE_ONLINE", "ESTIMATE_ORACLE", "GATE_JOINT", "GATE_NONE",
    "GATE_PER_COMPONENT", "OURS_RULES", "PAPER_RULE_ROWS", "PAPER_TABLE", "PRESETS",
    "Configuration", "apply_preset", "preset_of", "resolve", "row_arrays", "with_rules",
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
    # The project's own rules (OURS_RULES; all off: the paper's text). Tracker: 5 yaw seeds
    # near the prior instead of the 24-seed grid; a 0.7 floor on a good decision; the trend
    # votes only within 1 m of next; "passed" votes; a vote needs a localised, unambiguous
    # frame with next measured; the closure bearing checked only when next is far; refused
    # jumps count towards the fail-open. Verifier: home support accepts a low-confidence STOP;
    # the defer action is a 45-degree scan turn; a guard-refused veto defers (paper: the STOP
    # stands); veto drives follow the route, not the straight line home.
    near_seeds: bool = False
    confidence_floor: bool = False
    trend_cap: bool = False
    passed_votes: bool = False
    strict_votes: bool = False
    closure_far_bearing: bool = False
    failopen_jumps: bool = False
    support_accepts: bool = False
    defer_scan: bool = False
    veto_defers: bool = False
    drive_route: bool = False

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

    @property
    def ours_rules(self) -> tuple[str, ...]:
        """The project's rules this row switches on (empty: the paper's rules)."""
        return tuple(r for r in OURS_RULES if getattr(self, r))


def with_rules(base: Configuration, rules: str) -> Configuration:
    """base with every rule of OURS_RULES as the preset `rules` sets it ("paper": all off,
    "ours": all on); an unknown preset is a one-line ValueError naming the valid ones."""
    if rules not in PRESETS:
        raise ValueError(f"unknown rules preset {rules!r}; choose from {', '.join(PRESETS)}")
    return replace(base, **{r: r in PRESETS[rules] for r in OURS_RULES})


def preset_of(c: Configuration) -> str:
    """ "paper", "ours", or "mixed" (some of the project's rules on)."""
    on = set(c.ours_rules)
    return next((k for k, v in PRESETS.items() if on == v), "mixed")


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
        # The project's online system: the paper's online row under the project's own rules
        # (OURS_RULES), each of which is a departure (docs/method.md).
        with_rules(
            Configuration(
                "online_ours",
                estimate=ESTIMATE_ONLINE,
                hint=True,
                arbiter=True,
                verifier=True,
                stuck_recovery=True,
            ),
            "ours",
        ),
        with_rules(
            Configuration(
                "online_belief",
                estimate=ESTIMATE_ONLINE,
                hint=True,
                arbiter=True,
                verifier=True,
                belief=True,
                turn_margin_deg=2.0,
            ),
            "ours",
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
"""The paper's configurations (Table I) under the paper's rules, the no-gate ablation, and the
project's rows under its own rules (OURS_RULES): `online_ours` (the online system) and
`online_belief` (the online system with the temporal route belief as its estimate and gate,
rtnav.tracking.belief_tracker, and without the stuck recovery)."""

PAPER_TABLE = (
    "language_only",
    "oracle_hint",
    "oracle_hint_action",
    "full_oracle",
    "online",
    "geometry_only",
)

PAPER_RULE_ROWS = PAPER_TABLE + ("no_gate",)
"""Built-in rows whose rules follow the run's preset (`EvalSettings.rules`, `apply_preset`);
the project's rows (online_ours, online_belief) keep their own."""


def apply_preset(names: tuple[str, ...] | list[str], rules: str) -> tuple[str, ...]:
    """Row names under a run-wide preset: each name of a PAPER_RULE_ROWS row without its own
    `rules=` override gets `:rules=<preset>` appended, so the row's name says what ran; the
    preset "paper" changes nothing. Idempotent; an unknown preset is a one-line ValueError."""
    if rules not in PRESETS:
        raise ValueError(f"unknown rules preset {rules!r}; choose from {', '.join(PRESETS)}")
    if rules == "paper":
        return tuple(names)
    out = []
    for name in names:
        head, *items = name.split(":")
        own = any(i.partition("=")[0].strip() == "rules" for i in items)
        base = head.partition("@")[0]
        out.append(f"{name}:rules={rules}" if base in PAPER_RULE_ROWS and not own else name)
    return tuple(out)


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
    row = base
    for item in items:
        key, eq, value = item.partition("=")
        key = key.strip()
        if eq and key == "rules":
            try:
                row = with_rules(row, value.strip().lower())
            except ValueError as err:
                raise ValueError(f"configuration {name!r}: {err}") from None
            continue
        if not eq or key not in kinds:
            raise ValueError(
                f"configuration {name!r}: {item!r} is not key=value with key rules or one of "
                f"{', '.join(kinds)}"
            )
        row = replace(row, **{key: _field_value(name, key, value, kinds[key])})
    return replace(row, name=name)


def _one(name: str) -> Configuration:
    """A built-in name, base@p/b/d: the base with guard thresholds (r_pose, r_bearing,
    r_distance), as `with_thresholds` names its copies, and either followed by `:key=value`
    field overrides, applied left to right (`online_belief:stuck_recovery=off`;
    `online:rules=ours:trend_cap=off`: a preset, then one rule back to the paper's)."""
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
    overrides, `full_oracle:stuck_recovery=on` or `online:rules=ours`, so an ablation is a
    row too.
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
        "streak_anchor", "stuck_commanded", "defer_accepts", *OURS_RULES,
    )  # fmt: skip
    out = {f: np.array([getattr(configs[i], f) for i in index]) for f in fields}
    out["reloc_confidence"] = np.array([configs[i].reloc_confidence for i in index], np.float32)
    out["turn_margin_deg"] = np.array([configs[i].turn_margin_deg for i in index], np.float32)
    out["thresholds"] = np.array(
        [[configs[i].r_pose, configs[i].r_bearing, configs[i].r_distance] for i in index],
        np.float32,
    ).reshape(len(index), 3)
    return out
