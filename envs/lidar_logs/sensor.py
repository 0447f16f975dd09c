"""The simulated LiDAR of a log's sensor, and a log's scans as masked 2-D points.

`sensor_config(log)` is the `LidarConfig` whose beams are the log's readings (same count,
field of view and angles, `beam_endpoint=False`), so models can be trained in simulation
under the sensor model of a real log; `scan_points` applies that config's range window to
the log, so real and simulated scans are cut alike. The log pose is the laser pose, so the
mount has no horizontal offset.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from rtnav.envs.lidar import LidarConfig
from rtnav.envs.lidar_logs.carmen import CarmenLog


def sensor_config(log: CarmenLog, max_range: float | None = None, **overrides) -> LidarConfig:
    """LidarConfig matching the log's beams.

    max_range: metres (None: the largest return in the log, rounded up to the centimetre);
    overrides: any other LidarConfig field (range_noise, dropout, mount height, ...).
    Raises ValueError if the log's first beam is not where the simulated LiDAR starts
    (-fov/2, or 0 deg for a full 360 deg ring).
    """
    cfg = log.config
    start = 0.0 if cfg.fov_deg >= 360.0 else -cfg.fov_deg / 2
    if not math.isclose(cfg.first_beam, start, abs_tol=1e-9):
        raise ValueError(
            f"the simulated LiDAR with a {cfg.fov_deg} deg field of view starts its beams at "
            f"{start} deg; the log's first beam is at {cfg.first_beam} deg"
        )
    if max_range is None:
        top = float(np.max(log.ranges[log.valid])) if log.valid.any() else 1.0
        max_range = math.ceil(top * 100.0) / 100.0
    base = LidarConfig(
        num_beams=log.num_beams,
        fov_deg=cfg.fov_deg,
        max_range=float(max_range),
        min_range=max(cfg.min_range, LidarConfig.min_range),
        mount=(0.0, 0.0, LidarConfig.mount[2]),
        range_noise=0.0,
        beam_endpoint=False,
    )
    return replace(base, **overrides)


def scan_points(log: CarmenLog, cfg: LidarConfig) -> tuple[np.ndarray, np.ndarray]:
    """The log's scans as points [N, n, 2] metres in the laser frame (x forward, y left; zero
    where invalid) and mask [N, n]: returns with min_range <= r <= max_range of cfg."""
    if cfg.num_beams != log.num_beams or cfg.channels != 1:
        raise ValueError(
            f"cfg has {cfg.num_beams} beams x {cfg.channels} channels, the log {log.num_beams}"
        )
    r = log.ranges
    mask = log.valid & (r >= cfg.min_range) & (r <= cfg.max_range)
    a = log.angles[None, :]
    pts = np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
    return np.where(mask[..., None], pts, 0.0), mask
