"""Synthetic decision rows with a known generating process (tests and benchmarks only).

Per row, features x ~ N(0, 1) [F] (F >= 8), shifted by 0.3 x family index in the first four
columns. Two latent error levels:
  position  l_p = 1.1 x0 - 0.9 x1 + 0.6 x2 x3 + scene offset + noise N(0, 1)
  heading   l_h = 1.0 x0 + 1.2 x5 - 0.5 x6 + scene offset + noise N(0, 1)
distance error = 0.5 m x exp(0.8 (l_p - shift)), bearing error = +-30 deg x exp(0.8 (l_h - shift)),
so a label is bad exactly when its latent exceeds `shift`. Column 7 is heavy-tailed
(exp(3 N(0, 1))) and uninformative; a `nan_fraction` of every feature is NaN. Episodes have
random lengths; scene seeds repeat across families (splits must group by family and seed).
"""

from __future__ import annotations

import numpy as np

from rtnav.reliability.learned import FeatureSchema
from rtnav.train_reliability.rows import Rows, make_rows

SYNTHETIC_VERSION = "synthetic-1"


def synthetic_rows(
    n_rows: int,
    n_features: int = 16,
    *,
    seed: int = 0,
    families: tuple[str, ...] = ("office", "home", "warehouse"),
    scenes_per_family: int = 8,
    episodes_per_scene: int = 3,
    nan_fraction: float = 0.05,
    noise: float = 0.6,
    shift: float = 1.0,
    config: str = "online",
) -> Rows:
    """n_rows decisions of len(families) x scenes_per_family x episodes_per_scene episodes."""
    if n_features < 8:
        raise ValueError("synthetic rows need at least 8 features")
    rng = np.random.default_rng(seed)
    n_scenes = len(families) * scenes_per_family
    n_episodes = n_scenes * episodes_per_scene
    share = rng.dirichlet(np.full(n_episodes, 3.0))  # episodes of random lengths
    episode = np.sort(rng.choice(n_episodes, size=n_rows, p=share))
    scene = episode // episodes_per_scene
    fam = scene // scenes_per_family
    step = np.arange(n_rows) - np.searchsorted(episode, episode)  # index within the episode
    x = rng.normal(size=(n_rows, n_features))
    x[:, :4] += 0.3 * fam[:, None]
    x[:, 7] = np.exp(3.0 * rng.normal(size=n_rows))
    offset = rng.normal(0.0, 0.3, n_scenes)[scene]
    l_p = 1.1 * x[:, 0] - 0.9 * x[:, 1] + 0.6 * x[:, 2] * x[:, 3] + offset
    l_h = 1.0 * x[:, 0] + 1.2 * x[:, 5] - 0.5 * x[:, 6] + offset
    l_p = l_p + noise * rng.normal(size=n_rows)
    l_h = l_h + noise * rng.normal(size=n_rows)
    distance = 0.5 * np.exp(0.8 * (l_p - shift))
    bearing = 30.0 * np.exp(0.8 * (l_h - shift)) * rng.choice([-1.0, 1.0], n_rows)
    x[rng.random(x.shape) < nan_fraction] = np.nan
    schema = FeatureSchema(tuple(f"feat_{i:03d}" for i in range(n_features)), SYNTHETIC_VERSION)
    return make_rows(
        x.astype(np.float32),
        schema,
        bearing_error_deg=bearing,
        distance_error_m=distance,
        episode_id=episode,
        scene_seed=scene % scenes_per_family,
        family=np.asarray(families)[fam],
        config=np.full(n_rows, config),
        step=step,
    )


__all__ = ["SYNTHETIC_VERSION", "synthetic_rows"]
