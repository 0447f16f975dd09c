"""`rtnav serve-policy`: an rtnav policy as a vla-evaluation-harness model server."""

from __future__ import annotations

import logging

import typer

from rtnav.cli.errors import fail, user_errors

POLICIES = ("surrogate", "oracle_expert")


@user_errors
def serve_policy_command(
    policy: str = typer.Option("surrogate", help="surrogate (behavioural VLA) or oracle_expert"),
    host: str = typer.Option("127.0.0.1", help="bind address (0.0.0.0: every interface)"),
    port: int = typer.Option(8000, help="TCP port"),
    seed: int = typer.Option(0, help="randomness for clients that send no decision key"),
    max_batch: int = typer.Option(32, help="concurrent sessions decided in one policy call"),
    verbose: bool = typer.Option(False, help="log every connection and episode"),
) -> None:
    """Serve an rtnav policy over vla-evaluation-harness's model-server protocol (WebSocket
    + msgpack) at ws://HOST:PORT, until interrupted. Each session is one rtnav row; the server
    asks clients for the privileged Observation row. Drive it with RemotePolicy(protocol=
    "vla-eval") or any client of that protocol. Needs the `remote` extra."""
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r} (known: {', '.join(POLICIES)})")
    if not 0 <= port < 65536:
        raise ValueError(f"port must be in 0..65535, got {port}")
    if max_batch < 1:
        raise ValueError(f"--max-batch must be >= 1, got {max_batch}")
    try:
        from rtnav.policies.remote.serve import serve_policy
    except ImportError as err:
        fail(str(err))
    from rtnav.build import make_policy

    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    typer.echo(f"serving {policy} on ws://{host}:{port} (Ctrl-C stops)")
    try:
        serve_policy(make_policy(policy), host=host, port=port, seed=seed, max_batch_size=max_batch)
    except KeyboardInterrupt:
        pass
    except OSError as err:  # port taken, address not ours
        fail(f"cannot serve on {host}:{port}: {err}")
