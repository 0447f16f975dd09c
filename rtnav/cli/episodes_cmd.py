"""`rtnav episodes ...`: make, inspect and convert VLN-CE R2R episode files."""

from __future__ import annotations

from pathlib import Path

import typer

from rtnav.cli.errors import user_errors

app = typer.Typer(
    help="Episode files (VLN-CE R2R format, .json or .json.gz).", no_args_is_help=True
)

CONVENTION_HELP = (
    "coordinate convention of the file: 'habitat' (y-up, -z forward, as VLN-CE) or 'rtnav' "
    "(z-up, x east, y north)"
)


@app.command("make")
@user_errors
def make(
    out: Path = typer.Argument(..., help="file to write (.json or .json.gz)"),
    family: str = typer.Option("office", help="scene family"),
    count: int = typer.Option(16, help="number of one-way episodes"),
    seed: int = typer.Option(0, help="episode seed (the same pool `rtnav eval` draws)"),
    convention: str = typer.Option("habitat", help=CONVENTION_HELP),
    with_reverse: bool = typer.Option(True, help="also write each episode's reverse episode"),
) -> None:
    """Write the procedural episodes of a family as a VLN-CE file (written atomically)."""
    from rtnav.envs.vlnce import write_vlnce
    from rtnav.evaluation.episode_pool import episode_pool

    episodes, scenes = episode_pool(family, count, seed)
    if with_reverse:
        episodes = [x for e in episodes for x in (e, e.reverse(scenes[e.scene_seed]))]
    write_vlnce(out, episodes, convention=convention)
    typer.echo(f"wrote {len(episodes)} episodes to {out}")


@app.command("check")
@user_errors
def check(
    path: Path = typer.Argument(..., help="VLN-CE episode file"),
    convention: str = typer.Option("habitat", help=CONVENTION_HELP),
) -> None:
    """Read a VLN-CE file and summarise it; a malformed episode is named with its field."""
    import numpy as np

    from rtnav.envs.vlnce import read_vlnce

    episodes = read_vlnce(path, convention=convention)
    lengths = np.array([e.geodesic_distance for e in episodes])
    families = sorted({e.family for e in episodes})
    typer.echo(
        f"{len(episodes)} episodes, families {', '.join(families) or '-'}, reference paths "
        f"{lengths.min():.1f}-{lengths.max():.1f} m (mean {lengths.mean():.1f})"
        if len(episodes)
        else "0 episodes"
    )
