"""Top-down picture of a replayed log: the anchors' scans as a faint map, the corrected
trajectory, the anchors and every revisit coloured by its outcome."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from rtnav.envs.lidar_logs import se2  # noqa: E402
from rtnav.envs.lidar_logs.revisits import DIRECTIONS  # noqa: E402
from rtnav.logs.replay import ReplayResult  # noqa: E402

_MARKERS = {"same": "o", "oblique": "^", "reverse": "s"}
_OUTCOMES = (("success", "#1a9850"), ("wrong pose", "#d73027"), ("not relocalised", "#fdae61"))


def draw_replay(
    result: ReplayResult,
    out: str | Path,
    map_points: np.ndarray | None = None,
    title: str | None = None,
) -> Path:
    """Save a PNG. map_points: [M, 2] world metres drawn as the background map (e.g. the
    anchors' scans placed at their corrected poses)."""
    fig, ax = plt.subplots(figsize=(10, 9))
    if map_points is not None and len(map_points):
        ax.scatter(map_points[:, 0], map_points[:, 1], s=0.3, c="#b8b8b8", lw=0, zorder=1)
    ax.plot(result.pose[:, 0], result.pose[:, 1], "-", c="#4a6fa5", lw=0.6, alpha=0.7, zorder=2)
    a = result.pose[result.anchor_scan]
    ax.scatter(a[:, 0], a[:, 1], s=6, c="#303030", marker=".", zorder=3)
    rev = result.revisits
    p = result.pose[rev.scan]
    outcome = np.where(result.success, 0, np.where(result.relocalised, 1, 2))
    for i, d in enumerate(DIRECTIONS):
        for k, (_, colour) in enumerate(_OUTCOMES):
            m = (rev.direction == i) & (outcome == k)
            if m.any():
                ax.scatter(p[m, 0], p[m, 1], s=18, c=colour, marker=_MARKERS[d],
                           edgecolors="k", linewidths=0.3, zorder=4)  # fmt: skip
    handles = [Line2D([], [], color="#4a6fa5", lw=1, label="trajectory (corrected)"),
               Line2D([], [], color="#303030", marker=".", ls="", label="anchors")]  # fmt: skip
    handles += [Line2D([], [], color=c, marker="o", ls="", label=n) for n, c in _OUTCOMES]
    handles += [
        Line2D([], [], color="#808080", marker=_MARKERS[d], ls="", label=f"{d} revisit")
        for d in DIRECTIONS
    ]
    ax.legend(handles=handles, loc="best", fontsize=7, framealpha=0.85)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title is None:
        parts = []
        for i, d in enumerate(DIRECTIONS):
            m = rev.direction == i
            if m.any():
                parts.append(f"{d} {100 * result.success[m].mean():.0f}% of {int(m.sum())}")
        title = f"{result.name}: {len(result.anchor_scan)} anchors; success " + ", ".join(parts)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def anchor_map(result: ReplayResult, points: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """[M, 2] world points of the anchors' scans (points [N, n, 2], mask [N, n] of every
    scan, laser frame) placed at their corrected poses."""
    idx = result.anchor_scan
    world = se2.transform(result.pose[idx], points[idx])
    return world[mask[idx]]
