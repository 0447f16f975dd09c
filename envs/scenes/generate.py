"""make_scene: the seeded entry point to every scene family."""

from __future__ import annotations

from collections.abc import Callable
from operator import index

import numpy as np

from rtnav.envs.scenes import aliased, cluttered, degenerate, office
from rtnav.envs.scenes.assemble import assemble
from rtnav.envs.scenes.config import DEFAULT_CONFIG, SceneConfig
from rtnav.envs.scenes.floor_plan import LayoutError, PlanBuilder
from rtnav.envs.scenes.scene import Scene

Builder = Callable[[PlanBuilder, np.random.Generator], None]

# name -> (layout builder, padded box count G, stream tag mixed into the seed so that
# families drawn with the same seed do not share random numbers)
_FAMILIES: dict[str, tuple[Builder, int, int]] = {
    "office": (office.build, office.MAX_BOXES, 1),
    "aliased": (aliased.build, aliased.MAX_BOXES, 2),
    "degenerate": (degenerate.build, degenerate.MAX_BOXES, 3),
    "cluttered": (cluttered.build, cluttered.MAX_BOXES, 4),
}

FAMILIES: tuple[str, ...] = tuple(_FAMILIES)


def _family(family: str) -> tuple[Builder, int, int]:
    if family not in _FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; choose from {', '.join(FAMILIES)}")
    return _FAMILIES[family]


def max_boxes(family: str) -> int:
    """The fixed padded box count G of a family: every scene of it has at most G boxes."""
    return _family(family)[1]


def make_scene(family: str, seed: int, cfg: SceneConfig = DEFAULT_CONFIG) -> Scene:
    """The scene of family drawn from seed (a non-negative integer); same seed, same bytes.

    Layouts that break a rule are redrawn from the next sub-stream of the same seed, so the
    result depends on (family, seed, cfg) only.
    """
    build, g, tag = _family(family)
    if isinstance(seed, bool):
        raise ValueError(f"scene seed must be a non-negative integer, got {seed!r}")
    try:
        seed = index(seed)
    except TypeError:
        raise ValueError(f"scene seed must be a non-negative integer, got {seed!r}") from None
    if seed < 0:
        raise ValueError(f"scene seed must be a non-negative integer, got {seed}")
    for attempt in range(cfg.max_attempts):
        rng = np.random.default_rng([seed, tag, attempt])
        plan = PlanBuilder(family, seed, g, cfg)
        try:
            build(plan, rng)
            scene = assemble(plan)
        except LayoutError:
            continue
        assert scene.num_boxes <= g, (family, seed, scene.num_boxes)
        return scene
    raise RuntimeError(f"no valid {family} scene for seed {seed} in {cfg.max_attempts} attempts")
