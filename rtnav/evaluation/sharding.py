"""Rows of a batch spread over the local devices: one Mesh axis, the batch axis split on it.

A leg's arrays are per-row pytrees with leading axis B (World.geoms, LegSpec, RowConfig,
Rollout) plus shared values (the mjx.Model, PRNG keys, the chunk
counter). `RowPlacement` puts every per-row leaf on a `NamedSharding` that splits axis 0 over
its devices in contiguous blocks and replicates the shared ones; the compiled step is the same
function under `jax.jit` with those in/out shardings, so XLA partitions it (GSPMD) and the model
code does not change. Results equal the single-device run's: sharding changes where rows are
computed, never what (JAX's random bits are computed per element, `jax_threefry_partitionable`,
so a draw of shape [B, ...] gives each row the same numbers however the rows are split).

B must be a multiple of the device count; `pad_rows` repeats the last row up to the next
multiple (the runner marks such rows inactive and drops them from the results). Repeating a
real row keeps the padded values valid inputs (no empty scene, no NaN), and rows never read each
other, so the real rows' results do not change. Random draws whose row axis is not the leading
one would change under padding; the runner's step draws none.

One device (`RowPlacement.local(1)`) is today's single-device run: everything committed to that
device, no mesh.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec, SingleDeviceSharding

ROWS = "rows"
"""The mesh axis the batch axis is split on."""


@dataclass(frozen=True)
class RowPlacement:
    """Where a leg's rows live: devices: the local devices the batch axis is split over."""

    devices: tuple

    def __post_init__(self) -> None:
        if not self.devices:
            raise ValueError("a RowPlacement needs at least one device")

    @classmethod
    def local(cls, count: int | None = None) -> RowPlacement:
        """The first `count` local devices of the default backend (None: all of them)."""
        available = jax.local_devices()
        if count is None:
            count = len(available)
        if not 1 <= count <= len(available):
            raise ValueError(
                f"asked for {count} devices; this process sees {len(available)} "
                f"({available[0].platform}); on a CPU host, XLA_FLAGS="
                "--xla_force_host_platform_device_count=N before jax starts gives N devices"
            )
        return cls(tuple(available[:count]))

    @property
    def count(self) -> int:
        return len(self.devices)

    @functools.cached_property
    def mesh(self) -> Mesh:
        return Mesh(np.array(self.devices), (ROWS,))

    def rows(self, axis: int = 0):
        """The sharding of an array whose `axis` is the batch axis."""
        if self.count == 1:
            return SingleDeviceSharding(self.devices[0])
        return NamedSharding(self.mesh, PartitionSpec(*([None] * axis), ROWS))

    @functools.cached_property
    def replicated(self):
        """The sharding of a shared value (a copy on every device)."""
        if self.count == 1:
            return SingleDeviceSharding(self.devices[0])
        return NamedSharding(self.mesh, PartitionSpec())

    def padded(self, b: int) -> int:
        """The batch size B is run at: the next multiple of the device count."""
        if b < 1:
            raise ValueError(f"a batch needs at least one row, got {b}")
        return -(-b // self.count) * self.count

    def per_row(self, tree):
        """Shardings of a per-row pytree: batch axis split for arrays, scalars replicated."""
        return jax.tree.map(lambda x: self.rows() if np.ndim(x) else self.replicated, tree)

    def shared(self, tree):
        """Shardings of a pytree of shared values (every leaf replicated)."""
        return jax.tree.map(lambda _: self.replicated, tree)

    def by_shape(self, tree, b: int):
        """Shardings of a pytree of outputs: each leaf split on its first axis of size b (the
        batch axis of [B, ...] states and [T, B, ...] logs), replicated when it has none."""

        def one(x):
            shape = np.shape(x)
            axis = next((i for i, n in enumerate(shape) if n == b), None)
            return self.replicated if axis is None else self.rows(axis)

        return jax.tree.map(one, tree)

    def world(self, world):
        """Shardings of a World (a pytree prefix of it): the shared mjx.Model replicated as a
        whole, per-row geoms split. The model stays one leaf of the prefix because its static
        fields differ between batches (they are row 0's scene's), and shardings that spelled
        out one batch's model would not fit the next."""
        return world.replace(model=self.replicated, geoms=self.per_row(world.geoms))

    def jit(self, fn: Callable, in_shardings: tuple, example_args: tuple, b: int) -> Callable:
        """fn (already jitted or not) compiled for these input shardings, its outputs split by
        `by_shape` (so a step's outputs come back placed as its next call's inputs and it
        compiles once)."""
        if self.count == 1:
            return fn
        out = self.by_shape(jax.eval_shape(fn, *example_args), b)
        return jax.jit(fn, in_shardings=in_shardings, out_shardings=out)


def pad_rows(tree, b: int, to: int):
    """A per-row pytree of b rows as `to` rows, the last row repeated; 0-d leaves unchanged.

    Raises ValueError on an array leaf whose leading axis is not b (not a per-row tree)."""
    if to < b:
        raise ValueError(f"cannot pad {b} rows down to {to}")
    if to == b:
        return tree

    def one(x):
        if np.ndim(x) == 0:
            return x
        if np.shape(x)[0] != b:
            raise ValueError(f"a per-row leaf has leading axis {np.shape(x)[0]}, not {b} rows")
        idx = np.minimum(np.arange(to), b - 1)
        return x[idx]

    return jax.tree.map(one, tree)


def take_rows(tree, b: int, axis: int = 0):
    """The first b rows along `axis` of every leaf that has it (host numpy leaves)."""

    def one(x):
        x = np.asarray(x)
        if x.ndim <= axis:
            return x
        return x[(slice(None),) * axis + (slice(0, b),)]

    return jax.tree.map(one, tree)
