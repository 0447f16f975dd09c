"""`rtnav`: the command line. Each sub-command group lives in its own module."""

from __future__ import annotations

import typer

from rtnav.cli import (
    ablations_cmd,
    episodes_cmd,
    eval_cmd,
    list_cmd,
    locomotion_cmd,
    logs_cmd,
    reliability_cmd,
    report_cmd,
    reproduce_cmd,
    scene_cmd,
    serve_cmd,
    surrogate_cmd,
)

app = typer.Typer(
    name="rtnav",
    help="Batched round-trip vision-language navigation with reliability-aware route memory.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Help texts are plain: "[go2] settings" and "[default: ...]" are text, not rich markup.
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)
app.add_typer(scene_cmd.app, name="scene")
app.add_typer(episodes_cmd.app, name="episodes")
app.add_typer(surrogate_cmd.app, name="surrogate")
app.add_typer(logs_cmd.app, name="logs")
app.add_typer(reliability_cmd.app, name="reliability")
app.add_typer(locomotion_cmd.app, name="locomotion")
app.command("eval", help=eval_cmd.HELP)(eval_cmd.eval_command)
app.command("report")(report_cmd.report_command)
app.command("list")(list_cmd.list_command)
app.command("reproduce")(reproduce_cmd.reproduce_command)
app.command("ablations")(ablations_cmd.ablations_command)
app.command("serve-policy")(serve_cmd.serve_policy_command)


def _print_version(value: bool) -> None:
    if value:
        from rtnav import __version__

        typer.echo(f"rtnav {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="print the version"
    ),
) -> None:
    """Batched round-trip VLN: scenes, episodes, evaluation and reliability tools."""
    from rtnav.compile_cache import enable_compilation_cache

    enable_compilation_cache()


if __name__ == "__main__":
    app()
