"""The behavioural surrogate's few interpretable parameters and their JSON record.

The defaults ship in `surrogate_params.json` beside this module. The file holds the values and
how they were obtained (`calibrated` false for hand-chosen values; a calibration writes its
targets, measured rates and search settings into `provenance`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

DEFAULT_PARAMS_PATH = Path(__file__).with_name("surrogate_params.json")

PARAM_BOUNDS: dict[str, tuple[float, float]] = {
    "drift_rate": (0.0, 2.0),
    "deviation_hazard": (0.0, 1.0),
    "deviation_deg": (0.0, 180.0),
    "oscillation_hazard": (0.0, 1.0),
    "stagnation_hazard": (0.0, 1.0),
    "premature_stop_hazard": (0.0, 1.0),
    "missed_stop_prob": (0.0, 1.0),
    "return_difficulty": (0.0, 100.0),
    "route_difficulty_spread": (0.0, 5.0),
    "hint_compliance": (0.0, 1.0),
}
"""SurrogateParams field -> (low, high) inclusive bounds."""


@dataclass(frozen=True)
class SurrogateParams:
    """Parameters of the behavioural surrogate VLA (hazards are per decision).

    Every hazard and the drift rate are scaled per row by the leg's difficulty: x (1 + leg_step
    / horizon_decisions), x return_difficulty on Return legs, x the route's own factor
    exp(route_difficulty_spread * z_route) (then clipped to the config's max_hazard).
    """

    drift_rate: float = 0.08
    """rad / sqrt(m): heading random walk of the pose belief per metre travelled."""
    deviation_hazard: float = 0.01
    """Chance per decision that a sustained directional deviation stretch starts."""
    deviation_deg: float = 35.0
    """Bearing bias (degrees) held for the whole of a deviation stretch."""
    oscillation_hazard: float = 0.008
    """Chance per decision that an oscillation episode (alternating opposing turns) starts."""
    stagnation_hazard: float = 0.004
    """Chance per decision that a stagnation episode (small turns in place) starts."""
    premature_stop_hazard: float = 0.002
    """Chance per decision of a STOP wherever the robot is."""
    missed_stop_prob: float = 0.08
    """Chance per leg that the surrogate walks past its believed goal before stopping."""
    return_difficulty: float = 2.0
    """Multiplier on hazards, drift and missed-stop chance during Return legs."""
    route_difficulty_spread: float = 0.6
    """Log-normal spread of the per-route difficulty factor (0: every route alike)."""
    hint_compliance: float = 0.3
    """Chance per decision with a route hint shown that the surrogate acts on the hint."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            lo, hi = PARAM_BOUNDS[f.name]
            if not isinstance(v, int | float) or not math.isfinite(v) or not lo <= v <= hi:
                raise ValueError(f"SurrogateParams.{f.name} must be in [{lo}, {hi}], got {v!r}")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SurrogateParams:
        """Exact field set required: an unknown or missing name is a ValueError."""
        unknown = sorted(set(values) - set(cls.names()))
        if unknown:
            raise ValueError(f"unknown surrogate parameter {unknown[0]!r}")
        missing = [n for n in cls.names() if n not in values]
        if missing:
            raise ValueError(f"surrogate parameter {missing[0]!r} missing")
        return cls(**{n: float(values[n]) for n in cls.names()})

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def load_record(cls, path: str | Path | None = None) -> dict[str, Any]:
        """The whole JSON record ({"params", "calibrated", "provenance", ...}) of a file."""
        path = Path(path) if path is not None else DEFAULT_PARAMS_PATH
        try:
            record = json.loads(path.read_text())
        except FileNotFoundError:
            raise ValueError(f"surrogate parameter file {str(path)!r} not found") from None
        except json.JSONDecodeError as e:
            raise ValueError(f"surrogate parameter file {str(path)!r} is not JSON: {e}") from None
        if not isinstance(record, dict) or not isinstance(record.get("params"), dict):
            raise ValueError(f"surrogate parameter file {str(path)!r} has no 'params' object")
        if not isinstance(record.get("calibrated"), bool):
            raise ValueError(f"surrogate parameter file {str(path)!r} lacks a boolean 'calibrated'")
        return record

    @classmethod
    def fitted_to(cls, path: str | Path | None = None) -> dict[str, Any] | None:
        """What the parameters of a record were fitted to, or None for an uncalibrated one:
        {"record": its file, "configuration": the configuration run while fitting,
        "targets": {quantity: the paper's figure} (quantities "outbound": the Outbound success
        band, "return_given_outbound": that configuration's Return given Outbound,
        "one_way": the standalone one-way success), "family", "body", "cohort": where it was
        fitted (the cohort rule, a `rtnav eval --cohort` value)}."""
        record = cls.load_record(path)
        prov = record.get("provenance")
        if not record["calibrated"] or not isinstance(prov, dict):
            return None
        targets = {k: v["target"] for k, v in prov.get("targets_vs_measured", {}).items()}
        if not targets:
            return None
        here = Path(path) if path is not None else DEFAULT_PARAMS_PATH
        shipped = here.resolve() == DEFAULT_PARAMS_PATH.resolve()
        return {
            "record": "rtnav/policies/surrogate_params.json" if shipped else str(here),
            "configuration": prov.get("configuration", "language_only"),
            "targets": targets,
            "family": prov.get("family"),
            "body": prov.get("body"),
            # The fit ran on the cohort rtnav.evaluation.cohort.select_cohort chooses.
            "cohort": prov.get("cohort_rule", "route_factor"),
        }

    @classmethod
    def load(cls, path: str | Path | None = None) -> SurrogateParams:
        """Parameters from a JSON record (default: the shipped surrogate_params.json)."""
        return cls.from_dict(cls.load_record(path)["params"])

    def save(self, path: str | Path, *, calibrated: bool, provenance: dict[str, Any] | str) -> None:
        """Write the JSON record atomically (temporary name, then rename)."""
        record = {
            "model": "behavioural surrogate VLA (not a VLM): rtnav.policies.surrogate",
            "calibrated": bool(calibrated),
            "provenance": provenance,
            "params": self.to_dict(),
        }
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(record, indent=2, sort_keys=False) + "\n")
        tmp.replace(path)


@struct.dataclass
class RowParams:
    """SurrogateParams as per-row float32 arrays [B], so rows of one run may differ."""

    drift_rate: jax.Array
    deviation_hazard: jax.Array
    deviation_deg: jax.Array
    oscillation_hazard: jax.Array
    stagnation_hazard: jax.Array
    premature_stop_hazard: jax.Array
    missed_stop_prob: jax.Array
    return_difficulty: jax.Array
    route_difficulty_spread: jax.Array
    hint_compliance: jax.Array

    @classmethod
    def broadcast(cls, params: SurrogateParams, batch: int) -> RowParams:
        return cls(**{k: jnp.full((batch,), v, jnp.float32) for k, v in params.to_dict().items()})

    def where(self, rows: jax.Array, params: SurrogateParams) -> RowParams:
        """These rows' parameters replaced by `params` where rows [B] is True."""
        new = params.to_dict()
        return RowParams(
            **{
                k: jnp.where(rows, jnp.float32(new[k]), getattr(self, k)).astype(jnp.float32)
                for k in SurrogateParams.names()
            }
        )


@dataclass(frozen=True)
class SurrogateOverrides:
    """`[surrogate]` settings: a value replaces the shipped (fitted) parameter of that name;
    unset (None), the shipped one stands. A policy with any override is no longer the fitted
    surrogate: its results say so (`SurrogatePolicy.fitted` is None, the description lists the
    overrides). For ablations (docs/study_plan.md), never for fitting to the paper's rows."""

    drift_rate: float | None = None
    """rad / sqrt(m), heading random walk of the pose belief per metre."""
    deviation_hazard: float | None = None
    """per decision, start of a directional deviation stretch."""
    deviation_deg: float | None = None
    """deg, bearing bias of a deviation stretch."""
    oscillation_hazard: float | None = None
    """per decision, start of an oscillation episode."""
    stagnation_hazard: float | None = None
    """per decision, start of a stagnation episode."""
    premature_stop_hazard: float | None = None
    """per decision, a STOP wherever the robot is."""
    missed_stop_prob: float | None = None
    """per leg, walking past the believed goal before stopping."""
    return_difficulty: float | None = None
    """multiplier on hazards, drift and missed STOPs during Return legs."""
    route_difficulty_spread: float | None = None
    """log-normal spread of the per-route difficulty factor."""
    hint_compliance: float | None = None
    """per decision with a hint shown, acting on it."""

    def __post_init__(self) -> None:
        extra = set(SurrogateParams.names()) ^ {f.name for f in fields(self)}
        if extra:  # the two field lists are one list written twice
            raise TypeError(f"SurrogateOverrides and SurrogateParams differ: {sorted(extra)}")
        for name, v in self.changed().items():
            lo, hi = PARAM_BOUNDS[name]
            if not isinstance(v, int | float) or not math.isfinite(v) or not lo <= v <= hi:
                raise ValueError(f"setting surrogate.{name} must be in [{lo}, {hi}], got {v!r}")

    def changed(self) -> dict[str, float]:
        """The overridden parameters, name -> value."""
        return {
            f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None
        }

    def apply(self, params: SurrogateParams) -> SurrogateParams:
        return replace(params, **self.changed())
