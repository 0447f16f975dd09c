"""The simulated LiDAR under a log's sensor model: same beams as the log (whatever its
convention: centred, inclusive, an explicit first beam, a full ring) and mount, and a
narrow-FOV simulated scan written as a CARMEN log reads back beam for beam."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.envs import lidar
from rtnav.envs.lidar_logs.carmen import ReaderConfig, read_carmen
from rtnav.envs.lidar_logs.carmen_write import LaserFields, write_carmen
from rtnav.envs.lidar_logs.sensor import scan_points, sensor_config
from tests.envs.ray_reference import ray_boxes
from tests.envs.scene_fixtures import free_poses


def _log(tmp_path, beams=180, fov=180.0, ranges=None, **reader):
    r = np.full((2, beams), 5.0) if ranges is None else ranges
    path = write_carmen(tmp_path / "s.log", r, np.zeros((r.shape[0], 3)))
    return read_carmen(path, ReaderConfig(fov_deg=fov, **reader))


def test_log_preset_has_the_log_beams(tmp_path):
    log = _log(tmp_path)
    cfg = sensor_config(log, max_range=20.0)
    assert (cfg.num_beams, cfg.fov_deg, cfg.max_range, cfg.beam_endpoint) == (
        180,
        180.0,
        20.0,
        False,
    )
    expect = np.deg2rad(np.arange(-90.0, 90.0))  # -90, -89, .., +89 deg
    np.testing.assert_allclose(np.asarray(lidar.beam_angles(cfg)), expect, atol=1e-6)
    np.testing.assert_allclose(log.angles, expect, atol=1e-12)
    narrow = sensor_config(_log(tmp_path, beams=90, fov=90.0), max_range=8.0)
    np.testing.assert_allclose(
        np.rad2deg(np.asarray(lidar.beam_angles(narrow))), -45.0 + np.arange(90), atol=1e-4
    )


def test_default_beam_layout_unchanged():
    cfg = lidar.LidarConfig(num_beams=5, fov_deg=180.0)
    np.testing.assert_allclose(np.degrees(lidar.beam_angles(cfg)), [-90, -45, 0, 45, 90], atol=1e-4)


def test_preset_range_and_errors(tmp_path):
    r = np.full((2, 180), 5.0)
    r[0, 3] = 12.345
    log = _log(tmp_path, ranges=r, no_return=None)
    assert sensor_config(log).max_range == 12.35  # the largest return, rounded up
    cfg = sensor_config(log, max_range=10.0)
    _, mask = scan_points(log, cfg)
    assert not mask[0, 3] and mask.sum() == r.size - 1
    with pytest.raises(ValueError, match="beams"):
        scan_points(log, lidar.LidarConfig(num_beams=90))


def _read(tmp_path, n, config=None, **kw):
    path = write_carmen(tmp_path / f"g{n}.log", np.full((1, n), 4.0), np.zeros((1, 3)), **kw)
    return read_carmen(path, config or ReaderConfig())


ASYMMETRIC = LaserFields(start_angle=-1.2, fov=2.9, resolution=0.01)  # -1.2 .. +1.7 rad


@pytest.mark.parametrize(
    "n, config, kw, layout",
    [
        (180, ReaderConfig(), {}, (180.0, False, None)),
        (360, ReaderConfig(), {}, (180.0, False, None)),
        (181, ReaderConfig(), {}, (180.0, True, None)),
        (361, ReaderConfig(), {}, (180.0, True, None)),
        (180, ReaderConfig(first_beam_deg=-80.0), {}, (180.0, False, -80.0)),
        (360, ReaderConfig(fov_deg=360.0), {}, (360.0, False, -180.0)),
        (360, ReaderConfig(first_beam_deg=0.0, fov_deg=360.0), {}, (360.0, False, 0.0)),
        (291, ReaderConfig(), dict(laser=ASYMMETRIC, rawlaser=True), None),
    ],
)
def test_simulated_beams_are_the_log_beams(tmp_path, n, config, kw, layout):
    log = _read(tmp_path, n, config, **kw)
    cfg = sensor_config(log, max_range=20.0)
    np.testing.assert_allclose(np.asarray(lidar.beam_angles(cfg)), log.angles, atol=1e-6)
    if layout is not None:
        assert (cfg.fov_deg, cfg.beam_endpoint, cfg.first_beam_deg) == layout


def test_lidar_first_beam_field():
    """first_beam_deg starts the beams there with the layout's spacing; None keeps it."""
    cfg = lidar.LidarConfig(num_beams=5, fov_deg=100.0, first_beam_deg=-30.0)
    np.testing.assert_allclose(np.degrees(lidar.beam_angles(cfg)), [-30, -5, 20, 45, 70],
                               atol=1e-4)  # fmt: skip
    short = lidar.LidarConfig(num_beams=4, fov_deg=100.0, beam_endpoint=False,
                              first_beam_deg=10.0)  # fmt: skip
    np.testing.assert_allclose(np.degrees(lidar.beam_angles(short)), [10, 35, 60, 85], atol=1e-4)
    ring = lidar.LidarConfig(num_beams=4, first_beam_deg=-180.0)
    np.testing.assert_allclose(np.degrees(lidar.beam_angles(ring)), [-180, -90, 0, 90], atol=1e-4)


def test_log_offset_is_the_mount(tmp_path):
    log = _read(
        tmp_path, 180, ReaderConfig(no_return=None), params={"robot_frontlaser_offset": "0.25"}
    )
    cfg = sensor_config(log, max_range=20.0)
    assert cfg.mount == (0.25, 0.0, lidar.LidarConfig.mount[2])
    pts, mask = scan_points(log, cfg)
    assert mask.all()
    np.testing.assert_allclose(pts[0, 90], [4.25, 0.0], atol=1e-12)  # reading 90: ahead


@pytest.fixture(scope="module")
def log_scan_fn(quiet_body):
    return jax.jit(lambda w, st, k, cfg: lidar.scan(w, quiet_body, st, k, cfg), static_argnums=3)


def test_narrow_fov_simulated_scan_reads_back_beam_for_beam(
    tmp_path, room_world, room_scenes, body_fns, quiet_body, log_scan_fn
):
    """Simulated scans with the log preset, written as a CARMEN log with the laser pose and
    read back, give the simulator's points and masks; the ranges also match an independent
    NumPy ray caster at -90 + i deg."""
    world, _ = room_world
    init, _ = body_fns
    rng = np.random.default_rng(3)
    poses = np.concatenate([free_poses(s, 1, rng) for s in room_scenes])
    state = init(world, jnp.asarray(poses), jax.random.PRNGKey(0))
    template = _log(tmp_path)
    cfg = sensor_config(template, max_range=20.0)
    sim = log_scan_fn(world, state, jax.random.PRNGKey(1), cfg)
    ranges, mask = np.asarray(sim.ranges, np.float64), np.asarray(sim.mask)
    path = write_carmen(tmp_path / "sim.log.gz", ranges, poses, valid=mask, no_return=81.83)
    log = read_carmen(path)
    assert log.no_return == 81.83 or mask.all()
    pts, got = scan_points(log, cfg)
    np.testing.assert_array_equal(got, mask)
    np.testing.assert_allclose(pts[got], np.asarray(sim.points)[mask], atol=1e-5)
    a = np.deg2rad(-90.0 + np.arange(180))
    z = quiet_body.config.base_height + cfg.mount[2]
    for i, scene in enumerate(room_scenes):
        x, y, yaw = (float(v) for v in poses[i])
        dirs = np.stack([np.cos(yaw + a), np.sin(yaw + a), np.zeros_like(a)], axis=-1)
        ref = ray_boxes(np.tile([x, y, z], (180, 1)), dirs, scene.boxes)
        hit = (ref >= cfg.min_range) & (ref <= cfg.max_range)
        np.testing.assert_array_equal(got[i], hit)
        assert np.max(np.abs(log.ranges[i][hit] - ref[hit])) <= 1e-3
