"""`rtnav ablations BASE ABLATION...`: compare a reproduction study with studies of the same
episodes that each changed one thing (rtnav.reproduce.ablations); nothing is rerun."""

from __future__ import annotations

from pathlib import Path

import typer

from rtnav.cli.errors import user_errors


@user_errors
def ablations_command(
    base: Path = typer.Argument(
        ..., help="the base study's folder (rtnav reproduce --out) or an rtnav eval run"
    ),
    studies: list[Path] = typer.Argument(
        ...,
        help="studies of the base's episodes (rtnav reproduce --cohort-from BASE's cohort), "
        "or eval runs of the same episodes",
    ),
    out: Path = typer.Option(
        None,
        help="where ABLATIONS.md, ablations.html and ablations.json go (default: "
        "reports/ablations beside BASE)",
    ),  # fmt: skip
    gap: str = typer.Option(
        "online,geometry_only",
        help="the two rows whose gap is shown per world and family ('' for none)",
    ),
) -> None:
    """Each shared configuration's Return SR under the base and under each ablation (paired
    exact McNemar, bootstrap CI), and the gap between two rows per world and scene family."""
    from rtnav.reproduce import ablations

    pair = tuple(n.strip() for n in gap.split(",") if n.strip())
    if pair and (len(pair) != 2 or pair[0] == pair[1]):
        raise ValueError(f"--gap needs two configurations, comma-separated, got {gap!r}")
    record = ablations.compare(base, list(studies), gap=pair or None)
    written = ablations.write(record, out or Path(base).parent / "ablations")
    typer.echo(f"ablations: {written['md']}")
