"""`rtnav reliability ...`: collect rows from simulated round trips; train, evaluate and sweep
the reliability model on a rows file.

The rows file format (one row per decision, Parquet) is documented in
rtnav/train_reliability/rows.py.
"""

from __future__ import annotations

from pathlib import Path

import typer

from rtnav.cli.errors import user_errors

app = typer.Typer(
    help="The learned reliability model: collect rows, train (boosted trees or MLP + Platt), "
    "evaluate, sweep thresholds.",
    no_args_is_help=True,
)

ROWS_HELP = "rows file or directory of rows files (see rtnav/train_reliability/rows.py)"


COLLECT_HELP = """Run the online tracker over simulated round trips (online rows plus
online_passive exploration rows) and write one rows file per finished batch into --out;
rerunning the same command resumes, keeping finished batches."""

COLLECT_LOGS_HELP = """Walk routes of the procedural scenes in passes (forward, back, forward),
cast a real log's sensor (180 beams over 180 deg by default), write each walk as a CARMEN log
and replay it as `rtnav logs replay` does (drifted odometry prior, one-shot registration
against the nearest anchors of earlier passes): rows of the kind a real log's replay scores,
one rows file per finished batch into --out; rerunning resumes."""

TRAIN_HELP = """Train the model (gradient-boosted trees fitted in JAX, or the MLP ensemble),
calibrate it (Platt per head on grouped out-of-fold logits), apply the paper's threshold rule; write
<out>/checkpoint, config.json and train_report.json."""

EVAL_HELP = """Per head AUROC, AP, Brier, ECE and reliability diagrams on the run's held-out
rows (held-out scenes, each held-out family), beside the HistGradientBoosting anchor."""

SWEEP_HELP = """Every threshold triple of the grid over the logged rows in one vectorised
pass: coverage, trusted bad rate, authorised fraction, wrong interventions avoided; Pareto
plot of authorised fraction vs wrong-override rate, the paper's and the rule's triples
marked."""


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _say(msg: str) -> None:
    typer.echo(msg, err=True)


def _csv(text: str | None) -> tuple[str, ...] | None:
    return None if text is None else tuple(t.strip() for t in text.split(",") if t.strip())


def _seeds(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in _csv(text))
    except ValueError:
        raise ValueError(f"--seeds must be comma-separated integers, got {text!r}") from None


def _checkpoint_dir(path: Path) -> Path:
    """A training run directory's checkpoint, or the checkpoint directory itself."""
    from rtnav.train_reliability.fit_model import CHECKPOINT_DIR

    return path / CHECKPOINT_DIR if (path / CHECKPOINT_DIR).is_dir() else path


@app.command("collect", help=_one_line(COLLECT_HELP))
@user_errors
def collect_command(
    out: Path = typer.Option(Path("runs/reliability_rows"), help="directory of rows files"),
    families: str = typer.Option(
        "office,aliased,degenerate,cluttered", help="comma-separated scene families"
    ),
    seeds: str = typer.Option("100", help="comma-separated episode-pool seeds"),
    episodes: int = typer.Option(32, help="episodes per family and seed"),
    batch_episodes: int = typer.Option(16, help="episodes per batch (one rows file each)"),
    configs: str = typer.Option("online,online_passive", help="online-tracking configurations"),
    reliability: str = typer.Option(
        "heuristic", help="model gating the online rows while collecting (see rtnav eval)"
    ),
) -> None:
    from dataclasses import replace

    from rtnav.settings import EvalSettings
    from rtnav.train_reliability.collect import CollectConfig, collect

    seed_list = _seeds(seeds)
    cfg = CollectConfig(
        families=_csv(families), seeds=seed_list, episodes=episodes,
        batch_episodes=batch_episodes, configurations=_csv(configs),
    )  # fmt: skip
    settings = replace(EvalSettings(), reliability=reliability)
    files = collect(out, cfg, settings, progress=_say)
    _say(f"{len(files)} rows files in {out}")


@app.command("collect-logs", help=_one_line(COLLECT_LOGS_HELP))
@user_errors
def collect_logs_command(
    out: Path = typer.Option(Path("runs/sim_log_rows"), help="directory of rows files"),
    families: str = typer.Option(
        "office,aliased,degenerate,cluttered", help="comma-separated scene families"
    ),
    seeds: str = typer.Option("200", help="comma-separated episode-pool seeds"),
    episodes: int = typer.Option(16, help="walks (routes) per family and seed"),
    batch_episodes: int = typer.Option(8, help="walks per batch (one rows file each)"),
    passes: str = typer.Option("frf", help="passes over each route: f forward, r reverse"),
    beams: int = typer.Option(180, help="beams of the simulated log sensor"),
    fov: float = typer.Option(180.0, help="its field of view, degrees"),
    window: str = typer.Option("nearest", help="replay candidate rule: nearest or sequence"),
    nearest: int = typer.Option(28, help="nearest: candidate anchors per revisit"),
    drift_max: float = typer.Option(8.0, help="largest multiplier of the replay's drift"),
) -> None:
    from dataclasses import replace

    from rtnav.logs.replay import DEFAULT_REPLAY
    from rtnav.train_reliability.sim_logs import SimLogConfig, collect_sim_logs

    seed_list = _seeds(seeds)
    cfg = SimLogConfig(
        families=_csv(families), seeds=seed_list, episodes=episodes,
        batch_episodes=batch_episodes, passes=passes, num_beams=beams, fov_deg=fov,
        drift_max=drift_max,
    )  # fmt: skip
    replay = replace(DEFAULT_REPLAY, window=window, nearest=nearest)
    files = collect_sim_logs(out, cfg, replay, progress=_say)
    _say(f"{len(files)} rows files in {out}")


@app.command("train", help=_one_line(TRAIN_HELP))
@user_errors
def train_command(
    rows: Path = typer.Option(..., help=ROWS_HELP),
    out: Path = typer.Option(Path("runs/reliability"), help="run directory to write"),
    config: Path = typer.Option(
        None, help="TOML file of training settings ([trees], [mlp], [rule])"
    ),
    model: str = typer.Option(None, help="model kind: trees or mlp [default: trees]"),
    trees: int = typer.Option(None, help="boosted trees per head [default: 200]"),
    depth: int = typer.Option(None, help="depth of each tree [default: 6]"),
    test_families: str = typer.Option(None, help="comma-separated families held out entirely"),
    test_scene_fraction: float = typer.Option(
        None, help="fraction of the other scenes held out for eval [default: 0.2]"
    ),
    folds: int = typer.Option(None, help="grouped folds for the Platt cross-fit [default: 3]"),
    seed: int = typer.Option(None, help="seed of splits and training [default: 0]"),
    hidden: str = typer.Option(None, help="MLP hidden widths [default: 64,32]"),
    members: int = typer.Option(None, help="MLPs in the ensemble [default: 3]"),
    max_epochs: int = typer.Option(None, help="epoch cap (early stopping decides) [default: 200]"),
    batch_size: int = typer.Option(None, help="minibatch rows [default: 512]"),
    learning_rate: float = typer.Option(None, help="AdamW learning rate [default: 0.001]"),
    exclude: str = typer.Option(
        None,
        help="feature columns left out of the model, comma-separated; 'single-frame': the "
        "columns that need the tracker's history (for scoring one-shot registrations, e.g. "
        "`rtnav logs replay`)",
    ),
    overwrite: bool = typer.Option(False, help="replace an existing checkpoint in --out"),
) -> None:
    """The command's help text is TRAIN_HELP."""
    from rtnav.train_reliability.fit_model import load_config, train_from_file
    from rtnav.train_reliability.labels import HEADS

    overrides = {
        "test_families": _csv(test_families),
        "test_scene_fraction": test_scene_fraction,
        "calibration_folds": folds,
        "seed": seed,
        "model": model,
        "trees.max_trees": trees,
        "trees.depth": depth,
        "mlp.hidden": None if hidden is None else [int(h) for h in _csv(hidden)],
        "mlp.members": members,
        "mlp.max_epochs": max_epochs,
        "mlp.batch_size": batch_size,
        "mlp.learning_rate": learning_rate,
        "exclude_columns": _excluded(exclude),
    }
    cfg = load_config(config, overrides)
    result = train_from_file(rows, out, cfg, progress=_say, overwrite=overwrite)
    rep = result.report
    typer.echo(
        f"trained {rep['model']} on {rep['rows']['train']} rows "
        f"({rep['rows']['train_scenes']} scenes), "
        f"{rep['rows']['test']} held out; wrote {out}"
    )
    for h in HEADS:
        m = rep["out_of_fold"][h]
        t = rep["thresholds"]["heads"][h]["rule"]["threshold"]
        typer.echo(
            f"  {h}: out-of-fold AUROC {m['auroc']:.3f} ECE {m['ece']:.3f}; "
            f"rule threshold {'none' if t is None else f'{t:.2f}'}"
        )


def _excluded(spec: str | None) -> list[str] | None:
    """--exclude: names, with 'single-frame' expanded to log_replay.history_columns()."""
    if spec is None:
        return None
    out: list[str] = []
    for name in _csv(spec):
        if name == "single-frame":
            from rtnav.logs.replay import history_columns

            out += [c for c in history_columns() if c not in out]
        elif name not in out:
            out.append(name)
    return out


@app.command("eval", help=_one_line(EVAL_HELP))
@user_errors
def eval_command(
    rows: Path = typer.Option(..., help=ROWS_HELP + " (the run's own rows)"),
    run: Path = typer.Option(..., help="training run directory (from `rtnav reliability train`)"),
    out: Path = typer.Option(None, help="output directory [default: <run>/eval]"),
    anchor: bool = typer.Option(
        True, help="also fit scikit-learn HistGradientBoosting + Platt on the same split"
    ),
    anchor_threads: int = typer.Option(
        None, help="OpenMP threads of the anchor's trees [default: scikit-learn's]"
    ),
    bootstrap: int = typer.Option(
        1000, help="episode-bootstrap replicates of the AUROC difference vs the anchor (0: none)"
    ),
) -> None:
    """The command's help text is EVAL_HELP."""
    from rtnav.train_reliability.anchor import MissingDependency, require_sklearn
    from rtnav.train_reliability.held_out import EVAL_TABLE, evaluate_run
    from rtnav.train_reliability.rows import read_rows

    if bootstrap < 0:
        raise ValueError(f"--bootstrap must be >= 0, got {bootstrap}")
    if anchor:
        try:
            require_sklearn()
        except MissingDependency as err:
            raise ValueError(str(err)) from None
    out = out if out is not None else run / "eval"
    evaluate_run(
        read_rows(rows), run, out, anchor=anchor, progress=_say, anchor_threads=anchor_threads,
        bootstrap=bootstrap,
    )  # fmt: skip
    typer.echo((out / EVAL_TABLE).read_text())
    typer.echo(f"wrote {out}")


@app.command("sweep", help=_one_line(SWEEP_HELP))
@user_errors
def sweep_command(
    rows: Path = typer.Option(..., help=ROWS_HELP),
    checkpoint: Path = typer.Option(
        None, help="checkpoint or training run directory [default: the bundled model]"
    ),
    heuristic: bool = typer.Option(
        False, help="score with the heuristic stand-in instead of a trained model"
    ),
    pose: str = typer.Option("0.5:0.95:10", help="r_pose thresholds: lo:hi:n or a,b,c"),
    bearing: str = typer.Option("0.5:0.95:10", help="r_bearing thresholds"),
    distance: str = typer.Option("0.5:0.95:10", help="r_distance thresholds"),
    out: Path = typer.Option(Path("runs/reliability_sweep"), help="output directory"),
) -> None:
    """The command's help text is SWEEP_HELP."""
    from rtnav.reliability.checkpoint import load_default_reliability, load_reliability
    from rtnav.reliability.guard import HeuristicReliability
    from rtnav.train_reliability.rows import read_rows
    from rtnav.train_reliability.sweep import parse_range, threshold_grid
    from rtnav.train_reliability.sweep_run import PARETO_PNG, SWEEP_TABLE, sweep_rows

    data = read_rows(rows)
    schema = data.schema
    if heuristic and checkpoint is not None:
        raise ValueError("pass either --checkpoint or --heuristic, not both")
    if heuristic:
        model = HeuristicReliability()
    elif checkpoint is not None:
        model = load_reliability(_checkpoint_dir(checkpoint), schema)
    else:
        model = load_default_reliability(schema)
    grid = threshold_grid(parse_range(pose), parse_range(bearing), parse_range(distance))
    summary = sweep_rows(data, model, grid, out)
    typer.echo(
        f"{summary['triples']} triples over {summary['rows']} decisions ({summary['model']}); "
        f"Pareto front {summary['pareto']} triples"
    )
    for label, m in summary["marked"].items():
        wrong = m["wrong_override_rate"]
        typer.echo(
            f"  {label} {m['thresholds']}: authorised {m['authorised']:.3f}, wrong override "
            f"{'-' if wrong is None else f'{wrong:.3f}'}"
        )
    typer.echo(f"wrote {out / SWEEP_TABLE}, {out / PARETO_PNG}")
