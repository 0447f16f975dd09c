"""The batched evaluation loop: Outbound once per episode, then every configuration's Return
from that identical end state (the Outbound fork), batch by batch, results on disk.

A batch = `batch_episodes` episodes. Its Outbound runs as B = batch_episodes rows; its Return
as B = configurations x batch_episodes rows (online-estimate configurations first, see
rtnav.evaluation.rollout). Each finished batch is written (episode and decision tables) before the
next starts; `run` skips the batches already saved clean in the run directory's manifest.

Policies. A jittable policy (`policy.jittable`) is fused into the compiled chunk step and
evaluated on every row (rtnav.evaluation.rollout.make_block). A host policy (jittable False) runs
between the two jitted halves of a chunk (rtnav.evaluation.rollout.make_host_step): per chunk, the
deciding rows are pulled to the host and the policy is called once, on that sub-batch only:

    d = policy.act_host(obs, instructions, hints, images, row_ids=rows, key=k_policy)

obs: the sub-batch's Observation, numpy leaves [b, ...]; instructions: b str, the current
leg's instruction text of each row (the batch's instruction table by obs.instruction_id);
hints: b entries, the exact D1 text (rtnav.interfaces.hint.format_hint) where the hint is shown,
else None; images: None unless `policy.needs_rgb`, then what `Engine.frames` returns; rows:
[b] int, each row's index in the leg's batch; k_policy: [b, 2] the deciding rows' policy
keys of the chunk (the ones a jittable policy would get; rtnav.evaluation.row_streams).
d has kind and chunks ([b] int32) and optionally infra_failed
([b] bool) and reason ([b] int32, logged as the decision table's `policy_reason`); the
host policy keeps any per-row state itself (a leg starts at leg_step 0).
After the chunk, rows whose leg ended are passed to `policy.end_rows(rows, results)` when the
policy has that method.

Devices. `Engine.placement` (rtnav.evaluation.sharding.RowPlacement; default: every local device)
splits each leg's rows over the devices: the batch is padded to a multiple of the device count with
inactive rows (dropped again from the results), per-row inputs are split on the batch axis,
shared ones replicated, and the compiled steps run under jit with those shardings (XLA
partitions them; the model code is the same). One device is the plain single-device run.

Infrastructure failures. A row whose infra_failed is True got no action (no policy server
answered): it executes nothing and ends the leg with protocol.END_INFRASTRUCTURE (an
Outbound so ended starts no Return). It is no navigation outcome: the episode table marks
it (`infrastructure_failure`), metrics and reports leave it out, and `run` on a resumed run
directory reruns every saved batch that holds one, replacing it atomically
(rtnav.evaluation.results).

Frames (needs_rgb policies). `Engine.frames` is a provider called at each chunk with
deciding rows as `frames(rows, pose [b, 3], t_seconds, phase_changed_rows) -> images`
(pose: true (x, y, yaw) m/rad; t_seconds: sim seconds since the leg's start; phase_changed_rows:
the rows among `rows` that start a leg, whose frame history must be cleared first). Optional
methods: `start_leg(scene_ids [B], scenes, leg)` at the start of every leg (each row's scene
seed, the scenes by seed, OUTBOUND or RETURN), and `capture(rows, pose, t_seconds)` every chunk
for the active rows that do not decide (so a history sees every 0.5 s, not only decisions).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rtnav import protocol
from rtnav.envs import lidar, row_keys
from rtnav.envs.bodies.body import Body
from rtnav.envs.episodes import Episode
from rtnav.envs.scenes.scene import Scene
from rtnav.envs.world import build_world
from rtnav.evaluation import configurations, host_leg, row_streams
from rtnav.evaluation.configurations import ESTIMATE_ONLINE, Configuration, row_arrays
from rtnav.evaluation.host_leg import LegContext
from rtnav.evaluation.leg_tables import episode_columns, step_columns
from rtnav.evaluation.results import RunDir
from rtnav.evaluation.rollout import (
    LegSpec,
    Rollout,
    StepSettings,
    leg_uses,
    make_block,
    make_host_step,
    running,
    voxel_scan,
)
from rtnav.evaluation.runner_config import RunnerConfig
from rtnav.evaluation.sharding import RowPlacement, pad_rows, take_rows
from rtnav.interfaces import decision
from rtnav.memory import odometry, route_memory
from rtnav.policies.policy import OUTBOUND, RETURN, Policy
from rtnav.reliability.guard import ReliabilityModel
from rtnav.tracking import paper_tracker
from rtnav.tracking.oracle import DEFAULT_ORACLE_TARGET, OracleTargetConfig
from rtnav.tracking.paper_tracker import DEFAULT_MODEL
from rtnav.tracking.tracker_config import TrackerConfig

FULL_USES = (True, (True, True))
"""Every tracker compiled (belief, (grid seeds, near seeds)): rollout.leg_uses narrows it."""


@dataclass
class LegResult:
    """Host copies of a finished leg: the final rollout and the per-chunk logs [T, B]."""

    final: Rollout
    logs: dict[str, np.ndarray]
    spec: LegSpec
    seconds: list[float]  # wall time of each compiled block (the first includes compiling)


FrameProvider = Callable[..., Any]
"""frames(rows [b], pose [b, 3], t_seconds, phase_changed_rows) -> images (module docstring)."""


@dataclass
class Engine:
    """Compiled pieces shared by every batch of a run.

    frames: the RGB frame provider of needs_rgb host policies (module docstring); None for
    policies that need no images. placement: the devices a leg's rows are split over (module
    docstring); None: every local device.
    """

    body: Body
    policy: Policy
    lidar: lidar.LidarConfig
    protocol: protocol.ProtocolConfig
    memory: route_memory.MemoryConfig
    tracker: TrackerConfig
    runner: RunnerConfig
    reliability: ReliabilityModel = DEFAULT_MODEL  # scores the online rows' route estimates
    log_features: bool = False  # step logs carry the route estimate's features [N, F]
    interfaces: decision.InterfacesConfig = decision.DEFAULT_INTERFACES
    oracle: OracleTargetConfig = DEFAULT_ORACLE_TARGET  # the Oracle rows' target rule
    frames: FrameProvider | None = None
    placement: RowPlacement | None = None
    _blocks: dict = field(default_factory=dict)
    _host_steps: dict = field(default_factory=dict)
    _placed: dict = field(default_factory=dict)
    _start: Callable | None = None

    def rows(self) -> RowPlacement:
        """Where a leg's rows go (placement, or every local device)."""
        if self.placement is None:
            self.placement = RowPlacement.local()
        return self.placement

    def placed(self, name: str, fn, in_shardings: tuple, args: tuple, b: int):
        """fn compiled for the placement's shardings of args (cached by name and padded
        batch size b); fn itself on one device."""
        p = self.rows()
        if p.count == 1:
            return fn
        key = (name, id(fn), b)
        if key not in self._placed:
            self._placed[key] = (fn, p.jit(fn, in_shardings, args, b))
        return self._placed[key][1]

    def settings(self, n_online: int, uses: tuple = FULL_USES) -> StepSettings:
        """The step's static settings; uses = (belief, seed_sets), see rollout.leg_uses."""
        return StepSettings(
            lidar=self.lidar,
            protocol=self.protocol,
            memory=self.memory,
            tracker=self.tracker,
            n_online=n_online,
            reliability=self.reliability,
            log_features=self.log_features,
            interfaces=self.interfaces,
            oracle=self.oracle,
            belief=uses[0],
            seed_sets=uses[1],
        )

    def start(self):
        """The compiled first state of a leg: (world, starts [B, 3], body key, scan key) -> the
        body, odometry, memory recording the first scan, and that scan. Compiled once: run
        eagerly it is hundreds of small op compiles per new batch shape."""
        if self._start is None:
            self._start = jax.jit(partial(_first_state, self.body, self.lidar, self.memory))
        return self._start

    # Compiled functions are cached by the number of online rows and the trackers they use
    # only: a leg's budget and phase are data (LegSpec), so such legs share one compile.
    def block(self, n_online: int, uses: tuple = FULL_USES):
        """The jittable path's compiled block of `runner.block_chunks` chunks."""
        key = (n_online, uses)
        if key not in self._blocks:
            s = self.settings(n_online, uses)
            self._blocks[key] = make_block(self.body, self.policy, s, self.runner.block_chunks)
        return self._blocks[key]

    def host_step(self, n_online: int, uses: tuple = FULL_USES):
        """The host path's (pre, post) jitted halves of a chunk (policy-independent)."""
        key = (n_online, uses)
        if key not in self._host_steps:
            self._host_steps[key] = make_host_step(self.body, self.settings(n_online, uses))
        return self._host_steps[key]


PATH_WIDTH = 64
"""Waypoint slots of a leg's path (fixed so every batch shares one compile; an 8-20 m route
at ~1 m spacing has about 21)."""


def _pad_paths(paths: list[np.ndarray], w: int = PATH_WIDTH) -> tuple[np.ndarray, np.ndarray]:
    if max(len(p) for p in paths) > w:
        raise ValueError(f"a reference path has more than {w} waypoints")
    out = np.zeros((len(paths), w, 2), np.float32)
    mask = np.zeros((len(paths), w), bool)
    for i, p in enumerate(paths):
        out[i, : len(p)] = p
        out[i, len(p) :] = p[-1]
        mask[i, : len(p)] = True
    return out, mask


def _spec(engine: Engine, phase: int, goals, paths, instruction_ids) -> LegSpec:
    path, mask = _pad_paths(paths)
    b = len(paths)
    return LegSpec(
        phase=jnp.full((b,), phase, jnp.int32),
        goal=jnp.asarray(np.stack(goals), jnp.float32),
        path=jnp.asarray(path),
        path_mask=jnp.asarray(mask),
        instruction_id=jnp.asarray(instruction_ids, jnp.int32),
        budget=jnp.full((b,), _budget_chunks(engine, phase), jnp.int32),
    )


def _budget_chunks(engine: Engine, leg: int) -> int:
    """Chunks a leg may take before it ends out of time (the protocol's budget)."""
    p = engine.protocol
    return p.chunks(p.outbound_budget_s if leg == OUTBOUND else p.return_budget_s)


def _max_chunks(engine: Engine, leg: int) -> int:
    return _budget_chunks(engine, leg) + engine.protocol.confirm_chunks + 1


def _place(engine: Engine, world, spec, rc, ro, key):
    """A leg's inputs on the engine's devices: rows padded to a multiple of the device count
    (the padded rows take no part in the leg) and split, the rows' leg keys [B, 2] with them.
    Returns (inputs, their shardings, the real batch size)."""
    p = engine.rows()
    b = int(ro.leg_step.shape[0])
    to = p.padded(b)
    if to != b:
        world = world.replace(geoms=pad_rows(world.geoms, b, to))
        spec, rc, ro = pad_rows((spec, rc, ro), b, to)
        keep = jnp.arange(to) < b
        status = ro.status.replace(
            active=ro.status.active & keep,
            end_reason=jnp.where(keep, ro.status.end_reason, protocol.END_NOT_STARTED),
        )
        ro = ro.replace(status=status, confirm_left=jnp.where(keep, ro.confirm_left, 0))
    if to != b:
        key = pad_rows(key, b, to)
    shardings = (p.world(world), p.per_row(spec), p.per_row(rc), p.per_row(ro), p.per_row(key))
    return jax.device_put((world, spec, rc, ro, key), shardings), shardings, b


def _result(ro, logs: dict, spec, timings: list[float], b: int) -> LegResult:
    """Host copies of a leg's first b rows (the padded ones dropped): final [B], logs [T, B]."""
    final = take_rows(jax.tree.map(np.asarray, ro), b)
    return LegResult(final=final, logs=take_rows(logs, b, axis=1), spec=spec, seconds=timings)


def _run_leg(
    engine: Engine, world, spec, rc, ro, key, n_online, leg, progress, context=None
) -> LegResult:
    """Run one leg to its end: the jittable path (compiled blocks) or, for a host policy,
    the host path (rtnav.evaluation.host_leg). Both run whole blocks of `runner.block_chunks`
    chunks."""
    if not engine.policy.jittable and context is None:
        raise ValueError("a host policy's leg needs its LegContext (instructions, scenes)")
    max_chunks = _max_chunks(engine, leg)
    # Commit every input to the devices: jit keys its cache on commitment, and outputs come
    # back committed, so uncommitted first inputs would compile the block twice.
    leg_spec = spec
    uses = leg_uses(rc, n_online)
    args, shardings, b = _place(engine, world, spec, rc, ro, key)
    if not engine.policy.jittable:
        ro, stacked, timings = host_leg.run_blocks(
            engine, args, shardings, n_online, leg, max_chunks, progress, context, uses
        )
        return _result(ro, stacked, leg_spec, timings, b)
    world, spec, rc, ro, key = args
    shared = engine.rows().replicated
    t0 = jax.device_put(jnp.int32(0), shared)
    block = engine.placed(
        "block", engine.block(n_online, uses), (*shardings, shared), (*args, t0), ro.leg_step.size
    )
    logs: list[dict] = []
    timings: list[float] = []
    t = 0
    # At least one block, so a leg in which no row takes part still yields (empty) logs.
    while t == 0 or (t < max_chunks and bool(running(ro))):
        tic = time.perf_counter()
        ro, log = block(world, spec, rc, ro, key, jax.device_put(jnp.int32(t), shared))
        jax.block_until_ready(ro.status.active)
        timings.append(time.perf_counter() - tic)
        logs.append(jax.tree.map(np.asarray, log))
        t += engine.runner.block_chunks
        if progress is not None:
            progress(engine.runner.block_chunks)
    stacked = {k: np.concatenate([lg[k] for lg in logs], axis=0) for k in logs[0]}
    return _result(ro, stacked, leg_spec, timings, b)


def _first_state(body: Body, lidar_cfg, memory_cfg, world, starts, k_body, k_scan):
    b = starts.shape[0]
    body_state = body.init(world, starts, k_body)
    scan = lidar.scan(world, body, body_state, k_scan, lidar_cfg)
    pts, msk = voxel_scan(scan, memory_cfg)
    odom = odometry.init_odometry(b)
    memory = route_memory.init_memory(b, memory_cfg)
    memory = route_memory.record(
        memory, odom, pts, msk, body.pose(body_state), jnp.ones((b,), bool), memory_cfg
    )
    return body_state, odom, memory, pts, msk


def _initial(engine: Engine, world, starts: np.ndarray, keys, goal_distance) -> Rollout:
    """The Outbound's first state; keys: [B, 2] the rows' Outbound leg keys."""
    b = starts.shape[0]
    k_body, k_scan, k_pol = row_keys.split_rows(keys, 3)
    first = engine.start()(world, jnp.asarray(starts), k_body, k_scan)
    body_state, odom, memory, pts, msk = first
    zeros = jnp.zeros((b,), jnp.int32)
    return Rollout(
        body=body_state,
        odom=odom,
        memory=memory,
        tracker=paper_tracker.init_tracker(memory, odom, jnp.zeros((b,), bool), engine.tracker),
        interfaces=decision.init_interfaces(b),
        policy=engine.policy.init(b, k_pol),
        scan_pts=pts,
        scan_mask=msk,
        queue_kind=zeros,
        queue_left=zeros,
        confirm_left=zeros,
        leg_step=zeros,
        status=protocol.start_leg(jnp.ones((b,), bool), jnp.asarray(goal_distance)),
        outbound_ok=jnp.zeros((b,), bool),
        ready=jnp.zeros((b,), bool),
        end_distance=jnp.full((b,), jnp.nan, jnp.float32),
    )


def return_order(configs: list[Configuration]) -> list[int]:
    """Configuration indices with online-estimate configurations first (stable)."""
    online = [i for i, c in enumerate(configs) if c.estimate == ESTIMATE_ONLINE]
    return online + [i for i, c in enumerate(configs) if c.estimate != ESTIMATE_ONLINE]


OUTBOUND_CONFIGURATION = configurations.resolve("language_only")[0]
"""The row configuration of every Outbound (no interface acts there): fixed, so the Outbound
does not depend on which configurations a run evaluates."""


@dataclass(frozen=True)
class OutboundLeg:
    """A batch's Outbound: the rows' scenes, starts [n, 3], reverse episodes, the leg's
    context (instruction table: episode e's Outbound at 2e, its Return at 2e + 1) and result."""

    scenes: list[Scene]
    starts: np.ndarray
    reverse: list[Episode]
    context: LegContext
    result: LegResult


def _outbound(engine: Engine, episodes, scenes, keys, progress=None) -> OutboundLeg:
    """Run the Outbound of `episodes`, rows keyed by keys [n, 2]. The leg runs under
    OUTBOUND_CONFIGURATION whatever configurations the batch evaluates, so it is the same
    leg for every set of configurations."""
    n = len(episodes)
    rows_scenes = [scenes[e.scene_seed] for e in episodes]
    world, _ = build_world(rows_scenes, engine.body)
    starts = np.stack([e.start for e in episodes]).astype(np.float32)
    goals = [e.goal for e in episodes]
    spec = _spec(engine, OUTBOUND, goals, [e.path for e in episodes], 2 * np.arange(n))
    dist0 = np.linalg.norm(starts[:, :2] - np.stack(goals), axis=1)
    ro = _initial(engine, world, starts, keys, dist0)
    rc_out = decision.RowConfig.from_arrays(row_arrays([OUTBOUND_CONFIGURATION], np.zeros(n, int)))
    reverse_of = [e.reverse() for e in episodes]
    instructions = [
        t for e, r in zip(episodes, reverse_of, strict=True) for t in (e.instruction, r.instruction)
    ]
    ctx = LegContext(instructions, np.array([e.scene_seed for e in episodes]), scenes)
    result = _run_leg(engine, world, spec, rc_out, ro, keys, 0, OUTBOUND, progress, ctx)
    return OutboundLeg(rows_scenes, starts, reverse_of, ctx, result)


def run_outbound(
    engine: Engine,
    episodes: list[Episode],
    scenes: dict[int, Scene],
    seed: int,
    stream: int = row_streams.OUTBOUND_STREAM,
    progress: Callable[[int], None] | None = None,
) -> dict[str, np.ndarray]:
    """The Outbound alone of `episodes` (one batch), rows keyed by (seed, episode id, stream):
    a pilot of the policy under test. Returns [n] columns episode_id, success (stopped within
    the success radius), distance (m, to the goal at the end), infrastructure_failure."""
    ep_keys = row_streams.episode_keys(seed, [e.episode_id for e in episodes])
    keys = row_keys.fold_rows(ep_keys, stream)
    leg = _outbound(engine, episodes, scenes, keys, progress).result
    st, rows = leg.final.status, np.arange(len(episodes))
    started = st.end_reason[rows] != protocol.END_NOT_STARTED
    dist = leg.final.end_distance[rows]
    return {
        "episode_id": np.array([e.episode_id for e in episodes], np.int64),
        "success": started & st.stopped[rows] & (dist <= engine.protocol.success_radius),
        "distance": dist,
        "infrastructure_failure": st.end_reason[rows] == protocol.END_INFRASTRUCTURE,
    }


def run_batch(
    engine: Engine,
    episodes: list[Episode],
    scenes: dict[int, Scene],
    configs: list[Configuration],
    batch_index: int,
    progress: Callable[[int], None] | None = None,
) -> tuple[dict, dict]:
    """One batch: returns (episode table columns, decision table columns). Every row's
    random draws come from its own streams (row_streams: seed, episode, configuration, leg),
    so the batch's size and composition change no row's outcome."""
    n = len(episodes)
    ep_keys = row_streams.episode_keys(engine.runner.seed, [e.episode_id for e in episodes])
    leg = _outbound(engine, episodes, scenes, row_streams.outbound_keys(ep_keys), progress)
    rows_scenes, starts, reverse_of, outbound = leg.scenes, leg.starts, leg.reverse, leg.result
    instructions, seeds = leg.context.instructions, leg.context.scene_ids

    order = return_order(configs)
    cfg_of_row = np.repeat(order, n)
    ep_of_row = np.tile(np.arange(n), len(order))
    n_online = n * sum(configs[i].estimate == ESTIMATE_ONLINE for i in order)
    ret_world, _ = build_world([rows_scenes[e] for e in ep_of_row], engine.body)
    fin = outbound.final
    forked = jax.tree.map(lambda x: jnp.asarray(x[ep_of_row]), fin)
    ready = jnp.asarray(fin.ready[ep_of_row])
    s0 = starts[ep_of_row, :2]
    here = np.asarray(engine.body.pose(forked.body))[:, :2]
    reverse = [reverse_of[e] for e in ep_of_row]
    ret_spec = _spec(engine, RETURN, list(s0), [r.path for r in reverse], 2 * ep_of_row + 1)
    b = len(ep_of_row)
    ret_leg = row_streams.return_keys(ep_keys[ep_of_row], [configs[i].name for i in cfg_of_row])
    k_fork, k_ret = row_keys.split_rows(ret_leg, 2)
    zeros = jnp.zeros((b,), jnp.int32)
    ret_ro = forked.replace(
        tracker=paper_tracker.init_tracker(forked.memory, forked.odom, ready, engine.tracker),
        interfaces=decision.init_interfaces(b),
        policy=engine.policy.reset(forked.policy, jnp.ones((b,), bool), k_fork),
        queue_kind=zeros,
        queue_left=zeros,
        confirm_left=zeros,
        leg_step=zeros,
        status=protocol.start_leg(ready, jnp.asarray(np.linalg.norm(here - s0, axis=1))),
        end_distance=jnp.full((b,), jnp.nan, jnp.float32),
    )
    rc_ret = decision.RowConfig.from_arrays(row_arrays(configs, cfg_of_row))
    ctx_ret = LegContext(instructions, seeds[ep_of_row], scenes)
    ret = _run_leg(
        engine, ret_world, ret_spec, rc_ret, ret_ro, k_ret, n_online, RETURN, progress, ctx_ret
    )

    eps = episode_columns(
        episodes,
        reverse,
        configs,
        cfg_of_row,
        ep_of_row,
        outbound,
        ret,
        engine.protocol,
        batch_index,
    )
    steps = step_columns(episodes, configs, cfg_of_row, ep_of_row, outbound, ret, batch_index)
    return eps, steps


def run(
    engine: Engine,
    episodes: list[Episode],
    scenes: dict[int, Scene],
    configs: list[Configuration],
    out: RunDir,
    progress_factory: Callable | None = None,
) -> None:
    """Every batch not yet saved clean in `out`, in order; each committed to disk when it
    finishes. A batch saved with infrastructure failures is rerun and replaces the saved one
    (RunDir.commit_batch); clean saved batches are kept as they are."""
    if engine.log_features:
        raise ValueError("log_features engines feed run_batch (reliability collection), not run")
    size = engine.runner.batch_episodes
    batches = [episodes[i : i + size] for i in range(0, len(episodes), size)]
    todo = [i for i in range(len(batches)) if i not in out.clean()]
    per_batch = math.ceil(
        (engine.protocol.chunks(engine.protocol.outbound_budget_s) + engine.protocol.confirm_chunks)
        + engine.protocol.chunks(engine.protocol.return_budget_s)
    )
    bar = progress_factory(total=len(todo) * per_batch) if progress_factory else None
    for k, i in enumerate(todo):
        tic = time.perf_counter()
        eps, steps = run_batch(
            engine, batches[i], scenes, configs, i, progress=bar.update if bar else None
        )
        # The batch's wall time stays in the manifest, so a run spread over several resumed
        # sessions still adds up its cost (compilation falls in each session's first batch).
        info = {
            "episodes": len(batches[i]),
            "seconds": round(time.perf_counter() - tic, 3),
            "device": jax.devices()[0].device_kind,  # a run resumed elsewhere says where
        }
        out.commit_batch(i, eps, steps, info)
        if bar:  # legs that end early leave part of the batch's chunk allowance unused
            bar.n = (k + 1) * per_batch
            bar.refresh()
    if bar:
        bar.close()
