"""`rtnav reproduce`: the reproduction study, from cohorts to REPORT.md, in one command."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import typer

from rtnav.cli.errors import user_errors


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise ValueError(f"--sweep must be comma-separated numbers, got {text!r}") from None


def _names(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip())


@user_errors
def reproduce_command(
    out: Path = typer.Option(Path("reports/repro"), help="study directory"),
    small: bool = typer.Option(
        False, help="the CPU-size variant (one episode per family, one sweep point)"
    ),
    body: str = typer.Option("kinematic", help="bodies, comma-separated: kinematic, go2"),
    episodes: int = typer.Option(
        None, help="M-cohort episodes, split over the families (default 512; --small 4)"
    ),
    resume: bool = typer.Option(
        False, help="continue the study in --out (finished batches are kept), then report"
    ),
    policy: str = typer.Option(None, help="surrogate (default) or oracle_expert"),
    seed: int = typer.Option(None, help="cohort, run and bootstrap seed (default 0)"),
    batch_episodes: int = typer.Option(
        None, help="episodes per batch (default 128; --small: the whole cohort)"
    ),
    configs: str = typer.Option(
        None, help="Table I configurations, comma-separated (default: the study's nine)"
    ),
    families: str = typer.Option(None, help="scene families (default: all four)"),
    sweep: str = typer.Option(
        None, help="guard-threshold offsets of the sweep rows, comma-separated ('' for none)"
    ),
    config: Path = typer.Option(None, help="TOML file of run settings (see rtnav.settings)"),
    cohort: str = typer.Option(
        None,
        help="how the M-cohort is chosen: selected (default: a recorded pilot Outbound of "
        "the policy under test on the first body) or route_factor (the surrogate's private "
        "route difficulty, the former rule)",
    ),
    cohort_from: Path = typer.Option(
        None,
        help="evaluate the cohort of the study in this folder (its cohorts.json: the same "
        "episodes, for an ablation on them); the cohort settings must match",
    ),
) -> None:
    """Build the pilot pool and the M-cohort, run every configuration per body in one batched
    run (plus the standalone one-way runs), and write REPORT.md, report.html, tables.json and
    the figures to --out. Configurations this build lacks are reported as not available."""
    from tqdm import tqdm

    from rtnav.reproduce import run_and_report
    from rtnav.reproduce.bodies import parse_bodies
    from rtnav.reproduce.study_plan import StudyConfig
    from rtnav.reproduce.study_plan import small as small_variant

    study = small_variant() if small else StudyConfig()
    changes = {
        "episodes": episodes, "policy": policy, "seed": seed, "batch_episodes": batch_episodes,
        "configurations": None if configs is None else _names(configs),
        "families": None if families is None else _names(families),
        "sweep_offsets": None if sweep is None else _floats(sweep),
        "cohort": cohort,
    }  # fmt: skip
    study = replace(study, **{k: v for k, v in changes.items() if v is not None})
    if small and batch_episodes is None:
        study = replace(study, batch_episodes=study.cohort_size)
    bodies = parse_bodies(body)
    tic = time.perf_counter()
    typer.echo(
        f"reproduction study: {study.cohort_size} cohort episodes over "
        f"{', '.join(study.families)}, {study.pilot_size} pilot, policy {study.policy}, "
        f"bodies {', '.join(bodies)} -> {out}",
        err=True,
    )
    result = run_and_report(
        study,
        out,
        bodies,
        resume,
        config,
        progress_factory=lambda total: tqdm(total=total, unit="chunk", desc="reproduce"),
        log=lambda m: typer.echo(m, err=True),
        cohort_from=cohort_from,
    )
    for name, why in result["study"]["plan"]["unavailable"].items():
        typer.echo(f"configuration {name}: not available in this build ({why})", err=True)
    typer.echo(f"report: {result['written']['report_md']} ({time.perf_counter() - tic:.0f} s)")
