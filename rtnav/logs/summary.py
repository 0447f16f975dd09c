"""Summary of a log replay: per direction, relocalisation success, errors, and the
reliability of the relocalisation confidence and of any reliability models on the real rows.

Per direction (all, same, oblique, reverse): revisits, relocalised / correct / success rates
(success: relocalised within 0.3 m and 5 deg), error and prior-error quantiles, success by
prior-error bin, and, against correctness, the relocalisation confidence's AUROC, Brier, ECE
and reliability diagram ("raw"), then after Platt re-calibration on the held-out half of
the log ("platt": the revisits are split at their median scan into two time halves; each
half is mapped by the fit on the other, so every row is scored out of fold).

Laser: the log's resolved laser convention (`CarmenLog.geometry`: source of the beam angles,
first / last beam and step in degrees, mounting offset and maximum range with their sources).

Models: `summarise(result, models={name: model})` scores the revisit features with each
model's `score(features, names) -> [R, 3]` (r_pose, r_bearing, r_distance), unchanged (no
retraining: sim-to-real transfer), and reports each head against its label (pose, bearing,
distance good, `log_replay.reliability_labels`), raw and Platt re-calibrated as above.
"""

from __future__ import annotations

from collections.abc import Mapping

import jax.numpy as jnp
import numpy as np

from rtnav.envs.lidar_logs.revisits import DIRECTIONS, path_length
from rtnav.logs.replay import LABELS, ReplayResult
from rtnav.reliability import calibration_metrics as cm
from rtnav.reliability.guard import ReliabilityModel

QUANTILES = (50, 75, 90, 95)
PRIOR_BINS = (0.0, 0.5, 1.0, 2.0, 4.0, float("inf"))
"""m, bins of the prior's translation error towards the reference anchor."""


def _quantiles(x: np.ndarray, scale: float = 1.0) -> dict[str, float | None]:
    if not x.size:
        return {f"p{q}": None for q in QUANTILES}
    return {f"p{q}": float(np.percentile(x, q) * scale) for q in QUANTILES}


def _rate(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if x.size else None


def json_ready(x):
    """x with NaN / inf floats replaced by None (strict JSON), recursively."""
    if isinstance(x, dict):
        return {k: json_ready(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_ready(v) for v in x]
    if isinstance(x, float | np.floating):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer | np.bool_):
        return x.item()
    return x


def time_halves(result: ReplayResult) -> np.ndarray:
    """[R] bool: the revisit lies in the second half of the log's revisits (by scan order)."""
    r = len(result.revisits)
    return np.arange(r) >= r // 2


def _by_prior(result: ReplayResult, m: np.ndarray) -> list[dict]:
    e = result.ref_prior_error_t[m]
    s = result.success[m]
    out = []
    for lo, hi in zip(PRIOR_BINS[:-1], PRIOR_BINS[1:], strict=True):
        b = (e >= lo) & (e < hi)
        out.append(dict(lo=lo, hi=None if hi == float("inf") else hi, n=int(b.sum()),
                        success_rate=_rate(s[b])))  # fmt: skip
    return out


def _scored(prob: np.ndarray, label: np.ndarray, calibrated: np.ndarray, m: np.ndarray) -> dict:
    return dict(raw=cm.scores(prob[m], label[m]), platt=cm.scores(calibrated[m], label[m]))


def model_reliability(model: ReliabilityModel, result: ReplayResult) -> np.ndarray:
    """[R, 3] reliabilities of the revisits from model.score, clipped to [0, 1]."""
    feats = jnp.asarray(result.features, jnp.float32)
    rel = np.asarray(model.score(feats, result.feature_names), np.float64)
    if rel.shape != (len(result.revisits), 3):
        raise ValueError(f"model.score must return [R={len(result.revisits)}, 3], got {rel.shape}")
    return np.clip(np.nan_to_num(rel, nan=0.0), 0.0, 1.0)


def summarise(result: ReplayResult, models: Mapping[str, ReliabilityModel] | None = None) -> dict:
    """JSON-ready summary of a replay (see the module docstring); NaN (e.g. the AUROC
    of a single class) is written as None."""
    rev = result.revisits
    fold = time_halves(result)
    conf = np.clip(result.confidence, 0.0, 1.0)
    conf_cal, conf_maps = (
        cm.cross_fitted_platt(conf, result.correct, fold) if len(rev) else (conf, [])
    )
    heads = {}
    for name, model in (models or {}).items():
        rel = model_reliability(model, result)
        cal = np.empty_like(rel)
        maps = []
        for k in range(3):
            if len(rev):
                cal[:, k], mk = cm.cross_fitted_platt(rel[:, k], result.labels[:, k], fold)
            else:
                cal[:, k], mk = rel[:, k], []
            maps.append(mk)
        heads[name] = (getattr(model, "name", name), rel, cal, maps)
    masks = {"all": np.ones(len(rev), bool)}
    masks.update({d: rev.direction == i for i, d in enumerate(DIRECTIONS)})
    per = {}
    for d, m in masks.items():
        entry = dict(
            revisits=int(m.sum()),
            relocalised_rate=_rate(result.relocalised[m]),
            correct_rate=_rate(result.correct[m]),
            success_rate=_rate(result.success[m]),
            error_t_m=_quantiles(result.error_t[m]),
            error_r_deg=_quantiles(result.error_r[m], 180 / np.pi),
            prior_error_t_m=_quantiles(result.ref_prior_error_t[m]),
            prior_error_r_deg=_quantiles(result.ref_prior_error_r[m], 180 / np.pi),
            window_hit_rate=_rate(result.window_hit[m]),
            success_by_prior_error=_by_prior(result, m),
            label_rates={k: _rate(result.labels[m, i]) for i, k in enumerate(LABELS)},
            confidence=_scored(conf, result.correct, conf_cal, m),
        )
        if heads:
            entry["models"] = {
                name: {k: _scored(rel[:, i], result.labels[:, i], cal[:, i], m)
                       for i, k in enumerate(LABELS)}
                for name, (_, rel, cal, _) in heads.items()
            }  # fmt: skip
        per[d] = entry
    return json_ready(
        dict(
            log=result.name,
            scans=int(result.pose.shape[0]),
            path_m=float(path_length(result.pose)[-1]),
            anchors=int(result.anchor_scan.shape[0]),
            clock=result.clock,
            odometry=result.odometry_source,
            no_return=result.no_return,
            laser=None if result.laser is None else result.laser.as_dict(),
            candidates_per_revisit=int(result.window.shape[1]) if result.window.ndim == 2 else 0,
            directions=per,
            platt=dict(
                folds="time halves at the median revisit",
                confidence=[list(ab) for ab in conf_maps],
                models={
                    name: {k: [list(ab) for ab in maps[i]] for i, k in enumerate(LABELS)}
                    for name, (_, _, _, maps) in heads.items()
                },
            ),  # fmt: skip
            model_names={name: h[0] for name, h in heads.items()},
            seconds={k: round(v, 2) for k, v in result.seconds.items()},
        )
    )


def revisit_rows(result: ReplayResult) -> dict[str, np.ndarray]:
    """One row per revisit: identifiers, outcome, labels and the feature columns."""
    rev = result.revisits
    cols = dict(
        scan=rev.scan, reference_anchor=rev.anchor, chosen_anchor=result.chosen,
        direction=np.asarray(DIRECTIONS, object)[rev.direction].astype(str),
        true_distance=rev.distance, heading_diff=rev.heading_diff, gap_s=rev.gap,
        relocalised=result.relocalised, correct=result.correct, success=result.success,
        error_t=result.error_t, error_r=result.error_r, confidence=result.confidence,
        prior_error_t=result.ref_prior_error_t, prior_error_r=result.ref_prior_error_r,
    )  # fmt: skip
    for i, k in enumerate(LABELS):
        cols[f"label_{k}"] = result.labels[:, i]
    for i, n in enumerate(result.feature_names):
        cols[f"f_{n}"] = result.features[:, i]
    return cols
