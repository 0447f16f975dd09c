"""The batched world: one mjx.Model shared by B rows, each row in its own scene.

Scenes of a batch are padded to one geom count, so their static box geoms differ only in the
per-row arrays (position, orientation, size, bounding radius and box) that are swapped into the
shared model inside vmapped functions; all rows then advance in one compiled call.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from rtnav.envs.bodies.body import Body
from rtnav.envs.scenes.scene import Scene
from rtnav.envs.scenes.scene_mjcf import box_geoms, scene_mjcf


@struct.dataclass
class RowGeoms:
    """Per-row geom fields, [B, ngeom, ...] (scene boxes first, then the body's geoms)."""

    pos: jax.Array  # [B, ngeom, 3] metres
    quat: jax.Array  # [B, ngeom, 4] (w, x, y, z)
    size: jax.Array  # [B, ngeom, 3] metres
    rbound: jax.Array  # [B, ngeom] metres
    aabb: jax.Array  # [B, ngeom, 6]


@struct.dataclass
class World:
    """One compiled model and the per-row scene geometry of a batch.

    model: the shared mjx.Model (its own geom fields are row 0's).
    geoms: RowGeoms with leading axis B.
    num_scene_geoms: padded scene geom count G (geoms 0..G-1 are scene boxes).
    base_body_id: id of the robot's base body (excluded from LiDAR rays).
    """

    model: mjx.Model
    geoms: RowGeoms
    num_scene_geoms: int = struct.field(pytree_node=False)
    base_body_id: int = struct.field(pytree_node=False)

    @property
    def batch_size(self) -> int:
        return int(self.geoms.pos.shape[0])


def row_model(model: mjx.Model, geoms: RowGeoms) -> mjx.Model:
    """The shared model with one row's geom fields (call inside a function vmapped over rows)."""
    return model.replace(
        geom_pos=geoms.pos,
        geom_quat=geoms.quat,
        geom_size=geoms.size,
        geom_rbound=geoms.rbound,
        geom_aabb=geoms.aabb,
    )


@dataclass(frozen=True)
class WorldSpec:
    """Host-side description of a built world: which scene each row holds."""

    families: tuple[str, ...]
    seeds: tuple[int, ...]
    pad_to: int
    mj_model: mujoco.MjModel


def shared_statics(model: mjx.Model, pad_to: int) -> mjx.Model:
    """The model with the scene geoms' host-side (numpy) fields made scene-independent.

    mjx keeps a few per-geom fields as numpy arrays, which jax.jit treats as static: built from
    row 0's scene, they would differ between batches and retrace (and recompile) every leg
    block for every batch. None of them changes what a box row computes: `geom_sameframe` is
    not read by mjx's kinematics, and the hfield bounding radius is read only for height-field
    pairs (a scene has none). They are set to the generic values (no shared frame, zero radius)
    for geoms 0..pad_to-1, so every batch of a run shares one compiled step.
    """
    sameframe = np.array(model.geom_sameframe, copy=True)
    sameframe[:pad_to] = int(mujoco.mjtSameFrame.mjSAMEFRAME_NONE)
    model = model.replace(geom_sameframe=sameframe)
    impl = getattr(model, "_impl", None)
    if impl is not None and isinstance(getattr(impl, "geom_rbound_hfield", None), np.ndarray):
        radius = np.array(impl.geom_rbound_hfield, copy=True)
        radius[:pad_to] = 0.0
        model = model.replace(_impl=impl.replace(geom_rbound_hfield=radius))
    return model


def padded_geom_count(scenes: Sequence[Scene]) -> int:
    """The geom count shared by a batch: the largest family capacity among its scenes."""
    from rtnav.envs.scenes import max_boxes

    return max(max_boxes(s.family) for s in scenes)


def build_world(
    scenes: Sequence[Scene], body: Body, pad_to: int | None = None, impl: str = "jax"
) -> tuple[World, WorldSpec]:
    """Compile one model for all scenes (one row each) with `body` in it.

    pad_to: scene geom count G (default: the largest family capacity among the scenes).
    impl: MJX implementation passed to mjx.put_model ("jax"; "warp" where MuJoCo Warp is
    installed).
    """
    if not scenes:
        raise ValueError("build_world needs at least one scene")
    pad_to = padded_geom_count(scenes) if pad_to is None else pad_to
    body_xml, option_xml, tail_xml = body.mjcf_parts()
    xml = scene_mjcf(scenes[0], pad_to, body_xml, option_xml, tail_xml, name="rtnav_world")
    mj_model = mujoco.MjModel.from_xml_string(xml)
    model = shared_statics(mjx.put_model(mj_model, impl=impl), pad_to)
    base_id = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, body.base_body_name())
    if base_id < 0:
        raise ValueError(f"body {body.name!r} has no MJCF body named {body.base_body_name()!r}")

    # Body geoms are identical in every row; scene geoms come from each row's own boxes.
    per_row = [box_geoms(s, pad_to) for s in scenes]

    def stack(field: str, model_field: np.ndarray) -> jax.Array:
        rows = [np.concatenate([getattr(g, field), model_field[pad_to:]], axis=0) for g in per_row]
        return jnp.asarray(np.stack(rows), dtype=jnp.float32)

    geoms = RowGeoms(
        pos=stack("pos", mj_model.geom_pos),
        quat=stack("quat", mj_model.geom_quat),
        size=stack("size", mj_model.geom_size),
        rbound=stack("rbound", mj_model.geom_rbound),
        aabb=stack("aabb", mj_model.geom_aabb),
    )
    world = World(model=model, geoms=geoms, num_scene_geoms=pad_to, base_body_id=base_id)
    spec = WorldSpec(
        families=tuple(s.family for s in scenes),
        seeds=tuple(int(s.seed) for s in scenes),
        pad_to=pad_to,
        mj_model=mj_model,
    )
    return world, spec


def default_row_batch() -> int | None:
    """Rows vectorised together by map_rows: all on accelerators; one at a time on CPU,
    where vmapping every row over 100+ geoms thrashes the caches (slower, see
    benchmarks/results/world_cpu.json)."""
    return None if jax.default_backend() != "cpu" else 1


def map_rows(fn, *args, row_batch: int | None = None):
    """Apply fn to each row of args (pytrees with leading axis B).

    row_batch None vectorises all rows (jax.vmap); k maps over chunks of k vectorised rows
    (jax.lax.map with batch_size=k). Results are identical either way.
    """
    leaves = jax.tree_util.tree_leaves(args)
    b = leaves[0].shape[0]
    if row_batch is None or row_batch >= b:
        return jax.vmap(fn)(*args)
    if row_batch == 1:
        return jax.lax.map(lambda a: fn(*a), args)
    if b % row_batch:
        raise ValueError(f"batch of {b} rows is not a multiple of row_batch={row_batch}")
    # Explicit shapes: mjx.Data holds zero-size fields that a -1 reshape cannot infer.
    n = b // row_batch
    chunked = jax.tree_util.tree_map(lambda x: x.reshape((n, row_batch) + x.shape[1:]), args)
    out = jax.lax.map(lambda a: jax.vmap(fn)(*a), chunked)
    return jax.tree_util.tree_map(lambda x: x.reshape((b,) + x.shape[2:]), out)
