"""Batches and shards of a distributed run.

The episodes are cut into batches exactly as `rtnav.evaluation.runner.run` cuts them (batch i =
episodes [i * batch_episodes, (i + 1) * batch_episodes)), so batch i of a distributed run is batch i
of a local one: same PRNG key (folded from the batch index), same rows, same tables. Shard k groups
batches [k * batches_per_shard, (k + 1) * batches_per_shard): the unit of one Ray task (one GPU,
one process start, one retry).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Shard:
    """index: the shard's number in the run's plan; batches: its batch indices still to run."""

    index: int
    batches: tuple[int, ...]


def batch_count(episodes: int, batch_episodes: int) -> int:
    """Batches of a run of `episodes` episodes, `batch_episodes` per batch."""
    if batch_episodes < 1:
        raise ValueError(f"batch_episodes must be >= 1, got {batch_episodes}")
    return -(-episodes // batch_episodes)


def batches(episodes: Sequence, batch_episodes: int) -> list[list]:
    """The runner's cut of `episodes` into batches (rtnav.evaluation.runner.run)."""
    n = batch_count(len(episodes), batch_episodes)
    return [list(episodes[i * batch_episodes : (i + 1) * batch_episodes]) for i in range(n)]


def plan_shards(n_batches: int, batches_per_shard: int, finished: set[int]) -> list[Shard]:
    """The shards that still have work: each shard's batches that are not in `finished`;
    shards with none left are skipped (a rerun runs only what is missing)."""
    if batches_per_shard < 1:
        raise ValueError(f"batches_per_shard must be >= 1, got {batches_per_shard}")
    shards = []
    for k in range(-(-n_batches // batches_per_shard)):
        first = k * batches_per_shard
        todo = tuple(
            i for i in range(first, min(first + batches_per_shard, n_batches)) if i not in finished
        )
        if todo:
            shards.append(Shard(k, todo))
    return shards
