"""A LiDAR ring cast on a scene's floor plan in NumPy, for pictures (no MJX, no compilation).

The simulator's sensor (rtnav.envs.lidar, mjx.ray on the compiled world) and this one see the
same geometry: a scene box (cx, cy, hx, hy, yaw, h) is a MuJoCo box spanning z in [0, h], and a
horizontal ring at height z_s meets it exactly where the ray meets the box's footprint
rectangle, when 0 <= z_s <= h. So a picture of a start pose's scan needs no model at all; the
tests check the ranges against mjx.ray's.
"""

from __future__ import annotations

import numpy as np

from rtnav.envs.scenes.scene import Scene


def ring_angles(num_beams: int, fov_deg: float, beam_endpoint: bool = True) -> np.ndarray:
    """[num_beams] sensor-frame azimuths, radians, as rtnav.envs.lidar.beam_angles."""
    if fov_deg >= 360.0:
        return np.arange(num_beams, dtype=np.float64) * (2 * np.pi / num_beams)
    half = np.deg2rad(fov_deg) / 2
    if not beam_endpoint:
        return -half + np.deg2rad(fov_deg) / num_beams * np.arange(num_beams, dtype=np.float64)
    if num_beams == 1:
        return np.zeros((1,), np.float64)
    return np.linspace(-half, half, num_beams, dtype=np.float64)


def plan_ranges(
    scene: Scene, origin: np.ndarray, directions: np.ndarray, height: float
) -> np.ndarray:
    """[M] distances (m) from origin [2] (world, at `height` m above the floor) along unit
    directions [M, 2] to the first box face, inf where nothing is hit. Rays starting inside a
    box do not see that box (as a sensor inside furniture would not)."""
    boxes = np.asarray(scene.boxes, np.float64)
    boxes = boxes[(boxes[:, 5] >= height) & (height >= 0.0)]
    if len(boxes) == 0:
        return np.full(len(directions), np.inf)
    c, s = np.cos(boxes[:, 4]), np.sin(boxes[:, 4])  # [K]
    rel = np.asarray(origin, np.float64)[:2] - boxes[:, :2]  # [K, 2]
    # Origin and directions in each box's frame: p [K, 2], v [M, K, 2].
    p = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], -1)
    d = np.asarray(directions, np.float64)
    v = np.stack(
        [d[:, None, 0] * c + d[:, None, 1] * s, -d[:, None, 0] * s + d[:, None, 1] * c], -1
    )
    half = boxes[:, 2:4]  # [K, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - p) / v
        t2 = (half - p) / v
    lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)  # NaN: a ray along a face's plane
    near = np.fmax(lo[..., 0], lo[..., 1])  # [M, K] slab entry (fmax ignores a NaN)
    far = np.fmin(hi[..., 0], hi[..., 1])  # slab exit
    hit = (near > 0.0) & (near <= far)
    return np.where(hit, near, np.inf).min(axis=1)


def plan_scan(
    scene: Scene,
    pose: np.ndarray,
    num_beams: int,
    fov_deg: float,
    min_range: float,
    max_range: float,
    mount: tuple[float, float, float],
    base_height: float,
    range_noise: float = 0.0,
    dropout: float = 0.0,
    beam_endpoint: bool = True,
    seed: int = 0,
) -> np.ndarray:
    """[N, 2] world points (m) of a single-ring scan from pose (x, y, yaw): the returns in
    [min_range, max_range], with Gaussian range noise (std m) and dropout drawn from `seed`.
    The sensor sits at `mount` (base frame, m) on a base `base_height` m above the floor."""
    x, y, yaw = (float(v) for v in pose[:3])
    cy, sy = np.cos(yaw), np.sin(yaw)
    origin = np.array([x + cy * mount[0] - sy * mount[1], y + sy * mount[0] + cy * mount[1]])
    az = yaw + ring_angles(num_beams, fov_deg, beam_endpoint)
    dirs = np.stack([np.cos(az), np.sin(az)], -1)
    r = plan_ranges(scene, origin, dirs, base_height + mount[2])
    rng = np.random.default_rng(seed)
    noisy = r + range_noise * rng.standard_normal(r.shape)
    keep = (r >= min_range) & (r <= max_range) & (rng.uniform(size=r.shape) >= dropout)
    keep &= noisy > 0
    return origin + noisy[keep, None] * dirs[keep]
