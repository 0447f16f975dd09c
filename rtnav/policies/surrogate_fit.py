"""Calibration of the behavioural surrogate to measured rates: a derivative-free search.

The caller supplies `evaluate(params) -> {rate name: measured value}` (a seeded closed-loop
run; the same params must give the same rates) and targets for some of those names. `fit`
searches a few *knobs*, each one scalar mapped onto SurrogateParams, by a grid over the knobs'
ranges followed by coordinate refinement with a shrinking step, all deterministic.

Default knobs, and why these: the paper's language-only figures are three rates, and two of
them pin two directions of the parameter space.
- `error_scale` multiplies every error process together (drift rate, the four hazards, the
  missed-stop chance) while keeping the hand-chosen mix of failures, which the paper documents
  only qualitatively. It sets the one-way success rate (standalone ~40%).
- `return_difficulty` scales the errors on Return legs only. Given the one-way level it sets
  Return | Outbound (~22%).
`route_difficulty_spread` may be added as a third knob when `evaluate` measures Outbound on a
cohort selected for Outbound reliability (~85-95%): the spread of per-route difficulty decides
how much such a selection raises Outbound above the unselected one-way rate.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rtnav.policies.surrogate_params import PARAM_BOUNDS, SurrogateParams

ERROR_SCALE = "error_scale"
SCALED_BY_ERROR_SCALE = (
    "drift_rate",
    "deviation_hazard",
    "oscillation_hazard",
    "stagnation_hazard",
    "premature_stop_hazard",
    "missed_stop_prob",
)


@dataclass(frozen=True)
class Knob:
    """One searched scalar: `name` is a SurrogateParams field or "error_scale" (a multiplier
    on SCALED_BY_ERROR_SCALE relative to the initial params). Searched in [low, high], on a
    log axis when `log`."""

    name: str
    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        if self.name != ERROR_SCALE and self.name not in SurrogateParams.names():
            raise ValueError(f"unknown knob {self.name!r}")
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise ValueError(
                f"knob {self.name!r} needs finite low < high, got {self.low}, {self.high}"
            )
        if self.log and self.low <= 0:
            raise ValueError(f"log knob {self.name!r} needs low > 0, got {self.low}")

    def to_unit(self, value: float) -> float:
        if self.log:
            return math.log(value / self.low) / math.log(self.high / self.low)
        return (value - self.low) / (self.high - self.low)

    def from_unit(self, u: float) -> float:
        u = min(max(u, 0.0), 1.0)
        if self.log:
            return self.low * (self.high / self.low) ** u
        return self.low + u * (self.high - self.low)


DEFAULT_KNOBS: tuple[Knob, ...] = (
    Knob(ERROR_SCALE, 0.25, 4.0, log=True),
    Knob("return_difficulty", 1.0, 6.0),
)

Target = float | tuple[float, float]
"""A rate to match exactly (float) or a band (low, high) whose inside costs nothing."""


def apply_knobs(
    initial: SurrogateParams, knobs: Sequence[Knob], values: Sequence[float]
) -> SurrogateParams:
    """initial with each knob set to its value (bounded fields clipped to their range)."""
    out = initial.to_dict()
    for knob, v in zip(knobs, values, strict=True):
        if knob.name == ERROR_SCALE:
            for name in SCALED_BY_ERROR_SCALE:
                out[name] = getattr(initial, name) * v
        else:
            out[knob.name] = v
    for name, (lo, hi) in PARAM_BOUNDS.items():
        out[name] = min(max(out[name], lo), hi)
    return SurrogateParams.from_dict(out)


def target_loss(measured: Mapping[str, float], targets: Mapping[str, Target]) -> float:
    """Sum of squared misses over targets (a band misses by its distance to the nearer end)."""
    loss = 0.0
    for name, target in targets.items():
        if name not in measured:
            raise ValueError(f"evaluate() returned no rate {name!r}")
        m = float(measured[name])
        if not math.isfinite(m):
            raise ValueError(f"evaluate() returned a non-finite rate {name!r}: {m}")
        lo, hi = (target, target) if isinstance(target, int | float) else target
        loss += (max(lo - m, 0.0) + max(m - hi, 0.0)) ** 2
    return loss


def _check_targets(targets: Mapping[str, Target]) -> None:
    if not targets:
        raise ValueError("fit needs at least one target")
    for name, t in targets.items():
        if isinstance(t, int | float):
            ok = math.isfinite(t)
        else:
            ok = len(t) == 2 and all(math.isfinite(x) for x in t) and t[0] <= t[1]
        if not ok:
            raise ValueError(f"target {name!r} must be a number or a (low, high) band, got {t!r}")


def fit(
    evaluate: Callable[[SurrogateParams], Mapping[str, float]],
    initial: SurrogateParams,
    targets: Mapping[str, Target],
    budget: int,
    knobs: Sequence[Knob] = DEFAULT_KNOBS,
) -> tuple[SurrogateParams, dict[str, Any]]:
    """Search knobs to bring evaluate(params) to targets within `budget` evaluations.

    Stage 1: a grid of n values per knob (n = largest with n**k <= budget // 2, at least 2,
    evenly spaced in each knob's unit range); stage 2: from the best point, try +-step on
    each knob in turn, keep any improvement, halve the step after a pass without one, until
    the budget is spent or the step is below 1e-3 of the range. Repeated points are not
    re-evaluated. Returns (best params, report) where the report lists every evaluation.
    """
    if not isinstance(budget, int) or budget < 1:
        raise ValueError(f"budget must be a positive int, got {budget!r}")
    knobs = tuple(knobs)
    if not knobs:
        raise ValueError("fit needs at least one knob")
    if len({k.name for k in knobs}) != len(knobs):
        raise ValueError("fit knobs must have distinct names")
    _check_targets(targets)

    evaluations: list[dict[str, Any]] = []
    seen: dict[tuple[float, ...], float] = {}
    entry_of: dict[tuple[float, ...], dict[str, Any]] = {}

    def run(unit: tuple[float, ...]) -> float:
        unit = tuple(round(min(max(u, 0.0), 1.0), 9) for u in unit)
        if unit in seen:
            return seen[unit]
        values = [k.from_unit(u) for k, u in zip(knobs, unit, strict=True)]
        params = apply_knobs(initial, knobs, values)
        measured = {k: float(v) for k, v in evaluate(params).items()}
        loss = target_loss(measured, targets)
        seen[unit] = loss
        entry_of[unit] = {
            "knobs": {k.name: v for k, v in zip(knobs, values, strict=True)},
            "measured": measured,
            "loss": loss,
            "params": params.to_dict(),
        }
        evaluations.append(entry_of[unit])
        return loss

    k = len(knobs)
    n = 2
    while (n + 1) ** k <= budget // 2:
        n += 1
    if n**k > budget:  # too small a budget for a grid: start from the initial params' spot
        start = tuple(_initial_unit(knob, initial) for knob in knobs)
        grid = [start]
    else:
        axis = np.linspace(0.0, 1.0, n)
        grid = [
            tuple(float(x) for x in pt)
            for pt in np.stack(np.meshgrid(*[axis] * k, indexing="ij"), -1).reshape(-1, k)
        ]
    for point in grid:
        run(point)
    best = min(seen, key=lambda u: (seen[u], u))

    step = 0.5 / (n - 1) if len(grid) > 1 else 0.25
    while len(evaluations) < budget and step >= 1e-3:
        improved = False
        for i in range(k):
            for sign in (1.0, -1.0):
                if len(evaluations) >= budget:
                    break
                trial = list(best)
                trial[i] = min(max(trial[i] + sign * step, 0.0), 1.0)
                trial = tuple(round(u, 9) for u in trial)
                if trial == best:
                    continue
                if run(trial) < seen[best]:
                    best, improved = trial, True
        if not improved:
            step /= 2.0

    values = [kn.from_unit(u) for kn, u in zip(knobs, best, strict=True)]
    params = apply_knobs(initial, knobs, values)
    report = {
        "method": "grid then coordinate refinement (deterministic)",
        "knobs": [{"name": kn.name, "low": kn.low, "high": kn.high, "log": kn.log} for kn in knobs],
        "targets": {
            name: t if isinstance(t, int | float) else list(t) for name, t in targets.items()
        },
        "budget": budget,
        "evaluations": evaluations,
        "best": {k: entry_of[best][k] for k in ("knobs", "measured", "loss")},
    }
    return params, report


def _initial_unit(knob: Knob, initial: SurrogateParams) -> float:
    value = 1.0 if knob.name == ERROR_SCALE else getattr(initial, knob.name)
    value = min(max(value, knob.low), knob.high)
    return knob.to_unit(value)


__all__ = ["DEFAULT_KNOBS", "ERROR_SCALE", "Knob", "apply_knobs", "fit", "target_loss"]
