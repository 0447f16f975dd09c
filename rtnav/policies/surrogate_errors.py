"""Structured error episodes of the behavioural surrogate VLA (one row, scalars; vmapped).

NaVILA's documented closed-loop failures each become a process with a per-decision start
hazard and a geometric duration: oscillation (alternating opposing turns), stagnation (small
turns in place, no progress) and sustained directional deviation (a bearing bias held for a
stretch). Oscillation and stagnation take over the action while active and never overlap;
deviation only biases the believed bearing, so it combines with normal route following.
`SurrogateMode` names what drove each decision (the surrogate's per-step log column).
"""

from __future__ import annotations

from enum import IntEnum

import jax
import jax.numpy as jnp
from flax import struct


class SurrogateMode(IntEnum):
    """What produced a surrogate decision; the integers are stored in logs."""

    NOMINAL = 0  # followed its belief of the route
    DEVIATION = 1  # followed its belief with a sustained bearing bias
    OSCILLATION = 2  # alternating opposing turns
    STAGNATION = 3  # small turn in place
    PREMATURE_STOP = 4  # STOP drawn by the premature-stop hazard, wherever it is
    BELIEF_STOP = 5  # STOP where its belief puts the goal
    OVERSHOOT = 6  # missed STOP: walking on past its believed goal
    LATE_STOP = 7  # missed STOP: the STOP after the overshoot
    HINT = 8  # acted on the route hint


@struct.dataclass
class ErrorEpisodes:
    """Active error episodes of a row (scalars inside the vmapped decision; [B] outside).

    osc_left / stag_left / dev_left: int32 decisions left in each episode (0: inactive).
    osc_sign: int32 +1 (next oscillation turn is LEFT) or -1 (RIGHT); drawn per leg, then
        flipped by every oscillation decision.
    dev_sign: float32 +1 / -1 side of the deviation bias (+ = left).
    """

    osc_left: jax.Array
    osc_sign: jax.Array
    stag_left: jax.Array
    dev_left: jax.Array
    dev_sign: jax.Array

    @classmethod
    def zeros(cls, shape: tuple[int, ...] = ()) -> ErrorEpisodes:
        z = jnp.zeros(shape, jnp.int32)
        return cls(
            osc_left=z,
            osc_sign=jnp.ones(shape, jnp.int32),
            stag_left=z,
            dev_left=z,
            dev_sign=jnp.ones(shape, jnp.float32),
        )


def _duration(key: jax.Array, mean: float) -> jax.Array:
    """Geometric episode length (>= 1 decisions) with the given mean."""
    p = 1.0 / max(float(mean), 1.0)
    return jax.random.geometric(key, p, dtype=jnp.int32) if p < 1.0 else jnp.int32(1)


def draw_episodes(
    ep: ErrorEpisodes,
    osc_hazard: jax.Array,
    stag_hazard: jax.Array,
    dev_hazard: jax.Array,
    key: jax.Array,
    mean_osc: float,
    mean_stag: float,
    mean_dev: float,
) -> ErrorEpisodes:
    """Start new episodes (one row). A takeover episode (oscillation, stagnation) starts only
    while none is active; a deviation stretch only while none is."""
    k = jax.random.split(key, 8)
    u = jax.random.uniform(k[0], (3,))
    free = (ep.osc_left == 0) & (ep.stag_left == 0)
    start_osc = free & (u[0] < osc_hazard)
    start_stag = free & ~start_osc & (u[1] < stag_hazard)
    start_dev = (ep.dev_left == 0) & (u[2] < dev_hazard)
    dev_side = jnp.where(jax.random.bernoulli(k[2]), 1.0, -1.0).astype(jnp.float32)
    return ErrorEpisodes(
        osc_left=jnp.where(start_osc, _duration(k[3], mean_osc), ep.osc_left),
        # The turn sign carries over (drawn at reset), so back-to-back episodes still alternate.
        osc_sign=ep.osc_sign,
        stag_left=jnp.where(start_stag, _duration(k[4], mean_stag), ep.stag_left),
        dev_left=jnp.where(start_dev, _duration(k[5], mean_dev), ep.dev_left),
        dev_sign=jnp.where(start_dev, dev_side, ep.dev_sign),
    )


def tick_episodes(ep: ErrorEpisodes) -> ErrorEpisodes:
    """One decision spent: counters down, the next oscillation turn goes the other way."""
    return ErrorEpisodes(
        osc_left=jnp.maximum(ep.osc_left - 1, 0),
        osc_sign=jnp.where(ep.osc_left > 0, -ep.osc_sign, ep.osc_sign),
        stag_left=jnp.maximum(ep.stag_left - 1, 0),
        dev_left=jnp.maximum(ep.dev_left - 1, 0),
        dev_sign=ep.dev_sign,
    )
