"""Hand-built scenes for the env tests, independent of the procedural generator."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from rtnav.envs.scenes.scene import FURNITURE, WALL, Scene, rasterize_boxes

PAD = 40


def box_room_scene(seed: int, n_furniture: int = 20, size: float = 12.0) -> Scene:
    """A walled square room with random rotated furniture boxes (independent of the generator)."""
    rng = np.random.default_rng(seed)
    t, h = 0.1, 2.5
    boxes = [
        [0.0, size / 2, t, size / 2, 0.0, h],
        [size, size / 2, t, size / 2, 0.0, h],
        [size / 2, 0.0, size / 2, t, 0.0, h],
        [size / 2, size, size / 2, t, 0.0, h],
    ]
    for _ in range(n_furniture):
        boxes.append(
            [
                rng.uniform(1.5, size - 1.5),
                rng.uniform(1.5, size - 1.5),
                rng.uniform(0.1, 0.6),
                rng.uniform(0.1, 0.6),
                rng.uniform(-np.pi, np.pi),
                rng.uniform(0.3, 2.0),
            ]
        )
    boxes = np.asarray(boxes, np.float32)
    kind = np.array([WALL] * 4 + [FURNITURE] * n_furniture, np.int8)
    bounds = np.array([-t, -t, size + t, size + t], np.float32)
    grid, origin = rasterize_boxes(boxes, bounds)
    return Scene("office", seed, boxes, kind, bounds, grid, origin)


def free_poses(scene: Scene, n: int, rng: np.random.Generator, clearance: float = 0.4):
    """[n, 3] random (x, y, yaw) whose disc of radius `clearance` is free in scene.grid."""
    from scipy import ndimage

    cells = int(np.ceil(clearance / scene.grid_resolution))
    free = ~ndimage.binary_dilation(scene.grid, iterations=cells)
    ii, jj = np.nonzero(free)
    pick = rng.choice(len(ii), size=n, replace=False)
    xy = scene.cell_to_world(np.stack([ii[pick], jj[pick]], axis=1))
    yaw = rng.uniform(-np.pi, np.pi, size=n)
    return np.concatenate([xy, yaw[:, None]], axis=1).astype(np.float32)


def starts_for(scenes, seed: int) -> jnp.ndarray:
    rng = np.random.default_rng(seed)
    return jnp.asarray(np.concatenate([free_poses(s, 1, rng) for s in scenes]))
