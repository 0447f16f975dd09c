"""The embedded default policy: a behavioural surrogate of a VLA (NaVILA), not a VLM.

It sees no images and understands no language. It follows a *drifting belief* of the route its
instruction describes (`obs.path`): its estimate of its own pose is the true pose plus a drift
state that accumulates like odometry (a heading random walk per metre travelled and per radian
turned, and the position error that heading error integrates into), and it steers a pure-pursuit
rule from that believed pose. On top run structured error processes that reproduce NaVILA's
documented closed-loop failures (see `surrogate_errors`): oscillation between opposing turns,
stagnation (small turns in place), sustained directional deviation (a heading bias on the belief
for a stretch, which leaves a position error behind), premature STOP (a small hazard, plus every
STOP its drifted belief places wrongly) and missed STOP (walking on past the believed goal).
Hazards and drift grow with the leg's horizon, are larger on Return legs, and differ per route
by a fixed factor (some instructions are harder; a route and its reverse draw independent
factors, as their views differ).

When a route hint is shown it acts on it with probability `hint_compliance` (the hint's
direction and size replace its own route action), which also removes part of its belief drift
and ends a deviation stretch. Oscillation, stagnation and STOPs take precedence over the hint:
information alone does not make the behaviour consistent.

All randomness comes from the `key` argument: one key per row (or a single key split per row,
rtnav.envs.row_keys), folded per decision (`leg_step`), so a row's draws do not depend on the
rest of the batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from rtnav.envs import row_keys
from rtnav.policies import path_geometry as pg
from rtnav.policies.actions import (
    DEFAULT_VOCABULARY,
    FORWARD,
    LEFT,
    MAX_CHUNKS,
    RIGHT,
    STOP,
    action_toward,
    turn_chunks,
    wrap_angle,
)
from rtnav.policies.oracle_expert import forward_chunks
from rtnav.policies.policy import RETURN, Action, Observation
from rtnav.policies.surrogate_errors import (
    ErrorEpisodes,
    SurrogateMode,
    draw_episodes,
    tick_episodes,
)
from rtnav.policies.surrogate_params import RowParams, SurrogateOverrides, SurrogateParams

M = SurrogateMode


@dataclass(frozen=True)
class SurrogateConfig:
    """Structural constants of the surrogate (not fitted; SurrogateParams holds those)."""

    lookahead: float = 0.8  # m along the route ahead of the believed progress point
    turn_deg: float = 15.0  # believed bearing above which it turns in place
    stop_radius: float = 1.0  # m: it stops where its belief puts the goal this close
    search_ahead: float = 3.0  # m past its progress searched when placing itself on the route
    position_ratio: float = 0.5  # m of position noise std per rad of heading noise std
    turn_drift: float = 0.3  # m-equivalent of heading drift per radian turned
    horizon_decisions: float = 80.0  # hazards grow by 1x per this many decisions of a leg
    max_hazard: float = 0.5  # cap of any scaled per-decision hazard
    mean_oscillation: float = 6.0  # decisions, mean oscillation episode
    mean_stagnation: float = 8.0  # decisions, mean stagnation episode
    mean_deviation: float = 12.0  # decisions, mean deviation stretch
    min_overshoot: int = 6  # least decisions walked past the believed goal on a missed STOP
    mean_overshoot: float = 12.0  # mean decisions walked past the believed goal on a missed STOP
    oscillation_chunks: int = 2  # chunks of each oscillation turn (30 degree)
    # Fraction of the belief drift removed per hint acted on. Hand-chosen: a hint is one weak
    # cue; at 0.5 hints removed nearly every drift failure, at 0 acting on them changed nothing
    # (the surrogate steered back to its belief on the next decision).
    hint_correction: float = 0.05
    route_seed: int = 20250  # seeds the per-route difficulty factor (a property of the route)

    def __post_init__(self) -> None:
        positive = ("lookahead", "stop_radius", "search_ahead", "horizon_decisions")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"SurrogateConfig.{name} must be > 0, got {getattr(self, name)}")
        if not 1 <= self.min_overshoot <= self.mean_overshoot:
            raise ValueError(
                f"SurrogateConfig needs 1 <= min_overshoot <= mean_overshoot, got "
                f"{self.min_overshoot} and {self.mean_overshoot}"
            )
        for name in ("mean_oscillation", "mean_stagnation", "mean_deviation", "mean_overshoot"):
            if not getattr(self, name) >= 1:
                raise ValueError(f"SurrogateConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0 <= self.hint_correction <= 1:
            raise ValueError(
                f"SurrogateConfig.hint_correction must be in [0, 1], got {self.hint_correction}"
            )
        if not 0 < self.max_hazard <= 1:
            raise ValueError(f"SurrogateConfig.max_hazard must be in (0, 1], got {self.max_hazard}")
        if self.oscillation_chunks not in (1, 2, 3):
            raise ValueError(
                f"SurrogateConfig.oscillation_chunks must be 1..3, got {self.oscillation_chunks}"
            )


@struct.dataclass
class SurrogateState:
    """Per-row surrogate state, leading axis B.

    params: RowParams, [B] per field.
    fresh: [B] bool, no decision yet in this leg (the belief anchors at the first one).
    prev_pose: [B, 3] true pose at the previous decision (odometry increments).
    drift: [B, 3] belief minus truth (x m, y m, yaw rad), a deviation stretch's bias aside.
    bias: [B] rad, the deviation bias on the belief's heading at the previous decision.
    progress: [B] m along the route of the believed position, non-decreasing within a leg.
    episodes: ErrorEpisodes, [B] per field.
    missed_u: [B] uniform draw of the leg; the leg misses its STOP if below the chance.
    overshoot_n: [B] int32 decisions it walks past the believed goal on a missed STOP.
    past_goal: [B] int32 decisions since a missed-STOP leg first believed itself at the goal.
    mode: [B] int32 SurrogateMode of the last decision.
    """

    params: RowParams
    fresh: jax.Array
    prev_pose: jax.Array
    drift: jax.Array
    bias: jax.Array
    progress: jax.Array
    episodes: ErrorEpisodes
    missed_u: jax.Array
    overshoot_n: jax.Array
    past_goal: jax.Array
    mode: jax.Array


def route_factor_z(line: pg.Polyline, goal: jax.Array, seed: int) -> jax.Array:
    """Standard normal draw fixed by the route's start and goal (1 cm grid): one row."""
    start = line.start[0]
    key = jax.random.PRNGKey(seed)
    for v in (start[0], start[1], goal[0], goal[1]):
        key = jax.random.fold_in(key, jnp.round(v * 100.0).astype(jnp.int32).astype(jnp.uint32))
    return jax.random.normal(key, ())


def _rotate(v: jax.Array, angle: jax.Array) -> jax.Array:
    c, s = jnp.cos(angle), jnp.sin(angle)
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])


_FITTED_PHRASES = {
    "return_given_outbound": "{configuration} Return rate",
    "one_way": "standalone one-way rate",
    "outbound": "Outbound range",
}


def _fitted_description(fitted: dict | None) -> str:
    if fitted is None:
        return (
            "behavioural surrogate with parameters given by the caller (rtnav.policies."
            "surrogate; not a VLM)"
        )
    configuration = fitted["configuration"].replace("_", "-")
    parts = [
        _FITTED_PHRASES[k].format(configuration=configuration)
        for k in _FITTED_PHRASES
        if k in fitted["targets"]
    ]
    parts += [k for k in fitted["targets"] if k not in _FITTED_PHRASES]
    listed = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
    return (
        f"behavioural surrogate, fitted to the paper's {listed} (rtnav.policies.surrogate; "
        "not a VLM)"
    )


class SurrogatePolicy:
    """Behavioural surrogate VLA (Policy protocol; jittable, no RGB). Not a VLM.

    fitted: what its parameters were fitted to (SurrogateParams.fitted_to of the shipped
    record) when they are the shipped ones, None for parameters given by the caller;
    description: one line naming it as the surrogate and what was fitted."""

    name = "surrogate"
    jittable = True
    needs_rgb = False

    def __init__(
        self,
        params: SurrogateParams | None = None,
        config: SurrogateConfig | None = None,
        overrides: SurrogateOverrides | None = None,
    ):
        self.params = params if params is not None else SurrogateParams.load()
        self.config = config or SurrogateConfig()
        changed = overrides.changed() if overrides is not None else {}
        self.fitted = SurrogateParams.fitted_to() if params is None and not changed else None
        self.description = _fitted_description(self.fitted)
        if changed:  # the shipped fit with some parameters replaced: no longer the fit
            self.params = overrides.apply(self.params)
            listed = ", ".join(f"{k} = {v:g}" for k, v in changed.items())
            self.description = (
                f"behavioural surrogate, the fitted parameters with {listed} (an ablation, not "
                "the fit; rtnav.policies.surrogate; not a VLM)"
            )

    # ------------------------------------------------------------------ state

    def init(self, batch: int, key: jax.Array) -> SurrogateState:
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        z = jnp.zeros((batch,), jnp.float32)
        state = SurrogateState(
            params=RowParams.broadcast(self.params, batch),
            fresh=jnp.ones((batch,), bool),
            prev_pose=jnp.zeros((batch, 3), jnp.float32),
            drift=jnp.zeros((batch, 3), jnp.float32),
            bias=z,
            progress=z,
            episodes=ErrorEpisodes.zeros((batch,)),
            missed_u=z,
            overshoot_n=jnp.zeros((batch,), jnp.int32),
            past_goal=jnp.zeros((batch,), jnp.int32),
            mode=jnp.zeros((batch,), jnp.int32),
        )
        return self.reset(state, jnp.ones((batch,), bool), key)

    def reset(self, state: SurrogateState, rows: jax.Array, key: jax.Array) -> SurrogateState:
        """New leg on rows [B] bool: belief re-anchored, error processes and the leg's
        missed-STOP draw renewed. Other rows are returned unchanged."""
        rows = jnp.asarray(rows, bool)
        lo = self.config.min_overshoot
        p = 1.0 / (self.config.mean_overshoot - lo + 1.0)

        def draws(k):
            k1, k2, k3 = jax.random.split(k, 3)
            extra = jax.random.geometric(k2, p, dtype=jnp.int32) if p < 1 else jnp.int32(1)
            sign = jnp.where(jax.random.bernoulli(k3), 1, -1).astype(jnp.int32)
            return jax.random.uniform(k1, ()), lo - 1 + extra, sign

        b = rows.shape[0]
        u, n, sign = jax.vmap(draws)(row_keys.per_row(key, b))
        fresh = SurrogateState(
            params=state.params,
            fresh=jnp.ones((b,), bool),
            prev_pose=jnp.zeros((b, 3), jnp.float32),
            drift=jnp.zeros((b, 3), jnp.float32),
            bias=jnp.zeros((b,), jnp.float32),
            progress=jnp.zeros((b,), jnp.float32),
            episodes=ErrorEpisodes.zeros((b,)).replace(osc_sign=sign),
            missed_u=u.astype(jnp.float32),
            overshoot_n=n,
            past_goal=jnp.zeros((b,), jnp.int32),
            mode=jnp.zeros((b,), jnp.int32),
        )
        return _select_rows(rows, fresh, state)

    def with_params(
        self, state: SurrogateState, params: SurrogateParams, rows: jax.Array | None = None
    ) -> SurrogateState:
        """The state with `params` on rows [B] bool (all rows when None)."""
        if rows is None:
            rows = jnp.ones(state.fresh.shape, bool)
        return state.replace(params=state.params.where(jnp.asarray(rows, bool), params))

    # ------------------------------------------------------------------ decisions

    def act(
        self, state: SurrogateState, obs: Observation, key: jax.Array
    ) -> tuple[SurrogateState, Action]:
        keys = row_keys.fold_rows(
            row_keys.per_row(key, state.fresh.shape[0]), jnp.asarray(obs.leg_step, jnp.int32)
        )
        new, kind, chunks = jax.vmap(self._decide)(state, obs, keys)
        return new, Action(kind=kind, chunks=chunks)

    def _decide(
        self, st: SurrogateState, obs: Observation, key: jax.Array
    ) -> tuple[SurrogateState, jax.Array, jax.Array]:
        """One row's decision (all fields scalars, path [W, 2])."""
        c, p = self.config, st.params
        k_drift, k_hint, k_ep, k_stop, k_stag = jax.random.split(key, 5)
        pose = jnp.asarray(obs.pose, jnp.float32)
        line = pg.polyline(obs.path, obs.path_mask)

        # Leg difficulty: Return legs, the route's own factor, and the horizon.
        leg = jnp.where(obs.phase == RETURN, p.return_difficulty, 1.0)
        route = jnp.exp(p.route_difficulty_spread * route_factor_z(line, obs.goal, c.route_seed))
        horizon = 1.0 + obs.leg_step.astype(jnp.float32) / c.horizon_decisions

        def hazard(h):
            return jnp.clip(h * leg * route * horizon, 0.0, c.max_hazard)

        ep = draw_episodes(
            st.episodes,
            hazard(p.oscillation_hazard),
            hazard(p.stagnation_hazard),
            hazard(p.deviation_hazard),
            k_ep,
            c.mean_oscillation,
            c.mean_stagnation,
            c.mean_deviation,
        )
        comply = obs.hint_shown & (jax.random.uniform(k_hint, ()) < p.hint_compliance)
        # Acting on a hint ends a deviation stretch: the hint says which way the route goes.
        ep = ep.replace(dev_left=jnp.where(comply, 0, ep.dev_left))
        deviating = ep.dev_left > 0
        bias = jnp.where(deviating, ep.dev_sign * jnp.deg2rad(p.deviation_deg), 0.0)

        # Odometry-like belief drift from the true motion since the previous decision, which
        # was integrated with the heading error of that decision (a deviation stretch's bias
        # included, so a stretch leaves a position error behind).
        prev = jnp.where(st.fresh, pose, st.prev_pose)
        delta = pose[:2] - prev[:2]
        dist = jnp.linalg.norm(delta)
        dturn = jnp.abs(wrap_angle(pose[2] - prev[2]))
        sigma = p.drift_rate * leg * route
        n = jax.random.normal(k_drift, (3,))
        e_yaw = st.drift[2]
        e_xy = (
            st.drift[:2]
            + _rotate(delta, e_yaw + st.bias)
            - delta
            + sigma * c.position_ratio * jnp.sqrt(dist) * n[1:]
        )
        e_yaw = e_yaw + sigma * jnp.sqrt(dist + c.turn_drift * dturn) * n[0]
        drift = jnp.where(st.fresh, 0.0, jnp.concatenate([e_xy, e_yaw[None]]))
        drift = jnp.where(comply, drift * (1.0 - c.hint_correction), drift)
        belief_yaw = wrap_angle(pose[2] + drift[2] + bias)
        belief = jnp.concatenate([pose[:2] + drift[:2], belief_yaw[None]])

        s, _ = pg.project(line, belief[:2], st.progress, st.progress + c.search_ahead)
        progress = jnp.maximum(st.progress, s)
        goal_dist = jnp.linalg.norm(obs.goal - belief[:2])
        at_goal = goal_dist <= c.stop_radius

        # Missed STOP: once its belief reaches the goal it walks on for overshoot_n decisions.
        missed = st.missed_u < jnp.clip(p.missed_stop_prob * leg * route, 0.0, 1.0)
        past = jnp.where(missed & (at_goal | (st.past_goal > 0)), st.past_goal + 1, st.past_goal)
        overshooting = missed & (past > 0)
        late_stop = overshooting & (past > st.overshoot_n)

        # Overshooting, it keeps heading the way the route ended.
        beyond = belief[:2] + pg.end_direction(line) * c.lookahead
        target = jnp.where(overshooting, beyond, pg.point_at(line, progress + c.lookahead))
        bearing, _ = pg.body_bearing(belief, target)
        fwd = jnp.where(overshooting, MAX_CHUNKS, forward_chunks(goal_dist, c.stop_radius))
        route_kind, route_chunks = action_toward(bearing, c.turn_deg, fwd)

        hint_kind = jnp.select(
            [obs.hint_direction == 1, obs.hint_direction == 2], [LEFT, RIGHT], FORWARD
        )
        step = DEFAULT_VOCABULARY.forward_step
        hint_fwd = jnp.clip(jnp.floor(obs.hint_distance / step) + 1, 1, MAX_CHUNKS)
        hint_chunks = jnp.where(hint_kind == FORWARD, hint_fwd, turn_chunks(obs.hint_bearing))

        premature = jax.random.uniform(k_stop, ()) < hazard(p.premature_stop_hazard)
        stag_kind = jnp.where(jax.random.bernoulli(k_stag), LEFT, RIGHT)
        osc_kind = jnp.where(ep.osc_sign > 0, LEFT, RIGHT)

        # Takeover failures and STOPs come first: a hint informs, it does not make the
        # behaviour consistent (that is the arbiter's and the verifier's job).
        mode = jnp.select(
            [
                premature,
                late_stop,
                at_goal & ~missed,
                ep.osc_left > 0,
                ep.stag_left > 0,
                comply,
                overshooting,
                deviating,
            ],
            [
                M.PREMATURE_STOP,
                M.LATE_STOP,
                M.BELIEF_STOP,
                M.OSCILLATION,
                M.STAGNATION,
                M.HINT,
                M.OVERSHOOT,
                M.DEVIATION,
            ],
            M.NOMINAL,
        ).astype(jnp.int32)
        stop = (mode == M.PREMATURE_STOP) | (mode == M.LATE_STOP) | (mode == M.BELIEF_STOP)
        kind = jnp.select(
            [stop, mode == M.HINT, mode == M.OSCILLATION, mode == M.STAGNATION],
            [STOP, hint_kind, osc_kind, stag_kind],
            route_kind,
        ).astype(jnp.int32)
        chunks = jnp.select(
            [stop, mode == M.HINT, mode == M.OSCILLATION, mode == M.STAGNATION],
            [0, hint_chunks, c.oscillation_chunks, 1],
            route_chunks,
        ).astype(jnp.int32)

        new = st.replace(
            fresh=jnp.bool_(False),
            prev_pose=pose,
            drift=drift.astype(jnp.float32),
            bias=bias.astype(jnp.float32),
            progress=progress.astype(jnp.float32),
            episodes=tick_episodes(ep),
            past_goal=past.astype(jnp.int32),
            mode=mode,
        )
        return new, kind, chunks


def _select_rows(rows: jax.Array, new, old):
    """Pytree with `new`'s leaves on rows [B] and `old`'s elsewhere."""

    def pick(a, b):
        return jnp.where(rows.reshape(rows.shape + (1,) * (a.ndim - 1)), a, b)

    return jax.tree_util.tree_map(pick, new, old)
