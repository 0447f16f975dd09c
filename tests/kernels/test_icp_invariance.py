"""Masked padding and point order never change any output of `register`, bit for bit."""

from __future__ import annotations

import jax
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rtnav.kernels import icp
from tests.kernels import scenes

BASE, PADDED, S = 96, 150, 8
_register = jax.jit(icp.register)  # one compile per shape: BASE and PADDED
_init = np.asarray(icp.broadcast_seeds(icp.yaw_seeds(S), 1, 2))


def _scene(seed):
    rng = np.random.default_rng(seed)
    segs = scenes.room_segments(rng, size=(4.0, 3.0), boxes=1)
    out = []
    for pose in ([0.1, 0.0, 0.2], [0.4, -0.3, 1.9], [-0.2, 0.3, -2.5]):
        pts = scenes.to_frame(np.array(pose), scenes.sample(segs, 0.2, rng, 0.01))
        out.append(scenes.pad(pts, BASE, rng))
    (s, sm), (a0, m0), (a1, m1) = out
    return s[None], sm[None], np.stack([a0, a1])[None], np.stack([m0, m1])[None]


def _scatter(points, mask, rng):
    """Same valid points in random order at random slots of a longer, garbage-filled array."""
    lead = points.shape[:-2]
    out = rng.uniform(-30, 30, lead + (PADDED, 2)).astype(np.float32)
    om = np.zeros(lead + (PADDED,), bool)
    for idx in np.ndindex(*lead):
        slots = np.sort(rng.choice(PADDED, BASE, replace=False))
        perm = rng.permutation(BASE)
        out[idx][slots] = points[idx][perm]
        om[idx][slots] = mask[idx][perm]
    return out, om


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene=st.integers(0, 2**16), layout=st.integers(0, 2**16))
def test_padding_and_shuffle_change_nothing(scene, layout):
    s, sm, a, am = _scene(scene)
    rng = np.random.default_rng(layout)
    s2, sm2 = _scatter(s, sm, rng)
    a2, am2 = _scatter(a, am, rng)
    base = _register(s, sm, a, am, _init)
    moved = _register(s2, sm2, a2, am2, _init)
    for name in base.__dataclass_fields__:
        np.testing.assert_array_equal(
            np.asarray(getattr(base, name)), np.asarray(getattr(moved, name)), err_msg=name
        )
    assert int(base.inliers.max()) > 10  # the scene does register: the check is not vacuous


def _same(base, other, exact: bool) -> None:
    for name in base.__dataclass_fields__:
        x, y = np.asarray(getattr(base, name)), np.asarray(getattr(other, name))
        if exact or x.dtype.kind in "biu":
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5, err_msg=name)


def test_speed_settings_change_nothing():
    """Search formulation and unroll width change no bit; row chunking only float32 rounding
    (XLA may round the same row differently inside batches of other sizes)."""
    rows = [_scene(seed) for seed in (1, 2, 3)]
    s, sm, a, am = (np.concatenate(x) for x in zip(*rows, strict=True))
    init = np.asarray(icp.broadcast_seeds(icp.yaw_seeds(S), 3, 2))
    base = _register(s, sm, a, am, init)
    variants = (
        (icp.ICPConfig(nn_method="dense"), True),
        (icp.ICPConfig(nn_block=7), True),
        (icp.ICPConfig(max_queries_per_chunk=2 * S * BASE), False),  # 3 chunks of one row
    )
    for cfg, exact in variants:
        other = jax.jit(lambda *x, cfg=cfg: icp.register(*x, cfg))(s, sm, a, am, init)
        _same(base, other, exact)
