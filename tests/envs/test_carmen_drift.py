"""The replay's odometry prior: random-walk drift statistics and the recorded/rebuilt choice."""

from __future__ import annotations

import numpy as np

from rtnav.envs.lidar_logs import se2
from rtnav.envs.lidar_logs.carmen import read_carmen
from rtnav.envs.lidar_logs.carmen_write import write_carmen
from rtnav.envs.lidar_logs.drift import (
    RANDOM_WALK,
    RECORDED,
    DriftConfig,
    odometry_is_truth,
    prior_odometry,
    random_walk,
)


def _wiggly(n=60, seed=0):
    rng = np.random.default_rng(seed)
    inc = np.stack([rng.uniform(0.2, 1.0, n), rng.normal(0, 0.05, n), rng.normal(0, 0.3, n)], 1)
    pose = [np.array([3.0, -2.0, 1.0])]
    for d in inc:
        pose.append(se2.compose(pose[-1], d))
    return np.asarray(pose)


def test_zero_drift_keeps_every_relative_pose():
    pose = _wiggly()
    odo = random_walk(pose, DriftConfig(scale=0.0))
    np.testing.assert_allclose(odo[0], 0.0)
    i, j = np.meshgrid(np.arange(len(pose)), np.arange(len(pose)), indexing="ij")
    a, b = se2.relative(pose[i], pose[j]), se2.relative(odo[i], odo[j])
    np.testing.assert_allclose(a[..., :2], b[..., :2], atol=1e-9)
    np.testing.assert_allclose(se2.wrap(a[..., 2] - b[..., 2]), 0.0, atol=1e-9)


def test_random_walk_grows_with_the_square_root_of_the_path():
    """Straight 1 m steps: after L metres the yaw error has std rotation * sqrt(L) and the
    along-track error std translation * sqrt(L) (rotation noise off)."""
    steps = 64
    pose = np.stack([np.arange(steps + 1.0), np.zeros(steps + 1), np.zeros(steps + 1)], 1)
    runs = 300
    yaw = np.array([random_walk(pose, DriftConfig(seed=s))[-1, 2] for s in range(runs)])
    expect = np.deg2rad(0.5) * np.sqrt(steps)
    assert abs(yaw.std() / expect - 1) < 0.15 and abs(yaw.mean()) < 4 * expect / np.sqrt(runs)
    cfg = DriftConfig(rotation_deg=0.0, turn_fraction=0.0)
    x = np.array([random_walk(pose, DriftConfig(**{**cfg.__dict__, "seed": s}))[-1, 0]
                  for s in range(runs)])  # fmt: skip
    assert abs((x - steps).std() / (0.02 * np.sqrt(steps)) - 1) < 0.15
    twice = np.array(
        [random_walk(pose, DriftConfig(scale=2.0, seed=s))[-1, 2] for s in range(runs)]
    )
    assert abs(twice.std() / (2 * expect) - 1) < 0.15
    np.testing.assert_array_equal(random_walk(pose, DriftConfig(seed=4)),
                                  random_walk(pose, DriftConfig(seed=4)))  # fmt: skip


def test_recorded_odometry_used_unless_it_is_the_corrected_pose(tmp_path):
    pose = _wiggly(10)
    same = read_carmen(write_carmen(tmp_path / "a.log", np.ones((11, 180)), pose))
    assert odometry_is_truth(same)
    odo, src = prior_odometry(same)
    assert src == RANDOM_WALK and not np.allclose(odo, pose)
    drifted = pose + np.array([0.5, -0.2, 0.1])
    own = read_carmen(write_carmen(tmp_path / "b.log", np.ones((11, 180)), pose, odometry=drifted))
    assert not odometry_is_truth(own)
    odo, src = prior_odometry(own)
    assert src == RECORDED
    np.testing.assert_array_equal(odo, drifted)
    assert prior_odometry(own, DriftConfig(use_recorded="never"))[1] == RANDOM_WALK
