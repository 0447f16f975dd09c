"""LiDAR: mjx.ray scans against an independent NumPy ray-box caster; noise statistics."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.envs import lidar
from rtnav.envs.world import build_world
from tests.envs.ray_reference import ray_boxes
from tests.envs.scene_fixtures import PAD, free_poses

QUIET = lidar.LidarConfig(range_noise=0.0, dropout=0.0)


def reference_scan(scene, pose, cfg, base_height):
    """NumPy ranges for one row: [M], max_range-clipped like the Scan (invalid -> -1)."""
    x, y, yaw = (float(v) for v in pose)
    dirs_local = np.asarray(lidar.beam_directions(cfg), np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    mx, my, mz = cfg.mount
    origin = np.array([x + c * mx - s * my, y + s * mx + c * my, base_height + mz])
    r = ray_boxes(np.tile(origin, (len(dirs_local), 1)), dirs_local @ rot.T, scene.boxes)
    return np.where((r >= cfg.min_range) & (r <= cfg.max_range), r, -1.0)


@pytest.fixture(scope="module")
def scan_fn(quiet_body):
    return jax.jit(lambda w, st, k, cfg: lidar.scan(w, quiet_body, st, k, cfg), static_argnums=3)


@pytest.fixture(scope="module")
def random_states(room_world, room_scenes, quiet_body, body_fns):
    world, _ = room_world
    init, _ = body_fns
    rng = np.random.default_rng(7)
    poses = np.concatenate([free_poses(s, 1, rng) for s in room_scenes])
    return poses, init(world, jnp.asarray(poses), jax.random.PRNGKey(0))


def test_ranges_match_numpy_reference(room_world, room_scenes, random_states, scan_fn, quiet_body):
    world, _ = room_world
    poses, state = random_states
    out = scan_fn(world, state, jax.random.PRNGKey(1), QUIET)
    h = quiet_body.config.base_height
    for i, scene in enumerate(room_scenes):
        ref = reference_scan(scene, poses[i], QUIET, h)
        got = np.asarray(out.ranges[i])
        valid = np.asarray(out.mask[i])
        np.testing.assert_array_equal(valid, ref > 0)
        assert np.max(np.abs(got[valid] - ref[valid])) <= 1e-3
        # Points are the ranges along the beam directions, in the base frame.
        d = np.asarray(lidar.beam_directions(QUIET))[:, :2]
        pts = np.asarray(QUIET.mount[:2]) + ref[:, None] * d
        np.testing.assert_allclose(np.asarray(out.points[i])[valid], pts[valid], atol=1e-3)


def test_rows_in_a_batch_equal_each_scene_alone(
    room_world, room_scenes, random_states, scan_fn, quiet_body, body_fns
):
    world, _ = room_world
    poses, state = random_states
    batched = scan_fn(world, state, jax.random.PRNGKey(1), QUIET)
    init, _ = body_fns
    for i in (0, 3):
        alone, _ = build_world([room_scenes[i]], quiet_body, pad_to=PAD)
        st = init(alone, jnp.asarray(poses[i : i + 1]), jax.random.PRNGKey(0))
        single = scan_fn(alone, st, jax.random.PRNGKey(1), QUIET)
        np.testing.assert_array_equal(np.asarray(single.mask[0]), np.asarray(batched.mask[i]))
        np.testing.assert_allclose(single.ranges[0], batched.ranges[i], atol=1e-5)


def test_noise_and_dropout_statistics(room_world, random_states, scan_fn):
    world, _ = room_world
    _, state = random_states
    noisy_cfg = lidar.LidarConfig(range_noise=0.03, dropout=0.2)
    clean = scan_fn(world, state, jax.random.PRNGKey(3), QUIET)
    noisy = scan_fn(world, state, jax.random.PRNGKey(4), noisy_cfg)
    hit = np.asarray(clean.mask)
    kept = np.asarray(noisy.mask)[hit]
    n = hit.sum()
    drop_rate = 1.0 - kept.mean()
    # Binomial 4-sigma band around the configured dropout.
    assert abs(drop_rate - 0.2) < 4 * np.sqrt(0.2 * 0.8 / n)
    err = (np.asarray(noisy.ranges) - np.asarray(clean.ranges))[hit][kept]
    assert abs(err.mean()) < 4 * 0.03 / np.sqrt(err.size)
    assert abs(err.std() / 0.03 - 1.0) < 0.05
    # Another key gives another draw; the same key gives the same scan.
    again = scan_fn(world, state, jax.random.PRNGKey(4), noisy_cfg)
    np.testing.assert_array_equal(np.asarray(again.ranges), np.asarray(noisy.ranges))


def test_multichannel_keeps_band_and_matches_reference(
    room_world, room_scenes, random_states, scan_fn, quiet_body
):
    world, _ = room_world
    poses, state = random_states
    cfg = lidar.LidarConfig(
        num_beams=90, channels=8, vertical_fov_deg=30.0, range_noise=0.0, z_min=-0.2, z_max=1.0
    )
    out = scan_fn(world, state, jax.random.PRNGKey(1), cfg)
    h = quiet_body.config.base_height
    dirs = np.asarray(lidar.beam_directions(cfg))
    for i, scene in enumerate(room_scenes):
        ref = reference_scan(scene, poses[i], cfg, h)
        z = cfg.mount[2] + ref * dirs[:, 2]
        expect = (ref > 0) & (z >= cfg.z_min) & (z <= cfg.z_max)
        np.testing.assert_array_equal(np.asarray(out.mask[i]), expect)
        got = np.asarray(out.ranges[i])
        assert np.max(np.abs(got[expect] - ref[expect])) <= 1e-3


def test_narrow_field_of_view_spans_symmetrically():
    cfg = lidar.LidarConfig(num_beams=5, fov_deg=180.0)
    np.testing.assert_allclose(np.degrees(lidar.beam_angles(cfg)), [-90, -45, 0, 45, 90], atol=1e-4)
    full = lidar.LidarConfig(num_beams=4)
    np.testing.assert_allclose(np.degrees(lidar.beam_angles(full)), [0, 90, 180, 270], atol=1e-4)


@pytest.mark.parametrize(
    "kwargs", [dict(fov_deg=0.0), dict(dropout=1.0), dict(num_beams=0), dict(max_range=0.01)]
)
def test_bad_config_is_rejected(kwargs):
    with pytest.raises(ValueError):
        lidar.LidarConfig(**kwargs)


def test_procedural_families_in_one_batch_match_reference(scan_fn, quiet_body, body_fns):
    from rtnav.envs.scenes import FAMILIES, make_scene

    scenes = [make_scene(f, 11) for f in FAMILIES]
    world, spec = build_world(scenes, quiet_body)
    assert spec.pad_to >= max(s.num_boxes for s in scenes)
    rng = np.random.default_rng(5)
    poses = np.concatenate([free_poses(s, 1, rng) for s in scenes])
    init, _ = body_fns
    state = init(world, jnp.asarray(poses), jax.random.PRNGKey(0))
    out = scan_fn(world, state, jax.random.PRNGKey(1), QUIET)
    for i, scene in enumerate(scenes):
        ref = reference_scan(scene, poses[i], QUIET, quiet_body.config.base_height)
        valid = np.asarray(out.mask[i])
        np.testing.assert_array_equal(valid, ref > 0)
        assert np.max(np.abs(np.asarray(out.ranges[i])[valid] - ref[valid])) <= 1e-3


def _static_leaves(tree, path="model"):
    """(path, numpy array) of every host-side field of an mjx.Model (jit treats them as static)."""
    import dataclasses

    if dataclasses.is_dataclass(tree):
        for f in dataclasses.fields(tree):
            yield from _static_leaves(getattr(tree, f.name), f"{path}.{f.name}")
    elif isinstance(tree, np.ndarray):
        yield path, tree


def test_batches_of_other_scenes_share_one_compiled_scan(room_scenes, quiet_body, body_fns):
    """Worlds of different scenes (a new batch of a run) have identical static model fields,
    so a jitted scan traces once for both; the second batch's ranges still match the NumPy
    reference (the shared statics change nothing a box scene computes)."""
    a, _ = build_world(room_scenes[:2], quiet_body, pad_to=PAD)
    b, _ = build_world(room_scenes[2:], quiet_body, pad_to=PAD)
    sa, sb = dict(_static_leaves(a.model)), dict(_static_leaves(b.model))
    assert sa.keys() == sb.keys()
    differ = [k for k in sa if not np.array_equal(sa[k], sb[k])]
    assert differ == []
    fn = jax.jit(lambda w, st, k: lidar.scan(w, quiet_body, st, k, QUIET))
    init, _ = body_fns
    rng = np.random.default_rng(3)
    for world, scenes in ((a, room_scenes[:2]), (b, room_scenes[2:])):
        poses = np.concatenate([free_poses(s, 1, rng) for s in scenes])
        state = init(world, jnp.asarray(poses), jax.random.PRNGKey(1))
        got = np.asarray(fn(world, state, jax.random.PRNGKey(2)).ranges)
        for i, scene in enumerate(scenes):
            want = reference_scan(scene, poses[i], QUIET, quiet_body.config.base_height)
            hit = want > 0
            np.testing.assert_allclose(got[i][hit], want[hit], atol=2e-3)
    assert fn._cache_size() == 1
