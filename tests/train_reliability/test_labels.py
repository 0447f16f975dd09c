"""Labels from errors against hand-built cases (docs/method.md tolerances: 30 deg, 0.5 m)."""

from __future__ import annotations

import numpy as np
import pytest

from rtnav.train_reliability.labels import labels_from_errors, training_targets


@pytest.mark.parametrize(
    ("bearing", "distance", "pose", "bad_bearing", "bad_distance"),
    [
        (0.0, 0.0, False, False, False),
        (30.0, 0.5, False, False, False),  # exactly at the tolerance: within it
        (30.01, 0.0, True, True, False),
        (-31.0, 0.1, True, True, False),  # signed bearing error: its magnitude counts
        (10.0, 0.5001, True, False, True),
        (-5.0, -0.7, True, False, True),  # signed distance error
        (179.0, 3.0, True, True, True),
    ],
)
def test_hand_built_cases(bearing, distance, pose, bad_bearing, bad_distance):
    got = labels_from_errors(np.array([bearing]), np.array([distance]))
    assert got.dtype == bool and got.shape == (1, 3)
    assert got[0].tolist() == [pose, bad_bearing, bad_distance]


def test_pose_is_either_component():
    rng = np.random.default_rng(0)
    b, d = rng.uniform(-90, 90, 500), rng.uniform(0, 1.5, 500)
    got = labels_from_errors(b, d)
    np.testing.assert_array_equal(got[:, 0], (np.abs(b) > 30) | (d > 0.5))


def test_nan_error_has_no_label():
    with pytest.raises(ValueError, match="bearing_error_deg has 1 NaN"):
        labels_from_errors(np.array([1.0, np.nan]), np.array([0.1, 0.2]))


def test_shapes_must_match():
    with pytest.raises(ValueError, match="two \\[N\\] arrays"):
        labels_from_errors(np.zeros(3), np.zeros(4))


def test_training_targets_hand_built():
    """Labels first, then |bearing| beyond each extra tolerance, then |distance| beyond each."""
    bearing = np.array([5.0, -25.0, 50.0, 30.0])
    distance = np.array([0.1, 0.8, 0.3, 2.5])
    bad = labels_from_errors(bearing, distance)
    t = training_targets(bad, bearing, distance, (20.0, 45.0), (0.25, 1.0))
    expected = np.array(
        [
            [0, 0, 0, 0, 0, 0, 0],
            [1, 0, 1, 1, 0, 1, 0],
            [1, 1, 0, 1, 1, 1, 0],
            [1, 0, 1, 1, 0, 1, 1],
        ],
        np.float32,
    )
    np.testing.assert_array_equal(t, expected)
    assert training_targets(bad, bearing, distance).shape == (4, 3)
