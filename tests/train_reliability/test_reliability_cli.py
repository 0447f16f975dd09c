"""`rtnav reliability train | eval | sweep` end to end on a tiny rows file; clear errors."""

from __future__ import annotations

import json
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from rtnav.cli.main import app
from rtnav.train_reliability.rows import write_rows
from rtnav.train_reliability.synthetic import synthetic_rows

runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A rows file and a run trained on it through the CLI (tiny model, few epochs)."""
    tmp = tmp_path_factory.mktemp("cli")
    rows = write_rows(
        tmp / "rows.parquet",
        synthetic_rows(
            1800, 8, seed=9, families=("office", "home", "aliased"), scenes_per_family=5
        ),
    )
    res = runner.invoke(app, [
        "reliability", "train", "--rows", str(rows), "--out", str(tmp / "run"),
        "--test-families", "aliased", "--folds", "2", "--model", "mlp", "--hidden", "8",
        "--max-epochs", "4",
        "--batch-size", "512",
    ])  # fmt: skip
    assert res.exit_code == 0, res.output
    return tmp, rows, res.output


def test_train_outputs(run):
    tmp, _, output = run
    assert "out-of-fold AUROC" in output
    cfg = json.loads((tmp / "run" / "config.json").read_text())
    assert cfg["train"]["test_families"] == ["aliased"] and cfg["train"]["mlp"]["hidden"] == [8]


def test_eval_reports_both_models_and_families(run):
    tmp, rows, _ = run
    res = runner.invoke(app, [
        "reliability", "eval", "--rows", str(rows), "--run", str(tmp / "run"),
        "--anchor-threads", "1", "--bootstrap", "50",
    ])  # fmt: skip
    assert res.exit_code == 0, res.output
    report = json.loads((tmp / "run" / "eval" / "eval_report.json").read_text())
    assert set(report["metrics"]) == {"learned_mlp", "hgb_anchor"}
    assert {"all_held_out", "held_out_scenes", "family:aliased"} <= set(
        report["metrics"]["learned_mlp"]
    )
    m = report["metrics"]["learned_mlp"]["family:aliased"]["bearing"]
    assert set(m) >= {"auroc", "ap", "brier", "ece"}
    for head in ("pose", "bearing", "distance"):
        png = tmp / "run" / "eval" / f"reliability_{head}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "hgb_anchor" in res.output
    # The AUROC difference vs the anchor, per subset and head, is the metrics' difference.
    for subset, by_head in report["vs_anchor"].items():
        for head, c in by_head.items():
            ours = report["metrics"]["learned_mlp"][subset][head]["auroc"]
            theirs = report["metrics"]["hgb_anchor"][subset][head]["auroc"]
            assert c["diff"] == pytest.approx(ours - theirs, abs=1e-9)
            assert c["lo"] <= c["hi"] and c["episodes"] >= 1
    assert "paired bootstrap" in res.output


def test_sweep_writes_table_and_plot(run):
    tmp, rows, _ = run
    out = tmp / "sweep"
    res = runner.invoke(app, [
        "reliability", "sweep", "--rows", str(rows), "--checkpoint", str(tmp / "run"),
        "--pose", "0.5:0.9:3", "--bearing", "0.6,0.68", "--distance", "0.74", "--out", str(out),
    ])  # fmt: skip
    assert res.exit_code == 0, res.output
    table = pq.read_table(out / "sweep.parquet")
    assert table.num_rows == 6 and "pareto" in table.column_names
    assert np.asarray(table.column("pareto")).any()
    summary = json.loads((out / "sweep_summary.json").read_text())
    assert summary["marked"]["paper"]["thresholds"] == [0.7, 0.68, 0.74]
    assert (out / "pareto.png").read_bytes()[:4] == b"\x89PNG"


def test_clear_errors(run, tmp_path, monkeypatch):
    tmp, rows, _ = run
    other = write_rows(tmp_path / "other.parquet", synthetic_rows(300, 8, seed=1))
    res = runner.invoke(
        app, ["reliability", "eval", "--rows", str(other), "--run", str(tmp / "run")]
    )
    assert res.exit_code == 2 and "not the ones the run" in res.output
    res = runner.invoke(
        app, ["reliability", "sweep", "--rows", str(rows), "--checkpoint", str(tmp_path)]
    )
    assert res.exit_code == 2 and "cannot be read" in res.output
    monkeypatch.setitem(sys.modules, "sklearn", None)  # as if scikit-learn were not installed
    res = runner.invoke(
        app, ["reliability", "eval", "--rows", str(rows), "--run", str(tmp / "run")]
    )
    assert res.exit_code == 2 and "scikit-learn is not installed" in res.output


def test_train_help_defaults_are_the_configs():
    """The defaults `rtnav reliability train --help` states are the configs' own."""
    import re

    import typer

    from rtnav.train_reliability.fit_model import TrainConfig
    from rtnav.train_reliability.gbdt_fit import TreesConfig
    from rtnav.train_reliability.mlp_fit import MLPConfig

    train_cmd = typer.main.get_command(app).commands["reliability"].commands["train"]
    stated = {
        p.name: re.search(r"\[default: ([^\]]+)\]", p.help or "").group(1)
        for p in train_cmd.params
        if p.name
        in ("hidden", "members", "max_epochs", "batch_size", "learning_rate", "model", "trees")
        + ("depth",)
    }
    assert stated["model"] == TrainConfig().model
    assert int(stated["trees"]) == TreesConfig().max_trees
    assert int(stated["depth"]) == TreesConfig().depth
    cfg = MLPConfig()
    assert stated["hidden"] == ",".join(str(h) for h in cfg.hidden)
    assert int(stated["members"]) == cfg.members
    assert int(stated["max_epochs"]) == cfg.max_epochs
    assert int(stated["batch_size"]) == cfg.batch_size
    assert float(stated["learning_rate"]) == cfg.learning_rate
