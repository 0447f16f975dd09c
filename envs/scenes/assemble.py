"""Turning a finished plan into a Scene, repairing furniture that cuts free space apart.

The check: inflate the occupancy by the robot radius, label the free cells inside the outer
walls, and require one piece that also holds every doorway's centre. When a pocket is cut
off (or a doorway blocked), the furniture between it and the main piece (within reach of
both) is removed and the check repeats;
walls are never moved, so a plan whose walls cut it apart fails with LayoutError and the
generator draws a fresh layout.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from rtnav.envs.scenes.connectivity import (
    inflated_free,
    interior_components,
    largest_component,
)
from rtnav.envs.scenes.floor_plan import LayoutError, PlanBuilder
from rtnav.envs.scenes.geometry import corners
from rtnav.envs.scenes.scene import WALL, Scene, rasterize_boxes


def _arrays(plan: PlanBuilder) -> tuple[np.ndarray, np.ndarray]:
    boxes = np.array([b.box for b in plan.boxes], dtype=np.float32).reshape(-1, 6)
    kinds = np.array([b.kind for b in plan.boxes], dtype=np.int8)
    return boxes, kinds


def _perimeter(box: np.ndarray, step: float = 0.05) -> np.ndarray:
    """Points every `step` metres around a box's outline: [P, 2]."""
    c = corners(tuple(float(v) for v in box[:5]))
    pts = []
    for a, b in zip(c, np.roll(c, -1, axis=0), strict=True):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        pts.append(a + (b - a) * np.linspace(0, 1, n)[:, None])
    return np.concatenate(pts)


def _bordering(plan: PlanBuilder, region: np.ndarray, origin: np.ndarray, reach: int) -> list[int]:
    """Indices of furniture boxes whose outline comes within reach cells of region."""
    near = ndimage.binary_dilation(region, iterations=reach)
    res = plan.cfg.quantum
    hits = []
    for i, b in enumerate(plan.boxes):
        if b.kind == WALL:
            continue
        ij = np.floor((_perimeter(np.asarray(b.box)) - origin) / res).astype(np.int64)[:, ::-1]
        ij = ij[((ij >= 0) & (ij < np.array(near.shape))).all(axis=1)]
        if near[ij[:, 0], ij[:, 1]].any():
            hits.append(i)
    return hits


def _split(boxes: np.ndarray, bounds: np.ndarray, cfg) -> bool:
    """Whether these boxes alone leave the inflated free space in more than one piece."""
    grid, _ = rasterize_boxes(boxes, bounds, cfg.quantum, cfg.grid_margin)
    _, n = interior_components(inflated_free(grid, cfg.robot_radius, cfg.quantum))
    return n != 1


def assemble(plan: PlanBuilder) -> Scene:
    cfg = plan.cfg
    bounds = np.asarray(plan.bounds, dtype=np.float32)
    reach = int(np.ceil(cfg.robot_radius / cfg.quantum)) + 2
    for _ in range(cfg.max_repairs + 1):
        boxes, kinds = _arrays(plan)
        grid, origin = rasterize_boxes(boxes, bounds, cfg.quantum, cfg.grid_margin)
        free = inflated_free(grid, cfg.robot_radius, cfg.quantum)
        labels, n = interior_components(free)
        main = largest_component(labels, n)
        problem = (labels > 0) & ~main
        for d in plan.doorways:
            i, j = np.floor((np.array([d.y, d.x]) - origin[::-1]) / cfg.quantum).astype(int)
            if not main[i, j]:
                spot = np.zeros_like(main)
                spot[i, j] = True
                problem |= ndimage.binary_dilation(spot, iterations=reach * 2)
        if n >= 1 and not problem.any():
            return Scene(
                family=plan.family,
                seed=plan.seed,
                boxes=boxes,
                box_kind=kinds,
                bounds=bounds,
                grid=grid,
                grid_origin=origin,
                rooms=tuple(plan.rooms),
                landmarks=tuple(plan.furniture_landmarks() + plan.doorway_landmarks()),
                grid_resolution=cfg.quantum,
            )
        walls = np.array([b.kind == WALL for b in plan.boxes])
        if _split(boxes[walls], bounds, cfg):
            raise LayoutError("walls cut the free space apart")
        near_problem = set(_bordering(plan, problem, origin, reach))
        culprits = near_problem & set(_bordering(plan, main, origin, reach)) or near_problem
        if not culprits:
            raise LayoutError("walls cut the free space apart")
        plan.boxes = [b for i, b in enumerate(plan.boxes) if i not in culprits]
    raise LayoutError("furniture repair did not converge")
