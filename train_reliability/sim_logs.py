"""Simulated logs: reliability rows of one-shot relocalisations under a real log's sensor.

The tracker's rows (`collect`) are decisions of a robot that tracks its route: a fresh prior,
two candidates, a 360 deg scan; almost every registration there is right, and what goes
wrong is the route geometry. A real log's replay (rtnav.logs.replay) asks another question:
one registration from a drifted odometry prior against the nearest anchors of any earlier
pass, with the log's 180 deg sensor, where the registration itself often fails. A model that
is to score those rows without seeing any of them needs simulated rows of that kind. Here:

1. Routes: the Outbound paths of the episode pool (`episode_pool`) of each family and seed,
   walked in passes ("f" forward, "r" reverse; default "frf"), a scan every `step` m of path
   and `dt` s of clock, each pass with its own lateral offset (uniform within +-lateral,
   kept only where the navigation grid is free) and a smoothed heading jitter.
2. Scans: the log's sensor (num_beams beams over fov_deg, the log beam convention, no
   endpoint) cast by the simulated LiDAR (MJX rays against the scene; a quiet kinematic
   body placed at each pose), with range noise and dropout; no returns beyond the replay's
   range window, written as `no_return`.
3. Each walk is written as a CARMEN log and replayed by `replay_log` with the given replay
   settings, its own drift seed and a drift scale (see drift_min / drift_max), so the rows
   come from the replay's own code.
4. Rows in the training format (`rows.make_rows`): the replay's decision features, errors of
   the target's bearing and distance against the simulator (labels follow), config
   "sim_log", step = the revisit's scan. One rows file per batch of walks
   (`rows-<family>-<seed>-<batch>.parquet`): a killed collection resumes where it stopped.
"""

from __future__ import annotations

import json
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.envs.bodies.kinematic import KinematicBody, KinematicConfig
from rtnav.envs.episodes import Episode
from rtnav.envs.lidar import LidarConfig, scan
from rtnav.envs.lidar_logs import se2
from rtnav.envs.lidar_logs.carmen_write import write_carmen
from rtnav.envs.planning import nav_grid
from rtnav.envs.scenes.scene import Scene
from rtnav.envs.world import build_world
from rtnav.logs.replay import DEFAULT_REPLAY, ReplayConfig, replay_log
from rtnav.reliability.learned import FeatureSchema
from rtnav.tracking.tracker_features import FEATURE_SCHEMA_VERSION, decision_names
from rtnav.train_reliability.batches import batches, check_families, claim
from rtnav.train_reliability.rows import make_rows, write_rows

CONFIG_NAME = "sim_log"


@dataclass(frozen=True)
class SimLogConfig:
    """What to simulate. Distances in metres, angles in degrees, times in seconds."""

    families: tuple[str, ...] = ("office", "aliased", "degenerate", "cluttered")
    seeds: tuple[int, ...] = (200,)
    episodes: int = 16
    """Routes (walks) per family and seed."""
    batch_episodes: int = 8
    """Walks per rows file."""
    passes: str = "frf"
    step: float = 0.5
    dt: float = 2.5
    """s per scan: 0.2 m/s, so a pass of a route >= 12 m is a minute (revisits need 60 s)."""
    lateral: float = 0.25
    heading_jitter_deg: float = 8.0
    num_beams: int = 180
    fov_deg: float = 180.0
    range_noise: float = 0.02
    dropout: float = 0.02
    no_return: float = 81.83
    drift_min: float = 0.5
    drift_max: float = 8.0
    """Each walk's odometry drift is the replay's times a factor uniform in [drift_min,
    drift_max]: a walk is tens of metres, a real log hundreds, and the replay's random walk
    grows with the path; the range covers the priors a long log's revisits start from."""
    cast_batch: int = 64
    """Poses cast per compiled LiDAR call."""

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.batch_episodes < 1 or self.cast_batch < 1:
            raise ValueError("episodes, batch_episodes and cast_batch must be >= 1")
        if not self.families or not self.seeds:
            raise ValueError("need at least one family and seed")
        check_families(self.families)
        if len(self.passes) < 2 or set(self.passes) - {"f", "r"}:
            raise ValueError(f"passes must be >= 2 letters of f/r, got {self.passes!r}")
        if not (self.step > 0 and self.dt > 0 and self.lateral >= 0):
            raise ValueError("step and dt must be > 0 and lateral >= 0")
        if not 0.0 <= self.drift_min <= self.drift_max:
            raise ValueError("need 0 <= drift_min <= drift_max")
        if not 0.0 <= self.dropout < 1.0 or self.range_noise < 0:
            raise ValueError("dropout must be in [0, 1) and range_noise >= 0")

    def lidar(self, max_range: float) -> LidarConfig:
        """The log's sensor as the simulated LiDAR (the log beam convention)."""
        return LidarConfig(
            num_beams=self.num_beams, fov_deg=self.fov_deg, max_range=max_range,
            range_noise=self.range_noise, dropout=self.dropout, beam_endpoint=False,
            mount=(0.0, 0.0, LidarConfig.mount[2]),
        )  # fmt: skip


def _resample(path: np.ndarray, step: float) -> np.ndarray:
    """[M, 2] points every `step` m of arc length along the polyline path [W, 2], and its end."""
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    at = np.arange(0.0, s[-1], step)
    at = np.append(at, s[-1]) if s[-1] - at[-1] > 1e-3 * step else at
    return np.stack([np.interp(at, s, path[:, 0]), np.interp(at, s, path[:, 1])], axis=-1)


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    k = np.ones(width) / width
    return np.convolve(np.pad(x, (width // 2, width - 1 - width // 2), mode="edge"), k, "valid")


def walk(scene: Scene, episode: Episode, config: SimLogConfig, rng: np.random.Generator):
    """Poses [N, 3] (x, y, yaw) of the passes over the episode's path, a scan every step m."""
    free = nav_grid(scene).is_free
    base = _resample(np.asarray(episode.path, np.float64), config.step)
    out = []
    for p in config.passes:
        pts = base if p == "f" else base[::-1]
        ahead = np.diff(pts, axis=0, append=pts[-1:] + (pts[-1:] - pts[-2:-1]))
        tangent = np.arctan2(ahead[:, 1], ahead[:, 0])
        tangent = np.unwrap(tangent)
        normal = np.stack([-np.sin(tangent), np.cos(tangent)], axis=-1)
        shifted = pts + rng.uniform(-config.lateral, config.lateral) * normal
        xy = np.where(np.asarray(free(shifted))[:, None], shifted, pts)
        jitter = _smooth(rng.normal(0.0, np.deg2rad(config.heading_jitter_deg) * 2, len(pts)), 4)
        yaw = se2.wrap(_smooth(tangent, 3) + jitter)
        out.append(np.concatenate([xy, yaw[:, None]], axis=-1))
    return np.concatenate(out)


class Caster:
    """The log's sensor cast from poses in one scene (compiled once per scene geom count)."""

    def __init__(self, lidar: LidarConfig, batch: int):
        self.lidar, self.batch = lidar, batch
        self.body = KinematicBody(KinematicConfig(gain_noise=0.0, lin_noise=0.0, yaw_noise=0.0))
        body = self.body
        self._init = jax.jit(body.init)
        self._scan = jax.jit(lambda w, s, k: scan(w, body, s, k, lidar))

    def ranges(self, scene: Scene, pose: np.ndarray, key: jax.Array) -> tuple[np.ndarray, ...]:
        """(ranges [N, n] m, valid [N, n] bool) from poses [N, 3]."""
        world, _ = build_world([scene] * self.batch, self.body)
        r_out, v_out = [], []
        for start in range(0, len(pose), self.batch):
            chunk = pose[start : start + self.batch]
            pad = np.concatenate([chunk, np.repeat(chunk[-1:], self.batch - len(chunk), 0)])
            state = self._init(world, jnp.asarray(pad, jnp.float32), key)
            key, sub = jax.random.split(key)
            s = self._scan(world, state, sub)
            r_out.append(np.asarray(s.ranges)[: len(chunk)])
            v_out.append(np.asarray(s.mask)[: len(chunk)])
        return np.concatenate(r_out), np.concatenate(v_out)


def schema(replay: ReplayConfig) -> FeatureSchema:
    """The rows' feature schema: the tracker's decision columns (as the replay fills them)."""
    return FeatureSchema(names=decision_names(replay.tracker), version=FEATURE_SCHEMA_VERSION)


def rows_from_replay(result, episode: Episode, family: str, names) -> dict:
    """Row columns of one replayed walk: decision features, target errors, ids."""
    est, tru = result.target_estimate, result.target_truth
    db = np.arctan2(est[:, 1], est[:, 0]) - np.arctan2(tru[:, 1], tru[:, 0])
    n = len(result.revisits)
    return dict(
        features=result.features[:, : len(names)],
        bearing_error_deg=np.rad2deg(se2.wrap(db)),
        distance_error_m=np.abs(np.hypot(est[:, 0], est[:, 1]) - np.hypot(tru[:, 0], tru[:, 1])),
        episode_id=np.full(n, episode.episode_id),
        scene_seed=np.full(n, episode.scene_seed),
        family=np.full(n, family),
        config=np.full(n, CONFIG_NAME),
        step=np.asarray(result.revisits.scan, np.int64),
    )


def _concat(parts: list[dict]) -> dict:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def collect_sim_logs(
    out: str | Path,
    config: SimLogConfig = SimLogConfig(),
    replay: ReplayConfig = DEFAULT_REPLAY,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Simulates, replays and writes the rows into directory `out` (resuming: finished batch
    files are kept). Writes `collect.json` (the resolved settings); returns the rows files."""
    replay_dict = json.loads(json.dumps(asdict(replay), default=str))
    out = claim(out, {"sim_logs": asdict(config), "replay": replay_dict})
    replay = replace(replay, reader=replace(replay.reader, fov_deg=config.fov_deg))
    caster = Caster(config.lidar(replay.max_range), config.cast_batch)
    sch = schema(replay)
    files = []
    for path, family, _, batch, scenes in batches(
        out, config.families, config.seeds, config.episodes, config.batch_episodes
    ):
        files.append(path)
        if path.exists():
            continue
        t0 = time.perf_counter()
        parts = [_one_walk(ep, scenes[ep.scene_seed], family, config, replay, caster)
                 for ep in batch]  # fmt: skip
        parts = [p for p in parts if p is not None]
        if not parts:
            raise RuntimeError(f"{path.name}: no walk of this batch has a revisit")
        cols = _concat(parts)
        write_rows(path, make_rows(schema=sch, **cols))
        if progress:
            progress(f"{path.name}: {len(cols['step'])} rows in "
                     f"{time.perf_counter() - t0:.0f} s")  # fmt: skip
    return files


def _one_walk(ep: Episode, scene: Scene, family: str, config: SimLogConfig,
              replay: ReplayConfig, caster: Caster) -> dict | None:  # fmt: skip
    """Rows of one walk over ep's path (None when it has no revisit)."""
    rng = np.random.default_rng([ep.scene_seed, ep.episode_id])
    pose = walk(scene, ep, config, rng)
    ranges, valid = caster.ranges(scene, pose, jax.random.PRNGKey(ep.episode_id))
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / f"sim-{family}-{ep.episode_id}-corrected.log"
        write_carmen(
            log, np.round(ranges, 2), pose, timestamp=config.dt * np.arange(len(pose)),
            valid=valid, no_return=config.no_return,
        )  # fmt: skip
        scale = replay.drift.scale * rng.uniform(config.drift_min, config.drift_max)
        cfg = replace(replay, drift=replace(replay.drift, scale=scale, seed=ep.episode_id))
        result = replay_log(log, cfg)
    if len(result.revisits) == 0:
        return None
    return rows_from_replay(result, ep, family, schema(replay).names)


__all__ = [
    "CONFIG_NAME", "Caster", "SimLogConfig", "collect_sim_logs", "rows_from_replay", "schema",
    "walk",
]  # fmt: skip
