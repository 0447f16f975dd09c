"""Relocalisation of a scan against a whole route memory, the real-log replay's rule (ours):
where its candidates come from, what they are registered as, and how sure the result is.

Candidates (`candidates`): "place" (default): the `place.top` anchors of a batched Scan
Context search over every eligible anchor (`rtnav.kernels.place_search`: ring-key pre-filter,
then the full descriptor similarity with the best yaw shift), merged with the
`prior_nearest` anchors closest to the odometry prior, so a prior that drifted metres no
longer decides which anchors are tried; "prior": the prior's window alone (the former rule).

Registration (`registration`): "scan_to_map" (default): the scan (source) is registered onto
each candidate's submap (`rtnav.memory.submaps`: the anchor and its `submap.neighbours`
neighbours each side, composed in its frame through the memory's poses; the target), so the
inliers, overlap and confidence count the scan's points the map explains (a submap of many
points cannot push the overlap past 1), and the pose is inverted back to the anchor frame in
the scan frame; "anchor_to_scan": the tracker's (`candidates.register`: the anchor onto the
scan).

Confidence (`confidence`): "tracker" (default): the tracker's confidence of the chosen fit
(with scan_to_map the refined overlap x (1 - median / fine_radius); x 0.5 when multimodal, 0
when nothing was accepted); "agreement", per candidate c, from quantities of the registration
and the place search only (nothing fitted to any log):

    support    sum of the registration confidences of the other accepted candidates whose
               robot pose in the memory frame (anchor pose o inverse(registered pose)) lies
               within agree_translation m and agree_rotation_deg of c's
    margin     1 - second / best basin score (the registration's basin ratio)
    yaw        exp(-(d / yaw_scale_deg)^2), d = |registered yaw - Scan Context yaw|
    place      Scan Context similarity of the scan with c's (sub)map at the best shift
    score      confidence x (0.25 + 0.75 support / (1 + support)) x (0.5 + 0.5 margin)
               x (0.5 + 0.5 yaw) x (0.5 + 0.5 place), halved when c was not accepted

and the chosen candidate's score is the relocalisation confidence.

Choice (`choose`): "quality" (default): the accepted candidate of highest registration
confidence x sqrt(inliers), the tracker's rule; "score": the accepted candidate of highest
agreement score x sqrt(inliers). Neighbouring candidates' submaps share most of their points,
so they converge to the same pose, right or wrong: their agreement is not independent
evidence, and choosing by it let a slide along a corridor outvote the right fit.

Scan-to-map refinement: every basin leader of the coarse fit is refined at `fine_radius` and
the best refined one is kept (at the coarse 0.45 m radius a pose slid along, or mirrored in,
a corridor explains nearly as many scan points as the true one). Heading gate: a basin whose
heading lies more than `heading_gate_deg` (90) from the odometry prior's is not used, so the
mirrored fit of a 180 deg scan in a corridor is not taken; the prior's position is not used
there.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp

from rtnav.kernels import icp, pose2d
from rtnav.kernels.place_search import PlaceSearchConfig
from rtnav.memory import route_memory
from rtnav.memory.route_memory import RouteMemory
from rtnav.memory.submaps import SubmapConfig
from rtnav.tracking import candidates as cand
from rtnav.tracking.tracker_config import TrackerConfig
from rtnav.tracking.tracker_features import ScanDescription, candidate_block

CANDIDATE_RULES = ("place", "prior")
REGISTRATIONS = ("scan_to_map", "anchor_to_scan")
CONFIDENCES = ("agreement", "tracker")
CHOICES = ("quality", "score")


@dataclass(frozen=True)
class RelocalisationConfig:
    """The real-log replay's relocalisation rule (see the module docstring)."""

    candidates: str = "place"
    """"place" (Scan Context search over every anchor + the prior's nearest) or "prior" (the
    prior's window alone, as before)."""
    place: PlaceSearchConfig = field(default_factory=PlaceSearchConfig)
    prior_nearest: int = 16
    """candidates "place": anchors nearest the odometry prior merged with the place ones."""
    query_back: float = 4.0
    """m of the revisit's own recent path whose scans (every query_step m, composed through
    the odometry, `submaps.scan_submaps`) make its place query (0: the scan alone)."""
    query_step: float = 0.5
    """m of path between the scans of a place query."""
    registration: str = "scan_to_map"
    """"scan_to_map" (the scan onto each candidate's submap) or "anchor_to_scan" (the
    tracker's)."""
    submap: SubmapConfig = field(default_factory=SubmapConfig)
    fine_radius: float = 0.15
    """scan_to_map: m, correspondence radius of the refinement of every coarse basin (the
    coarse 0.45 m radius lets almost any pose in a corridor "explain" the scan); the best
    refined basin is kept, its inlier fraction and median residual give the registration
    confidence."""
    fine_iterations: int = 8
    """scan_to_map: ICP iterations of the refinement (0: none, the coarse statistics)."""
    choose: str = "quality"
    """Which accepted candidate is the relocalisation: "quality" (the tracker's rule: highest
    registration confidence x sqrt(inliers)) or "score" (highest agreement score x
    sqrt(inliers); confidence "agreement" only)."""
    confidence: str = "tracker"
    """"tracker" (the tracker's recovery confidence of the chosen fit: with scan_to_map, the
    refined overlap x (1 - median / fine_radius), x 0.5 when multimodal) or "agreement"
    (x the support of the other candidates, basin margin, descriptor yaw and similarity)."""
    agree_translation: float = 0.5
    """m: two candidates agree when their robot poses in the memory frame are this close ..."""
    agree_rotation_deg: float = 5.0
    """... and this close in yaw."""
    yaw_scale_deg: float = 30.0
    """deg, scale of the registered vs descriptor yaw agreement."""
    heading_gate_deg: float = 90.0
    """scan_to_map: deg, a fit whose heading differs from the odometry prior's by more is not
    used (180: no gate). 90 deg is halfway between the right fit and the mirrored one a
    180 deg laser finds in a corridor; only an odometry heading off by more than a quarter
    turn would lose a right fit."""

    def __post_init__(self) -> None:
        if self.candidates not in CANDIDATE_RULES:
            raise ValueError(
                f"RelocalisationConfig.candidates must be one of {CANDIDATE_RULES}, "
                f"got {self.candidates!r}"
            )
        if self.registration not in REGISTRATIONS:
            raise ValueError(
                f"RelocalisationConfig.registration must be one of {REGISTRATIONS}, "
                f"got {self.registration!r}"
            )
        if self.confidence not in CONFIDENCES:
            raise ValueError(
                f"RelocalisationConfig.confidence must be one of {CONFIDENCES}, "
                f"got {self.confidence!r}"
            )
        if self.choose not in CHOICES:
            raise ValueError(
                f"RelocalisationConfig.choose must be one of {CHOICES}, got {self.choose!r}"
            )
        if self.prior_nearest < 1:
            raise ValueError(f"prior_nearest must be >= 1, got {self.prior_nearest}")
        if not (self.agree_translation > 0 and self.agree_rotation_deg > 0):
            raise ValueError("agree_translation and agree_rotation_deg must be > 0")
        if self.query_back < 0 or not self.query_step > 0:
            raise ValueError("RelocalisationConfig needs query_back >= 0 and query_step > 0")
        if not self.fine_radius > 0 or self.fine_iterations < 0:
            raise ValueError("RelocalisationConfig needs fine_radius > 0, fine_iterations >= 0")
        if not 0 < self.heading_gate_deg <= 180:
            raise ValueError(f"heading_gate_deg must be in (0, 180], got {self.heading_gate_deg}")
        if not self.yaw_scale_deg > 0:
            raise ValueError(f"yaw_scale_deg must be > 0, got {self.yaw_scale_deg}")

    @property
    def uses_descriptors(self) -> bool:
        return self.candidates == "place" or self.confidence == "agreement"


DEFAULT_RELOCALISATION = RelocalisationConfig()
FORMER_RELOCALISATION = RelocalisationConfig(
    candidates="prior", registration="anchor_to_scan", submap=SubmapConfig(neighbours=0),
    confidence="tracker",
)  # fmt: skip
"""The replay's rule before place recognition, submaps and the agreement confidence."""


def _as_map_onto_scan(reg: icp.Registration) -> icp.Registration:
    """A registration of the scan onto maps (fields [B, C, ...]), as one of the maps onto the
    scan: poses inverted, n_source the map's points [B, C], n_target the scan's [B]."""
    return reg.replace(
        pose=pose2d.invert(reg.pose), best_pose=pose2d.invert(reg.best_pose),
        basin_pose=jnp.where(reg.basin_valid[..., None], pose2d.invert(reg.basin_pose), 0.0),
        n_source=reg.n_target, n_target=reg.n_source[:, 0],
    )  # fmt: skip


def register_to_maps(
    scan: jax.Array,
    scan_mask: jax.Array,
    described: ScanDescription,
    memory: RouteMemory,
    index: jax.Array,
    robot: jax.Array,
    seeds: jax.Array,
    min_confidence: float,
    config: TrackerConfig,
    reloc: RelocalisationConfig = DEFAULT_RELOCALISATION,
) -> cand.Candidates:
    """`candidates.register` with the scan [B, P, 2] registered onto each candidate's point
    set (memory's points: the submaps) instead of the other way round; seeds [B, C, S, 3] and
    the returned poses are the anchor frame in the scan frame, as there. Acceptance follows
    the tracker's rules on the coarse fit; then (reloc.fine_iterations > 0) the chosen basin
    is refined at reloc.fine_radius, and the pose, inliers, overlap (scan points within the
    radius / scan points), median and confidence (overlap x (1 - median / radius), not
    clipped by a gain) are the refinement's."""
    pts, msk, _ = route_memory.gather(memory, index)
    b, c, p = pts.shape[:3]
    dup = jnp.concatenate(
        [jnp.zeros_like(index[:, :1], bool), index[:, 1:] == index[:, :-1]], axis=1
    )
    valid = (index >= 0) & (index < memory.count[:, None]) & ~dup
    msk = msk & valid[..., None]
    prior = cand.priors(memory, index, robot)
    q = scan.shape[1]
    src = jnp.broadcast_to(scan[:, None, None], (b, c, 1, q, 2)).reshape(b * c, 1, q, 2)
    smask = jnp.broadcast_to(scan_mask[:, None, None], (b, c, 1, q)).reshape(b * c, 1, q)
    init = pose2d.invert(seeds).reshape((b * c, 1) + seeds.shape[2:])
    tgt, tmask = pts.reshape(b * c, p, 2), msk.reshape(b * c, p)
    reg = icp.register(tgt, tmask, src, smask, init, config.icp)
    reg = jax.tree.map(lambda x: x.reshape((b, c) + x.shape[2:]), reg)
    reg = _as_map_onto_scan(reg)
    fit = cand.basin_fit(reg, prior, config)
    # Heading gate: a basin whose anchor yaw lies more than heading_gate_deg from the prior's
    # is not used (a 180 deg scan fits a corridor mirrored as well as the right way round).
    gate = jnp.deg2rad(reloc.heading_gate_deg)
    basin_ok = reg.basin_valid & (
        jnp.abs(pose2d.wrap_angle(reg.basin_pose[..., 2] - prior[..., None, 2])) <= gate
    )
    fit_ok = jnp.abs(pose2d.wrap_angle(fit.pose[..., 2] - prior[..., 2])) <= gate
    accepted = (
        valid
        & fit.has_basin
        & fit_ok
        & (fit.inliers >= config.min_inliers)
        & (fit.overlap >= config.min_overlap)
        & (fit.confidence >= min_confidence)
    )
    pose, inliers, overlap = fit.pose, fit.inliers, fit.overlap
    median, confidence = fit.median, fit.confidence
    if reloc.fine_iterations > 0:
        fine_cfg = replace(
            config.icp, max_correspondence=reloc.fine_radius,
            max_iterations=reloc.fine_iterations,
        )  # fmt: skip
        # Every basin leader of the coarse fit is refined (seeds [B * C, 1, K, 3], the scan
        # onto the map) and the one the fine fit explains best is kept: at the coarse radius a
        # slid or mirrored pose in a corridor explains nearly as many points as the true one.
        kb = reg.basin_pose.shape[2]
        start = pose2d.invert(reg.basin_pose).reshape(b * c, 1, kb, 3)
        ref = icp.register(tgt, tmask, src, smask, start, fine_cfg)
        f_in = ref.inliers.reshape(b, c, kb)
        f_ov = ref.overlap.reshape(b, c, kb)
        f_med = ref.median_residual.reshape(b, c, kb)
        f_conf = f_ov * jnp.maximum(0.0, 1.0 - f_med / reloc.fine_radius)
        f_q = jnp.where(basin_ok, f_conf * jnp.sqrt(f_in.astype(jnp.float32)), -1.0)
        pick = jnp.argmax(f_q, axis=-1)

        def at(x):
            return jnp.take_along_axis(x, pick[..., None], axis=-1)[..., 0]

        # Acceptance by the tracker's rules on the picked basin's coarse statistics.
        c_conf = jnp.minimum(
            1.0,
            at(reg.basin_overlap)
            * jnp.maximum(0.0, 1.0 - at(reg.basin_median_residual) / config.icp.max_correspondence)
            * config.icp.confidence_gain,
        )
        accepted = (
            valid
            & jnp.any(basin_ok, axis=-1)
            & (at(reg.basin_inliers) >= config.min_inliers)
            & (at(reg.basin_overlap) >= config.min_overlap)
            & (c_conf >= min_confidence)
        )

        f_pose = pose2d.invert(ref.pose.reshape(b, c, kb, 3))
        pose = jnp.take_along_axis(f_pose, pick[..., None, None], axis=-2)[..., 0, :]
        inliers, overlap, median = at(f_in), at(f_ov), at(f_med)
        confidence = jnp.where(fit.has_basin & valid, at(f_conf), 0.0)
        pose = jnp.where(fit.has_basin[..., None], pose, fit.pose)
    quality = jnp.where(accepted, confidence * jnp.sqrt(inliers.astype(jnp.float32)), 0.0)
    a_loc, a_ctx = route_memory.gather_descriptions(memory, index)
    feats, weak = candidate_block(
        reg, described, a_loc, a_ctx, fit.basin, pose, prior, inliers, overlap, median,
        confidence, quality, accepted,
    )  # fmt: skip
    return cand.Candidates(
        index=jnp.where(valid, index, -1).astype(jnp.int32), valid=valid,
        pose=jnp.where(fit.has_basin[..., None], pose, prior), prior=prior,
        inliers=inliers.astype(jnp.int32), overlap=overlap, median=median,
        confidence=confidence, quality=quality, accepted=accepted,
        multimodal=reg.multimodal & valid, weak=weak & valid, ratio=reg.ratio, features=feats,
    )  # fmt: skip


def agreement_score(
    got: cand.Candidates,
    anchor_pose: jax.Array,
    place_similarity: jax.Array,
    place_yaw: jax.Array,
    config: RelocalisationConfig,
) -> dict[str, jax.Array]:
    """The "agreement" score of every candidate (module docstring) and its parts, [B, C]:
    anchor_pose [B, C, 3] the candidates' memory poses; place_similarity / place_yaw [B, C]
    the Scan Context similarity and yaw of the scan against each candidate."""
    c = got.valid.shape[1]
    belief = pose2d.compose(anchor_pose, pose2d.invert(got.pose))  # robot, memory frame
    d = belief[:, :, None] - belief[:, None, :]
    close = (jnp.hypot(d[..., 0], d[..., 1]) <= config.agree_translation) & (
        jnp.abs(pose2d.wrap_angle(d[..., 2])) <= jnp.deg2rad(config.agree_rotation_deg)
    )
    other = ~jnp.eye(c, dtype=bool)[None]
    weight = jnp.where(got.accepted, got.confidence, 0.0)[:, None, :]
    support = jnp.sum(jnp.where(close & other, weight, 0.0), axis=-1)
    yaw_diff = jnp.abs(pose2d.wrap_angle(got.pose[..., 2] - place_yaw))
    s_yaw = jnp.exp(-jnp.square(yaw_diff / jnp.deg2rad(config.yaw_scale_deg)))
    margin = jnp.clip(1.0 - got.ratio, 0.0, 1.0)
    place = jnp.clip(place_similarity, 0.0, 1.0)
    score = (
        got.confidence
        * (0.25 + 0.75 * support / (1.0 + support))
        * (0.5 + 0.5 * margin)
        * (0.5 + 0.5 * s_yaw)
        * (0.5 + 0.5 * place)
        * jnp.where(got.accepted, 1.0, 0.5)
    )
    score = jnp.where(got.valid, score, 0.0)
    return dict(score=score, support=support, yaw_diff=yaw_diff, margin=margin, place=place)
