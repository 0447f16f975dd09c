"""One-line user errors (exit code 2, no traceback) and the exit codes of the `rtnav` commands
that run or read evaluations."""

from __future__ import annotations

import sys
import textwrap
from collections.abc import Callable
from functools import wraps
from typing import TypeVar

F = TypeVar("F", bound=Callable)

EXIT_OK = 0
EXIT_CRASH = 1
USAGE_EXIT = 2
EXIT_INCOMPLETE = 3

EXIT_CODES: tuple[tuple[int, str], ...] = (
    (EXIT_OK, "finished: every batch saved, no row an infrastructure failure"),
    (
        EXIT_CRASH,
        "stopped by an unexpected error (with a traceback) or by Ctrl-C; the batches saved so "
        "far are kept and --resume continues",
    ),
    (
        USAGE_EXIT,
        "bad input (settings, flags, files, an existing --out): one line on stderr names it; "
        "a run that had not started has written nothing",
    ),
    (
        EXIT_INCOMPLETE,
        "finished incomplete: some rows ended as infrastructure failures (no policy server "
        "answered) or some batches failed; the tables and summary.json are written without "
        "them and --resume reruns them",
    ),
)
"""(code, meaning) of `rtnav eval` (and `rtnav report`); the README's table and the help text
are made from it."""


def exit_codes_help() -> str:
    """The exit-code paragraph of a command's --help (kept as written: one line per code)."""
    lines = ["\b", "Exit codes:"]
    for code, text in EXIT_CODES:
        lines += textwrap.wrap(text, 76, initial_indent=f"  {code}  ", subsequent_indent=" " * 5)
    return "\n".join(lines)


def fail(message: str) -> None:
    """Print `rtnav: error: message` to stderr and exit with code 2."""
    print(f"rtnav: error: {message}", file=sys.stderr)
    raise SystemExit(USAGE_EXIT)


def user_errors(fn: F) -> F:
    """Turn ValueError / FileNotFoundError raised by a command into a one-line exit-2 error."""

    @wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except (ValueError, FileNotFoundError) as err:
            fail(str(err).splitlines()[0] if str(err) else type(err).__name__)

    return wrapper  # type: ignore[return-value]
