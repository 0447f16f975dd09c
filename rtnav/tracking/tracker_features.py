"""Feature vectors of the tracker: per registered candidate, and per decision.

`candidate_block` is one candidate's vector: the registration kernel's attempt features
(`rtnav.kernels.features.registration_features`: ICP statistics, basins, localizability of
the anchor and the scan, Scan Context) followed by the tracker's own view of the candidate
(`CHOSEN_NAMES`: the basin it uses, which is the best one unless a multimodal near-tie lies
closer to the prior, whether it passed the rejection rules, and its offset from the prior).

`decision_names` lists the columns of `RouteEstimate.features`: the current ("cur_") and next
("next_") candidates' blocks, pair differences, tracker state, and the temporal windows.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.kernels import features as kfeatures
from rtnav.kernels import localizability as kloc
from rtnav.kernels import pose2d
from rtnav.kernels import scan_context as ksc
from rtnav.kernels.icp import Registration
from rtnav.tracking import feature_windows
from rtnav.tracking.tracker_config import TrackerConfig

CHOSEN_NAMES = (
    "chosen_confidence", "chosen_quality", "chosen_inliers", "chosen_overlap",
    "chosen_median_residual", "chosen_is_best", "accepted", "prior_dt", "prior_dyaw",
)  # fmt: skip

CANDIDATE_NAMES: tuple[str, ...] = kfeatures.FEATURE_NAMES + CHOSEN_NAMES
"""Column names of `candidate_block`."""


@struct.dataclass
class ScanDescription:
    """What the features need of the current scan, computed once per decision ([B] rows)."""

    localizability: kloc.Localizability
    context: jax.Array  # [B, rings, sectors] Scan Context descriptor


def describe_scan(scan: jax.Array, scan_mask: jax.Array) -> ScanDescription:
    """scan [B, P, 2] metres, body frame; scan_mask [B, P]."""
    return ScanDescription(
        localizability=kloc.localizability(scan, scan_mask),
        context=ksc.descriptor(scan, scan_mask),
    )


PAIR_NAMES = ("pair_dconfidence", "pair_doverlap", "pair_dquality", "pair_dresidual")

TRACKER_NAMES = (
    "reloc_confidence", "used_confidence", "used_overlap", "used_multimodal", "used_ratio",
    "used_is_next", "target_distance", "target_abs_bearing", "home_distance",
    "closure_dt", "closure_dbearing", "closure_failed", "rebuilt_cur", "rebuilt_next",
    "innovation_t", "innovation_r", "consistent", "pending", "localised", "recovering",
    "recovery_call", "fail_streak", "votes_recent", "votes_long", "self_similar",
    "has_next", "anchors_left",
)  # fmt: skip

WINDOW_KEYS = (
    "used_confidence", "used_overlap", "used_residual", "used_ratio", "target_distance",
    "innovation_t",
)  # fmt: skip


FEATURE_SCHEMA_VERSION = "tracker-decision-1"
"""Version of the decision feature vector's definition: bump it whenever a feature's meaning
or computation changes, so reliability models trained on the old one refuse to load."""


def decision_names(config: TrackerConfig) -> tuple[str, ...]:
    """Column names of `RouteEstimate.features` for this configuration."""
    return (
        tuple(f"cur_{n}" for n in CANDIDATE_NAMES)
        + tuple(f"next_{n}" for n in CANDIDATE_NAMES)
        + PAIR_NAMES
        + TRACKER_NAMES
        + feature_windows.names(WINDOW_KEYS, config.windows)
    )


def decision_vector(h, n, tracker_cols: dict, windows, config: TrackerConfig) -> jax.Array:
    """[B, len(decision_names(config))] from the current and next candidates h, n (Candidates:
    `features`, `confidence`, `overlap`, `quality`, `median`, all [B]-leading), the tracker
    columns by TRACKER_NAMES and the temporal windows' state."""
    f32 = jnp.float32
    return jnp.concatenate(
        [
            h.features,
            n.features,
            jnp.stack(
                [
                    h.confidence - n.confidence, h.overlap - n.overlap, h.quality - n.quality,
                    h.median - n.median,
                ],
                axis=-1,
            ),
            jnp.stack([jnp.asarray(tracker_cols[k], f32) for k in TRACKER_NAMES], axis=-1),
            feature_windows.stats(windows, config.windows),
        ],
        axis=-1,
    )  # fmt: skip


def candidate_block(
    reg: Registration,
    scan: ScanDescription,
    anchor_loc: kloc.Localizability,
    anchor_context: jax.Array,
    chosen_basin: jax.Array,
    chosen_pose: jax.Array,
    prior: jax.Array,
    chosen_inliers: jax.Array,
    chosen_overlap: jax.Array,
    chosen_median: jax.Array,
    confidence: jax.Array,
    quality: jax.Array,
    accepted: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """Features [B, C, len(CANDIDATE_NAMES)] of every registered candidate, and the anchors'
    weak-localizability flags [B, C] bool.

    scan: `describe_scan` of the rows' scans; anchor_loc (fields [B, C, ...]) and
    anchor_context [B, C, rings, sectors]: the anchors' recorded descriptions; chosen_basin
    [B, C] int; chosen_pose, prior [B, C, 3] (anchor in the scan frame); chosen_inliers,
    chosen_overlap, chosen_median (m), confidence, quality, accepted [B, C] of the basin the
    tracker uses.
    """
    sc = ksc.match(scan.context, anchor_context)
    kernel, _ = kfeatures.registration_features(reg, anchor_loc, scan.localizability, sc)
    f = jnp.float32
    d_prior = chosen_pose - prior
    cols = [
        confidence, quality, chosen_inliers.astype(f), chosen_overlap, chosen_median,
        (chosen_basin == 0).astype(f), accepted.astype(f),
        jnp.hypot(d_prior[..., 0], d_prior[..., 1]), jnp.abs(pose2d.wrap_angle(d_prior[..., 2])),
    ]  # fmt: skip
    out = jnp.concatenate([kernel, jnp.stack([jnp.asarray(c, f) for c in cols], -1)], -1)
    return jnp.where(jnp.isfinite(out), out, 0.0), anchor_loc.weak


def decision_schema(config=None):
    """The FeatureSchema of the tracker's `RouteEstimate.features` for a TrackerConfig
    (default: DEFAULT_TRACKER): what the collector writes and the tracker offers. Old
    reliability checkpoints are refused once FEATURE_SCHEMA_VERSION changes."""
    from rtnav.reliability.learned import FeatureSchema
    from rtnav.tracking.tracker_config import DEFAULT_TRACKER

    return FeatureSchema(decision_names(config or DEFAULT_TRACKER), FEATURE_SCHEMA_VERSION)
