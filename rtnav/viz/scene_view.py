"""Top-down picture of a scene: boxes, rooms, a reference path, its instruction, a scan."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from rtnav.envs.scenes.scene import FURNITURE, WALL, Scene  # noqa: E402

_COLOURS = {WALL: "#4a4a4a", FURNITURE: "#b07a4a"}


def box_corners(box: np.ndarray) -> np.ndarray:
    """[4, 2] corners of one (cx, cy, hx, hy, yaw, h) box, metres."""
    cx, cy, hx, hy, yaw = (float(v) for v in box[:5])
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    c, s = np.cos(yaw), np.sin(yaw)
    return local @ np.array([[c, s], [-s, c]]) + np.array([cx, cy])


def draw_scene(
    scene: Scene,
    out: str | Path,
    path: np.ndarray | None = None,
    instruction: str = "",
    scan_points: np.ndarray | None = None,
    pose: np.ndarray | None = None,
    title: str | None = None,
) -> Path:
    """Save a PNG. path: [W, 2] and scan_points: [N, 2] world metres; pose: (x, y, yaw)."""
    fig, ax = plt.subplots(figsize=(10, 8.5))
    for room in scene.rooms:
        x0, y0, x1, y1 = room.rect
        shade = "#eef3fb" if room.kind == "corridor" else "#f7f4ee"
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color=shade, zorder=0))
        ax.text(
            (x0 + x1) / 2,
            (y0 + y1) / 2,
            room.name,
            ha="center",
            va="center",
            fontsize=7,
            color="#8a8a8a",
            zorder=1,
        )
    for box, kind in zip(scene.boxes, scene.box_kind, strict=True):
        colour = _COLOURS.get(int(kind), "#6a6a8a")
        ax.add_patch(Polygon(box_corners(box), closed=True, color=colour, zorder=2))
    if scan_points is not None and len(scan_points):
        ax.scatter(
            scan_points[:, 0],
            scan_points[:, 1],
            s=2,
            color="#d62728",
            zorder=4,
            label="LiDAR scan from the start",
        )
    if path is not None:
        ax.plot(
            path[:, 0],
            path[:, 1],
            "-o",
            color="#1f77b4",
            ms=3,
            lw=1.5,
            zorder=3,
            label="reference path",
        )
        ax.plot(*path[0], "g^", ms=10, zorder=5, label="start")
        ax.plot(*path[-1], "r*", ms=13, zorder=5, label="goal")
    if pose is not None:
        ax.arrow(
            pose[0],
            pose[1],
            0.8 * np.cos(pose[2]),
            0.8 * np.sin(pose[2]),
            width=0.06,
            color="g",
            zorder=6,
        )
    x0, y0, x1, y1 = (float(v) for v in scene.bounds)
    ax.set_xlim(x0 - 0.5, x1 + 0.5)
    ax.set_ylim(y0 - 0.5, y1 + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{scene.family} scene, seed {scene.seed}")
    if path is not None or scan_points is not None:
        ax.legend(loc="upper right", fontsize=7)
    if instruction:
        fig.text(0.02, 0.01, "\n".join(textwrap.wrap(instruction, 140)), fontsize=8, va="bottom")
        fig.subplots_adjust(bottom=0.14)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
