"""Dimensions shared by every scene family (metres unless a field says otherwise)."""

from __future__ import annotations

from dataclasses import dataclass

from rtnav.envs.scenes.scene import GRID_RESOLUTION


@dataclass(frozen=True)
class SceneConfig:
    """Building rules of the procedural floor plans."""

    # Layout lattice: wall centrelines, wall faces and door jambs are integer multiples of it.
    # It equals the occupancy resolution, so every wall face falls on a cell edge and walls
    # and doorways rasterize to exact cell counts.
    quantum: float = GRID_RESOLUTION
    # Wall thicknesses in quanta: outer walls 0.20 m, interior walls 0.10 or 0.20 m (even
    # counts keep both faces on the lattice when the centreline is).
    outer_wall_q: int = 4
    inner_wall_q: tuple[int, ...] = (2, 4)
    wall_height: float = 2.5  # walls and columns, metres
    # Single doorways 0.9-1.2 m; wide openings (lobbies, open offices) up to 2.0 m.
    door_width_q: tuple[int, int] = (18, 24)
    wide_door_width_q: tuple[int, int] = (28, 40)
    jamb_q: int = 4  # wall left between a doorway and the wall it meets (0.20 m)
    min_corridor_q: int = 28  # corridors are at least 1.4 m wide inside
    robot_radius: float = 0.30  # free space must stay connected at this inflation
    # Free-standing furniture keeps this much from walls and other groups: the robot's 0.60 m
    # diameter plus a margin against rasterization of rotated edges.
    furniture_gap: float = 0.80
    # A group closer than this to a wall (or to a group against the same wall) is attached
    # to it: the 0.30 m inflations of the two merge, so no pocket can open between them.
    attach_dist: float = 0.45
    door_keepout_depth: float = 1.0  # in front of each doorway, kept free of furniture
    door_keepout_margin: float = 0.20  # beyond each jamb, kept free of furniture
    corridor_clear: float = 1.45  # furniture in a corridor leaves at least this width
    grid_margin: float = 0.5  # occupancy grid reaches this far beyond the outer walls
    max_attempts: int = 8  # fresh layouts tried before giving up on a seed
    max_repairs: int = 12  # furniture-removal rounds per layout to restore connectivity


DEFAULT_CONFIG = SceneConfig()
