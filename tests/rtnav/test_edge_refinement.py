"""Memory edges measured from the anchors' scans (rtnav.tracking.edge_refinement): the chaining and
distance rules against NumPy, and the measurement on Outbound memories recorded in procedural
offices (the route-tracker scenario kit's ray caster) where the robot was held still while its
odometry went on counting, against the anchors' simulator poses. The belief tracker's use of
them compiles the tracker and is slow-marked."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.memory import odometry as odo
from rtnav.memory import route_memory as rm
from rtnav.policies.actions import chunk_command
from rtnav.tracking import belief_tracker, edge_refinement, paper_tracker
from tests.rtnav.test_route_tracker import (
    CFG,
    MEMORY,
    ROUTES,
    B,
    cast,
    chunks,
    compose_np,
    office_rows,
    relative_np,
    wrap_deg,
)


def _random_poses(rng, b, k):
    xy = rng.uniform(-5, 5, size=(b, k, 2))
    yaw = rng.uniform(-np.pi, np.pi, size=(b, k, 1))
    return np.concatenate([xy, yaw], -1).astype(np.float32)


def test_rechaining_the_recorded_edges_gives_the_memory_back():
    pose = _random_poses(np.random.default_rng(0), 3, 6)
    count = jnp.asarray([6, 4, 0])
    out = np.asarray(
        edge_refinement.rechain(jnp.asarray(pose), count, edge_refinement.recorded_edges(pose))
    )
    np.testing.assert_allclose(out, pose, atol=2e-5)


def test_rechain_matches_numpy_composition_from_the_last_anchor():
    rng = np.random.default_rng(1)
    pose = _random_poses(rng, 2, 5)
    edge = _random_poses(rng, 2, 5) * np.float32([0.3, 0.3, 0.2])
    count = np.array([5, 3])
    out = np.asarray(edge_refinement.rechain(jnp.asarray(pose), jnp.asarray(count), edge))
    for b, n in enumerate(count):
        want = pose[b].astype(np.float64).copy()
        for k in range(n - 1, 0, -1):  # anchor k - 1 = anchor k o edge k
            want[k - 1] = compose_np(want[k], edge[b, k].astype(np.float64))
        np.testing.assert_allclose(wrap_deg(out[b, :, 2] - want[:, 2]), 0, atol=1e-3)
        np.testing.assert_allclose(out[b, :, :2], want[:, :2], atol=1e-4)


def test_cumdist_increments_scale_with_the_measured_chord():
    cumdist = jnp.asarray([[0.0, 1.0, 2.0, 3.0, 3.0]])
    recorded = jnp.asarray([[[0, 0, 0], [-1, 0, 0], [-1, 0, 0], [-1, 0, 0], [0, 0, 0]]], float)
    edge = jnp.asarray([[[0, 0, 0], [-0.5, 0, 0], [-0.02, 0, 0], [-0.8, 0.6, 0], [-2, 0, 0]]])
    ok = jnp.asarray([[False, True, True, False, True]])
    got = np.asarray(edge_refinement.rescale_cumdist(cumdist, recorded, edge, ok))
    # Edge 3 was not measured (keeps 1 m); edge 4 had a zero recorded chord (keeps 0).
    np.testing.assert_allclose(got, [[0.0, 0.5, 0.52, 1.52, 1.52]], atol=1e-6)


# ------------------------------------------------------------------ measured on scanned memories


def _outbound(stuck: tuple[int, int], drift: float = 1.0, seed: int = 0) -> rm.RouteMemory:
    """B Outbound memories of the kit's routes; during chunks [stuck) the body stays where it is
    while the odometry integrates the commands (a robot pushing against an obstacle), and the
    odometry's forward motion is scaled by drift throughout."""
    step = jax.jit(lambda o, k, s: odo.integrate_command(o, chunk_command(k) * s, 0.5))
    record = jax.jit(lambda m, o, p, k, t: rm.record(m, o, p, k, t, jnp.ones(B, bool), MEMORY))
    finalize = jax.jit(lambda m, o, p, k, t: rm.finalize(m, o, p, k, t, jnp.ones(B, bool), MEMORY))
    rng = np.random.default_rng(seed)
    scenes, starts = office_rows()
    odom, truth = odo.init_odometry(B), odo.init_odometry(B)

    def sense():
        world = compose_np(starts, np.asarray(truth.pose, np.float64)).astype(np.float32)
        s = [cast(scenes[i], world[i], 20.0, 0.0, rng) for i in range(B)]
        pts = jnp.asarray(np.stack([x[0] for x in s]))
        return pts, jnp.asarray(np.stack([x[1] for x in s])), jnp.asarray(world)

    mem = record(rm.init_memory(B, MEMORY), odom, *sense())
    plan = [chunks(leg) for leg in ROUTES]
    for t in range(max(map(len, plan))):
        kinds = np.array([a[t] if t < len(a) else -1 for a in plan])
        k = jnp.asarray(np.maximum(kinds, 0), jnp.int32)
        on = (kinds >= 0).astype(np.float32)[:, None]
        held = float(stuck[0] <= t < stuck[1])
        odom = step(odom, k, jnp.asarray(on * np.float32([drift, 1.0, 1.0])))
        truth = step(truth, k, jnp.asarray(on * (1.0 - held)))
        mem = record(mem, odom, *sense())
    return finalize(mem, odom, *sense())


@pytest.fixture(scope="module")
def stuck():
    """Held still for 8 chunks of 0.25 m (2 m of odometry) early on every route."""
    return _outbound(stuck=(2, 10))


@pytest.fixture(scope="module")
def refine():
    return jax.jit(lambda m: edge_refinement.refine(m, CFG))


def _edge_errors(memory, pose) -> tuple[np.ndarray, np.ndarray]:
    """Per slot k >= 1: (m, deg) error of anchor k - 1 seen from anchor k, pose vs true_pose."""
    true = np.asarray(memory.true_pose, np.float64)
    pose = np.asarray(pose, np.float64)
    t_edge = relative_np(true[:, 1:], true[:, :-1])
    p_edge = relative_np(pose[:, 1:], pose[:, :-1])
    d = p_edge - t_edge
    pad = np.zeros((true.shape[0], 1))
    return (
        np.concatenate([pad, np.hypot(d[..., 0], d[..., 1])], 1),
        np.concatenate([pad, wrap_deg(d[..., 2])], 1),
    )


def test_a_stuck_run_is_measured_back_to_the_true_edges(stuck, refine):
    got = jax.tree.map(np.asarray, refine(stuck))
    valid = np.asarray(stuck.valid)
    edges = valid & (np.arange(valid.shape[1])[None] >= 1)
    rec_t, _ = _edge_errors(stuck, stuck.pose)
    # 2 m of odometry while held: three recorded edges per row off by 0.5, 1 and 0.5 m.
    assert (rec_t[edges] > 0.45).sum() >= 3 * B and (rec_t[edges] > 0.95).sum() >= B
    new_t, new_r = _edge_errors(stuck, got.pose)
    # Measured: all but the edges at weakly localizable anchors (a corridor's end).
    weak = np.asarray(stuck.localizability.weak)
    at_weak = weak | np.roll(weak, 1, axis=1)
    assert got.measured[edges & ~at_weak].mean() > 0.9 and not got.measured[at_weak].any()
    assert new_t[edges].max() < 0.08 and new_r[edges].max() < 2.0
    # The last anchor (the Return start) stays where the odometry has it.
    last = np.asarray(stuck.count) - 1
    np.testing.assert_allclose(
        got.pose[np.arange(B), last], np.asarray(stuck.pose)[np.arange(B), last], atol=1e-6
    )
    # The held run's cells shrink to what was walked: cumdist against the true path length.
    true_xy = np.asarray(stuck.true_pose)[..., :2]
    walked = np.concatenate(
        [np.zeros((B, 1)), np.cumsum(np.linalg.norm(np.diff(true_xy, axis=1), axis=-1), 1)], 1
    )
    rec_err = np.abs(np.asarray(stuck.cumdist) - walked)[valid]
    new_err = np.abs(got.cumdist - walked)[valid]
    assert rec_err.max() > 1.5 and new_err.max() < 0.15


def test_an_edge_whose_scans_do_not_match_keeps_its_recorded_geometry(stuck, refine):
    rng = np.random.default_rng(3)
    pts = np.asarray(stuck.points).copy()
    pts[:, 2] = rng.uniform(-8, 8, size=pts[:, 2].shape)  # anchor 2: clutter
    broken = stuck.replace(points=jnp.asarray(pts))
    got = jax.tree.map(np.asarray, refine(broken))
    assert not got.measured[:, 2:4].any()  # edges 2 -> 1 and 3 -> 2 both touch anchor 2
    recorded = np.asarray(edge_refinement.recorded_edges(stuck.pose))
    refined = np.asarray(edge_refinement.recorded_edges(got.pose))
    np.testing.assert_allclose(refined[:, 2:4], recorded[:, 2:4], atol=1e-4)


def test_nothing_measured_is_the_recorded_memory(stuck, refine):
    rng = np.random.default_rng(4)
    clutter = stuck.replace(points=jnp.asarray(rng.uniform(-8, 8, size=stuck.points.shape)))
    got = jax.tree.map(np.asarray, refine(clutter))
    assert not got.measured.any()
    np.testing.assert_allclose(got.pose, np.asarray(stuck.pose), atol=1e-4)
    np.testing.assert_allclose(got.cumdist, np.asarray(stuck.cumdist), atol=1e-5)


def test_view_edges_follow_the_poses(stuck, refine):
    got = refine(stuck)
    view = edge_refinement.view(stuck, got.pose, got.cumdist)
    np.testing.assert_array_equal(np.asarray(view.cumdist), np.asarray(got.cumdist))
    # Recorded memories store anchor k in anchor k - 1's frame; the view keeps that convention.
    same = edge_refinement.view(stuck, stuck.pose, stuck.cumdist)
    v = np.asarray(stuck.valid)
    np.testing.assert_allclose(np.asarray(same.edge)[v], np.asarray(stuck.edge)[v], atol=1e-4)


def test_chunked_measurement_matches_registering_every_slot(stuck):
    """Gathering the edges in use and skipping the chunks past them changes no result, and a
    row not asked for keeps its recorded edges."""
    recorded = edge_refinement.recorded_edges(stuck.pose)
    every = jax.jit(lambda m: edge_refinement.measure_edges(m, recorded, CFG, chunks=1))
    some = jax.jit(lambda m, r: edge_refinement.measure_edges(m, recorded, CFG, rows=r, chunks=16))
    want_edge, want_ok = jax.tree.map(np.asarray, every(stuck))
    rows = np.arange(B) != 1
    got_edge, got_ok = jax.tree.map(np.asarray, some(stuck, jnp.asarray(rows)))
    assert want_ok[rows].any() and want_ok[1].any()  # the comparison is not vacuous
    np.testing.assert_array_equal(got_ok[rows], want_ok[rows])
    np.testing.assert_allclose(got_edge[rows], want_edge[rows], atol=1e-5)
    assert not got_ok[1].any()
    np.testing.assert_array_equal(got_edge[1], np.asarray(recorded)[1])
    with pytest.raises(ValueError, match="chunks"):
        edge_refinement.measure_edges(stuck, recorded, CFG, chunks=0)


@pytest.mark.slow
def test_the_belief_tracker_measures_the_edges_once_at_its_first_decision(stuck, refine):
    odom = odo.init_odometry(B).replace(pose=stuck.pose[np.arange(B), stuck.count - 1])
    state = paper_tracker.init_tracker(stuck, odom, jnp.ones(B, bool), CFG)
    scan = stuck.points[np.arange(B), stuck.count - 1]
    mask = stuck.mask[np.arange(B), stuck.count - 1]
    track = jax.jit(lambda s: belief_tracker.track(s, stuck, odom, scan, mask, CFG))
    s1, e1 = track(state)
    want = refine(stuck)
    assert np.asarray(s1.anchors_refined).all()
    np.testing.assert_allclose(np.asarray(s1.anchor_pose), np.asarray(want.pose), atol=1e-5)
    np.testing.assert_allclose(np.asarray(s1.anchor_cumdist), np.asarray(want.cumdist), atol=1e-5)
    s2, e2 = track(s1)
    np.testing.assert_array_equal(np.asarray(s2.anchor_pose), np.asarray(s1.anchor_pose))
    # The first decision's cost counts the recorded edges' registrations ((count - 1) edges x 2
    # S_t seeds) on top of tracking's W x S_t + the scan odometry's 3 (no recovery on a first
    # decision).
    s_t = len(CFG.belief.yaw_offsets_deg)
    edges = (np.asarray(stuck.count) - 1) * 2 * s_t
    np.testing.assert_array_equal(edge_refinement.registrations(stuck.count, CFG), edges)
    np.testing.assert_array_equal(e1.registrations, CFG.belief.window * s_t + 3 + edges)
    assert (np.asarray(e2.registrations) < edges).all()
