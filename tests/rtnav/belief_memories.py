"""Hand-built route memories and belief states shared by the route-belief tests."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from rtnav.memory import route_memory as rm
from rtnav.tracking import belief as rb


def straight(b: int, k: int, counts, gaps=None) -> rm.RouteMemory:
    """Anchors along +x (Outbound heading 0) with gaps [B, K-1] m (default 1 m)."""
    mem = rm.init_memory(b, rm.MemoryConfig(capacity=k, points=4))
    if gaps is None:
        gaps = np.ones((b, k - 1))
    cum = np.concatenate([np.zeros((b, 1)), np.cumsum(gaps, axis=1)], axis=1).astype(np.float32)
    counts = np.asarray(counts, np.int32)
    cum = np.where(np.arange(k)[None] < counts[:, None], cum, 0.0).astype(np.float32)
    pose = np.zeros((b, k, 3), np.float32)
    pose[..., 0] = cum
    return mem.replace(pose=jnp.asarray(pose), cumdist=jnp.asarray(cum), count=jnp.asarray(counts))


def facing_home(state: rb.BeliefState) -> rb.BeliefState:
    """The robot turned around at the Return start (yaw pi in every anchor frame)."""
    return state.replace(offset=state.offset.at[..., 2].set(math.pi))
