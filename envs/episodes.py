"""Navigation episodes: start pose, goal, reference path and instruction in one scene.

An episode's start and goal lie in the scene's free space for a 0.30 m disc robot, between
`min_dist` and `max_dist` metres apart by geodesic distance (the length of the shortcut
reference path). The reference path is the shortest 8-connected path on the inflated grid,
shortcut along free lines of sight and resampled to waypoints at most 1 m apart. One Dijkstra
field per start gives every goal's geodesic distance (to sample the distance band) and its
shortest-path tree, whose paths cost the same as `planning.astar`'s and come cheaper than
one A* per tried goal. Episodes are numbered 0, 2, 4, ...; the reverse of episode n is n ^ 1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from rtnav.envs.instructions import InstructionConfig, route_instruction
from rtnav.envs.planning import (
    NavGrid,
    PlanningConfig,
    geodesic_field,
    grid_graph,
    nav_grid,
    simplify,
    tree_path,
)
from rtnav.envs.scenes.scene import Scene

# Octile paths are at most this factor longer than the straight line they approximate, so a
# goal whose octile distance exceeds max_dist by more than this cannot shortcut into range.
_OCTILE_STRETCH = math.sqrt(4.0 - 2.0 * math.sqrt(2.0))


@dataclass(frozen=True)
class EpisodeConfig:
    """Defaults of episode sampling (paper: success radius 3.0 m; R2R-like 8-20 m routes)."""

    min_dist: float = 8.0  # metres, shortest geodesic start-goal distance
    max_dist: float = 20.0  # metres, longest geodesic start-goal distance
    goal_radius: float = 3.0  # metres, success radius around the goal
    max_tries: int = 64  # start cells tried before the request counts as impossible
    goals_per_start: int = 4  # goal cells tried from one start before drawing a new start
    start_yaw_noise_deg: float = 0.0  # start yaw = first leg heading + U(-noise, noise)
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    instructions: InstructionConfig = field(default_factory=InstructionConfig)


def wrap_yaw(yaw: float) -> np.float32:
    """yaw (rad) -> float32 in (-pi, pi], the one representative every Episode stores.

    Wrapping is done in float32 terms (float32(pi) lies above pi), so a yaw read back from its
    own quaternion lands on the same float32; |yaw| < 1e-12 reads as 0.
    """
    y = math.remainder(float(yaw), 2.0 * math.pi)
    if y <= -math.pi:  # remainder keeps -pi; the range is half-open
        y += 2.0 * math.pi
    if abs(y) < 1e-12:
        return np.float32(0.0)
    v = np.float32(y)
    if float(v) > math.pi:
        v = np.float32(float(v) - 2.0 * math.pi)
    elif float(v) <= -math.pi:
        v = np.float32(float(v) + 2.0 * math.pi)
    return v


def _heading(path: np.ndarray) -> float:
    """Yaw (rad, CCW from +x) of the first non-zero segment of path [W, 2]."""
    d = np.diff(np.asarray(path, dtype=np.float64), axis=0)
    k = int(np.argmax(np.linalg.norm(d, axis=1) > 0))
    return float(math.atan2(d[k, 1], d[k, 0]))


@dataclass(frozen=True, eq=False)
class Episode:
    """One navigation episode.

    start: [3] float32 (x, y, yaw) metres / radians, yaw CCW from +x, wrapped by `wrap_yaw`.
    goal: [2] float32 (x, y) metres, equal to path[-1].
    path: [W, 2] float32 reference waypoints, metres; path[0] = start[:2].
    geodesic_distance: metres along the reference path.
    instruction: English route instruction; reverse_instruction: the instruction of
        `reverse()` ("" when unknown, e.g. read from a file without one).
    scene_id: names the scene in episode files; family and scene_seed rebuild it.
    """

    episode_id: int
    trajectory_id: int
    scene_id: str
    family: str
    scene_seed: int
    start: np.ndarray
    goal: np.ndarray
    path: np.ndarray
    geodesic_distance: float
    instruction: str
    reverse_instruction: str = ""
    goal_radius: float = 3.0

    def __post_init__(self) -> None:
        path = np.asarray(self.path, dtype=np.float32)
        if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 2:
            raise ValueError(
                f"episode {self.episode_id}: path must be [W >= 2, 2], got {path.shape}"
            )
        object.__setattr__(self, "path", path)
        start = np.array(self.start, dtype=np.float64).reshape(3)
        start32 = np.array([start[0], start[1], 0.0], dtype=np.float32)
        start32[2] = wrap_yaw(start[2])
        object.__setattr__(self, "start", start32)
        object.__setattr__(self, "goal", np.asarray(self.goal, dtype=np.float32).reshape(2))
        for name in ("path", "start", "goal"):
            getattr(self, name).setflags(write=False)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Episode):
            return NotImplemented
        return (
            self.episode_id == other.episode_id
            and self.trajectory_id == other.trajectory_id
            and self.scene_id == other.scene_id
            and self.family == other.family
            and self.scene_seed == other.scene_seed
            and np.array_equal(self.start, other.start)
            and np.array_equal(self.goal, other.goal)
            and np.array_equal(self.path, other.path)
            and self.geodesic_distance == other.geodesic_distance
            and self.instruction == other.instruction
            and self.reverse_instruction == other.reverse_instruction
            and self.goal_radius == other.goal_radius
        )

    __hash__ = None  # type: ignore[assignment]

    @property
    def num_waypoints(self) -> int:
        return int(self.path.shape[0])

    def reverse(self, scene: Scene | None = None, seed: int = 0) -> Episode:
        """The same route walked backwards: reversed path, start yaw along its first leg.

        reverse().reverse() equals the episode when its start yaw faces along its path (no
        start yaw noise).

        Its instruction is `reverse_instruction`; when that is empty a scene must be given and
        a fresh one is generated from the reversed path (phrasing drawn with `seed`).
        """
        path = self.path[::-1].copy()
        yaw = _heading(path)
        text = self.reverse_instruction
        if not text:
            if scene is None:
                raise ValueError(
                    f"episode {self.episode_id} has no reverse instruction; pass its scene"
                )
            text = route_instruction(scene, path, yaw, np.random.default_rng(seed))
        return replace(
            self,
            episode_id=self.episode_id ^ 1,
            trajectory_id=self.trajectory_id ^ 1,
            start=np.array([path[0, 0], path[0, 1], yaw], dtype=np.float32),
            goal=path[-1],
            path=path,
            instruction=text,
            reverse_instruction=self.instruction,
        )


def scene_id_of(family: str, seed: int) -> str:
    """The scene_id our episodes carry for a procedural scene."""
    return f"rtnav/{family}/{seed}"


class _Sampler:
    """Draws episodes in one scene; builds the inflated grid and its graph once."""

    def __init__(self, scene: Scene, config: EpisodeConfig) -> None:
        self.scene = scene
        self.config = config
        self.nav: NavGrid = nav_grid(scene, config.planning)
        self.graph = grid_graph(self.nav.free, self.nav.resolution)
        self.free_cells = np.flatnonzero(self.nav.free.ravel())

    def sample(
        self, rng: np.random.Generator, min_dist: float, max_dist: float, episode_id: int
    ) -> Episode:
        cfg, nav, scene = self.config, self.nav, self.scene
        w = nav.shape[1]
        if self.free_cells.size:
            for _ in range(cfg.max_tries):
                s = int(self.free_cells[rng.integers(self.free_cells.size)])
                start = (s // w, s % w)
                dist, parent = geodesic_field(
                    self.graph, nav.shape, start, limit=max_dist * _OCTILE_STRETCH
                )
                band = np.flatnonzero((dist.ravel() >= min_dist) & np.isfinite(dist.ravel()))
                for _ in range(min(cfg.goals_per_start, band.size)):
                    g = int(band[rng.integers(band.size)])
                    plan = simplify(nav, tree_path(parent, (g // w, g % w)), cfg.planning)
                    if min_dist <= plan.length <= max_dist:
                        return self._episode(rng, plan.waypoints, plan.length, episode_id)
        raise ValueError(
            f"no start/goal pair {min_dist:g}-{max_dist:g} m apart (geodesic) found in "
            f"{scene.family} scene seed {scene.seed} after {cfg.max_tries} starts"
        )

    def _episode(
        self, rng: np.random.Generator, path: np.ndarray, length: float, episode_id: int
    ) -> Episode:
        cfg, scene = self.config, self.scene
        path32 = path.astype(np.float32)
        noise = math.radians(cfg.start_yaw_noise_deg)
        # Heading from the stored float32 path, so reverse().reverse() gives this yaw back.
        yaw = _heading(path32) + (float(rng.uniform(-noise, noise)) if noise > 0 else 0.0)
        reverse = path32[::-1]
        # Phrasing draws from its own stream, so template changes never move the geometry.
        words = np.random.default_rng(int(rng.integers(2**63)))
        text = route_instruction(scene, path32, yaw, words, cfg.instructions)
        back = route_instruction(scene, reverse, _heading(reverse), words, cfg.instructions)
        return Episode(
            episode_id=episode_id,
            trajectory_id=episode_id,
            scene_id=scene_id_of(scene.family, scene.seed),
            family=scene.family,
            scene_seed=int(scene.seed),
            start=np.array([path32[0, 0], path32[0, 1], yaw], dtype=np.float32),
            goal=path32[-1],
            path=path32,
            geodesic_distance=float(length),
            instruction=text,
            reverse_instruction=back,
            goal_radius=cfg.goal_radius,
        )


def _check_range(min_dist: float, max_dist: float) -> None:
    if not (min_dist > 0 and max_dist >= min_dist and math.isfinite(max_dist)):
        raise ValueError(f"need 0 < min_dist <= max_dist < inf, got {min_dist} and {max_dist}")


def make_episode(
    scene: Scene,
    rng: np.random.Generator | int,
    min_dist: float = 8.0,
    max_dist: float = 20.0,
    *,
    episode_id: int = 0,
    config: EpisodeConfig = EpisodeConfig(),
) -> Episode:
    """One episode in scene with geodesic start-goal distance in [min_dist, max_dist] metres.

    rng: a numpy Generator (advanced) or an int seed. Same scene and seed, same episode.
    Raises ValueError when no such start/goal pair is found within config.max_tries starts.
    """
    _check_range(min_dist, max_dist)
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    return _Sampler(scene, config).sample(gen, min_dist, max_dist, episode_id)


def scene_episodes(
    scene: Scene,
    count: int,
    seed: int,
    *,
    first_id: int = 0,
    config: EpisodeConfig = EpisodeConfig(),
) -> list[Episode]:
    """count episodes in one scene, ids first_id, first_id + 2, ...; drawn with seed."""
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    if first_id % 2:
        raise ValueError(f"first_id must be even (odd ids are reverse episodes), got {first_id}")
    _check_range(config.min_dist, config.max_dist)
    sampler = _Sampler(scene, config)
    rng = np.random.default_rng([int(seed), int(scene.seed)])
    return [
        sampler.sample(rng, config.min_dist, config.max_dist, first_id + 2 * k)
        for k in range(count)
    ]


def make_episodes(
    scene_family: str,
    scene_seeds: Sequence[int],
    per_scene: int,
    seed: int,
    *,
    config: EpisodeConfig = EpisodeConfig(),
) -> list[Episode]:
    """per_scene episodes in each procedural scene `make_scene(scene_family, s)`.

    A scene's episodes depend only on (scene_family, s, seed, per_scene), not on the other
    scenes of the batch; ids run 0, 2, 4, ... over the whole batch.
    """
    from rtnav.envs.scenes import make_scene  # the generator lives beside the Scene record

    out: list[Episode] = []
    for s in scene_seeds:
        scene = make_scene(scene_family, int(s))
        out += scene_episodes(scene, per_scene, seed, first_id=2 * len(out), config=config)
    return out
