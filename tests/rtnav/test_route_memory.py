"""Route memory: anchor spacing, anchor 0 with points, features, final anchor, overflow, freeze."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.kernels.localizability import localizability
from rtnav.kernels.scan_context import descriptor
from rtnav.kernels.voxel import voxel_downsample
from rtnav.memory import odometry as odo
from rtnav.memory import route_memory as rm
from rtnav.policies.actions import FORWARD, LEFT, chunk_command

M = 400  # raw scan points per row
CFG = rm.MemoryConfig(capacity=8)
VOXEL = jax.jit(lambda p, m: voxel_downsample(p, m, CFG.voxel, CFG.points))
DESCRIBE = jax.jit(lambda p, m: (localizability(p, m), descriptor(p, m)))


def room_points(rng: np.random.Generator) -> np.ndarray:
    """World points on the walls of a 16 x 10 m room and two pillars: [N, 2]."""
    t = np.linspace(0.0, 1.0, 400)
    walls = [((-3, -5), (13, -5)), ((13, -5), (13, 5)), ((13, 5), (-3, 5)), ((-3, 5), (-3, -5))]
    pts = [np.asarray(a) + t[:, None] * (np.asarray(b) - np.asarray(a)) for a, b in walls]
    for c in ((4.0, 2.0), (8.0, -2.5)):
        ang = rng.uniform(0, 2 * np.pi, 60)
        pts.append(np.asarray(c) + 0.3 * np.stack([np.cos(ang), np.sin(ang)], -1))
    return np.concatenate(pts)


def body_scan(world: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The first M points within 8 m, in the body frame at pose: ([M, 2], [M] mask)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = world - pose[:2]
    local = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], -1)
    local = local[np.hypot(local[:, 0], local[:, 1]) <= 8.0][:M]
    out = np.full((M, 2), 777.0, np.float32)  # garbage in masked slots
    out[: len(local)] = local
    return out, np.arange(M) < len(local)


@pytest.fixture(scope="module")
def fns():
    record = jax.jit(lambda m, o, p, k, t, a: rm.record(m, o, p, k, t, a, CFG))
    finalize = jax.jit(lambda m, o, p, k, t, r: rm.finalize(m, o, p, k, t, r, CFG))
    return record, finalize


STEP = jax.jit(lambda o, k: odo.integrate_command(o, chunk_command(k), 0.5))


def to_world(odom_pose: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """NumPy start o odom: [B, 3] world poses."""
    c, s = np.cos(starts[:, 2]), np.sin(starts[:, 2])
    x = starts[:, 0] + c * odom_pose[:, 0] - s * odom_pose[:, 1]
    y = starts[:, 1] + s * odom_pose[:, 0] + c * odom_pose[:, 1]
    return np.stack([x, y, starts[:, 2] + odom_pose[:, 2]], -1).astype(np.float32)


def drive(fns, kinds_per_row, world, starts, active=None):
    """Records anchor 0, then one chunk per step; returns (memory, odometry, scans, poses)."""
    record, _ = fns
    b = len(kinds_per_row)
    odom = odo.init_odometry(b)
    mem = rm.init_memory(b, CFG)
    history = []

    def sense():
        poses = to_world(np.asarray(odom.pose), starts)
        scans = [body_scan(world, p) for p in poses]
        pts = jnp.asarray(np.stack([s[0] for s in scans]))
        msk = jnp.asarray(np.stack([s[1] for s in scans]))
        history.append((pts, msk, poses, np.asarray(odom.pose), np.asarray(odom.distance)))
        return pts, msk, jnp.asarray(poses)

    act = jnp.ones((b,), bool) if active is None else jnp.asarray(active)
    mem = record(mem, odom, *sense(), act)
    for t in range(max(len(k) for k in kinds_per_row)):
        kind = np.array([k[t] if t < len(k) else FORWARD for k in kinds_per_row])
        odom = STEP(odom, jnp.asarray(kind, jnp.int32))
        mem = record(mem, odom, *sense(), act)
    return mem, odom, history


@pytest.fixture(scope="module")
def world():
    return room_points(np.random.default_rng(0))


def test_straight_drive_anchors_every_metre_with_points(fns, world):
    starts = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 0.3]], np.float32)
    mem, _, hist = drive(fns, [[FORWARD] * 18] * 2, world, starts)  # 4.5 m
    np.testing.assert_array_equal(np.asarray(mem.count), [5, 5])  # 0, 1, 2, 3, 4 m
    np.testing.assert_allclose(np.asarray(mem.cumdist[:, :5]), [[0, 1, 2, 3, 4]] * 2, atol=1e-4)
    np.testing.assert_allclose(np.asarray(mem.pose[0, :5, 0]), [0, 1, 2, 3, 4], atol=1e-4)
    np.testing.assert_allclose(np.asarray(mem.edge[:, 1:5]), [[[1, 0, 0]] * 4] * 2, atol=1e-4)
    np.testing.assert_array_equal(np.asarray(mem.edge[:, 0]), 0.0)
    assert not np.asarray(mem.feature).any()
    # Anchor 0 is the start with its scan, voxelised; anchor k is the scan of chunk 4k.
    for k in range(5):
        pts, msk, poses, _, _ = hist[4 * k]
        ref_p, ref_m = VOXEL(pts, msk)
        np.testing.assert_array_equal(np.asarray(mem.mask[:, k]), np.asarray(ref_m))
        np.testing.assert_allclose(np.asarray(mem.points[:, k]), np.asarray(ref_p), atol=1e-6)
        np.testing.assert_allclose(np.asarray(mem.true_pose[:, k]), poses, atol=1e-5)
        # The registration features' anchor descriptions are stored with the points.
        loc, ctx = DESCRIBE(ref_p, ref_m)
        np.testing.assert_allclose(np.asarray(mem.context[:, k]), np.asarray(ctx), atol=1e-6)
        got_loc, ref_loc = rm.gather_descriptions(mem, jnp.full((2, 1), k))[0], loc
        np.testing.assert_allclose(
            np.asarray(got_loc.normalised[:, 0]), np.asarray(ref_loc.normalised), rtol=1e-5
        )
    assert int(np.asarray(mem.mask[:, 0]).sum(-1).min()) > 100
    assert not np.asarray(mem.mask[:, 5:]).any()
    assert not np.asarray(mem.overflow).any()


def test_turn_marks_a_feature_anchor_and_finalize_freezes(fns, world):
    kinds = [FORWARD] * 8 + [LEFT] * 6 + [FORWARD] * 8  # 2 m, 90 deg left in place, 2 m
    starts = np.array([[0.0, 0.0, 0.0], [2.0, -1.0, 1.0]], np.float32)
    mem, odom, hist = drive(fns, [kinds, kinds], world, starts)
    np.testing.assert_array_equal(np.asarray(mem.count), [5, 5])
    np.testing.assert_array_equal(np.asarray(mem.feature[:, :5]), [[0, 0, 0, 1, 0]] * 2)
    np.testing.assert_allclose(np.asarray(mem.edge[0, 3]), [0.0, 1.0, math.pi / 2], atol=2e-4)
    np.testing.assert_allclose(np.asarray(mem.pose[0, 4, :2]), [2.0, 2.0], atol=1e-3)

    record, finalize = fns
    pts, msk, poses, _, _ = hist[-1]
    rows = jnp.asarray([True, False])
    done = finalize(mem, odom, pts, msk, jnp.asarray(poses), rows)
    np.testing.assert_array_equal(np.asarray(done.count), [6, 5])
    np.testing.assert_array_equal(np.asarray(done.frozen), [True, False])
    np.testing.assert_allclose(np.asarray(done.pose[0, 5]), np.asarray(odom.pose[0]), atol=1e-6)
    np.testing.assert_allclose(np.asarray(done.cumdist[0, 5]), 4.0, atol=1e-4)
    # Frozen rows change no more, neither by record nor by a second finalize.
    fwd = jnp.asarray([FORWARD, FORWARD])
    far = STEP(STEP(STEP(STEP(odom, fwd), fwd), fwd), fwd)
    again = record(done, far, pts, msk, jnp.asarray(poses), jnp.asarray([True, True]))
    again = finalize(again, far, pts, msk, jnp.asarray(poses), rows)
    for a, b in zip(jax.tree.leaves(done), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(np.asarray(a)[0], np.asarray(b)[0])
    assert int(again.count[1]) == 6  # the unfrozen row kept recording


def test_overflow_keeps_the_last_slot_for_the_final_anchor(fns, world):
    starts = np.zeros((2, 3), np.float32)
    # Row 0 drives 9 m (10 anchors due, 7 regular slots); row 1 only 2 m.
    mem, odom, hist = drive(fns, [[FORWARD] * 36, [FORWARD] * 8], world, starts, [True, True])
    np.testing.assert_array_equal(np.asarray(mem.count), [7, 7])  # row 1 kept driving
    mem2, odom2, hist2 = drive(fns, [[FORWARD] * 36, [FORWARD] * 8], world, starts, [True, False])
    np.testing.assert_array_equal(np.asarray(mem2.count), [7, 0])
    np.testing.assert_array_equal(np.asarray(mem2.overflow), [True, False])
    _, finalize = fns
    pts, msk, poses, _, _ = hist[-1]
    done = finalize(mem2, odom2, pts, msk, jnp.asarray(poses), jnp.asarray([True, True]))
    np.testing.assert_array_equal(np.asarray(done.count), [8, 1])
    np.testing.assert_allclose(float(done.cumdist[0, 7]), 9.0, atol=1e-3)
    assert int(np.asarray(done.mask[1, 0]).sum()) > 100  # a row finalized without anchors


def test_gather_and_bad_input(fns, world):
    starts = np.zeros((2, 3), np.float32)
    mem, odom, hist = drive(fns, [[FORWARD] * 8] * 2, world, starts)
    pts, msk, pose = rm.gather(mem, jnp.asarray([[2, 1, -1, 5]] * 2))
    np.testing.assert_allclose(np.asarray(pose[0, :2, 0]), [2.0, 1.0], atol=1e-4)
    assert np.asarray(msk[0, :2]).any(-1).all() and not np.asarray(msk[0, 2:]).any()
    assert float(rm.take(mem.cumdist, jnp.asarray([2, 0]))[0]) == pytest.approx(2.0, abs=1e-4)
    p, k, poses, _, _ = hist[0]
    with pytest.raises(ValueError, match="scan_pts"):
        rm.record(mem, odom, p[:, :, :1], k, jnp.asarray(poses), jnp.ones(2, bool), CFG)
    pre = rm.MemoryConfig(capacity=8, voxelise=False)
    with pytest.raises(ValueError, match="pre-voxelised"):
        rm.record(mem, odom, p, k, jnp.asarray(poses), jnp.ones(2, bool), pre)
    with pytest.raises(ValueError, match="capacity"):
        rm.MemoryConfig(capacity=1)
