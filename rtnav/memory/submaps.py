"""Local maps of a route memory: each anchor with its neighbours in recording order.

The submap of anchor k is the point set of anchors k - w .. k + w (those recorded) composed
into anchor k's frame through the memory's own poses (the odometry the anchors were placed
by: locally accurate, whatever it drifted over the whole route), voxelised again (`voxel`
metres, at most `points` points, `rtnav.kernels.voxel`). A scan taken facing the other way
than anchor k shares little with anchor k's own half-plane view with a 180 deg laser, but
shares the stretch its neighbours saw on their way towards and past it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.kernels import pose2d
from rtnav.kernels.voxel import voxel_downsample


@dataclass(frozen=True)
class SubmapConfig:
    """Anchor submaps (see the module docstring)."""

    neighbours: int = 3
    """w: anchors on each side of the anchor (0: the anchor's own scan, no submap)."""
    points: int = 1024
    """Points per submap after voxelisation."""
    voxel: float = 0.10
    """m, voxel edge of the submap."""
    chunk: int = 64
    """Anchors per compiled call."""

    def __post_init__(self) -> None:
        if self.neighbours < 0:
            raise ValueError(f"SubmapConfig.neighbours must be >= 0, got {self.neighbours}")
        if self.points < 1 or self.chunk < 1 or not self.voxel > 0:
            raise ValueError("SubmapConfig needs points >= 1, chunk >= 1 and voxel > 0")


DEFAULT_SUBMAP = SubmapConfig()


@partial(jax.jit, static_argnames=("points_out", "voxel"))
def compose_sets(points, mask, rel, ok, points_out: int, voxel: float):
    """Point sets points [C, W, P, 2] (mask [C, W, P]) placed by rel [C, W, 3] (each set's
    frame in the common one; ok [C, W] bool: the set is used) and voxelised together:
    ([C, points_out, 2], [C, points_out])."""
    c = points.shape[0]
    pts = pose2d.apply(rel, points)
    msk = mask & ok[..., None]
    return voxel_downsample(pts.reshape(c, -1, 2), msk.reshape(c, -1), voxel, points_out)


def path_window(path: np.ndarray, scans: np.ndarray, back: float, step: float) -> np.ndarray:
    """[R, 1 + floor(back / step)] scan indices: each scan of scans [R], then earlier scans
    every >= step metres of path (path [N], cumulative) while within back metres of it; -1
    where the log has no more."""
    width = 1 + int(np.floor(back / step + 1e-9))
    out = np.full((scans.shape[0], width), -1, np.int64)
    for i, s in enumerate(np.asarray(scans, np.int64)):
        out[i, 0] = s
        k, last, j = 1, path[s], s - 1
        while k < width and j >= 0 and path[s] - path[j] <= back + 1e-9:
            if last - path[j] >= step - 1e-9:
                out[i, k] = j
                last = path[j]
                k += 1
            j -= 1
    return out


def scan_submaps(
    points: np.ndarray,
    mask: np.ndarray,
    odometry: np.ndarray,
    path: np.ndarray,
    scans: np.ndarray,
    back: float,
    step: float = 0.5,
    config: SubmapConfig = DEFAULT_SUBMAP,
) -> tuple[np.ndarray, np.ndarray]:
    """Local maps of scans [R] from their recent past: each scan with the earlier scans
    every `step` m of path within `back` m (`path_window`), composed into its frame through
    the odometry [N, 3] (points [N, P, 2] / mask [N, P] of every scan), voxelised as the
    submaps: (points [R, config.points, 2], mask [R, config.points])."""
    win = path_window(path, scans, back, step)
    r = win.shape[0]
    out_p = np.zeros((r, config.points, 2), np.float32)
    out_m = np.zeros((r, config.points), bool)
    step_rows = config.chunk
    for start in range(0, r, step_rows):
        w = win[start : start + step_rows]
        n = w.shape[0]
        w = np.concatenate([w, np.full((step_rows - n, w.shape[1]), -1, w.dtype)])
        ok = w >= 0
        js = np.maximum(w, 0)
        rel = se2_relative(odometry[js[:, :1]], odometry[js]).astype(np.float32)
        p, m = compose_sets(
            jnp.asarray(points[js]), jnp.asarray(mask[js]), jnp.asarray(rel), jnp.asarray(ok),
            config.points, config.voxel,
        )  # fmt: skip
        out_p[start : start + n] = np.asarray(p)[:n]
        out_m[start : start + n] = np.asarray(m)[:n]
    return out_p, out_m


def se2_relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Float64 pose of b [..., 3] seen from a [..., 3] (broadcasting): inv(a) o b."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    yaw = (b[..., 2] - a[..., 2] + np.pi) % (2 * np.pi) - np.pi
    return np.stack([c * dx + s * dy, -s * dx + c * dy, yaw], axis=-1)


@partial(jax.jit, static_argnames=("neighbours", "points_out", "voxel"))
def _submaps(centre, points, mask, pose, count, neighbours: int, points_out: int, voxel: float):
    """Submaps of anchors centre [C] of one memory (points [K, P, 2], mask [K, P], pose
    [K, 3], count recorded): ([C, points_out, 2], [C, points_out])."""
    k = points.shape[0]
    off = jnp.arange(-neighbours, neighbours + 1)
    j = centre[:, None] + off[None, :]  # [C, W]
    ok = (j >= 0) & (j < count)
    js = jnp.clip(j, 0, k - 1)
    rel = pose2d.compose(pose2d.invert(pose[centre])[:, None], pose[js])  # [C, W, 3]
    pts = pose2d.apply(rel, points[js])  # [C, W, P, 2]
    msk = mask[js] & ok[..., None]
    c = centre.shape[0]
    return voxel_downsample(pts.reshape(c, -1, 2), msk.reshape(c, -1), voxel, points_out)


def anchor_submaps(
    points: np.ndarray,
    mask: np.ndarray,
    pose: np.ndarray,
    count: int,
    config: SubmapConfig = DEFAULT_SUBMAP,
) -> tuple[np.ndarray, np.ndarray]:
    """Submaps of every slot of one memory row: points [K, P, 2] / mask [K, P] / pose [K, 3]
    of the anchors (slots >= count are not recorded) -> (points [K, config.points, 2],
    mask [K, config.points]); slots >= count are empty."""
    points = np.asarray(points, np.float32)
    mask = np.asarray(mask, bool)
    pose = np.asarray(pose, np.float32)
    k = points.shape[0]
    if points.ndim != 3 or points.shape[-1] != 2 or mask.shape != points.shape[:2]:
        raise ValueError(f"points [K, P, 2] and mask [K, P] expected, got {points.shape}")
    if pose.shape != (k, 3) or not 0 <= count <= k:
        raise ValueError(f"pose must be [{k}, 3] and 0 <= count <= {k}")
    out_p = np.zeros((k, config.points, 2), np.float32)
    out_m = np.zeros((k, config.points), bool)
    step = config.chunk
    for start in range(0, count, step):
        centre = np.arange(start, start + step)
        p, m = _submaps(
            jnp.asarray(np.minimum(centre, k - 1)), points, mask, pose, count,
            config.neighbours, config.points, config.voxel,
        )  # fmt: skip
        n = min(step, count - start)
        out_p[start : start + n] = np.asarray(p)[:n]
        out_m[start : start + n] = np.asarray(m)[:n]
    return out_p, out_m
