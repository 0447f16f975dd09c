"""Serve every row that asks, R rows per fixed-shape call: an expensive per-row step (the wide
recovery registration) that only some rows need runs on sub-batches of R rows, as many rounds
as there are asking rows (ceil(asking / R)), none when no row asks.

Every asking row is served in the decision it asks, so a row's outcome never depends on how
many other rows of its batch asked at the same time (a fixed quota of R rows per decision
would make it depend on them, and so on the batch's size and composition).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp


def serve_rows(
    asking: jax.Array,
    priority: jax.Array,
    r: int,
    call: Callable[[jax.Array, jax.Array], tuple[Any, jax.Array]],
    empty: Any,
) -> tuple[Any, jax.Array]:
    """Run `call` on the asking rows, R at a time.

    asking: [B] bool; priority: [B] (higher first: the order of the rounds only);
    call(rows [R] int32 batch indices, sel [R] bool rows that really ask) -> (out, a pytree
    with leading axis B holding the rows' results and anything on other rows, in_call [B]
    bool, the served rows); empty: the pytree [B] of rows not served.
    Returns (out [B]: each served row's result, `empty` elsewhere; in_call [B] bool).
    """
    b = asking.shape[0]
    r = min(r, b)
    # Asking rows first, highest priority first (a sort key that cannot overflow).
    key = jnp.where(asking, -jnp.asarray(priority, jnp.int32), jnp.iinfo(jnp.int32).max)
    order = jnp.argsort(key, stable=True)
    order = jnp.concatenate([order, order[: r - 1]]) if r > 1 else order
    n = jnp.sum(asking.astype(jnp.int32))
    rounds = (n + r - 1) // r

    def one(i, carry):
        out, served = carry
        pos = i * r + jnp.arange(r)
        rows = jax.lax.dynamic_slice(order, (i * r,), (r,)).astype(jnp.int32)
        sel = asking[rows] & (pos < n)
        got, in_call = call(rows, sel)
        take = in_call & ~served

        def mix(g, o):
            return jnp.where(take.reshape((-1,) + (1,) * (g.ndim - 1)), g, o)

        return jax.tree.map(mix, got, out), served | take

    init = (empty, jnp.zeros((b,), bool))
    return jax.lax.fori_loop(0, rounds, one, init)
