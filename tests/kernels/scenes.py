"""Synthetic 2-D scans for the kernel tests: walls sampled as points, seen from given poses."""

from __future__ import annotations

import numpy as np


def sample(segments, spacing=0.1, rng=None, noise=0.005):
    """Points [N, 2] along segments [(a, b), ...] every `spacing` m from a random phase."""
    rng = rng or np.random.default_rng(0)
    parts = []
    for a, b in segments:
        a, b = np.asarray(a, float), np.asarray(b, float)
        length = np.linalg.norm(b - a)
        t = np.arange(rng.uniform(0.0, spacing), length, spacing) / max(length, 1e-9)
        parts.append(a + t[:, None] * (b - a))
    pts = np.concatenate(parts)
    return pts + rng.normal(0.0, noise, pts.shape)


def _box(c, e):
    pts = [np.asarray(c) + np.asarray(e) * s for s in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return [(pts[i], pts[(i + 1) % 4]) for i in range(4)]


def room_segments(rng, size=(8.0, 6.0), boxes=3):
    """Walls of a rectangular room plus `boxes` random boxes inside: [(a, b), ...] metres."""
    w, h = size
    segs = _box((0.0, 0.0), (w / 2, h / 2))
    for _ in range(boxes):
        c = rng.uniform([-w / 2 + 1, -h / 2 + 1], [w / 2 - 1, h / 2 - 1])
        segs += _box(c, rng.uniform(0.2, 0.6, 2))
    return segs


def room_world(rng, size=(8.0, 6.0), boxes=3, spacing=0.1, noise=0.005):
    """World points [N, 2]: a rectangular room with a few random boxes inside it."""
    return sample(room_segments(rng, size, boxes), spacing, rng, noise)


def corridor_segments(length=12.0, width=2.0, y0=0.0, caps=False):
    """Two parallel walls along x (a straight corridor), optionally closed at both ends."""
    x0, x1, lo, hi = -length / 2, length / 2, y0 - width / 2, y0 + width / 2
    segs = [((x0, lo), (x1, lo)), ((x0, hi), (x1, hi))]
    if caps:
        segs += [((x0, lo), (x0, hi)), ((x1, lo), (x1, hi))]
    return segs


def corner_segments(arm=4.0):
    """An L-shaped room corner: two perpendicular walls meeting at the origin."""
    return [((0.0, 0.0), (arm, 0.0)), ((0.0, 0.0), (0.0, arm))]


def to_frame(pose, world):
    """World points [N, 2] seen in the body frame at world pose (x, y, yaw)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    d = world - np.asarray(pose[:2])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=-1)


def relative(scan_pose, anchor_pose):
    """Anchor frame expressed in the scan frame: the pose ICP should recover, (x, y, yaw)."""
    c, s = np.cos(scan_pose[2]), np.sin(scan_pose[2])
    d = np.asarray(anchor_pose[:2]) - np.asarray(scan_pose[:2])
    yaw = np.arctan2(np.sin(anchor_pose[2] - scan_pose[2]), np.cos(anchor_pose[2] - scan_pose[2]))
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], yaw])


def pad(points, capacity, rng=None, max_range=None):
    """Points [N, 2] -> ([capacity, 2] float32, [capacity] bool); random subset if N > capacity.

    Padding slots hold garbage values so that tests catch any use of masked points.
    """
    pts = np.asarray(points, np.float64)
    if max_range is not None:
        pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= max_range]
    if len(pts) > capacity:
        rng = rng or np.random.default_rng(0)
        pts = pts[np.sort(rng.choice(len(pts), capacity, replace=False))]
    out = np.full((capacity, 2), 1234.5, np.float32)
    mask = np.zeros(capacity, bool)
    out[: len(pts)] = pts
    mask[: len(pts)] = True
    return out, mask
