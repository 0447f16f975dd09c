"""`rtnav eval`: batched round-trip evaluation of several configurations side by side."""

from __future__ import annotations

import inspect
import math
from pathlib import Path

import typer

from rtnav.cli.errors import EXIT_INCOMPLETE, exit_codes_help, fail, user_errors


@user_errors
def eval_command(
    configs: str = typer.Option(
        None,
        "--configs",
        help="comma-separated configurations (default: the paper's six; also: no_gate, "
        "online_belief); NAME@p/b/d sets the guard thresholds, NAME:key=value[:key=value] "
        "overrides fields (e.g. full_oracle:stuck_recovery=on)",
    ),
    episodes: int = typer.Option(None, help="number of Outbound episodes [default: 16]"),
    family: str = typer.Option(None, help="scene family [default: office]"),
    seed: int = typer.Option(None, help="episode and run seed [default: 0]"),
    policy: str = typer.Option(
        None,
        help="surrogate (behavioural surrogate VLA, the default), oracle_expert, or remote "
        "(external VLA servers: --servers)",
    ),
    servers: str = typer.Option(
        None,
        help="remote policy: comma-separated endpoints, host:port (navila) or ws://host:port "
        "(vla-eval); rows are served concurrently by the pool",
    ),
    protocol: str = typer.Option(
        None, help="remote policy: navila (NaVILA-Bench framing) or vla-eval [default: navila]"
    ),
    rgb: bool = typer.Option(
        None,
        "--rgb/--no-rgb",
        help="remote policy: render 512x512 egocentric frames for the servers [default: rgb]",
    ),
    reliability: str = typer.Option(
        None,
        help="reliability model of the online rows: default (the bundled trained model; an "
        "error when there is none), heuristic (the hand-written stand-in) or a checkpoint "
        "directory [default: default]",
    ),
    body: str = typer.Option(
        None,
        help="kinematic (the fast stand-in) or go2 (the MJX Go2 under its trained locomotion "
        'policy, an error without one; [go2] settings: controller = "gait" names the '
        "hand-built trot controller) [default: kinematic]",
    ),
    cohort: str = typer.Option(
        None,
        help="selected: the paper-style cohort, the episodes of 264/50 x as many candidates "
        "whose pilot Outbounds, walked by the policy under test, succeeded most (recorded in "
        "cohort.json); route_factor: the former rule the surrogate was fitted on (its private "
        "route difficulty); all: the unselected pool [default: selected]",
    ),
    batch_episodes: int = typer.Option(
        None, help="episodes per batch; each finished batch is saved [default: 16]"
    ),
    episodes_file: Path = typer.Option(
        None, help="VLN-CE episode file to evaluate instead of the procedural pool"
    ),
    convention: str = typer.Option("habitat", help="coordinate convention of --episodes-file"),
    config: Path = typer.Option(None, help="TOML file of settings (see rtnav.settings)"),
    out: Path = typer.Option(Path("runs/eval"), help="run directory"),
    resume: bool = typer.Option(
        False,
        help="continue the run in --out (the same settings, else an error naming each one that "
        "differs): keep the saved batches whose files match their checksums, rerun the rest "
        "(missing or damaged files, infrastructure failures), saying which and why",
    ),
    overwrite: bool = typer.Option(
        False,
        "--overwrite",
        help="replace the run in --out (removed once the new settings validate; a folder "
        "holding anything but a run is refused)",
    ),
    devices: int = typer.Option(
        None,
        help="local devices each batch's rows are split over (JAX sharding; default: all); "
        "with --ray: devices (GPUs) per Ray task",
    ),
    ray_address: str = typer.Option(
        None,
        "--ray",
        help="run the batches as Ray tasks: auto (the cluster `ray start` runs here), local (a "
        "Ray instance for this run only) or a cluster address; --out must be on a file system "
        "every node sees; needs the [distributed] extra",
    ),
    shard_batches: int = typer.Option(
        1, help="with --ray: batches per Ray task (one process start and one retry unit)"
    ),
    node_servers: str = typer.Option(
        None,
        help="with --ray and --policy remote: each node's own servers, "
        "NODE=host:port+host:port;... (NODE: Ray node id, IP address, host name or *)",
    ),
) -> None:
    """Run Outbound once per episode, then every configuration's Return from the same
    Outbound end state; print the paper's Table I and write episode and decision tables.
    config.json, summary.json and Table I name the policy, body (and its controller) and
    reliability model that ran, and mark the values that were fitted, not predicted. An
    existing --out needs --resume (continue it) or --overwrite (replace it); `rtnav report`
    re-renders a run's tables and figures."""

    from tqdm import tqdm

    from rtnav import build
    from rtnav import settings as settings_mod
    from rtnav.build import frame_provider, make_policy, remote_config
    from rtnav.evaluation.cohort import pilot_pool, selected_pool
    from rtnav.evaluation.configurations import resolve
    from rtnav.evaluation.episode_pool import episode_pool, episodes_from_file
    from rtnav.evaluation.runner import run

    overrides = {
        "family": family, "episodes": episodes, "seed": seed, "policy": policy, "cohort": cohort,
        "reliability": reliability, "body": body,
    }  # fmt: skip
    remote = {"protocol": protocol, "rgb": rgb}
    if servers is not None:
        remote["servers"] = tuple(x.strip() for x in servers.split(",") if x.strip())
    remote = {k: v for k, v in remote.items() if v is not None}
    if remote:
        overrides["remote"] = remote
    if configs is not None:
        overrides["configurations"] = tuple(c.strip() for c in configs.split(",") if c.strip())
    s = settings_mod.load(config, overrides)
    if batch_episodes is not None:
        from dataclasses import replace

        s = replace(s, runner=replace(s.runner, batch_episodes=batch_episodes))
    chosen = resolve(list(s.configurations))
    if episodes_file is None:  # the pilot cohort builds the pool after the run directory opens
        from rtnav.envs.scenes.generate import FAMILIES

        if s.family not in FAMILIES:
            raise ValueError(
                f"unknown scene family {s.family!r}; choose from {', '.join(FAMILIES)}"
            )
    check_out(out, resume, overwrite)  # before anything is built: a wrong --out fails at once
    if s.policy == "remote":
        remote_config(s)  # bad endpoints fail here, before the episode pool is built
    # The body and the reliability model are built before the pool, so a missing Go2 policy or
    # reliability checkpoint fails at once; neither ever falls back to a stand-in.
    body_obj = build.make_body(s)
    reliability_obj = build.reliability_model(s)
    pool = scenes = None  # the "selected" cohort is piloted once the run directory is open
    if episodes_file is not None:  # validated before anything is written
        pool, scenes = episodes_from_file(episodes_file, s.family, convention)
    elif s.cohort == "route_factor":
        pool, scenes = selected_pool(s.family, s.episodes, s.seed)
    elif s.cohort == "all":
        pool, scenes = episode_pool(s.family, s.episodes, s.seed)
    resolved = s.to_dict()
    if episodes_file is not None:
        resolved["episodes_file"] = {"path": str(episodes_file), "convention": convention}
    n_episodes = s.episodes if pool is None else len(pool)
    n_batches = math.ceil(n_episodes / s.runner.batch_episodes)

    def piloted(engine, run_dir):
        """The pilot cohort (cohort.json; reused on --resume), with a progress bar."""
        if pool is not None:
            return pool, scenes
        bar = tqdm(unit="chunk", desc="cohort pilot")
        try:
            return pilot_pool(
                engine, s.family, s.episodes, s.seed, s.cohort_pilots, run_dir.root, bar.update
            )
        finally:
            bar.close()

    typer.echo(
        f"{n_episodes} episodes x {len(chosen)} configurations, policy {s.policy}"
        f"{' (behavioural surrogate, not a VLM)' if s.policy == 'surrogate' else ''}, "
        f"results in {out}",
        err=True,
    )
    if ray_address is not None:  # every Ray task builds its own engine and policy
        from rtnav.distributed.driver import eval_on_ray

        if s.policy == "remote":
            from rtnav.policies.remote.remote_policy import describe

            described = {"name": f"remote-{s.remote.protocol}", "fitted": None}
            described["description"] = describe(remote_config(s))
        else:
            described = build.describe_policy(make_policy(s.policy, s))
        ran = build.stand_ins(s, described, body_obj, reliability_obj)
        resolved["reliability_model"] = reliability_obj.name
        resolved["stand_ins"] = ran
        # Opened here for the settings check and the resume report; the driver reopens it.
        run_dir = open_run(out, resolved, resume, overwrite, n_batches)
        if pool is None:  # the pilot runs here, on a local engine of the same policy and body
            pilot_engine = build.make_engine(
                s, make_policy(s.policy, s), body=body_obj, reliability=reliability_obj
            )
            pool, scenes = piloted(pilot_engine, run_dir)
        run_dir = eval_on_ray(
            s, resolved, pool, scenes, out, True, address=ray_address, devices=devices,
            batches_per_shard=shard_batches, node_servers=node_servers,
        )  # fmt: skip
    else:
        from rtnav.evaluation.sharding import RowPlacement

        policy_obj = make_policy(s.policy, s)
        frames = frame_provider(policy_obj)
        try:
            engine = build.make_engine(s, policy_obj, body=body_obj, reliability=reliability_obj)
            engine.frames = frames
            engine.placement = RowPlacement.local(devices)
            ran = build.stand_ins(
                s, build.describe_policy(policy_obj), engine.body, engine.reliability
            )
            resolved["reliability_model"] = engine.reliability.name
            resolved["stand_ins"] = ran
            run_dir = open_run(out, resolved, resume, overwrite, n_batches)
            pool, scenes = piloted(engine, run_dir)
            run(
                engine,
                pool,
                scenes,
                chosen,
                run_dir,
                progress_factory=lambda total: tqdm(total=total, unit="chunk", desc="eval"),
            )
        finally:
            for closing in (policy_obj, frames):
                if hasattr(closing, "close"):
                    closing.close()
    from rtnav.cli.report_cmd import incomplete_note, write_tables

    table, table2 = write_tables(run_dir, [c.to_dict() for c in chosen], ran)
    typer.echo(table)
    if table2 is not None:
        typer.echo("\nArbiter outcomes over Return decisions (Table II):\n" + table2)
    incomplete = incomplete_note(run_dir, n_batches)
    if incomplete:
        typer.echo(incomplete, err=True)
        raise typer.Exit(EXIT_INCOMPLETE)


HELP = inspect.cleandoc(eval_command.__doc__) + "\n\n" + exit_codes_help()
"""`rtnav eval --help`: the docstring and the exit codes."""


def check_out(out: Path, resume: bool, overwrite: bool) -> None:
    """The one-line exit-2 errors of --out, --resume and --overwrite that need nothing built:
    an existing run without either flag, both flags, a folder that is no run."""
    from rtnav.evaluation.results import foreign_entries, is_run_dir, remove_run

    if resume and overwrite:
        fail("--resume continues the run in --out and --overwrite replaces it: pass one")
    if is_run_dir(out):
        if not (resume or overwrite):
            fail(
                f"{out} already holds a run: pass --resume to continue it or --overwrite to "
                "replace it"
            )
        if overwrite:
            try:
                remove_run(out, dry_run=True)
            except ValueError as err:
                fail(str(err))
    elif out.exists() and (not out.is_dir() or foreign_entries(out)):
        fail(f"{out} exists and is not an rtnav run directory; choose another --out")


def open_run(out: Path, resolved: dict, resume: bool, overwrite: bool, n_batches: int):
    """The run directory of this run: the earlier run removed first with --overwrite, kept
    and verified with --resume (which batches are kept and which run, and why, on stderr)."""
    from rtnav.cli.report_cmd import ranges
    from rtnav.evaluation.results import RunDir, is_run_dir, remove_run

    if overwrite and is_run_dir(out):
        remove_run(out)
        typer.echo(f"removed the earlier run in {out} (--overwrite)", err=True)
    elif resume and not is_run_dir(out):
        typer.echo(f"nothing to resume in {out}: starting a new run", err=True)
        resume = False
    run_dir = RunDir(out, resolved, resume)
    if resume:
        kept, todo = run_dir.resume_plan(n_batches)
        if kept:
            typer.echo(
                f"resume: keeping {len(kept)} batch(es) whose files are intact: {ranges(kept)}",
                err=True,
            )
        unsaved = [i for i, why in todo.items() if why == "not saved"]
        for i, why in todo.items():
            if why != "not saved":
                typer.echo(f"resume: rerunning batch {i}: {why}", err=True)
        if unsaved:
            typer.echo(
                f"resume: running {len(unsaved)} batch(es) not saved yet: {ranges(unsaved)}",
                err=True,
            )
        if not todo:
            typer.echo("resume: every batch is saved and intact; nothing to run", err=True)
    return run_dir
