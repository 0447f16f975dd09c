"""The odometry a replay uses as its prior: the log's own, or a random walk off the truth.

The three corrected logs record their corrected pose as odometry (FLASER's odometry fields
equal its pose), so a prior from them would carry no drift at all. For such a log the
odometry is rebuilt from the corrected poses with a random-walk drift: every increment
between consecutive scans (dx, dy, dyaw in the previous scan's frame, d = its length) gets
independent Gaussian noise of std
    x, y:  translation * sqrt(d)                    (metres; 0.02 m per sqrt(m))
    yaw:   rotation * sqrt(d) + turn_fraction * |dyaw|   (0.5 deg per sqrt(m), 2 % of the turn)
all times `scale`, and the noisy increments are composed from the origin (the odometry frame
of the simulator: the first scan at (0, 0, 0)). The error of a relative pose between two scans
thus grows like a random walk with the path between them: after 25 m of straight path the yaw
error has a std of 2.5 deg (x `scale`). Seeded, so a replay is reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtnav.envs.lidar_logs import se2
from rtnav.envs.lidar_logs.carmen import CarmenLog

RECORDED = "recorded"
RANDOM_WALK = "random_walk"


@dataclass(frozen=True)
class DriftConfig:
    """Random-walk drift of the rebuilt odometry (see the module docstring)."""

    translation: float = 0.02
    """m per sqrt(m) of path: std of the x and y noise of an increment."""
    rotation_deg: float = 0.5
    """deg per sqrt(m) of path: std of the yaw noise of an increment."""
    turn_fraction: float = 0.02
    """Additional yaw noise std as a fraction of the increment's turn."""
    scale: float = 1.0
    """Multiplies every std (0: the odometry is the corrected pose)."""
    seed: int = 0
    use_recorded: str = "auto"
    """'auto': the log's odometry unless it equals the corrected pose; 'always'; 'never'."""

    def __post_init__(self) -> None:
        for name in ("translation", "rotation_deg", "turn_fraction", "scale"):
            if getattr(self, name) < 0:
                raise ValueError(f"DriftConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.use_recorded not in ("auto", "always", "never"):
            raise ValueError(
                f"DriftConfig.use_recorded must be auto, always or never, got {self.use_recorded!r}"
            )


DEFAULT_DRIFT = DriftConfig()


def random_walk(pose: np.ndarray, config: DriftConfig = DEFAULT_DRIFT) -> np.ndarray:
    """Odometry [N, 3] from true poses [N, 3]: noisy increments composed from the origin."""
    pose = np.asarray(pose, np.float64)
    if pose.ndim != 2 or pose.shape[1] != 3 or pose.shape[0] < 1:
        raise ValueError(f"pose must be [N >= 1, 3], got shape {pose.shape}")
    inc = se2.relative(pose[:-1], pose[1:])  # [N-1, 3]
    d = np.hypot(inc[:, 0], inc[:, 1])
    rng = np.random.default_rng(config.seed)
    z = rng.standard_normal(inc.shape)
    sd_t = config.scale * config.translation * np.sqrt(d)
    sd_r = config.scale * (
        np.deg2rad(config.rotation_deg) * np.sqrt(d) + config.turn_fraction * np.abs(inc[:, 2])
    )
    noisy = inc + z * np.stack([sd_t, sd_t, sd_r], axis=-1)
    out = np.zeros_like(pose)
    for i in range(noisy.shape[0]):  # sequential composition; N is a few thousand
        out[i + 1] = se2.compose(out[i], noisy[i])
    return out


def odometry_is_truth(log: CarmenLog, tol: float = 1e-6) -> bool:
    """The log's odometry fields equal its (corrected) pose within tol (m and rad)."""
    diff = log.odometry - log.pose
    diff[:, 2] = se2.wrap(diff[:, 2])
    return bool(np.max(np.abs(diff)) <= tol)


def prior_odometry(log: CarmenLog, config: DriftConfig = DEFAULT_DRIFT) -> tuple[np.ndarray, str]:
    """([N, 3] odometry poses, RECORDED | RANDOM_WALK) for a replay of the log."""
    recorded = config.use_recorded == "always" or (
        config.use_recorded == "auto" and not odometry_is_truth(log)
    )
    if recorded:
        return log.odometry.copy(), RECORDED
    return random_walk(log.pose, config), RANDOM_WALK
