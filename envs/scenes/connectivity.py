"""Free space of an occupancy grid for a disc robot, and its connected pieces."""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def inflated_free(grid: np.ndarray, radius: float, resolution: float) -> np.ndarray:
    """Cells where a disc of radius (m) fits: [H, W] bool.

    A cell is blocked when its centre lies within radius of an occupied cell's centre
    (Euclidean distance transform of the free cells), distance equal to radius included.
    """
    if not grid.any():
        return np.ones_like(grid, dtype=bool)
    dist = ndimage.distance_transform_edt(~grid)  # cells
    # Compare in cells with a tolerance: 0.30 / 0.05 is 5.999... in floating point.
    return dist > radius / resolution + 1e-6


def interior_components(free: np.ndarray) -> tuple[np.ndarray, int]:
    """Label free cells 4-connected, dropping pieces that touch the grid border (outside).

    4-connectivity is the stricter choice: pieces joined only through a diagonal corner
    count as separate, so the result holds for 4- and 8-connected planners alike.

    Returns (labels [H, W] int32 with 0 for blocked or outside, number of inner pieces).
    """
    labels, n = ndimage.label(free)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    outside = np.isin(labels, border[border > 0])
    labels[outside] = 0
    kept = np.unique(labels[labels > 0])
    remap = np.zeros(n + 1, dtype=np.int32)
    remap[kept] = np.arange(1, kept.size + 1, dtype=np.int32)
    return remap[labels], int(kept.size)


def largest_component(labels: np.ndarray, n: int) -> np.ndarray:
    """Mask [H, W] bool of the largest labelled piece (empty if n == 0)."""
    if n == 0:
        return np.zeros(labels.shape, dtype=bool)
    sizes = np.bincount(labels.ravel(), minlength=n + 1)
    sizes[0] = 0
    return labels == int(np.argmax(sizes))
