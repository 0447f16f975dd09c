"""Batched float32 ICP against the independent float64 NumPy/SciPy reference, seed by seed."""

from __future__ import annotations

import numpy as np

from rtnav.kernels import icp
from tests.kernels import icp_reference, scenes

B, C, P, S = 3, 2, 400, 24


def _problem(rng):
    scan = np.zeros((B, P, 2), np.float32)
    smask = np.zeros((B, P), bool)
    anchors = np.zeros((B, C, P, 2), np.float32)
    amask = np.zeros((B, C, P), bool)
    for b in range(B):
        segs = scenes.room_segments(rng, size=tuple(rng.uniform(5, 9, 2)), boxes=3)
        pose = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)])
        pts = scenes.to_frame(pose, scenes.sample(segs, 0.1, rng, 0.01))
        scan[b], smask[b] = scenes.pad(pts, P, rng)
        for c in range(C):
            ap = pose + np.array([*rng.uniform(-0.8, 0.8, 2), rng.uniform(-np.pi, np.pi)])
            pts = scenes.to_frame(ap, scenes.sample(segs, 0.1, rng, 0.01))
            pts = pts[: len(pts) - 37 * c]  # ragged valid counts across candidates
            anchors[b, c], amask[b, c] = scenes.pad(pts, P, rng)
    return scan, smask, anchors, amask


def test_every_seed_matches_float64_reference(register_jit):
    rng = np.random.default_rng(42)
    scan, smask, anchors, amask = _problem(rng)
    init = np.array(icp.broadcast_seeds(icp.yaw_seeds(S), B, C))
    init[..., :2] = rng.uniform(-0.3, 0.3, (B, C, S, 2))  # non-zero initial translations too
    out = register_jit(scan, smask, anchors, amask, init)
    branched = []
    for b in range(B):
        tgt = scan[b][smask[b]].astype(np.float64)
        for c in range(C):
            src = anchors[b, c][amask[b, c]].astype(np.float64)
            for s in range(S):
                ref = icp_reference.icp_seed(src, tgt, init[b, c, s])
                pose = np.asarray(out.pose[b, c, s], np.float64)
                dyaw = (pose[2] - ref["pose"][2] + np.pi) % (2 * np.pi) - np.pi
                if np.hypot(*(pose[:2] - ref["pose"][:2])) >= 1e-3 or abs(dyaw) >= 1e-3:
                    # only a near-tie of two neighbours (or of a distance and the radius),
                    # where float32 rounding may take the other branch, excuses a difference
                    assert ref["margin"] < 1e-4, (b, c, s, ref["margin"])
                    branched.append((b, c, s))
                    continue
                where = f"row {b} candidate {c} seed {s}"
                assert int(out.inliers[b, c, s]) == ref["inliers"], where
                assert int(out.iterations[b, c, s]) == ref["iterations"], where
                assert bool(out.converged[b, c, s]) == ref["converged"], where
                for key in ("fitness", "overlap", "rmse", "mean_residual", "median_residual"):
                    assert abs(float(getattr(out, key)[b, c, s]) - ref[key]) < 1e-4, (key, where)
                assert abs(float(out.score[b, c, s]) - ref["score"]) < 1e-3 * (1 + ref["score"])
    assert len(branched) <= 0.03 * B * C * S, branched
    # per-candidate summaries are consistent with the per-seed fields
    best = np.asarray(out.best_seed)
    np.testing.assert_array_equal(best, np.argmax(np.asarray(out.score), -1))
    ovl = np.take_along_axis(np.asarray(out.overlap), best[..., None], -1)[..., 0]
    med = np.take_along_axis(np.asarray(out.median_residual), best[..., None], -1)[..., 0]
    conf = np.minimum(1.0, ovl * np.maximum(0.0, 1 - med / 0.45) * 1.5)
    np.testing.assert_allclose(np.asarray(out.confidence), conf, atol=1e-6)
