"""Independent float64 NumPy/SciPy ICP with the same rules as `rtnav.kernels.icp`.

Nearest neighbours by cKDTree, threshold test d <= radius, closed-form 2-D least squares of the
absolute pose, the same iteration cap and convergence tolerances, statistics at the final pose.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _transform(pose, p):
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.stack([c * p[:, 0] - s * p[:, 1] + pose[0], s * p[:, 0] + c * p[:, 1] + pose[1]], -1)


def _fit(p, q):
    mp, mq = p.mean(0), q.mean(0)
    a, b = p - mp, q - mq
    yaw = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a * b))
    c, s = np.cos(yaw), np.sin(yaw)
    t = mq - np.array([c * mp[0] - s * mp[1], s * mp[0] + c * mp[1]])
    return np.array([t[0], t[1], yaw])


def icp_seed(src, tgt, init, radius=0.45, iters=16, min_corr=3, tol_t=1e-6, tol_r=1e-6):
    """One seed. src [N, 2], tgt [M, 2] float64 (valid points only). Returns a dict.

    `margin` is the smallest gap (m) met along the way between a nearest and a second-nearest
    distance, or between a nearest distance and the radius: below ~1e-5 m a float32
    implementation may legitimately take the other branch and follow another trajectory.
    """
    tree = cKDTree(tgt)
    pose = np.asarray(init, float).copy()
    n_it, conv = 0, False
    margin = np.inf

    def match(pose):
        nonlocal margin
        d, i = tree.query(_transform(pose, src), k=min(2, len(tgt)))
        d, i = d.reshape(len(src), -1), i.reshape(len(src), -1)
        gaps = [np.abs(d[:, 0] - radius)]
        if d.shape[1] > 1:
            gaps.append(np.where(d[:, 0] <= radius, d[:, 1] - d[:, 0], np.inf))
        margin = min(margin, float(np.min(gaps)))
        ok = d[:, 0] <= radius
        return d[:, 0], i[:, 0], ok

    for _ in range(iters):
        _, i, ok = match(pose)
        if ok.sum() < min_corr:
            break
        new = _fit(src[ok], tgt[i[ok]])
        dt = np.hypot(*(new[:2] - pose[:2]))
        dr = abs((new[2] - pose[2] + np.pi) % (2 * np.pi) - np.pi)
        pose, n_it = new, n_it + 1
        if dt <= tol_t and dr <= tol_r:
            conv = True
            break
    d, _, ok = match(pose)
    n = int(ok.sum())
    r = d[ok]
    med = float(np.median(r)) if n else radius
    overlap = n / max(1, min(len(src), len(tgt)))
    return dict(
        pose=pose, inliers=n, iterations=n_it, converged=conv,
        fitness=n / max(1, len(src)), overlap=overlap,
        rmse=float(np.sqrt(np.mean(r**2))) if n else radius,
        mean_residual=float(r.mean()) if n else radius, median_residual=med,
        score=overlap * max(0.0, 1 - med / radius) * np.sqrt(n), margin=margin,
    )  # fmt: skip
