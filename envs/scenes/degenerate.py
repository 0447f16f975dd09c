"""The `degenerate` family: long featureless corridors (2-D ICP slides along their axis).

The corridors run 20-30 m with unbroken walls on both sides: no doorway, no furniture, no
column along them. Long halls between or beside them open only at their ends, onto end
corridors (a loop, or a ladder of three corridors) or onto lobbies at both ends of one long
corridor; those ends are the only places a scan can pin down position along the axis.
"""

from __future__ import annotations

import numpy as np

from rtnav.envs.scenes import layout as L
from rtnav.envs.scenes.floor_plan import PlanBuilder
from rtnav.envs.scenes.programs import furnish_rooms

MAX_BOXES = 64

# Long halls and the furnishing program of each.
HALLS = (("warehouse", "warehouse"), ("archive", "library"), ("workshop", "lab"))


def build(plan: PlanBuilder, rng: np.random.Generator) -> None:
    cfg = plan.cfg
    t_in = int(rng.choice(cfg.inner_wall_q))
    t_out = cfg.outer_wall_q
    pattern = ("loop", "ladder", "spine")[int(rng.integers(3))]
    cw = L.even_q(plan, rng, 1.6, 2.4) + t_in  # every corridor strip of the plan

    if pattern == "spine":
        kinds, depth = ["rooms", "corridor", "rooms"], (4.0, 7.0)
        corr_names = ["corridor"]
        columns_kinds = ("lobby", "bands", "lobby")
        end_names = ["west lobby", "east lobby"]
        end_size = lambda: int(rng.integers(L.q_of(plan, 3.5), L.q_of(plan, 5.0) + 1))  # noqa: E731
    else:
        if pattern == "loop":
            kinds, depth = ["corridor", "rooms", "corridor"], (4.0, 8.0)
            corr_names = ["south corridor", "north corridor"]
        else:
            kinds, depth = ["corridor", "rooms", "corridor", "rooms", "corridor"], (3.5, 5.5)
            corr_names = ["south corridor", "middle corridor", "north corridor"]
        columns_kinds = ("corridor", "bands", "corridor")
        end_names = ["west corridor", "east corridor"]
        end_size = lambda: cw  # noqa: E731

    strips, y, names = [], 0, iter(corr_names)
    for kind in kinds:
        if kind == "corridor":
            size, name = cw, next(names)
        else:
            size, name = int(rng.integers(L.q_of(plan, depth[0]), L.q_of(plan, depth[1]) + 1)), ""
        strips.append(L.Strip(kind, y, y + size, name))
        y += size
    # At least 20 m of corridor between its ends (spine: between the lobbies).
    width = L.q_of(plan, float(rng.uniform(30.0 if pattern == "spine" else 28.0, 34.0)))
    ends = [end_size(), end_size()]
    bands = width - sum(ends)
    columns = [
        L.Column(columns_kinds[0], 0, ends[0], end_names[0], "lobby" if pattern == "spine" else ""),
        L.Column("bands", ends[0], ends[0] + bands),
        L.Column(columns_kinds[2], ends[0] + bands, width, end_names[1], ""),
    ]
    if pattern == "spine":
        columns[2].program = "lobby"
    lay = L.BandLayout(
        columns,
        strips,
        [t_out, t_in, t_in, t_out],
        [t_out] + [t_in] * (len(strips) - 1) + [t_out],
        part_q=t_in,
    )

    # Each strip of rooms: one long hall, or two meeting mid-way; doorways only at the ends.
    order = [int(i) for i in rng.permutation(len(HALLS))]
    used = 0
    x0, x1 = columns[1].x0_q, columns[1].x1_q
    for k, s in enumerate(strips):
        if s.kind != "rooms":
            continue
        if rng.random() < 0.5:
            cut = x0 + int(round((x1 - x0) * rng.uniform(0.35, 0.65)))
            spans = [(x0, cut), (cut, x1)]
        else:
            spans = [(x0, x1)]
        for a, b in spans:
            name, program = HALLS[order[used % len(HALLS)]]
            used += 1
            if used > len(HALLS):
                name = f"{name} {used // len(HALLS) + 1}"
            cell = L.Cell(name, program, k, 1, a, b)
            _, ry0, _, ry1 = L.cell_rect(lay, cell)
            ends_here = [side for side, at in (("W", a == x0), ("E", b == x1)) if at]
            if len(ends_here) == 2 and rng.random() < 0.5:
                ends_here = [ends_here[int(rng.integers(2))]]
            for side in ends_here:
                w = 2 * int(
                    rng.integers(cfg.door_width_q[0] // 2, cfg.wide_door_width_q[0] // 2 + 1)
                )
                centre = L.door_centre(rng, ry0, ry1, w, cfg.jamb_q)
                if centre is not None:
                    cell.doors.append(L.DoorSpec(side, centre, w))
            lay.cells.append(cell)
    built = L.build(lay, plan)
    # Corridors are not furnished: their walls must stay featureless.
    furnish_rooms(plan, [b for b in built if b.room.kind == "room"], rng)
