"""Two identical corridors side by side: the registration must report two strong basins."""

from __future__ import annotations

import numpy as np

from rtnav.kernels import icp
from tests.kernels import scenes

P = 512


def _corridor(y0):
    """A closed 6 x 2 m corridor centred at (0, y0) with a box near its +x end (no symmetry)."""
    segs = scenes.corridor_segments(6.0, 2.0, y0=y0, caps=True)
    box = scenes._box((1.8, y0 + 0.4), (0.6, 0.3))
    return segs + box


def _seeds():
    yaw = icp.yaw_seeds(24)
    shifted = [yaw.at[:, 1].set(dy) for dy in (-1.2, 1.2)]
    return np.concatenate([np.asarray(s) for s in shifted])[None, None]


def _register(register_jit, world_segs, rng):
    scan_pose = np.array([0.0, 2.0, 0.0])
    scan = scenes.to_frame(scan_pose, scenes.sample(world_segs, 0.1, rng, 0.003))
    anchor = scenes.sample(_corridor(0.0), 0.1, rng, 0.003)  # corridor A from its centre
    (s, sm), (a, am) = scenes.pad(scan, P, rng), scenes.pad(anchor, P, rng)
    return register_jit(s[None], sm[None], a[None, None], am[None, None], _seeds())


def test_identical_corridors_are_multimodal(register_jit):
    rng = np.random.default_rng(0)
    out = _register(register_jit, _corridor(0.0) + _corridor(4.0), rng)
    assert bool(out.multimodal[0, 0])
    assert float(out.ratio[0, 0]) >= 0.85
    lead = np.asarray(out.basin_pose[0, 0, :2])
    # the two best basins are the two corridors: anchor origin at y = -2 and y = +2
    np.testing.assert_allclose(np.sort(lead[:, 1]), [-2.0, 2.0], atol=0.05)
    np.testing.assert_allclose(lead[:, [0, 2]], 0.0, atol=0.05)


def test_single_corridor_is_not_multimodal(register_jit):
    rng = np.random.default_rng(0)
    out = _register(register_jit, _corridor(0.0), rng)
    assert not bool(out.multimodal[0, 0])
    assert float(out.ratio[0, 0]) < 0.85
    np.testing.assert_allclose(np.asarray(out.best_pose[0, 0]), [0.0, -2.0, 0.0], atol=0.05)
