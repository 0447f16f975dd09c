"""The evaluated cohort: routes selected as the paper selected M50.

The paper's M50 was 50 episodes chosen from 264 candidates for their *observed* Outbound
history. `pilot_select` does the same with the policy actually evaluated (any policy, remote
included): every candidate's Outbound is walked `pilots` times by that policy on random streams
of their own (rtnav.evaluation.row_streams.PILOT_STREAM + j, independent of the evaluation's
Outbound, as a history is), and the cohort is the candidates with the most pilot successes
(then the smallest mean final distance, then pool order). `rtnav eval --cohort selected` (the
default) evaluates this cohort and records the pilot in the run's cohort.json.

`select_cohort` is the former rule, kept by name (`--cohort route_factor`) because the
surrogate's parameters were fitted on it: the `episodes` routes with the lowest surrogate
difficulty factor (`route_factor_z`, the surrogate's private per-route hazard) among
`episodes x candidate_ratio` candidates. It selects by a quantity only the surrogate has.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from rtnav.envs.episodes import Episode
from rtnav.envs.scenes.scene import Scene
from rtnav.evaluation.episode_pool import episode_pool
from rtnav.evaluation.row_streams import PILOT_STREAM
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
    pilot: dict[str, Any] | None = field(default=None)

    def describe(self) -> dict[str, Any]:
        z = self.route_z
        out = {
            "rule": "route_factor" if self.pilot is None else "pilot",
            "episodes": len(self.episodes),
            "candidates": int(z.shape[0]),
            "episode_ids": [int(e.episode_id) for e in self.episodes],
            "scene_seeds": sorted({int(e.scene_seed) for e in self.episodes}),
            "cohort_route_z_max": float(z[self.chosen].max()),
            "reverse_route_z_mean": float(np.mean([episode_route_z(r) for r in self.reverse])),
        }
        if self.pilot is not None:
            out["pilot"] = self.pilot
        return out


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


def pilot_select(
    run_outbound: Callable[[list[Episode], int], dict[str, np.ndarray]],
    pool: list[Episode],
    episodes: int,
    pilots: int = 1,
    batch: int = 16,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The `episodes` candidates of `pool` the policy under test walks best.

    run_outbound(batch of episodes, stream) -> columns success [b] bool, distance [b] m,
    infrastructure_failure [b] bool (rtnav.evaluation.runner.run_outbound with the engine,
    scenes and seed bound): one pilot Outbound of each episode on that random stream.
    Pilot j runs on stream PILOT_STREAM + j. A pilot that ended as an infrastructure failure
    tells nothing and is left out of its candidate's counts; a candidate without a valid pilot
    ranks last. Rank: success rate (descending), mean final distance (ascending), pool order.
    Returns (chosen [N] pool indices in rank order, the record cohort.json stores)."""
    if not 1 <= episodes <= len(pool):
        raise ValueError(f"need 1 <= episodes <= candidates, got {episodes} and {len(pool)}")
    if pilots < 1 or batch < 1:
        raise ValueError(f"pilots and batch must be >= 1, got {pilots} and {batch}")
    c = len(pool)
    wins = np.zeros(c, np.int64)
    valid = np.zeros(c, np.int64)
    dist = np.zeros(c, np.float64)
    for j in range(pilots):
        for i in range(0, c, batch):
            cols = run_outbound(pool[i : i + batch], PILOT_STREAM + j)
            ok = ~np.asarray(cols["infrastructure_failure"], bool)
            sl = slice(i, i + len(ok))
            wins[sl] += np.asarray(cols["success"], bool) & ok
            valid[sl] += ok
            dist[sl] += np.where(ok, np.asarray(cols["distance"], np.float64), 0.0)
    rate = np.where(valid > 0, wins / np.maximum(valid, 1), -1.0)
    mean_dist = np.where(valid > 0, dist / np.maximum(valid, 1), np.inf)
    chosen = np.lexsort((np.arange(c), mean_dist, -rate))[:episodes]
    record = {
        "rule": "the most pilot Outbound successes of the policy under test, then the smallest "
        "mean final distance, then pool order",
        "pilots": pilots,
        "streams": [PILOT_STREAM + j for j in range(pilots)],
        "candidates": [
            {
                "episode_id": int(e.episode_id),
                "successes": int(wins[k]),
                "valid_pilots": int(valid[k]),
                "mean_final_distance_m": None if valid[k] == 0 else float(mean_dist[k]),
            }
            for k, e in enumerate(pool)
        ],
        "chosen_episode_ids": [int(pool[k].episode_id) for k in chosen],
        "chosen_success_rate_min": float(rate[chosen].min()),
        "candidates_success_rate_mean": float(np.mean(rate[valid > 0])) if valid.any() else None,
    }
    return chosen, record


def pilot_cohort(
    run_outbound: Callable[[list[Episode], int], dict[str, np.ndarray]],
    family: str,
    episodes: int,
    seed: int,
    candidate_ratio: float = PAPER_CANDIDATE_RATIO,
    pilots: int = 1,
    batch: int = 16,
) -> Cohort:
    """The pilot-selected cohort of a `family` pool of episodes x candidate_ratio candidates
    (see pilot_select), easiest first."""
    candidates = max(episodes, int(round(episodes * candidate_ratio)))
    pool, scenes = episode_pool(family, candidates, seed)
    chosen, record = pilot_select(run_outbound, pool, episodes, pilots, batch)
    cohort = [pool[i] for i in chosen]
    reverse = [e.reverse(scenes[e.scene_seed], seed) for e in cohort]
    used = {e.scene_seed for e in cohort}
    z = np.array([episode_route_z(e) for e in pool])
    return Cohort(cohort, reverse, {s: scenes[s] for s in used}, z, chosen, record)


COHORT_FILE = "cohort.json"
"""The run directory's record of how its cohort was chosen (pilot_select's record)."""


def outbound_walk(
    engine,
    scenes: dict[int, Scene],
    seed: int,
    size: int,
    progress: Callable[[int], None] | None = None,
) -> Callable[[list[Episode], int], dict[str, np.ndarray]]:
    """pilot_select's run_outbound for `engine` (the policy and body under test): the
    Outbound alone of a batch of at most `size` episodes on a random stream, rows keyed by
    (seed, episode id, stream) (rtnav.evaluation.runner.run_outbound)."""
    from rtnav.evaluation.runner import run_outbound

    def walk(batch: list[Episode], stream: int) -> dict[str, np.ndarray]:
        # A short last batch is padded with copies of its last episode (their rows are
        # dropped) so every batch shares one compiled Outbound: each row's draws are its
        # own, so the padding changes no other row.
        padded = batch + [batch[-1]] * (size - len(batch))
        cols = run_outbound(engine, padded, scenes, seed, stream, progress)
        return {k: v[: len(batch)] for k, v in cols.items()}

    return walk


def pilot_pool(
    engine,
    family: str,
    episodes: int,
    seed: int,
    pilots: int,
    run_dir: Path,
    progress: Callable[[int], None] | None = None,
) -> tuple[list[Episode], dict[int, Scene]]:
    """The pilot-selected cohort of a run as its episode pool (rank order) and scenes.

    The pilot Outbounds run with `engine` (the evaluation's policy and body) in batches of
    min(engine.runner.batch_episodes, episodes) rows, rows keyed by (seed, episode id,
    PILOT_STREAM + j); the record goes to run_dir/cohort.json. A run directory that already
    holds cohort.json (a resumed run: its settings were checked) reuses the recorded choice
    instead of piloting again."""
    from rtnav.evaluation.results import write_json

    candidates = max(episodes, int(round(episodes * PAPER_CANDIDATE_RATIO)))
    pool, scenes = episode_pool(family, candidates, seed)
    saved = run_dir / COHORT_FILE
    if saved.exists():
        ids = json.loads(saved.read_text())["chosen_episode_ids"]
        index = {int(e.episode_id): k for k, e in enumerate(pool)}
        chosen = np.array([index[int(i)] for i in ids])
    else:
        # The evaluation's first batch has this many rows: the pilot shares its compile.
        size = min(engine.runner.batch_episodes, episodes)
        walk = outbound_walk(engine, scenes, seed, size, progress)
        chosen, record = pilot_select(walk, pool, episodes, pilots, size)
        record.update({"family": family, "seed": seed, "candidate_ratio": PAPER_CANDIDATE_RATIO})
        write_json(saved, record)
    cohort = [pool[i] for i in chosen]
    return cohort, {s: scenes[s] for s in {e.scene_seed for e in cohort}}
