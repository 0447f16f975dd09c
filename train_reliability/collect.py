"""Reliability rows from simulated round trips: the input of `rtnav reliability train`.

The batched runner runs the online tracker on every row, over episodes of several scene
families and seeds, with an exploration mix of two configurations:
  online          the paper's system: the interfaces act on the estimate;
  online_passive  the tracker runs and is logged, nothing acts on it, so the policy's own
                  deviations take the robot off the route and the tracker sees those states.
One row per Return decision of these rows: the route estimate's feature vector (the tracker's
decision features: the current and next candidates' registration blocks, pair differences,
tracker state and the temporal windows 4/8/16/32) and its errors against the simulator:
bearing error = wrap(estimated - true bearing to the target anchor), distance error =
|estimated - true distance|; labels follow (`labels.labels_from_errors`).

Rows are per decision, not per candidate: the guard scores the estimate the interfaces use,
and its feature vector already holds both candidates' blocks. Each finished batch is written
as its own Parquet file (`rows-<family>-<seed>-<batch>.parquet`), so a killed collection
loses at most one batch and resumes where it stopped.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rtnav.build import make_engine
from rtnav.evaluation.configurations import ESTIMATE_ONLINE, Configuration, resolve
from rtnav.evaluation.runner import RunnerConfig, run_batch
from rtnav.kernels import pose2d
from rtnav.policies.surrogate import SurrogatePolicy
from rtnav.reliability.learned import FeatureSchema
from rtnav.settings import EvalSettings
from rtnav.tracking.tracker_features import FEATURE_SCHEMA_VERSION, decision_names
from rtnav.train_reliability.batches import batches, check_families, claim
from rtnav.train_reliability.rows import make_rows, write_rows

PASSIVE = Configuration("online_passive", estimate=ESTIMATE_ONLINE)
"""The exploration configuration: online tracking logged, no interface acting on it."""


@dataclass(frozen=True)
class CollectConfig:
    """What to collect. episodes per (family, seed); batches of batch_episodes episodes."""

    families: tuple[str, ...] = ("office", "aliased", "degenerate", "cluttered")
    seeds: tuple[int, ...] = (100,)
    episodes: int = 32
    batch_episodes: int = 16
    configurations: tuple[str, ...] = ("online", "online_passive")
    block_chunks: int = 20

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.batch_episodes < 1:
            raise ValueError("episodes and batch_episodes must be >= 1")
        if not self.families or not self.seeds or not self.configurations:
            raise ValueError("need at least one family, seed and configuration")
        check_families(self.families)
        configurations(self.configurations)  # unknown names fail here


def configurations(names: tuple[str, ...]) -> list[Configuration]:
    """Named configurations (the built-ins plus online_passive); all must track online."""
    out = [PASSIVE if n == PASSIVE.name else resolve([n])[0] for n in names]
    offline = [c.name for c in out if c.estimate != ESTIMATE_ONLINE]
    if offline:
        raise ValueError(f"collection needs online-tracking configurations, not {offline}")
    return out


def schema(settings: EvalSettings) -> FeatureSchema:
    """The feature schema of the tracker these settings build."""
    return FeatureSchema(names=decision_names(settings.tracker), version=FEATURE_SCHEMA_VERSION)


def rows_from_steps(steps: dict, family: str, scene_of_episode: dict[int, int], names) -> dict:
    """Row columns from a batch's decision table (online Return decisions, finite estimate)."""
    keep = (
        (steps["leg"] == "return") & np.isfinite(steps["bearing"]) & np.isfinite(steps["distance"])
    )
    feats = np.asarray(steps["features"])[keep]
    if feats.shape[1] != len(names):
        raise ValueError(f"features have {feats.shape[1]} columns, the schema {len(names)}")
    db = np.asarray(pose2d.wrap_angle(steps["bearing"][keep] - steps["true_bearing"][keep]))
    ep = steps["episode_id"][keep]
    return dict(
        features=feats,
        bearing_error_deg=np.rad2deg(db),
        distance_error_m=np.abs(steps["distance"][keep] - steps["true_distance"][keep]),
        episode_id=ep,
        scene_seed=np.array([scene_of_episode[int(e)] for e in ep], np.int64),
        family=np.full(len(ep), family),
        config=steps["configuration"][keep],
        step=steps["t"][keep],
    )


def collect(
    out: str | Path,
    config: CollectConfig = CollectConfig(),
    settings: EvalSettings | None = None,
    policy=None,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Runs the collection into directory `out` (resuming: finished batch files are kept).

    Writes `collect.json` (the resolved config and settings) and one rows file per batch;
    returns the rows files of this collection, old and new.
    """
    settings = settings or EvalSettings()
    record = {"collect": asdict(config), "settings": settings.to_dict(),
              "policy": getattr(policy, "name", "surrogate")}  # fmt: skip
    out = claim(out, record)
    configs = configurations(config.configurations)
    runner = RunnerConfig(batch_episodes=config.batch_episodes, block_chunks=config.block_chunks)
    engine = make_engine(settings, policy or SurrogatePolicy(), runner)
    engine.log_features = True  # before any block compiles
    sch = schema(settings)
    files = []
    for path, family, index, batch, scenes in batches(
        out, config.families, config.seeds, config.episodes, config.batch_episodes
    ):
        files.append(path)
        if path.exists():
            continue
        t0 = time.perf_counter()
        scene_of = {int(e.episode_id): int(e.scene_seed) for e in batch}
        _, steps = run_batch(engine, batch, scenes, configs, index)
        cols = rows_from_steps(steps, family, scene_of, sch.names)
        write_rows(path, make_rows(schema=sch, **cols))
        if progress:
            progress(f"{path.name}: {len(cols['step'])} rows in "
                     f"{time.perf_counter() - t0:.0f} s")  # fmt: skip
    return files


__all__ = ["PASSIVE", "CollectConfig", "collect", "configurations", "rows_from_steps", "schema"]
