"""Structured route hint (D1): which rows see the hint, its direction word, and its exact text.

`hint_fields` decides in jit on [B] arrays; `format_hint(s)` renders the paper's template on the
host, e.g. `[System Hint: route anchor A10 is 0.58 m away, ahead; remaining route via anchor is
10.66 m; vector dx=0.58 m, dy=0.02 m.]`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

from rtnav.policies.actions import FORWARD, LEFT, RIGHT, bearing_class
from rtnav.reason_codes import Reason

DIRECTION_WORDS: dict[int, str] = {FORWARD: "ahead", LEFT: "turn left", RIGHT: "turn right"}
"""Hint direction word per direction code (the codes are action kinds)."""


@struct.dataclass
class HintConfig:
    """D1 wording parameters (a frozen pytree: fields may be Python numbers or [B] arrays)."""

    # |bearing| <= ahead_deg reads "ahead". 15 degree is the arbiter's forward class, so the
    # hint's word and the arbiter's desired action always agree for the same bearing.
    ahead_deg: float = 15.0

    def __post_init__(self) -> None:
        if isinstance(self.ahead_deg, int | float) and not 0.0 <= self.ahead_deg < 180.0:
            raise ValueError(f"ahead_deg must be in [0, 180), got {self.ahead_deg}")


DEFAULT_HINT = HintConfig()
"""Paper defaults."""


@struct.dataclass
class HintFields:
    """Structured hint of each row, all [B]: what the template would say and why it shows."""

    shown: jnp.ndarray  # bool: the hint text is appended to the instruction
    direction: jnp.ndarray  # int32 action kind: FORWARD ("ahead"), LEFT, RIGHT
    reason: jnp.ndarray  # int32 Reason.HINT_*
    anchor_index: jnp.ndarray  # int32 target anchor index
    distance: jnp.ndarray  # float32 m, robot to target anchor
    remaining: jnp.ndarray  # float32 m, remaining route via the target anchor
    dx: jnp.ndarray  # float32 m, target anchor in the body frame (x forward)
    dy: jnp.ndarray  # float32 m, target anchor in the body frame (y left)


def _mask(x: jnp.ndarray | None, like: jnp.ndarray) -> jnp.ndarray:
    return jnp.ones(like.shape, bool) if x is None else jnp.asarray(x, bool)


def hint_fields(
    anchor_index: jnp.ndarray,
    distance: jnp.ndarray,
    bearing: jnp.ndarray,
    remaining: jnp.ndarray,
    dx: jnp.ndarray,
    dy: jnp.ndarray,
    authorised: jnp.ndarray,
    guard_ok: jnp.ndarray | None = None,
    available: jnp.ndarray | None = None,
    config: HintConfig = DEFAULT_HINT,
) -> HintFields:
    """Decide the hint of every row (jittable).

    anchor_index [B] int; distance, remaining [B] m; bearing [B] rad, body frame, CCW + (left);
    dx, dy [B] m body frame. authorised [B]: relocalisation-confidence gate passed. guard_ok [B]:
    reliability guard passed (None: all True). available [B]: the row's configuration uses the
    hint and has a route memory (None: all True). Precedence of withholding: no memory or
    non-finite estimate, then low confidence, then guard.
    """
    distance = jnp.asarray(distance, jnp.float32)
    bearing = jnp.asarray(bearing, jnp.float32)
    remaining = jnp.asarray(remaining, jnp.float32)
    dx = jnp.asarray(dx, jnp.float32)
    dy = jnp.asarray(dy, jnp.float32)
    finite = (
        jnp.isfinite(distance)
        & jnp.isfinite(bearing)
        & jnp.isfinite(remaining)
        & jnp.isfinite(dx)
        & jnp.isfinite(dy)
    )
    has_memory = _mask(available, distance) & finite
    confident = jnp.asarray(authorised, bool)
    trusted = _mask(guard_ok, distance)
    reason = jnp.where(
        ~has_memory,
        Reason.HINT_NO_MEMORY,
        jnp.where(
            ~confident,
            Reason.HINT_WITHHELD_LOW_CONFIDENCE,
            jnp.where(~trusted, Reason.HINT_WITHHELD_GUARD, Reason.HINT_SHOWN),
        ),
    ).astype(jnp.int32)
    return HintFields(
        shown=reason == Reason.HINT_SHOWN,
        direction=bearing_class(bearing, config.ahead_deg),
        reason=reason,
        anchor_index=jnp.asarray(anchor_index, jnp.int32),
        distance=distance,
        remaining=remaining,
        dx=dx,
        dy=dy,
    )


def _two_decimals(x: float) -> str:
    # Values that round to zero print as 0.00, never -0.00.
    return f"{round(float(x), 2) + 0.0:.2f}"


def format_hint(
    anchor_index: int, distance: float, direction: int, remaining: float, dx: float, dy: float
) -> str:
    """The paper's hint template for one row (host); distances in m with two decimals."""
    if int(direction) not in DIRECTION_WORDS:
        raise ValueError(f"unknown hint direction code: {direction!r}")
    for name, value in (("distance", distance), ("remaining", remaining), ("dx", dx), ("dy", dy)):
        if not np.isfinite(value):
            raise ValueError(f"hint {name} must be finite, got {value!r}")
    return (
        f"[System Hint: route anchor A{int(anchor_index)} is {_two_decimals(distance)} m away, "
        f"{DIRECTION_WORDS[int(direction)]}; remaining route via anchor is "
        f"{_two_decimals(remaining)} m; vector dx={_two_decimals(dx)} m, dy={_two_decimals(dy)} m.]"
    )


def format_hints(fields: HintFields) -> list[str]:
    """Hint text of every row (host): the template for shown rows, "" otherwise."""
    f = {k: np.asarray(getattr(fields, k)) for k in HintFields.__dataclass_fields__}
    out = []
    for i in range(f["shown"].shape[0]):
        if not f["shown"][i]:
            out.append("")
            continue
        out.append(
            format_hint(
                f["anchor_index"][i],
                f["distance"][i],
                f["direction"][i],
                f["remaining"][i],
                f["dx"][i],
                f["dy"][i],
            )
        )
    return out
