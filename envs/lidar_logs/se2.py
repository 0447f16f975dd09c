"""Float64 NumPy SE(2) helpers for host-side log processing (same convention as
`rtnav.kernels.pose2d`: a pose (x m, y m, yaw rad) maps its frame's points p to R(yaw) p + t)."""

from __future__ import annotations

import numpy as np


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles in radians wrapped to [-pi, pi)."""
    return (np.asarray(a, np.float64) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a o b for poses [..., 3] (broadcasting)."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap(a[..., 2] + b[..., 2])], axis=-1)


def invert(a: np.ndarray) -> np.ndarray:
    """Inverse poses [..., 3]."""
    a = np.asarray(a, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = -(-s * a[..., 0] + c * a[..., 1])
    return np.stack([x, y, wrap(-a[..., 2])], axis=-1)


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose of b seen from a: inv(a) o b, [..., 3]."""
    return compose(invert(a), b)


def transform(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points [..., N, 2] of pose [..., 3]'s frame in its parent frame."""
    pose = np.asarray(pose, np.float64)
    c = np.cos(pose[..., 2])[..., None]
    s = np.sin(pose[..., 2])[..., None]
    x, y = points[..., 0], points[..., 1]
    return np.stack([c * x - s * y + pose[..., 0:1], s * x + c * y + pose[..., 1:2]], axis=-1)
