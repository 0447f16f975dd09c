"""Revisit finder on a synthetic trajectory with planted revisits; the log clock."""

from __future__ import annotations

import numpy as np
import pytest

from rtnav.envs.lidar_logs.revisits import (
    OBLIQUE,
    REVERSE,
    SAME,
    RevisitConfig,
    find_revisits,
    log_clock,
    timestamps_usable,
)


def planted():
    """Pass 1 east along y = 0 (x = 0..20, 0.25 m steps, 0.5 s apart; anchors every 1 m);
    after a logging gap, pass 2 west along y = 0.3 (reverse), pass 3 east along y = -0.5
    (same), pass 4 north along x = 10.2 from y = -5 to 5 (oblique); then pass 5 east along
    y = 3 (no revisits: 3 m away). Returns (pose [N, 3], time [N], anchor_scan [K], pass [N])."""
    xs = np.arange(0.0, 20.0 + 1e-9, 0.25)
    legs = [
        (np.stack([xs, 0 * xs, 0 * xs], 1), 0.0),
        (np.stack([xs[::-1], 0 * xs + 0.3, 0 * xs + np.pi], 1), 200.0),
        (np.stack([xs, 0 * xs - 0.5, 0 * xs], 1), 400.0),
        (np.stack([0 * xs[:41] + 10.2, xs[:41] - 5.0, 0 * xs[:41] + np.pi / 2], 1), 600.0),
        (np.stack([xs, 0 * xs + 3.0, 0 * xs], 1), 800.0),
    ]
    pose = np.concatenate([p for p, _ in legs])
    time = np.concatenate([t0 + 0.5 * np.arange(len(p)) for p, t0 in legs])
    which = np.concatenate([np.full(len(p), i) for i, (p, _) in enumerate(legs)])
    return pose, time, np.arange(0, len(xs), 4), which


def test_planted_revisits_found_and_classed():
    pose, time, anchors, which = planted()
    rev = find_revisits(pose, time, anchors)
    got = set(rev.scan.tolist())
    # Every scan of passes 2 and 3 is within sqrt(0.5^2 + 0.5^2) < 1 m of a pass-1 anchor.
    assert set(np.nonzero((which == 1) | (which == 2))[0]) <= got
    # Pass 4 crosses pass 1 at x = 10.2: the scans with |y| <= sqrt(1 - 0.2^2).
    p4 = np.nonzero(which == 3)[0]
    assert set(p4[np.abs(pose[p4, 1]) <= np.sqrt(1 - 0.2**2) + 1e-9]) <= got
    # Within pass 1, and pass 5 (3 m away from any anchor), nothing.
    assert not got & set(np.nonzero((which == 0) | (which == 4))[0])
    cls = dict(zip(rev.scan.tolist(), rev.direction.tolist(), strict=True))
    assert {cls[s] for s in np.nonzero(which == 1)[0]} == {REVERSE}
    assert {cls[s] for s in np.nonzero(which == 2)[0]} == {SAME}
    assert {cls[s] for s in p4 if s in cls} == {OBLIQUE}
    # The reference anchor is the nearest one: pass 2 at x -> the anchor closest to x.
    ax = pose[anchors, 0]
    for s, a in zip(rev.scan, rev.anchor, strict=True):
        if which[s] == 1:
            assert abs(ax[a] - pose[s, 0]) == np.min(np.abs(ax - pose[s, 0])) <= 0.5
    assert np.all(rev.distance <= 1.0) and np.all(rev.gap >= 60.0)
    assert rev.counts()["reverse"] == int(np.sum(which == 1))


def test_gap_and_radius_bounds():
    """One anchor at the origin; later scans at the radius / gap boundaries."""
    pose = np.array([[0, 0, 0], [0.999, 0, 0], [1.001, 0, 0], [0.5, 0, 0], [0.0, 0.9, 0.0]])
    time = np.array([0.0, 60.0, 60.0, 59.9, 1000.0])
    rev = find_revisits(pose, time, np.array([0]))
    np.testing.assert_array_equal(rev.scan, [1, 4])


@pytest.mark.parametrize(
    "deg, expect", [(44.0, SAME), (46.0, OBLIQUE), (134.0, OBLIQUE), (136.0, REVERSE),
                    (-170.0, REVERSE), (-30.0, SAME)],
)  # fmt: skip
def test_direction_thresholds(deg, expect):
    pose = np.array([[0, 0, 0.3], [0.2, 0.1, 0.3 + np.deg2rad(deg)]])
    rev = find_revisits(pose, np.array([0.0, 100.0]), np.array([0]))
    assert rev.direction.tolist() == [expect]
    assert abs(np.rad2deg(rev.heading_diff[0]) - abs(deg)) < 1e-9


def test_clock_falls_back_to_path_when_timestamps_are_unusable():
    pose = np.stack([np.arange(5.0), np.zeros(5), np.zeros(5)], 1)
    ok = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    saturated = np.array([-0.4, -0.9, 4.29497e9, 4.29497e9, 4.29497e9])
    assert timestamps_usable(ok) and not timestamps_usable(saturated)
    t, src = log_clock(saturated, pose, RevisitConfig(path_speed=0.5))
    assert src == "path"
    np.testing.assert_allclose(t, np.arange(5.0) / 0.5)
    t, src = log_clock(ok, pose)
    assert src == "timestamps" and np.array_equal(t, ok)
    assert log_clock(saturated, pose, RevisitConfig(clock="timestamps"))[1] == "timestamps"


def test_bad_inputs():
    with pytest.raises(ValueError):
        find_revisits(np.zeros((3, 2)), np.zeros(3), np.array([0]))
    with pytest.raises(ValueError):
        find_revisits(np.zeros((3, 3)), np.zeros(3), np.array([5]))
    with pytest.raises(ValueError):
        RevisitConfig(clock="sundial")
