"""JAX's persistent compilation cache, on by default so a second run does not recompile.

The cache lives in the user's cache directory ($XDG_CACHE_HOME/rtnav/jax or ~/.cache/rtnav/jax).
Set RTNAV_JAX_CACHE to another directory to move it, or to "off" to disable it.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "RTNAV_JAX_CACHE"


def cache_dir() -> Path | None:
    """The directory the cache uses, or None when disabled through RTNAV_JAX_CACHE=off."""
    value = os.environ.get(ENV_VAR, "").strip()
    if value.lower() in {"off", "0", "none", "false"}:
        return None
    if value:
        return Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rtnav" / "jax"


def enable_compilation_cache() -> Path | None:
    """Point JAX's persistent cache at cache_dir(); returns the directory (None if off)."""
    import jax

    path = cache_dir()
    if path is None:
        return None
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    # Cache every compile: our step functions are compiled once per shape and reused.
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return path
