"""Revisits of a logged route: later scans back near an earlier anchor.

A scan s revisits anchor a when their true (corrected) positions are within `radius` metres
and s is at least `min_gap_s` seconds later than the anchor's scan; among such anchors the
nearest is s's reference anchor. Its direction class is set by the true heading difference:
same (< same_max_deg), reverse (> reverse_min_deg), otherwise oblique.

Clock: the log's timestamps when they are usable (finite and increasing on at least 90% of
consecutive scans); otherwise (infinite-corridor's are saturated at 2^32) a path clock:
travelled true path / `path_speed`, so the gap becomes a path length (60 s at 0.25 m/s =
15 m; intel and aces average 0.19 and 0.25 m/s). `clock` forces either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtnav.envs.lidar_logs.se2 import wrap

SAME, OBLIQUE, REVERSE = 0, 1, 2
DIRECTIONS = ("same", "oblique", "reverse")
CLOCKS = ("auto", "timestamps", "path")


@dataclass(frozen=True)
class RevisitConfig:
    """Revisit definition (issue: 1.0 m, 60 s, 45 / 135 deg)."""

    radius: float = 1.0
    """m between the scan's and the anchor's true positions."""
    min_gap_s: float = 60.0
    """Seconds from the anchor's scan to the revisit."""
    same_max_deg: float = 45.0
    reverse_min_deg: float = 135.0
    clock: str = "auto"
    """'auto', 'timestamps' or 'path' (see the module docstring)."""
    path_speed: float = 0.25
    """m/s of the path clock."""

    def __post_init__(self) -> None:
        if not self.radius > 0 or self.min_gap_s < 0:
            raise ValueError("RevisitConfig needs radius > 0 and min_gap_s >= 0")
        if not 0 < self.same_max_deg <= self.reverse_min_deg < 180:
            raise ValueError("RevisitConfig needs 0 < same_max_deg <= reverse_min_deg < 180")
        if self.clock not in CLOCKS:
            raise ValueError(f"RevisitConfig.clock must be one of {CLOCKS}, got {self.clock!r}")
        if not self.path_speed > 0:
            raise ValueError(f"RevisitConfig.path_speed must be > 0, got {self.path_speed}")


DEFAULT_REVISITS = RevisitConfig()


@dataclass(frozen=True)
class Revisits:
    """R revisits in scan order. scan: [R] scan index; anchor: [R] reference anchor (position
    in the anchor list); distance: [R] m; heading_diff: [R] rad in [0, pi]; direction: [R]
    SAME / OBLIQUE / REVERSE; gap: [R] seconds of the clock from anchor to scan."""

    scan: np.ndarray
    anchor: np.ndarray
    distance: np.ndarray
    heading_diff: np.ndarray
    direction: np.ndarray
    gap: np.ndarray

    def __len__(self) -> int:
        return int(self.scan.shape[0])

    def counts(self) -> dict[str, int]:
        return {d: int(np.sum(self.direction == i)) for i, d in enumerate(DIRECTIONS)}


def timestamps_usable(timestamp: np.ndarray) -> bool:
    """Finite and increasing between at least 90% of consecutive scans."""
    t = np.asarray(timestamp, np.float64)
    if t.size < 2 or not np.all(np.isfinite(t)):
        return False
    return float(np.mean(np.diff(t) > 0)) >= 0.9


def path_length(pose: np.ndarray) -> np.ndarray:
    """[N] metres of path travelled up to each pose [N, 3] (0 at the first)."""
    step = np.hypot(*np.diff(np.asarray(pose, np.float64)[:, :2], axis=0).T)
    return np.concatenate([[0.0], np.cumsum(step)])


def log_clock(
    timestamp: np.ndarray, pose: np.ndarray, config: RevisitConfig = DEFAULT_REVISITS
) -> tuple[np.ndarray, str]:
    """([N] seconds, 'timestamps' | 'path') as chosen by config.clock."""
    use_ts = config.clock == "timestamps" or (
        config.clock == "auto" and timestamps_usable(timestamp)
    )
    if use_ts:
        return np.asarray(timestamp, np.float64), "timestamps"
    return path_length(pose) / config.path_speed, "path"


def find_revisits(
    pose: np.ndarray,
    time: np.ndarray,
    anchor_scan: np.ndarray,
    config: RevisitConfig = DEFAULT_REVISITS,
) -> Revisits:
    """Revisits of scans with true poses [N, 3] and clock [N] s to the anchors recorded at
    scans anchor_scan [K] (indices into the scans)."""
    pose = np.asarray(pose, np.float64)
    time = np.asarray(time, np.float64)
    a = np.asarray(anchor_scan, np.int64)
    if pose.ndim != 2 or pose.shape[1] != 3 or time.shape != pose.shape[:1]:
        raise ValueError(f"pose must be [N, 3] and time [N], got {pose.shape}, {time.shape}")
    if a.ndim != 1 or (a.size and (a.min() < 0 or a.max() >= pose.shape[0])):
        raise ValueError("anchor_scan must be [K] indices of scans")
    d = np.hypot(pose[:, None, 0] - pose[None, a, 0], pose[:, None, 1] - pose[None, a, 1])  # [N, K]
    gap = time[:, None] - time[None, a]
    ok = (d <= config.radius) & (gap >= config.min_gap_s)
    has = ok.any(axis=1)
    scan = np.nonzero(has)[0]
    ref = np.argmin(np.where(ok[scan], d[scan], np.inf), axis=1)
    dh = np.abs(wrap(pose[scan, 2] - pose[a[ref], 2]))
    direction = np.where(
        dh < np.deg2rad(config.same_max_deg),
        SAME,
        np.where(dh > np.deg2rad(config.reverse_min_deg), REVERSE, OBLIQUE),
    ).astype(np.int8)
    return Revisits(
        scan=scan, anchor=ref.astype(np.int64), distance=d[scan, ref], heading_diff=dh,
        direction=direction, gap=gap[scan, ref],
    )  # fmt: skip
