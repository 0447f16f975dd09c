"""MJCF for a scene: one static box geom per Scene box, padded to a fixed geom count.

Padding geoms are tiny boxes parked far below the floor, where no LiDAR ray (horizontal or
tilted by at most a few tens of degrees, 20 m range) and no body can reach them, so every scene
of a batch shares one compiled model whatever its own box count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rtnav.envs.scenes.scene import FURNITURE, WALL, Scene

PAD_DEPTH = -100.0  # metres: z of the padding geoms
PAD_HALF = 0.01  # metres: half-extent of the padding geoms
SCENE_CONTYPE = 0
SCENE_CONAFFINITY = 1  # bodies collide with the scene through contype bit 1

_KIND_RGBA = {
    WALL: (0.82, 0.80, 0.76, 1.0),
    FURNITURE: (0.55, 0.40, 0.28, 1.0),
}
_OTHER_RGBA = (0.45, 0.45, 0.50, 1.0)


@dataclass(frozen=True)
class BoxGeoms:
    """Per-geom MuJoCo fields of a padded scene, shapes [G, ...] (G = padded count).

    pos [G, 3] m, quat [G, 4] (w, x, y, z), size [G, 3] half-extents m, rbound [G] m,
    aabb [G, 6] (local centre, half-extents), rgba [G, 4], real [G] bool (False = padding).
    """

    pos: np.ndarray
    quat: np.ndarray
    size: np.ndarray
    rbound: np.ndarray
    aabb: np.ndarray
    rgba: np.ndarray
    real: np.ndarray


def box_geoms(scene: Scene, pad_to: int) -> BoxGeoms:
    """The scene's boxes as MuJoCo geom fields, padded to pad_to geoms."""
    n = scene.num_boxes
    if n > pad_to:
        raise ValueError(
            f"scene {scene.family}/{scene.seed} has {n} boxes, more than pad_to={pad_to}"
        )
    b = np.asarray(scene.boxes, dtype=np.float64)
    pos = np.zeros((pad_to, 3))
    size = np.full((pad_to, 3), PAD_HALF)
    quat = np.zeros((pad_to, 4))
    quat[:, 0] = 1.0
    rgba = np.tile(np.array(_OTHER_RGBA), (pad_to, 1))
    pos[:n, 0], pos[:n, 1], pos[:n, 2] = b[:, 0], b[:, 1], b[:, 5] / 2
    size[:n, 0], size[:n, 1], size[:n, 2] = b[:, 2], b[:, 3], b[:, 5] / 2
    quat[:n, 0], quat[:n, 3] = np.cos(b[:, 4] / 2), np.sin(b[:, 4] / 2)
    for kind, colour in _KIND_RGBA.items():
        rgba[:n][scene.box_kind == kind] = colour
    # Padding geoms: spread along x so no two coincide, all far below the floor.
    k = np.arange(pad_to - n)
    pos[n:, 0] = 4 * PAD_HALF * k
    pos[n:, 2] = PAD_DEPTH
    aabb = np.concatenate([np.zeros((pad_to, 3)), size], axis=1)
    real = np.arange(pad_to) < n
    return BoxGeoms(pos, quat, size, np.linalg.norm(size, axis=1), aabb, rgba, real)


def scene_mjcf(
    scene: Scene,
    pad_to: int,
    body_xml: str = "",
    option_xml: str = "",
    tail_xml: str = "",
    name: str | None = None,
) -> str:
    """MJCF text of the scene (boxes padded to pad_to) with an optional body fragment.

    body_xml is inserted into <worldbody> after the scene geoms (so scene geoms get ids
    0..pad_to-1); option_xml replaces the default <option/> element; tail_xml (e.g. an
    <actuator> section) follows </worldbody>.
    """
    g = box_geoms(scene, pad_to)
    lines = []
    for i in range(pad_to):
        p, s, q, c = g.pos[i], g.size[i], g.quat[i], g.rgba[i]
        lines.append(
            f'    <geom name="box{i}" type="box" pos="{p[0]:.6g} {p[1]:.6g} {p[2]:.6g}" '
            f'size="{s[0]:.6g} {s[1]:.6g} {s[2]:.6g}" quat="{q[0]:.9g} 0 0 {q[3]:.9g}" '
            f'rgba="{c[0]:.3g} {c[1]:.3g} {c[2]:.3g} {c[3]:.3g}" '
            f'contype="{SCENE_CONTYPE}" conaffinity="{SCENE_CONAFFINITY}" condim="1"/>'
        )
    model_name = name or f"{scene.family}_{scene.seed}"
    return "\n".join(
        [
            f'<mujoco model="{model_name}">',
            '  <compiler angle="radian"/>',
            option_xml or '  <option timestep="0.02" gravity="0 0 0"/>',
            "  <asset>",
            # mjx.ray indexes mat_rgba, so the model must hold at least one material.
            '    <material name="default" rgba="0.8 0.8 0.8 1"/>',
            "  </asset>",
            "  <worldbody>",
            *lines,
            body_xml,
            "  </worldbody>",
            tail_xml,
            "</mujoco>",
        ]
    )
