"""The `office` family: rooms of mixed use off one or two corridors, a lobby, furniture.

Layout: one corridor between two bands of rooms, or two corridors around a middle band;
optionally a lobby at one end and a cross corridor through the bands. Each room opens onto a
corridor (middle-band rooms sometimes onto both); some neighbours share a door, and end rooms
may open onto the lobby, so the plan has loops.
"""

from __future__ import annotations

import numpy as np

from rtnav.envs.scenes import layout as L
from rtnav.envs.scenes.floor_plan import PlanBuilder
from rtnav.envs.scenes.programs import furnish_rooms

MAX_BOXES = 120

# Room uses of ordinary cellular offices, drawn with these weights.
USES = ("office", "meeting room", "kitchen", "storage", "copy room", "break room")
USE_WEIGHTS = (0.48, 0.16, 0.09, 0.1, 0.08, 0.09)
MAX_USES = {"kitchen": 1, "copy room": 1, "break room": 1, "storage": 2}  # per floor
MIN_SIDE = {"meeting room": 3.8, "kitchen": 3.2, "break room": 3.2}  # metres, shorter side
NAMES = {"storage": "storage room"}

# Column arrangements along x: plain bands, lobby at one end, a cross corridor.
PATTERNS = (
    ("lobby", "bands"),
    ("bands", "lobby"),
    ("bands",),
    ("lobby", "bands", "corridor", "bands"),
    ("bands", "corridor", "bands", "lobby"),
    ("bands", "corridor", "bands"),
)
PATTERN_WEIGHTS = (0.22, 0.22, 0.1, 0.18, 0.18, 0.1)


def build(plan: PlanBuilder, rng: np.random.Generator) -> None:
    cfg = plan.cfg
    t_in = int(rng.choice(cfg.inner_wall_q))
    t_out = cfg.outer_wall_q
    two = rng.random() < 0.45

    # Strips south to north; corridor strips hold the corridor plus one wall thickness.
    if two:
        kinds = ["rooms", "corridor", "rooms", "corridor", "rooms"]
        depths = [(4.0, 6.0), None, (4.5, 7.0), None, (4.0, 6.0)]
        corridor_names = ["south corridor", "north corridor"]
    else:
        kinds = ["rooms", "corridor", "rooms"]
        depths = [(4.0, 7.0), None, (4.0, 7.0)]
        corridor_names = ["corridor"]
    pattern = PATTERNS[int(rng.choice(len(PATTERNS), p=PATTERN_WEIGHTS))]
    if "corridor" in pattern and not two:
        corridor_names = ["main corridor"]
    strips, y, names = [], 0, iter(corridor_names)
    for kind, d in zip(kinds, depths, strict=True):
        if kind == "corridor":
            length = L.even_q(plan, rng, 1.6, 2.4) + t_in
        else:
            length = int(rng.integers(L.q_of(plan, d[0]), L.q_of(plan, d[1]) + 1))
        strips.append(L.Strip(kind, y, y + length, next(names) if kind == "corridor" else ""))
        y += length

    # Columns west to east.
    width = L.q_of(plan, float(rng.uniform(20.0, 33.0)))
    fixed = {
        "lobby": lambda: int(rng.integers(L.q_of(plan, 5.0), L.q_of(plan, 8.0) + 1)),
        "corridor": lambda: L.even_q(plan, rng, 1.6, 2.2) + t_in,
    }
    sizes = [fixed[k]() if k in fixed else 0 for k in pattern]
    n_bands = pattern.count("bands")
    rest = width - sum(sizes)
    share = L.split_evenly(rng, rest, n_bands)
    columns, x, bi = [], 0, 0
    for k, size in zip(pattern, sizes, strict=True):
        if k == "bands":
            size, bi = share[bi], bi + 1
        name = {"lobby": "lobby", "corridor": "cross corridor"}.get(k, "")
        program = {"lobby": "lobby", "corridor": "corridor"}.get(k, "")
        columns.append(L.Column(k, x, x + size, name, program))
        x += size

    lay = L.BandLayout(
        columns=columns,
        strips=strips,
        x_thick=[t_out] + [t_in] * (len(columns) - 1) + [t_out],
        y_thick=[t_out] + [t_in] * (len(strips) - 1) + [t_out],
        part_q=2,
    )
    _rooms(plan, lay, rng)
    built = L.build(lay, plan)
    furnish_rooms(plan, built, rng)


def _rooms(plan: PlanBuilder, lay: L.BandLayout, rng: np.random.Generator) -> None:
    cfg = plan.cfg
    used: dict[str, int] = {}
    offices = 0
    for c, col in enumerate(lay.columns):
        if col.kind != "bands":
            continue
        for k, strip in enumerate(lay.strips):
            if strip.kind != "rooms":
                continue
            depth = (strip.y1_q - strip.y0_q) * cfg.quantum
            parts = L.split_run(rng, col.x1_q - col.x0_q, L.q_of(plan, 3.2), L.q_of(plan, 6.5))
            # Merge a pair now and then into an open-plan office.
            if depth >= 5.0 and len(parts) >= 3 and rng.random() < 0.35:
                i = int(rng.integers(len(parts) - 1))
                parts[i : i + 2] = [parts[i] + parts[i + 1]]
            x = col.x0_q
            row = []
            for p in parts:
                wide = p * cfg.quantum >= 7.0
                if wide:
                    use = "open office"
                else:
                    side = min(p * cfg.quantum, depth) - 0.2
                    allowed = [
                        used.get(u, 0) < MAX_USES.get(u, 99) and side >= MIN_SIDE.get(u, 0.0)
                        for u in USES
                    ]
                    weights = np.array(USE_WEIGHTS) * np.array(allowed)
                    use = USES[int(rng.choice(len(USES), p=weights / weights.sum()))]
                if use == "office":
                    offices += 1
                    name = f"office {offices}"
                else:
                    base = NAMES.get(use, use)
                    used[use] = used.get(use, 0) + 1
                    name = base if used[use] == 1 else f"{base} {used[use]}"
                cell = L.Cell(name, use, k, c, x, x + p)
                row.append(cell)
                x += p
            for cell in row:
                _doors(plan, lay, cell, rng)
            _through_rooms(plan, lay, row, rng)
            for left, right in zip(row, row[1:], strict=False):
                if rng.random() < 0.2:
                    _internal_door(plan, lay, left, right, rng)
            lay.cells.extend(row)


def _doors(plan: PlanBuilder, lay: L.BandLayout, cell: L.Cell, rng: np.random.Generator) -> None:
    cfg = plan.cfg
    k, c = cell.strip, cell.col
    corr = [
        s
        for s, kk in (("S", k - 1), ("N", k + 1))
        if 0 <= kk < len(lay.strips) and lay.strips[kk].kind == "corridor"
    ]
    if len(corr) == 2 and rng.random() > 0.35:
        corr = [corr[int(rng.integers(2))]]
    x0, _, x1, _ = L.cell_rect(lay, cell)
    wide = cell.program in ("open office", "meeting room") and rng.random() < 0.5
    lo, hi = cfg.wide_door_width_q if wide else cfg.door_width_q
    for side in corr:
        w = 2 * int(rng.integers(lo // 2, hi // 2 + 1))
        centre = L.door_centre(rng, x0, x1, w, cfg.jamb_q)
        if centre is not None:
            cell.doors.append(L.DoorSpec(side, centre, w))
    # End rooms next to a lobby or cross corridor sometimes open onto it as well.
    col = lay.columns[c]
    for side, nb, at_edge in (
        ("W", c - 1, cell.x0_q == col.x0_q),
        ("E", c + 1, cell.x1_q == col.x1_q),
    ):
        if at_edge and 0 <= nb < len(lay.columns) and lay.columns[nb].kind != "bands":
            if rng.random() < 0.4:
                _side_door(plan, lay, cell, side, rng)


def _through_rooms(plan, lay: L.BandLayout, row: list[L.Cell], rng: np.random.Generator) -> None:
    """Rooms between two corridors: make sure some open onto both, so both are reachable.

    Two rooms when no lobby or cross corridor joins the corridors, otherwise one.
    """
    k = row[0].strip
    around = [lay.strips[kk].kind for kk in (k - 1, k + 1) if 0 <= kk < len(lay.strips)]
    if around != ["corridor", "corridor"]:
        return
    halls = any(col.kind != "bands" for col in lay.columns)
    need = min(len(row), 1 if halls else 2)
    through = [c for c in row if {d.side for d in c.doors} >= {"S", "N"}]
    others = [c for c in row if c not in through]
    for i in rng.permutation(len(others))[: max(0, need - len(through))]:
        cell = others[int(i)]
        side = "N" if any(d.side == "S" for d in cell.doors) else "S"
        x0, _, x1, _ = L.cell_rect(lay, cell)
        w = 2 * int(rng.integers(plan.cfg.door_width_q[0] // 2, plan.cfg.door_width_q[1] // 2 + 1))
        centre = L.door_centre(rng, x0, x1, w, plan.cfg.jamb_q)
        if centre is not None:
            cell.doors.append(L.DoorSpec(side, centre, w))


def _side_door(plan, lay, cell: L.Cell, side: str, rng: np.random.Generator) -> None:
    cfg = plan.cfg
    _, y0, _, y1 = L.cell_rect(lay, cell)
    w = 2 * int(rng.integers(cfg.door_width_q[0] // 2, cfg.door_width_q[1] // 2 + 1))
    centre = L.door_centre(rng, y0, y1, w, cfg.jamb_q)
    if centre is not None:
        cell.doors.append(L.DoorSpec(side, centre, w))


def _internal_door(plan, lay, left: L.Cell, right: L.Cell, rng: np.random.Generator) -> None:
    _side_door(plan, lay, left, "E", rng)
