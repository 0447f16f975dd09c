"""Train and calibrate the reliability model from a rows file.

1. Held-out test rows (kept out of everything below, for `rtnav reliability eval`): every
   row of `test_families`, plus a `test_scene_fraction` of the other scenes (grouped).
2. Calibration by cross-fitting: the training rows are cut into `calibration_folds` folds
   grouped by scene; a model fitted on the other folds scores each fold, giving out-of-fold
   logits for every training row; Platt scaling per head is fitted on those (unweighted: the
   guard acts per decision, so calibration is per decision).
3. The deployed model is fitted on all training rows; the out-of-fold Platt maps its logits
   (as scikit-learn's CalibratedClassifierCV with ensemble=False).
The model kind (`TrainConfig.model`): "trees", gradient-boosted trees fitted in JAX
(`gbdt_fit`, the default: the paper's model type, which ranked held-out rows better than the
MLP on every collected set), or "mlp", the MLP ensemble (`mlp_fit`, early stopping on grouped
splits, auxiliary targets).
4. The paper's threshold rule runs on the calibrated out-of-fold reliabilities.
Sample weights balance episodes (each episode weighs the same in the loss).
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.reliability.learned import LearnedReliability
from rtnav.train_reliability.gbdt_fit import TreesConfig, bin_edges, fit_trees
from rtnav.train_reliability.labels import HEADS, training_targets
from rtnav.train_reliability.mlp_fit import MLPConfig, fit_mlp
from rtnav.train_reliability.platt import apply_platt, fit_platt
from rtnav.train_reliability.predict import predict_logits
from rtnav.train_reliability.probability_metrics import head_metrics
from rtnav.train_reliability.rows import Rows, read_rows, rows_fingerprint
from rtnav.train_reliability.split import (
    episode_weights,
    family_holdout,
    group_folds,
    group_holdout,
)
from rtnav.train_reliability.thresholds import RuleConfig, paper_rule, without_curves

CHECKPOINT_DIR = "checkpoint"
CONFIG_FILE = "config.json"
REPORT_FILE = "train_report.json"
MODEL_KINDS = ("trees", "mlp")


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on (written as config.json beside the checkpoint)."""

    model: str = "trees"  # "trees" or "mlp"
    trees: TreesConfig = field(default_factory=TreesConfig)
    mlp: MLPConfig = field(default_factory=MLPConfig)
    rule: RuleConfig = field(default_factory=RuleConfig)
    calibration_folds: int = 3
    test_families: tuple[str, ...] = ()  # scene families held out entirely
    test_scene_fraction: float = 0.2  # scenes of the other families held out (0: none)
    seed: int = 0
    exclude_columns: tuple[str, ...] = ()
    """Feature columns left out of the model (its schema is the rest): e.g. the columns a
    one-shot registration cannot define (`rtnav.logs.replay.history_columns`), for a model
    scored where the tracker's history does not exist."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "test_families", tuple(self.test_families))
        object.__setattr__(self, "exclude_columns", tuple(str(c) for c in self.exclude_columns))
        if self.model not in MODEL_KINDS:
            raise ValueError(f"model must be one of {MODEL_KINDS}, got {self.model!r}")
        if self.calibration_folds < 2:
            raise ValueError(f"calibration_folds must be >= 2, got {self.calibration_folds}")
        if not 0.0 <= self.test_scene_fraction < 1.0:
            raise ValueError(
                f"test_scene_fraction must be in [0, 1), got {self.test_scene_fraction}"
            )

    def to_dict(self) -> dict:
        d = asdict(self)
        d["test_families"] = list(self.test_families)
        d["exclude_columns"] = list(self.exclude_columns)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        """From to_dict()'s layout (or a TOML file's); unknown keys are a ValueError."""
        d = dict(d)
        sub = {"trees": TreesConfig, "mlp": MLPConfig, "rule": RuleConfig}
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"unknown training setting(s) {unknown}; known: {sorted(known)}")
        for key, kind in sub.items():
            if key in d:
                names = {f.name for f in fields(kind)}
                bad = sorted(set(d[key]) - names)
                if bad:
                    raise ValueError(f"unknown [{key}] setting(s) {bad}; known: {sorted(names)}")
                d[key] = kind(**d[key])
        return cls(**d)


def default_config() -> TrainConfig:
    return TrainConfig()


def load_config(path: str | Path | None, overrides: dict | None = None) -> TrainConfig:
    """TrainConfig from an optional TOML file ([trees], [mlp], [rule] tables) and flat
    overrides (None values ignored; keys `trees.x` / `mlp.x` / `rule.x` reach the tables)."""
    d = default_config().to_dict()
    if path is not None:
        with open(path, "rb") as f:
            loaded = tomllib.load(f)
        for key, value in loaded.items():
            if isinstance(value, dict) and isinstance(d.get(key), dict):
                d[key] = {**d[key], **value}
            else:
                d[key] = value
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if "." in key:
            table, name = key.split(".", 1)
            d[table] = {**d[table], name: value}
        else:
            d[key] = value
    return TrainConfig.from_dict(d)


def held_out_mask(rows: Rows, config: TrainConfig) -> np.ndarray:
    """[N] bool: the held-out test rows (step 1 of the module docstring)."""
    test = np.zeros(len(rows), bool)
    if config.test_families:
        test |= family_holdout(rows.family, config.test_families)
    if config.test_scene_fraction > 0:
        rest = ~test
        inner = group_holdout(rows.scene_keys()[rest], config.test_scene_fraction, config.seed + 1)
        test[np.flatnonzero(rest)[inner]] = True
    if test.all():
        raise ValueError("every row is held out for testing: nothing left to train on")
    return test


def _model(fitted, slope, intercept, rows: Rows, config: TrainConfig) -> LearnedReliability:
    platt = {
        "platt_slope": jnp.asarray(slope, jnp.float32),
        "platt_intercept": jnp.asarray(intercept, jnp.float32),
        "schema": rows.schema,
    }
    if config.model == "trees":
        return LearnedReliability(params=None, normaliser=None, trees=fitted.ensemble, **platt)
    return LearnedReliability(
        params=jax.tree.map(jnp.asarray, fitted.params),
        normaliser=fitted.normaliser,
        hidden=config.mlp.hidden,
        outputs=config.mlp.outputs,
        **platt,
    )


def _targets(tr: Rows, config: TrainConfig) -> np.ndarray:
    """What the model kind fits: the three labels (trees), plus the auxiliary ones (MLP)."""
    if config.model == "trees":
        return tr.bad
    return training_targets(
        tr.bad, tr.bearing_error_deg, tr.distance_error_m,
        config.mlp.aux_bearing_deg, config.mlp.aux_distance_m,
    )  # fmt: skip


def _fit(x, y, weights, groups, config: TrainConfig, seed: int, progress, edges, pad_to=0):
    """The configured model kind fitted on rows x with targets y (`_targets`); edges: the
    trees' bins of all training rows (unsupervised, shared by the folds); pad_to: rows the
    trees pad to (the largest fold's count, so the folds share one compile)."""
    if config.model == "trees":
        return fit_trees(x, y, weights, groups, config.trees, seed, progress, edges, pad_to)
    return fit_mlp(x, y, weights, groups, config.mlp, seed, progress)


@dataclass
class TrainResult:
    model: LearnedReliability
    report: dict
    test: np.ndarray  # [N] bool, the rows held out for evaluation
    oof_logits: np.ndarray  # [N_train, 3] out-of-fold logits of the training rows


def train(
    rows: Rows, config: TrainConfig | None = None, progress: Callable[[str], None] | None = None
) -> TrainResult:
    """Held-out split, cross-fitted Platt, final model, threshold rule (module docstring)."""
    config = config or default_config()
    say = progress or (lambda _msg: None)
    fingerprint = rows_fingerprint(rows)  # of the rows as given: `eval` checks it
    if config.exclude_columns:
        rows = rows.without_columns(config.exclude_columns)
    test = held_out_mask(rows, config)
    tr = rows.take(~test)
    groups = tr.scene_keys()
    weights = episode_weights(tr.episode_id)
    targets = _targets(tr, config)
    edges = bin_edges(tr.features, config.trees.bins) if config.model == "trees" else None
    folds = group_folds(groups, config.calibration_folds, config.seed)
    largest = max(int((folds != f).sum()) for f in range(config.calibration_folds))
    unit = np.ones(3, np.float32)
    oof = np.zeros((len(tr), 3), np.float32)
    fold_history = []
    for f in range(config.calibration_folds):
        fit_on, score_on = folds != f, folds == f
        say(f"fold {f + 1}/{config.calibration_folds}: {int(fit_on.sum())} rows")
        fitted = _fit(
            tr.features[fit_on], targets[fit_on], weights[fit_on], groups[fit_on], config,
            config.seed + 100 + f, progress, edges, largest,
        )  # fmt: skip
        fold_model = _model(fitted, unit, 0 * unit, tr, config)
        oof[score_on] = predict_logits(fold_model, tr.features[score_on])
        fold_history.append(fitted.history)
    slope, intercept = fit_platt(oof, tr.bad)
    say(f"final fit: {len(tr)} rows")
    final = _fit(tr.features, targets, weights, groups, config, config.seed, progress, edges)
    model = _model(final, slope, intercept, tr, config)
    p_oof = apply_platt(oof, slope, intercept)
    rule = paper_rule(1.0 - p_oof, tr.bad, tr.episode_id, config.rule)
    report = {
        "model": model.kind,
        "rows": {
            "total": len(rows), "train": len(tr), "test": int(test.sum()),
            "fingerprint": fingerprint, "train_scenes": int(len(np.unique(groups))),
            "train_episodes": int(len(np.unique(tr.episode_id))),
            "test_scenes": sorted(np.unique(rows.scene_keys()[test]).tolist()),
        },
        "schema": rows.schema.to_dict() | {"names": len(rows.schema.names)},
        "platt": {"slope": slope.tolist(), "intercept": intercept.tolist()},
        "out_of_fold": {
            h: head_metrics(p_oof[:, k], tr.bad[:, k]) for k, h in enumerate(HEADS)
        },
        "thresholds": without_curves(rule),
        "final_fit": final.history,
        "fold_fits": fold_history,
    }  # fmt: skip
    return TrainResult(model=model, report=report, test=test, oof_logits=oof)


def train_from_file(
    rows_path: str | Path,
    out_dir: str | Path,
    config: TrainConfig | None = None,
    progress: Callable[[str], None] | None = None,
    overwrite: bool = False,
) -> TrainResult:
    """Train on a rows file; write out_dir/checkpoint (orbax), out_dir/config.json (resolved
    config, rows path) and out_dir/train_report.json."""
    from rtnav.evaluation.results import write_json
    from rtnav.train_reliability.write_checkpoint import save_checkpoint

    config = config or default_config()
    out_dir = Path(out_dir)
    ckpt = out_dir / CHECKPOINT_DIR
    if ckpt.exists() and not overwrite:
        raise ValueError(f"{str(ckpt)!r} already exists (pass overwrite to replace it)")
    rows = read_rows(rows_path)
    result = train(rows, config, progress)
    out_dir.mkdir(parents=True, exist_ok=True)
    resolved = {
        "train": config.to_dict(),
        "rows_path": str(rows_path),  # as given: the fingerprint identifies the rows
        "rows_fingerprint": result.report["rows"]["fingerprint"],
        "schema": rows.schema.to_dict(),
    }
    write_json(out_dir / CONFIG_FILE, resolved)
    save_checkpoint(ckpt, result.model, extra={"config": resolved}, overwrite=overwrite)
    write_json(out_dir / REPORT_FILE, result.report)
    return result


__all__ = [
    "CHECKPOINT_DIR",
    "MODEL_KINDS",
    "CONFIG_FILE",
    "REPORT_FILE",
    "TrainConfig",
    "TrainResult",
    "default_config",
    "load_config",
    "held_out_mask",
    "train",
    "train_from_file",
]
