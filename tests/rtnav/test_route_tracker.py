"""Online route tracking on synthetic round trips in procedural scenes, and its rules.

Scenes come from `make_scene`; scans are cast in NumPy (an independent slab-test ray caster)
from the simulator pose; the robot executes NaVILA chunks exactly (the truth) while its
odometry dead-reckons them, optionally with scale errors. The Outbound walks a straight or
L-shaped route, the Return turns 180 degrees in place and walks it back. Truth for every
estimate is computed here in NumPy from the anchors' recorded world poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.envs.planning import nav_grid
from rtnav.envs.scenes import make_scene
from rtnav.kernels.voxel import voxel_downsample
from rtnav.memory import odometry as odo
from rtnav.memory import route_memory as rm
from rtnav.policies.actions import FORWARD, LEFT, RIGHT, chunk_command
from rtnav.tracking import estimate as route_estimate
from rtnav.tracking import feature_windows, paper_tracker
from rtnav.tracking import oracle as route_oracle
from rtnav.tracking import rules as tracker_rules
from rtnav.tracking.candidates import Candidates
from rtnav.tracking.estimate import TrackOutcome
from rtnav.tracking.tracker_config import DEFAULT_TRACKER, TrackerRules
from rtnav.tracking.tracker_features import decision_names
from tests.envs.ray_reference import ray_boxes

B = 4
MEMORY = rm.MemoryConfig(capacity=16)
BEAMS = 360
SENSOR_Z = 0.40  # kinematic base height 0.28 m + LiDAR mount 0.12 m
CFG = DEFAULT_TRACKER


# ----------------------------------------------------------------------------- scenario kit


def cast(scene, pose, max_range, noise, rng):
    """360-beam planar scan from world pose: ([BEAMS, 2] body frame, [BEAMS] mask)."""
    az = np.arange(BEAMS) * 2 * np.pi / BEAMS
    dirs = np.stack([np.cos(az + pose[2]), np.sin(az + pose[2]), np.zeros(BEAMS)], -1)
    r = ray_boxes(np.tile([pose[0], pose[1], SENSOR_Z], (BEAMS, 1)), dirs, scene.boxes)
    ok = (r > 0.05) & (r <= max_range)
    r = r + noise * rng.standard_normal(BEAMS)
    pts = np.stack([r * np.cos(az), r * np.sin(az)], -1)
    return np.where(ok[:, None], pts, 0.0).astype(np.float32), ok


def find_route(scene, legs, rng, clearance=0.45, tries=20000):
    """A start pose from which the legs [(length m, turn deg after it)] stay clear."""
    nav = nav_grid(scene)
    cells = np.argwhere(nav.clearance >= clearance)
    for _ in range(tries):
        p = nav.to_world(cells[rng.integers(len(cells))])
        pose = np.array([p[0], p[1], rng.uniform(-np.pi, np.pi)])
        start, ok = pose.copy(), True
        for length, turn in legs:
            s = np.linspace(0, length, int(length / 0.1) + 1)[:, None]
            xy = pose[:2] + s * [math.cos(pose[2]), math.sin(pose[2])]
            ij = nav.to_cell(xy)
            inside = (ij >= 0).all(1) & (ij[:, 0] < nav.shape[0]) & (ij[:, 1] < nav.shape[1])
            if not inside.all() or (nav.clearance[ij[:, 0], ij[:, 1]] < clearance).any():
                ok = False
                break
            pose = np.array([xy[-1, 0], xy[-1, 1], pose[2] + math.radians(turn)])
        if ok:
            return start
    raise AssertionError(f"no route {legs} in {scene.family} {scene.seed}")


def corridor_start(scene, length):
    """Start on the centre line of the scene's longest corridor, heading along it (+x)."""
    rooms = [r for r in scene.rooms if r.kind == "corridor"]
    x0, y0, x1, y1 = max(rooms, key=lambda r: r.rect[2] - r.rect[0]).rect
    start = np.array([(x0 + x1 - length) / 2, (y0 + y1) / 2, 0.0])
    xy = start[:2] + np.linspace(0, length, 40)[:, None] * [1.0, 0.0]
    assert nav_grid(scene).is_free(xy).all()
    return start


def chunks(legs):
    out = []
    for length, turn in legs:
        out += [FORWARD] * round(length / 0.25)
        out += [LEFT if turn > 0 else RIGHT] * round(abs(turn) / 15)
    return out


def reverse(legs):
    """The same route walked backwards (after a 180 deg turn)."""
    lengths = [length for length, _ in legs][::-1]
    turns = [-turn for _, turn in legs][:-1][::-1] + [0]
    return list(zip(lengths, turns, strict=True))


def compose_np(a, b):
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, a[..., 2] + b[..., 2]], -1)


def relative_np(frm, to):
    """to seen from frm: [.., 3] (x, y, yaw)."""
    c, s = np.cos(frm[..., 2]), np.sin(frm[..., 2])
    d = to[..., :2] - frm[..., :2]
    yaw = np.arctan2(np.sin(to[..., 2] - frm[..., 2]), np.cos(to[..., 2] - frm[..., 2]))
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], yaw], -1)


def wrap_deg(a):
    return np.degrees(np.abs(np.arctan2(np.sin(a), np.cos(a))))


@dataclass
class Run:
    """Per-decision logs [T, B] of one batch of round trips."""

    memory: rm.RouteMemory
    est: dict  # RouteEstimate fields
    oracle: dict
    true_bearing: np.ndarray  # to the online target
    true_distance: np.ndarray
    true_oracle_distance: np.ndarray  # to the oracle's target
    true_home: np.ndarray  # [T, B, 3] anchor 0 seen from the robot
    dead_bearing: np.ndarray  # odometry-only bearing to the online target


def make_fns(ours: bool = True):
    """Jitted helpers; track runs the project's rules (ours) or the paper's on every row."""
    rules = TrackerRules.uniform(B, ours)
    step = jax.jit(lambda o, k, s: odo.integrate_command(o, chunk_command(k) * s, 0.5))
    voxel = jax.jit(lambda p, m: voxel_downsample(p, m, MEMORY.voxel, MEMORY.points))
    record = jax.jit(lambda m, o, p, k, t: rm.record(m, o, p, k, t, jnp.ones(B, bool), MEMORY))
    finalize = jax.jit(lambda m, o, p, k, t: rm.finalize(m, o, p, k, t, jnp.ones(B, bool), MEMORY))
    track = jax.jit(lambda s, m, o, p, k: paper_tracker.track(s, m, o, p, k, CFG, rules=rules))
    oracle = jax.jit(lambda m, t, s: route_oracle.oracle_estimate(m, t, s, CFG))
    return dict(
        step=step, voxel=voxel, record=record, finalize=finalize, track=track, oracle=oracle
    )


@pytest.fixture(scope="module")
def fns():
    # The scenario tests below pin the project's tracker (the `ours` preset's rules); the
    # paper's rules have their own scenario (test_paper_rules_on_a_perfect_round_trip).
    return make_fns(ours=True)


def simulate(fns, scenes, starts, legs, drift=(1.0, 1.0), noise=0.0, max_range=20.0,
             kidnap=None, force_recovery=False, seed=0) -> Run:  # fmt: skip
    """One batch of B round trips; drift = (forward, turn) scale of the odometry's belief."""
    rng = np.random.default_rng(seed)
    scale = np.asarray([drift[0], 1.0, drift[1]], np.float32)
    starts = np.asarray(starts, np.float32)
    odom, truth = odo.init_odometry(B), odo.init_odometry(B)

    def sense():
        world = compose_np(starts, np.asarray(truth.pose, np.float64)).astype(np.float32)
        s = [cast(scenes[i], world[i], max_range, noise, rng) for i in range(B)]
        pts, msk = (
            jnp.asarray(np.stack([x[0] for x in s])),
            jnp.asarray(np.stack([x[1] for x in s])),
        )
        return pts, msk, world

    def move(kinds, odom, truth):
        k = jnp.asarray(np.maximum(kinds, 0), jnp.int32)
        on = (kinds >= 0)[:, None].astype(np.float32)  # rows whose route has ended stand still
        return fns["step"](odom, k, jnp.asarray(on * scale)), fns["step"](truth, k, jnp.asarray(on))

    mem = rm.init_memory(B, MEMORY)
    pts, msk, world = sense()
    mem = fns["record"](mem, odom, pts, msk, jnp.asarray(world))
    out = [chunks(leg) for leg in legs]
    for t in range(max(map(len, out))):
        odom, truth = move(np.array([a[t] if t < len(a) else -1 for a in out]), odom, truth)
        pts, msk, world = sense()
        mem = fns["record"](mem, odom, pts, msk, jnp.asarray(world))
    mem = fns["finalize"](mem, odom, pts, msk, jnp.asarray(world))

    state = paper_tracker.init_tracker(mem, odom, jnp.ones(B, bool), CFG)
    ostate = state
    back = [[LEFT] * 12 + chunks(reverse(leg)) for leg in legs]
    logs = {k: [] for k in ("est", "oracle", "tb", "td", "tdo", "home", "dead")}
    anchors_true = np.asarray(mem.true_pose)
    anchors_odom = np.asarray(mem.pose)
    for t in range(max(map(len, back)) + 1):
        pts, msk, world = sense()
        vp, vm = fns["voxel"](pts, msk)
        if force_recovery:
            state = state.replace(fail_streak=jnp.asarray(np.full(B, 99, np.int32)))
        state, est = fns["track"](state, mem, odom, vp, vm)
        ostate, oest = fns["oracle"](mem, jnp.asarray(world), ostate)
        est, oest = jax.tree.map(np.asarray, (est, oest))
        tgt = est.anchor_index
        rel = relative_np(world, anchors_true[np.arange(B), tgt])
        dead = relative_np(np.asarray(odom.pose), anchors_odom[np.arange(B), tgt])
        logs["est"].append(est)
        logs["oracle"].append(oest)
        logs["tb"].append(np.arctan2(rel[:, 1], rel[:, 0]))
        logs["td"].append(np.hypot(rel[:, 0], rel[:, 1]))
        rel_o = relative_np(world, anchors_true[np.arange(B), oest.anchor_index])
        logs["tdo"].append(np.hypot(rel_o[:, 0], rel_o[:, 1]))
        logs["home"].append(relative_np(world, anchors_true[:, 0]))
        logs["dead"].append(np.arctan2(dead[:, 1], dead[:, 0]))
        if t == max(map(len, back)):
            break
        odom, truth = move(np.array([a[t] if t < len(a) else -1 for a in back]), odom, truth)
        if kidnap is not None and t == kidnap[0]:
            odom = odom.replace(pose=jnp.asarray(compose_np(np.asarray(odom.pose), kidnap[1])))

    def stack(items):
        fields = [f for f in route_estimate.RouteEstimate.__dataclass_fields__ if f != "guard"]
        return {f: np.stack([getattr(e, f) for e in items]) for f in fields if f != "feature_names"}

    return Run(
        memory=jax.tree.map(np.asarray, mem), est=stack(logs["est"]), oracle=stack(logs["oracle"]),
        true_bearing=np.stack(logs["tb"]), true_distance=np.stack(logs["td"]),
        true_oracle_distance=np.stack(logs["tdo"]),
        true_home=np.stack(logs["home"]), dead_bearing=np.stack(logs["dead"]),
    )  # fmt: skip


ROUTES = [[(4.0, 0)], [(3.0, 90), (2.0, 0)], [(4.0, 0)], [(3.0, -90), (2.0, 0)]]


def office_rows(seed=0):
    rng = np.random.default_rng(seed)
    scenes = [make_scene("office", s) for s in range(B)]
    return scenes, np.stack([find_route(s, r, rng) for s, r in zip(scenes, ROUTES, strict=True)])


@pytest.fixture(scope="module")
def perfect(fns):
    scenes, starts = office_rows()
    return simulate(fns, scenes, starts, ROUTES)


# ----------------------------------------------------------------------------- scenarios


def test_perfect_odometry_tracks_the_true_anchor(perfect):
    e, o = perfect.est, perfect.oracle
    count = perfect.memory.count
    np.testing.assert_array_equal(count, [6, 7, 6, 7])  # 0..4 m (+ turn) + final anchor
    err = e["anchor_index"] - o["anchor_index"]
    # Index error 0, except off by one while the robot is inside the promotion band of the
    # anchor being switched: promotion votes and the oracle's reach rule may differ there.
    lag = (err == 1) & (perfect.true_distance <= CFG.vote_near)
    lead = (err == -1) & (perfect.true_oracle_distance <= CFG.vote_near)
    assert ((err == 0) | lag | lead).all(), err.T
    assert (err == 0).mean() > 0.85
    assert (e["anchor_index"][-1] == 0).all() and (o["anchor_index"][-1] == 0).all()
    # Tracking only: every decision cost 2 candidates x 5 seeds; no recovery was needed.
    assert (e["registrations"] == 10).all() and not e["recovering"].any()
    assert e["relocalised"].mean() > 0.95 and np.median(e["confidence"]) > 0.95
    assert (e["outcome"] == TrackOutcome.PROMOTED).sum(0).tolist() == (count - 1).tolist()


def test_paper_rules_on_a_perfect_round_trip():
    # The paper's rules (24-yaw grid at every decision, no confidence floor, no trend cap, no
    # "passed" votes, bearing closure at any distance) on the same perfect round trips: the
    # state never runs ahead of the truth, every decision registers 2 x 24 seeds, and the
    # localisation itself is exact where it is accepted.
    scenes, starts = office_rows()
    run = simulate(make_fns(ours=False), scenes, starts, ROUTES)
    e, o = run.est, run.oracle
    err = e["anchor_index"] - o["anchor_index"]
    lead = (err == -1) & (run.true_oracle_distance <= CFG.vote_near)
    assert ((err >= 0) | lead).all(), err.T
    assert (e["registrations"][~e["recovering"]] == 2 * CFG.tracking_yaw_seeds).all()
    assert e["relocalised"].mean() > 0.5


def test_online_agrees_with_oracle_and_truth_when_registration_is_exact(perfect):
    e, o = perfect.est, perfect.oracle
    far = perfect.true_distance > 0.3  # the bearing of a close anchor is not defined
    assert wrap_deg(e["bearing"] - perfect.true_bearing)[far].max() < 2.0
    assert np.abs(e["distance"] - perfect.true_distance).max() < 0.06
    home = perfect.true_home
    np.testing.assert_allclose(o["home_distance"], np.hypot(home[..., 0], home[..., 1]), atol=1e-3)
    np.testing.assert_allclose(o["distance"], perfect.true_oracle_distance, atol=1e-3)
    assert np.abs(e["home_distance"] - o["home_distance"]).max() < 0.06
    away = o["home_distance"] > 0.3
    assert wrap_deg(e["home_bearing"] - o["home_bearing"])[away].max() < 2.0
    same = e["anchor_index"] == o["anchor_index"]
    np.testing.assert_allclose(e["remaining"][same], o["remaining"][same], atol=0.06)
    np.testing.assert_allclose(
        e["anchor_from_start"][same], o["anchor_from_start"][same], atol=0.06
    )
    ofar = same & far
    assert wrap_deg(e["bearing"] - o["bearing"])[ofar].max() < 2.0
    assert (o["confidence"] == 1).all() and o["relocalised"].all()


def test_estimate_record_is_complete(perfect, fns):
    e = perfect.est
    names = decision_names(CFG)
    assert e["features"].shape[-1] == len(names) == len(set(names))
    assert np.isfinite(e["features"]).all()
    np.testing.assert_allclose(e["dx"], e["distance"] * np.cos(e["bearing"]), atol=1e-4)
    np.testing.assert_allclose(e["dy"], e["distance"] * np.sin(e["bearing"]), atol=1e-4)
    assert ((e["reliability"] >= 0) & (e["reliability"] <= 1)).all()


def test_icp_corrects_drifted_odometry(fns):
    scenes, starts = office_rows()
    run = simulate(fns, scenes, starts, ROUTES, drift=(1.05, 1.08), noise=0.01)
    far = run.true_distance > 0.3
    icp_err = wrap_deg(run.est["bearing"] - run.true_bearing)[far]
    dead_err = wrap_deg(run.dead_bearing - run.true_bearing)[far]
    assert np.median(dead_err) > 8.0  # the 8 % turn error alone skews the 180 deg turn by 14 deg
    assert np.median(icp_err) < 1.5 and icp_err.max() < 6.0
    assert np.abs(run.est["distance"] - run.true_distance).max() < 0.15


def test_recovery_relocalises_after_a_kidnap(fns):
    scenes, starts = office_rows()
    kick = np.array([1.5, -1.0, 1.2])  # the odometry suddenly believes it moved 1.8 m, 69 deg
    run = simulate(fns, scenes, starts, ROUTES, kidnap=(16, kick))
    e = run.est
    err = wrap_deg(e["bearing"] - run.true_bearing)
    far = run.true_distance > 0.3
    assert (err[18][far[18]] > 20).any()  # the kidnap is visible
    assert e["recovering"][17:].any(0).all()
    assert (e["registrations"][17:] > 10).any(0).all()  # wide registrations ran for every row
    assert (e["outcome"][17:] == TrackOutcome.PENDING).any(0).all()  # confirmed, not taken
    late = slice(30, None)
    assert err[late][far[late]].max() < 3.0 and e["relocalised"][late].all()
    assert not e["recovering"][-1].any()


def test_aliased_corridor_yields_multimodal_flags(fns):
    """Repeated modules along a corridor, seen by an 8 m LiDAR, in recovery (all 24 seeds)."""
    scenes = [make_scene("aliased", s) for s in range(B)]
    starts = np.stack([corridor_start(s, 6.0) for s in scenes])
    run = simulate(fns, scenes, starts, [[(6.0, 0)]] * B, max_range=8.0, force_recovery=True)
    e = run.est
    assert e["multimodal"].any(0).all()
    assert (e["registrations"] > 10).any()
    amb = e["ambiguous"]
    assert amb.any()
    # The ambiguity rules: an ambiguous decision never advances the route state and its
    # relocalisation confidence is cut.
    assert not e["promoted"][amb].any()
    assert (e["confidence"][amb] <= CFG.ambiguous_factor + 1e-6).all()


def test_bad_input(fns, perfect):
    mem = jax.tree.map(jnp.asarray, perfect.memory)
    state = paper_tracker.init_tracker(mem, odo.init_odometry(B), jnp.ones(B, bool))
    with pytest.raises(ValueError, match="scan_pts"):
        paper_tracker.track(
            state, mem, odo.init_odometry(B), jnp.zeros((B, 8, 3)), jnp.ones((B, 8))
        )
    with pytest.raises(ValueError, match="scan_mask"):
        paper_tracker.track(
            state, mem, odo.init_odometry(B), jnp.zeros((B, 8, 2)), jnp.ones((B, 9))
        )
    with pytest.raises(ValueError, match="true_pose"):
        route_oracle.oracle_estimate(mem, jnp.zeros((B, 2)), state)


# ----------------------------------------------------------------------------- rules


def candidates(pose, quality, accepted=True, valid=True):
    """A [B] row of candidates with the given poses [B, 3] and qualities [B]."""
    b = len(quality)
    z = jnp.zeros(b)
    return Candidates(
        index=jnp.zeros(b, jnp.int32), valid=jnp.full(b, valid),
        pose=jnp.asarray(pose, jnp.float32), prior=jnp.zeros((b, 3)), inliers=jnp.full(b, 100),
        overlap=z + 0.5, median=z + 0.05,
        confidence=z + 0.9, quality=jnp.asarray(quality, jnp.float32),
        accepted=jnp.asarray(np.broadcast_to(accepted, (b,))), multimodal=jnp.zeros(b, bool),
        weak=jnp.zeros(b, bool),
        ratio=z, features=jnp.zeros((b, 1)),
    )  # fmt: skip


def test_closure_rules_table():
    t_hn = jnp.tile(jnp.asarray([[1.0, 0.0, 0.0]]), (5, 1))  # next 1 m ahead of current
    h_pose = jnp.tile(jnp.asarray([[1.0, 0.0, 0.0]]), (5, 1))  # current 1 m ahead of robot
    agree = [2.2, 0.1, 0.0]  # predicted next: (2, 0); 0.22 m off -> agrees
    bad = [2.0, 1.5, 0.0]  # 1.5 m off -> disagrees
    n_pose = jnp.asarray([agree, bad, bad, bad, agree])
    q_h = [10.0, 10.0, 5.0, 10.0, 10.0]
    q_n = [10.0, 5.0, 10.0, 9.0, 0.0]
    n = candidates(n_pose, q_n, accepted=np.array([1, 1, 1, 1, 0], bool))
    c = tracker_rules.closure(candidates(h_pose, q_h), n, t_hn, CFG)
    np.testing.assert_array_equal(np.asarray(c.ok), [1, 1, 1, 0, 1])
    np.testing.assert_array_equal(np.asarray(c.failed), [0, 0, 0, 1, 0])
    np.testing.assert_array_equal(np.asarray(c.rebuilt_n), [0, 1, 0, 0, 1])  # 2: h weaker
    np.testing.assert_array_equal(np.asarray(c.rebuilt_h), [0, 0, 1, 0, 0])
    np.testing.assert_allclose(np.asarray(c.pose_n[1]), [2.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(c.pose_h[2]), [1.0, 1.5, 0.0], atol=1e-6)
    np.testing.assert_array_equal(np.asarray(c.use_n), [0, 0, 1, 0, 0])  # ties use current


def test_closure_bearing_near_and_far():
    # Next predicted 0.5 m ahead (closer than closure_translation), measured 0.3 m to the
    # side: 0.3 m apart (agrees in position) but 31 deg apart in bearing. The paper checks the
    # bearing always (fails: neither side dominates); ours only when next is far (agrees).
    t_hn = jnp.asarray([[0.5, 0.0, 0.0]] * 2)
    h_pose = jnp.zeros((2, 3))
    n = candidates(jnp.asarray([[0.5, 0.3, 0.0]] * 2), [10.0, 10.0])
    far_only = jnp.asarray([False, True])
    c = tracker_rules.closure(candidates(h_pose, [10.0, 10.0]), n, t_hn, CFG, far_only)
    np.testing.assert_array_equal(np.asarray(c.failed), [True, False])


def test_approach_trend_and_promotion_votes():
    ring = jnp.asarray([[0.6, 0.7, 0.8, 0.85, 0.9], [0.6, 0.7, 0.65, 0.8, 0.9],
                        [0.6, 0.7, 0.6, 0.9, 0.85], [0.88, 0.89, 0.9, 0.91, 0.92],
                        [1.6, 1.7, 1.8, 1.9, 2.0]])  # fmt: skip
    got = tracker_rules.approaching(ring, jnp.full(5, 5), CFG)
    # 4 decreasing steps; 3 of 4; only 2 of 4; drop below 0.05 m; beyond trend_max_distance.
    np.testing.assert_array_equal(np.asarray(got), [1, 1, 0, 0, 0])
    # The paper's trend has no cap: the far steady approach votes too.
    paper = tracker_rules.approaching(ring, jnp.full(5, 5), CFG, cap=False)
    np.testing.assert_array_equal(np.asarray(paper), [1, 1, 0, 0, 1])
    assert not bool(tracker_rules.approaching(ring[:1], jnp.asarray([4]), CFG)[0])
    votes = jnp.asarray([[1, 0, 1, 0, 1, 0, 0, 0], [1, 1, 0, 0, 0, 1, 1, 1],
                         [1, 1, 1, 0, 1, 1, 0, 0], [1, 1, 1, 0, 0, 0, 0, 0]], bool)  # fmt: skip
    similar = jnp.asarray([False, False, True, False])
    due = tracker_rules.promotion_due(votes, jnp.asarray([8, 8, 8, 2]), similar, CFG)
    # 3 of 5; only 2 of the last 5; self-similar 5 of 8; only 2 votes cast since the change.
    np.testing.assert_array_equal(np.asarray(due), [1, 0, 1, 0])


def test_passed_next_along_the_route():
    n_pose = jnp.asarray([[1.0, 0.0, 0.0]] * 3)
    after = jnp.asarray([[2.0, 0.0, 0.0]] * 3)
    robot = jnp.asarray([[1.2, 0.5, 0.0], [0.8, 0.0, 0.0], [1.5, 0.0, 0.0]])
    got = tracker_rules.passed(robot, n_pose, after, jnp.asarray([True, True, False]))
    np.testing.assert_array_equal(np.asarray(got), [True, False, False])


def test_feature_windows_match_numpy():
    rng = np.random.default_rng(0)
    data = rng.normal(size=(20, 2, 3)).astype(np.float32)
    w = feature_windows.init_windows(2, 3, 32)
    for t in range(20):
        w = feature_windows.push(w, jnp.asarray(data[t]), jnp.asarray([True, t < 6]))
    windows = (4, 8, 16, 32)
    got = np.asarray(feature_windows.stats(w, windows)).reshape(2, 3, 4, 4)
    for row, n_seen in ((0, 20), (1, 6)):
        for k in range(3):
            for j, size in enumerate(windows):
                m = min(size, n_seen)
                y = data[n_seen - m : n_seen, row, k]
                slope = np.polyfit(np.arange(m), y, 1)[0] if m >= 2 else 0.0
                want = [y[-1] - y[0], y.mean(), y.std(), slope]
                np.testing.assert_allclose(got[row, k, j], want, atol=2e-5)
    names = feature_windows.names(("a", "b", "c"), windows)
    assert names[0] == "a_w4_delta" and names[-1] == "c_w32_slope" and len(names) == 48


def test_oracle_target_progress_is_monotone():
    """A hand-made memory: anchors on the x axis at 0..4 m (recording order), the Return
    walks from x = 4 back to 0; the target moves on within reach or once passed."""
    mem = rm.init_memory(1, rm.MemoryConfig(capacity=8))
    xs = np.array([0, 1, 2, 3, 4, 4], np.float32)
    true = np.zeros((1, 8, 3), np.float32)
    true[0, :6, 0] = xs
    mem = mem.replace(true_pose=jnp.asarray(true), count=jnp.asarray([6]))
    cur = jnp.asarray([5])
    seen = []
    for x in (4.0, 3.9, 3.5, 3.2, 2.6, 2.0, 1.5, 0.9, 0.3, -0.2, 3.5):
        t = route_oracle.oracle_target(mem, jnp.asarray([[x, 0.0, math.pi]]), cur,
                                         route_oracle.DEFAULT_ORACLE_TARGET)  # fmt: skip
        cur = t + 1
        seen.append(int(t[0]))
    # The zero-length final segment is passed at once; walking back (x = 3.5) changes nothing.
    assert seen == [3, 3, 3, 2, 2, 1, 1, 0, 0, 0, 0]


# The paper's 24-seed grid compiles slowest; its case runs with the slow tests.
@pytest.mark.parametrize("ours", [pytest.param(False, marks=pytest.mark.slow), True])
def test_an_unused_seed_set_left_out_of_the_compile_changes_nothing(perfect, ours):
    """seed_sets=False for the set no row uses (rollout.leg_uses) gives the same decision,
    bit for bit, as compiling both sets; the used set cannot be left out silently."""
    mem = jax.tree.map(jnp.asarray, perfect.memory)
    rows, last = jnp.arange(B), mem.count - 1  # the Return starts at the route's last anchor
    odom = odo.init_odometry(B)
    odom = odom.replace(pose=mem.pose[rows, last])
    state = paper_tracker.init_tracker(mem, odom, jnp.ones(B, bool))
    pts, msk = mem.points[rows, last], mem.mask[rows, last]  # seen from that anchor
    rules = TrackerRules.uniform(B, ours)
    used = (not ours, ours)  # ours: the near seeds; the paper's rules: the 24-seed grid

    def decide(seed_sets):
        fn = jax.jit(
            lambda s, m, o, p, k: paper_tracker.track(
                s, m, o, p, k, CFG, rules=rules, seed_sets=seed_sets
            )
        )
        return jax.tree.map(np.asarray, fn(state, mem, odom, pts, msk))

    full, narrow = decide((True, True)), decide(used)
    for a, b in zip(jax.tree.leaves(full), jax.tree.leaves(narrow), strict=True):
        np.testing.assert_array_equal(a, b)
    wrong = decide((ours, not ours))  # the used set left out: the rows' tracking finds nothing
    leaves = zip(jax.tree.leaves(full), jax.tree.leaves(wrong), strict=True)
    assert not all(np.array_equal(a, b) for a, b in leaves)
    assert full[1].relocalised.sum() > wrong[1].relocalised.sum()
