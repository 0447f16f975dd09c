"""Helpers of the scale-out tests: a tiny `rtnav eval` (oracle expert, oracle-estimate
configuration, short legs, both legs of one budget so each placement compiles one block) run in
child processes, and the comparison of two run directories' tables."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from rtnav.evaluation.results import RunDir

TINY_TOML = """\
[runner]
batch_episodes = 3
block_chunks = 20
[protocol]
outbound_budget_s = 40.0
return_budget_s = 40.0
[lidar]
num_beams = 120
"""
EPISODES = 6  # two batches of 3
EVAL_ARGS = ["--configs", "full_oracle", "--policy", "oracle_expert", "--cohort", "all"]


def tiny_config(folder: Path) -> Path:
    path = Path(folder) / "tiny.toml"
    if not path.exists():
        path.write_text(TINY_TOML)
    return path


def eval_args(folder: Path, out: Path, episodes: int = EPISODES) -> list[str]:
    """`rtnav eval` arguments of the tiny run into `out` (settings file kept in `folder`)."""
    config = tiny_config(folder)
    return ["eval", *EVAL_ARGS, "--episodes", str(episodes), "--config", str(config)] + [
        "--out",
        str(out),
    ]


def cache_env(base: Path, **extra: str) -> dict:
    """The environment of child runs: one JAX compilation cache per test session (so the
    workers of a run reuse what the first process compiled), plus `extra`."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    return {**env, "RTNAV_JAX_CACHE": str(Path(base) / "jax-cache"), **extra}


def run_cli(args: list[str], env: dict, timeout: float = 900.0) -> subprocess.CompletedProcess:
    """`python -m rtnav.cli.main ARGS` in a child process; raises with its output on failure."""
    proc = subprocess.run(
        [sys.executable, "-m", "rtnav.cli.main", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if proc.returncode != 0:
        raise AssertionError(f"rtnav {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def reference_run(base: Path) -> Path:
    """The tiny run on one device, made once per test session (in the session's base temp)."""
    out = Path(base) / "scaleout-reference"
    if not (out / "table1.md").exists():
        if out.exists():
            import shutil

            shutil.rmtree(out)
        run_cli(eval_args(base, out), cache_env(base))
    return out


def tables(root: Path) -> tuple[dict, dict]:
    """(episode table, decision table) of a finished run directory."""
    import json

    config = json.loads((Path(root) / "config.json").read_text())
    run_dir = RunDir(root, config, resume=True)
    return run_dir.episode_table(), run_dir.step_table()


def assert_same_tables(got: Path, want: Path) -> None:
    """Two run directories hold identical episode and decision tables and Table I."""
    for a, b in zip(tables(got), tables(want), strict=True):
        assert a.keys() == b.keys()
        assert len(next(iter(b.values()))) > 0
        for k in b:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert (Path(got) / "table1.md").read_text() == (Path(want) / "table1.md").read_text()
