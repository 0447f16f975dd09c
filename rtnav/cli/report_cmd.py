"""`rtnav report RUN`: a run's Table I, arbiter table and figures re-rendered from its files
alone (nothing is rerun). `rtnav eval` writes its tables through the same functions, so a
report of a finished run reproduces them byte for byte."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import typer

from rtnav.cli.errors import EXIT_INCOMPLETE, user_errors

FIGURES = "figures"


def run_configurations(config: dict) -> list[dict]:
    """The run's configurations as field dicts, in the run's order (config.json of `rtnav
    eval` names them; a study's runs hold their fields)."""
    from rtnav.evaluation.configurations import resolve

    items = config.get("configurations")
    if not items:
        raise ValueError("the run's config.json names no configurations")
    named = [c for c in items if isinstance(c, str)]
    fields = {c.name: c.to_dict() for c in resolve(named)} if named else {}
    return [fields[c] if isinstance(c, str) else c for c in items]


def write_tables(run_dir, configs: list[dict], stand_ins: dict | None) -> tuple[str, str | None]:
    """table1.md and summary.json of the run's saved batches, and table2.txt (the arbiter
    outcomes) when a configuration arbitrates, into the run directory. Returns (Table I, the
    arbiter table or None)."""
    from rtnav.evaluation.results import write_json
    from rtnav.evaluation.table1 import arbiter_table, format_table, summary, table_one

    rows = table_one(run_dir.episode_table(), [c["name"] for c in configs])
    table = format_table(rows, stand_ins)
    (run_dir.root / "table1.md").write_text(table + "\n")
    write_json(run_dir.root / "summary.json", summary(rows, stand_ins or {}))
    arbitrating = [c["name"] for c in configs if c.get("arbiter")]
    if not arbitrating:
        return table, None
    table2 = arbiter_table(run_dir.step_table(), arbitrating)
    (run_dir.root / "table2.txt").write_text(table2 + "\n")
    return table, table2


def expected_batches(config: dict) -> int | None:
    """Batches of the run config.json describes: its procedural episodes (`rtnav eval`) or its
    episode list (a study's runs) over the batch size; None when config.json cannot say (an
    episode file's count is not recorded)."""
    if "episodes_file" in config:
        return None
    runner = (config.get("settings") or config).get("runner", {})
    size, episodes = runner.get("batch_episodes"), config.get("episodes")
    count = len(episodes) if isinstance(episodes, list) else episodes
    if not isinstance(count, int) or not isinstance(size, int) or size < 1:
        return None
    return math.ceil(count / size)


def _scene_seed(scene_id: str) -> int | None:
    """The seed of a procedural scene id (rtnav.envs.episodes.scene_id_of), else None."""
    parts = str(scene_id).split("/")
    if len(parts) == 3 and parts[0] == "rtnav" and parts[2].isdigit():
        return int(parts[2])
    return None


def _sweep_rows(configs: list[dict]) -> list[tuple[str, tuple | None]]:
    """The guard settings of the run's rows for the sweep figure: no_gate (no guard), online
    at its thresholds and every thresholded copy (NAME@p/b/d), loosest first; [] when fewer
    than two."""
    rows: list[tuple[str, tuple | None]] = []
    for c in configs:
        base = c["name"].split(":")[0].split("@")[0]
        if c["name"] == "no_gate":
            rows.append((c["name"], None))
        elif base == "online" and ":" not in c["name"]:
            rows.append((c["name"], (c["r_pose"], c["r_bearing"], c["r_distance"])))
    if len(rows) < 2:
        return []
    return sorted(rows, key=lambda r: -1.0 if r[1] is None else sum(r[1]))


def draw_figures(run_dir, configs: list[dict], folder: Path) -> tuple[dict, dict]:
    """The study's figures of this run (rtnav.reproduce.figures.draw_all: arrival vs success,
    failure distances, trajectories, reliability diagrams, the guard sweep) into folder, with
    the study's bootstrap and trajectory pair (the run's first two rows when it lacks one of
    them). Returns ({figure: path}, {figure: why not})."""
    from rtnav.evaluation.configurations import ESTIMATE_NONE, ESTIMATE_ONLINE
    from rtnav.reproduce import bootstrap, decision_tables, figures, tables
    from rtnav.reproduce.analysis import jsonable
    from rtnav.reproduce.study_plan import StudyConfig

    study = StudyConfig()
    eps, steps = run_dir.episode_table(), run_dir.step_table()
    names = [c["name"] for c in configs]
    o = tables.outcomes(eps, names)
    if not len(o.ids):
        return {}, {"all": "the run has no episode rows"}
    seed = int(run_dir.config.get("seed", study.seed))
    w = bootstrap.weights(len(o.ids), study.bootstrap, seed)
    info = {}
    n = len(eps["episode_id"])  # tables without scene columns have no floor plan to draw
    families, scenes = eps.get("family", [None] * n), eps.get("scene_id", [""] * n)
    for eid, family, scene in zip(eps["episode_id"], families, scenes, strict=True):
        info[int(eid)] = {
            "episode_id": int(eid),
            "family": str(family),
            "scene_seed": _scene_seed(scene),
        }
    procedural = all(e["scene_seed"] is not None for e in info.values())
    pair = tuple(study.trajectory_pair)
    if not set(pair) <= set(o.names) and len(o.names) >= 2:  # the run's first two rows instead
        pair = tuple(o.names[:2])
    sweep_rows = _sweep_rows([c for c in configs if c["name"] in o.names])
    sweep = []
    if sweep_rows:
        o_sweep = tables.outcomes(eps, [r[0] for r in sweep_rows])
        t1 = {r["configuration"]: r for r in tables.table_one(o_sweep, {}, w)}
        sweep = decision_tables.sweep(steps, sweep_rows, t1)
    by = {c["name"]: c for c in configs}
    result = {
        "table_one": tables.table_one(o, study.compare_with, w),
        "failures": tables.failures(o),
        "trajectories": decision_tables.trajectory_picks(steps, o, pair) if procedural else [],
        "reliability": decision_tables.reliability(
            steps, [n for n in o.names if by[n]["estimate"] == ESTIMATE_ONLINE]
        ),
        "sweep": sweep,
        "memory_configurations": [n for n in o.names if by[n]["estimate"] != ESTIMATE_NONE],
    }
    body = str(run_dir.config.get("body", "run"))
    drawn, skipped = figures.draw_all(
        jsonable(result), SimpleNamespace(steps=steps), {"cohort": list(info.values())},
        {"trajectory_pair": pair}, folder, body,
    )  # fmt: skip
    if not procedural and "trajectories" in skipped:
        skipped["trajectories"] = "the run's scenes are not procedural (no floor plan to draw)"
    return drawn, skipped


def _damaged(run_dir) -> None:
    """A one-line ValueError when a saved batch's files are missing or damaged."""
    bad = {i: why for i, why in sorted(run_dir.checks().items()) if why}
    if bad:
        first, why = next(iter(bad.items()))
        more = f" (and {len(bad) - 1} more batch(es))" if len(bad) > 1 else ""
        raise ValueError(
            f"{run_dir.root}: batch {first} is damaged: {why}{more}; `rtnav eval --resume` "
            "with the run's settings reruns it"
        )


@user_errors
def report_command(
    run: Path = typer.Argument(..., help="run directory (rtnav eval --out) or study directory"),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="draw the figures"),
) -> None:
    """Re-render a run's Table I (table1.md, summary.json), arbiter table (table2.txt) and
    figures (figures/*.png) from its saved batches, rerunning nothing; the batches' files are
    verified first (a damaged one is an error). A study directory (rtnav reproduce --out)
    gets its REPORT.md, report.html and figures re-rendered. Exit codes as rtnav eval's: 3
    when the run has infrastructure failures or unsaved batches (the tables leave them out)."""
    from rtnav.evaluation.results import RunDir, is_run_dir

    run = Path(run)
    if (run / "study.json").is_file() and not is_run_dir(run):
        from rtnav.reproduce.report import build_report

        for name, path in build_report(run).items():
            typer.echo(f"{name}: {path}")
        return
    run_dir = RunDir.open(run)
    _damaged(run_dir)
    if not run_dir.finished():
        raise ValueError(f"{run}: the run has no saved batch yet; nothing to report")
    configs = run_configurations(run_dir.config)
    table, table2 = write_tables(run_dir, configs, run_dir.config.get("stand_ins"))
    typer.echo(table)
    if table2 is not None:
        typer.echo("\nArbiter outcomes over Return decisions (Table II):\n" + table2)
    if figures:
        drawn, skipped = draw_figures(run_dir, configs, run / FIGURES)
        for name, path in drawn.items():
            typer.echo(f"figure {name}: {path}", err=True)
        for name, why in skipped.items():
            typer.echo(f"figure {name}: not drawn ({why})", err=True)
    incomplete = incomplete_note(run_dir, expected_batches(run_dir.config))
    if incomplete:
        typer.echo(incomplete, err=True)
        raise typer.Exit(EXIT_INCOMPLETE)


def incomplete_note(run_dir, n_batches: int | None) -> str | None:
    """What the run's tables leave out (infrastructure failures, batches not saved), in words
    with the fix; None when nothing."""
    parts = []
    failures = run_dir.infrastructure_failures()
    if failures:
        parts.append(
            f"{failures} episode x configuration row(s) ended as infrastructure failures (no "
            "policy server answered)"
        )
    if n_batches is not None:
        missing = sorted(set(range(n_batches)) - run_dir.finished())
        if missing:
            parts.append(
                f"{len(missing)} of {n_batches} batch(es) are not saved ({ranges(missing)})"
            )
    if not parts:
        return None
    return "; ".join(parts) + ": the tables leave them out; rerun with --resume"


def ranges(indices: list[int]) -> str:
    """[0, 1, 2, 5, 7, 8] -> '0-2, 5, 7-8'."""
    out, run = [], []
    for i in sorted(indices):
        if run and i == run[-1] + 1:
            run.append(i)
            continue
        if run:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
        run = [i]
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ", ".join(out)
