"""Decision steps per second of the batched world: one 0.5 s chunk + one LiDAR scan per row.

Each row holds its own procedural scene and starts at its own episode's start; commands are
drawn from NaVILA's action set. Writes JSON with the device and versions.

    python -m benchmarks.bench_world --batch 1,16,64,256,1024
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks.common import environment, parse_ints, write_result
from rtnav.compile_cache import enable_compilation_cache
from rtnav.envs.bodies.kinematic import KinematicBody
from rtnav.envs.episodes import scene_episodes
from rtnav.envs.lidar import LidarConfig, scan
from rtnav.envs.scenes import make_scene
from rtnav.envs.world import build_world

COMMANDS = np.array(
    [[0.5, 0.0, 0.0], [0.0, 0.0, np.pi / 6], [0.0, 0.0, -np.pi / 6], [0.0, 0.0, 0.0]], np.float32
)


def batch_inputs(family: str, batch: int, unique: int, seed: int):
    """Scenes and episode starts [B, 3] for `batch` rows over min(batch, unique) scenes."""
    n = min(batch, unique)
    scenes = [make_scene(family, seed + i) for i in range(n)]
    per = min(-(-batch // n), 8)  # starts per scene, cycled beyond that
    starts = [[e.start for e in scene_episodes(s, per, seed)] for s in scenes]
    rows = [scenes[i % n] for i in range(batch)]
    picks = [starts[i % n][(i // n) % per] for i in range(batch)]
    return rows, np.stack(picks).astype(np.float32)


def measure(family: str, batch: int, steps: int, unique: int, seed: int) -> dict:
    body = KinematicBody()
    cfg = LidarConfig()
    t0 = time.perf_counter()
    scenes, starts = batch_inputs(family, batch, unique, seed)
    world, _ = build_world(scenes, body)
    t_build = time.perf_counter() - t0

    init = jax.jit(body.init)

    @jax.jit
    def decision(world, state, cmd, key):
        k_body, k_scan = jax.random.split(key)
        state = body.step(world, state, cmd, k_body)
        return state, scan(world, body, state, k_scan, cfg)

    key = jax.random.PRNGKey(seed)
    state = init(world, jnp.asarray(starts), key)
    rng = np.random.default_rng(seed)
    cmds = [jnp.asarray(COMMANDS[rng.integers(0, 4, size=batch)]) for _ in range(steps + 1)]
    t0 = time.perf_counter()
    state, sc = decision(world, state, cmds[0], key)
    jax.block_until_ready(sc.ranges)
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    for t in range(steps):
        state, sc = decision(world, state, cmds[t + 1], jax.random.fold_in(key, t))
    jax.block_until_ready(sc.ranges)
    elapsed = time.perf_counter() - t0
    return {
        "batch": batch,
        "steps": steps,
        "distinct_scenes": min(batch, unique),
        "geoms_per_scene": world.num_scene_geoms,
        "beams": cfg.num_points,
        "decision_steps_per_s": steps / elapsed,
        "row_decisions_per_s": steps * batch / elapsed,
        "seconds_per_step": elapsed / steps,
        "compile_s": t_compile,
        "build_s": t_build,
        "contacts_per_row": float(np.asarray(state.contacts).mean()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", default="1,16,64,256,1024", help="comma-separated batch sizes")
    ap.add_argument("--steps", type=int, default=10, help="timed decision steps per batch size")
    ap.add_argument("--family", default="office", help="scene family")
    ap.add_argument("--unique", type=int, default=64, help="distinct scenes at most per batch")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--out", default=None, help="JSON path (default benchmarks/results/world_<backend>.json)"
    )
    args = ap.parse_args()
    enable_compilation_cache()
    env = environment()
    rows = []
    for b in parse_ints(args.batch):
        r = measure(args.family, b, args.steps, args.unique, args.seed)
        rows.append(r)
        print(
            f"B={b:5d}  {r['decision_steps_per_s']:8.2f} decision steps/s  "
            f"{r['row_decisions_per_s']:10.1f} row-decisions/s  compile {r['compile_s']:.1f} s",
            flush=True,
        )
    out = args.out or f"benchmarks/results/world_{env['backend']}.json"
    write_result(
        out,
        {
            "benchmark": "world",
            "what": "one 0.5 s kinematic-body chunk + one 360-beam LiDAR scan per row, per step",
            "family": args.family,
            "body_config": asdict(KinematicBody().config),
            "lidar_config": asdict(LidarConfig()),
            "environment": env,
            "results": rows,
        },
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
