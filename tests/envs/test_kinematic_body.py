"""Kinematic body: analytic velocity lag, no wall penetration, contacts counted."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.envs.scenes.scene import Scene
from tests.envs.scene_fixtures import free_poses

B = 4


def lagged_displacement(cfg, u: float, inertia: float) -> float:
    """Displacement over one chunk from rest: implicit velocity servo, then x += dt * v."""
    kv = inertia / cfg.lag
    v, x = 0.0, 0.0
    for _ in range(cfg.substeps):
        v = (inertia * v + cfg.dt * kv * u) / (inertia + cfg.dt * kv)
        x += cfg.dt * v
    return x


def rect_distance(xy: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """[G] planar distance from point xy to each rotated rectangle (0 inside)."""
    c, s = np.cos(boxes[:, 4]), np.sin(boxes[:, 4])
    dx, dy = xy[0] - boxes[:, 0], xy[1] - boxes[:, 1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    ex = np.maximum(np.abs(lx) - boxes[:, 2], 0.0)
    ey = np.maximum(np.abs(ly) - boxes[:, 3], 0.0)
    return np.hypot(ex, ey)


def test_forward_and_turn_follow_first_order_lag(room_world, room_scenes, quiet_body, body_fns):
    world, _ = room_world
    init, step = body_fns
    cfg = quiet_body.config
    rng = np.random.default_rng(0)
    # Start each row far from everything so no contact interferes.
    poses = np.concatenate([free_poses(s, 1, rng, clearance=1.5) for s in room_scenes])
    state = init(world, jnp.asarray(poses), jax.random.PRNGKey(0))
    cmd = jnp.asarray(
        [[0.5, 0.0, 0.0], [0.0, 0.0, np.pi / 6], [0.5, 0.0, 0.0], [0.0, 0.0, -np.pi / 6]]
    )
    out = step(world, state, cmd, jax.random.PRNGKey(1))
    pose = np.asarray(quiet_body.pose(out))
    lin = lagged_displacement(cfg, 0.5, cfg.mass)
    ang = lagged_displacement(cfg, np.pi / 6, 0.5 * cfg.mass * cfg.radius**2)
    for i in (0, 2):
        moved = pose[i, :2] - poses[i, :2]
        heading = np.array([np.cos(poses[i, 2]), np.sin(poses[i, 2])])
        np.testing.assert_allclose(moved @ heading, lin, atol=2e-4)
        assert abs(moved @ np.array([-heading[1], heading[0]])) < 1e-4
    np.testing.assert_allclose(pose[1, 2] - poses[1, 2], ang, atol=2e-4)
    np.testing.assert_allclose(pose[3, 2] - poses[3, 2], -ang, atol=2e-4)
    # The lag costs about v * tau of travel: 25 cm commanded, 25 cm - 0.5 m/s x lag from rest.
    assert abs(lin - (0.25 - 0.5 * cfg.lag)) < 3e-3
    assert int(np.asarray(out.contacts).sum()) == 0


def test_random_commands_never_enter_a_wall(room_world, room_scenes, quiet_body, body_fns):
    world, _ = room_world
    init, step = body_fns
    radius = quiet_body.config.radius
    rng = np.random.default_rng(1)
    poses = np.concatenate([free_poses(s, 1, rng) for s in room_scenes])
    state = init(world, jnp.asarray(poses), jax.random.PRNGKey(0))
    choices = np.array(
        [[0.5, 0, 0], [0.5, 0, 0], [0.5, 0, 0], [0, 0, np.pi / 6], [0, 0, -np.pi / 6]]
    )
    worst = np.inf
    for t in range(30):
        cmd = choices[rng.integers(0, len(choices), size=B)]
        state = step(world, state, jnp.asarray(cmd, jnp.float32), jax.random.PRNGKey(t))
        pose = np.asarray(quiet_body.pose(state))
        for i, scene in enumerate(room_scenes):
            worst = min(worst, rect_distance(pose[i, :2], scene.boxes).min())
    # Soft contacts allow millimetres of penetration, never passing through.
    assert worst > radius - 0.03
    assert np.all(np.isfinite(np.asarray(quiet_body.pose(state))))


def test_driving_into_a_wall_stops_at_the_radius_and_counts_contacts(
    room_world, room_scenes, quiet_body, body_fns
):
    world, _ = room_world
    init, step = body_fns
    radius = quiet_body.config.radius
    # Every room has its west wall at x = 0 (inner face x = 0.1): face it from 1.2 m away,
    # at a height along the wall that is clear of furniture in each room.
    starts = []
    for scene in room_scenes:
        starts.append(_clear_lane_start(scene))
    state = init(world, jnp.asarray(np.array(starts, np.float32)), jax.random.PRNGKey(0))
    cmd = jnp.tile(jnp.asarray([[0.5, 0.0, 0.0]]), (B, 1))
    for t in range(8):
        state = step(world, state, cmd, jax.random.PRNGKey(t))
    pose = np.asarray(quiet_body.pose(state))
    inner_face = 0.1
    np.testing.assert_allclose(pose[:, 0], inner_face + radius, atol=0.03)
    assert np.all(np.asarray(state.contacts) > 0)


def _clear_lane_start(scene: Scene) -> list[float]:
    """A start 1.2 m east of the west wall, facing west, with a furniture-free lane."""
    from scipy import ndimage

    occ = ndimage.binary_dilation(scene.grid, iterations=int(0.45 / scene.grid_resolution))
    for y in np.arange(1.0, 11.0, 0.25):
        xs = np.arange(0.6, 1.31, 0.05)
        ij = scene.world_to_cell(np.stack([xs, np.full_like(xs, y)], axis=1))
        if not occ[ij[:, 0], ij[:, 1]].any():
            return [1.2, float(y), float(np.pi)]
    raise AssertionError("no clear lane in the test room")
