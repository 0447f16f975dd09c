"""`rtnav logs ...`: real 2-D LiDAR logs (CARMEN format): inspect one, replay one as a route."""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from pathlib import Path

import typer

from rtnav.cli.errors import user_errors

app = typer.Typer(help="Real 2-D LiDAR logs (CARMEN .log / .log.gz).", no_args_is_help=True)

NO_RETURN_HELP = "no-return threshold: 'auto' (detect the marker), 'none' or a range in metres"
FOV = typer.Option(
    None, help="field of view of the readings, degrees (default: the log's convention)"
)
FIRST_BEAM = typer.Option(None, help="angle of reading 0, degrees (default: the log's)")
BEAM_STEP = typer.Option(None, help="angle between readings, degrees (default: the log's)")
INCLUSIVE = typer.Option(
    None,
    "--inclusive/--exclusive",
    help="the last reading at +fov/2, or one step short of it (default: the log's)",
    show_default=False,
)
LASER_OFFSET = typer.Option(
    None, help="laser's forward mounting offset, metres (default: PARAM robot_frontlaser_offset)"
)
LASER_MAX_RANGE = typer.Option(
    None, help="laser's maximum range, metres: readings at or above it are no returns "
    "(default: the log's)",
)  # fmt: skip


def _reader(
    fov: float | None,
    no_return: str,
    first_beam: float | None = None,
    beam_step: float | None = None,
    inclusive: bool | None = None,
    laser_offset: float | None = None,
    laser_max_range: float | None = None,
):
    from rtnav.envs.lidar_logs.carmen import ReaderConfig

    text = no_return.strip().lower()
    if text == "auto":
        value = "auto"
    elif text == "none":
        value = None
    else:
        try:
            value = float(text)
        except ValueError:
            msg = f"--no-return must be auto, none or a number, got {no_return!r}"
            raise ValueError(msg) from None
    return ReaderConfig(
        fov_deg=fov, first_beam_deg=first_beam, beam_step_deg=beam_step, inclusive=inclusive,
        laser_offset=laser_offset, laser_max_range=laser_max_range, no_return=value,
    )  # fmt: skip


@contextlib.contextmanager
def _reader_warnings() -> Iterator[None]:
    """Print the reader's warnings (a dropped partial last line) as one stderr line each."""
    from rtnav.envs.lidar_logs.carmen import CarmenPartialLineWarning

    with warnings.catch_warnings():
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if issubclass(category, CarmenPartialLineWarning):
                typer.echo(f"rtnav: warning: {message}", err=True)
            else:
                shown(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        warnings.simplefilter("always", CarmenPartialLineWarning)
        yield


def _num(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"  # None: undefined (e.g. AUROC of one class)


@app.command("info")
@user_errors
def info(
    log: Path = typer.Argument(..., help="CARMEN log (.log or .log.gz)"),
    fov: float = FOV,
    no_return: str = typer.Option("auto", help=NO_RETURN_HELP),
    first_beam: float = FIRST_BEAM,
    beam_step: float = BEAM_STEP,
    inclusive: bool = INCLUSIVE,
    laser_offset: float = LASER_OFFSET,
    laser_max_range: float = LASER_MAX_RANGE,
) -> None:
    """Summarise a log: scans, beams, no-return marker, clock, odometry, path length, and the
    laser convention (beam angles, mounting offset, maximum range, where each came from)."""
    from rtnav.envs.lidar_logs.carmen import read_carmen
    from rtnav.envs.lidar_logs.drift import odometry_is_truth
    from rtnav.envs.lidar_logs.revisits import path_length, timestamps_usable

    config = _reader(
        fov, no_return, first_beam, beam_step, inclusive, laser_offset, laser_max_range
    )
    with _reader_warnings():
        g = read_carmen(log, config)
    skipped = ", ".join(f"{k} {v}" for k, v in sorted(g.skipped.items())) or "none"
    typer.echo(
        f"{g.name}: {g.num_scans} scans x {g.num_beams} readings, {g.odom.pose.shape[0]} ODOM "
        f"records; no-return marker {g.no_return}; returns {100 * g.valid.mean():.1f}%; path "
        f"{path_length(g.pose)[-1]:.1f} m; timestamps "
        f"{'usable' if timestamps_usable(g.timestamp) else 'unusable (path clock)'}; odometry "
        f"{'= corrected pose' if odometry_is_truth(g) else 'recorded'}; skipped: {skipped}"
    )
    typer.echo(f"  laser: {g.scan_record} scans, {g.geometry.describe()}")


LOG_MODEL = "rtnav.reliability.checkpoint:load_log_reliability"


def _relocalisation(config, former, candidates, registration, submap, confidence):
    """The replay's relocalisation rule: the settings' ([log_relocalisation] of --config, else
    the defaults), or the former rule with --former, then each flag given."""
    from dataclasses import replace

    from rtnav.settings import load
    from rtnav.tracking.relocalisation import FORMER_RELOCALISATION

    if former and config is not None:
        raise ValueError("--former and --config both set the relocalisation rule: give one")
    rule = FORMER_RELOCALISATION if former else load(config).log_relocalisation
    changes = dict(candidates=candidates, registration=registration, confidence=confidence)
    rule = replace(rule, **{k: v for k, v in changes.items() if v is not None})
    if submap is not None:
        rule = replace(rule, submap=replace(rule.submap, neighbours=submap))
    return rule


@app.command("replay")
@user_errors
def replay(
    log: Path = typer.Argument(..., help="CARMEN log (.log or .log.gz) with corrected poses"),
    out: Path = typer.Option(Path("runs/logs"), help="directory for the summary, table, picture"),
    fov: float = FOV,
    no_return: str = typer.Option("auto", help=NO_RETURN_HELP),
    first_beam: float = FIRST_BEAM,
    beam_step: float = BEAM_STEP,
    inclusive: bool = INCLUSIVE,
    laser_offset: float = LASER_OFFSET,
    laser_max_range: float = LASER_MAX_RANGE,
    max_range: float = typer.Option(20.0, help="sensor window applied to the log, metres"),
    drift_scale: float = typer.Option(
        1.0, help="multiplier of the random-walk odometry drift (0: exact prior)"
    ),
    seed: int = typer.Option(0, help="seed of the random-walk drift"),
    window: str = typer.Option(
        "nearest",
        help="candidate rule: nearest (the --nearest closest anchors of any pass) or sequence "
        "(the prior's nearest anchor and its neighbours in recording order)",
    ),
    neighbours: int = typer.Option(1, help="sequence: candidate anchors each side of the nearest"),
    nearest: int = typer.Option(28, help="nearest: candidate anchors per revisit"),
    chunk: int = typer.Option(16, help="revisits per compiled registration call"),
    config: Path = typer.Option(
        None, help="settings TOML whose [log_relocalisation] table sets the relocalisation rule"
    ),
    former: bool = typer.Option(
        False,
        help="the former rule: the prior's window, anchors onto the scan, the tracker's "
        "confidence (--window / --nearest / --neighbours choose the window)",
    ),
    candidates: str = typer.Option(
        None,
        help="place (Scan Context search over every anchor + the prior's nearest) or "
        "prior (the --window rule alone); default: the settings'",
    ),
    registration: str = typer.Option(
        None,
        help="scan_to_map (the scan onto anchor submaps) or anchor_to_scan (the "
        "tracker's); default: the settings'",
    ),
    submap: int = typer.Option(
        None,
        help="anchor submaps: neighbours each side (0: the anchor alone); default: the settings'",
    ),
    confidence: str = typer.Option(
        None,
        help="agreement (candidates' agreement, basin margin, descriptor yaw and "
        "similarity) or tracker; default: the settings'",
    ),
    model: list[str] = typer.Option(
        None, help="reliability model to score, 'module:attribute[:argument]' (repeatable)"
    ),
    heuristic: bool = typer.Option(True, help="also score the heuristic stand-in reliability"),
    log_model: bool = typer.Option(
        True, help="also score the bundled simulated-log reliability model (where bundled)"
    ),
    progress: bool = typer.Option(True, help="show a progress bar"),
) -> None:
    """Replay a log as a route: anchors every 1.0 m, revisits (<= 1.0 m, >= 60 s later),
    batched ICP relocalisation from an odometry prior; print the per-direction results and
    write <out>/<log>_summary.json, _config.json, _revisits.parquet and <log>.png."""
    from dataclasses import replace

    from rtnav.envs.lidar_logs.drift import DriftConfig
    from rtnav.logs.outputs import load_model, replay_to_dir
    from rtnav.logs.replay import DEFAULT_REPLAY

    rule = _relocalisation(config, former, candidates, registration, submap, confidence)
    cfg = replace(
        DEFAULT_REPLAY,
        reader=_reader(
            fov, no_return, first_beam, beam_step, inclusive, laser_offset, laser_max_range
        ),
        max_range=max_range,
        drift=DriftConfig(scale=drift_scale, seed=seed), window=window, neighbours=neighbours,
        nearest=nearest, chunk=chunk, relocalisation=rule,
    )  # fmt: skip
    from rtnav.reliability.checkpoint import LOG_CHECKPOINT

    models = {"heuristic_standin": load_model("heuristic")} if heuristic else {}
    if log_model and LOG_CHECKPOINT.is_dir():
        models[LOG_MODEL] = load_model(LOG_MODEL)
    for spec in model or []:
        models[spec] = load_model(spec)
    with _reader_warnings():
        summary, result = replay_to_dir(log, out, cfg, models, progress=progress)
    typer.echo(
        f"{summary['log']}: {summary['anchors']} anchors, clock {summary['clock']}, odometry "
        f"{summary['odometry']}; {summary['seconds']['total']:.1f} s"
    )
    typer.echo(f"  laser: {result.laser.describe()}")
    for d, e in summary["directions"].items():
        if not e["revisits"]:
            typer.echo(f"  {d:8s} 0 revisits")
            continue
        c = e["confidence"]["raw"]
        typer.echo(
            f"  {d:8s} {e['revisits']:4d} revisits  success {100 * e['success_rate']:5.1f}%  "
            f"error p50 {e['error_t_m']['p50']:.3f} m / {e['error_r_deg']['p50']:.2f} deg  "
            f"confidence AUROC {_num(c['auroc'])} Brier {_num(c['brier'])} ECE {_num(c['ece'])}"
        )
    typer.echo(f"results in {out}")
