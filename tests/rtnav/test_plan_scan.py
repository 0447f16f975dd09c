"""The floor-plan LiDAR of `rtnav scene show` (NumPy) against the independent ray reference
that the simulator's mjx.ray scan is checked against (tests/envs/test_lidar.py), and the
command itself."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from rtnav.cli.main import app
from rtnav.envs.episodes import scene_episodes
from rtnav.envs.lidar import LidarConfig, beam_angles
from rtnav.envs.scenes import make_scene
from rtnav.viz.plan_scan import plan_ranges, plan_scan, ring_angles
from tests.envs.ray_reference import ray_boxes
from tests.envs.scene_fixtures import box_room_scene


@pytest.mark.parametrize(
    "num_beams, fov, endpoint", [(360, 360.0, True), (181, 180.0, True), (180, 180.0, False)]
)
def test_ring_angles_are_the_simulators(num_beams, fov, endpoint):
    cfg = LidarConfig(num_beams=num_beams, fov_deg=fov, beam_endpoint=endpoint)
    np.testing.assert_allclose(
        ring_angles(num_beams, fov, endpoint), np.asarray(beam_angles(cfg)), atol=1e-6
    )


def _free_poses(scene, rng, n):
    """n random (x, y, yaw) at cells at least 0.3 m from every box."""
    cells = np.argwhere(~scene.grid)
    xy = scene.cell_to_world(cells[rng.choice(len(cells), 8 * n, replace=False)])
    clear = ray_boxes(
        np.c_[np.repeat(xy, 16, 0), np.full(16 * len(xy), 0.4)],
        np.tile(np.c_[np.cos(np.arange(16) * np.pi / 8), np.sin(np.arange(16) * np.pi / 8),
                      np.zeros(16)], (len(xy), 1)),
        scene.boxes,
    ).reshape(len(xy), 16)  # fmt: skip
    ok = xy[(clear > 0.3).all(axis=1)][:n]
    return np.c_[ok, rng.uniform(-np.pi, np.pi, len(ok))]


@pytest.mark.parametrize("which", ["room", "office", "cluttered"])
def test_plan_ranges_match_the_ray_reference(which):
    """Boxes lower than the sensor are not seen, rotated boxes are hit on their faces."""
    rng = np.random.default_rng(0)
    scene = box_room_scene(1) if which == "room" else make_scene(which, 2)
    height = 0.4
    for x, y, yaw in _free_poses(scene, rng, 5):
        az = yaw + ring_angles(360, 360.0)
        dirs = np.c_[np.cos(az), np.sin(az)]
        got = plan_ranges(scene, np.array([x, y]), dirs, height)
        want = ray_boxes(np.tile([x, y, height], (360, 1)), np.c_[dirs, np.zeros(360)],
                         scene.boxes)  # fmt: skip
        np.testing.assert_array_equal(np.isfinite(got), want >= 0)
        np.testing.assert_allclose(got[want >= 0], want[want >= 0], atol=1e-9)
    assert np.isinf(plan_ranges(scene, np.array([x, y]), dirs, -0.1)).all()


def test_plan_scan_points_and_noise():
    scene = make_scene("office", 0)
    start = scene_episodes(scene, 1, 0)[0].start
    kw = dict(num_beams=360, fov_deg=360.0, min_range=0.05, max_range=20.0,
              mount=(0.1, 0.0, 0.12), base_height=0.28)  # fmt: skip
    exact = plan_scan(scene, start, **kw)
    x, y, yaw = (float(v) for v in start)
    origin = np.array([x + 0.1 * np.cos(yaw), y + 0.1 * np.sin(yaw)])
    r = np.linalg.norm(exact - origin, axis=1)
    az = yaw + ring_angles(360, 360.0)
    want = ray_boxes(np.tile([*origin, 0.4], (360, 1)), np.c_[np.cos(az), np.sin(az),
                     np.zeros(360)], scene.boxes)  # fmt: skip
    in_range = want[(want >= 0.05) & (want <= 20)]
    np.testing.assert_allclose(np.sort(r), np.sort(in_range), atol=1e-5)  # float32 start
    noisy = plan_scan(scene, start, **kw, range_noise=0.01, seed=3)
    dev = np.linalg.norm(noisy - origin, axis=1) - r
    assert 0.007 < dev.std() < 0.013 and abs(dev.mean()) < 0.003
    np.testing.assert_array_equal(noisy, plan_scan(scene, start, **kw, range_noise=0.01, seed=3))
    few = plan_scan(scene, start, **{**kw, "max_range": 2.0})
    assert len(few) < len(exact) and (np.linalg.norm(few - origin, axis=1) <= 2.0).all()


def test_scene_show_writes_the_picture(tmp_path):
    out = tmp_path / "pic" / "scene.png"
    res = CliRunner().invoke(app, ["scene", "show", "--family", "aliased", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = CliRunner().invoke(app, ["scene", "show", "--family", "castle", "--out", str(out)])
    assert bad.exit_code == 2 and "castle" in bad.stderr and len(bad.stderr.splitlines()) == 1
