"""Reliability labels from the simulator's errors of the route estimate (docs/method.md).

bearing bad if |bearing error| > 30 deg; distance bad if |distance error| > 0.5 m; pose bad if
either. A value exactly at the tolerance is good (the paper's "within tolerance" is <=).
"""

from __future__ import annotations

import numpy as np

from rtnav.reliability.guard import BEARING_BAD_DEG, DISTANCE_BAD_M

HEADS = ("pose", "bearing", "distance")
LABEL_COLUMNS = ("bad_pose", "bad_bearing", "bad_distance")


def labels_from_errors(
    bearing_error_deg: np.ndarray,
    distance_error_m: np.ndarray,
    bearing_bad_deg: float = BEARING_BAD_DEG,
    distance_bad_m: float = DISTANCE_BAD_M,
) -> np.ndarray:
    """[N] bearing errors (deg, signed or not) and [N] distance errors (m) -> bad [N, 3] bool
    (pose, bearing, distance). ValueError on NaN errors: an unknown truth has no label."""
    b = np.abs(np.asarray(bearing_error_deg, np.float64))
    d = np.abs(np.asarray(distance_error_m, np.float64))
    if b.shape != d.shape or b.ndim != 1:
        raise ValueError(f"errors must be two [N] arrays, got shapes {b.shape} and {d.shape}")
    for name, v in (("bearing_error_deg", b), ("distance_error_m", d)):
        if np.isnan(v).any():
            raise ValueError(f"{name} has {int(np.isnan(v).sum())} NaN value(s): no label")
    bad_b = b > bearing_bad_deg
    bad_d = d > distance_bad_m
    return np.stack([bad_b | bad_d, bad_b, bad_d], axis=-1)


def training_targets(
    bad: np.ndarray,
    bearing_error_deg: np.ndarray,
    distance_error_m: np.ndarray,
    aux_bearing_deg: tuple[float, ...] = (),
    aux_distance_m: tuple[float, ...] = (),
) -> np.ndarray:
    """The MLP's targets [N, 3 + A] float32: the three labels, then one auxiliary 0/1 target
    per extra tolerance (|bearing error| > t deg, then |distance error| > t m). The extra
    tolerances teach the trunk how far off an estimate is, not only which side of the label's
    tolerance it lies (fewer rows are needed for the same ranking)."""
    b = np.abs(np.asarray(bearing_error_deg, np.float64))[:, None]
    d = np.abs(np.asarray(distance_error_m, np.float64))[:, None]
    aux = [b > np.asarray(aux_bearing_deg, np.float64)[None], d > np.asarray(aux_distance_m)[None]]
    return np.concatenate([np.asarray(bad, bool), *aux], axis=1).astype(np.float32)
