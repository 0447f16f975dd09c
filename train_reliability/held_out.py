"""Evaluate a trained run on its held-out rows, beside the HistGradientBoosting anchor.

The run directory (from `train_from_file`) names the rows it was trained on (fingerprint) and
its split settings; the same held-out rows are rebuilt from them (the split is deterministic)
and scored by the checkpoint through the inference path (`LearnedReliability.p_bad`, the
complement of `score` without its float32 rounding near reliability 1). The
anchor (scikit-learn HistGradientBoosting + Platt, `anchor.py`) is fitted on exactly the
training rows, with the same grouped calibration folds. Per model, per subset (all held-out
rows; held-out scenes of the training families; each held-out family) and per head: AUROC,
AP, Brier, ECE (10 equal-mass bins); the paper's threshold rule on the held-out rows; one
reliability diagram per head; with the anchor, the model's AUROC minus the anchor's per subset
and head with a paired episode-bootstrap interval (`compare.py`), so "at least the anchor's"
is read against the noise of the held-out episodes.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rtnav.reliability.checkpoint import load_reliability
from rtnav.train_reliability.compare import paired_auroc_bootstrap
from rtnav.train_reliability.fit_model import (
    CHECKPOINT_DIR,
    CONFIG_FILE,
    TrainConfig,
    held_out_mask,
)
from rtnav.train_reliability.labels import HEADS
from rtnav.train_reliability.predict import predict_p_bad
from rtnav.train_reliability.probability_metrics import head_metrics
from rtnav.train_reliability.rows import Rows, rows_fingerprint
from rtnav.train_reliability.split import episode_weights, group_folds
from rtnav.train_reliability.thresholds import paper_rule, without_curves

EVAL_REPORT = "eval_report.json"
EVAL_TABLE = "eval.md"
HGB = "hgb_anchor"
"""Key of the anchor in the report; the checkpoint's own model is keyed by its `name`
(learned_trees or learned_mlp)."""


def read_run(run_dir: str | Path) -> dict:
    """The resolved config.json of a training run directory."""
    path = Path(run_dir) / CONFIG_FILE
    if not path.exists():
        raise FileNotFoundError(f"{str(path)!r} not found: is {str(run_dir)!r} a training run?")
    return json.loads(path.read_text())


def subsets(rows: Rows, test_families: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Named boolean masks over held-out rows."""
    out = {"all_held_out": np.ones(len(rows), bool)}
    seen = ~np.isin(rows.family, list(test_families))
    if seen.any() and test_families:
        out["held_out_scenes"] = seen
    for f in test_families:
        out[f"family:{f}"] = rows.family == f
    return {k: v for k, v in out.items() if v.any()}


def evaluate_run(
    rows: Rows,
    run_dir: str | Path,
    out_dir: str | Path,
    anchor: bool = True,
    progress: Callable[[str], None] | None = None,
    anchor_threads: int | None = None,
    bootstrap: int = 1000,
) -> dict:
    """Metrics, thresholds and diagrams of a run (module docstring); writes out_dir/
    eval_report.json, eval.md and reliability_<head>.png."""
    from rtnav.evaluation.results import write_json
    from rtnav.train_reliability.markdown_tables import eval_markdown
    from rtnav.train_reliability.plots import reliability_diagram

    resolved = read_run(run_dir)
    if rows_fingerprint(rows) != resolved["rows_fingerprint"]:
        raise ValueError(
            f"these rows are not the ones the run in {str(run_dir)!r} was trained on "
            f"({resolved.get('rows_path')}); its held-out split cannot be rebuilt from them"
        )
    config = TrainConfig.from_dict(resolved["train"])
    if config.exclude_columns:
        rows = rows.without_columns(config.exclude_columns)
    test = held_out_mask(rows, config)
    if not test.any():
        raise ValueError(
            "the run holds out no rows; train with --test-families or --test-scene-fraction > 0"
        )
    model = load_reliability(Path(run_dir) / CHECKPOINT_DIR, rows.schema)
    te, tr = rows.take(test), rows.take(~test)
    p_bad = {model.name: predict_p_bad(model, te.features, rows.schema.names)}
    if anchor:
        from rtnav.train_reliability.anchor import anchor_p_bad, fit_anchor

        folds = group_folds(tr.scene_keys(), config.calibration_folds, config.seed)
        fitted = fit_anchor(
            tr.features, tr.bad, episode_weights(tr.episode_id), folds, seed=config.seed,
            progress=progress, n_threads=anchor_threads,
        )  # fmt: skip
        p_bad[HGB] = anchor_p_bad(fitted, te.features, anchor_threads)
    masks = subsets(te, config.test_families)
    report = {
        "run": str(run_dir),
        "rows": {"train": len(tr), "held_out": len(te)},
        "subsets": {k: int(v.sum()) for k, v in masks.items()},
        "metrics": {
            name: {
                s: {h: head_metrics(p[m, k], te.bad[m, k]) for k, h in enumerate(HEADS)}
                for s, m in masks.items()
            }
            for name, p in p_bad.items()
        },
        "thresholds": {},
    }
    if HGB in p_bad and bootstrap > 0:
        ours, theirs = p_bad[model.name], p_bad[HGB]

        def versus(m: np.ndarray, k: int) -> dict:
            return paired_auroc_bootstrap(
                ours[m, k], theirs[m, k], te.bad[m, k], te.episode_id[m], bootstrap, config.seed
            )

        report["vs_anchor"] = {
            s: {h: versus(m, k) for k, h in enumerate(HEADS)} for s, m in masks.items()
        }
    for name, p in p_bad.items():
        rule = paper_rule(1.0 - p, te.bad, te.episode_id, config.rule)
        report["thresholds"][name] = without_curves(rule)["heads"]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = []
    for k, h in enumerate(HEADS):
        curves = {name: (p[:, k], te.bad[:, k]) for name, p in p_bad.items()}
        path = out_dir / f"reliability_{h}.png"
        reliability_diagram(path, curves, f"{h}: held-out rows (n={len(te)})")
        figures.append(path.name)
    report["figures"] = figures
    write_json(out_dir / EVAL_REPORT, report)
    (out_dir / EVAL_TABLE).write_text(eval_markdown(report))
    return report


__all__ = ["EVAL_REPORT", "EVAL_TABLE", "HGB", "evaluate_run", "read_run", "subsets"]
