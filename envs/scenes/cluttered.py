"""The `cluttered` family: a few large rooms packed with furniture off one corridor.

Open-plan offices, libraries, cafeterias, warehouses and labs of 6-10 m, each filled by its
program on a lattice and then strewn with loose pieces (plants, crates, armchairs, cabinets)
until the box budget or the room runs out. Aisles are narrower than elsewhere (0.70 m of
clearance) but every room stays connected for the 0.30 m robot.
"""

from __future__ import annotations

import numpy as np

from rtnav.envs.scenes import catalog as cat
from rtnav.envs.scenes import layout as L
from rtnav.envs.scenes.floor_plan import PlanBuilder
from rtnav.envs.scenes.furnish import Furnisher
from rtnav.envs.scenes.programs import furnish_rooms

MAX_BOXES = 128
GAP = 0.70  # furniture clearance in these rooms, metres (robot diameter 0.60 plus 0.10)

USES = ("open office", "library", "cafeteria", "warehouse", "lab", "storage")
USE_WEIGHTS = (0.28, 0.16, 0.14, 0.16, 0.14, 0.12)
NAMES = {"storage": "storage room"}
MAX_USES = {"cafeteria": 1, "library": 2, "lab": 2}
PATTERNS = (("bands",), ("lobby", "bands"), ("bands", "corridor", "bands"))

LOOSE = (cat.plant, cat.cabinet, cat.armchair, cat.bench, lambda rng: cat.crates(rng, 2))


def clutter(f: Furnisher, rng: np.random.Generator) -> None:
    """Loose pieces wherever they still fit, against walls or free-standing."""
    misses = 0
    while misses < 6 and f.cap > 0 and f.plan.remaining() > 0:
        make = LOOSE[int(rng.integers(len(LOOSE)))]
        if rng.random() < 0.7:
            placed = f.against_wall(make(rng), tries=6)
        else:  # loose pieces stand roughly square to the room, not at any angle
            yaw = float(rng.choice([0.0, np.pi / 2]) + rng.uniform(-0.3, 0.3))
            placed = f.free(make(rng), yaw=yaw, tries=10)
        misses = 0 if placed else misses + 1


def build(plan: PlanBuilder, rng: np.random.Generator) -> None:
    cfg = plan.cfg
    t_in = int(rng.choice(cfg.inner_wall_q))
    t_out = cfg.outer_wall_q
    pattern = PATTERNS[int(rng.integers(len(PATTERNS)))]
    strips, y = [], 0
    for kind in ("rooms", "corridor", "rooms"):
        if kind == "corridor":
            size = L.even_q(plan, rng, 1.8, 2.6) + t_in
        else:
            size = int(rng.integers(L.q_of(plan, 6.0), L.q_of(plan, 9.0) + 1))
        name = (
            ("main corridor" if "corridor" in pattern else "corridor") if kind == "corridor" else ""
        )
        strips.append(L.Strip(kind, y, y + size, name))
        y += size

    width = L.q_of(plan, float(rng.uniform(18.0, 28.0)))
    fixed = {
        "lobby": int(rng.integers(L.q_of(plan, 4.5), L.q_of(plan, 6.5) + 1)),
        "corridor": L.even_q(plan, rng, 1.8, 2.4) + t_in,
    }
    sizes = [fixed.get(k, 0) for k in pattern]
    share = iter(L.split_evenly(rng, width - sum(sizes), pattern.count("bands")))
    columns, x = [], 0
    for k, size in zip(pattern, sizes, strict=True):
        size = next(share) if k == "bands" else size
        name = {"lobby": "lobby", "corridor": "cross corridor"}.get(k, "")
        columns.append(L.Column(k, x, x + size, name, "lobby" if k == "lobby" else ""))
        x += size
    lay = L.BandLayout(
        columns,
        strips,
        [t_out] + [t_in] * (len(columns) - 1) + [t_out],
        [t_out, t_in, t_in, t_out],
        part_q=t_in,
    )

    used: dict[str, int] = {}
    for c, col in enumerate(columns):
        if col.kind != "bands":
            continue
        for k, s in enumerate(strips):
            if s.kind != "rooms":
                continue
            total, hi = col.x1_q - col.x0_q, L.q_of(plan, 10.0)
            lo = min(L.q_of(plan, 6.0), total // -(-total // hi))
            parts = L.split_run(rng, total, lo, hi)
            x0 = col.x0_q
            row = []
            for p in parts:
                ok = [used.get(u, 0) < MAX_USES.get(u, 9) for u in USES]
                weights = np.array(USE_WEIGHTS) * ok
                use = USES[int(rng.choice(len(USES), p=weights / weights.sum()))]
                used[use] = used.get(use, 0) + 1
                base = NAMES.get(use, use)
                cell = L.Cell(
                    base if used[use] == 1 else f"{base} {used[use]}", use, k, c, x0, x0 + p
                )
                rx0, _, rx1, _ = L.cell_rect(lay, cell)
                side = "N" if k == 0 else "S"
                for _ in range(1 + int(p * cfg.quantum >= 8.0)):  # big rooms get two doorways
                    w = 2 * int(
                        rng.integers(cfg.door_width_q[0] // 2, cfg.wide_door_width_q[1] // 2 + 1)
                    )
                    centre = L.door_centre(rng, rx0, rx1, w, cfg.jamb_q)
                    clash = (
                        any(
                            abs(centre - d.centre_q) < (w + d.width_q) // 2 + 20 for d in cell.doors
                        )
                        if centre
                        else True
                    )
                    if not clash:
                        cell.doors.append(L.DoorSpec(side, centre, w))
                if not cell.doors:
                    raise ValueError(f"room {cell.name!r} got no doorway")
                row.append(cell)
                x0 += p
            lay.cells.extend(row)
    built = L.build(lay, plan)
    furnish_rooms(plan, built, rng, gap=GAP, extra=clutter)
