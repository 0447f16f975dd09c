"""Simulated logs: the walks, the cast sensor against the independent NumPy ray caster, and one
short end-to-end collection (rows from the replay, resuming, settings check)."""

from __future__ import annotations

from dataclasses import replace

import jax
import numpy as np
import pytest

from rtnav.envs.episodes import Episode
from rtnav.envs.planning import nav_grid
from rtnav.evaluation.episode_pool import episode_pool
from rtnav.logs.replay import DEFAULT_REPLAY
from rtnav.train_reliability import sim_logs
from rtnav.train_reliability.rows import read_rows
from rtnav.train_reliability.sim_logs import Caster, SimLogConfig, collect_sim_logs, walk
from tests.envs.ray_reference import ray_boxes


@pytest.fixture(scope="module")
def office():
    pool, scenes = episode_pool("office", 1, 200)
    return pool[0], scenes[pool[0].scene_seed]


def _arc(path: np.ndarray) -> float:
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def test_walk_passes_follow_the_path(office):
    ep, scene = office
    cfg = SimLogConfig(passes="frf", lateral=0.25)
    pose = walk(scene, ep, cfg, np.random.default_rng(0))
    n = len(pose) // 3
    assert len(pose) == 3 * n and n == int(np.ceil(_arc(ep.path) / cfg.step - 1e-3)) + 1
    fwd, rev, again = pose[:n], pose[n : 2 * n], pose[2 * n :]
    # Each pass stays within the lateral offset of the path; the reverse pass runs backwards.
    for p in (fwd, rev, again):
        d = np.min(np.hypot(*(p[:, None, :2] - _dense(ep.path)[None]).transpose(2, 0, 1)), 1)
        assert d.max() <= cfg.lateral + 0.02
    assert np.hypot(*(fwd[0, :2] - ep.path[0])) <= cfg.lateral + 1e-6
    assert np.hypot(*(rev[0, :2] - ep.path[-1])) <= cfg.lateral + 1e-6
    # Headings: along the direction of travel (jitter aside), opposite in the reverse pass.
    for p in (fwd, rev):
        step = np.diff(p[:, :2], axis=0)
        moving = np.hypot(*step.T) > 0.3
        travel = np.arctan2(step[:, 1], step[:, 0])
        err = np.abs(np.angle(np.exp(1j * (p[:-1, 2] - travel))))[moving]
        assert np.median(err) < np.deg2rad(15.0)
    assert np.asarray(nav_grid(scene).is_free(pose[:, :2])).mean() > 0.9
    np.testing.assert_array_equal(pose, walk(scene, ep, cfg, np.random.default_rng(0)))


def _dense(path: np.ndarray, step: float = 0.02) -> np.ndarray:
    return sim_logs._resample(np.asarray(path, np.float64), step)


def test_caster_matches_the_numpy_ray_caster(office):
    ep, scene = office
    cfg = SimLogConfig(range_noise=0.0, dropout=0.0, cast_batch=8)
    lidar = cfg.lidar(20.0)
    pose = walk(scene, ep, replace(cfg, lateral=0.0), np.random.default_rng(1))[:5]
    ranges, valid = Caster(lidar, cfg.cast_batch).ranges(scene, pose, jax.random.PRNGKey(0))
    assert ranges.shape == valid.shape == (5, 180) and valid.mean() > 0.8
    # The log beam convention: reading i at -90 + i deg, counter-clockwise from forward.
    a = np.deg2rad(-90.0 + np.arange(180))
    for (x, y, yaw), r, v in zip(pose, ranges, valid, strict=True):
        dirs = np.stack([np.cos(yaw + a), np.sin(yaw + a), np.zeros_like(a)], axis=-1)
        z = sim_logs.KinematicConfig().base_height + lidar.mount[2]
        ref = ray_boxes(np.tile([x, y, z], (180, 1)), dirs, scene.boxes)
        ref_ok = (ref >= lidar.min_range) & (ref <= lidar.max_range)
        np.testing.assert_array_equal(v, ref_ok)
        assert np.abs(r[v] - ref[v]).max() < 2e-3


def test_config_errors():
    with pytest.raises(ValueError, match="scene family"):
        SimLogConfig(families=("nowhere",))
    with pytest.raises(ValueError, match="passes"):
        SimLogConfig(passes="f")
    with pytest.raises(ValueError, match="passes"):
        SimLogConfig(passes="fx")
    with pytest.raises(ValueError, match="drift"):
        SimLogConfig(drift_min=2.0, drift_max=1.0)


def test_rows_from_replay_errors_and_ids():
    class _Rev:
        scan = np.array([4, 9])

        def __len__(self):
            return 2

    class _Result:
        revisits = _Rev()
        features = np.arange(8.0).reshape(2, 4)
        target_estimate = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
        target_truth = np.array([[1.0, 1.0, 0.0], [1.0, -1.0, 0.0]])

    ep = Episode(
        episode_id=6, trajectory_id=3, scene_id="s", family="office", scene_seed=11,
        start=np.zeros(3), goal=np.ones(2), path=np.array([[0.0, 0.0], [1.0, 1.0]]),
        geodesic_distance=1.4, instruction="",
    )  # fmt: skip
    cols = sim_logs.rows_from_replay(_Result(), ep, "office", ("a", "b", "c"))
    np.testing.assert_allclose(cols["bearing_error_deg"], [-45.0, 135.0], atol=1e-9)
    root2 = np.sqrt(2.0)
    np.testing.assert_allclose(cols["distance_error_m"], [root2 - 1.0, 2.0 - root2], atol=1e-9)
    np.testing.assert_array_equal(cols["features"], [[0, 1, 2], [4, 5, 6]])
    np.testing.assert_array_equal(cols["step"], [4, 9])
    assert set(cols["config"]) == {sim_logs.CONFIG_NAME} and set(cols["scene_seed"]) == {11}


@pytest.mark.slow
def test_collection_end_to_end(tmp_path):
    cfg = SimLogConfig(
        families=("office",), episodes=1, batch_episodes=1, drift_min=0.0, drift_max=0.0
    )
    # The recording-order window (3 candidates): with an exact prior its right anchor is
    # among them and few look-alikes are (the default 28 nearest pick some in small offices).
    replay = replace(DEFAULT_REPLAY, window="sequence")
    files = collect_sim_logs(tmp_path, cfg, replay)
    assert [f.name for f in files] == ["rows-office-200-0000.parquet"]
    rows = read_rows(tmp_path)
    assert len(rows.bad) > 5 and set(rows.config) == {sim_logs.CONFIG_NAME}
    assert rows.schema.names == sim_logs.schema(replay).names
    # An exact prior in a static scene: almost every revisit's target is seen right.
    assert rows.bad[:, 1].mean() < 0.2
    stamp = files[0].stat().st_mtime_ns
    assert collect_sim_logs(tmp_path, cfg, replay) == files
    assert files[0].stat().st_mtime_ns == stamp  # resumed: nothing rewritten
    with pytest.raises(ValueError, match="other settings"):
        collect_sim_logs(tmp_path, replace(cfg, lateral=0.1), replay)
