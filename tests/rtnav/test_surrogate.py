"""Behavioural surrogate VLA: each error process alone shows its signature (exact unicycle
kinematics, no physics), with every process off it acts as the oracle expert, determinism,
masked reset, batch/row consistency, the hint, the parameter record, the calibration search on
a synthetic problem with a known optimum, and a closed-loop check on office scenes."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.envs.bodies.kinematic import KinematicBody
from rtnav.envs.episodes import scene_episodes
from rtnav.envs.scenes import make_scene
from rtnav.envs.world import build_world
from rtnav.policies import path_geometry as pg
from rtnav.policies.actions import FORWARD, LEFT, RIGHT, STOP, action_displacement
from rtnav.policies.leg_rollout import RolloutConfig, make_leg_rollout, pad_paths
from rtnav.policies.oracle_expert import ExpertConfig, OracleExpert
from rtnav.policies.policy import OUTBOUND, RETURN, Observation
from rtnav.policies.surrogate import SurrogateConfig, SurrogatePolicy, route_factor_z
from rtnav.policies.surrogate_errors import SurrogateMode as M
from rtnav.policies.surrogate_fit import ERROR_SCALE, Knob, fit
from rtnav.policies.surrogate_params import DEFAULT_PARAMS_PATH, SurrogateParams

B = 16
W = 8
STEPS = 48
LENGTH = 20.0
# A straight 20 m route along +x (waypoints every ~3 m), the robot at its start facing along.
PATH = np.stack([np.linspace(0.0, LENGTH, W), np.zeros(W)], axis=1).astype(np.float32)
START = np.array([0.0, 0.0, 0.0], np.float32)

QUIET = SurrogateParams(
    drift_rate=0.0,
    deviation_hazard=0.0,
    deviation_deg=35.0,
    oscillation_hazard=0.0,
    stagnation_hazard=0.0,
    premature_stop_hazard=0.0,
    missed_stop_prob=0.0,
    return_difficulty=1.0,
    route_difficulty_spread=0.0,
    hint_compliance=0.0,
)
"""Every error process off: the surrogate is then a plain route follower."""


def make_obs(path, pose, phase, leg_step, hint=None) -> Observation:
    b = pose.shape[0]
    mask = jnp.ones(path.shape[:2], bool)
    line = pg.polyline(path, mask)
    z = jnp.zeros((b,), jnp.float32)
    zi = jnp.zeros((b,), jnp.int32)
    shown, direction, bearing, dist, rem = hint if hint is not None else (zi > 0, zi, z, z, z)
    return Observation(
        phase=phase,
        leg_step=leg_step,
        instruction_id=zi,
        path=path,
        path_mask=mask,
        goal=pg.point_at(line, line.total),
        pose=pose,
        hint_shown=shown,
        hint_direction=direction,
        hint_bearing=bearing,
        hint_distance=dist,
        hint_remaining=rem,
    )


def unicycle(pose: jnp.ndarray, kind: jnp.ndarray, chunks: jnp.ndarray) -> jnp.ndarray:
    """Exact commanded motion of whole actions: forward along yaw, or turn in place."""
    dist, dyaw = action_displacement(kind, chunks)
    x = pose[:, 0] + dist * jnp.cos(pose[:, 2])
    y = pose[:, 1] + dist * jnp.sin(pose[:, 2])
    return jnp.stack([x, y, pose[:, 2] + dyaw], axis=1)


@pytest.fixture(scope="module")
def policy() -> SurrogatePolicy:
    return SurrogatePolicy(params=QUIET)


@pytest.fixture(scope="module")
def act(policy):
    return jax.jit(policy.act)


@pytest.fixture(scope="module")
def drive(policy):
    """Jitted decision loop on the straight route with exact kinematics: fn(state, phase,
    key) -> (state, kinds [B, T], chunks [B, T], modes [B, T], poses [B, T+1, 3])."""
    path = jnp.broadcast_to(jnp.asarray(PATH), (B, W, 2))

    def run(state, phase, key):
        def decide(carry, t):
            state, pose, done = carry
            obs = make_obs(path, pose, phase, jnp.full((B,), t, jnp.int32))
            new, a = policy.act(state, obs, jax.random.fold_in(key, t))
            kind = jnp.where(done, STOP, a.kind)
            chunks = jnp.where(done, 0, a.chunks)
            state = jax.tree_util.tree_map(
                lambda n, o: jnp.where(done.reshape((B,) + (1,) * (n.ndim - 1)), o, n), new, state
            )
            mode = jnp.where(done, -1, state.mode)
            return (state, unicycle(pose, kind, chunks), done | (kind == STOP)), (
                kind,
                chunks,
                mode,
                pose,
            )

        pose0 = jnp.broadcast_to(jnp.asarray(START), (B, 3))
        (state, pose, _), (kinds, chunks, modes, poses) = jax.lax.scan(
            decide, (state, pose0, jnp.zeros((B,), bool)), jnp.arange(STEPS)
        )
        poses = jnp.concatenate([jnp.swapaxes(poses, 0, 1), pose[:, None]], axis=1)
        return state, kinds.T, chunks.T, modes.T, poses

    return jax.jit(run)


def run_with(policy, drive, params: SurrogateParams, phase=OUTBOUND, seed=0):
    key = jax.random.PRNGKey(seed)
    state = policy.with_params(policy.init(B, key), params)
    out = drive(state, jnp.full((B,), phase, jnp.int32), key)
    return tuple(np.asarray(x) for x in out[1:])


def runs(mask_row: np.ndarray) -> list[tuple[int, int]]:
    """(start, end) index ranges of consecutive True entries."""
    out, start = [], None
    for i, m in enumerate(list(mask_row) + [False]):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append((start, i))
            start = None
    return out


# ----------------------------------------------------------------------------- no errors


def test_with_every_error_off_it_acts_as_the_oracle_expert(policy, drive):
    """Same lookahead / turn / stop rule on an exact belief: identical decisions."""
    kinds, chunks, modes, poses = run_with(policy, drive, QUIET)
    oracle = OracleExpert(
        ExpertConfig(
            lookahead=policy.config.lookahead,
            turn_deg=policy.config.turn_deg,
            stop_radius=policy.config.stop_radius,
            search_ahead=policy.config.search_ahead,
        )
    )
    path = jnp.broadcast_to(jnp.asarray(PATH), (B, W, 2))
    ostate = oracle.init(B, None)
    oracle_act = jax.jit(oracle.act)
    for t in range(STEPS):
        live = modes[:, t] >= 0
        if not live.any():
            break
        zi = jnp.zeros((B,), jnp.int32)
        obs = make_obs(path, jnp.asarray(poses[:, t]), zi, zi)
        ostate, a = oracle_act(ostate, obs, None)
        np.testing.assert_array_equal(np.asarray(a.kind)[live], kinds[live, t])
        np.testing.assert_array_equal(np.asarray(a.chunks)[live], chunks[live, t])
    # It walks the whole route and stops at its end.
    final = poses[:, -1]
    assert np.all(np.abs(final[:, 0] - LENGTH) <= 1.0) and np.all(np.abs(final[:, 1]) < 1e-3)
    stops = kinds == STOP
    assert np.all(stops.any(axis=1))
    assert set(modes[stops & (modes >= 0)].tolist()) == {int(M.BELIEF_STOP)}


# ----------------------------------------------------------------------------- signatures


def test_oscillation_alone_alternates_opposing_turns(policy, drive):
    kinds, chunks, modes, _ = run_with(policy, drive, replace(QUIET, oscillation_hazard=0.5))
    osc = modes == M.OSCILLATION
    assert osc.mean() > 0.3
    long_runs = 0
    for r in range(B):
        for a, b in runs(osc[r]):
            seq = kinds[r, a:b]
            assert set(seq.tolist()) <= {LEFT, RIGHT}
            assert np.all(seq[1:] != seq[:-1]), seq  # strictly alternating
            long_runs += b - a >= 4
    assert long_runs >= B // 2
    # Without it, the same route never turns at all.
    base = run_with(policy, drive, QUIET)[0]
    assert not np.isin(base, [LEFT, RIGHT]).any()


def test_stagnation_alone_turns_in_place_without_progress(policy, drive):
    kinds, chunks, modes, poses = run_with(policy, drive, replace(QUIET, stagnation_hazard=0.5))
    stag = modes == M.STAGNATION
    assert stag.mean() > 0.3
    assert set(kinds[stag].tolist()) <= {LEFT, RIGHT} and np.all(chunks[stag] == 1)
    for r in range(B):
        for a, b in runs(stag[r]):
            np.testing.assert_allclose(poses[r, a, :2], poses[r, b, :2], atol=1e-5)
    base_poses = run_with(policy, drive, QUIET)[3]
    assert np.median(poses[:, -1, 0]) < 0.6 * np.median(base_poses[:, -1, 0])


def test_deviation_alone_holds_the_robot_off_to_one_side(policy, drive):
    kinds, _, modes, poses = run_with(
        policy, drive, replace(QUIET, deviation_hazard=0.5, deviation_deg=35.0)
    )
    dev = modes == M.DEVIATION
    assert dev.mean() > 0.5
    assert np.isin(modes[modes >= 0], [M.NOMINAL, M.DEVIATION, M.BELIEF_STOP]).all()
    lateral = np.abs(poses[:, :, 1]).max(axis=1)
    assert np.mean(lateral > 1.0) >= 0.75
    assert np.abs(run_with(policy, drive, QUIET)[3][:, :, 1]).max() < 1e-3


def test_premature_stop_alone_stops_far_from_the_goal(policy, drive):
    kinds, _, modes, poses = run_with(policy, drive, replace(QUIET, premature_stop_hazard=0.5))
    first = np.argmax(kinds == STOP, axis=1)
    assert np.all((kinds == STOP).any(axis=1))
    stop_x = poses[np.arange(B), first + 1, 0]
    premature = modes[np.arange(B), first] == M.PREMATURE_STOP
    assert premature.mean() > 0.9
    assert np.all(LENGTH - stop_x[premature] > 3.0)
    # With the hazard off every STOP is at the goal.
    base_kinds, _, _, base_poses = run_with(policy, drive, QUIET)
    base_first = np.argmax(base_kinds == STOP, axis=1)
    assert np.all(LENGTH - base_poses[np.arange(B), base_first + 1, 0] <= 1.0)


def test_missed_stop_alone_walks_past_the_goal(policy, drive):
    kinds, _, modes, poses = run_with(policy, drive, replace(QUIET, missed_stop_prob=1.0))
    stopped = (kinds == STOP).any(axis=1)
    first = np.argmax(kinds == STOP, axis=1)
    assert stopped.mean() > 0.5
    assert np.all(modes[stopped, first[stopped]] == M.LATE_STOP)
    end_x = poses[np.arange(B), first + 1, 0]
    assert np.all(end_x[stopped] - LENGTH > 3.0)  # beyond the goal, outside the success radius
    assert (modes == M.OVERSHOOT).any()


def test_errors_grow_on_return_legs_and_with_the_horizon(policy, drive):
    params = replace(
        QUIET,
        oscillation_hazard=0.01,
        stagnation_hazard=0.01,
        deviation_hazard=0.01,
        return_difficulty=3.0,
    )
    counts = {}
    for phase in (OUTBOUND, RETURN):
        modes = np.concatenate(
            [run_with(policy, drive, params, phase, seed)[2] for seed in range(3)]
        )
        err = np.isin(modes, [M.OSCILLATION, M.STAGNATION, M.DEVIATION])
        live = modes >= 0
        counts[phase] = err.sum() / live.sum()
        if phase == OUTBOUND:
            half = STEPS // 2
            early = err[:, :half].sum() / live[:, :half].sum()
            late = err[:, half:].sum() / max(live[:, half:].sum(), 1)
            assert late > early  # hazards grow with leg_step (episodes also persist)
    assert counts[RETURN] > 1.8 * counts[OUTBOUND]


def test_belief_drift_grows_with_distance_and_is_zero_without_drift(policy, act, drive):
    key = jax.random.PRNGKey(3)
    state = policy.with_params(policy.init(B, key), replace(QUIET, drift_rate=0.1))
    path = jnp.broadcast_to(jnp.asarray(PATH), (B, W, 2))
    spread = []
    for t in range(31):
        # Scripted truth: straight along the route at 0.5 m per decision.
        pose = jnp.tile(jnp.asarray([[0.5 * t, 0.0, 0.0]], jnp.float32), (B, 1))
        obs = make_obs(path, pose, jnp.zeros((B,), jnp.int32), jnp.full((B,), t, jnp.int32))
        state, _ = act(state, obs, jax.random.fold_in(key, t))
        if t in (5, 30):
            spread.append(np.asarray(state.drift))
    yaw5, yaw30 = spread[0][:, 2].std(), spread[1][:, 2].std()
    # Heading random walk: std ~ drift_rate * sqrt(metres), 2.5 m vs 15 m travelled.
    assert yaw30 > 1.6 * yaw5
    assert 0.4 * 0.1 * math.sqrt(15.0) < yaw30 < 2.5 * 0.1 * math.sqrt(15.0)
    # Heading error integrates into position error across the route.
    assert np.abs(spread[1][:, 1]).mean() > 2 * np.abs(spread[0][:, 1]).mean()
    quiet = run_with(policy, drive, QUIET)
    assert quiet[3][:, :, 1].max() == 0.0


# ----------------------------------------------------------------------------- hint


def test_hint_compliance_follows_the_hint_and_corrects_drift(policy, act):
    key = jax.random.PRNGKey(5)
    path = jnp.broadcast_to(jnp.asarray(PATH), (B, W, 2))
    pose = jnp.tile(jnp.asarray([[4.0, 0.0, 0.0]], jnp.float32), (B, 1))
    drifted = jnp.tile(jnp.asarray([[0.0, 1.0, 0.4]], jnp.float32), (B, 1))
    hint = (
        jnp.ones((B,), bool),
        jnp.full((B,), 1, jnp.int32),  # turn left
        jnp.full((B,), math.radians(40.0), jnp.float32),
        jnp.full((B,), 1.0, jnp.float32),
        jnp.full((B,), 12.0, jnp.float32),
    )
    obs = make_obs(path, pose, jnp.zeros((B,), jnp.int32), jnp.full((B,), 3, jnp.int32), hint)
    for compliance, expect_hint in ((1.0, True), (0.0, False)):
        state = policy.with_params(policy.init(B, key), replace(QUIET, hint_compliance=compliance))
        state = state.replace(
            fresh=jnp.zeros((B,), bool), prev_pose=pose, drift=drifted, progress=jnp.full((B,), 4.0)
        )
        new, a = act(state, obs, key)
        if expect_hint:
            assert np.all(np.asarray(new.mode) == M.HINT)
            assert np.all(np.asarray(a.kind) == LEFT) and np.all(np.asarray(a.chunks) == 3)
            c = policy.config.hint_correction
            np.testing.assert_allclose(new.drift, drifted * (1 - c), rtol=1e-5)
        else:
            assert not np.any(np.asarray(new.mode) == M.HINT)
            np.testing.assert_allclose(new.drift, drifted, rtol=1e-5)
    # Compliance is a per-decision chance.
    state = policy.with_params(policy.init(B, key), replace(QUIET, hint_compliance=0.5))
    followed = [
        np.asarray(act(state, obs, jax.random.fold_in(key, t))[0].mode) == M.HINT for t in range(16)
    ]
    assert 0.4 < float(np.mean(followed)) < 0.6


# ----------------------------------------------------------------------------- mechanics


def test_same_key_same_actions_other_key_differs(policy, drive):
    noisy = replace(
        QUIET,
        drift_rate=0.1,
        oscillation_hazard=0.05,
        stagnation_hazard=0.05,
        deviation_hazard=0.05,
        premature_stop_hazard=0.01,
    )
    a = run_with(policy, drive, noisy, seed=7)
    b = run_with(policy, drive, noisy, seed=7)
    c = run_with(policy, drive, noisy, seed=8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


def test_reset_only_touches_masked_rows(policy, act):
    key = jax.random.PRNGKey(1)
    noisy = replace(QUIET, drift_rate=0.2, oscillation_hazard=0.3, deviation_hazard=0.3)
    state = policy.with_params(policy.init(B, key), noisy)
    path = jnp.broadcast_to(jnp.asarray(PATH), (B, W, 2))
    for t in range(6):
        pose = jnp.tile(jnp.asarray([[0.7 * t, 0.1, 0.05 * t]], jnp.float32), (B, 1))
        obs = make_obs(path, pose, jnp.zeros((B,), jnp.int32), jnp.full((B,), t, jnp.int32))
        state, _ = act(state, obs, jax.random.fold_in(key, t))
    rows = np.arange(B) % 3 == 0
    out = policy.reset(state, jnp.asarray(rows), jax.random.PRNGKey(9))
    fresh = policy.init(B, jax.random.PRNGKey(9))
    for name in ("fresh", "drift", "progress", "past_goal", "mode", "missed_u", "overshoot_n"):
        before, after, new = (np.asarray(getattr(s, name)) for s in (state, out, fresh))
        np.testing.assert_array_equal(after[~rows], before[~rows], err_msg=name)
        np.testing.assert_array_equal(after[rows], new[rows], err_msg=name)
    np.testing.assert_array_equal(out.episodes.osc_left[rows], 0)
    np.testing.assert_array_equal(out.episodes.dev_left[~rows], state.episodes.dev_left[~rows])
    np.testing.assert_array_equal(out.params.drift_rate, state.params.drift_rate)
    assert np.asarray(state.drift)[rows].any()  # the reset really changed something


def test_batched_act_equals_rowwise_act(policy, act):
    key = jax.random.PRNGKey(2)
    noisy = replace(
        QUIET,
        drift_rate=0.2,
        oscillation_hazard=0.2,
        deviation_hazard=0.2,
        stagnation_hazard=0.2,
        premature_stop_hazard=0.05,
        route_difficulty_spread=0.5,
    )
    state = policy.with_params(policy.init(B, key), noisy)
    rng = np.random.default_rng(0)
    path = jnp.asarray(PATH[None] + rng.normal(0, 0.2, (B, W, 2)), jnp.float32)
    for t in range(4):
        pose = jnp.asarray(rng.normal([3.0, 0.0, 0.0], 0.5, (B, 3)), jnp.float32)
        phase = jnp.asarray(rng.integers(0, 2, B) * RETURN, jnp.int32)
        obs = make_obs(path, pose, phase, jnp.full((B,), 10 * t, jnp.int32))
        k = jax.random.split(jax.random.fold_in(key, t), B)  # one key per row
        new, a = act(state, obs, k)
        for r in range(B):
            one = jax.tree_util.tree_map(lambda x, r=r: x[r : r + 1], (state, obs))
            new_r, a_r = act(one[0], one[1], k[r : r + 1])
            assert (int(a_r.kind[0]), int(a_r.chunks[0])) == (int(a.kind[r]), int(a.chunks[r]))
            for x, y in zip(
                jax.tree_util.tree_leaves(new_r), jax.tree_util.tree_leaves(new), strict=True
            ):
                np.testing.assert_array_equal(np.asarray(x)[0], np.asarray(y)[r])
        state = new


def test_route_factor_is_a_fixed_property_of_the_route_and_its_direction():
    path = jnp.asarray(PATH)
    line = pg.polyline(path, jnp.ones((W,), bool))
    z = float(route_factor_z(line, path[-1], 1))
    padded = jnp.concatenate([path, jnp.zeros((3, 2))])
    line_p = pg.polyline(padded, jnp.arange(W + 3) < W)
    assert float(route_factor_z(line_p, path[-1], 1)) == z
    back = pg.polyline(path[::-1], jnp.ones((W,), bool))
    assert float(route_factor_z(back, path[0], 1)) != z


def test_actions_are_always_valid(policy, drive):
    noisy = replace(
        QUIET,
        drift_rate=0.3,
        oscillation_hazard=0.1,
        deviation_hazard=0.1,
        stagnation_hazard=0.1,
        premature_stop_hazard=0.02,
        missed_stop_prob=0.5,
    )
    kinds, chunks, modes, _ = run_with(policy, drive, noisy, seed=4)
    live = modes >= 0
    k, c = kinds[live], chunks[live]
    assert np.isin(k, [FORWARD, LEFT, RIGHT, STOP]).all()
    assert np.all(np.where(k == STOP, c == 0, (c >= 1) & (c <= 3)))


# ----------------------------------------------------------------------------- parameters


def test_shipped_params_record_loads_and_says_how_it_was_calibrated():
    record = json.loads(DEFAULT_PARAMS_PATH.read_text())
    assert record["calibrated"] is True and "surrogate" in record["model"]
    assert "targets_vs_measured" in json.dumps(record["provenance"])
    params = SurrogateParams.load()
    assert params.to_dict() == record["params"]
    assert 6 <= len(SurrogateParams.names()) <= 10
    assert SurrogatePolicy().params == params


def test_params_save_load_and_validation(tmp_path):
    p = replace(SurrogateParams(), drift_rate=0.123, hint_compliance=0.9)
    path = tmp_path / "p.json"
    p.save(path, calibrated=True, provenance={"method": "test"})
    assert SurrogateParams.load(path) == p
    assert SurrogateParams.load_record(path)["calibrated"] is True
    with pytest.raises(ValueError, match="hint_compliance"):
        SurrogateParams(hint_compliance=1.5)
    with pytest.raises(ValueError, match="unknown surrogate parameter 'bogus'"):
        SurrogateParams.from_dict({**p.to_dict(), "bogus": 1.0})
    with pytest.raises(ValueError, match="'drift_rate' missing"):
        SurrogateParams.from_dict({k: v for k, v in p.to_dict().items() if k != "drift_rate"})
    with pytest.raises(ValueError, match="not found"):
        SurrogateParams.load(tmp_path / "none.json")
    (tmp_path / "bad.json").write_text('{"params": {}}')
    with pytest.raises(ValueError, match="calibrated"):
        SurrogateParams.load(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="min_overshoot"):
        SurrogateConfig(min_overshoot=0)


# ----------------------------------------------------------------------------- calibration


def synthetic_rates(p: SurrogateParams, base: SurrogateParams) -> dict[str, float]:
    """Rates falling with the error level e and, on Return, with return_difficulty."""
    e = p.oscillation_hazard / base.oscillation_hazard
    one_way = 1.0 / (1.0 + e)
    return {
        "one_way": one_way,
        "return_given_outbound": one_way / (1.0 + 0.5 * (p.return_difficulty - 1.0)),
        "outbound": 1.0 - 0.1 * e,
    }


def test_fit_recovers_a_known_optimum_deterministically():
    base = SurrogateParams()
    calls = []

    def evaluate(p):
        calls.append(p)
        return synthetic_rates(p, base)

    # Optimum: e = 1.5 (one-way 0.40); 1 + 0.5 (r - 1) = 0.40 / 0.22, r = 2.636.
    targets = {"one_way": 0.40, "return_given_outbound": 0.22, "outbound": (0.85, 0.95)}
    params, report = fit(evaluate, base, targets, budget=60)
    assert len(calls) <= 60 and len(report["evaluations"]) == len(calls)
    e = params.oscillation_hazard / base.oscillation_hazard
    assert e == pytest.approx(1.5, rel=0.03)
    assert params.return_difficulty == pytest.approx(1.0 + 2.0 * (0.40 / 0.22 - 1.0), rel=0.03)
    # error_scale moves all error processes together and leaves the rest alone.
    assert params.drift_rate / base.drift_rate == pytest.approx(e, rel=1e-6)
    assert params.hint_compliance == base.hint_compliance
    assert report["best"]["loss"] < 1e-3
    params2, report2 = fit(evaluate, base, targets, budget=60)
    assert params2 == params and report2 == report


def test_fit_with_a_tiny_budget_starts_from_the_initial_params():
    base = SurrogateParams()
    calls = []
    params, report = fit(
        lambda p: calls.append(p) or synthetic_rates(p, base), base, {"one_way": 0.4}, budget=3
    )
    # 2 knobs need 4 grid points: too many, so the search starts at the initial point.
    assert calls[0] == base and len(calls) <= 3
    assert report["best"]["loss"] <= report["evaluations"][0]["loss"]


def test_fit_rejects_bad_input():
    base = SurrogateParams()

    def evaluate(p):
        return synthetic_rates(p, base)

    with pytest.raises(ValueError, match="budget"):
        fit(evaluate, base, {"one_way": 0.4}, budget=0)
    with pytest.raises(ValueError, match="no rate 'sr'"):
        fit(evaluate, base, {"sr": 0.4}, budget=4)
    with pytest.raises(ValueError, match="unknown knob"):
        Knob("nope", 0.0, 1.0)
    with pytest.raises(ValueError, match="low < high"):
        Knob(ERROR_SCALE, 2.0, 1.0)
    with pytest.raises(ValueError, match="band"):
        fit(evaluate, base, {"one_way": (0.5, 0.4)}, budget=4)


# ----------------------------------------------------------------------------- closed loop

ROOMS = 8
ROUNDS = 2


def test_closed_loop_office_outbound_and_hints():
    """Shipped parameters: some but not all Outbound legs succeed; exact hints with full
    compliance raise the success count (same seeds, so the error draws are shared)."""
    body = KinematicBody()
    scenes = [make_scene("office", s) for s in range(ROOMS)]
    world, _ = build_world(scenes, body)
    policy = SurrogatePolicy()
    rollout = make_leg_rollout(policy, body, RolloutConfig(chunks=110))
    success = {False: 0, True: 0}
    for r in range(ROUNDS):
        episodes = [scene_episodes(s, 1, seed=200 + r)[0] for s in scenes]
        path, mask = pad_paths([e.path for e in episodes], 48)
        starts = jnp.asarray(np.stack([e.start for e in episodes]))
        goal = np.stack([e.goal for e in episodes])
        for hints in (False, True):
            key = jax.random.PRNGKey(r)
            state = policy.init(ROOMS, key)
            if hints:
                state = policy.with_params(state, replace(policy.params, hint_compliance=1.0))
            res = rollout(
                world,
                state,
                starts,
                path,
                mask,
                jnp.full((ROOMS,), OUTBOUND, jnp.int32),
                jnp.full((ROOMS,), hints),
                key,
            )
            dist = np.linalg.norm(np.asarray(res.final_pose)[:, :2] - goal, axis=1)
            success[hints] += int(np.sum(np.asarray(res.stopped) & (dist <= 3.0)))
    total = ROOMS * ROUNDS
    assert 0 < success[False] < total, success
    assert success[True] > success[False], success


def test_surrogate_overrides_replace_only_what_they_name_and_drop_the_fitted_label(tmp_path):
    """[surrogate] settings (SurrogateOverrides): the named parameters replace the shipped
    fit, the rest stay; such a policy is no longer the fitted surrogate (fitted None, the
    description lists the overrides); an out-of-range value is one error naming the key."""
    from dataclasses import replace

    from rtnav import build
    from rtnav import settings as settings_mod
    from rtnav.policies.surrogate_params import SurrogateParams

    path = tmp_path / "ablate.toml"
    path.write_text("[surrogate]\npremature_stop_hazard = 0.0\nmissed_stop_prob = 0.16\n")
    policy = build.make_policy("surrogate", settings_mod.load(path))
    shipped = SurrogateParams.load()
    assert policy.params == replace(shipped, premature_stop_hazard=0.0, missed_stop_prob=0.16)
    assert policy.fitted is None and "missed_stop_prob = 0.16" in policy.description
    plain = build.make_policy("surrogate", settings_mod.EvalSettings())
    assert plain.params == shipped and plain.fitted == SurrogateParams.fitted_to()
    with pytest.raises(ValueError, match="surrogate.missed_stop_prob must be in"):
        settings_mod.load(None, {"surrogate": {"missed_stop_prob": 5.0}})
