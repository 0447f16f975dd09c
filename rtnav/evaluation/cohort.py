"""The evaluated cohort: routes selected as the paper selected M50.

The paper's M50 was 50 episodes chosen from 264 candidates for historical Outbound
reliability. With the behavioural surrogate, the analogue of that history is each route's
difficulty factor (`route_factor_z`, fixed per route, independent of every parameter): the
cohort is the `episodes` routes with the lowest factor among `episodes x candidate_ratio`
candidates. `rtnav eval --cohort selected` (the default) evaluates this cohort, `--cohort all`
the unselected pool; the surrogate was calibrated on the selected one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax.numpy as jnp
import numpy as np

from rtnav.envs.episodes import Episode
from rtnav.envs.scenes.scene import Scene
from rtnav.evaluation.episode_pool import episode_pool
from rtnav.policies import path_geometry as pg
from rtnav.policies.surrogate import SurrogateConfig, route_factor_z

PAPER_CANDIDATE_RATIO = 264 / 50
"""Candidates per cohort episode: M50 was 50 episodes selected from 264 candidates."""


@dataclass(frozen=True)
class Cohort:
    """Selected forward routes, their reverse episodes, and the selection's record.

    route_z: [C] difficulty factors (standard normal) of all candidates, in pool order;
    chosen: [N] indices of the cohort in the candidate pool, easiest first.
    """

    episodes: list[Episode]
    reverse: list[Episode]
    scenes: dict[int, Scene]
    route_z: np.ndarray
    chosen: np.ndarray

    def describe(self) -> dict[str, Any]:
        z = self.route_z
        return {
            "episodes": len(self.episodes),
            "candidates": int(z.shape[0]),
            "episode_ids": [int(e.episode_id) for e in self.episodes],
            "scene_seeds": sorted({int(e.scene_seed) for e in self.episodes}),
            "cohort_route_z_max": float(z[self.chosen].max()),
            "reverse_route_z_mean": float(np.mean([episode_route_z(r) for r in self.reverse])),
        }


def episode_route_z(episode: Episode, config: SurrogateConfig | None = None) -> float:
    """The surrogate's difficulty factor z of a route (as it computes it when walking it)."""
    c = config or SurrogateConfig()
    path = jnp.asarray(episode.path, jnp.float32)
    line = pg.polyline(path, jnp.ones(path.shape[:1], bool))
    return float(route_factor_z(line, jnp.asarray(episode.goal, jnp.float32), c.route_seed))


def select_cohort(
    family: str,
    episodes: int,
    seed: int,
    candidates: int,
    config: SurrogateConfig | None = None,
) -> Cohort:
    """The `episodes` easiest routes (lowest route factor) of a `candidates`-episode pool."""
    if not 1 <= episodes <= candidates:
        raise ValueError(f"need 1 <= episodes <= candidates, got {episodes} and {candidates}")
    pool, scenes = episode_pool(family, candidates, seed)
    z = np.array([episode_route_z(e, config) for e in pool])
    chosen = np.argsort(z, kind="stable")[:episodes]
    cohort = [pool[i] for i in chosen]
    reverse = [e.reverse(scenes[e.scene_seed], seed) for e in cohort]
    used = {e.scene_seed for e in cohort}
    return Cohort(cohort, reverse, {s: scenes[s] for s in used}, z, chosen)


def selected_pool(
    family: str, episodes: int, seed: int, candidate_ratio: float = PAPER_CANDIDATE_RATIO
) -> tuple[list[Episode], dict[int, Scene]]:
    """The selected cohort as an episode pool (easiest first) and the scenes it uses."""
    candidates = max(episodes, int(round(episodes * candidate_ratio)))
    c = select_cohort(family, episodes, seed, candidates)
    return c.episodes, c.scenes
