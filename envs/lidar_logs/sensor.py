"""The simulated LiDAR of a log's sensor, and a log's scans as masked 2-D points.

`sensor_config(log)` is the `LidarConfig` whose beams are the log's readings (same count and
angles: the log's resolved `geometry`, first beam and step, whatever convention it has), with
the laser mounted `geometry.offset` m ahead of the base, so models can be trained in
simulation under the sensor model of a real log; `scan_points` makes the log's scans points
in the robot frame (the laser frame shifted by that offset, as the simulated LiDAR's points
are in the base frame) and applies the config's range window, so real and simulated scans
are cut alike.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from rtnav.envs.lidar import LidarConfig
from rtnav.envs.lidar_logs.carmen import CarmenLog, LaserGeometry


def beam_layout(geometry: LaserGeometry) -> dict:
    """LidarConfig fields (fov_deg, beam_endpoint, first_beam_deg) whose beams are the
    geometry's: the centred layouts (-fov/2 .. one step short of +fov/2, or inclusive) when
    they fit, else an explicit first beam."""
    n, first, step = geometry.num_beams, geometry.first_beam_deg, geometry.beam_step_deg
    short, whole = n * step, (n - 1) * step

    def close(a: float, b: float) -> bool:
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-9)

    if short < 360.0 and close(first, -short / 2):
        return dict(fov_deg=short, beam_endpoint=False, first_beam_deg=None)
    if n > 1 and whole < 360.0 and close(first, -whole / 2):
        return dict(fov_deg=whole, beam_endpoint=True, first_beam_deg=None)
    if short <= 360.0 + 1e-9:
        return dict(fov_deg=min(short, 360.0), beam_endpoint=False, first_beam_deg=first)
    return dict(fov_deg=whole, beam_endpoint=True, first_beam_deg=first)


def sensor_config(log: CarmenLog, max_range: float | None = None, **overrides) -> LidarConfig:
    """LidarConfig matching the log's beams and laser mount.

    max_range: metres (None: the largest return in the log, rounded up to the centimetre);
    overrides: any other LidarConfig field (range_noise, dropout, mount height, ...).
    """
    g = log.geometry
    if max_range is None:
        top = float(np.max(log.ranges[log.valid])) if log.valid.any() else 1.0
        max_range = math.ceil(top * 100.0) / 100.0
    base = LidarConfig(
        num_beams=log.num_beams,
        max_range=float(max_range),
        min_range=max(log.config.min_range, LidarConfig.min_range),
        mount=(g.offset, 0.0, LidarConfig.mount[2]),
        range_noise=0.0,
        **beam_layout(g),
    )
    return replace(base, **overrides)


def scan_points(log: CarmenLog, cfg: LidarConfig) -> tuple[np.ndarray, np.ndarray]:
    """The log's scans as points [N, n, 2] metres in the robot frame (x forward, y left: the
    laser frame shifted by the laser's offset; zero where invalid) and mask [N, n]: returns
    with min_range <= r <= max_range of cfg."""
    if cfg.num_beams != log.num_beams or cfg.channels != 1:
        raise ValueError(
            f"cfg has {cfg.num_beams} beams x {cfg.channels} channels, the log {log.num_beams}"
        )
    offset = log.geometry.offset
    if not (math.isclose(cfg.mount[0], offset, abs_tol=1e-9) and abs(cfg.mount[1]) <= 1e-9):
        raise ValueError(
            f"cfg mounts the LiDAR at ({cfg.mount[0]}, {cfg.mount[1]}) m, the log's laser is "
            f"{offset} m ahead of the robot"
        )
    r = log.ranges
    mask = log.valid & (r >= cfg.min_range) & (r <= cfg.max_range)
    a = log.angles[None, :]
    pts = np.stack([offset + r * np.cos(a), r * np.sin(a)], axis=-1)
    return np.where(mask[..., None], pts, 0.0), mask
