"""NaVILA action vocabulary: parser, formatter and array helpers against docs/method.md,
"Protocol"."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtnav.policies.actions import (
    FORWARD,
    LEFT,
    RIGHT,
    STOP,
    action_displacement,
    action_toward,
    bearing_class,
    check_actions,
    chunk_command,
    format_action,
    format_actions,
    parse_action,
    parse_actions,
    wrap_angle,
)
from rtnav.reason_codes import Reason

ALL_ACTIONS = [(STOP, 0)] + [(k, c) for k in (FORWARD, LEFT, RIGHT) for c in (1, 2, 3)]

PARSE_TABLE = [
    # text, kind, chunks, fallback, reason
    ("The next action is move forward 75 cm.", FORWARD, 3, False, Reason.PARSE_OK),
    ("move forward 25 cm", FORWARD, 1, False, Reason.PARSE_OK),
    ("move forward 60 cm", FORWARD, 2, False, Reason.PARSE_SNAPPED),
    ("move forward 37.5 cm", FORWARD, 1, False, Reason.PARSE_SNAPPED),  # tie -> smaller
    ("move forward 100 cm", FORWARD, 3, False, Reason.PARSE_SNAPPED),
    ("move forward 0.5 m", FORWARD, 2, False, Reason.PARSE_OK),
    ("move forward by 50 centimeters", FORWARD, 2, False, Reason.PARSE_OK),
    ("move forward", FORWARD, 1, False, Reason.PARSE_DEFAULT_MAGNITUDE),
    ("The next action is turn left 30 degree.", LEFT, 2, False, Reason.PARSE_OK),
    ("turn left 37 degrees", LEFT, 2, False, Reason.PARSE_SNAPPED),
    ("TURN RIGHT 45 DEGREE", RIGHT, 3, False, Reason.PARSE_OK),
    ("turn right 44 degrees", RIGHT, 3, False, Reason.PARSE_SNAPPED),
    ("turn right 90 degrees", RIGHT, 3, False, Reason.PARSE_SNAPPED),
    ("turn left", LEFT, 1, False, Reason.PARSE_DEFAULT_MAGNITUDE),
    ("stop", STOP, 0, False, Reason.PARSE_OK),
    ("The task is complete, so I will Stop.", STOP, 0, False, Reason.PARSE_OK),
    # STOP has precedence over motion phrases (NaVILA checks it first).
    ("turn left 30 degree and stop", STOP, 0, False, Reason.PARSE_OK),
    # Earliest motion phrase wins.
    ("turn left 30 degree, then move forward 50 cm", LEFT, 2, False, Reason.PARSE_OK),
    ("move forward 50 cm, then turn left 30 degree", FORWARD, 2, False, Reason.PARSE_OK),
    ("", FORWARD, 1, True, Reason.PARSE_FALLBACK),
    ("I am not sure where to go.", FORWARD, 1, True, Reason.PARSE_FALLBACK),
    ("unstoppable leftovers", FORWARD, 1, True, Reason.PARSE_FALLBACK),
]


@pytest.mark.parametrize("text,kind,chunks,fallback,reason", PARSE_TABLE)
def test_parse_table(text, kind, chunks, fallback, reason):
    p = parse_action(text)
    assert (p.kind, p.chunks, p.fallback, p.reason) == (kind, chunks, fallback, reason.name)


def test_parse_table_covers_every_parser_code():
    assert {row[-1] for row in PARSE_TABLE} == {
        Reason.PARSE_OK,
        Reason.PARSE_SNAPPED,
        Reason.PARSE_DEFAULT_MAGNITUDE,
        Reason.PARSE_FALLBACK,
    }


@pytest.mark.parametrize("kind,chunks", ALL_ACTIONS)
def test_format_parse_round_trip(kind, chunks):
    text = format_action(kind, chunks)
    p = parse_action(text)
    assert (p.kind, p.chunks, p.reason) == (kind, chunks, "PARSE_OK")


def test_format_words():
    assert format_action(FORWARD, 3) == "move forward 75 cm"
    assert format_action(LEFT, 2) == "turn left 30 degree"
    assert format_action(RIGHT, 1) == "turn right 15 degree"
    assert format_action(STOP, 0) == "stop"
    assert format_actions(np.array([FORWARD, STOP]), np.array([1, 0])) == [
        "move forward 25 cm",
        "stop",
    ]


def test_parse_actions_vectorised_matches_scalar():
    texts = [row[0] for row in PARSE_TABLE]
    batch = parse_actions(texts)
    assert batch.kind.dtype == np.int32 and batch.chunks.dtype == np.int32
    assert batch.reason.dtype == np.int32 and batch.fallback.dtype == bool
    for i, text in enumerate(texts):
        p = parse_action(text)
        assert batch.kind[i] == p.kind and batch.chunks[i] == p.chunks
        assert batch.fallback[i] == p.fallback and batch.reason[i] == int(Reason[p.reason])
    assert int(batch.fallback.sum()) == sum(row[3] for row in PARSE_TABLE)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=60))
def test_parse_any_text_gives_a_valid_action(text):
    p = parse_action(text)
    check_actions(np.array([p.kind]), np.array([p.chunks]))
    assert p.fallback == (p.reason == "PARSE_FALLBACK")


@pytest.mark.parametrize("kind,chunks", [(FORWARD, 0), (LEFT, 4), (STOP, 1), (7, 1), (-1, 0)])
def test_format_rejects_bad_actions(kind, chunks):
    with pytest.raises(ValueError, match="invalid action"):
        format_action(kind, chunks)


def test_bad_parser_input():
    with pytest.raises(ValueError, match="must be str"):
        parse_action(5)
    with pytest.raises(ValueError, match="list of strings"):
        parse_actions("move forward 25 cm")
    with pytest.raises(ValueError, match="shape"):
        check_actions(np.zeros(2), np.zeros(3))


def test_chunk_command_and_displacement_match_the_protocol():
    # docs/method.md: forward = 0.5 m/s, turns = pi/6 rad/s, 0.5 s per chunk.
    kind = jnp.array([FORWARD, LEFT, RIGHT, STOP, FORWARD, LEFT])
    chunks = jnp.array([3, 2, 1, 0, 1, 3])
    cmd = np.asarray(chunk_command(kind))
    np.testing.assert_allclose(cmd[0], [0.5, 0.0, 0.0])
    np.testing.assert_allclose(cmd[1], [0.0, 0.0, math.pi / 6], rtol=1e-6)
    np.testing.assert_allclose(cmd[2], [0.0, 0.0, -math.pi / 6], rtol=1e-6)
    np.testing.assert_allclose(cmd[3], [0.0, 0.0, 0.0])
    dist, yaw = jax.jit(action_displacement)(kind, chunks)
    np.testing.assert_allclose(dist, [0.75, 0, 0, 0, 0.25, 0], atol=1e-6)
    np.testing.assert_allclose(np.rad2deg(yaw), [0, 30, -15, 0, 0, 45], atol=1e-4)


def test_bearing_class_boundaries():
    deg = np.array([0.0, 15.0, 15.01, -15.0, -15.01, 90.0, -179.0])
    got = np.asarray(bearing_class(jnp.deg2rad(jnp.asarray(deg))))
    np.testing.assert_array_equal(got, [FORWARD, FORWARD, LEFT, FORWARD, RIGHT, LEFT, RIGHT])
    # Per-row thresholds broadcast.
    got = bearing_class(jnp.deg2rad(jnp.array([20.0, 20.0])), jnp.array([15.0, 25.0]))
    np.testing.assert_array_equal(got, [LEFT, FORWARD])


def test_action_toward_sizes_turns():
    deg = jnp.array([40.0, 20.0, 5.0, -100.0, -23.0])
    kind, chunks = action_toward(jnp.deg2rad(deg), 15.0, 2)
    np.testing.assert_array_equal(kind, [LEFT, LEFT, FORWARD, RIGHT, RIGHT])
    # round(|b| / 15 deg) clipped to 1..3; forward uses the given chunks.
    np.testing.assert_array_equal(chunks, [3, 1, 2, 3, 2])


@settings(max_examples=100, deadline=None)
@given(st.floats(-50.0, 50.0, allow_nan=False))
def test_wrap_angle_range_and_direction(a):
    w = float(wrap_angle(jnp.float32(a)))
    assert -math.pi - 1e-6 <= w < math.pi + 1e-6
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-4)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-4)
