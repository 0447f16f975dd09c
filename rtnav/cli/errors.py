"""One-line user errors: exit code 2, no traceback."""

from __future__ import annotations

import sys
from collections.abc import Callable
from functools import wraps
from typing import TypeVar

F = TypeVar("F", bound=Callable)

USAGE_EXIT = 2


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
