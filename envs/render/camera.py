"""The robot's RGB camera: image size, field of view and mount on the base.

Defaults follow NaVILA's Go2 camera in NaVILA-Bench (VLN-CE-Isaac, go2 Matterport config):
a 512 x 512 pinhole camera on the base at (0.1, 0, 0.5) m whose orientation quaternion
(-0.5, 0.5, -0.5, 0.5) (ROS optical convention) puts its optical axis along the base's +x,
level; horizontal aperture 54 mm at Isaac's default 24 mm focal length, so a horizontal
field of view of 2 atan(54 / 48) = 96.73 deg, square pixels (the same vertically on a square
image). docs/method.md ("Protocol") gives the size and the mount. In Isaac the camera rides the
base as it pitches and rolls with the gait; here the base is planar, so the view is level unless
`pitch_deg` tilts it. The base height is an assumption: the kinematic body's trunk height
(KinematicConfig).

Frames: world x east, y north, z up; base x forward, y left, z up; yaw counter-clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NAVILA_HFOV_DEG = math.degrees(2.0 * math.atan(54.0 / (2.0 * 24.0)))  # 96.73 deg


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera rigidly mounted on the robot base. Metres and degrees."""

    width: int = 512  # pixels
    height: int = 512
    hfov_deg: float = NAVILA_HFOV_DEG  # horizontal field of view
    mount: tuple[float, float, float] = (0.1, 0.0, 0.5)  # base frame (x fwd, y left, z up)
    pitch_deg: float = 0.0  # downward tilt of the optical axis (positive looks down)
    base_height: float = 0.28  # world z of the base frame (kinematic body's trunk height)
    znear: float = 0.05  # clipping planes, metres from the camera
    zfar: float = 60.0
    multisamples: int = 4  # MSAA samples of the offscreen buffer (0: no anti-aliasing)

    def __post_init__(self):
        if self.width < 1 or self.height < 1:
            raise ValueError(f"camera needs a positive image size, got {self.width}x{self.height}")
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f"camera hfov_deg must be in (0, 180), got {self.hfov_deg}")
        if not -90.0 < self.pitch_deg < 90.0:
            raise ValueError(f"camera pitch_deg must be in (-90, 90), got {self.pitch_deg}")
        if not 0.0 < self.znear < self.zfar:
            raise ValueError(f"camera needs 0 < znear < zfar, got {self.znear}, {self.zfar}")
        if self.multisamples < 0:
            raise ValueError(f"camera multisamples must be >= 0, got {self.multisamples}")

    @property
    def vfov_deg(self) -> float:
        """Vertical field of view (square pixels)."""
        half = math.tan(math.radians(self.hfov_deg) / 2) * self.height / self.width
        return math.degrees(2.0 * math.atan(half))

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (the same along both image axes)."""
        return (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)


def camera_poses(poses: np.ndarray, cfg: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """World camera position and optical axis of each robot pose.

    poses: [B, 3] world (x, y, yaw), metres and radians.
    Returns (position [B, 3] metres, forward [B, 3] unit vectors), float64.
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"poses: expected [B, 3] (x, y, yaw), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("poses: non-finite values")
    mx, my, mz = cfg.mount
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    z = np.full_like(c, cfg.base_height + mz)
    pos = np.stack([p[:, 0] + c * mx - s * my, p[:, 1] + s * mx + c * my, z], axis=1)
    down = math.radians(cfg.pitch_deg)
    fwd = np.stack([math.cos(down) * c, math.cos(down) * s, np.full_like(c, -math.sin(down))], 1)
    return pos, fwd
