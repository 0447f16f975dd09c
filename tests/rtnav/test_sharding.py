"""Rows of a batch split over local devices (rtnav.evaluation.sharding, Engine.placement).

Several CPU devices need XLA_FLAGS=--xla_force_host_platform_device_count=N before jax starts,
so those tests run in child processes."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rtnav.evaluation.sharding import RowPlacement, pad_rows, take_rows
from tests.rtnav import scaleout_runs

FOUR_DEVICES = "--xla_force_host_platform_device_count=4"


def test_padding_repeats_the_last_row_and_taking_drops_it():
    tree = {"a": np.arange(6.0).reshape(3, 2), "n": np.float32(2.0), "m": np.array([1, 2, 3])}
    padded = pad_rows(tree, 3, 4)
    np.testing.assert_array_equal(padded["a"], [[0, 1], [2, 3], [4, 5], [4, 5]])
    np.testing.assert_array_equal(padded["m"], [1, 2, 3, 3])
    assert padded["n"] == 2.0
    back = take_rows(padded, 3)
    np.testing.assert_array_equal(back["a"], tree["a"])
    logs = {"x": np.arange(8).reshape(2, 4)}  # [T, B]
    np.testing.assert_array_equal(take_rows(logs, 3, axis=1)["x"], [[0, 1, 2], [4, 5, 6]])
    with pytest.raises(ValueError, match="leading axis 2"):
        pad_rows({"shared": np.zeros((2, 5))}, 3, 4)
    with pytest.raises(ValueError, match="down"):
        pad_rows(tree, 3, 2)


def test_a_placement_asks_for_devices_this_process_has():
    one = RowPlacement.local()
    assert one.count >= 1
    assert [one.padded(b) for b in (1, 5)] == [-(-b // one.count) * one.count for b in (1, 5)]
    with pytest.raises(ValueError, match="xla_force_host_platform_device_count"):
        RowPlacement.local(one.count + 1)
    with pytest.raises(ValueError, match="at least one row"):
        one.padded(0)


PLACED_STEP = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    from rtnav.evaluation.sharding import RowPlacement, pad_rows, take_rows

    def step(geoms, state, key):
        # Per-row work as the world does it: rows one at a time (CPU) and vectorised
        # (accelerators), a random draw with the row axis leading.
        def one(g, s):
            return jnp.tanh(g @ s).sum() * s + jnp.sin(s)
        mapped = jax.lax.map(lambda a: one(*a), (geoms, state))
        noise = jax.random.normal(key, state.shape)
        return state + 0.1 * mapped + 0.05 * noise, jax.vmap(one)(geoms, state)

    rng = np.random.default_rng(0)
    geoms = rng.normal(size=(3, 7, 5)).astype(np.float32)
    state = rng.normal(size=(3, 5)).astype(np.float32)
    out = {}
    for n in (1, 4):
        p = RowPlacement.local(n)
        b = p.padded(3)
        g, s = pad_rows((geoms, state), 3, b)
        sh = (p.per_row(g), p.per_row(s), p.replicated)
        args = jax.device_put((g, s, jax.random.PRNGKey(5)), sh)
        f = p.jit(jax.jit(step), sh, args, b)
        g, s, k = args
        for t in range(3):
            s, v = f(g, s, jax.random.fold_in(k, t))
        out[n] = take_rows((np.asarray(s), np.asarray(v)), 3)
        if n == 4:
            assert s.sharding.num_devices == 4, s.sharding
            assert {x.data.shape for x in s.addressable_shards} == {(1, 5)}
            assert f._cache_size() == 1  # outputs come back placed as the next inputs
    np.testing.assert_array_equal(out[4][0], out[1][0])
    np.testing.assert_allclose(out[4][1], out[1][1], rtol=1e-6, atol=1e-6)

    # Worlds of two batches: their shared models differ in static fields (row 0's scene), and
    # one placed function serves both.
    from rtnav.envs.bodies.kinematic import KinematicBody
    from rtnav.envs.world import build_world
    from rtnav.evaluation.episode_pool import episode_pool

    episodes, scenes = episode_pool("office", 8, 0)
    p = RowPlacement.local(4)
    size = jax.jit(lambda w: (w.geoms.size * w.model.geom_size[None]).sum(axis=(1, 2)))
    placed = None
    for first in (0, 4):
        world, _ = build_world([scenes[e.scene_seed] for e in episodes[first:first + 4]],
                               KinematicBody())
        want = np.asarray(size(world))
        sh = p.world(world)
        world = jax.device_put(world, sh)
        placed = placed or p.jit(size, (sh,), (world,), 4)
        np.testing.assert_array_equal(np.asarray(placed(world)), want)
    print("ok", jax.device_count())
    """
)


def test_a_placed_step_splits_rows_over_four_devices_and_matches_one():
    env = scaleout_runs.cache_env("/nonexistent", XLA_FLAGS=FOUR_DEVICES, RTNAV_JAX_CACHE="off")
    proc = subprocess.run(
        [sys.executable, "-c", PLACED_STEP], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split()[-2:] == ["ok", "4"]


@pytest.mark.slow
def test_eval_on_four_devices_equals_the_single_device_run(tmp_path_factory):
    """`rtnav eval --devices 4` (3-episode batches padded to 4 rows, one per device) writes
    the tables of the single-device run."""
    base = tmp_path_factory.getbasetemp()
    reference = scaleout_runs.reference_run(base)
    out = tmp_path_factory.mktemp("four-devices") / "run"
    args = scaleout_runs.eval_args(base, out) + ["--devices", "4"]
    scaleout_runs.run_cli(args, scaleout_runs.cache_env(base, XLA_FLAGS=FOUR_DEVICES))
    scaleout_runs.assert_same_tables(out, reference)


HOST_POLICY_RUN = textwrap.dedent(
    """
    import numpy as np
    from rtnav import build
    from rtnav import settings as settings_mod
    from rtnav.evaluation.configurations import resolve
    from rtnav.evaluation.episode_pool import episode_pool
    from rtnav.evaluation.runner import run_batch
    from rtnav.evaluation.sharding import RowPlacement
    from tests.rtnav.host_policies import HostOracle

    s = settings_mod.load(CONFIG, {"policy": "oracle_expert"})
    pool, scenes = episode_pool(s.family, 3, s.seed)
    tables = {}
    for n in (1, 4):
        engine = build.make_engine(s, HostOracle())
        engine.placement = RowPlacement.local(n)
        tables[n] = run_batch(engine, pool, scenes, resolve("full_oracle"), 0)
    inexact = 0
    for got, want in zip(tables[4], tables[1]):
        assert got.keys() == want.keys()
        for k in want:
            if np.asarray(want[k]).dtype.kind == "f":  # the halves fuse apart: float32 rounding
                np.testing.assert_allclose(got[k], want[k], rtol=1e-3, atol=1e-3, err_msg=k)
                inexact += not np.array_equal(got[k], want[k], equal_nan=True)
            else:
                np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    print("ok", len(tables[4][1]["t"]), inexact)
    """
)


@pytest.mark.slow
def test_a_host_policy_on_four_devices_equals_one_device(tmp_path):
    """The host path (jitted halves around act_host) with 3 rows padded to 4 over 4 devices:
    the same decisions, outcomes and reason codes; floats to float32 rounding, grown a little
    along the closed loop (measured 2e-5 rad in a bearing; the separately compiled halves fuse
    differently per device shape, as make_host_step says of the host path against the fused
    block)."""
    config = scaleout_runs.tiny_config(tmp_path)
    script = f"CONFIG = {str(config)!r}\n" + HOST_POLICY_RUN
    env = scaleout_runs.cache_env(tmp_path, XLA_FLAGS=FOUR_DEVICES, RTNAV_JAX_CACHE="off")
    repo = Path(__file__).resolve().parents[2]  # the child imports tests.rtnav.host_policies
    proc = subprocess.run(
        [sys.executable, "-c", script],
        env=env,
        cwd=repo,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    ok, steps, _ = proc.stdout.split()[-3:]
    assert ok == "ok" and int(steps) > 0
