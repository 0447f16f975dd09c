"""An independent float64 NumPy ray caster against rotated boxes (slab test in box frames)."""

from __future__ import annotations

import numpy as np


def ray_boxes(origins: np.ndarray, dirs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Distance along each ray to the nearest box surface, -1 where nothing is hit.

    origins: [R, 3] metres; dirs: [R, 3] unit vectors; boxes: [G, 6] (cx, cy, hx, hy, yaw, h)
    with their bottom face on z = 0. Returns [R] float64.
    """
    o = np.asarray(origins, np.float64)[:, None, :]
    d = np.asarray(dirs, np.float64)[:, None, :]
    b = np.asarray(boxes, np.float64)[None]
    c, s = np.cos(b[..., 4]), np.sin(b[..., 4])
    rel = o - np.stack([b[..., 0], b[..., 1], b[..., 5] / 2], axis=-1)
    lo = np.stack(
        [c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1], rel[..., 2]],
        axis=-1,
    )
    ld = np.stack(
        [
            c * d[..., 0] + s * d[..., 1],
            -s * d[..., 0] + c * d[..., 1],
            d[..., 2] + 0.0 * c,
        ],
        axis=-1,
    )
    half = np.stack([b[..., 2], b[..., 3], b[..., 5] / 2], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - lo) / ld
        t2 = (half - lo) / ld
    tmin = np.where(ld == 0, np.where(np.abs(lo) <= half, -np.inf, np.inf), np.minimum(t1, t2))
    tmax = np.where(ld == 0, np.where(np.abs(lo) <= half, np.inf, -np.inf), np.maximum(t1, t2))
    enter = tmin.max(axis=-1)
    leave = tmax.min(axis=-1)
    hit = (leave >= enter) & (leave >= 0)
    t = np.where(enter >= 0, enter, leave)
    t = np.where(hit, t, np.inf).min(axis=1)
    return np.where(np.isfinite(t), t, -1.0)
