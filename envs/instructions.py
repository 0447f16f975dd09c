"""R2R-style English route instructions generated from a reference path and its scene.

The path is cut into legs at significant heading changes; each leg becomes one sentence made of
an optional turn, a rounded distance, and what the leg passes (doorways, room changes, nearby
furniture), and the last sentence says where to stop (the goal's landmark or room). Phrasings
are drawn from small synonym sets with the caller's generator, so one seed gives one text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rtnav.envs.scenes.scene import Landmark, Room, Scene


@dataclass(frozen=True)
class InstructionConfig:
    """Thresholds that decide what an instruction mentions."""

    min_turn_deg: float = 20.0  # heading changes below this are "keep going straight"
    slight_turn_deg: float = 50.0  # below this a turn is "slight"
    around_turn_deg: float = 135.0  # above this a turn is "turn around" (in place) or "sharp"
    end_turn_m: float = 1.0  # turns this close to the goal are not mentioned
    turn_merge_m: float = 1.5  # heading changes this close along the path form one turn
    sample_step_m: float = 0.25  # path sampling for room membership
    min_room_run_m: float = 0.75  # shorter stays in a room are doorway flicker, ignored
    min_corridor_run_m: float = 3.0  # shorter stays in a corridor are a crossing, not named
    landmarks_per_leg: int = 1  # furniture named per leg (the nearest, distinct names first)
    doorway_dist_m: float = 0.6  # a doorway this close to a room change is "gone through"
    landmark_dist_m: float = 2.0  # furniture this close to the path is "walked past"
    goal_landmark_dist_m: float = 2.5  # furniture this close to the goal names the stop


_TURN = {
    "slight": ("turn slightly {side}", "bear {side}", "veer {side}"),
    "turn": ("turn {side}", "take a {side}", "make a {side} turn"),
    "sharp": ("make a sharp {side} turn", "turn sharply {side}", "take a hard {side}"),
    "around": ("turn around", "make a u-turn", "turn all the way around"),
}
_MOVE_FIRST = ("walk forward {d}", "go straight for {d}", "walk {d}", "head forward {d}")
_MOVE = (*_MOVE_FIRST, "continue about {d}", "keep going for {d}")
_DOOR = ("go through the doorway", "pass through the doorway", "walk through the door")
_ENTER = ("enter {room}", "walk into {room}", "go into {room}")
_EXIT = ("exit {room}", "leave {room}", "walk out of {room}")
_CORRIDOR = ("walk down {room}", "head along {room}", "go down {room}")
_PASS = ("pass {lm} on your {side}", "walk past {lm}", "go past {lm} on your {side}")
_STOP_LM = ("stop next to {lm}", "wait by {lm}", "stop when you reach {lm}", "stop near {lm}")
_STOP_ROOM = ("stop in {room}", "wait in {room}", "stop once you are in {room}")
_STOP_HERE = ("stop there", "wait there", "stop")
_JOIN = (" and ", ", then ", " and then ")


@dataclass(frozen=True)
class _Event:
    s: float  # arc length along the path, metres
    kind: str  # "turn", "door", "enter", "exit", "pass"
    text: str  # the name (room/landmark) or turn side
    angle: float = 0.0  # turns: degrees, + left (counter-clockwise); "pass": +1 left, -1 right
    dist: float = 0.0  # "pass": metres from the path


def _the(name: str) -> str:
    """Noun phrase for a room or landmark name ("office 3" keeps no article)."""
    return name if name[-1:].isdigit() else f"the {name}"


def _distance(d: float) -> str:
    n = max(1, int(round(d)))
    return "one meter" if n == 1 else f"{n} meters"


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + 180.0) % 360.0 - 180.0


def _arc(path: np.ndarray) -> np.ndarray:
    """path: [W, 2] -> [W] cumulative arc length, metres."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def _turn_events(path: np.ndarray, start_yaw: float, cfg: InstructionConfig) -> list[_Event]:
    """Heading changes at waypoints, merged when close along the path, as turn events."""
    seg = np.diff(path, axis=0)
    heading = np.degrees(np.arctan2(seg[:, 1], seg[:, 0]))
    s = _arc(path)
    # The initial turn compares the start yaw to the first leg; index 0 sits at arc 0.
    changes = _wrap_deg(np.diff(np.concatenate([[math.degrees(start_yaw)], heading])))
    at = s[:-1]
    events: list[_Event] = []
    i = 0
    while i < len(changes):
        if abs(changes[i]) < 0.5:  # float32 rounding of headings, not a turn to start from
            i += 1
            continue
        j = i
        while j + 1 < len(changes) and at[j + 1] - at[i] <= cfg.turn_merge_m:
            j += 1
        total = float(_wrap_deg(np.sum(changes[i : j + 1])))
        if abs(total) >= cfg.min_turn_deg:
            side = "left" if total > 0 else "right"
            events.append(_Event(float(at[i]), "turn", side, total))
        i = j + 1
    return events


def _room_of(rooms: tuple[Room, ...], pts: np.ndarray) -> list[str]:
    """Name of the smallest room rectangle containing each point ("" for none): [N, 2]."""
    if not rooms:
        return [""] * len(pts)
    rect = np.array([r.rect for r in rooms], dtype=np.float64)  # [R, 4]
    inside = (
        (pts[:, None, 0] >= rect[None, :, 0])
        & (pts[:, None, 0] <= rect[None, :, 2])
        & (pts[:, None, 1] >= rect[None, :, 1])
        & (pts[:, None, 1] <= rect[None, :, 3])
    )
    area = (rect[:, 2] - rect[:, 0]) * (rect[:, 3] - rect[:, 1])
    cost = np.where(inside, area[None, :], np.inf)
    best = np.argmin(cost, axis=1)
    return [rooms[b].name if np.isfinite(cost[k, b]) else "" for k, b in enumerate(best)]


def _densify(path: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ~step metres along the path and their arc lengths: ([N, 2], [N])."""
    s = _arc(path)
    q = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / step)) + 1))
    pts = np.stack([np.interp(q, s, path[:, 0]), np.interp(q, s, path[:, 1])], axis=1)
    return pts, q


def _room_events(
    rooms: tuple[Room, ...], pts: np.ndarray, q: np.ndarray, cfg: InstructionConfig
) -> tuple[list[_Event], str]:
    """Room changes along the densified path, ignoring short flickers; also the goal's room."""
    names = _room_of(rooms, pts)
    runs: list[list] = []  # [name, s_start, s_end]
    for name, s in zip(names, q, strict=True):
        if runs and runs[-1][0] == name:
            runs[-1][2] = s
        else:
            runs.append([name, s, s])
    kinds = {r.name: r.kind for r in rooms}

    def keep(k: int, r: list) -> bool:
        if k in (0, len(runs) - 1):
            return True
        least = cfg.min_corridor_run_m if kinds.get(r[0]) == "corridor" else cfg.min_room_run_m
        return r[2] - r[1] >= least

    kept = [r for k, r in enumerate(runs) if keep(k, r)]
    merged: list[list] = []
    for r in kept:
        if merged and merged[-1][0] == r[0]:
            merged[-1][2] = r[2]
        else:
            merged.append(list(r))
    events = []
    for prev, nxt in zip(merged[:-1], merged[1:], strict=True):
        s = float(nxt[1])
        if prev[0]:
            events.append(_Event(s, "exit", prev[0]))
        if nxt[0]:
            events.append(_Event(s, "enter", nxt[0]))
    return events, (merged[-1][0] if merged else "")


def _nearest_on_path(path: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For points xy [L, 2]: distance to the polyline [L], arc length there [L], side [L]
    (+1 left of the direction of travel, -1 right)."""
    a, b = path[:-1], path[1:]
    d = b - a
    len2 = np.maximum(np.sum(d * d, axis=1), 1e-12)
    t = np.clip(np.einsum("lsk,sk->ls", xy[:, None, :] - a[None], d) / len2, 0.0, 1.0)
    proj = a[None] + t[..., None] * d[None]
    dist = np.linalg.norm(xy[:, None, :] - proj, axis=2)
    k = np.argmin(dist, axis=1)
    rows = np.arange(len(xy))
    s = _arc(path)[k] + t[rows, k] * np.sqrt(len2[k])
    rel = xy - proj[rows, k]
    cross = d[k, 0] * rel[:, 1] - d[k, 1] * rel[:, 0]
    return dist[rows, k], s, np.where(cross >= 0, 1, -1)


def _is_door(lm: Landmark) -> bool:
    return "door" in lm.name


def _landmark_events(scene: Scene, path: np.ndarray, cfg: InstructionConfig) -> list[_Event]:
    """Doorways gone through and furniture walked past (closest approach away from the ends).

    Furniture counts only when it stands in the room the path is in at its closest approach,
    so nothing is "passed" through a wall.
    """
    landmarks = scene.landmarks
    if not landmarks:
        return []
    xy = np.array([(lm.x, lm.y) for lm in landmarks], dtype=np.float64)
    dist, s, side = _nearest_on_path(path, xy)
    arc = _arc(path)
    total = arc[-1]
    at = np.stack([np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])], axis=1)
    room_at = _room_of(scene.rooms, at)
    events = []
    for lm, d, si, sd, room in zip(landmarks, dist, s, side, room_at, strict=True):
        if _is_door(lm):
            if d <= cfg.doorway_dist_m and 0.0 < si < total:
                events.append(_Event(float(si), "door", lm.name))
        elif d <= cfg.landmark_dist_m and 1.0 < si < total - 1.0 and lm.room in ("", room):
            events.append(_Event(float(si), "pass", lm.name, 1.0 if sd > 0 else -1.0, float(d)))
    return events


def _thin_landmarks(
    events: list[_Event], cuts: list[float], scene: Scene, per_leg: int
) -> list[_Event]:
    """Keep at most per_leg furniture events per leg: names unique in the scene first (a lone
    "sofa" guides better than one of six "chairs"), then the nearest to the path."""
    count: dict[str, int] = {}
    for lm in scene.landmarks:
        count[lm.name] = count.get(lm.name, 0) + 1
    keep = [e for e in events if e.kind != "pass"]
    for s0, s1 in zip(cuts[:-1], cuts[1:], strict=True):
        leg = [e for e in events if e.kind == "pass" and s0 <= e.s < s1]
        leg.sort(key=lambda e: (count.get(e.text, 0) > 1, e.dist, e.s))
        keep += leg[:per_leg]
    return sorted(keep, key=lambda e: e.s)


def _turn_text(ev: _Event, cfg: InstructionConfig, rng: np.random.Generator) -> str:
    """Turn phrase; a reversal is "turn around" when standing, a "sharp" turn when walking."""
    a = abs(ev.angle)
    if a >= cfg.around_turn_deg:
        key = "around" if ev.s == 0.0 else "sharp"
    else:
        key = "slight" if a < cfg.slight_turn_deg else "turn"
    return str(rng.choice(_TURN[key])).format(side=ev.text)


def _phrases(
    events: list[_Event], kinds: dict[str, str], rng: np.random.Generator, merge_m: float
) -> list[tuple[float, str]]:
    """Clauses for doorway, room and furniture events, in path order: [(arc metres, text)].

    A doorway absorbs the room change at it ("go through the doorway into the kitchen"); a
    room change without a doorway names only the room entered.
    """
    pick = lambda options: str(rng.choice(options))  # noqa: E731
    used = [False] * len(events)
    out: list[tuple[float, str]] = []

    def near(i: int, kind: str) -> int | None:
        best = None
        for k, e in enumerate(events):
            if not used[k] and e.kind == kind and abs(e.s - events[i].s) <= merge_m:
                if best is None or abs(e.s - events[i].s) < abs(events[best].s - events[i].s):
                    best = k
        return best

    for i, ev in enumerate(events):
        if ev.kind != "door" or used[i]:
            continue
        used[i] = True
        enter, leave = near(i, "enter"), near(i, "exit")
        for k in (enter, leave):
            if k is not None:
                used[k] = True
        if enter is not None:
            out.append((ev.s, f"{pick(_DOOR)} into {_the(events[enter].text)}"))
        elif leave is not None:
            out.append((ev.s, f"exit {_the(events[leave].text)} through the doorway"))
        # A doorway with no room change beside it was only walked by, not through.
    for i, ev in enumerate(events):
        if used[i]:
            continue
        if ev.kind == "exit":
            if near(i, "enter") is not None:
                continue  # the room entered says enough
            out.append((ev.s, pick(_EXIT).format(room=_the(ev.text))))
        elif ev.kind == "enter":
            options = _CORRIDOR if kinds.get(ev.text) == "corridor" else _ENTER
            out.append((ev.s, pick(options).format(room=_the(ev.text))))
        elif ev.kind == "pass":
            side = "left" if ev.angle > 0 else "right"
            out.append((ev.s, pick(_PASS).format(lm=_the(ev.text), side=side)))
    out.sort(key=lambda p: p[0])
    return out


def _sentence(clauses: list[str], rng: np.random.Generator) -> str:
    text = clauses[0]
    for c in clauses[1:]:
        text += str(rng.choice(_JOIN)) + c
    return text[0].upper() + text[1:] + "."


def route_instruction(
    scene: Scene,
    path: np.ndarray,
    start_yaw: float,
    rng: np.random.Generator,
    config: InstructionConfig = InstructionConfig(),
) -> str:
    """English instruction for walking path [W, 2] (metres, W >= 2) from heading start_yaw (rad).

    Mentions turns (slight / plain / sharp / around, left or right), rounded leg distances,
    doorways, rooms entered and left, furniture near the path with its side, and a final stop
    phrase naming the goal's landmark or room.
    """
    path = np.asarray(path, dtype=np.float64)
    if path.ndim != 2 or path.shape[0] < 2 or path.shape[1] != 2:
        raise ValueError(f"path must be [W >= 2, 2], got shape {path.shape}")
    cfg = config
    turns = _turn_events(path, start_yaw, cfg)
    pts, q = _densify(path, cfg.sample_step_m)
    room_events, goal_room = _room_events(scene.rooms, pts, q, cfg)
    others = sorted(room_events + _landmark_events(scene, path, cfg), key=lambda e: e.s)
    kinds = {r.name: r.kind for r in scene.rooms}
    total = float(_arc(path)[-1])

    goal = path[-1]
    near = [
        lm
        for lm in scene.landmarks
        if not _is_door(lm)
        and lm.room in ("", goal_room)
        and math.hypot(lm.x - goal[0], lm.y - goal[1]) <= cfg.goal_landmark_dist_m
    ]
    goal_lm = min(near, key=lambda m: math.hypot(m.x - goal[0], m.y - goal[1])) if near else None
    if goal_lm is not None:  # the stop phrase names it; do not also walk past it
        others = [e for e in others if not (e.kind == "pass" and e.text == goal_lm.name)]
    turns = [t for t in turns if t.s <= total - cfg.end_turn_m]
    # Legs run between turns; the first leg may start with an initial turn at s = 0.
    cuts = [0.0] + [t.s for t in turns if t.s > 0.0] + [total + 1.0]
    others = _thin_landmarks(others, cuts, scene, cfg.landmarks_per_leg)
    phrases = _phrases(others, kinds, rng, cfg.turn_merge_m)
    turn_at = {t.s: t for t in turns}
    legs: list[list[str]] = []
    for s0, s1 in zip(cuts[:-1], cuts[1:], strict=True):
        clauses = []
        if s0 in turn_at:
            clauses.append(_turn_text(turn_at[s0], cfg, rng))
        if min(s1, total) - s0 >= 0.75:
            options = _MOVE if legs or clauses else _MOVE_FIRST
            clauses.append(str(rng.choice(options)).format(d=_distance(min(s1, total) - s0)))
        seen: set[str] = set()
        for s, text in phrases:
            if s0 <= s < s1 and text not in seen:
                clauses.append(text)
                seen.add(text)
        if clauses:
            legs.append(clauses)

    if goal_lm is not None:
        stop = str(rng.choice(_STOP_LM)).format(lm=_the(goal_lm.name))
    elif goal_room and not any(_the(goal_room) in c for c in (legs[-1] if legs else [])):
        stop = str(rng.choice(_STOP_ROOM)).format(room=_the(goal_room))
    else:  # the last leg already named the room it ends in
        stop = str(rng.choice(_STOP_HERE))
    # A short last leg carries the stop; a long one gets its own closing sentence.
    if legs and len(legs[-1]) <= 2:
        legs[-1].append(stop)
    else:
        legs.append([stop])
    return " ".join(_sentence(c, rng) for c in legs)
