"""Scan Context: yaw of rotated copies within one sector, descriptor against a loop count."""

from __future__ import annotations

import jax
import numpy as np

from rtnav.kernels import scan_context as sc
from tests.kernels import scenes

_match = jax.jit(lambda s, sm, a, am: sc.match(sc.descriptor(s, sm), sc.descriptor(a, am)))


def test_descriptor_counts_bins():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-7, 7, (300, 2)).astype(np.float32)
    mask = rng.uniform(size=300) < 0.8
    h = rng.uniform(0, 2, 300).astype(np.float32)
    occ = np.asarray(sc.descriptor(pts, mask))
    hgt = np.asarray(sc.descriptor(pts, mask, heights=h))
    ref_o, ref_h = np.zeros((20, 60)), np.zeros((20, 60))
    for (x, y), m, z in zip(pts, mask, h, strict=True):
        r = np.hypot(x, y)
        if not m or r >= 6.0:
            continue
        i, j = int(r / 6.0 * 20), int((np.arctan2(y, x) + np.pi) / (2 * np.pi) * 60) % 60
        ref_o[i, j] = 1.0
        ref_h[i, j] = max(ref_h[i, j], z)
    np.testing.assert_array_equal(occ, ref_o)
    np.testing.assert_allclose(hgt, ref_h, rtol=1e-6)


def test_yaw_of_rotated_copies_within_one_sector():
    rng = np.random.default_rng(1)
    world = scenes.room_world(rng, size=(8.0, 6.0), boxes=3, spacing=0.05)
    s, sm = scenes.pad(scenes.to_frame(np.zeros(3), world), 1024, rng)
    yaws = np.deg2rad([0.0, 33.0, -90.0, 170.0, -123.0, 179.0])
    views = [scenes.pad(scenes.to_frame(np.array([0.0, 0.0, y]), world), 1024, rng) for y in yaws]
    a = np.stack([v[0] for v in views])[None]
    am = np.stack([v[1] for v in views])[None]
    out = _match(s[None], sm[None], a, am)
    err = (np.asarray(out.yaw[0]) - yaws + np.pi) % (2 * np.pi) - np.pi
    assert np.all(np.abs(err) <= np.deg2rad(6.0) + 1e-6), np.rad2deg(err)
    assert np.all(np.asarray(out.similarity) > 0.7)
    assert np.all(np.asarray(out.ring_key_distance) < 0.05)  # rotation leaves rings alike
    # an unrelated scene matches worse than every rotated copy
    other = scenes.room_world(np.random.default_rng(9), size=(3.0, 12.0), boxes=0, spacing=0.05)
    o, om = scenes.pad(other, 1024, rng)
    worse = _match(s[None], sm[None], np.stack([o] * 6)[None], np.stack([om] * 6)[None])
    assert float(worse.similarity.max()) < float(out.similarity.min())
    assert float(worse.agreeing.max()) < float(out.agreeing.min())
