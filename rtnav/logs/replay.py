"""Replay of a real 2-D LiDAR log as a route: anchors, revisits, batched relocalisation.

1. Scans: the log's returns within the replay's sensor window (`sensor_config(log,
   max_range)`, 20 m by default as the simulated LiDAR) at the log's beam angles, as points in
   the robot frame (the laser's mounting offset added; the log's pose is the robot pose),
   voxelised like anchors (0.10 m, <= 512 points).
2. Odometry: `rtnav.envs.lidar_logs.drift.prior_odometry` (the log's own, or the corrected pose
plus a
   seeded random-walk drift when the log's odometry is its corrected pose).
3. Anchors: `route_memory.record` over the scans in order (the simulator's route memory:
   an anchor at the first scan and whenever the odometry path since the last anchor reaches
   1.0 m), run as one `lax.scan`.
4. Revisits (`rtnav.envs.lidar_logs.revisits`): later scans within 1.0 m (true positions) of an
anchor
   recorded >= 60 s earlier; same / oblique / reverse by the true heading difference.
5. Candidates of a revisit, among the anchors recorded >= 60 s before it, by the rule
   `relocalisation` (`rtnav.tracking.relocalisation`; no true pose is used):
   candidates "place" (default): the 12 anchors of a batched Scan Context search over every
   eligible anchor (`rtnav.kernels.place_search`; the query is the revisit's last 4 m of
   scans composed through the odometry, the anchors' descriptors those of their submaps),
   merged with the 16 anchors nearest the odometry prior (C = 28, an anchor once);
   candidates "prior": the prior's window alone, `window="nearest"` (default): the
   `nearest` anchors closest to the scan (default 28), whatever pass recorded them (C =
   nearest, ordered by distance); `window="sequence"`: the nearest anchor and its
   `neighbours` predecessors and successors in recording order (default 1: C = 3; slots
   outside the memory or inside the 60 s window are empty).
6. Registration: registration "scan_to_map" (default): the scan onto each candidate's
   submap (`rtnav.memory.submaps`: the anchor and its 3 neighbours each side in recording
   order, composed through the memory's poses, 0.10 m voxels, <= 1024 points) with the
   paper's ICP defaults (16 iterations, 0.45 m, seeds = the 24 evenly spaced yaw seeds plus
   the prior), the tracker's basin choice and rejection rules (recovery confidence floor
   0.35), then every coarse basin refined at 0.15 m (8 iterations) and the best refined
   kept; "anchor_to_scan": the tracker's recovery registration (`candidates.register`: the
   anchor onto the scan). All revisits go through one jitted function in chunks of `chunk`
   rows; the last chunk is padded with empty rows (all masks False).
7. The relocalisation: the accepted candidate of highest quality (confidence x
   sqrt(inliers)); when none is accepted, the valid one of highest confidence x
   sqrt(inliers), reported but not relocalised. Its relocalisation confidence is the
   tracker's: confidence (x 0.5 when multimodal) if accepted, else 0 (confidence
   "agreement" instead scores the candidates' agreement; `FORMER_RELOCALISATION` is the
   rule before place recognition and submaps: the prior's window, anchor onto scan).
8. Errors against the corrected poses: the robot pose in the chosen anchor's frame,
   estimated (inverse of the registered anchor pose) vs true (inv(true anchor) o true scan):
   translation (m) and |yaw| (rad). Correct: <= 0.3 m and <= 5 deg; success: relocalised and
   correct.
9. Reliability labels as in simulation (docs/method.md, rtnav.train_reliability.labels): of the
   target anchor, the chosen anchor's successor in the estimated direction of travel
   (+1 in recording order when the registered anchor yaw is within 90 deg of the robot's,
   else -1; the chosen one at either end of the route), seen from the relocalised belief
   (memory frame) vs from the true pose: bearing good within 30 deg, distance good within
   0.5 m, pose good if both.

Features, per revisit ([R, F], names `feature_names(config.tracker)`): the tracker's decision
columns (`tracker_features.decision_names`) as a one-shot recovery decision defines them:
"cur_" = the chosen candidate's block, "next_" = the target anchor's candidate when it was in
the window (else the tracker's empty candidate), pair differences, closure
(`tracker_rules.closure`), innovation of the belief against the odometry prior, target and
home geometry from the belief; columns that need the tracker's history (`UNDEFINED_TRACKER`,
the temporal windows) are NaN, i.e. missing. A reliability model with
`score(features, names) -> [R, 3]` is evaluated on these rows by `rtnav.logs.summary`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.envs.lidar_logs import se2
from rtnav.envs.lidar_logs.carmen import CarmenLog, LaserGeometry, ReaderConfig, read_carmen
from rtnav.envs.lidar_logs.drift import DEFAULT_DRIFT, DriftConfig, prior_odometry
from rtnav.envs.lidar_logs.revisits import (
    DEFAULT_REVISITS,
    RevisitConfig,
    Revisits,
    find_revisits,
    log_clock,
    path_length,
)
from rtnav.envs.lidar_logs.sensor import scan_points, sensor_config
from rtnav.kernels import place_search, pose2d
from rtnav.kernels import scan_context as ksc
from rtnav.kernels.voxel import voxel_downsample
from rtnav.memory import route_memory
from rtnav.memory.odometry import Odometry
from rtnav.memory.route_memory import MemoryConfig, RouteMemory
from rtnav.memory.submaps import anchor_submaps, scan_submaps
from rtnav.tracking import candidates as cand
from rtnav.tracking.relocalisation import (
    DEFAULT_RELOCALISATION,
    RelocalisationConfig,
    agreement_score,
    register_to_maps,
)
from rtnav.tracking.rules import closure
from rtnav.tracking.tracker_config import DEFAULT_TRACKER, TrackerConfig
from rtnav.tracking.tracker_features import (
    CANDIDATE_NAMES,
    PAIR_NAMES,
    TRACKER_NAMES,
    decision_names,
    describe_scan,
)

ATTEMPT_NAMES = ("attempt_candidates", "attempt_accepted")
"""Valid and accepted candidates of the window (not tracker columns)."""

UNDEFINED_TRACKER = (
    "pending", "fail_streak", "votes_recent", "votes_long", "self_similar", "anchors_left",
)  # fmt: skip
"""Tracker columns that need the tracker's history: NaN (missing) in a one-shot attempt, as
are the temporal window statistics."""


def history_columns(config: TrackerConfig = DEFAULT_TRACKER) -> tuple[str, ...]:
    """The decision columns a one-shot attempt leaves NaN: `UNDEFINED_TRACKER` and the temporal
    windows (everything after the tracker columns). A reliability model trained without them
    (`rtnav reliability train --exclude single-frame`) sees the same inputs in simulation and
    on a log."""
    names = decision_names(config)
    defined = 2 * len(CANDIDATE_NAMES) + len(PAIR_NAMES) + len(TRACKER_NAMES)
    return tuple(UNDEFINED_TRACKER) + names[defined:]


def feature_names(config: TrackerConfig = DEFAULT_TRACKER) -> tuple[str, ...]:
    """Columns of `ReplayResult.features`: the tracker's decision columns, then ATTEMPT_NAMES."""
    return decision_names(config) + ATTEMPT_NAMES


LABELS = ("pose", "bearing", "distance")
WINDOWS = ("sequence", "nearest")


@dataclass(frozen=True)
class ReplayConfig:
    """Settings of a replay; the defaults are the project's (see the module docstring)."""

    reader: ReaderConfig = field(default_factory=ReaderConfig)
    max_range: float = 20.0
    """m, the sensor window applied to the log (the simulated LiDAR's default range)."""
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    """Spacing 1.0 m, 0.10 m voxels, 512 points; the capacity is sized to each log."""
    revisits: RevisitConfig = DEFAULT_REVISITS
    drift: DriftConfig = DEFAULT_DRIFT
    tracker: TrackerConfig = DEFAULT_TRACKER
    window: str = "nearest"
    """Candidate rule: "nearest" (the `nearest` closest anchors by prior position) or
    "sequence" (nearest + neighbours in recording order); see the module docstring. "nearest"
    is the default because a prior that drifted across passes is near the right place of
    another pass, not of its own (benchmarks/results/real_logs_intel_nearest*.json)."""
    neighbours: int = 1
    """window "sequence": candidates on each side of the prior's nearest anchor
    (C = 2 x neighbours + 1)."""
    nearest: int = 28
    """window "nearest": candidates (C), the closest eligible anchors to the prior."""
    chunk: int = 16
    """Revisits per jitted registration call."""
    relocalisation: RelocalisationConfig = DEFAULT_RELOCALISATION
    """Candidates, registration and confidence (`rtnav.tracking.relocalisation`): place
    recognition + the prior's nearest, scan-to-submap registration and the agreement
    confidence by default; `FORMER_RELOCALISATION` is the rule before them (window /
    nearest / neighbours then choose the candidates)."""
    success_translation: float = 0.3
    success_rotation_deg: float = 5.0
    bearing_tolerance_deg: float = 30.0
    distance_tolerance: float = 0.5

    def __post_init__(self) -> None:
        if self.neighbours < 0:
            raise ValueError(f"ReplayConfig.neighbours must be >= 0, got {self.neighbours}")
        if self.window not in WINDOWS:
            raise ValueError(f"ReplayConfig.window must be one of {WINDOWS}, got {self.window!r}")
        if self.nearest < 1:
            raise ValueError(f"ReplayConfig.nearest must be >= 1, got {self.nearest}")
        if self.chunk < 1:
            raise ValueError(f"ReplayConfig.chunk must be >= 1, got {self.chunk}")
        if not self.max_range > 0:
            raise ValueError(f"ReplayConfig.max_range must be > 0, got {self.max_range}")

    @property
    def candidates(self) -> int:
        rel = self.relocalisation
        if rel.candidates == "place":
            return rel.prior_nearest + rel.place.top
        return 2 * self.neighbours + 1 if self.window == "sequence" else self.nearest


DEFAULT_REPLAY = ReplayConfig()


@dataclass(frozen=True)
class ReplayResult:
    """A replayed log. Poses (x m, y m, yaw rad); R revisits, C candidates, K anchors.

    pose / odometry: [N, 3] corrected and prior odometry poses; time: [N] s of the clock;
    anchor_scan: [K] scan of each anchor; revisits: the revisits (anchor = reference anchor);
    window: [R, C] candidate anchors (-1: empty); chosen: [R] anchor of the relocalisation;
    relocalised: [R] an accepted candidate existed; estimate / truth / prior: [R, 3] chosen
    anchor in the scan frame (registered, true, odometry prior); error_t [R] m and error_r
    [R] rad: robot pose in the chosen anchor's frame; correct, success: [R] bool;
    confidence: [R] relocalisation confidence; labels: [R, 3] good (pose, bearing, distance)
    of the target anchor target [R]; target_estimate / target_truth: [R, 3] that anchor in
    the robot frame, from the relocalised belief and from the true pose (the labels' inputs);
    ref_prior_error_t / _r: [R] prior error towards the reference anchor; window_hit: [R] the
    window holds an anchor within the revisit radius of the scan (true positions);
    features: [R, F] with feature_names; laser: the log's resolved laser convention (beam
    angles, mounting offset, maximum range and where each came from).
    """

    name: str
    config: ReplayConfig
    clock: str
    odometry_source: str
    no_return: float | None
    pose: np.ndarray
    odometry: np.ndarray
    time: np.ndarray
    anchor_scan: np.ndarray
    revisits: Revisits
    window: np.ndarray
    chosen: np.ndarray
    relocalised: np.ndarray
    estimate: np.ndarray
    truth: np.ndarray
    prior: np.ndarray
    error_t: np.ndarray
    error_r: np.ndarray
    correct: np.ndarray
    success: np.ndarray
    confidence: np.ndarray
    labels: np.ndarray
    ref_prior_error_t: np.ndarray
    ref_prior_error_r: np.ndarray
    window_hit: np.ndarray
    target: np.ndarray
    target_estimate: np.ndarray
    target_truth: np.ndarray
    features: np.ndarray
    feature_names: tuple[str, ...]
    seconds: dict[str, float]
    laser: LaserGeometry | None = None
    tracker_confidence: np.ndarray | None = None
    """[R] the tracker's recovery confidence of the chosen candidate (the former confidence)."""
    support: np.ndarray | None = None
    """[R] agreement support of the chosen candidate (0 with the tracker's confidence)."""
    place_similarity: np.ndarray | None = None
    """[R] Scan Context similarity of the place query with the chosen candidate's map."""
    place_yaw_diff: np.ndarray | None = None
    """[R] rad, |registered yaw - Scan Context yaw| of the chosen candidate."""


# ----------------------------------------------------------------------------- scans, memory


@partial(jax.jit, static_argnames=("voxel", "points"))
def _voxelise(pts, mask, voxel: float, points: int):
    return voxel_downsample(pts, mask, voxel, points)


CAPACITY_STEP = 64
"""Memory capacities are rounded up to a multiple of this, so replays of one log with other
drifts (other odometry path lengths) reuse the compiled functions."""


def memory_capacity(odometry: np.ndarray, config: MemoryConfig) -> int:
    """Slots enough for every anchor the odometry path can make, plus the final-anchor slot,
    rounded up to a multiple of CAPACITY_STEP."""
    path = float(path_length(odometry)[-1])
    most = 1 + math.floor(path / (config.spacing - config.spacing_tolerance))
    need = min(odometry.shape[0], most) + 1
    return -(-need // CAPACITY_STEP) * CAPACITY_STEP


@partial(jax.jit, static_argnames=("config",))
def _build(pose, dist, pts, mask, true_pose, config: MemoryConfig):
    """lax.scan of route_memory.record over N scans of one row."""

    def step(mem, x):
        p, d, a, m, t = x
        odom = Odometry(pose=p[None], distance=d[None], scale=jnp.ones(1), yaw_bias=jnp.zeros(1))
        new = route_memory.record(mem, odom, a[None], m[None], t[None], jnp.ones(1, bool), config)
        return new, new.count[0] > mem.count[0]

    return jax.lax.scan(
        step, route_memory.init_memory(1, config), (pose, dist, pts, mask, true_pose)
    )


def build_memory(
    odometry: np.ndarray, pts: jax.Array, mask: jax.Array, pose: np.ndarray, config: MemoryConfig
) -> tuple[RouteMemory, np.ndarray]:
    """Route memory of one row (anchors every `spacing` m of odometry path) from voxelised
    scans pts [N, P, 2] / mask [N, P]; returns (memory, anchor_scan [K])."""
    dist = path_length(odometry)
    cfg = replace(config, capacity=memory_capacity(odometry, config), voxelise=False)
    mem, added = _build(
        jnp.asarray(odometry, jnp.float32), jnp.asarray(dist, jnp.float32), pts, mask,
        jnp.asarray(pose, jnp.float32), cfg,
    )  # fmt: skip
    if bool(mem.overflow[0]):
        raise RuntimeError("route memory overflowed: capacity bound is wrong")
    return mem, np.nonzero(np.asarray(added))[0]


# ----------------------------------------------------------------------------- candidates


def candidate_window(
    odometry: np.ndarray,
    time: np.ndarray,
    anchor_scan: np.ndarray,
    scans: np.ndarray,
    config: ReplayConfig,
) -> np.ndarray:
    """[R, C] anchors (positions in the anchor list, -1 empty) of revisit scans [R] by the
    config's window rule (see the module docstring); column 0 ("nearest") or the centre
    column ("sequence") is the nearest eligible anchor, never empty."""
    gap = config.revisits.min_gap_s
    eligible = time[None, anchor_scan] <= time[scans, None] - gap  # [R, K]
    d = np.hypot(
        odometry[scans, None, 0] - odometry[None, anchor_scan, 0],
        odometry[scans, None, 1] - odometry[None, anchor_scan, 1],
    )
    if not eligible.any(axis=1).all():
        raise ValueError("a revisit has no anchor older than the gap")
    d = np.where(eligible, d, np.inf)
    if config.window == "nearest":
        k = min(config.nearest, d.shape[1])
        order = np.argsort(d, axis=1, kind="stable")[:, :k]
        ok = np.isfinite(np.take_along_axis(d, order, axis=1))
        win = np.where(ok, order, -1)
        pad = np.full((d.shape[0], config.nearest - k), -1, win.dtype)
        return np.concatenate([win, pad], axis=1)
    nearest = np.argmin(d, axis=1)
    off = np.arange(-config.neighbours, config.neighbours + 1)
    win = nearest[:, None] + off[None, :]
    inside = (win >= 0) & (win < anchor_scan.shape[0])
    safe = np.clip(win, 0, anchor_scan.shape[0] - 1)
    ok = inside & np.take_along_axis(eligible, safe, axis=1)
    return np.where(ok, win, -1)


def merge_windows(*windows: np.ndarray) -> np.ndarray:
    """[R, sum C] the windows [R, C_i] side by side, an anchor's later repeats in a row
    emptied (-1), so each anchor is registered once."""
    win = np.concatenate(windows, axis=1)
    later = np.zeros(win.shape, bool)
    for j in range(1, win.shape[1]):
        later[:, j] = np.any(win[:, :j] == win[:, j : j + 1], axis=1)
    return np.where(later | (win < 0), -1, win)


def descriptors(points: np.ndarray, mask: np.ndarray, config: RelocalisationConfig) -> np.ndarray:
    """Scan Context descriptors [N, rings, sectors] of point sets [N, P, 2] (mask [N, P]) in
    the place search's layout."""
    pc = config.place
    sc = ksc.ScanContextConfig(rings=pc.rings, sectors=pc.sectors, max_radius=pc.max_radius)
    step = 256
    out = [
        np.asarray(
            _descriptor(jnp.asarray(points[i : i + step]), jnp.asarray(mask[i : i + step]), sc)
        )
        for i in range(0, points.shape[0], step)
    ]
    return np.concatenate(out) if out else np.zeros((0, pc.rings, pc.sectors), np.float32)


@partial(jax.jit, static_argnames=("config",))
def _descriptor(points, mask, config):
    return ksc.descriptor(points, mask, cfg=config)


def place_candidates(
    time: np.ndarray,
    anchor_scan: np.ndarray,
    scans: np.ndarray,
    query: np.ndarray,
    anchors: np.ndarray,
    config: ReplayConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The place search (`rtnav.kernels.place_search`) of revisit scans [R] with descriptors
    query [R, rings, sectors] over the anchors' descriptors anchors [K, rings, sectors],
    among the anchors recorded >= the revisit gap before each scan: (index [R, top] anchors,
    -1 empty; similarity [R, top]; yaw [R, top])."""
    pc = config.relocalisation.place
    gap = config.revisits.min_gap_s
    out = []
    a = jnp.asarray(anchors)
    for start in range(0, scans.shape[0], pc.chunk):
        rows = np.arange(start, min(start + pc.chunk, scans.shape[0]))
        eligible = time[None, anchor_scan] <= time[scans[rows], None] - gap
        pad = pc.chunk - rows.shape[0]
        got = place_search.search(
            jnp.asarray(_pad_rows(query[rows], pc.chunk, 0.0)), a,
            jnp.asarray(_pad_rows(eligible, pc.chunk, False)), pc.prefilter, pc.top,
        )  # fmt: skip
        out.append([np.asarray(g)[: pc.chunk - pad] for g in got])
    if not out:
        t = pc.top
        return np.zeros((0, t), np.int64), np.zeros((0, t)), np.zeros((0, t))
    idx, sim, yaw = (np.concatenate([o[i] for o in out]) for i in range(3))
    return idx.astype(np.int64), sim, yaw


COMPACT_STEP = 32


def compact(points: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Voxelised point sets [N, P, 2] / [N, P] (valid points first) cut to the most valid
    points of any set, rounded up to a multiple of COMPACT_STEP: the same points in fewer
    slots, so the registration does not work through empty ones."""
    most = int(mask.sum(axis=1).max()) if mask.size else 0
    keep = min(mask.shape[1], max(COMPACT_STEP, -(-most // COMPACT_STEP) * COMPACT_STEP))
    return points[:, :keep], mask[:, :keep]


def _window_memory(memory: RouteMemory, window: np.ndarray) -> RouteMemory:
    """Host gather: the anchors window [B, C] (-1 empty) of a one-row NumPy memory as a
    [B, C]-slot memory, so the compiled registration does not depend on the log's size."""
    b, c = window.shape
    idx = np.clip(window, 0, memory.capacity - 1)

    def take(x):  # [1, K, ...] fields; count, frozen and overflow ([1]) are set below
        return x[0][idx] if x.ndim >= 2 else x

    return jax.tree.map(take, memory).replace(
        count=np.full((b,), c, np.int32),
        frozen=np.ones((b,), bool),
        overflow=np.zeros((b,), bool),
    )


@partial(jax.jit, static_argnames=("config", "reloc"))
def _register_chunk(
    sub,
    index,
    nbr_pose,
    nbr_exists,
    nbr_col,
    home,
    scan,
    mask,
    robot,
    query_desc,
    cand_desc,
    config,
    reloc,
):
    """Recovery registration of B revisits against their windows; the relocalisation choice
    and the revisit features.

    sub: [B, C]-slot memory of the windows; index [B, C] (0..C-1, -1 empty); nbr_pose
    [B, C, 3, 3] / nbr_exists [B, C, 3]: memory poses of each candidate's predecessor, itself
    and successor in recording order (for the target anchor), and whether they exist; nbr_col
    [B, C, 2]: the window column holding the predecessor / successor (-1: not in the window);
    home [B, 3]: anchor 0's pose; scan [B, P, 2] / mask [B, P]; robot [B, 3] odometry poses;
    query_desc [B, rings, sectors] / cand_desc [B, C, rings, sectors]: Scan Context of the
    scans and of the candidates' point sets (used when reloc.uses_descriptors). reloc: the
    relocalisation rule (`rtnav.tracking.relocalisation`).
    """
    b, c = index.shape
    f32 = jnp.float32
    described = describe_scan(scan, mask)
    prior = cand.priors(sub, index, robot)
    seeds = cand.recovery_seeds(prior, config)
    floor = config.min_confidence_recovery
    if reloc.registration == "scan_to_map":
        got = register_to_maps(
            scan, mask, described, sub, index, robot, seeds, floor, config, reloc
        )
    else:
        got = cand.register(scan, mask, described, sub, index, robot, seeds, floor, config)
    sqrt_in = jnp.sqrt(got.inliers.astype(f32))
    relocalised = jnp.any(got.accepted, axis=1)
    if reloc.uses_descriptors:
        place_sim, _, place_yaw = place_search.shifted_similarity(query_desc, cand_desc)
    else:
        place_sim = place_yaw = jnp.zeros((b, c), f32)
    if reloc.confidence == "agreement" and reloc.choose == "score":
        parts = agreement_score(got, sub.pose, place_sim, place_yaw, reloc)
        rank = parts["score"] * sqrt_in
        pos = jnp.where(
            relocalised,
            jnp.argmax(jnp.where(got.accepted, rank, -1.0), axis=1),
            jnp.argmax(jnp.where(got.valid, rank, -1.0), axis=1),
        )
    else:
        parts = None
        if reloc.confidence == "agreement":
            parts = agreement_score(got, sub.pose, place_sim, place_yaw, reloc)
        raw = jnp.where(got.valid, got.confidence * sqrt_in, -1.0)
        pos = jnp.where(
            relocalised,
            jnp.argmax(jnp.where(got.accepted, got.quality, -1.0), axis=1),
            jnp.argmax(raw, axis=1),
        )
    h = cand.select(got, pos)
    # Direction of travel along the anchors from the registered yaw (no truth): the next anchor
    # is +1 in recording order when the robot heads like the anchor, else -1 (the target).
    step = jnp.where(jnp.abs(pose2d.wrap_angle(h.pose[:, 2])) < jnp.pi / 2, 1, -1)
    rows = jnp.arange(b)
    has_next = nbr_exists[rows, pos, 1 + step]
    e_t = jnp.where(has_next, 1 + step, 1)  # 0 / 1 / 2: predecessor / itself / successor
    npos = nbr_col[rows, pos, (step + 1) // 2]
    in_win = npos >= 0
    n = cand.pick(in_win, cand.select(got, npos), cand.select(cand.empty(b, 1), jnp.zeros(b, int)))
    n = n.replace(valid=n.valid & in_win & has_next, accepted=n.accepted & in_win & has_next)
    p_h, p_t = nbr_pose[rows, pos, 1], nbr_pose[rows, pos, e_t]
    clo = closure(h, n, pose2d.compose(pose2d.invert(p_h), p_t), config)
    belief = pose2d.compose(p_h, pose2d.invert(h.pose))  # robot in the memory (odometry) frame
    rel_t = pose2d.compose(pose2d.invert(belief), p_t)
    rel_home = pose2d.compose(pose2d.invert(belief), home)
    innov = pose2d.compose(pose2d.invert(robot), belief)
    innov_t = jnp.hypot(innov[:, 0], innov[:, 1])
    innov_r = jnp.abs(innov[:, 2])
    consistent = (innov_t <= config.consistency_translation) & (
        innov_r <= jnp.deg2rad(config.consistency_rotation_deg)
    )
    amb = jnp.where(h.multimodal, config.ambiguous_factor, 1.0)
    tracker_conf = jnp.where(relocalised, h.confidence * amb, 0.0)
    rows_b = jnp.arange(b)
    if parts is None:
        reloc_conf = tracker_conf
        support = jnp.zeros((b,), f32)
    else:
        reloc_conf = parts["score"][rows_b, pos]
        support = parts["support"][rows_b, pos]
    place_pos = (place_sim[rows_b, pos], place_yaw[rows_b, pos])
    nan = jnp.full((b,), jnp.nan, f32)
    tracker = dict(
        reloc_confidence=tracker_conf, used_confidence=h.confidence, used_overlap=h.overlap,
        used_multimodal=h.multimodal, used_ratio=h.ratio, used_is_next=jnp.zeros((b,)),
        target_distance=jnp.hypot(rel_t[:, 0], rel_t[:, 1]),
        target_abs_bearing=jnp.abs(jnp.arctan2(rel_t[:, 1], rel_t[:, 0])),
        home_distance=jnp.hypot(rel_home[:, 0], rel_home[:, 1]), closure_dt=clo.dt,
        closure_dbearing=clo.dbearing, closure_failed=clo.failed, rebuilt_cur=clo.rebuilt_h,
        rebuilt_next=clo.rebuilt_n, innovation_t=innov_t, innovation_r=innov_r,
        consistent=consistent & relocalised, localised=relocalised, recovering=jnp.ones((b,)),
        recovery_call=jnp.ones((b,)), has_next=has_next,
    )  # fmt: skip
    tracker.update({k: nan for k in UNDEFINED_TRACKER})
    n_windows = len(decision_names(config)) - 2 * len(CANDIDATE_NAMES) - len(PAIR_NAMES)
    n_windows -= len(TRACKER_NAMES)
    defined = jnp.concatenate(
        [
            h.features, n.features,
            jnp.stack([h.confidence - n.confidence, h.overlap - n.overlap, h.quality - n.quality,
                       h.median - n.median], axis=-1),
        ],
        axis=-1,
    )  # fmt: skip
    features = jnp.concatenate(
        [
            jnp.where(jnp.isfinite(defined), defined, 0.0),
            jnp.stack([jnp.asarray(tracker[k], f32) for k in TRACKER_NAMES], axis=-1),
            jnp.full((b, n_windows), jnp.nan, f32),
            jnp.stack([jnp.sum(got.valid, 1), jnp.sum(got.accepted, 1)], -1).astype(f32),
        ],
        axis=-1,
    )
    return dict(
        pos=pos, relocalised=relocalised, estimate=h.pose, prior=h.prior, target_step=e_t - 1,
        target_estimate=rel_t, confidence=reloc_conf, tracker_confidence=tracker_conf,
        support=support, place_similarity=place_pos[0],
        place_yaw_diff=jnp.abs(pose2d.wrap_angle(h.pose[:, 2] - place_pos[1])),
        features=features,
    )  # fmt: skip


def _pad_rows(x: np.ndarray, size: int, fill) -> np.ndarray:
    """x [n <= size, ...] padded to [size, ...] with fill (empty rows of the last chunk)."""
    x = np.asarray(x)
    return np.concatenate([x, np.full((size - x.shape[0],) + x.shape[1:], fill, x.dtype)])


def register_revisits(
    memory: RouteMemory,
    window: np.ndarray,
    scan: np.ndarray,
    mask: np.ndarray,
    robot: np.ndarray,
    config: ReplayConfig,
    progress: bool = False,
    label: str = "replay",
    maps: tuple[np.ndarray, np.ndarray] | None = None,
    query_desc: np.ndarray | None = None,
    anchor_desc: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Runs `_register_chunk` over R revisits in chunks of config.chunk (last one padded with
    empty rows). window [R, C] from `candidate_window` or `place_candidates` (column 0 is
    never empty); scan [R, P, 2] / mask [R, P] voxelised; robot [R, 3] odometry poses; maps:
    the point sets registered per memory slot ([K, P', 2], [K, P']: the submaps; None: the
    anchors' own); query_desc [R, rings, sectors] / anchor_desc [K, rings, sectors]: the place
    descriptors (needed when config.relocalisation.uses_descriptors). Returns per revisit pos
    (window column chosen), target (anchor), relocalised, estimate, prior, target_estimate,
    confidence, tracker_confidence, support, place_similarity, place_yaw_diff, features."""
    from tqdm.auto import tqdm

    reloc = config.relocalisation
    mem = jax.tree.map(np.asarray, memory)
    if maps is not None:
        mem = mem.replace(points=np.asarray(maps[0])[None], mask=np.asarray(maps[1])[None])
    if reloc.uses_descriptors and scan.shape[0]:
        if query_desc is None or anchor_desc is None:
            raise ValueError("this relocalisation rule needs query_desc and anchor_desc")
        qd_all = np.asarray(query_desc, np.float32)
        ad_all = np.asarray(anchor_desc, np.float32)
    else:
        qd_all = np.zeros((scan.shape[0], 1, 2), np.float32)
        ad_all = np.zeros((max(1, int(mem.count[0])), 1, 2), np.float32)
    count = int(mem.count[0])
    apose = mem.pose[0]
    r, c = window.shape
    bsz = config.chunk
    outs = []
    bar = tqdm(total=r, desc=label, unit="revisit", disable=not progress, leave=False)
    for start in range(0, r, bsz):
        rows = slice(start, min(start + bsz, r))
        n_rows = rows.stop - rows.start
        win = _pad_rows(window[rows], bsz, -1)
        real = np.arange(bsz) < n_rows
        nbr = win[:, :, None] + np.arange(-1, 2)[None, None, :]  # [B, C, 3] anchors
        exists = (win[:, :, None] >= 0) & (nbr >= 0) & (nbr < count) & real[:, None, None]
        pred_succ = nbr[:, :, [0, 2]]
        same = (win[:, None, None, :] == pred_succ[..., None]) & (win[:, None, None, :] >= 0)
        col = np.where(same.any(-1), same.argmax(-1), -1)  # [B, C, 2] column or -1
        col = np.where(exists[:, :, [0, 2]], col, -1)
        out = _register_chunk(
            _window_memory(mem, win), np.where(win >= 0, np.arange(c)[None, :], -1),
            apose[np.clip(nbr, 0, count - 1)], exists, col, np.broadcast_to(apose[0], (bsz, 3)),
            _pad_rows(scan[rows], bsz, 0.0), _pad_rows(mask[rows], bsz, False),
            _pad_rows(robot[rows], bsz, 0.0).astype(np.float32),
            _pad_rows(qd_all[rows], bsz, 0.0), ad_all[np.clip(win, 0, ad_all.shape[0] - 1)],
            config.tracker, reloc,
        )  # fmt: skip
        out = {k: np.asarray(v)[:n_rows] for k, v in out.items()}
        head = np.take_along_axis(win[:n_rows], out["pos"][:, None], 1)[:, 0]
        out["target"] = head + out.pop("target_step")
        outs.append(out)
        bar.update(n_rows)
    bar.close()
    if not outs:
        return dict(
            pos=np.zeros((0,), np.int32), relocalised=np.zeros((0,), bool),
            estimate=np.zeros((0, 3)), prior=np.zeros((0, 3)), confidence=np.zeros((0,)),
            tracker_confidence=np.zeros((0,)), support=np.zeros((0,)),
            place_similarity=np.zeros((0,)), place_yaw_diff=np.zeros((0,)),
            target=np.zeros((0,), np.int64), target_estimate=np.zeros((0, 3)),
            features=np.zeros((0, len(feature_names(config.tracker)))),
        )  # fmt: skip
    return {k: np.concatenate([o[k] for o in outs], axis=0) for k in outs[0]}


# ----------------------------------------------------------------------------- errors


def robot_error(estimate: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation (m) and |yaw| (rad) error of the robot pose in the anchor frame, from the
    anchor poses in the scan frame estimate / truth [..., 3]."""
    e, t = se2.invert(estimate), se2.invert(truth)
    return np.hypot(e[..., 0] - t[..., 0], e[..., 1] - t[..., 1]), np.abs(
        se2.wrap(e[..., 2] - t[..., 2])
    )


def reliability_labels(estimate: np.ndarray, truth: np.ndarray, config: ReplayConfig) -> np.ndarray:
    """[..., 3] bool good (pose, bearing, distance) of a target's bearing and distance from the
    robot, estimate / truth: the target in the robot frame [..., 3]."""
    db = np.abs(se2.wrap(np.arctan2(estimate[..., 1], estimate[..., 0])
                         - np.arctan2(truth[..., 1], truth[..., 0])))  # fmt: skip
    dd = np.abs(
        np.hypot(estimate[..., 0], estimate[..., 1]) - np.hypot(truth[..., 0], truth[..., 1])
    )
    bearing = db <= np.deg2rad(config.bearing_tolerance_deg)
    distance = dd <= config.distance_tolerance
    return np.stack([bearing & distance, bearing, distance], axis=-1)


def _window_hit(window, anchor_scan, pose, scans, config: ReplayConfig) -> np.ndarray:
    """[R] bool: some window anchor lies within the revisit radius of the scan (truth)."""
    a = pose[anchor_scan[np.maximum(window, 0)]]
    d = np.hypot(a[..., 0] - pose[scans, None, 0], a[..., 1] - pose[scans, None, 1])
    return np.any((window >= 0) & (d <= config.revisits.radius), axis=1)


# ----------------------------------------------------------------------------- replay


def replay_log(
    log: CarmenLog | str,
    config: ReplayConfig = DEFAULT_REPLAY,
    progress: bool = False,
) -> ReplayResult:
    """Replays a log (or the path of one) as a route; see the module docstring."""
    t0 = time.perf_counter()
    if not isinstance(log, CarmenLog):
        log = read_carmen(log, config.reader)
    t_read = time.perf_counter()
    lidar = sensor_config(log, max_range=config.max_range)
    pts, msk = scan_points(log, lidar)
    mem_cfg = config.memory
    vp, vm = _voxelise(
        jnp.asarray(pts, jnp.float32), jnp.asarray(msk), mem_cfg.voxel, mem_cfg.points
    )
    odometry, source = prior_odometry(log, config.drift)
    memory, anchor_scan = build_memory(odometry, vp, vm, log.pose, mem_cfg)
    clock, clock_name = log_clock(log.timestamp, log.pose, config.revisits)
    rev = find_revisits(log.pose, clock, anchor_scan, config.revisits)
    reloc = config.relocalisation
    vp, vm = np.asarray(vp), np.asarray(vm)
    m = jax.tree.map(np.asarray, memory)
    if reloc.submap.neighbours > 0:
        maps = anchor_submaps(m.points[0], m.mask[0], m.pose[0], int(m.count[0]), reloc.submap)
    else:
        maps = (m.points[0], m.mask[0])
    maps = compact(*maps)
    scan_p, scan_m = compact(vp[rev.scan], vm[rev.scan])
    query_desc = anchor_desc = None
    if reloc.uses_descriptors and len(rev):
        own = maps
        anchor_desc = descriptors(own[0][: len(anchor_scan)], own[1][: len(anchor_scan)], reloc)
        if reloc.query_back > 0:
            qp, qm = scan_submaps(
                vp, vm, odometry, path_length(odometry), rev.scan, reloc.query_back,
                reloc.query_step, reloc.submap,
            )  # fmt: skip
        else:
            qp, qm = scan_p, scan_m
        query_desc = descriptors(qp, qm, reloc)
    t_mem = time.perf_counter()
    if not len(rev):
        window = np.zeros((0, config.candidates), np.int64)
    elif reloc.candidates == "place":
        near = replace(config, window="nearest", nearest=reloc.prior_nearest)
        found, _, _ = place_candidates(
            clock, anchor_scan, rev.scan, query_desc, anchor_desc, config
        )
        prior_win = candidate_window(odometry, clock, anchor_scan, rev.scan, near)
        window = merge_windows(prior_win, found)
    else:
        window = candidate_window(odometry, clock, anchor_scan, rev.scan, config)
    t_win = time.perf_counter()
    out = register_revisits(
        memory, window, scan_p, scan_m, odometry[rev.scan], config, progress,
        f"replay {log.name}", maps, query_desc, anchor_desc,
    )  # fmt: skip
    t_reg = time.perf_counter()
    rows = np.arange(len(rev))
    chosen = window[rows, out["pos"]] if len(rev) else np.zeros((0,), np.int64)
    truth = se2.relative(log.pose[rev.scan], log.pose[anchor_scan[chosen]])
    err_t, err_r = robot_error(out["estimate"], truth)
    correct = (err_t <= config.success_translation) & (
        err_r <= np.deg2rad(config.success_rotation_deg)
    )
    target_truth = se2.relative(log.pose[rev.scan], log.pose[anchor_scan[out["target"]]])
    target_estimate = out["target_estimate"].astype(np.float64)
    ref = anchor_scan[rev.anchor]
    ref_prior = se2.relative(odometry[rev.scan], odometry[ref])
    ref_truth = se2.relative(log.pose[rev.scan], log.pose[ref])
    pe_t, pe_r = robot_error(ref_prior, ref_truth)
    return ReplayResult(
        name=log.name, config=config, clock=clock_name, odometry_source=source,
        no_return=log.no_return, pose=log.pose, odometry=odometry, time=clock,
        anchor_scan=anchor_scan, revisits=rev, window=window, chosen=chosen,
        relocalised=out["relocalised"].astype(bool), estimate=out["estimate"].astype(np.float64),
        truth=truth, prior=out["prior"].astype(np.float64), error_t=err_t, error_r=err_r,
        correct=correct, success=correct & out["relocalised"].astype(bool),
        confidence=out["confidence"].astype(np.float64),
        labels=reliability_labels(target_estimate, target_truth, config),
        ref_prior_error_t=pe_t, ref_prior_error_r=pe_r,
        window_hit=_window_hit(window, anchor_scan, log.pose, rev.scan, config),
        target=out["target"].astype(np.int64), target_estimate=target_estimate,
        target_truth=target_truth,
        features=out["features"].astype(np.float64), feature_names=feature_names(config.tracker),
        seconds=dict(read=t_read - t0, memory=t_mem - t_read, candidates=t_win - t_mem,
                     register=t_reg - t_win, total=time.perf_counter() - t0),
        tracker_confidence=out["tracker_confidence"].astype(np.float64),
        support=out["support"].astype(np.float64),
        place_similarity=out["place_similarity"].astype(np.float64),
        place_yaw_diff=out["place_yaw_diff"].astype(np.float64),
        laser=log.geometry,
    )  # fmt: skip
