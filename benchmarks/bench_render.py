"""Cost of an egocentric RGB frame (rtnav.envs.render.FrameRenderer) per image size and batch.

Rows are spread over a few procedural scenes (one render model each, built once) at random
free poses; each batch is drawn `--reps` times at fresh yaws, after one warm-up batch. Figures:
milliseconds per frame (wall clock of the whole batch / frames) and frames per second, the
one-time setup (render models and contexts), and the cost of stacking an 8-frame history
for a decision (FrameHistory.stack). The OpenGL backend follows MUJOCO_GL (egl when unset);
the JSON records which implementation drew (on a CPU host: Mesa's llvmpipe).

    python -m benchmarks.bench_render --sizes 512,224 --batches 1,16,64

`--scene-show N` instead times N cold runs of `rtnav scene show` (one top-down picture, a
fresh process each: imports included) and, with `--scene-show-reference`, one run of the
former picture path, which cast the start scan with MJX (KinematicBody.init + lidar.scan,
executed op by op as the command did):

    python -m benchmarks.bench_render --scene-show 5 --scene-show-reference \
        --out benchmarks/results/scene_show_cpu.json
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy import ndimage

from benchmarks.common import environment, parse_ints, write_result
from rtnav.envs.render import CameraConfig, FrameHistory, FrameRenderer
from rtnav.envs.scenes import FAMILIES, make_scene


def free_cells(scene, clearance: float = 0.4) -> np.ndarray:
    """[N, 2] world (x, y) of grid cells at least `clearance` metres from any box."""
    free = ~ndimage.binary_dilation(scene.grid, iterations=int(clearance / scene.grid_resolution))
    return scene.cell_to_world(np.argwhere(free))


def random_poses(cells: list[np.ndarray], rng: np.random.Generator) -> np.ndarray:
    """[b, 3] one random free (x, y) and yaw per row, row i among cells[i]."""
    xy = np.stack([c[rng.integers(len(c))] for c in cells])
    return np.concatenate([xy, rng.uniform(-np.pi, np.pi, (len(cells), 1))], axis=1)


def measure_size(size: int, msaa: int, batches: list[int], scenes: dict, args) -> dict:
    cfg = CameraConfig(width=size, height=size, multisamples=msaa)
    t0 = time.perf_counter()
    renderer = FrameRenderer(scenes, cfg)
    setup_s = time.perf_counter() - t0
    rng = np.random.default_rng(args.seed)
    ids = list(scenes)
    cells = {i: free_cells(s) for i, s in scenes.items()}
    rows = []
    with renderer:
        gl = renderer.gl_strings()
        # The first frames of a context are slower (the GL driver compiles its pipelines).
        t0 = time.perf_counter()
        for _ in range(3):
            renderer.render(ids, random_poses([cells[s] for s in ids], rng))
        warmup_s = time.perf_counter() - t0
        for b in batches:
            out = np.empty((b, size, size, 3), np.uint8)
            times = []
            for rep in range(-1, args.reps):  # rep -1 warms up
                # Rows spread evenly over the scenes, shifted each rep (B = 1 visits them all).
                sid = np.array([ids[(i + rep) % len(ids)] for i in range(b)])
                poses = random_poses([cells[s] for s in sid], rng)
                t = time.perf_counter()
                renderer.render(sid, poses, out=out)
                if rep >= 0:
                    times.append(time.perf_counter() - t)
            per_frame = np.array(times) / b
            row = {
                "batch": b,
                "ms_per_frame": float(1e3 * np.median(per_frame)),
                "ms_per_frame_min": float(1e3 * per_frame.min()),
                "frames_per_s": float(1.0 / np.median(per_frame)),
                "reps": args.reps,
            }
            if b <= args.history_max_batch:
                row["history_stack_ms_per_row"] = history_stack_ms(b, out, args.history_reps)
            rows.append(row)
            print(
                f"{size}x{size} msaa {msaa} B={b}: {row['ms_per_frame']:.1f} ms/frame", flush=True
            )
    return {
        "width": size,
        "height": size,
        "multisamples": cfg.multisamples,
        "setup_s": setup_s,
        "warmup_s": warmup_s,
        "gl": gl,
        "results": rows,
    }


def history_stack_ms(b: int, frames: np.ndarray, reps: int) -> float:
    """ms per row of FrameHistory.stack over 12 captures (8 of them shown) of b rows."""
    h = FrameHistory(b)
    rows = np.arange(b)
    for k in range(12):
        h.push(rows, frames, 0.5 * k)
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        h.stack(rows)
        times.append(time.perf_counter() - t)
    return float(1e3 * np.median(times) / b)


MJX_SCAN_PATH = """
import jax, jax.numpy as jnp, numpy as np
from rtnav.envs.bodies.kinematic import KinematicBody
from rtnav.envs.episodes import scene_episodes
from rtnav.envs.lidar import LidarConfig, scan
from rtnav.envs.scenes import make_scene
from rtnav.envs.world import build_world
from rtnav.viz.scene_view import draw_scene
scene = make_scene("office", 0)
episode = scene_episodes(scene, 1, 0)[0]
body = KinematicBody()
world, _ = build_world([scene], body)
key = jax.random.PRNGKey(0)
state = body.init(world, jnp.asarray(episode.start[None]), key)
s = scan(world, body, state, key, LidarConfig())
pts = np.asarray(s.points[0])[np.asarray(s.mask[0])]
x, y, yaw = (float(v) for v in episode.start)
c, sn = np.cos(yaw), np.sin(yaw)
world_pts = pts @ np.array([[c, sn], [-sn, c]]) + np.array([x, y])
draw_scene(scene, OUT, path=episode.path, instruction=episode.instruction,
           scan_points=world_pts, pose=episode.start)
"""
"""The picture path `rtnav scene show` had before it cast the scan in NumPy (OUT: the PNG)."""


def _timed(cmd: list[str]) -> dict:
    """Wall and CPU seconds (user + system, the child's) of one command."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu}


def scene_show(reps: int, reference: bool) -> dict:
    """Cold-process timings of `rtnav scene show` (and of the former MJX picture path)."""
    rtnav = str(Path(sys.executable).with_name("rtnav"))
    with tempfile.TemporaryDirectory() as tmp:
        png = os.path.join(tmp, "scene.png")
        runs = [_timed([rtnav, "scene", "show", "--out", png]) for _ in range(reps)]
        result = {
            "command": "rtnav scene show --out scene.png (office scene 0, episode seed 0)",
            "runs": runs,
            "wall_s_median": float(np.median([r["wall_s"] for r in runs])),
            "cpu_s_median": float(np.median([r["cpu_s"] for r in runs])),
        }
        if reference:
            code = f"OUT = {png!r}\n" + MJX_SCAN_PATH
            result["former_mjx_path"] = _timed([sys.executable, "-c", code])
    load = os.getloadavg()[0]
    result["load_average_1min"] = load  # other processes on a shared host slow the wall time
    return result


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="512,224", help="square image sizes, pixels")
    ap.add_argument("--batches", default="1,16,64", help="rows per render call")
    ap.add_argument("--scenes", type=int, default=4, help="distinct scenes the rows spread over")
    ap.add_argument("--reps", type=int, default=8)
    ap.add_argument(
        "--multisamples",
        default=f"{CameraConfig().multisamples},0",
        help="MSAA samples to measure (the first is CameraConfig's default)",
    )
    ap.add_argument("--history-max-batch", type=int, default=16)
    ap.add_argument("--history-reps", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="benchmarks/results/render_cpu.json")
    ap.add_argument("--scene-show", type=int, default=0, help="time N runs of rtnav scene show")
    ap.add_argument(
        "--scene-show-reference", action="store_true", help="also time the former MJX path"
    )
    args = ap.parse_args(argv)
    if args.scene_show:
        result = {
            "benchmark": "scene_show",
            "what": "seconds of one `rtnav scene show` picture in a fresh process (imports "
            "included); former_mjx_path: the picture with the start scan cast by MJX",
            "environment": environment(),
            **scene_show(args.scene_show, args.scene_show_reference),
        }
        print(f"wrote {write_result(args.out, result)}")
        return
    if args.scenes < 1 or args.reps < 1:
        raise SystemExit("--scenes and --reps must be >= 1")
    scenes = {
        i: make_scene(FAMILIES[i % len(FAMILIES)], i // len(FAMILIES)) for i in range(args.scenes)
    }
    from rtnav.envs.render import resolve_gl_backend

    result = {
        "benchmark": "render",
        "what": "ms per egocentric RGB frame (FrameRenderer.render, rows drawn one by one on "
        "the host) by image size and batch; setup = render models + contexts of all scenes",
        "gl_backend": resolve_gl_backend(),
        "scenes": [f"{s.family}/{s.seed}" for s in scenes.values()],
        "environment": environment(),
        "sizes": [
            measure_size(s, m, parse_ints(args.batches), scenes, args)
            for s in parse_ints(args.sizes)
            for m in [int(v) for v in args.multisamples.split(",")]
        ],
    }
    print(f"wrote {write_result(args.out, result)}")


if __name__ == "__main__":
    main()
