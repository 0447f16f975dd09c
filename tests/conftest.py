"""Session-wide: one fresh persistent JAX compilation cache for the whole test run.

Many modules build engines that compile the same programs (same shapes, same settings) in
separate closures; with the cache, the second compile of an identical program is a load. The
directory is new for every session, so no run depends on an earlier one. Subprocesses (the
CLI tests) inherit it through RTNAV_JAX_CACHE unless a test sets its own.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import jax

_CACHE = tempfile.mkdtemp(prefix="rtnav-test-jax-cache-")
os.environ["RTNAV_JAX_CACHE"] = _CACHE
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def pytest_unconfigure(config) -> None:
    shutil.rmtree(_CACHE, ignore_errors=True)
