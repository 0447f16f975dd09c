"""The episodes of an evaluation: procedural scenes of one family, a few episodes each."""

from __future__ import annotations

from rtnav.envs.episodes import Episode, scene_episodes
from rtnav.envs.scenes import FAMILIES, make_scene
from rtnav.envs.scenes.scene import Scene

EPISODES_PER_SCENE = 4


def episode_pool(
    family: str, count: int, seed: int, per_scene: int = EPISODES_PER_SCENE
) -> tuple[list[Episode], dict[int, Scene]]:
    """`count` Outbound episodes over scenes seed*10000 + 0, 1, ... of `family`.

    Returns the episodes and their scenes by scene seed. Deterministic in (family, count, seed).
    """
    if family not in FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; choose from {', '.join(FAMILIES)}")
    if count < 1:
        raise ValueError(f"the number of episodes must be >= 1, got {count}")
    episodes: list[Episode] = []
    scenes: dict[int, Scene] = {}
    k = 0
    while len(episodes) < count:
        scene_seed = seed * 10000 + k
        scene = make_scene(family, scene_seed)
        scenes[scene_seed] = scene
        n = min(per_scene, count - len(episodes))
        episodes += scene_episodes(scene, n, seed, first_id=2 * len(episodes))
        k += 1
    return episodes, scenes


def episodes_from_file(
    path, family: str, convention: str = "habitat"
) -> tuple[list[Episode], dict[int, Scene]]:
    """The Outbound episodes of a VLN-CE file (even ids; odd ids are reverse episodes, which
    the runner derives itself) and their procedural scenes. Every episode must belong to
    `family`, the run's scene family."""
    from rtnav.envs.vlnce import read_vlnce

    if family not in FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; choose from {', '.join(FAMILIES)}")
    episodes = [e for e in read_vlnce(path, convention=convention) if e.episode_id % 2 == 0]
    if not episodes:
        raise ValueError(f"{path}: no Outbound (even-id) episodes")
    for e in episodes:
        if e.family != family:
            raise ValueError(
                f"{path}: episode {e.episode_id} is in scene family {e.family!r}, "
                f"not the run's {family!r}"
            )
    scenes = {e.scene_seed: make_scene(family, e.scene_seed) for e in episodes}
    return episodes, scenes
