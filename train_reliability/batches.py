"""What every rows collection shares: its scene families checked, its directory claimed by
its settings (`collect.json`, so a resumed run cannot mix settings), and its batches of
episodes, one rows file each (`rows-<family>-<seed>-<batch>.parquet`)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

from rtnav.envs.episodes import Episode
from rtnav.envs.scenes import FAMILIES
from rtnav.envs.scenes.scene import Scene
from rtnav.evaluation.episode_pool import episode_pool


def check_families(families: tuple[str, ...]) -> None:
    """ValueError naming the first family that is not a scene family."""
    unknown = [f for f in families if f not in FAMILIES]
    if unknown:
        raise ValueError(f"unknown scene family {unknown[0]!r}; choose from {', '.join(FAMILIES)}")


def claim(out: str | Path, record: dict) -> Path:
    """Directory out (created) with record written as its `collect.json`; ValueError if it
    already holds a collection of other settings."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "collect.json"
    if meta.exists() and json.loads(meta.read_text()) != json.loads(json.dumps(record)):
        raise ValueError(f"{out} holds a collection with other settings; use a new directory")
    meta.write_text(json.dumps(record, indent=2))
    return out


def batches(
    out: Path, families: tuple[str, ...], seeds: tuple[int, ...], episodes: int, size: int
) -> Iterator[tuple[Path, str, int, list[Episode], dict[int, Scene]]]:
    """Every batch of the collection in order: (rows file, family, batch index, its episodes,
    the scenes by scene seed); `episodes` per (family, seed) from `episode_pool`, `size` per
    batch."""
    for family in families:
        for seed in seeds:
            pool, scenes = episode_pool(family, episodes, seed)
            for b in range(0, len(pool), size):
                path = out / f"rows-{family}-{seed}-{b // size:04d}.parquet"
                yield path, family, b // size, pool[b : b + size], scenes


__all__ = ["batches", "check_families", "claim"]
