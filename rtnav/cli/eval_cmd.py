"""`rtnav eval`: batched round-trip evaluation of several configurations side by side."""

from __future__ import annotations

from pathlib import Path

import typer

from rtnav.cli.errors import user_errors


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
        help="selected: the paper-style cohort, the easiest routes of 264/50 x as many "
        "candidates (what the surrogate was calibrated on); all: the unselected pool "
        "[default: selected]",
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
        help="continue the run in --out: keep the saved clean batches, rerun the rest (batches "
        "with infrastructure failures included)",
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
    reliability model that ran, and mark the values that were fitted, not predicted."""

    from tqdm import tqdm

    from rtnav import build
    from rtnav import settings as settings_mod
    from rtnav.build import frame_provider, make_policy, remote_config
    from rtnav.evaluation.cohort import selected_pool
    from rtnav.evaluation.configurations import resolve
    from rtnav.evaluation.episode_pool import episode_pool, episodes_from_file
    from rtnav.evaluation.results import RunDir, write_json
    from rtnav.evaluation.runner import run
    from rtnav.evaluation.table1 import arbiter_table, format_table, summary, table_one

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
    if s.policy == "remote":
        remote_config(s)  # bad endpoints fail here, before the episode pool is built
    # The body and the reliability model are built before the pool, so a missing Go2 policy or
    # reliability checkpoint fails at once; neither ever falls back to a stand-in.
    body_obj = build.make_body(s)
    reliability_obj = build.reliability_model(s)
    if episodes_file is not None:  # validated before anything is written
        pool, scenes = episodes_from_file(episodes_file, s.family, convention)
    elif s.cohort == "selected":
        pool, scenes = selected_pool(s.family, s.episodes, s.seed)
    else:
        pool, scenes = episode_pool(s.family, s.episodes, s.seed)
    resolved = s.to_dict()
    if episodes_file is not None:
        resolved["episodes_file"] = {"path": str(episodes_file), "convention": convention}
    typer.echo(
        f"{len(pool)} episodes x {len(chosen)} configurations, policy {s.policy}"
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
        run_dir = eval_on_ray(
            s, resolved, pool, scenes, out, resume, address=ray_address, devices=devices,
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
            run_dir = RunDir(out, resolved, resume)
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
    rows = table_one(run_dir.episode_table(), [c.name for c in chosen])
    table = format_table(rows, ran)
    (out / "table1.md").write_text(table + "\n")
    write_json(out / "summary.json", summary(rows, ran))
    typer.echo(table)
    failures = run_dir.infrastructure_failures()
    if failures:
        typer.echo(
            f"{failures} episode x configuration rows ended as infrastructure failures (no "
            "policy server answered); they are left out above. Rerun with --resume.",
            err=True,
        )
    arbitrating = [c.name for c in chosen if c.arbiter]
    if arbitrating:
        steps = run_dir.step_table()
        table2 = arbiter_table(steps, arbitrating)
        (out / "table2.txt").write_text(table2 + "\n")
        typer.echo("\nArbiter outcomes over Return decisions (Table II):\n" + table2)
