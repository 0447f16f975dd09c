"""Oriented rectangles on the floor plane, for laying out scenes.

A rectangle is (cx, cy, hx, hy, yaw): centre and half-extents in metres, yaw in radians
counter-clockwise from +x (the first five columns of Scene.boxes).
"""

from __future__ import annotations

import math

import numpy as np

Rect = tuple[float, float, float, float]  # axis-aligned (xmin, ymin, xmax, ymax), metres
Obb = tuple[float, float, float, float, float]  # (cx, cy, hx, hy, yaw)


def normalize_yaw(hx: float, hy: float, yaw: float) -> tuple[float, float, float]:
    """The same rectangle with yaw in [-pi/4, pi/4]; quarter turns swap the half-extents.

    Pieces turned to face a wall come out exactly axis-aligned (yaw 0), which keeps their
    rasterization free of rounding and lets ray casting treat them as plain boxes.
    """
    k = round(yaw / (math.pi / 2))
    rest = yaw - k * (math.pi / 2)
    if abs(rest) < 1e-9:
        rest = 0.0
    if k % 2:
        hx, hy = hy, hx
    return hx, hy, rest


def corners(obb: Obb) -> np.ndarray:
    """obb -> [4, 2] corners in metres, counter-clockwise."""
    cx, cy, hx, hy, yaw = obb
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array([cx, cy])


def aabb(obb: Obb) -> Rect:
    """Axis-aligned bounds of an oriented rectangle."""
    cx, cy, hx, hy, yaw = obb
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    ex, ey = c * hx + s * hy, s * hx + c * hy
    return (cx - ex, cy - ey, cx + ex, cy + ey)


def obb_overlap(a: Obb, b: Obb, margin: float = 0.0) -> bool:
    """True when a, with its half-extents grown by margin, and b intersect (separating axes).

    Growing the half-extents covers a's Minkowski sum with a disc of radius margin, so a
    False answer guarantees at least `margin` metres of clearance between the two.
    """
    ax, ay, ahx, ahy, ayaw = a
    bx, by, bhx, bhy, byaw = b
    ahx, ahy = ahx + margin, ahy + margin
    ua = ((math.cos(ayaw), math.sin(ayaw)), (-math.sin(ayaw), math.cos(ayaw)))
    ub = ((math.cos(byaw), math.sin(byaw)), (-math.sin(byaw), math.cos(byaw)))
    dx, dy = bx - ax, by - ay
    for axis in (*ua, *ub):
        ra = ahx * abs(axis[0] * ua[0][0] + axis[1] * ua[0][1]) + ahy * abs(
            axis[0] * ua[1][0] + axis[1] * ua[1][1]
        )
        rb = bhx * abs(axis[0] * ub[0][0] + axis[1] * ub[0][1]) + bhy * abs(
            axis[0] * ub[1][0] + axis[1] * ub[1][1]
        )
        if abs(axis[0] * dx + axis[1] * dy) > ra + rb:
            return False
    return True


def rect_obb(rect: Rect) -> Obb:
    """Axis-aligned rectangle as an oriented one."""
    x0, y0, x1, y1 = rect
    return ((x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, 0.0)
