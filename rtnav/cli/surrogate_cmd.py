"""`rtnav surrogate ...`: the behavioural surrogate VLA's parameters."""

from __future__ import annotations

import shlex
from pathlib import Path

import typer

from rtnav.cli.errors import user_errors

app = typer.Typer(
    help="The behavioural surrogate VLA (a stand-in for NaVILA, not a VLM).",
    no_args_is_help=True,
)


def report_path(out: Path) -> Path:
    """Where the calibration report goes: beside the parameter file, `<stem>.report.json`."""
    return out.with_name(out.stem + ".report.json")


CALIBRATE_HELP = """Fit the surrogate's error scale, route-difficulty spread and Return
difficulty to the paper's language-only figures only: Outbound 0.85-0.95 on the selected
cohort, Return | Outbound 0.22, standalone one-way 0.40 on the reverse routes. Every other
configuration's result is then a prediction.

Each evaluation runs the batched runner (kinematic body, language-only configuration) on the
cohort's round trips, and on the reverse routes as one-way legs from their own start with the
Return leg's time budget. The cohort is the easiest --episodes routes (lowest surrogate
difficulty factor) of --episodes x --candidate-ratio candidates, as the paper selected its
cohort for Outbound reliability; the reverse routes are not selected. The search starts
from the hand-chosen error mix scaled into a box found by a pilot exploration (seed 0) and
refines it in rounds of coordinate passes.

Writes the best parameters (marked calibrated, with provenance) to --out and every
evaluation's parameters and rates to <out stem>.report.json beside it."""


def _paragraphs(text: str) -> str:
    return "\n\n".join(" ".join(p.split()) for p in text.split("\n\n"))


@app.command("calibrate", help=_paragraphs(CALIBRATE_HELP))
@user_errors
def calibrate_command(
    episodes: int = typer.Option(
        16, help="cohort size: routes whose round trips are run (plus their reverse routes)"
    ),
    family: str = typer.Option("office", help="scene family of the episode pool"),
    budget: int = typer.Option(10, help="closed-loop evaluations the search may spend"),
    seed: int = typer.Option(
        1, help="episode pool and runner seed (rtnav eval's default pool is seed 0)"
    ),
    candidate_ratio: float = typer.Option(
        264 / 50,
        help="candidate routes drawn per cohort route (the paper selected 50 of 264)",
        show_default="5.28",
    ),
    out: Path = typer.Option(
        None,
        help="parameter file to write",
        show_default="the package's surrogate_params.json",
    ),
) -> None:
    """Calibrate the surrogate; the command's help text is CALIBRATE_HELP."""
    from rtnav.evaluation.results import write_json
    from rtnav.policies.surrogate_params import DEFAULT_PARAMS_PATH
    from rtnav.reproduce.surrogate_calibration import CalibrationConfig, calibrate, provenance

    config = CalibrationConfig(
        family=family, episodes=episodes, seed=seed, budget=budget, candidate_ratio=candidate_ratio
    )
    out = Path(out) if out is not None else DEFAULT_PARAMS_PATH
    if not out.parent.is_dir():
        raise ValueError(f"output directory {str(out.parent)!r} does not exist")
    typer.echo(
        f"calibrating the behavioural surrogate (not a VLM): {episodes} {family} routes, "
        f"budget {budget} evaluations, seed {seed}",
        err=True,
    )
    best, report = calibrate(config, progress=lambda msg: typer.echo(msg, err=True))
    command = (
        f"rtnav surrogate calibrate --episodes {episodes} --family {shlex.quote(family)} "
        f"--budget {budget} --seed {seed} --candidate-ratio {candidate_ratio:g}"
        + ("" if out == DEFAULT_PARAMS_PATH else f" --out {shlex.quote(str(out))}")
    )
    best.save(out, calibrated=True, provenance=provenance(report, command))
    rep = report_path(out)
    write_json(rep, report)
    b = report["best"]["measured"]
    typer.echo(f"wrote {out} and {rep}")
    for name, target in report["targets"].items():
        typer.echo(f"  {name}: {b[name]:.3f} (target {target})")
