"""The batched rollout: per-row state of a leg and the compiled step that advances every row
by one 0.5 s chunk.

Per chunk: rows whose action queue is empty decide (route estimate -> hint -> policy ->
follower / arbiter / stuck recovery / verifier), then every row executes one chunk of its
queued action, the LiDAR scans, Outbound rows record anchors, and the protocol accounts the
chunk. An Outbound STOP within the success radius starts the in-place confirmation scan;
when it completes the final anchor is recorded and the row is ready to Return.

A chunk is `pre_decision` (estimate, hint, Observation; which rows decide), the policy, and
`post_decision` (interfaces, queue, body, scan, memory, protocol, log). A jittable policy is
fused between them (`chunk_step`, scanned over a block by `make_block`); a host policy runs
between the two jitted halves of `make_host_step` on the deciding rows only
(rtnav.evaluation.runner).

Rows are ordered so that the ones with an online (ICP) estimate come first: the tracker's
registrations run on that static slice only, the oracle estimate (cheap) on all rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rtnav import protocol
from rtnav.envs import lidar, row_keys
from rtnav.envs.bodies.body import Body, BodyState
from rtnav.evaluation import row_streams
from rtnav.evaluation.configurations import ESTIMATE_ONLINE
from rtnav.interfaces import decision
from rtnav.kernels import pose2d
from rtnav.kernels.voxel import voxel_downsample
from rtnav.memory import odometry, route_memory
from rtnav.policies.actions import LEFT, chunk_command
from rtnav.policies.policy import RETURN, Action, Observation, Policy
from rtnav.reliability.guard import GuardConfig, ReliabilityModel
from rtnav.tracking import belief_tracker, paper_tracker
from rtnav.tracking import oracle as route_oracle
from rtnav.tracking.belief_config import BELIEF_COLUMNS
from rtnav.tracking.paper_tracker import DEFAULT_MODEL
from rtnav.tracking.tracker_config import TrackerConfig
from rtnav.tracking.tracker_state import TrackerState, merge


@struct.dataclass
class LegSpec:
    """What each row's current leg asks, [B] unless noted (fixed through the leg).

    phase: OUTBOUND or RETURN. goal: [B, 2] world metres (Return: the Outbound start s0).
    path: [B, W, 2] the leg instruction's route, world metres; path_mask: [B, W].
    instruction_id: [B] index into the run's instruction table.
    budget: [B] int32 chunks the leg may take (data, so both legs share one compile).
    """

    phase: jax.Array
    goal: jax.Array
    path: jax.Array
    path_mask: jax.Array
    instruction_id: jax.Array
    budget: jax.Array


@struct.dataclass
class Rollout:
    """Everything that changes during a leg, leading axis B."""

    body: BodyState
    odom: odometry.Odometry
    memory: route_memory.RouteMemory
    tracker: TrackerState
    interfaces: decision.InterfaceStates
    policy: Any
    scan_pts: jax.Array  # [B, P, 2] voxelised current scan, body frame
    scan_mask: jax.Array  # [B, P]
    queue_kind: jax.Array  # [B] int32 action being executed
    queue_left: jax.Array  # [B] int32 chunks of it still to run
    confirm_left: jax.Array  # [B] int32 chunks of the confirmation scan still to run
    leg_step: jax.Array  # [B] int32 decisions taken in the leg
    status: protocol.LegStatus
    outbound_ok: jax.Array  # [B] bool: valid Outbound STOP within the radius
    ready: jax.Array  # [B] bool: confirmation done, memory finalised
    end_distance: jax.Array  # [B] m to the goal when the leg ended (NaN while running)


@dataclass(frozen=True)
class StepSettings:
    """Static settings of the compiled chunk step."""

    lidar: lidar.LidarConfig
    protocol: protocol.ProtocolConfig
    memory: route_memory.MemoryConfig
    tracker: TrackerConfig
    n_online: int  # rows [0, n_online) use the online estimate
    reliability: ReliabilityModel = DEFAULT_MODEL  # scores the online rows' route estimates
    log_features: bool = False  # add the estimate's feature vector [B, F] to the logs
    belief: bool = True  # compile the belief tracker for online rows with rc.belief (False:
    # a run without such rows skips its compile; its rows would fall back to the paper's)
    seed_sets: tuple[bool, bool] = (True, True)  # compile the tracker's (24-seed grid, near)
    # tracking registrations; a set no online row uses is skipped (see leg_uses)
    interfaces: decision.InterfacesConfig = decision.DEFAULT_INTERFACES
    oracle: route_oracle.OracleTargetConfig = route_oracle.DEFAULT_ORACLE_TARGET


def leg_uses(rc: decision.RowConfig, n_online: int) -> tuple[bool, tuple[bool, bool]]:
    """(belief, seed_sets) of a leg's rows for StepSettings: whether any online row takes the
    belief tracker, and whether any online row registers the 24-seed grid / the near seeds.
    A branch no row takes is only ever skipped at run time (lax.cond on no row), so leaving it
    out of the compile changes no result and saves its compile time."""
    near = np.asarray(rc.tracker_rules.near_seeds)[:n_online].astype(bool)
    belief = np.asarray(rc.belief)[:n_online].astype(bool)
    online = np.asarray(rc.estimate)[:n_online] == ESTIMATE_ONLINE
    return bool((belief & online).any()), (bool((~near).any()), bool(near.any()))


def _rows(x: jax.Array, mask: jax.Array) -> jax.Array:
    return mask.reshape((-1,) + (1,) * (x.ndim - 1))


def select(mask: jax.Array, new, old):
    """Tree-wise new where mask [B], else old."""
    return jax.tree.map(lambda a, b: jnp.where(_rows(a, mask), a, b), new, old)


def voxel_scan(scan: lidar.Scan, memory: route_memory.MemoryConfig) -> tuple[jax.Array, jax.Array]:
    return voxel_downsample(scan.points, scan.mask, memory.voxel, memory.points)


def _estimate(ro: Rollout, rc: decision.RowConfig, true_pose, rows, s: StepSettings):
    """Route estimates of every row (online on the first n_online rows, oracle elsewhere) and
    the tracker state updated on `rows`.

    Online rows with rc.belief take the belief tracker's estimate (rtnav.tracking.belief_tracker);
    it runs only when some deciding row needs it (lax.cond), so runs without belief rows compute
    what they computed before. `true_current` (a label for the logs) advances by the oracle's
    rule from simulator pose on every row.
    """
    tr_or, est = route_oracle.oracle_estimate(
        ro.memory, true_pose, ro.tracker, s.tracker, oracle=s.oracle
    )
    tracker = merge(rows, tr_or, ro.tracker)
    n = s.n_online
    if n > 0:
        head = jax.tree.map(lambda x: x[:n], (ro.tracker, ro.memory, ro.odom))
        guard = GuardConfig(thresholds=rc.thresholds[:n], mode=rc.gate[:n])
        tr_on, est_on = paper_tracker.track(
            head[0], head[1], head[2], ro.scan_pts[:n], ro.scan_mask[:n], s.tracker,
            model=s.reliability, guard=guard, rules=rc.tracker_head(n), seed_sets=s.seed_sets,
        )  # fmt: skip
        online = rc.estimate[:n] == ESTIMATE_ONLINE
        believe = online & rc.belief[:n]
        paper = online & ~believe

        def run_belief(_):
            return belief_tracker.track(
                head[0], head[1], head[2], ro.scan_pts[:n], ro.scan_mask[:n], s.tracker,
                model=s.reliability, guard=guard,
            )  # fmt: skip

        def no_belief(_):
            return head[0], est_on

        if s.belief:
            tr_b, est_b = jax.lax.cond(jnp.any(believe & rows[:n]), run_belief, no_belief, None)
        else:
            believe = jnp.zeros_like(believe)
            paper = online
            tr_b, est_b = no_belief(None)

        def splice(full, part, part_b):
            mixed = jnp.where(_rows(part, paper), part, full[:n])
            return full.at[:n].set(jnp.where(_rows(part_b, believe), part_b, mixed))

        est = jax.tree.map(splice, est, est_on, est_b)
        t_head = jax.tree.map(lambda x: x[:n], tracker)
        t_head = merge(rows[:n] & paper, tr_on, t_head)
        t_head = merge(rows[:n] & believe, tr_b, t_head)
        tracker = jax.tree.map(lambda full, part: full.at[:n].set(part), tracker, t_head)
    true_target = route_oracle.oracle_target(
        ro.memory, true_pose, ro.tracker.true_current, s.oracle
    )
    reached = jnp.where(
        ro.tracker.active & (ro.memory.count > 1), true_target + 1, ro.tracker.true_current
    )
    tracker = tracker.replace(true_current=jnp.where(rows, reached, tracker.true_current))
    return tracker, est


@struct.dataclass
class PreDecision:
    """A chunk before the policy, leading axis B: who decides and what it sees.

    deciding: [B] bool, active rows whose action queue is empty. obs: the policy's
    Observation of every row. hint: D1 fields (route_hint.HintFields). est: the route
    estimate of every row. tracker: tracker state updated on the deciding Return rows.
    true_pose: [B, 3] the body's pose before the chunk. in_return: [B] bool.
    """

    deciding: jax.Array
    obs: Observation
    hint: Any
    est: Any
    tracker: TrackerState
    true_pose: jax.Array
    in_return: jax.Array


def pre_decision(
    body: Body, s: StepSettings, world, spec: LegSpec, rc: decision.RowConfig, ro: Rollout
) -> PreDecision:
    """The part of a chunk before the policy: route estimate, hint, Observation. Reads no
    budget and no randomness."""
    del world  # the estimate reads the rollout's scans, not the world
    true_pose = body.pose(ro.body)
    in_return = spec.phase == RETURN
    deciding = ro.status.active & (ro.queue_left == 0)

    tracker, est = _estimate(ro, rc, true_pose, deciding & in_return, s)
    hint = decision.hint(est, rc, in_return, s.interfaces)
    obs = Observation(
        phase=spec.phase,
        leg_step=ro.leg_step,
        instruction_id=spec.instruction_id,
        path=spec.path,
        path_mask=spec.path_mask,
        goal=spec.goal,
        pose=true_pose,
        hint_shown=hint.shown,
        hint_direction=hint.direction,
        hint_bearing=est.bearing,
        hint_distance=est.distance,
        hint_remaining=est.remaining,
    )
    return PreDecision(
        deciding=deciding,
        obs=obs,
        hint=hint,
        est=est,
        tracker=tracker,
        true_pose=true_pose,
        in_return=in_return,
    )


def post_decision(
    body: Body,
    s: StepSettings,
    world,
    spec: LegSpec,
    rc: decision.RowConfig,
    ro: Rollout,
    pre: PreDecision,
    policy_new: Any,
    proposal: Action,
    k_body: jax.Array,
    k_scan: jax.Array,
    infra: jax.Array | None = None,
    policy_reason: jax.Array | None = None,
) -> tuple[Rollout, dict]:
    """The part of a chunk after the policy: interfaces, queue, body step, scan, memory,
    protocol, log. policy_new: the policy state after act (kept on deciding rows);
    proposal: the policy's Action [B] (read on deciding rows only).

    infra: [B] bool or None. Deciding rows with infra True got no action (no policy server
    answered): they execute nothing and end with END_INFRASTRUCTURE; their failed call is
    not a decision (not logged as one, leg_step unchanged). None: no row failed.
    policy_reason: [B] int32 or None, the policy's own reason code of each decision (a host
    policy's parser fallback or remote codes, rtnav.reason_codes); None: 0 (none).
    """
    true_pose, in_return, est, hint = pre.true_pose, pre.in_return, pre.est, pre.hint
    if infra is None:
        failed = None
        deciding = pre.deciding
    else:
        failed = pre.deciding & infra
        deciding = pre.deciding & ~failed
    outcome, interfaces = decision.after_policy(
        proposal,
        est,
        rc,
        in_return,
        ro.interfaces,
        ro.memory.pose[..., :2],
        ro.memory.valid,
        ro.odom.pose,
        ro.scan_pts,
        ro.scan_mask,
        s.interfaces,
        measured_pose=pre.true_pose,
    )
    interfaces = select(deciding & in_return, interfaces, ro.interfaces)
    policy_state = select(deciding, policy_new, ro.policy)
    stop_exec = deciding & outcome.stop
    queue_kind = jnp.where(deciding, outcome.kind, ro.queue_kind)
    queue_left = jnp.where(deciding & ~outcome.stop, outcome.chunks, ro.queue_left)
    queue_left = jnp.where(stop_exec, 0, queue_left)

    goal_dist = jnp.linalg.norm(true_pose[:, :2] - spec.goal, axis=-1)
    outbound_ok = ro.outbound_ok | (
        stop_exec & ~in_return & (goal_dist <= s.protocol.success_radius)
    )
    starts_confirm = stop_exec & ~in_return & (goal_dist <= s.protocol.success_radius)
    confirm_left = jnp.where(starts_confirm, s.protocol.confirm_chunks, ro.confirm_left)

    confirming = confirm_left > 0
    moving = (ro.status.active & ~stop_exec & (queue_left > 0)) | confirming
    kind_now = jnp.where(confirming, LEFT, queue_kind)
    cmd = chunk_command(kind_now) * moving[:, None].astype(jnp.float32)
    body_state = body.step(world, ro.body, cmd, k_body)
    odom = odometry.integrate_command(ro.odom, cmd, s.protocol.chunk_seconds)
    queue_left = jnp.where(moving & ~confirming, queue_left - 1, queue_left)
    confirm_left = jnp.where(confirming, confirm_left - 1, confirm_left)

    scan = lidar.scan(world, body, body_state, k_scan, s.lidar)
    pts, msk = voxel_scan(scan, s.memory)
    new_pose = body.pose(body_state)
    recording = ~in_return & ro.status.active & ~stop_exec
    if failed is not None:  # a row that ends here records nothing more
        recording = recording & ~failed
    memory = route_memory.record(ro.memory, odom, pts, msk, new_pose, recording, s.memory)
    finishing = confirming & (confirm_left == 0)
    memory = route_memory.finalize(memory, odom, pts, msk, new_pose, finishing, s.memory)

    moved = jnp.linalg.norm(new_pose[:, :2] - true_pose[:, :2], axis=-1)
    turned = pose2d.wrap_angle(new_pose[:, 2] - true_pose[:, 2])
    new_goal_dist = jnp.linalg.norm(new_pose[:, :2] - spec.goal, axis=-1)
    status = protocol.after_chunk(
        ro.status,
        stop_exec,
        moved,
        turned,
        new_goal_dist,
        spec.budget,
        body_state.fallen,
        s.protocol,
        infrastructure=failed,
    )
    ended = ro.status.active & ~status.active
    end_distance = jnp.where(ended, jnp.where(stop_exec, goal_dist, new_goal_dist), ro.end_distance)

    target_true = route_memory.take(ro.memory.true_pose, est.anchor_index)
    rel_true = pose2d.compose(pose2d.invert(true_pose), target_true)
    # Labels: the target by true progress (the oracle's rule) and its true bearing.
    true_target_idx = jnp.maximum(pre.tracker.true_current - 1, 0).astype(jnp.int32)
    rel_tt = pose2d.compose(
        pose2d.invert(true_pose), route_memory.take(ro.memory.true_pose, true_target_idx)
    )
    log = {
        "deciding": deciding,
        "active": ro.status.active,
        "x": true_pose[:, 0],
        "y": true_pose[:, 1],
        "yaw": true_pose[:, 2],
        "goal_distance": goal_dist,
        "proposed_kind": outcome.proposed_kind,
        "proposed_chunks": outcome.proposed_chunks,
        "policy_kind": proposal.kind,
        "policy_reason": (
            jnp.zeros_like(proposal.kind) if policy_reason is None else policy_reason
        ).astype(jnp.int32),
        "kind": outcome.kind,
        "chunks": outcome.chunks,
        "stop": stop_exec,
        "hint_shown": hint.shown,
        "hint_reason": hint.reason,
        "arbiter_reason": outcome.arbiter_reason,
        "overridden": outcome.overridden,
        "stuck_reason": outcome.stuck_reason,
        "verifier_reason": outcome.verifier_reason,
        "follower_reason": outcome.follower_reason,
        "track_outcome": est.outcome,
        "anchor_index": est.anchor_index,
        "bearing": est.bearing,
        "distance": est.distance,
        "home_distance": est.home_distance,
        "confidence": est.confidence,
        "r_pose": est.reliability[:, 0],
        "r_bearing": est.reliability[:, 1],
        "r_distance": est.reliability[:, 2],
        "true_bearing": jnp.arctan2(rel_true[:, 1], rel_true[:, 0]),
        "true_distance": jnp.linalg.norm(rel_true[:, :2], axis=-1),
        "registrations": est.registrations,
        "true_anchor_index": true_target_idx,
        "true_target_bearing": jnp.arctan2(rel_tt[:, 1], rel_tt[:, 0]),
        **{name: est.belief[:, i] for i, name in enumerate(BELIEF_COLUMNS)},
        "contacts": body_state.contacts,
    }
    if s.log_features:
        log["features"] = est.features
    new = Rollout(
        body=body_state,
        odom=odom,
        memory=memory,
        tracker=pre.tracker,
        interfaces=interfaces,
        policy=policy_state,
        scan_pts=pts,
        scan_mask=msk,
        queue_kind=queue_kind,
        queue_left=queue_left,
        confirm_left=confirm_left,
        leg_step=ro.leg_step + deciding.astype(jnp.int32),
        status=status,
        outbound_ok=outbound_ok,
        ready=ro.ready | finishing,
        end_distance=end_distance,
    )
    return new, log


def chunk_step(
    body: Body,
    policy: Policy,
    s: StepSettings,
    world,
    spec: LegSpec,
    rc: decision.RowConfig,
    ro: Rollout,
    key: jax.Array,
) -> tuple[Rollout, dict]:
    """Advance every row by one chunk with a jittable policy (pre_decision, policy.act on
    every row, post_decision); returns the new rollout and this chunk's log [B].
    key: [B, 2] the chunk's per-row keys (row_streams: fold_in(leg key, t))."""
    k_pol, k_body, k_scan = row_keys.split_rows(key, 3)
    pre = pre_decision(body, s, world, spec, rc, ro)
    policy_new, proposal = policy.act(ro.policy, pre.obs, k_pol)
    return post_decision(body, s, world, spec, rc, ro, pre, policy_new, proposal, k_body, k_scan)


def running(ro: Rollout) -> jax.Array:
    """Scalar bool: some row still acts or confirms."""
    return jnp.any(ro.status.active | (ro.confirm_left > 0))


def make_block(body: Body, policy: Policy, s: StepSettings, length: int):
    """A jitted function advancing `length` chunks: (world, spec, rc, ro, keys [B, 2] of the
    rows' legs, t0) -> (ro, logs with leading axis [length, B])."""

    def block(world, spec, rc, ro, keys, t0):
        def one(carry, t):
            ro = carry
            ro, log = chunk_step(body, policy, s, world, spec, rc, ro, row_keys.fold_rows(keys, t))
            log["t"] = jnp.full(ro.leg_step.shape, t, jnp.int32)
            return ro, log

        return jax.lax.scan(one, ro, t0 + jnp.arange(length))

    return jax.jit(block)


def make_host_step(body: Body, s: StepSettings):
    """The host path's two jitted halves of a chunk (for policies with jittable False):

    pre(world, spec, rc, ro, keys, t) -> (PreDecision, k_policy [B, 2])
    post(world, spec, rc, ro, pre, kind [B], chunks [B], infra [B] bool, reason [B], keys, t)
        -> (ro, log [B])

    Between them the host asks the policy for the deciding rows and scatters its answers into
    kind/chunks (other rows' entries are ignored). The same keys as make_block's, so a host
    policy that answers like a jittable one gives the same decisions and outcomes; floats agree
    to float32 rounding (the two halves compile and fuse apart)."""

    def pre(world, spec, rc, ro, keys, t):
        k_pol, _, _ = row_streams.chunk_keys(keys, t)
        return pre_decision(body, s, world, spec, rc, ro), k_pol

    def post(world, spec, rc, ro, pre, kind, chunks, infra, reason, keys, t):
        _, k_body, k_scan = row_streams.chunk_keys(keys, t)
        proposal = Action(kind=kind, chunks=chunks)
        ro, log = post_decision(
            body, s, world, spec, rc, ro, pre, ro.policy, proposal, k_body, k_scan, infra, reason
        )
        log["t"] = jnp.full(ro.leg_step.shape, t, jnp.int32)
        return ro, log

    return jax.jit(pre), jax.jit(post)
