"""Shared compiled kernels and scenes for the kernel tests (compiled once per session)."""

from __future__ import annotations

import jax
import pytest

from rtnav.kernels import icp


@pytest.fixture(scope="session")
def register_jit():
    """`icp.register` with the paper defaults, jitted once for the whole session."""
    return jax.jit(icp.register)
