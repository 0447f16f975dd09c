"""row_rounds.serve_rows: every asking row is served, with the result it would get alone,
whatever the sub-batch size R and whichever other rows ask."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.tracking.row_rounds import serve_rows

B = 7


def _call(values):
    """A per-row step: row i's result is values[i] ** 2 + the row index (independent of the
    other rows of its sub-batch); counts the calls through a side output."""

    def call(rows, sel):
        got = jnp.zeros((B,), jnp.float32).at[rows].set(values[rows] ** 2 + rows)
        in_call = jnp.zeros((B,), bool).at[rows].set(sel)
        return got, in_call

    return call


@pytest.mark.parametrize("r", [1, 2, 3, 7, 9])
def test_every_asking_row_gets_its_own_result(r):
    rng = np.random.default_rng(r)
    values = jnp.asarray(rng.normal(size=B), jnp.float32)
    # Every row served in one call: the result each row gets alone.
    want_all = np.asarray(_call(values)(jnp.arange(B), jnp.ones(B, bool))[0])
    fn = jax.jit(lambda a, p: serve_rows(a, p, r, _call(values), jnp.full((B,), -1.0)))
    for _ in range(6):
        asking = rng.random(B) < 0.5
        priority = rng.integers(0, 5, B).astype(np.int32)
        out, served = fn(jnp.asarray(asking), jnp.asarray(priority))
        np.testing.assert_array_equal(np.asarray(served), asking)
        # (to float32 rounding: the loop body compiles apart from the one-call program)
        np.testing.assert_allclose(np.asarray(out), np.where(asking, want_all, -1.0), rtol=1e-6)


def test_no_row_asking_runs_no_round():
    calls = []

    def call(rows, sel):
        jax.debug.callback(lambda: calls.append(1))
        return jnp.zeros((B,)), jnp.zeros((B,), bool)

    out, served = serve_rows(jnp.zeros((B,), bool), jnp.zeros((B,), jnp.int32), 2, call,
                             jnp.full((B,), 5.0))  # fmt: skip
    jax.effects_barrier()
    assert not calls and not np.asarray(served).any()
    np.testing.assert_array_equal(np.asarray(out), 5.0)
