"""One scene's share of a candidate pool, in a function light enough for worker processes
(imports only the scene and episode generators)."""

from __future__ import annotations

from rtnav.envs.episodes import Episode, scene_episodes
from rtnav.envs.scenes import make_scene
from rtnav.envs.scenes.scene import Scene


def scene_share(
    family: str, pool_seed: int, k: int, count: int, first_id: int
) -> tuple[Scene, list[Episode]]:
    """Scene k of a pool (seed pool_seed * 10000 + k) and its `count` episodes, ids from
    first_id: exactly what rtnav.evaluation.episode_pool.episode_pool draws for that scene."""
    scene = make_scene(family, pool_seed * 10000 + k)
    return scene, scene_episodes(scene, count, pool_seed, first_id=first_id)
