"""The protocol both route-state trackers follow (the paper's, rtnav.tracking.paper_tracker;
the route belief, rtnav.tracking.belief_tracker), and the input checks they share.

A tracker is one call per Return decision over every row of a batch: it reads the row's scan
against its route memory, moves its state and returns the route estimate the interfaces
consume. Both share TrackerState (rows of a batch may use either) and RouteEstimate.
"""

from __future__ import annotations

from typing import Protocol

import jax
import jax.numpy as jnp

from rtnav.memory.odometry import Odometry
from rtnav.memory.route_memory import RouteMemory
from rtnav.reliability.guard import GuardConfig, ReliabilityModel
from rtnav.tracking.estimate import RouteEstimate
from rtnav.tracking.tracker_config import TrackerConfig
from rtnav.tracking.tracker_state import TrackerState


class Tracker(Protocol):
    """track(state, memory, odom, scan_pts, scan_mask, config, model, guard) ->
    (state, estimate): one Return decision for every row, jittable with config static.

    scan_pts: [B, P, 2] metres, body frame (voxelised like the anchors); scan_mask: [B, P].
    odom: the rows' odometry, in the memory's odometry frame. model scores the decision
    features into reliabilities [B, 3] (pose, bearing, distance); guard holds each row's
    thresholds and mode (rtnav.reliability.guard).
    """

    def __call__(
        self,
        state: TrackerState,
        memory: RouteMemory,
        odom: Odometry,
        scan_pts: jax.Array,
        scan_mask: jax.Array,
        config: TrackerConfig = ...,
        model: ReliabilityModel = ...,
        guard: GuardConfig = ...,
    ) -> tuple[TrackerState, RouteEstimate]: ...


def check_scan(
    memory: RouteMemory, scan_pts: jax.Array, scan_mask: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """(scan_pts float32 [B, P, 2], scan_mask bool [B, P]) with B the memory's rows;
    ValueError naming the shape otherwise."""
    scan_pts = jnp.asarray(scan_pts, jnp.float32)
    scan_mask = jnp.asarray(scan_mask, bool)
    b = memory.count.shape[0]
    if scan_pts.ndim != 3 or scan_pts.shape[-1] != 2 or scan_pts.shape[0] != b:
        raise ValueError(f"scan_pts must be [B={b}, P, 2], got {scan_pts.shape}")
    if scan_mask.shape != scan_pts.shape[:2]:
        raise ValueError(f"scan_mask must be {scan_pts.shape[:2]}, got {scan_mask.shape}")
    return scan_pts, scan_mask
