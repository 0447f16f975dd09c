"""A render-only MJCF of a Scene: coloured floors, painted walls, furniture, a ceiling.

Separate from the physics model (rtnav.envs.scenes.scene_mjcf), which stays as it is: this one holds
no robot (the camera is a free camera placed at the mount, so the robot cannot appear in its
own view), no padding geoms and no collisions, only what the camera should see. Floors are
finite planes a few millimetres apart in height (rooms above corridors, then by list order)
so overlapping room rectangles never fight in the depth buffer; walls are the half-thickness
panels of scene_colours.wall_panels; a ceiling box caps the plan at the tallest wall.
"""

from __future__ import annotations

import numpy as np

from rtnav.envs.render.camera import CameraConfig
from rtnav.envs.render.scene_colours import (
    BASE_FLOOR,
    CEILING,
    furniture_colours,
    room_colours,
    wall_panels,
)
from rtnav.envs.scenes.scene import WALL, Scene

FLOOR_TILE = 0.5  # metres: checker square size
FLOOR_STEP = 0.001  # metres between stacked floor planes
CHECKER_SHADE = 0.82  # second checker colour = room colour x this
DEFAULT_CEILING = 2.5  # metres, for a plan without walls


def _v(x) -> str:
    return " ".join(f"{float(t):.6g}" for t in np.atleast_1d(x))


def _box(name: str, b: np.ndarray, rgb, z0: float = 0.0, material: str = "matte") -> str:
    """A box geom from a Scene.boxes row (bottom face at z0) with a matte colour."""
    cx, cy, hx, hy, yaw, h = (float(t) for t in b)
    q = f"{np.cos(yaw / 2):.9g} 0 0 {np.sin(yaw / 2):.9g}"
    return (
        f'    <geom name="{name}" type="box" pos="{_v([cx, cy, z0 + h / 2])}" '
        f'size="{_v([hx, hy, h / 2])}" quat="{q}" rgba="{_v(rgb)} 1" material="{material}"/>'
    )


def floor_heights(scene: Scene) -> np.ndarray:
    """[R] z of each room's floor plane (m): corridors lowest, rooms above, list order within."""
    order = sorted(range(len(scene.rooms)), key=lambda i: (scene.rooms[i].kind != "corridor", i))
    z = np.zeros(len(scene.rooms))
    z[order] = FLOOR_STEP * (1 + np.arange(len(order)))
    return z


def render_mjcf(scene: Scene, cfg: CameraConfig) -> str:
    """MJCF text of the scene as the camera sees it (offscreen buffer sized for cfg)."""
    rooms = room_colours(scene)
    zf = floor_heights(scene)
    assets, geoms = [], []
    for i, (room, rgb) in enumerate(zip(scene.rooms, rooms, strict=True)):
        assets.append(
            f'    <texture name="floor{i}" type="2d" builtin="checker" width="64" height="64" '
            f'rgb1="{_v(rgb)}" rgb2="{_v(rgb * CHECKER_SHADE)}"/>'
        )
        # One texture holds 2 x 2 squares; with texuniform a plane shows it every 2 / texrepeat
        # metres (measured: texrepeat 1 gives 1 m squares).
        rep = 1.0 / FLOOR_TILE
        assets.append(
            f'    <material name="floor{i}" texture="floor{i}" texrepeat="{rep:.6g} {rep:.6g}" '
            'texuniform="true" specular="0" shininess="0"/>'
        )
        x0, y0, x1, y1 = room.rect
        geoms.append(
            f'    <geom name="floor{i}" type="plane" material="floor{i}" '
            f'pos="{_v([(x0 + x1) / 2, (y0 + y1) / 2, zf[i]])}" '
            f'size="{_v([(x1 - x0) / 2, (y1 - y0) / 2, 1.0])}"/>'
        )
    xmin, ymin, xmax, ymax = (float(t) for t in scene.bounds)
    centre, half = [(xmin + xmax) / 2, (ymin + ymax) / 2], [(xmax - xmin) / 2, (ymax - ymin) / 2]
    geoms.append(
        f'    <geom name="base_floor" type="plane" pos="{_v(centre + [0.0])}" '
        f'size="{_v(half + [1.0])}" rgba="{_v(BASE_FLOOR)} 1" material="matte"/>'
    )
    panels = wall_panels(scene)
    for p, (b, rgb) in enumerate(zip(panels.boxes, panels.rgb, strict=True)):
        geoms.append(_box(f"wall{p}", b, rgb))
    colours = furniture_colours(scene)
    boxes = np.asarray(scene.boxes, np.float64)
    for g in np.flatnonzero(scene.box_kind != WALL):
        geoms.append(_box(f"object{g}", boxes[g], colours[g]))
    walls = boxes[scene.box_kind == WALL]
    top = float(walls[:, 5].max()) if len(walls) else DEFAULT_CEILING
    ceiling = np.array([centre[0], centre[1], half[0], half[1], 0.0, 0.05])
    geoms.append(_box("ceiling", ceiling, CEILING, z0=top, material="ceiling"))
    return "\n".join(
        [
            f'<mujoco model="render_{scene.family}_{int(scene.seed)}">',
            '  <compiler angle="radian"/>',
            # extent 1 makes the map's znear/zfar plain metres.
            '  <statistic extent="1" center="0 0 1"/>',
            "  <visual>",
            f'    <global offwidth="{cfg.width}" offheight="{cfg.height}" '
            f'fovy="{cfg.vfov_deg:.9g}"/>',
            f'    <quality offsamples="{cfg.multisamples}" shadowsize="0"/>',
            f'    <map znear="{cfg.znear:.6g}" zfar="{cfg.zfar:.6g}"/>',
            '    <headlight ambient="0.38 0.38 0.38" diffuse="0.40 0.40 0.40" specular="0 0 0"/>',
            "  </visual>",
            '  <default><geom contype="0" conaffinity="0"/></default>',
            "  <asset>",
            '    <material name="matte" specular="0" shininess="0"/>',
            # Lit from below only by the headlight: emission keeps it from going grey.
            '    <material name="ceiling" specular="0" shininess="0" emission="0.6"/>',
            *assets,
            "  </asset>",
            "  <worldbody>",
            # A fixed sun so walls facing different ways are shaded apart.
            '    <light name="sun" directional="true" pos="0 0 10" dir="0.35 0.6 -1" '
            'diffuse="0.32 0.32 0.32" specular="0 0 0" castshadow="false"/>',
            *geoms,
            "  </worldbody>",
            "</mujoco>",
        ]
    )
