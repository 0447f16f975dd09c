"""Route hint (D1): exact template, direction words, withholding precedence, jit and batching."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rtnav.interfaces.hint import HintConfig, format_hint, format_hints, hint_fields
from rtnav.policies.actions import FORWARD, LEFT, RIGHT
from rtnav.reason_codes import Reason, codes_of

PAPER_HINT = (
    "[System Hint: route anchor A10 is 0.58 m away, ahead; remaining route via anchor is "
    "10.66 m; vector dx=0.58 m, dy=0.02 m.]"
)


@pytest.fixture(scope="module")
def fields_jit():
    return jax.jit(hint_fields)


def _row_inputs(n, seed=0):
    rng = np.random.default_rng(seed)
    return dict(
        anchor_index=jnp.asarray(rng.integers(0, 40, n), jnp.int32),
        distance=jnp.asarray(rng.uniform(0, 6, n), jnp.float32),
        bearing=jnp.asarray(rng.uniform(-np.pi, np.pi, n), jnp.float32),
        remaining=jnp.asarray(rng.uniform(0, 30, n), jnp.float32),
        dx=jnp.asarray(rng.uniform(-5, 5, n), jnp.float32),
        dy=jnp.asarray(rng.uniform(-5, 5, n), jnp.float32),
        authorised=jnp.asarray(rng.random(n) < 0.7),
        guard_ok=jnp.asarray(rng.random(n) < 0.8),
        available=jnp.asarray(rng.random(n) < 0.9),
    )


def test_paper_example_exact_text(fields_jit):
    f = fields_jit(
        jnp.array([10]),
        jnp.array([0.58]),
        jnp.array([np.arctan2(0.02, 0.58)]),
        jnp.array([10.66]),
        jnp.array([0.58]),
        jnp.array([0.02]),
        jnp.array([True]),
    )
    assert format_hints(f) == [PAPER_HINT]
    assert format_hint(10, 0.58, FORWARD, 10.66, 0.58, 0.02) == PAPER_HINT


def test_direction_words_and_rounding():
    assert "away, turn left;" in format_hint(3, 1.0, LEFT, 2.0, 0.5, 0.9)
    assert "away, turn right;" in format_hint(3, 1.0, RIGHT, 2.0, 0.5, -0.9)
    text = format_hint(7, 1.234, FORWARD, 2.0, -0.001, 12.345678)
    assert "is 1.23 m away" in text and "is 2.00 m;" in text
    assert "dx=0.00 m" in text  # never "-0.00"
    assert "dy=12.35 m" in text


@pytest.mark.parametrize(
    "bearing_deg,direction",
    [(0.0, FORWARD), (14.9, FORWARD), (15.0, FORWARD), (15.1, LEFT), (-15.1, RIGHT), (170, LEFT)],
)
def test_direction_threshold(fields_jit, bearing_deg, direction):
    f = fields_jit(
        jnp.array([1]),
        jnp.array([2.0]),
        jnp.deg2rad(jnp.array([bearing_deg])),
        jnp.array([5.0]),
        jnp.array([1.0]),
        jnp.array([0.0]),
        jnp.array([True]),
    )
    assert int(f.direction[0]) == direction


WITHHOLD_TABLE = [
    # available, finite, authorised, guard_ok -> reason
    (True, True, True, True, Reason.HINT_SHOWN),
    (True, True, False, True, Reason.HINT_WITHHELD_LOW_CONFIDENCE),
    (True, True, False, False, Reason.HINT_WITHHELD_LOW_CONFIDENCE),
    (True, True, True, False, Reason.HINT_WITHHELD_GUARD),
    (False, True, True, True, Reason.HINT_NO_MEMORY),
    (False, True, False, False, Reason.HINT_NO_MEMORY),
    (True, False, True, True, Reason.HINT_NO_MEMORY),
]


def test_withholding_table(fields_jit):
    n = len(WITHHOLD_TABLE)
    available, finite, authorised, guard, expected = map(
        np.array, zip(*WITHHOLD_TABLE, strict=True)
    )
    distance = np.where(finite, 1.5, np.nan)
    f = fields_jit(
        jnp.arange(n),
        jnp.asarray(distance),
        jnp.zeros(n),
        jnp.full(n, 4.0),
        jnp.ones(n),
        jnp.zeros(n),
        jnp.asarray(authorised),
        jnp.asarray(guard),
        jnp.asarray(available),
    )
    np.testing.assert_array_equal(f.reason, expected.astype(int))
    np.testing.assert_array_equal(f.shown, expected == Reason.HINT_SHOWN)
    texts = format_hints(f)
    assert [bool(t) for t in texts] == list(expected == Reason.HINT_SHOWN)
    assert {int(r) for r in expected} == {int(c) for c in codes_of("hint")}


def test_rows_independent_of_batch_composition(fields_jit):
    inputs = _row_inputs(16)
    full = fields_jit(**inputs)
    perm = np.random.default_rng(1).permutation(16)
    permuted = fields_jit(**{k: v[perm] for k, v in inputs.items()})
    single = jax.jit(
        jax.vmap(
            lambda row: jax.tree.map(
                lambda x: x[0], hint_fields(**{k: v[None] for k, v in row.items()})
            )
        )
    )(inputs)
    for name in ("shown", "direction", "reason", "anchor_index", "distance", "dx", "dy"):
        a = np.asarray(getattr(full, name))
        np.testing.assert_array_equal(np.asarray(getattr(permuted, name)), a[perm])
        np.testing.assert_array_equal(np.asarray(getattr(single, name)), a)
    for i in (0, 5, 15):
        one = fields_jit(**{k: v[i : i + 1] for k, v in inputs.items()})
        assert int(one.reason[0]) == int(full.reason[i])
        assert format_hints(one)[0] == format_hints(full)[i]


def test_per_row_config():
    bearing = jnp.deg2rad(jnp.array([20.0, 20.0]))
    cfg = HintConfig(ahead_deg=jnp.array([15.0, 25.0]))
    f = jax.jit(hint_fields)(
        jnp.array([1, 1]),
        jnp.ones(2),
        bearing,
        jnp.ones(2),
        jnp.ones(2),
        jnp.ones(2),
        jnp.ones(2, bool),
        config=cfg,
    )
    np.testing.assert_array_equal(f.direction, [LEFT, FORWARD])


def test_bad_input():
    with pytest.raises(ValueError, match="ahead_deg"):
        HintConfig(ahead_deg=-1.0)
    with pytest.raises(ValueError, match="direction"):
        format_hint(1, 1.0, 3, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        format_hint(1, float("nan"), FORWARD, 1.0, 1.0, 1.0)
