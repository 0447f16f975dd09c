"""Known transforms are recovered; no overlap gives a low score and never a NaN."""

from __future__ import annotations

import jax
import numpy as np

from rtnav.kernels import icp
from tests.kernels import scenes

P = 512


def _pair(rng, segs, scan_pose, anchor_pose, max_range=4.5):
    """Scan and anchor of one sampled world, each with its own noise and range cut.

    Returns ((scan, mask), (anchor, mask), overlap = shared world points / anchor points).
    """
    world = scenes.sample(segs, 0.1, rng, 0.0)
    views = []
    for pose in (scan_pose, anchor_pose):
        local = scenes.to_frame(pose, world)
        seen = np.hypot(local[:, 0], local[:, 1]) <= max_range
        views.append((local + rng.normal(0.0, 0.003, world.shape), seen))
    (scan, s_seen), (anchor, a_seen) = views
    overlap = np.sum(s_seen & a_seen) / np.sum(a_seen)
    return scenes.pad(scan[s_seen], P, rng), scenes.pad(anchor[a_seen], P, rng), overlap


def _batch(rng, yaws, shift=0.5):
    segs = scenes.room_segments(np.random.default_rng(7), size=(9.0, 7.0), boxes=4)
    rows = []
    for yaw in yaws:
        sp = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)])
        ap = sp.copy()
        ap[:2] += rng.uniform(-shift, shift, 2)
        ap[2] = sp[2] + yaw
        (s, sm), (a, am), overlap = _pair(rng, segs, sp, ap)
        rows.append((s, sm, a, am, scenes.relative(sp, ap), overlap))
    scan, smask, anchor, amask, truth, overlap = (np.stack(x) for x in zip(*rows, strict=True))
    assert overlap.min() >= 0.6, overlap  # at least 60 % of the anchor is in the scan
    return scan, smask, anchor[:, None], amask[:, None], truth, overlap


def _errors(pose, truth):
    pose = np.asarray(pose, np.float64)
    err_t = np.hypot(pose[:, 0] - truth[:, 0], pose[:, 1] - truth[:, 1])
    err_r = np.abs((pose[:, 2] - truth[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    return err_t, np.rad2deg(err_r)


def test_any_yaw_recovered_with_24_seeds(register_jit):
    rng = np.random.default_rng(0)
    yaws = np.deg2rad([180.0, -179.0, -95.0, -7.0, 33.0, 121.0])
    scan, smask, anchor, amask, truth, overlap = _batch(rng, yaws)
    assert overlap.min() < 0.9  # partial overlap is exercised
    init = icp.broadcast_seeds(icp.yaw_seeds(24), len(yaws), 1)
    out = register_jit(scan, smask, anchor, amask, init)
    err_t, err_r = _errors(out.best_pose[:, 0], truth)
    # the right basin: seeds 15 deg apart stop in point-to-point lock-in minima ~1 deg off
    assert np.all(err_t < 0.1) and np.all(err_r < 2.0), (err_t, err_r)
    assert np.all(np.asarray(out.confidence) > 0.5)
    # a fine re-seed around the global answer then recovers the transform
    fine = icp.tracking_seeds(out.best_pose, (-2.0, -1.0, 0.0, 1.0, 2.0))
    out = register_jit(scan, smask, anchor, amask, fine)
    err_t, err_r = _errors(out.best_pose[:, 0], truth)
    assert np.all(err_t < 0.01) and np.all(err_r < 0.5), (err_t, err_r)


def test_tracking_seeds_refine_a_prior(register_jit):
    rng = np.random.default_rng(1)
    scan, smask, anchor, amask, truth, _ = _batch(rng, np.deg2rad([10.0, -140.0]))
    prior = truth[:, None].copy()
    prior[..., :2] += 0.2  # 28 cm and 3 deg off: one default seed within 1 deg
    prior[..., 2] += np.deg2rad(3.0)
    seeds = icp.tracking_seeds(prior.astype(np.float32))
    assert seeds.shape == (2, 1, 5, 3)
    out = register_jit(scan, smask, anchor, amask, seeds)
    err_t, err_r = _errors(out.best_pose[:, 0], truth)
    assert np.all(err_t < 0.01) and np.all(err_r < 0.5), (err_t, err_r)


def test_no_overlap_low_score_never_nan(register_jit):
    rng = np.random.default_rng(2)
    segs = scenes.room_segments(rng)
    (s, sm), (a, am), _ = _pair(rng, segs, np.zeros(3), np.zeros(3))
    far = (a + 100.0).astype(np.float32)  # nowhere near the scan under any seed
    empty = np.zeros_like(am)
    anchors = np.stack([far, a])[None]
    amasks = np.stack([am, empty])[None]
    seeds = icp.broadcast_seeds(icp.yaw_seeds(), 1, 2)
    out = register_jit(s[None], sm[None], anchors, amasks, seeds)
    for leaf in jax.tree.leaves(out):
        assert np.all(np.isfinite(np.asarray(leaf, np.float64)))
    assert np.all(np.asarray(out.score) == 0.0) and np.all(np.asarray(out.confidence) == 0.0)
    assert np.all(np.asarray(out.inliers) == 0) and np.all(np.asarray(out.basin_count) == 0)
    np.testing.assert_allclose(np.asarray(out.median_residual), 0.45)
    # an empty scan behaves the same way
    out = register_jit(s[None], np.zeros_like(sm)[None], a[None, None], am[None, None],
                       icp.broadcast_seeds(icp.yaw_seeds(), 1, 1))  # fmt: skip
    assert float(out.confidence.max()) == 0.0 and np.isfinite(np.asarray(out.rmse)).all()


def test_bad_shapes_raise():
    z = np.zeros
    scan, anchors, amask = z((1, 4, 2)), z((1, 2, 4, 2)), z((1, 2, 4), bool)
    with np.testing.assert_raises_regex(ValueError, "init"):
        icp.register(scan, z((1, 4), bool), anchors, amask, z((1, 3, 5, 3)))
    with np.testing.assert_raises_regex(ValueError, "scan_mask"):
        icp.register(scan, z((1, 5), bool), anchors, amask, z((1, 2, 5, 3)))
    with np.testing.assert_raises_regex(ValueError, "nn_method"):
        icp.ICPConfig(nn_method="approx")
