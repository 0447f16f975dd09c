"""How a run's loop is cut up: batches, compiled blocks, the base seed (the `[runner]` table).

Its own module so that the settings schema (rtnav.settings) names it without importing the
runner."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RunnerConfig:
    """How the loop is cut up (speed and memory only; results do not depend on them except
    through batch composition)."""

    batch_episodes: int = 16  # episodes per batch
    block_chunks: int = 20  # chunks per compiled block (host checks between blocks)
    seed: int = 0  # base PRNG seed of the run

    def __post_init__(self) -> None:
        for name in ("batch_episodes", "block_chunks"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"runner.{name} must be an integer >= 1, got {value!r}")
