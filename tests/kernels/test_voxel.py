"""Voxel downsampling against a NumPy centroid reference, invariances and the capacity rule."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from rtnav.kernels.voxel import voxel_downsample

_jit = jax.jit(voxel_downsample, static_argnames=("voxel", "capacity"))


def _reference(p, m, voxel=0.1):
    q = p[m].astype(np.float64)
    keys = np.floor(q / voxel).astype(np.int64)
    groups: dict = {}
    for pt, (kx, ky) in zip(q, keys, strict=True):
        groups.setdefault((ky, kx), []).append(pt)
    return np.array([np.mean(groups[k], axis=0) for k in sorted(groups)])


def test_centroids_in_key_order():
    rng = np.random.default_rng(0)
    p = rng.uniform(-3, 3, (2, 1500, 2)).astype(np.float32)
    m = rng.uniform(size=(2, 1500)) < 0.7
    p[~m] = np.nan  # masked garbage must not leak
    out, keep = _jit(p, m, capacity=2048)
    for b in range(2):
        ref = _reference(p[b], m[b])
        assert int(keep[b].sum()) == len(ref)
        assert not keep[b, len(ref) :].any()
        np.testing.assert_allclose(np.asarray(out[b, : len(ref)]), ref, atol=1e-5)
    assert np.all(np.isfinite(np.asarray(out)))


def test_order_and_padding_invariance_bitwise():
    rng = np.random.default_rng(1)
    p = rng.uniform(-2, 2, (800, 2)).astype(np.float32)
    m = rng.uniform(size=800) < 0.8
    base = _jit(p, m, capacity=512)
    perm = rng.permutation(800)
    shuffled = _jit(p[perm], m[perm], capacity=512)
    pp = np.concatenate([p, rng.uniform(-2, 2, (100, 2)).astype(np.float32)])
    pm = np.concatenate([m, np.zeros(100, bool)])
    padded = _jit(pp, pm, capacity=512)
    for other in (shuffled, padded):
        np.testing.assert_array_equal(np.asarray(base[0]), np.asarray(other[0]))
        np.testing.assert_array_equal(np.asarray(base[1]), np.asarray(other[1]))


def test_overflow_keeps_even_stride_of_voxels():
    # 40 x 40 distinct voxels (1600) into capacity 100: ranks floor(i * 1600 / 100) = 16 i
    g = (np.stack(np.meshgrid(np.arange(40), np.arange(40)), -1).reshape(-1, 2) + 0.5) * 0.1
    p = g.astype(np.float32)
    out, keep = _jit(p, np.ones(len(p), bool), capacity=100)
    ref = _reference(p, np.ones(len(p), bool))[::16]
    assert bool(keep.all())
    np.testing.assert_allclose(np.asarray(out), ref, atol=1e-6)


def test_batched_leading_dims_and_errors():
    p = np.zeros((2, 3, 10, 2), np.float32)
    out, keep = voxel_downsample(p, np.ones((2, 3, 10), bool), capacity=4)
    assert out.shape == (2, 3, 4, 2) and keep.shape == (2, 3, 4)
    assert np.asarray(keep.sum(-1) == 1).all()  # ten identical points, one voxel
    with pytest.raises(ValueError, match="mask"):
        voxel_downsample(p, np.ones((2, 3, 9), bool))
    with pytest.raises(ValueError, match="voxel"):
        voxel_downsample(p, np.ones((2, 3, 10), bool), voxel=0.0)
