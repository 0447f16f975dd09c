"""What brax's trainers need from JAX that JAX 0.10+ no longer has.

brax 0.14's PPO calls `jax.device_put_replicated(tree, devices)`, which JAX removed. The
replacement stacks one copy per device and lets an identity `jax.pmap` place the copies,
giving the same per-device array brax then indexes (named like brax's own pmap axis). Drop this
module once brax stops calling the removed function.
"""

from __future__ import annotations

import jax
import numpy as np

# brax's PPO pmaps its training epoch over this axis name. The copies get a mesh of the same
# name, so a program that takes both (brax's evaluation after an epoch) sees one mesh; jit
# insists on that once the program holds a host callback (the MuJoCo C task's physics).
PMAP_AXIS = "i"


def _device_put_replicated(tree, devices):
    n = len(devices)

    def stack(x):
        x = np.asarray(x)
        return np.broadcast_to(x, (n,) + x.shape).copy()

    stacked = jax.tree_util.tree_map(stack, jax.device_get(tree))
    return jax.pmap(lambda t: t, axis_name=PMAP_AXIS, devices=list(devices))(stacked)


def install() -> None:
    """Define jax.device_put_replicated where this JAX lacks it (idempotent)."""
    if not hasattr(jax, "device_put_replicated"):
        jax.device_put_replicated = _device_put_replicated
