"""NaVILA's discrete action vocabulary as arrays, its text parser and formatter.

An action is a pair of int32 arrays: `kind` in {FORWARD, LEFT, RIGHT, STOP} and `chunks` in
{1, 2, 3}, the number of 0.5 s control chunks (forward 25/50/75 cm at 0.5 m/s, turn 15/30/45
degree at pi/6 rad/s); STOP has 0 chunks. The text side (`parse_action`, `format_action`) runs
on the host; everything else is jittable on [B] arrays.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from rtnav.protocol import CHUNK_SECONDS, FORWARD_SPEED, TURN_RATE
from rtnav.reason_codes import Reason


class ActionKind(IntEnum):
    """Action kinds; the integers are stored in logs and must not change."""

    FORWARD = 0
    LEFT = 1
    RIGHT = 2
    STOP = 3


FORWARD = int(ActionKind.FORWARD)
LEFT = int(ActionKind.LEFT)
RIGHT = int(ActionKind.RIGHT)
STOP = int(ActionKind.STOP)

MAX_CHUNKS = 3
"""Largest chunk count of one action (75 cm or 45 degree)."""


@dataclass(frozen=True)
class VocabularyConfig:
    """Execution of one action chunk (NaVILA defaults, docs/method.md, "Protocol")."""

    chunk_seconds: float = CHUNK_SECONDS  # duration of one chunk, s
    forward_speed: float = FORWARD_SPEED  # body vx while moving forward, m/s
    turn_rate: float = TURN_RATE  # |wz| while turning, rad/s

    @property
    def forward_step(self) -> float:
        """Metres travelled per forward chunk (0.25 m)."""
        return self.forward_speed * self.chunk_seconds

    @property
    def turn_step(self) -> float:
        """Radians turned per turn chunk (15 degree)."""
        return self.turn_rate * self.chunk_seconds


DEFAULT_VOCABULARY = VocabularyConfig()
FORWARD_CM: tuple[int, ...] = (25, 50, 75)  # allowed forward magnitudes, text side
TURN_DEG: tuple[int, ...] = (15, 30, 45)  # allowed turn magnitudes, text side


# ----------------------------------------------------------------------------- array helpers


def wrap_angle(angle: jnp.ndarray) -> jnp.ndarray:
    """Wrap radians to [-pi, pi)."""
    return (angle + jnp.pi) % (2.0 * jnp.pi) - jnp.pi


def bearing_class(bearing: jnp.ndarray, forward_deg: float | jnp.ndarray = 15.0) -> jnp.ndarray:
    """Directional class of a body-frame bearing (rad, CCW +): FORWARD if |bearing| <= forward_deg,
    else LEFT (bearing > 0) or RIGHT. [B] -> [B] int32."""
    bearing = jnp.asarray(bearing, jnp.float32)
    ahead = jnp.abs(bearing) <= jnp.deg2rad(jnp.asarray(forward_deg, jnp.float32))
    side = jnp.where(bearing > 0, LEFT, RIGHT)
    return jnp.where(ahead, FORWARD, side).astype(jnp.int32)


def turn_chunks(angle: jnp.ndarray, vocabulary: VocabularyConfig = DEFAULT_VOCABULARY):
    """Chunks of the turn closest to |angle| (rad), clipped to 1..3. [B] -> [B] int32."""
    n = jnp.round(jnp.abs(jnp.asarray(angle, jnp.float32)) / vocabulary.turn_step)
    return jnp.clip(n, 1, MAX_CHUNKS).astype(jnp.int32)


def action_toward(
    bearing: jnp.ndarray,
    forward_deg: float | jnp.ndarray = 15.0,
    forward_chunks: int | jnp.ndarray = 1,
    vocabulary: VocabularyConfig = DEFAULT_VOCABULARY,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """One action heading for a body-frame bearing (rad): forward `forward_chunks` chunks when the
    bearing is in the forward class, else the turn towards it sized to |bearing|. Returns
    (kind [B] int32, chunks [B] int32)."""
    kind = bearing_class(bearing, forward_deg)
    chunks = jnp.where(
        kind == FORWARD,
        jnp.asarray(forward_chunks, jnp.int32),
        turn_chunks(bearing, vocabulary),
    )
    return kind, jnp.broadcast_to(chunks, kind.shape).astype(jnp.int32)


def chunk_command(
    kind: jnp.ndarray, vocabulary: VocabularyConfig = DEFAULT_VOCABULARY
) -> jnp.ndarray:
    """Body velocity command (vx m/s, vy m/s, wz rad/s) of one chunk of `kind`. [B] -> [B, 3]."""
    kind = jnp.asarray(kind, jnp.int32)
    vx = jnp.where(kind == FORWARD, vocabulary.forward_speed, 0.0)
    wz = jnp.where(kind == LEFT, vocabulary.turn_rate, 0.0) - jnp.where(
        kind == RIGHT, vocabulary.turn_rate, 0.0
    )
    return jnp.stack([vx, jnp.zeros_like(vx), wz], axis=-1).astype(jnp.float32)


def action_displacement(
    kind: jnp.ndarray, chunks: jnp.ndarray, vocabulary: VocabularyConfig = DEFAULT_VOCABULARY
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Commanded (forward distance m, yaw change rad, CCW +) of whole actions. [B] -> [B], [B]."""
    cmd = chunk_command(kind, vocabulary)
    n = jnp.where(jnp.asarray(kind) == STOP, 0, jnp.asarray(chunks)).astype(jnp.float32)
    return cmd[..., 0] * vocabulary.chunk_seconds * n, cmd[..., 2] * vocabulary.chunk_seconds * n


def check_actions(kind: np.ndarray, chunks: np.ndarray) -> None:
    """Host-side validation: raises ValueError naming the first bad (kind, chunks) pair."""
    kind = np.asarray(kind)
    chunks = np.asarray(chunks)
    if kind.shape != chunks.shape:
        raise ValueError(f"kind shape {kind.shape} != chunks shape {chunks.shape}")
    bad_kind = ~np.isin(kind, [FORWARD, LEFT, RIGHT, STOP])
    motion = kind != STOP
    bad_chunks = np.where(motion, (chunks < 1) | (chunks > MAX_CHUNKS), chunks != 0)
    bad = bad_kind | bad_chunks
    if bad.any():
        i = np.flatnonzero(bad.ravel())[0]
        raise ValueError(f"invalid action (kind={kind.ravel()[i]}, chunks={chunks.ravel()[i]})")


# ----------------------------------------------------------------------------- text side


class ParsedAction(NamedTuple):
    """One parsed VLA output."""

    kind: int
    chunks: int
    fallback: bool  # True when nothing parseable was found (forward 25 cm substituted)
    reason: str  # a Reason name: PARSE_OK / PARSE_SNAPPED / PARSE_DEFAULT_MAGNITUDE / ..._FALLBACK


class ParsedActions(NamedTuple):
    """A parsed batch of VLA outputs as arrays, each [B]."""

    kind: np.ndarray  # int32
    chunks: np.ndarray  # int32
    fallback: np.ndarray  # bool
    reason: np.ndarray  # int32 Reason codes


# STOP takes precedence over any motion phrase, as in NaVILA's evaluation code.
_STOP = re.compile(r"\bstop\b")
_FORWARD = re.compile(r"\b(?:move|go|walk)?\s*forwards?\b")
_TURN = re.compile(r"\b(?:turn|rotate|go)\s+(left|right)\b")
_NUMBER = r"^\s*(?:by\s+)?(\d+(?:\.\d+)?)\s*"
_FORWARD_NUMBER = re.compile(_NUMBER + r"(centimet(?:er|re)s?|cm|met(?:er|re)s?|m)?\b")
_TURN_NUMBER = re.compile(_NUMBER)


def _snap(value: float, allowed: tuple[int, ...]) -> int:
    """Nearest allowed value; ties go to the smaller one (NaVILA's min over the list)."""
    return min(allowed, key=lambda a: abs(a - value))


def parse_action(text: str) -> ParsedAction:
    """Parse one VLA output such as 'The next action is turn left 30 degree.'.

    Rules: any word 'stop' gives STOP; otherwise the earliest motion phrase ('move forward',
    'turn left|right') gives the kind (NaVILA checks forward before left before right; for the
    model's usual one-action output both agree). A number right after the phrase is the
    magnitude (forward in cm, or m when so marked; turns in degrees), snapped to the nearest
    allowed value; no number gives the smallest magnitude, as NaVILA does. Text without any
    phrase falls back to forward 25 cm (fallback=True, PARSE_FALLBACK).
    """
    if not isinstance(text, str):
        raise ValueError(f"action text must be str, got {type(text).__name__}")
    s = text.lower()
    if _STOP.search(s):
        return ParsedAction(STOP, 0, False, Reason.PARSE_OK.name)
    fwd, turn = _FORWARD.search(s), _TURN.search(s)
    if fwd is None and turn is None:
        return ParsedAction(FORWARD, 1, True, Reason.PARSE_FALLBACK.name)
    if turn is None or (fwd is not None and fwd.start() < turn.start()):
        kind, allowed, step = FORWARD, FORWARD_CM, FORWARD_CM[0]
        number = _FORWARD_NUMBER.match(s[fwd.end() :])
        value = None
        if number is not None:
            value = float(number.group(1))
            if (number.group(2) or "cm").startswith("m"):
                value *= 100.0
    else:
        kind = LEFT if turn.group(1) == "left" else RIGHT
        allowed, step = TURN_DEG, TURN_DEG[0]
        number = _TURN_NUMBER.match(s[turn.end() :])
        value = None if number is None else float(number.group(1))
    if value is None:
        return ParsedAction(kind, 1, False, Reason.PARSE_DEFAULT_MAGNITUDE.name)
    snapped = _snap(value, allowed)
    reason = Reason.PARSE_OK if snapped == value else Reason.PARSE_SNAPPED
    return ParsedAction(kind, snapped // step, False, reason.name)


def parse_actions(texts: list[str]) -> ParsedActions:
    """Parse a batch of VLA outputs (host). list of B strings -> ParsedActions of [B] arrays."""
    if isinstance(texts, str):
        raise ValueError("parse_actions expects a list of strings, got one str")
    parsed = [parse_action(t) for t in texts]
    return ParsedActions(
        kind=np.array([p.kind for p in parsed], np.int32),
        chunks=np.array([p.chunks for p in parsed], np.int32),
        fallback=np.array([p.fallback for p in parsed], bool),
        reason=np.array([int(Reason[p.reason]) for p in parsed], np.int32),
    )


def format_action(kind: int, chunks: int) -> str:
    """Text of one action in NaVILA's words: 'move forward 75 cm', 'turn left 30 degree', 'stop'."""
    kind, chunks = int(kind), int(chunks)
    check_actions(np.array([kind]), np.array([chunks]))
    if kind == STOP:
        return "stop"
    if kind == FORWARD:
        return f"move forward {FORWARD_CM[chunks - 1]} cm"
    side = "left" if kind == LEFT else "right"
    return f"turn {side} {TURN_DEG[chunks - 1]} degree"


def format_actions(kind: np.ndarray, chunks: np.ndarray) -> list[str]:
    """Texts of a batch of actions (host). [B], [B] -> list of B strings."""
    kind, chunks = np.asarray(kind), np.asarray(chunks)
    check_actions(kind, chunks)
    return [format_action(k, c) for k, c in zip(kind.ravel(), chunks.ravel(), strict=True)]
