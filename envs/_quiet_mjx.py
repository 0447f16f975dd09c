"""Import MJX without its notice about the optional MuJoCo Warp backend.

mujoco.mjx prints "Failed to import warp" (twice) to stdout whenever warp-lang is not
installed, although the JAX implementation this project uses needs no Warp. Where Warp is not
installed, MJX is imported here once with stdout captured; anything else it prints is passed
on. Where Warp is installed, nothing is captured.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import sys

_NOTICE = ("Failed to import warp", "Failed to import mujoco_warp")


def import_mjx_quietly() -> None:
    if "mujoco.mjx" in sys.modules or importlib.util.find_spec("warp") is not None:
        return
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        import mujoco.mjx  # noqa: F401
    for line in captured.getvalue().splitlines():
        if not line.startswith(_NOTICE):
            print(line)
