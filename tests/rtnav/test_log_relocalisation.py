"""The replay's relocalisation rule on synthetic logs (boxes, the independent NumPy ray caster
of the env tests, written as CARMEN logs): place recognition finds the right anchors when the
prior is displaced by metres, a reverse revisit of a corridor registers onto a submap where a
single anchor cannot, the merged window, the submaps' geometry, and the former rule."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rtnav.envs.lidar_logs import se2
from rtnav.envs.lidar_logs.carmen_write import write_carmen
from rtnav.envs.lidar_logs.drift import DriftConfig
from rtnav.envs.lidar_logs.revisits import REVERSE, SAME
from rtnav.logs.replay import DEFAULT_REPLAY, merge_windows, replay_log
from rtnav.memory.submaps import SubmapConfig, anchor_submaps, path_window
from rtnav.tracking.relocalisation import FORMER_RELOCALISATION, RelocalisationConfig
from rtnav.tracking.tracker_config import DEFAULT_TRACKER
from tests.envs.ray_reference import ray_boxes
from tests.rtnav.test_log_replay import DT, NO_RETURN, _boxes, trajectory

FAST = replace(DEFAULT_TRACKER, recovery_yaw_seeds=12)
"""Fewer recovery seeds (every 30 deg) keep the registrations of these tests quick."""


def _cast(pose, boxes, max_range=20.0):
    a = np.deg2rad(-90.0 + np.arange(180))
    out = np.empty((len(pose), 180))
    rng = np.random.default_rng(0)
    for i, (x, y, yaw) in enumerate(pose):
        d = np.stack([np.cos(yaw + a), np.sin(yaw + a), np.zeros_like(a)], axis=-1)
        r = ray_boxes(np.tile([x, y, 0.3], (180, 1)), d, boxes)
        r = np.where(r > 0, r + rng.normal(0, 0.01, 180), NO_RETURN)
        out[i] = np.where(r > max_range, NO_RETURN, np.round(r, 2))
    return out


@pytest.fixture(scope="module")
def displaced_log(tmp_path_factory):
    """Two laps of the room; the second lap's odometry is the truth moved 18 m and turned 40
    deg, so its prior lies outside the room."""
    pose, lap = trajectory(("fwd", "fwd"))
    odom = pose.copy()
    moved = se2.compose(np.array([16.0, 8.0, np.deg2rad(40.0)]), pose[lap == 1])
    odom[lap == 1] = moved
    path = tmp_path_factory.mktemp("logs") / "displaced.log.gz"
    write_carmen(
        path, _cast(pose, _boxes()), pose, odometry=odom, timestamp=DT * np.arange(len(pose))
    )
    return path


def _displaced(path, relocalisation, nearest=4):
    cfg = replace(
        DEFAULT_REPLAY, drift=DriftConfig(use_recorded="always"), tracker=FAST, nearest=nearest,
        relocalisation=relocalisation,
    )  # fmt: skip
    return replay_log(path, cfg)


@pytest.mark.slow
def test_place_recognition_finds_the_anchors_a_displaced_prior_misses(displaced_log):
    place = RelocalisationConfig(
        prior_nearest=4, place=replace(RelocalisationConfig().place, top=4)
    )
    got = _displaced(displaced_log, place)
    before = _displaced(displaced_log, FORMER_RELOCALISATION)
    same = got.revisits.direction == SAME
    assert same.sum() >= 40 and got.odometry_source == "recorded"
    assert np.median(got.ref_prior_error_t[same]) > 3.0  # the prior is metres off
    # The prior's 4 nearest rarely hold an anchor of the revisit (only where the moved lap
    # passes over the room again); the place search's always do.
    assert before.window_hit[same].mean() < 0.3 and before.success[same].mean() < 0.5
    assert got.window_hit[same].mean() >= 0.95
    assert got.success[same].mean() >= 0.9
    assert got.window.shape[1] == 8 and (got.window[:, 0] >= 0).all()


def _corridor_boxes() -> np.ndarray:
    """A 40 m x 2.4 m corridor, closed at both ends, with irregular pillars on both walls."""
    t, h = 0.1, 2.0
    walls = [[20, 0, 20, t, 0, h], [20, 2.4, 20, t, 0, h], [0, 1.2, t, 1.2, 0, h],
             [40, 1.2, t, 1.2, 0, h]]  # fmt: skip
    rng = np.random.default_rng(3)
    pillars = []
    for side in (0.0, 2.4):
        x = 1.0
        while x < 39.0:
            w = rng.uniform(0.15, 0.5)
            pillars.append([x, side, w, rng.uniform(0.15, 0.35), 0.0, h])
            x += rng.uniform(1.5, 4.0)
    return np.asarray(walls + pillars, np.float64)


@pytest.fixture(scope="module")
def corridor_log(tmp_path_factory):
    """Along the corridor and back (an on-the-spot U-turn), 8 m sensor window."""
    xs = np.arange(1.5, 38.51, 0.5)
    out = np.stack([xs, np.full_like(xs, 1.2), np.zeros_like(xs)], axis=-1)
    turn = np.stack([np.full(5, 38.5), np.full(5, 1.2), np.linspace(0, np.pi, 7)[1:-1]], -1)
    back = np.stack([xs[::-1], np.full_like(xs, 1.2), np.full_like(xs, np.pi)], axis=-1)
    pose = np.concatenate([out, turn, back])
    path = tmp_path_factory.mktemp("logs") / "corridor.log.gz"
    ranges = _cast(pose, _corridor_boxes(), max_range=8.0)
    write_carmen(path, ranges, pose, timestamp=DT * np.arange(len(pose)))
    return path


def _corridor(path, relocalisation):
    cfg = replace(
        DEFAULT_REPLAY, drift=DriftConfig(scale=0.0), tracker=FAST, max_range=8.0, nearest=2,
        relocalisation=relocalisation,
    )  # fmt: skip
    return replay_log(path, cfg)


@pytest.mark.slow
def test_a_reverse_revisit_registers_onto_a_submap_not_a_single_anchor(corridor_log):
    # The submap spans the sensor's 8 m reach (8 anchors each side): the reverse view then lies
    # inside it, where a mirrored pose (the corridor's walls fit both ways) does not.
    rule = RelocalisationConfig(
        candidates="prior", confidence="tracker", submap=SubmapConfig(neighbours=8)
    )
    submap = _corridor(corridor_log, rule)
    single = _corridor(corridor_log, replace(rule, submap=SubmapConfig(neighbours=0)))
    former = _corridor(corridor_log, FORMER_RELOCALISATION)
    rev = submap.revisits.direction == REVERSE
    assert rev.sum() >= 40 and submap.window_hit[rev].all()
    assert submap.success[rev].mean() >= 0.8
    assert single.success[rev].mean() <= 0.3 and former.success[rev].mean() <= 0.3


def test_submaps_compose_the_neighbours_in_the_anchor_frame():
    rng = np.random.default_rng(2)
    k, p = 6, 8
    world = rng.uniform(-5, 5, (k, p, 2))
    pose = np.concatenate([rng.uniform(-3, 3, (k, 2)), rng.uniform(-np.pi, np.pi, (k, 1))], -1)
    local = se2.transform(se2.invert(pose), world)  # each anchor's points in its frame
    mask = np.ones((k, p), bool)
    mask[2, 5:] = False
    pts, msk = anchor_submaps(local, mask, pose, count=5, config=SubmapConfig(1, 64, 1e-3, 4))
    for c in range(6):
        got = se2.transform(pose[c], pts[c][msk[c]]) if c < 5 else np.zeros((0, 2))
        want = [world[j][mask[j]] for j in (c - 1, c, c + 1) if 0 <= j < 5 and c < 5]
        want = np.concatenate(want) if want else np.zeros((0, 2))
        assert got.shape == want.shape
        np.testing.assert_allclose(np.sort(got, axis=0), np.sort(want, axis=0), atol=1e-4)


def test_path_window_and_merged_windows():
    path = np.array([0.0, 0.2, 0.6, 1.0, 1.1, 1.7, 2.4])
    np.testing.assert_array_equal(
        path_window(path, np.array([6, 2]), back=1.5, step=0.5),
        [[6, 5, 4, -1], [2, 0, -1, -1]],
    )
    win = merge_windows(np.array([[3, 1], [2, -1]]), np.array([[1, 5, 3], [4, 2, 2]]))
    np.testing.assert_array_equal(win, [[3, 1, -1, 5, -1], [2, -1, 4, -1, -1]])


def test_relocalisation_settings_are_checked():
    with pytest.raises(ValueError, match="candidates"):
        RelocalisationConfig(candidates="oracle")
    with pytest.raises(ValueError, match="confidence"):
        RelocalisationConfig(confidence="vibes")
    with pytest.raises(ValueError, match="registration"):
        RelocalisationConfig(registration="both")
    with pytest.raises(ValueError, match="query_back"):
        RelocalisationConfig(query_back=-1.0)
    assert replace(DEFAULT_REPLAY, relocalisation=FORMER_RELOCALISATION).candidates == 28
    assert DEFAULT_REPLAY.candidates == 28
