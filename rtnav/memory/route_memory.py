"""Sparse route memory: LiDAR anchors recorded along the Outbound leg, queried in reverse.

Anchor k holds the scan taken there (voxelised 2-D points in the body frame at the anchor),
its dead-reckoned pose in the odometry frame, the travelled distance at the anchor, the SE(2)
edge from anchor k-1 and a "feature" flag (heading changed by more than `feature_turn_deg`
since anchor k-1). Anchor 0 is the episode start s0 and is recorded with its scan (the
authors' anchor 0 had no points). A new anchor is added after each 0.5 s Outbound chunk
whose travelled distance since the previous anchor reaches `spacing`; `finalize` adds the
final anchor at the Return start and freezes the row. The Return queries anchors from the
last recorded (count - 1) down to anchor 0.

Capacity: K slots per row. Regular anchors use slots 0..K-2; a row that would need more sets
`overflow` and keeps slot K-1 free for the final anchor.

`true_pose` is the simulator's world pose at recording. It is a label: only the oracle
estimate and the reliability labels may read it, never the online tracker.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels import localizability as kloc
from rtnav.kernels import pose2d
from rtnav.kernels import scan_context as ksc
from rtnav.kernels.voxel import voxel_downsample
from rtnav.memory.odometry import Odometry


@dataclass(frozen=True)
class MemoryConfig:
    """Route-memory settings (docs/method.md, "Route memory")."""

    spacing: float = 1.0
    """Metres of travelled path between anchors."""
    spacing_tolerance: float = 1e-3
    """Metres of slack on `spacing`: float32 sums of 0.01 m steps land a hair below 1.0."""
    capacity: int = 64
    """K, anchor slots per row (a 50 s Outbound at 0.5 m/s needs ~27)."""
    points: int = 512
    """P, points per anchor after voxelisation."""
    voxel: float = 0.10
    """Voxel edge in metres."""
    voxelise: bool = True
    """Voxelise inside `record`/`finalize`; False: scans are already [B, P, 2] voxelised."""
    feature_turn_deg: float = 15.0
    """An anchor whose heading changed by more than this since the previous one is a feature."""

    def __post_init__(self) -> None:
        if not self.spacing > 0:
            raise ValueError(f"MemoryConfig.spacing must be > 0, got {self.spacing}")
        if not 0 <= self.spacing_tolerance < self.spacing:
            tol = self.spacing_tolerance
            raise ValueError(f"MemoryConfig.spacing_tolerance must be in [0, spacing), got {tol}")
        if self.capacity < 2:
            raise ValueError(f"MemoryConfig.capacity must be >= 2, got {self.capacity}")
        if self.points < 1:
            raise ValueError(f"MemoryConfig.points must be >= 1, got {self.points}")
        if not self.voxel > 0:
            raise ValueError(f"MemoryConfig.voxel must be > 0, got {self.voxel}")


DEFAULT_MEMORY = MemoryConfig()


@struct.dataclass
class RouteMemory:
    """Anchors of every row; slot k < count[b] is valid.

    points: [B, K, P, 2] metres, body frame at the anchor; mask: [B, K, P] bool.
    pose: [B, K, 3] dead-reckoned anchor pose (x m, y m, yaw rad) in the odometry frame.
    true_pose: [B, K, 3] simulator world pose at recording (oracle and labels only).
    cumdist: [B, K] metres travelled from the start to the anchor.
    edge: [B, K, 3] pose of anchor k in anchor k-1's frame (zeros for anchor 0).
    feature: [B, K] bool, heading change since the previous anchor > feature_turn_deg.
    count: [B] int32 anchors recorded. frozen: [B] bool, finalized (no more anchors).
    overflow: [B] bool, an anchor was due but the capacity was full.
    localizability: kernels.localizability.Localizability with fields [B, K, ...] of each
        anchor's points (computed once at recording, for the registration features).
    context: [B, K, rings, sectors] Scan Context descriptor of each anchor.
    """

    points: jax.Array
    mask: jax.Array
    pose: jax.Array
    true_pose: jax.Array
    cumdist: jax.Array
    edge: jax.Array
    feature: jax.Array
    count: jax.Array
    frozen: jax.Array
    overflow: jax.Array
    localizability: kloc.Localizability
    context: jax.Array

    @property
    def capacity(self) -> int:
        return int(self.pose.shape[1])

    @property
    def valid(self) -> jax.Array:
        """[B, K] bool, recorded slots."""
        return jnp.arange(self.capacity)[None, :] < self.count[:, None]


def init_memory(batch: int, config: MemoryConfig = DEFAULT_MEMORY) -> RouteMemory:
    """An empty memory for `batch` rows."""
    if batch < 1:
        raise ValueError(f"batch must be >= 1, got {batch}")
    b, k, p = batch, config.capacity, config.points
    z3 = jnp.zeros((b, k, 3), jnp.float32)
    loc, ctx = jax.eval_shape(
        _describe, jnp.zeros((b, k, p, 2), jnp.float32), jnp.zeros((b, k, p), bool)
    )
    return RouteMemory(
        points=jnp.zeros((b, k, p, 2), jnp.float32),
        mask=jnp.zeros((b, k, p), bool),
        pose=z3,
        true_pose=z3,
        cumdist=jnp.zeros((b, k), jnp.float32),
        edge=z3,
        feature=jnp.zeros((b, k), bool),
        count=jnp.zeros((b,), jnp.int32),
        frozen=jnp.zeros((b,), bool),
        overflow=jnp.zeros((b,), bool),
        localizability=jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), loc),
        context=jnp.zeros(ctx.shape, ctx.dtype),
    )


def _describe(pts: jax.Array, msk: jax.Array):
    """Localizability and Scan Context of point sets [..., P, 2] (masks [..., P])."""
    return kloc.localizability(pts, msk), ksc.descriptor(pts, msk)


def _points(memory: RouteMemory, scan_pts, scan_mask, add, config: MemoryConfig):
    """Voxelised [B, P, 2] points + mask, their localizability and Scan Context, for the rows
    that add an anchor (all skipped when none does)."""
    b, _, p = memory.mask.shape
    scan_pts = jnp.asarray(scan_pts, jnp.float32)
    scan_mask = jnp.asarray(scan_mask, bool)
    if scan_pts.ndim != 3 or scan_pts.shape[0] != b or scan_pts.shape[-1] != 2:
        raise ValueError(f"scan_pts must be [B={b}, M, 2], got shape {scan_pts.shape}")
    if scan_mask.shape != scan_pts.shape[:2]:
        raise ValueError(f"scan_mask must be {scan_pts.shape[:2]}, got {scan_mask.shape}")
    if not config.voxelise and scan_pts.shape[1] != p:
        raise ValueError(f"pre-voxelised scans must have P={p} points, got {scan_pts.shape[1]}")

    def build(_):
        if config.voxelise:
            pts, msk = voxel_downsample(scan_pts, scan_mask, config.voxel, p)
        else:
            pts, msk = scan_pts, scan_mask
        return (pts, msk) + _describe(pts, msk)

    def skip(_):
        shapes = jax.eval_shape(build, None)
        return jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)

    # Most chunks add no anchor: skip the voxel grid, normals and descriptors then.
    return jax.lax.cond(jnp.any(add), build, skip, None)


def _append(memory, odom: Odometry, described, true_pose, add, config: MemoryConfig):
    """Writes an anchor (described = points, mask, localizability, context of every row) at
    slot count[b] of rows add [B] bool."""
    pts, msk, loc, ctx = described
    k = memory.capacity
    slot = jnp.minimum(memory.count, k - 1)
    onehot = (jnp.arange(k)[None, :] == slot[:, None]) & add[:, None]  # [B, K]
    prev = jnp.maximum(memory.count - 1, 0)
    prev_pose = jnp.take_along_axis(memory.pose, prev[:, None, None], axis=1)[:, 0]
    first = memory.count == 0
    edge = jnp.where(first[:, None], 0.0, pose2d.compose(pose2d.invert(prev_pose), odom.pose))
    turn = jnp.abs(edge[:, 2]) > jnp.deg2rad(config.feature_turn_deg)
    true_pose = jnp.asarray(true_pose, jnp.float32)

    def put(field, value):
        sel = onehot.reshape(onehot.shape + (1,) * (field.ndim - 2))
        return jnp.where(sel, value[:, None], field)

    return memory.replace(
        points=put(memory.points, pts),
        mask=put(memory.mask, msk),
        pose=put(memory.pose, odom.pose),
        true_pose=put(memory.true_pose, true_pose),
        cumdist=put(memory.cumdist, odom.distance),
        edge=put(memory.edge, edge),
        feature=put(memory.feature, turn & ~first),
        count=memory.count + add.astype(jnp.int32),
        localizability=jax.tree.map(put, memory.localizability, loc),
        context=put(memory.context, ctx),
    )


def _since_last(memory: RouteMemory, odom: Odometry) -> jax.Array:
    prev = jnp.maximum(memory.count - 1, 0)
    last = jnp.take_along_axis(memory.cumdist, prev[:, None], axis=1)[:, 0]
    return odom.distance - last


def record(
    memory: RouteMemory,
    odom: Odometry,
    scan_pts: jax.Array,
    scan_mask: jax.Array,
    true_pose: jax.Array,
    active: jax.Array,
    config: MemoryConfig = DEFAULT_MEMORY,
) -> RouteMemory:
    """After an Outbound chunk: anchor 0 on rows without anchors, else an anchor where the
    travelled distance since the last one reached `spacing`.

    scan_pts: [B, M, 2] metres, body frame (raw scan; [B, P, 2] if config.voxelise is False);
    scan_mask: [B, M] bool; true_pose: [B, 3] world pose (labels only); active: [B] bool rows
    in their Outbound leg. Frozen rows are unchanged.
    """
    active = jnp.asarray(active, bool) & ~memory.frozen
    due = (memory.count == 0) | (
        _since_last(memory, odom) >= config.spacing - config.spacing_tolerance
    )
    room = memory.count < memory.capacity - 1  # slot K-1 stays free for the final anchor
    add = active & due & room
    out = _append(
        memory, odom, _points(memory, scan_pts, scan_mask, add, config), true_pose, add, config
    )
    return out.replace(overflow=out.overflow | (active & due & ~room))


def finalize(
    memory: RouteMemory,
    odom: Odometry,
    scan_pts: jax.Array,
    scan_mask: jax.Array,
    true_pose: jax.Array,
    rows: jax.Array,
    config: MemoryConfig = DEFAULT_MEMORY,
) -> RouteMemory:
    """At the Return start: the final anchor on rows [B] bool (not yet frozen), then freeze them.

    Arguments as `record`. A row finalized without any anchor gets the final anchor as anchor 0.
    """
    rows = jnp.asarray(rows, bool) & ~memory.frozen
    out = _append(
        memory, odom, _points(memory, scan_pts, scan_mask, rows, config), true_pose, rows, config
    )
    return out.replace(frozen=memory.frozen | rows)


def gather(memory: RouteMemory, index: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Anchors index [B, C] int (clipped to the capacity) of every row.

    Returns (points [B, C, P, 2], mask [B, C, P] (False for unrecorded slots), pose [B, C, 3]).
    """
    k = memory.capacity
    idx = jnp.clip(jnp.asarray(index, jnp.int32), 0, k - 1)
    pts = jnp.take_along_axis(memory.points, idx[:, :, None, None], axis=1)
    msk = jnp.take_along_axis(memory.mask, idx[:, :, None], axis=1)
    recorded = (jnp.asarray(index) >= 0) & (jnp.asarray(index) < memory.count[:, None])
    pose = jnp.take_along_axis(memory.pose, idx[:, :, None], axis=1)
    return pts, msk & recorded[:, :, None], pose


def gather_descriptions(memory: RouteMemory, index: jax.Array):
    """Localizability (fields [B, C, ...]) and Scan Context [B, C, rings, sectors] of anchors
    index [B, C] (clipped to the capacity)."""
    idx = jnp.clip(jnp.asarray(index, jnp.int32), 0, memory.capacity - 1)

    def at(field):
        return jnp.take_along_axis(field, idx.reshape(idx.shape + (1,) * (field.ndim - 2)), axis=1)

    return jax.tree.map(at, memory.localizability), at(memory.context)


def take(field: jax.Array, index: jax.Array) -> jax.Array:
    """field [B, K, ...] at per-row anchor index [B] (clipped) -> [B, ...]."""
    idx = jnp.clip(jnp.asarray(index, jnp.int32), 0, field.shape[1] - 1)
    idx = idx.reshape((-1, 1) + (1,) * (field.ndim - 2))
    return jnp.take_along_axis(field, idx, axis=1)[:, 0]
