"""Hint-action arbiter (D2): every branch and code from docs/method.md, "Interfaces", the STOP
defect, the corridor against an independent polygon test, jit and batching."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from matplotlib.path import Path

from rtnav.interfaces.arbiter import (
    ArbiterConfig,
    arbitrate,
    corridor_blocked,
    override_agrees,
)
from rtnav.policies.actions import FORWARD, LEFT, RIGHT, STOP
from rtnav.reason_codes import Reason, codes_of

R = Reason
N_POINTS = 8
FREE = [(5.0, 5.0)]  # a point far outside any corridor
# Columns: vla (kind, chunks), bearing deg, distance m, points, authorised, guard, enabled,
#          expected reason, expected executed (kind, chunks).
TABLE = [
    # consistent
    ((FORWARD, 2), 0.0, 2.0, FREE, True, True, True, R.ARB_CONSISTENT, (FORWARD, 2)),
    ((FORWARD, 1), 15.0, 2.0, FREE, True, True, True, R.ARB_CONSISTENT, (FORWARD, 1)),
    ((LEFT, 1), 20.0, 2.0, FREE, True, True, True, R.ARB_CONSISTENT, (LEFT, 1)),
    ((RIGHT, 2), -40.0, 2.0, FREE, True, True, True, R.ARB_CONSISTENT, (RIGHT, 2)),
    # forward vs a turn target below the conflict angle is left to the policy
    ((FORWARD, 3), 29.9, 2.0, FREE, True, True, True, R.ARB_CONSISTENT, (FORWARD, 3)),
    ((FORWARD, 3), -29.9, 2.0, FREE, True, True, True, R.ARB_CONSISTENT, (FORWARD, 3)),
    # conflicts, overridden with the fixed replacement of the desired class
    ((LEFT, 1), -40.0, 2.0, FREE, True, True, True, R.ARB_OVERRIDDEN, (RIGHT, 3)),
    ((RIGHT, 3), 40.0, 2.0, FREE, True, True, True, R.ARB_OVERRIDDEN, (LEFT, 3)),
    ((LEFT, 2), 0.0, 2.0, FREE, True, True, True, R.ARB_OVERRIDDEN, (FORWARD, 3)),
    ((RIGHT, 1), 10.0, 2.0, FREE, True, True, True, R.ARB_OVERRIDDEN, (FORWARD, 3)),
    ((FORWARD, 1), 30.0, 2.0, FREE, True, True, True, R.ARB_OVERRIDDEN, (LEFT, 3)),
    ((FORWARD, 1), -120.0, 2.0, FREE, True, True, True, R.ARB_OVERRIDDEN, (RIGHT, 3)),
    # conflict, corridor blocked: a point 0.5 m along the bearing, 0.3 m aside
    (
        (LEFT, 1),
        0.0,
        2.0,
        [(0.5, 0.3)],
        True,
        True,
        True,
        R.ARB_CONFLICT_NOT_TRAVERSABLE,
        (LEFT, 1),
    ),
    (
        (FORWARD, 2),
        90.0,
        2.0,
        [(-0.3, 0.5)],
        True,
        True,
        True,
        R.ARB_CONFLICT_NOT_TRAVERSABLE,
        (FORWARD, 2),
    ),
    # conflict, corridor free, guard refuses
    ((LEFT, 1), -40.0, 2.0, FREE, True, False, True, R.ARB_GUARD_BLOCKED, (LEFT, 1)),
    # too close: within 0.35 m of the target anchor (inclusive)
    ((LEFT, 1), -40.0, 0.35, FREE, True, True, True, R.ARB_TOO_CLOSE, (LEFT, 1)),
    ((LEFT, 1), -40.0, 0.36, FREE, True, True, True, R.ARB_OVERRIDDEN, (RIGHT, 3)),
    # withheld by the confidence gate
    ((LEFT, 1), -40.0, 2.0, FREE, False, True, True, R.ARB_WITHHELD, (LEFT, 1)),
    ((LEFT, 1), -40.0, 0.1, FREE, False, False, True, R.ARB_WITHHELD, (LEFT, 1)),
    # a VLA STOP is never overridden into motion (the original's defect)
    ((STOP, 0), 90.0, 2.0, FREE, True, True, True, R.ARB_VLA_STOP_KEPT, (STOP, 0)),
    ((STOP, 0), 0.0, 5.0, FREE, True, True, True, R.ARB_VLA_STOP_KEPT, (STOP, 0)),
    # arbitration off for the row, or no finite estimate
    ((LEFT, 1), -40.0, 2.0, FREE, True, True, False, R.ARB_OFF, (LEFT, 1)),
    ((LEFT, 1), float("nan"), 2.0, FREE, True, True, True, R.ARB_OFF, (LEFT, 1)),
]


def _pack(rows):
    n = len(rows)
    pts = np.zeros((n, N_POINTS, 2), np.float32)
    mask = np.zeros((n, N_POINTS), bool)
    for i, row in enumerate(rows):
        for j, p in enumerate(row[3]):
            pts[i, j] = p
            mask[i, j] = True
    col = lambda k: np.array([row[k] for row in rows])  # noqa: E731
    return dict(
        vla_kind=jnp.asarray([r[0][0] for r in rows]),
        vla_chunks=jnp.asarray([r[0][1] for r in rows]),
        bearing=jnp.deg2rad(jnp.asarray(col(1), jnp.float32)),
        distance=jnp.asarray(col(2), jnp.float32),
        points=jnp.asarray(pts),
        points_mask=jnp.asarray(mask),
        authorised=jnp.asarray(col(4)),
        guard_ok=jnp.asarray(col(5)),
        enabled=jnp.asarray(col(6)),
    )


@pytest.fixture(scope="module")
def arbitrate_jit():
    return jax.jit(arbitrate)


def test_table(arbitrate_jit):
    d = arbitrate_jit(**_pack(TABLE))
    for i, row in enumerate(TABLE):
        got = (R(int(d.reason[i])), int(d.kind[i]), int(d.chunks[i]))
        assert got == (row[7], *row[8]), f"row {i}: {row}"
        assert bool(d.overridden[i]) == (row[7] == R.ARB_OVERRIDDEN)


def test_table_covers_every_arbiter_code():
    assert {row[7] for row in TABLE} == set(codes_of("arbiter"))


def test_per_row_config(arbitrate_jit):
    # Same inputs, a wider forward class on row 1: a LEFT at 20 degree conflicts there.
    inputs = _pack([TABLE[2], TABLE[2]])
    cfg = ArbiterConfig(forward_deg=jnp.array([15.0, 25.0]))
    d = jax.jit(arbitrate)(**inputs, config=cfg)
    assert [R(int(r)) for r in d.reason] == [R.ARB_CONSISTENT, R.ARB_OVERRIDDEN]


def test_turn_margin_is_a_dead_band_for_turn_proposals_only(arbitrate_jit):
    # A RIGHT at -14 and at -12.9 degree (forward class), a LEFT at -14 (away from the target's
    # side) and a FORWARD at -16 (turn class, below conflict_deg): with a 2 deg margin the RIGHT
    # at -14 no longer conflicts; the other turns do, as without one.
    rows = [
        ((RIGHT, 1), -14.0, 2.0, FREE, True, True, True, None, None),
        ((RIGHT, 1), -12.9, 2.0, FREE, True, True, True, None, None),
        ((LEFT, 1), -14.0, 2.0, FREE, True, True, True, None, None),
        ((FORWARD, 1), -16.0, 2.0, FREE, True, True, True, None, None),
    ]
    inputs = _pack(rows)
    paper = jax.jit(arbitrate)(**inputs, config=ArbiterConfig())
    banded = jax.jit(arbitrate)(**inputs, config=ArbiterConfig(turn_margin_deg=jnp.full(4, 2.0)))
    o, c = R.ARB_OVERRIDDEN, R.ARB_CONSISTENT
    assert [R(int(r)) for r in paper.reason] == [o, o, o, c]
    assert [R(int(r)) for r in banded.reason] == [c, o, o, c]
    assert [int(k) for k in banded.kind] == [RIGHT, FORWARD, FORWARD, FORWARD]


def _corridor_reference(bearing, distance, points, mask, cfg):
    """Rectangle containment by matplotlib's polygon test (independent of the rotation maths)."""
    length = min(distance, cfg.corridor_length)
    u = np.array([np.cos(bearing), np.sin(bearing)])
    n = np.array([-u[1], u[0]])
    hw = cfg.corridor_half_width
    corners = [hw * n, hw * n + length * u, -hw * n + length * u, -hw * n]
    inside = Path(np.array(corners)).contains_points(points)
    return bool((inside & mask).any())


def test_corridor_against_polygon_reference():
    rng = np.random.default_rng(0)
    cfg = ArbiterConfig()
    b, n = 64, 6
    bearing = rng.uniform(-np.pi, np.pi, b)
    distance = rng.uniform(0.2, 2.0, b)
    points = rng.uniform(-1.2, 1.2, (b, n, 2))
    mask = rng.random((b, n)) < 0.8
    got = np.asarray(jax.jit(corridor_blocked)(bearing, distance, points, mask))
    for i in range(b):
        # Skip rows with a point within 1 mm of the rectangle boundary (ties are convention).
        u = np.array([np.cos(bearing[i]), np.sin(bearing[i])])
        along, across = points[i] @ u, points[i] @ np.array([-u[1], u[0]])
        length = min(distance[i], 1.0)
        edge = np.minimum.reduce(
            [np.abs(along), np.abs(along - length), np.abs(np.abs(across) - 0.42)]
        )
        if (edge < 1e-3).any():
            continue
        assert got[i] == _corridor_reference(bearing[i], distance[i], points[i], mask[i], cfg)
    assert 0 < got.sum() < b  # both outcomes exercised


@pytest.mark.parametrize(
    "point,z,distance,blocked",
    [
        ((0.9, 0.0), 0.5, 2.0, True),
        ((0.9, 0.0), 0.5, 0.8, False),  # beyond min(target distance, 1.0 m)
        ((1.05, 0.0), 0.5, 5.0, False),  # beyond the 1.0 m corridor
        ((0.5, 0.41), 0.5, 2.0, True),  # inside the 0.42 m half-width
        ((0.5, -0.43), 0.5, 2.0, False),
        ((-0.2, 0.0), 0.5, 2.0, False),  # behind the robot
        ((0.5, 0.0), 1.6, 2.0, False),  # above z_max 1.50 m
        ((0.5, 0.0), -0.2, 2.0, False),  # below z_min -0.10 m (floor)
        ((0.5, 0.0), 1.0, 2.0, True),
    ],
)
def test_corridor_cases(point, z, distance, blocked):
    got = corridor_blocked(
        jnp.zeros(1),
        jnp.array([distance]),
        jnp.array([[point]]),
        jnp.ones((1, 1), bool),
        z=jnp.array([[z]]),
    )
    assert bool(got[0]) == blocked


def test_masked_points_never_block():
    got = corridor_blocked(
        jnp.zeros(1), jnp.array([2.0]), jnp.array([[[0.5, 0.0]]]), jnp.zeros((1, 1), bool)
    )
    assert not bool(got[0])


@settings(max_examples=60, deadline=None)
@given(
    bearing=st.floats(-3.1, 3.1),
    distance=st.floats(0.0, 5.0),
    authorised=st.booleans(),
    guard=st.booleans(),
    px=st.floats(-2, 2),
    py=st.floats(-2, 2),
)
def test_stop_is_never_overridden(arbitrate_jit, bearing, distance, authorised, guard, px, py):
    d = arbitrate_jit(
        jnp.array([STOP]),
        jnp.array([0]),
        jnp.array([bearing]),
        jnp.array([distance]),
        jnp.array([[[px, py]]]),
        jnp.ones((1, 1), bool),
        jnp.array([authorised]),
        jnp.array([guard]),
    )
    assert int(d.kind[0]) == STOP and int(d.chunks[0]) == 0 and not bool(d.overridden[0])


def test_rows_independent_of_batch_composition(arbitrate_jit):
    rng = np.random.default_rng(3)
    b, n = 24, 16
    inputs = dict(
        vla_kind=jnp.asarray(rng.integers(0, 4, b)),
        vla_chunks=jnp.asarray(rng.integers(1, 4, b)),
        bearing=jnp.asarray(rng.uniform(-np.pi, np.pi, b), jnp.float32),
        distance=jnp.asarray(rng.uniform(0, 3, b), jnp.float32),
        points=jnp.asarray(rng.uniform(-3, 3, (b, n, 2)), jnp.float32),
        points_mask=jnp.asarray(rng.random((b, n)) < 0.3),
        authorised=jnp.asarray(rng.random(b) < 0.8),
        guard_ok=jnp.asarray(rng.random(b) < 0.8),
    )
    full = arbitrate_jit(**inputs)
    perm = rng.permutation(b)
    permuted = arbitrate_jit(**{k: v[perm] for k, v in inputs.items()})
    single = jax.jit(
        jax.vmap(
            lambda row: jax.tree.map(
                lambda x: x[0], arbitrate(**{k: v[None] for k, v in row.items()})
            )
        )
    )(inputs)
    for name in ("kind", "chunks", "overridden", "conflict", "blocked", "reason"):
        a = np.asarray(getattr(full, name))
        np.testing.assert_array_equal(np.asarray(getattr(permuted, name)), a[perm])
        np.testing.assert_array_equal(np.asarray(getattr(single, name)), a)
    assert len(set(np.asarray(full.reason).tolist())) >= 4


def test_post_hoc_override_class():
    replacement = jnp.array([LEFT, LEFT, FORWARD, RIGHT])
    true_bearing = jnp.deg2rad(jnp.array([40.0, -40.0, 5.0, 5.0]))
    np.testing.assert_array_equal(override_agrees(replacement, true_bearing), [1, 0, 1, 0])


def test_bad_input():
    with pytest.raises(ValueError, match="forward_deg"):
        ArbiterConfig(forward_deg=-1.0)
    with pytest.raises(ValueError, match="z_min"):
        ArbiterConfig(z_min=2.0)
    with pytest.raises(ValueError, match="turn_chunks"):
        ArbiterConfig(turn_chunks=4)
    with pytest.raises(ValueError, match="turn_margin_deg"):
        ArbiterConfig(turn_margin_deg=-1.0)
    with pytest.raises(ValueError, match="points must be"):
        corridor_blocked(jnp.zeros(1), jnp.ones(1), jnp.zeros((1, 4, 3)), jnp.ones((1, 4), bool))
