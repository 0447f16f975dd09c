"""The host-policy path of a leg (a policy that is not jittable, e.g. remote VLA servers).

Per chunk the jitted first half (rtnav.evaluation.rollout.make_host_step's pre) runs on every row,
the deciding rows are pulled to the host and the policy is called once on that sub-batch (the
call's arguments: rtnav.evaluation.runner's module docstring), and the jitted second half (post)
applies the answers. Rows whose leg ended are passed to `policy.end_rows` when the policy has it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.evaluation.rollout import running
from rtnav.evaluation.sharding import RowPlacement
from rtnav.interfaces.hint import format_hints
from rtnav.policies.actions import STOP
from rtnav.policies.policy import Policy
from rtnav.protocol import END_NAMES


class HostEngine(Protocol):
    """What the host path reads of rtnav.evaluation.runner.Engine."""

    policy: Policy
    frames: Callable[..., Any] | None
    protocol: Any  # rtnav.protocol.ProtocolConfig (chunk_seconds)
    runner: Any  # rtnav.evaluation.runner.RunnerConfig (block_chunks)

    def rows(self) -> RowPlacement: ...

    def placed(self, name: str, fn, in_shardings: tuple, args: tuple, b: int): ...

    def host_step(self, n_online: int, uses: tuple = ...): ...


@dataclass(frozen=True)
class LegContext:
    """What a host policy's leg needs beyond the arrays: instructions: the batch's instruction
    table (index = LegSpec.instruction_id); scene_ids: [B] each row's scene seed; scenes: the
    scenes by seed (for frame providers)."""

    instructions: list[str]
    scene_ids: np.ndarray
    scenes: dict


def _host_hints(hint) -> list[str | None]:
    """The D1 text of each row of a numpy HintFields sub-batch, None where not shown."""
    return [text if text else None for text in format_hints(hint)]


def _host_decision(d, b: int, name: str) -> tuple[np.ndarray, ...]:
    """(kind, chunks, infra_failed, reason) [b] of a host policy's answer, checked."""
    try:
        kind, chunks = np.asarray(d.kind), np.asarray(d.chunks)
    except AttributeError as err:
        raise TypeError(f"policy {name!r}: act_host must return kind and chunks ({err})") from err
    infra = getattr(d, "infra_failed", None)
    infra = np.zeros((b,), bool) if infra is None else np.asarray(infra)
    reason = getattr(d, "reason", None)
    reason = np.zeros((b,), np.int32) if reason is None else np.asarray(reason)
    named = (("kind", kind), ("chunks", chunks), ("infra_failed", infra), ("reason", reason))
    for field_name, a in named:
        if a.shape != (b,):
            raise ValueError(
                f"policy {name!r}: act_host returned {field_name} of shape {a.shape} for {b} rows"
            )
    if infra.dtype != bool:
        raise ValueError(f"policy {name!r}: infra_failed must be bool, got {infra.dtype}")
    # Failed rows' actions are placeholders: keep them out of the rollout's inputs.
    kind = np.where(infra, STOP, kind).astype(np.int32)
    chunks = np.where(infra, 0, chunks).astype(np.int32)
    return kind, chunks, infra, reason.astype(np.int32)


def _gather(tree, rows: np.ndarray):
    """Host copies of a pytree's rows [b] (numpy leaves)."""
    return jax.tree.map(lambda x: np.asarray(x)[rows], tree)


def _ask_policy(engine: HostEngine, pre, rows: np.ndarray, k_pol, seconds: float, table: list[str]):
    """One act_host call on the deciding rows: (kind, chunks, infra_failed, reason) [b]."""
    policy = engine.policy
    obs = _gather(pre.obs, rows)
    hints = _host_hints(_gather(pre.hint, rows))
    instructions = [table[int(i)] for i in np.asarray(obs.instruction_id)]
    images = None
    if policy.needs_rgb:
        changed = rows[np.asarray(obs.leg_step) == 0]
        images = engine.frames(rows, np.asarray(obs.pose), seconds, changed)
    keys = np.asarray(k_pol)[rows]  # the deciding rows' own keys
    d = policy.act_host(obs, instructions, hints, images, row_ids=rows, key=keys)
    return _host_decision(d, rows.size, policy.name)


def run_blocks(
    engine: HostEngine,
    args: tuple,
    shardings: tuple,
    n_online: int,
    leg: int,
    max_chunks: int,
    progress: Callable[[int], None] | None,
    context: LegContext,
    uses: tuple = (True, (True, True)),
) -> tuple[Any, dict[str, np.ndarray], list[float]]:
    """The host path of a leg: per chunk pre (jit) -> act_host on the deciding rows -> post
    (jit), in blocks of runner.block_chunks chunks like the jittable path (so both end after
    the same number of chunks).

    args: the leg's placed (world, spec, row config, rollout, key) and their shardings, as
    the runner's placement returns them. Returns (final rollout, logs [T, B] numpy, wall
    seconds per block)."""
    policy, frames = engine.policy, engine.frames
    if policy.needs_rgb and frames is None:
        raise ValueError(
            f"policy {policy.name!r} needs RGB frames but the engine has no frame provider "
            "(set Engine.frames, see rtnav.evaluation.runner)"
        )
    pre_fn, post_fn = engine.host_step(n_online, uses)
    world, spec, rc, ro, key = args
    b = int(ro.leg_step.shape[0])
    shared, by_row = engine.rows().replicated, engine.rows().rows()
    table = list(context.instructions)
    if frames is not None and hasattr(frames, "start_leg"):
        frames.start_leg(np.asarray(context.scene_ids), context.scenes, leg)
    end_rows = getattr(policy, "end_rows", None)
    active = np.asarray(ro.status.active)
    logs: list[dict] = []
    timings: list[float] = []
    t = 0
    while t == 0 or (t < max_chunks and bool(running(ro))):
        tic = time.perf_counter()
        for j in range(engine.runner.block_chunks):
            tt = jax.device_put(jnp.int32(t + j), shared)
            pre_args = (world, spec, rc, ro, key, tt)
            pre, k_pol = engine.placed("pre", pre_fn, (*shardings, shared), pre_args, b)(*pre_args)
            deciding = np.asarray(pre.deciding)
            rows = np.flatnonzero(deciding)
            kind = np.zeros((b,), np.int32)
            chunks = np.zeros((b,), np.int32)
            infra = np.zeros((b,), bool)
            reason = np.zeros((b,), np.int32)
            seconds = (t + j) * engine.protocol.chunk_seconds
            if frames is not None and hasattr(frames, "capture"):
                watching = np.flatnonzero(active & ~deciding)
                if watching.size:
                    pose = np.asarray(pre.true_pose)[watching]
                    frames.capture(watching, pose, seconds)
            if rows.size:
                kind[rows], chunks[rows], infra[rows], reason[rows] = _ask_policy(
                    engine, pre, rows, k_pol, seconds, table
                )
            inputs = jax.device_put((kind, chunks, infra, reason), by_row)
            post_args = (world, spec, rc, ro, pre, *inputs, key, tt)
            post = post_fn
            if engine.rows().count > 1:  # compiled for the shardings the first time
                post_sh = (*shardings[:4], engine.rows().by_shape(pre, b))
                post_sh += (by_row,) * len(inputs) + (shared, shared)
                post = engine.placed("post", post_fn, post_sh, post_args, b)
            ro, log = post(*post_args)
            # A failed call is no decision, but the decision table keeps its step and reason.
            logs.append({**log, "policy_failed": deciding & infra})
            now = np.asarray(ro.status.active)
            ended = np.flatnonzero(active & ~now)
            if ended.size and end_rows is not None:
                reasons = np.asarray(ro.status.end_reason)[ended]
                end_rows(ended, [{"end_reason": END_NAMES[int(r)]} for r in reasons])
            active = now
        timings.append(time.perf_counter() - tic)
        t += engine.runner.block_chunks
        if progress is not None:
            progress(engine.runner.block_chunks)
    host_logs = [jax.tree.map(np.asarray, lg) for lg in logs]
    stacked = {k: np.stack([lg[k] for lg in host_logs], axis=0) for k in host_logs[0]}
    return ro, stacked, timings
