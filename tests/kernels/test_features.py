"""The per-attempt feature vector: names, shape, finiteness and agreement with its sources."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from rtnav.kernels import features, icp
from tests.kernels import scenes


@pytest.fixture(scope="module")
def attempt():
    rng = np.random.default_rng(0)
    segs = scenes.room_segments(rng, boxes=3)
    world = scenes.sample(segs, 0.1, rng, 0.003)
    s, sm = scenes.pad(scenes.to_frame(np.array([0.2, 0.1, 0.3]), world), 256, rng)
    near, nm = scenes.pad(scenes.to_frame(np.array([0.6, 0.0, 0.8]), world), 256, rng)
    far = (near + 50.0).astype(np.float32)
    a = np.stack([[near, far]]).reshape(1, 2, 256, 2)
    am = np.stack([[nm, nm]]).reshape(1, 2, 256)
    init = icp.broadcast_seeds(icp.yaw_seeds(24), 1, 2)
    reg, values = jax.jit(features.attempt_features)(s[None], sm[None], a, am, init)
    return reg, np.asarray(values), features.FEATURE_NAMES


def test_names_unique_documented_and_shape(attempt):
    reg, values, names = attempt
    assert names == features.FEATURE_NAMES
    assert len(set(names)) == len(names)
    assert values.shape == (1, 2, len(names)) and values.dtype == np.float32
    assert np.all(np.isfinite(values))
    doc = features.__doc__
    for name in names:  # every name appears in the docstring table (patterns count)
        generic = name.replace("a_", "{a,s}_", 1) if name.startswith("a_") else name
        generic = generic.replace("s_", "{a,s}_", 1) if name.startswith("s_") else generic
        for k in range(4):
            generic = generic.replace(f"basin{k}_", "basin{k}_")
        generic = generic.replace("eig0", "eig0..2").replace("eig1", "eig0..2")
        generic = generic.replace("eig2", "eig0..2")
        assert generic in doc, name


def test_values_agree_with_registration(attempt):
    reg, values, names = attempt
    col = {n: values[0, :, i] for i, n in enumerate(names)}
    np.testing.assert_allclose(col["confidence"], np.asarray(reg.confidence[0]))
    best = np.asarray(reg.best_seed[0])
    np.testing.assert_allclose(col["inliers"], np.asarray(reg.inliers[0])[[0, 1], best])
    np.testing.assert_allclose(col["distance"], np.hypot(*np.asarray(reg.best_pose[0, :, :2]).T))
    assert col["confidence"][0] > 0.5 and col["confidence"][1] == 0.0  # near vs unrelated
    # current vs next differences are antisymmetric for two candidates
    for n in names:
        if n.startswith("pair_d_") and n != "pair_d_bearing":
            np.testing.assert_allclose(col[n][0], -col[n][1], atol=1e-6)
    assert col["pair_d_confidence"][0] > 0.5
    assert col["basin0_dx"][0] == 0.0 and col["basin0_valid"][0] == 1.0
