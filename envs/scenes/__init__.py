"""Seeded procedural indoor floor plans made of boxes."""

from rtnav.envs.scenes.generate import FAMILIES, make_scene, max_boxes
from rtnav.envs.scenes.scene import COLUMN, FURNITURE, WALL, Landmark, Room, Scene

__all__ = [
    "COLUMN",
    "FAMILIES",
    "FURNITURE",
    "WALL",
    "Landmark",
    "Room",
    "Scene",
    "make_scene",
    "max_boxes",
]
