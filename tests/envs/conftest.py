"""Shared worlds for the env tests: built and compiled once per session."""

from __future__ import annotations

import jax
import pytest

from rtnav.envs.bodies.kinematic import KinematicBody, KinematicConfig
from rtnav.envs.scenes.scene import Scene
from rtnav.envs.world import build_world
from tests.envs.scene_fixtures import PAD, box_room_scene


@pytest.fixture(scope="session")
def quiet_body() -> KinematicBody:
    """Kinematic body with its command noise switched off (analytic checks)."""
    return KinematicBody(KinematicConfig(gain_noise=0.0, lin_noise=0.0, yaw_noise=0.0))


@pytest.fixture(scope="session")
def room_scenes() -> list[Scene]:
    return [box_room_scene(s, n_furniture=12 + 4 * s) for s in range(4)]


@pytest.fixture(scope="session")
def room_world(room_scenes, quiet_body):
    return build_world(room_scenes, quiet_body, pad_to=PAD)


@pytest.fixture(scope="session")
def body_fns(quiet_body):
    """Jitted init/step of the quiet body, shared so each shape compiles once."""
    return jax.jit(quiet_body.init), jax.jit(quiet_body.step)
