"""The study's cohorts, the paper's way: a performance-independent pilot pool, and an M-cohort
chosen from a larger candidate pool for Outbound reliability (M50 was 50 of 264 candidates).

Per scene family f (index i in the plan): candidates come from rtnav.evaluation.episode_pool's
procedural pool with pool seed `seed * 100 + i` and the pilot from an unselected pool with seed
`seed * 100 + 50 + i` (distinct scene seeds, pool_seed * 10000 + k, across every pool). The
cohort is, by default (`StudyConfig.cohort = "selected"`), the `per_family` candidates whose
pilot Outbounds the policy under test walked best, as the paper chose M50 by observed Outbound
history (`rtnav.evaluation.cohort.pilot_select`: pilot j of a candidate on random stream
PILOT_STREAM + j, rows keyed by the family's pool seed and the candidate's id; the record keeps
every candidate's pilots). `"route_factor"` keeps the former rule by name: the candidates with
the lowest surrogate route factor, easiest first (the cohort the surrogate was fitted on).
Families are interleaved (one episode of each
in turn) so every batch holds every family and all batches share one compiled shape.

Episode ids are renumbered over the study (cohort 0, 2, 4, ...; the pilot after it; reverse
episodes odd) because each family's pool numbers its own from 0; the record keeps each
episode's source (family, pool seed, id in its pool).
"""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.envs.episodes import Episode
from rtnav.envs.scenes.scene import Scene
from rtnav.evaluation.cohort import pilot_select
from rtnav.evaluation.episode_pool import EPISODES_PER_SCENE
from rtnav.policies import path_geometry as pg
from rtnav.policies.surrogate import SurrogateConfig, route_factor_z
from rtnav.reproduce.pool_jobs import scene_share
from rtnav.reproduce.study_plan import StudyConfig

MAX_SCENES_PER_POOL = 10000  # scene seeds pool_seed * 10000 + k stay distinct across pools


def pool_seed(seed: int, family_index: int, pilot: bool) -> int:
    """The procedural pool seed of a family's candidates (or pilot)."""
    return seed * 100 + (50 if pilot else 0) + family_index


def _shares(count: int) -> list[tuple[int, int, int]]:
    """(scene k, episodes, first id) of each scene of a `count`-episode pool."""
    out, done, k = [], 0, 0
    while done < count:
        n = min(EPISODES_PER_SCENE, count - done)
        out.append((k, n, 2 * done))
        done += n
        k += 1
    return out


def candidate_pool(
    family: str, count: int, seed: int, executor: Executor | None = None
) -> tuple[list[Episode], dict[int, Scene]]:
    """rtnav.evaluation.episode_pool.episode_pool(family, count, seed), scene by scene, on
    `executor`'s worker processes (None: in this process). Same episodes, same order."""
    if count < 1:
        raise ValueError(f"a pool needs >= 1 episode, got {count}")
    shares = _shares(count)
    if len(shares) > MAX_SCENES_PER_POOL:
        raise ValueError(f"{count} episodes need more than {MAX_SCENES_PER_POOL} scenes per pool")
    args = [(family, seed, k, n, first) for k, n, first in shares]
    if executor is None:
        results = [scene_share(*a) for a in args]
    else:
        results = list(executor.map(scene_share, *zip(*args, strict=True), chunksize=4))
    episodes = [e for _, eps in results for e in eps]
    scenes = {s.seed: s for s, _ in results}
    return episodes, scenes


def pool_executor(workers: int) -> Executor | None:
    """A process pool of `workers` (None for 1). Spawned, not forked: the parent holds JAX
    state that must not be forked."""
    if workers <= 1:
        return None
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))


def route_z(episodes: list[Episode], config: SurrogateConfig | None = None) -> np.ndarray:
    """[N] surrogate route factors, equal to rtnav.evaluation.cohort.episode_route_z per episode
    (the factor reads only a route's first waypoint and goal), in one vectorised call."""
    c = config or SurrogateConfig()
    if not episodes:
        return np.zeros((0,), np.float32)
    starts = jnp.asarray(np.stack([e.path[0] for e in episodes]), jnp.float32)
    goals = jnp.asarray(np.stack([e.goal for e in episodes]), jnp.float32)

    def one(start, goal):
        line = pg.polyline(jnp.stack([start, goal]), jnp.ones((2,), bool))
        return route_factor_z(line, goal, c.route_seed)

    return np.asarray(jax.jit(jax.vmap(one))(starts, goals))


@dataclass(frozen=True)
class StudyCohorts:
    """The cohort (interleaved forward episodes), its reverse routes, the pilot, their scenes by
    seed, and the JSON-able record of how they were chosen."""

    cohort: list[Episode]
    reverse: list[Episode]
    pilot: list[Episode]
    scenes: dict[int, Scene]
    record: dict


def _interleave(groups: list[list]) -> list:
    n = max(len(g) for g in groups)
    return [g[i] for i in range(n) for g in groups if i < len(g)]


def _renumber(episodes: list[Episode], first: int) -> list[Episode]:
    return [
        replace(e, episode_id=2 * (first + j), trajectory_id=2 * (first + j))
        for j, e in enumerate(episodes)
    ]


def _describe(e: Episode, source: Episode, seed: int, z: float | None) -> dict:
    return {
        "episode_id": int(e.episode_id),
        "family": e.family,
        "scene_seed": int(e.scene_seed),
        "pool_seed": seed,
        "pool_episode_id": int(source.episode_id),
        "route_z": None if z is None else float(z),
        "geodesic_m": float(e.geodesic_distance),
    }


Walker = Callable[[dict[int, Scene], int], Callable[[list[Episode], int], dict]]
"""walker(scenes, seed) -> pilot_select's run_outbound for a family's candidates: the policy
under test's Outbound of a batch on a random stream, rows keyed by (seed, episode id, stream)
(rtnav.evaluation.cohort.outbound_walk with the study's engine bound)."""


def _choose(config: StudyConfig, pool, pool_scenes, seed_c: int, walker, saved: dict | None):
    """(chosen pool indices [per_family] in rank order, route factor per chosen episode or
    None, the family record's entries) by the plan's cohort rule; `saved`: the family's
    entries of an earlier cohorts.json of the same plan, whose choice is kept."""
    per_fam = config.per_family
    if config.cohort == "route_factor":
        z = route_z(pool)
        chosen = np.argsort(z, kind="stable")[:per_fam]
        return (
            chosen,
            [float(z[j]) for j in chosen],
            {
                "rule": "lowest surrogate route factor",
                "candidate_route_z": [float(v) for v in z],
                "cohort_route_z_max": float(z[chosen].max()),
                "candidate_route_z_mean": float(z.mean()),
            },
        )
    if saved is not None:
        keep = (
            "rule",
            "pilot_outbounds",
            "cohort_pilot_success_min",
            "candidate_pilot_success_mean",
        )
        return np.asarray(saved["chosen"], int), [None] * per_fam, {k: saved[k] for k in keep}
    if walker is None:
        raise ValueError("a selected cohort needs the policy under test to walk its pilots")
    walk = walker(pool_scenes, seed_c)
    chosen, record = pilot_select(walk, pool, per_fam, config.cohort_pilots, config.batch_size)
    return (
        chosen,
        [None] * len(chosen),
        {
            "rule": record["rule"],
            "pilot_outbounds": record,
            "cohort_pilot_success_min": record["chosen_success_rate_min"],
            "candidate_pilot_success_mean": record["candidates_success_rate_mean"],
        },
    )


def _pools(config: StudyConfig, executor, walker: Walker | None = None, saved: dict | None = None):
    """Per family: the chosen candidates and the pilot as (episode, pool seed, route factor
    or None) lists, the family's record, and the scenes the chosen and pilot episodes use."""
    n_cand = config.candidates_per_family
    n_pilot = config.pilot_size // len(config.families)
    chosen_by_family, pilot_by_family, families = [], [], {}
    scenes: dict[int, Scene] = {}
    for i, family in enumerate(config.families):
        seed_c = pool_seed(config.seed, i, pilot=False)
        pool, pool_scenes = candidate_pool(family, n_cand, seed_c, executor)
        mine = None if saved is None else saved["families"][family]
        chosen, zs, how = _choose(config, pool, pool_scenes, seed_c, walker, mine)
        chosen_by_family.append([(pool[j], seed_c, z) for j, z in zip(chosen, zs, strict=True)])
        scenes.update({pool[j].scene_seed: pool_scenes[pool[j].scene_seed] for j in chosen})
        fam = {
            "candidate_pool_seed": seed_c,
            "candidates": n_cand,
            "chosen": [int(j) for j in chosen],
            **how,
        }
        if n_pilot:
            seed_p = pool_seed(config.seed, i, pilot=True)
            pilot, pilot_scenes = candidate_pool(family, n_pilot, seed_p, executor)
            pilot_by_family.append([(e, seed_p, None) for e in pilot])
            scenes.update(pilot_scenes)
            fam.update(pilot_pool_seed=seed_p, pilot=n_pilot)
        families[family] = fam
    return chosen_by_family, pilot_by_family, families, scenes


def default_workers(scenes: int) -> int:
    """Processes for `scenes` scene shares: one per ~16 scenes, at most the CPUs (<= 16); a
    small pool is generated in this process (spawning workers costs seconds)."""
    return max(1, min(os.cpu_count() or 1, 16, math.ceil(scenes / 16)))


def build_cohorts(
    config: StudyConfig, walker: Walker | None = None, saved: dict | None = None
) -> StudyCohorts:
    """The pilot pool and the M-cohort of every family of the plan (module docstring);
    walker walks the candidates' pilot Outbounds (needed by the "selected" rule unless
    `saved`, an earlier cohorts.json of the same plan, already holds the choice)."""
    n_pilot = config.pilot_size // len(config.families)
    scenes_needed = (
        len(config.families) * (config.candidates_per_family + n_pilot) / EPISODES_PER_SCENE
    )
    workers = config.workers or default_workers(int(scenes_needed))
    executor = pool_executor(workers)
    try:
        chosen_by_family, pilot_by_family, families, scenes = _pools(
            config, executor, walker, saved
        )
    finally:
        if executor is not None:
            executor.shutdown()
    cohort_src = _interleave(chosen_by_family)
    pilot_src = _interleave(pilot_by_family) if pilot_by_family else []
    cohort = _renumber([e for e, _, _ in cohort_src], 0)
    pilot = _renumber([e for e, _, _ in pilot_src], len(cohort))
    record = {
        "method": (
            "lowest surrogate route factor of candidates_per_family candidates per family"
            if config.cohort == "route_factor"
            else "the most pilot Outbound successes of the policy under test among "
            "candidates_per_family candidates per family (rtnav.evaluation.cohort.pilot_select)"
        ),
        "cohort_rule": config.cohort,
        "families": families,
        "cohort": [
            _describe(e, s, sd, z) for e, (s, sd, z) in zip(cohort, cohort_src, strict=True)
        ],
        "pilot": [_describe(e, s, sd, z) for e, (s, sd, z) in zip(pilot, pilot_src, strict=True)],
    }
    reverse = [e.reverse() for e in cohort]
    return StudyCohorts(cohort, reverse, pilot, scenes, record)
