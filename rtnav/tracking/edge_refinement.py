"""Route-memory edges measured from the anchors' own scans (ours, for the route belief; the
paper's tracker reads the memory as recorded).

The memory places its anchors by the Outbound's dead reckoning, which integrates commanded
motion: where the robot pushed against a wall or an obstacle it kept recording an anchor per
metre of odometry while standing still, so a run of recorded edges is 1 m long where the true
one is ~0, and slips at turns put 0.3-0.5 m on others (on the office benchmark's seed-0
memories, 3 % of edges and 11 % of three-anchor spans are off by more than 0.25 m, the worst by
1.4 m; measured, none are). Consecutive anchors overlap almost entirely, so each edge is
measured instead: anchor k - 1's points registered onto anchor k's scan, seeded at the recorded
edge and at its rotation alone (anchors recorded standing still), each with the belief's yaw
fan. A fit that is confident, unimodal, between two well-localizable anchors (a corridor leaves
the edge free along its axis) and within bounds of the recorded edge replaces it (bounds of
about one anchor spacing: a stuck run's correction is the whole recorded edge).

The anchors are then re-chained from the last recorded one (where the Return starts and the
robot's odometry is, so that anchor stays put) towards home, and the cumulative distances
rescaled edge by edge: recorded increment x measured / recorded chord, so a stuck run's cells
shrink to what the robot really walked while an edge's path-to-chord ratio is kept. Edges not
measured keep their recorded geometry; with none measured the view is the recorded memory.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels import icp, pose2d
from rtnav.memory.route_memory import RouteMemory
from rtnav.tracking import candidates as cand
from rtnav.tracking.tracker_config import TrackerConfig

_MIN_CHORD = 1e-3  # m: below this a recorded edge's increment is kept as recorded


@struct.dataclass
class RefinedAnchors:
    """The anchors as the route belief reads them.

    pose: [B, K, 3] anchor poses (x m, y m, yaw rad) in the memory's odometry frame.
    cumdist: [B, K] m along the route from anchor 0.
    measured: [B, K] bool, edge k -> k - 1 (slot k >= 1) measured and used.
    """

    pose: jax.Array
    cumdist: jax.Array
    measured: jax.Array


def recorded_edges(pose: jax.Array) -> jax.Array:
    """[B, K, 3]: at slot k >= 1 the pose of anchor k - 1 in anchor k's frame (slot 0: zeros)."""
    rel = pose2d.compose(pose2d.invert(pose[:, 1:]), pose[:, :-1])
    return jnp.concatenate([jnp.zeros_like(pose[:, :1]), rel], axis=1)


def registrations(count: jax.Array, config: TrackerConfig) -> jax.Array:
    """[B] registrations (edge x seed) `measure_edges` runs for rows of `count` anchors: the
    recorded edges only, (count - 1) x 2 seeds x the yaw fan (slots past count are skipped)."""
    edges = jnp.maximum(jnp.asarray(count, jnp.int32) - 1, 0)
    return edges * 2 * len(config.belief.yaw_offsets_deg)


EDGE_CHUNKS = 8
"""The batch's edge registrations run in this many chunks, the edges in use first; chunks
holding only unused slots (past a row's count, or rows not asked for) are skipped, so the cost
follows the anchors recorded (an office route uses a fraction of the slots), not the capacity."""


def _fit_edges(scan, scan_mask, src, src_mask, prior, config: TrackerConfig):
    """Registers edge problems [N] (scan [N, P, 2], src [N, 1, P, 2], prior [N, 1, 3]) with
    both seed sets; returns (measured edge [N, 3], fit passed [N] bool)."""
    bc = config.belief
    # Seeded at the recorded edge and at its rotation alone (anchors recorded where the robot
    # stood still), each with the belief's yaw fan.
    seeds = jnp.concatenate(
        [
            icp.tracking_seeds(prior, bc.yaw_offsets_deg),
            icp.tracking_seeds(prior.at[..., :2].set(0.0), bc.yaw_offsets_deg),
        ],
        axis=2,
    )
    reg = icp.register(scan, scan_mask, src, src_mask, seeds, config.icp)
    fit = cand.basin_fit(reg, prior, config)
    change = pose2d.compose(pose2d.invert(prior), fit.pose)
    ok = (
        fit.has_basin
        & ~reg.multimodal
        & (fit.inliers >= config.min_inliers)
        & (fit.overlap >= config.min_overlap)
        & (fit.confidence >= bc.edge_min_confidence)
        & (jnp.hypot(change[..., 0], change[..., 1]) <= bc.edge_max_translation)
        & (jnp.abs(pose2d.wrap_angle(change[..., 2])) <= jnp.deg2rad(bc.edge_max_rotation_deg))
    )
    return fit.pose[:, 0], ok[:, 0]


def measure_edges(
    memory: RouteMemory,
    recorded: jax.Array,
    config: TrackerConfig,
    rows: jax.Array | None = None,
    chunks: int = EDGE_CHUNKS,
) -> tuple[jax.Array, jax.Array]:
    """Every edge k -> k - 1 in use registered (anchor k - 1 onto anchor k's scan), seeded from
    recorded [B, K, 3] (`recorded_edges` of memory.pose); rows [B] bool (None: all) limits it
    to the rows asked for. The problems in use are gathered to the front and registered in
    `chunks` chunks, skipping those past the last one in use (per-problem results do not
    depend on the chunking: chunks=1 registers every slot).
    Returns (edge [B, K, 3] as `recorded_edges`, the measured one where it passed; ok [B, K])."""
    b, k = memory.count.shape[0], memory.capacity
    if k < 2:
        return recorded, jnp.zeros((b, k), bool)
    if chunks < 1:
        raise ValueError(f"chunks must be >= 1, got {chunks}")
    n, p = b * (k - 1), memory.points.shape[2]
    slot = jnp.arange(1, k)[None]
    asked = jnp.ones((b,), bool) if rows is None else jnp.asarray(rows, bool)
    in_use = ((slot < memory.count[:, None]) & asked[:, None]).reshape(n)
    size = -(-n // chunks)
    order = jnp.argsort(~in_use, stable=True)  # problems in use first, in slot order
    order = jnp.concatenate([order, jnp.zeros(chunks * size - n, order.dtype)])
    needed = jnp.sum(in_use)
    flat = (
        memory.points[:, 1:].reshape(n, p, 2),
        memory.mask[:, 1:].reshape(n, p),
        memory.points[:, :-1].reshape(n, 1, p, 2),
        memory.mask[:, :-1].reshape(n, 1, p),
        recorded[:, 1:].reshape(n, 1, 3),
    )

    def chunk(j):
        idx = jax.lax.dynamic_slice_in_dim(order, j * size, size)
        return jax.lax.cond(
            j * size < needed,
            lambda: _fit_edges(*(a[idx] for a in flat), config),
            lambda: (jnp.zeros((size, 3), jnp.float32), jnp.zeros((size,), bool)),
        )

    pose_c, ok_c = jax.lax.map(chunk, jnp.arange(chunks))
    fit_pose = jnp.zeros((n, 3), jnp.float32).at[order[:n]].set(pose_c.reshape(-1, 3)[:n])
    fit_ok = jnp.zeros((n,), bool).at[order[:n]].set(ok_c.reshape(-1)[:n])
    # A weakly localizable anchor (a corridor) leaves the edge free along its axis: a fit
    # there can slide anywhere along it at full confidence.
    weak = memory.localizability.weak
    ok = fit_ok.reshape(b, k - 1) & in_use.reshape(b, k - 1) & ~weak[:, 1:] & ~weak[:, :-1]
    ok = jnp.concatenate([jnp.zeros((b, 1), bool), ok], axis=1)
    measured = jnp.concatenate([recorded[:, :1], fit_pose.reshape(b, k - 1, 3)], axis=1)
    return jnp.where(ok[..., None], measured, recorded), ok


def rechain(pose: jax.Array, count: jax.Array, edge: jax.Array) -> jax.Array:
    """Anchor poses [B, K, 3] from edge [B, K, 3] (as `recorded_edges`), anchor count - 1 kept
    at pose; slots at and past it (unrecorded) keep pose."""
    last = (count - 1)[:, None]

    def step(nxt, j):
        # nxt: anchor j + 1's chained pose; edge[:, j + 1] places anchor j in its frame.
        e = jnp.take(edge, jnp.minimum(j + 1, edge.shape[1] - 1), axis=1)
        here = jnp.where(j >= last, pose[:, j], pose2d.compose(nxt, e))
        return here, here

    k = pose.shape[1]
    _, out = jax.lax.scan(step, pose[:, k - 1], jnp.arange(k - 1, -1, -1))
    return jnp.flip(jnp.moveaxis(out, 0, 1), axis=1)


def rescale_cumdist(
    cumdist: jax.Array, recorded: jax.Array, edge: jax.Array, ok: jax.Array
) -> jax.Array:
    """[B, K] cumulative distances with each measured edge's increment scaled by its measured
    over recorded chord (recorded, edge: [B, K, 3] as `recorded_edges`; ok [B, K])."""
    inc = jnp.concatenate([jnp.zeros_like(cumdist[:, :1]), jnp.diff(cumdist, axis=1)], axis=1)
    chord = jnp.hypot(recorded[..., 0], recorded[..., 1])
    new_chord = jnp.hypot(edge[..., 0], edge[..., 1])
    scaled = inc * new_chord / jnp.maximum(chord, _MIN_CHORD)
    inc = jnp.where(ok & (chord >= _MIN_CHORD), scaled, inc)
    return cumdist[:, :1] + jnp.cumsum(inc, axis=1)


def refine(
    memory: RouteMemory, config: TrackerConfig, rows: jax.Array | None = None
) -> RefinedAnchors:
    """The anchors with every edge that could be measured from the scans (module docstring);
    rows [B] bool (None: all): only these rows are measured, the others keep the recorded
    geometry."""
    recorded = recorded_edges(memory.pose)
    edge, ok = measure_edges(memory, recorded, config, rows)
    pose = rechain(memory.pose, memory.count, edge)
    cumdist = rescale_cumdist(memory.cumdist, recorded, edge, ok)
    valid = memory.valid
    return RefinedAnchors(
        pose=jnp.where(valid[..., None], pose, memory.pose),
        cumdist=jnp.where(valid, cumdist, memory.cumdist),
        measured=ok,
    )


def view(memory: RouteMemory, pose: jax.Array, cumdist: jax.Array) -> RouteMemory:
    """memory with anchor poses [B, K, 3] and cumulative distances [B, K] replaced (and its
    edges, anchor k in k - 1's frame, made consistent with them)."""
    edge = pose2d.compose(pose2d.invert(pose[:, :-1]), pose[:, 1:])
    edge = jnp.concatenate([jnp.zeros_like(pose[:, :1]), edge], axis=1)
    return memory.replace(
        pose=pose, cumdist=cumdist, edge=jnp.where(memory.valid[..., None], edge, memory.edge)
    )
