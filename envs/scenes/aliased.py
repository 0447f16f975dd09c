"""The `aliased` family: one room module repeated along corridors (perceptual aliasing).

Every room is the same module: same size, same doorway offset, same furniture, translated
along the corridor and mirrored across it, and every wall is 0.20 m thick so the modules are
exactly congruent. One corridor with modules on both sides, or two corridors joined at both
ends into a loop; only the ends (a stair hall, end corridors, outer walls) tell places apart.
"""

from __future__ import annotations

import numpy as np

from rtnav.envs.scenes import layout as L
from rtnav.envs.scenes.floor_plan import PlanBuilder
from rtnav.envs.scenes.furnish import Furnisher
from rtnav.envs.scenes.programs import PROGRAMS, furnish_rooms

MAX_BOXES = 112

# Uses a module may have, with the name its rooms are numbered under.
MODULE_USES = ("office", "storage", "meeting room", "break room")
MODULE_WEIGHTS = (0.55, 0.15, 0.15, 0.15)
MODULE_NAMES = {"office": "office", "storage": "storage room"}
MAX_PER_MODULE = 6  # furniture boxes per module


def build(plan: PlanBuilder, rng: np.random.Generator) -> None:
    cfg = plan.cfg
    t = 4  # one thickness for every wall (quanta): keeps all modules congruent
    two = rng.random() < 0.4
    mw = L.q_of(plan, float(rng.uniform(3.0, 4.5)))  # module width, centreline to centreline
    md = L.q_of(plan, float(rng.uniform(4.0, 5.5)))  # module depth, centreline to centreline
    cw = L.even_q(plan, rng, 1.6, 2.4) + t  # corridor strip
    if two:
        pattern = ("corridor", "bands", "corridor")
        sides = ["N", None, "S", "N", None, "S"]  # doorway side of each strip (None: corridor)
        n_range = (4, 5)  # 16-20 modules: leaves each at least two pieces of furniture
    else:
        pattern = (("bands",), ("lobby", "bands"), ("corridor", "bands", "corridor"))[
            int(rng.integers(3))
        ]
        sides = ["N", None, "S"]
        n_range = (5, 8)
    end = {"lobby": L.q_of(plan, float(rng.uniform(4.0, 6.0))), "corridor": cw}
    ends = sum(end[k] for k in pattern if k != "bands")
    fit = [
        n
        for n in range(n_range[0], n_range[1] + 1)
        if 16.0 <= (n * mw + ends) * cfg.quantum <= 34.0
    ]
    n = int(rng.choice(fit)) if fit else n_range[0]

    strips, y, corr_names = (
        [],
        0,
        iter(["south corridor", "north corridor"] if two else ["corridor"]),
    )
    for side in sides:
        size = md if side else cw
        strips.append(
            L.Strip("rooms" if side else "corridor", y, y + size, "" if side else next(corr_names))
        )
        y += size
    columns, x = [], 0
    names = iter(["west corridor", "east corridor"])
    for k in pattern:
        size = n * mw if k == "bands" else end[k]
        name = {"lobby": "stair hall", "corridor": next(names) if k == "corridor" else ""}.get(
            k, ""
        )
        columns.append(L.Column(k, x, x + size, name, "lobby" if k == "lobby" else ""))
        x += size
    lay = L.BandLayout(columns, strips, [t] * (len(columns) + 1), [t] * (len(strips) + 1), t)

    # The module: its use, doorway offset and width, shared by every copy.
    use = MODULE_USES[int(rng.choice(len(MODULE_USES), p=MODULE_WEIGHTS))]
    if use in ("meeting room", "break room") and min(mw, md) * cfg.quantum < 3.8:
        use = "office"
    base = MODULE_NAMES.get(use, use)
    width = 2 * int(rng.integers(cfg.door_width_q[0] // 2, cfg.door_width_q[1] // 2 + 1))
    offset = L.door_centre(rng, t // 2, mw - t // 2, width, cfg.jamb_q)
    bands = pattern.index("bands")
    count = 0
    for k, side in enumerate(sides):
        if side is None:
            continue
        for i in range(n):
            x0 = columns[bands].x0_q + i * mw
            count += 1
            cell = L.Cell(f"{base} {count}", use, k, bands, x0, x0 + mw)
            cell.doors.append(L.DoorSpec(side, x0 + offset, width))
            lay.cells.append(cell)
    built = L.build(lay, plan)

    # Furnish the first module, then copy it into every other one.
    per_module = min(MAX_PER_MODULE, (plan.remaining() - 6) // len(lay.cells))
    first = lay.cells[0]
    room = next(b.room for b in built if b.room.name == first.name)
    start = len(plan.boxes)
    PROGRAMS[use](Furnisher(plan, room, rng, per_module), rng)
    template = plan.boxes[start:]
    ref_x, ref_y = first.x0_q, lay.strips[first.strip].y1_q  # corridor-side wall of module 0
    for cell in lay.cells[1:]:
        s = lay.strips[cell.strip]
        dx = plan.m(cell.x0_q - ref_x)
        mirrored = cell.doors[0].side == "S"
        for b in template:
            cx, cy, hx, hy, yaw, h = b.box
            if mirrored:  # reflect across the corridor: the doorway faces south
                cy, yaw = plan.m(s.y0_q) + (plan.m(ref_y) - cy), -yaw
            else:
                cy = cy + plan.m(s.y1_q - ref_y)
            plan.add_box(cx + dx, cy, hx, hy, yaw, h, b.kind, b.name, cell.name)
    # Halls at the ends get what is left; corridors stay bare so they repeat exactly.
    furnish_rooms(plan, [b for b in built if b.program == "lobby"], rng)
