"""Furniture pieces and groups, with sizes and heights of ordinary indoor furniture (metres).

Every factory takes the scene's generator and returns a Group (front = local +y). Heights
span 0.3-2.0 m so that a tilted multi-channel LiDAR sees some pieces and passes over others.
"""

from __future__ import annotations

import math

import numpy as np

from rtnav.envs.scenes.furnish import Group, Piece, make_group
from rtnav.envs.scenes.scene import COLUMN, FURNITURE


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def single(name: str, width: float, depth: float, height: float, kind: int = FURNITURE) -> Group:
    return make_group([Piece(name, 0.0, 0.0, width / 2, depth / 2, 0.0, height, kind)])


def _chair(x: float, y: float, yaw: float, rng: np.random.Generator) -> Piece:
    s = _u(rng, 0.22, 0.26)
    return Piece("chair", x, y, s, s, yaw, _u(rng, 0.85, 1.0))


def desk_with_chair(rng: np.random.Generator) -> Group:
    w, d = _u(rng, 1.2, 1.6), _u(rng, 0.6, 0.8)
    desk = Piece("desk", 0.0, d / 2, w / 2, d / 2, 0.0, _u(rng, 0.72, 0.76))
    chair = _chair(_u(rng, -0.2, 0.2), d + 0.33, _u(rng, -0.35, 0.35), rng)
    return make_group([desk, chair])


def bookshelf(rng: np.random.Generator) -> Group:
    return single("bookshelf", _u(rng, 0.8, 1.6), _u(rng, 0.3, 0.4), _u(rng, 1.8, 2.0))


def cabinet(rng: np.random.Generator) -> Group:
    return single("cabinet", _u(rng, 0.8, 1.2), _u(rng, 0.45, 0.6), _u(rng, 0.9, 1.2))


def plant(rng: np.random.Generator) -> Group:
    s = _u(rng, 0.35, 0.5)
    return single("plant", s, s, _u(rng, 1.0, 1.6))


def water_cooler(rng: np.random.Generator) -> Group:
    return single("water cooler", 0.35, 0.35, _u(rng, 1.1, 1.3))


def printer(rng: np.random.Generator) -> Group:
    return single("printer", _u(rng, 0.6, 0.8), _u(rng, 0.55, 0.65), _u(rng, 1.1, 1.3))


def bench(rng: np.random.Generator) -> Group:
    return single("bench", _u(rng, 1.2, 1.8), _u(rng, 0.4, 0.5), _u(rng, 0.42, 0.48))


def shelving(rng: np.random.Generator, length: float | None = None) -> Group:
    w = _u(rng, 1.5, 2.5) if length is None else length
    return single("shelf", w, _u(rng, 0.5, 0.6), _u(rng, 1.8, 2.0))


def reception_desk(rng: np.random.Generator) -> Group:
    return single("reception desk", _u(rng, 2.0, 2.8), _u(rng, 0.7, 0.9), _u(rng, 1.05, 1.15))


def column(size: float, height: float) -> Group:
    return single("column", size, size, height, COLUMN)


def screen(rng: np.random.Generator) -> Group:
    return single("screen", _u(rng, 1.6, 2.4), 0.1, _u(rng, 1.5, 1.8))


def crates(rng: np.random.Generator, n: int) -> Group:
    """n low crates (0.3-0.6 m) pushed together at odd angles."""
    pieces, x = [], 0.0
    for _ in range(n):
        s = _u(rng, 0.25, 0.45)
        y, yaw, h = _u(rng, -0.1, 0.1), _u(rng, -0.3, 0.3), _u(rng, 0.3, 0.6)
        pieces.append(Piece("crate", x + s, y, s, s, yaw, h))
        x += 2 * s + 0.05
    return make_group(pieces)


def lounge(rng: np.random.Generator, armchairs: int) -> Group:
    """Sofa with a coffee table in front and up to two armchairs angled towards it."""
    sw, sd = _u(rng, 1.8, 2.4), _u(rng, 0.85, 0.95)
    pieces = [Piece("sofa", 0.0, sd / 2, sw / 2, sd / 2, 0.0, _u(rng, 0.75, 0.85))]
    tw, td = _u(rng, 1.0, 1.2), _u(rng, 0.5, 0.6)
    # Gaps inside the group stay under the robot's 0.60 m width: no pocket between pieces.
    ty = sd + 0.35 + td / 2
    pieces.append(Piece("coffee table", 0.0, ty, tw / 2, td / 2, 0.0, _u(rng, 0.38, 0.45)))
    a = _u(rng, 0.38, 0.45)
    for side in (-1, 1)[:armchairs]:
        ang = side * _u(rng, 0.35, 0.7)
        x = side * (tw / 2 + 0.2 + a)
        pieces.append(Piece("armchair", x, ty + 0.1, a, a, ang, _u(rng, 0.75, 0.85)))
    return make_group(pieces)


def meeting_table(rng: np.random.Generator, max_chairs: int, length: float | None = None) -> Group:
    """Long table with chairs along both long sides (0.7 m per seat)."""
    tl = _u(rng, 1.8, 3.2) if length is None else length
    tw = _u(rng, 0.9, 1.2)
    pieces = [Piece("meeting table", 0.0, 0.0, tl / 2, tw / 2, 0.0, _u(rng, 0.72, 0.76))]
    per_side = max(0, min(int(tl // 0.7), max_chairs // 2))
    # Chairs 0.7 m apart leave gaps too narrow for a pocket of free space between them.
    xs = (np.arange(per_side) - (per_side - 1) / 2) * 0.7
    for side in (-1, 1):
        for x in xs:
            y = side * (tw / 2 + 0.3)
            pieces.append(_chair(float(x), y, _u(rng, -0.2, 0.2), rng))
    return make_group(pieces, free_standing=True)


def dining_table(rng: np.random.Generator, chairs: int) -> Group:
    """Small square table with up to four chairs, one per side."""
    s = _u(rng, 0.4, 0.5)
    pieces = [Piece("table", 0.0, 0.0, s, s, 0.0, _u(rng, 0.72, 0.76))]
    for k in range(min(chairs, 4)):
        ang = k * math.pi / 2
        r = s + 0.32
        pieces.append(_chair(r * math.cos(ang), r * math.sin(ang), ang + _u(rng, -0.25, 0.25), rng))
    return make_group(pieces, free_standing=True)


def counter_with_fridge(rng: np.random.Generator) -> Group:
    cl = _u(rng, 1.8, 3.2)
    fs = _u(rng, 0.33, 0.37)
    counter = Piece("counter", 0.0, 0.3, cl / 2, 0.3, 0.0, _u(rng, 0.88, 0.92))
    fridge = Piece("fridge", cl / 2 + 0.03 + fs, fs, fs, fs, 0.0, _u(rng, 1.8, 1.95))
    return make_group([counter, fridge])


def desk_block(rng: np.random.Generator, chairs: int) -> Group:
    """Two desks back to back with chairs on both long sides (open-plan offices)."""
    bl, bd = _u(rng, 2.2, 3.0), _u(rng, 1.3, 1.5)
    pieces = [Piece("desks", 0.0, 0.0, bl / 2, bd / 2, 0.0, _u(rng, 0.72, 0.76))]
    per_side = min(2, chairs // 2)
    for side in (-1, 1):
        for k in range(per_side):
            x = (k - (per_side - 1) / 2) * bl / 2
            pieces.append(_chair(x, side * (bd / 2 + 0.3), _u(rng, -0.35, 0.35), rng))
    return make_group(pieces, free_standing=True)


def workbench(rng: np.random.Generator) -> Group:
    return single("workbench", _u(rng, 2.0, 3.0), _u(rng, 0.8, 1.0), _u(rng, 0.88, 0.95))


def armchair(rng: np.random.Generator) -> Group:
    a = _u(rng, 0.75, 0.9)
    return single("armchair", a, a, _u(rng, 0.75, 0.85))
