"""Go2 benchmark: physics steps/s (MJX vs MuJoCo C on the same model), velocity tracking at
NaVILA's commands, falls over 0.5 s chunks in office scenes. Writes JSON with device and
versions.

    python -m benchmarks.bench_go2 --batch 256,1024,4096,8192             # a GPU
    python -m benchmarks.bench_go2 --batch 1,4 --physics-steps 20 --track-batch 1 \\
        --track-seconds 1 --fall-batch 2 --fall-chunks 2                   # CPU smoke run
    python -m benchmarks.bench_go2 --sim2sim --track-batch 16 --fall-batch 64 \\
        --fall-chunks 16 --out benchmarks/results/go2_sim2sim_cpu.json      # MJX vs MuJoCo C

Physics: the training model (Go2 on a floor, home-pose targets, feet in contact), B rows of
`--physics-steps` steps per jitted call; MuJoCo C runs the same model and batch through
mujoco.rollout on every host core. Tracking and falls run the walker `--controller` picks:
"policy" (the default: the bundled learned policy or --policy; without one those sections say
so and hold no figures) or "gait" (the hand-built trot controller, rtnav.envs.go2.gait, only
when named). The JSON says which ran.

--sim2sim (the sim-to-sim gap, learned policy only): the same tracking and office figures
with MJX and with MuJoCo C side by side, from the same commands, scenes, starts and switch
schedule: tracking on the training task's MuJoCo C twin (mujoco_task.Go2JoystickMuJoCo, via
evaluate.navila_tracking), office chunks on MuJoCo C worlds compiled from the same scene MJCF
(rtnav.envs.go2.world_mujoco), plus each simulator's mean motion per commanded chunk. The
physics-rate section is skipped.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from benchmarks.common import environment, parse_ints, write_result
from rtnav.compile_cache import enable_compilation_cache
from rtnav.envs.go2 import evaluate, gait, policy_io
from rtnav.envs.go2.mjcf import Go2Spec, home_joints, home_qpos, training_mjcf

COMMANDS = np.array(
    [[0.5, 0.0, 0.0], [0.0, 0.0, np.pi / 6], [0.0, 0.0, -np.pi / 6], [0.0, 0.0, 0.0]], np.float32
)


def mjx_rate(mj_model: mujoco.MjModel, batch: int, steps: int, repeats: int) -> dict:
    """MJX physics steps/s of `batch` rows, `steps` steps per jitted call."""
    model = mjx.put_model(mj_model)
    home = jnp.asarray(home_joints(Go2Spec()), jnp.float32)
    q0 = jnp.asarray(home_qpos(Go2Spec()), jnp.float32)

    def start(key):
        d = mjx.make_data(model)
        q = q0.at[7:].add(jax.random.uniform(key, (12,), minval=-0.05, maxval=0.05))
        return d.replace(qpos=q, ctrl=home)

    data = jax.jit(jax.vmap(start))(jax.random.split(jax.random.PRNGKey(0), batch))

    @jax.jit
    def run(d):
        def one(d, _):
            return jax.vmap(lambda x: mjx.step(model, x))(d), None

        return jax.lax.scan(one, d, None, length=steps)[0]

    t0 = time.perf_counter()
    data = run(data)
    jax.block_until_ready(data.qpos)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        data = run(data)
    jax.block_until_ready(data.qpos)
    elapsed = time.perf_counter() - t0
    z = np.asarray(data.qpos[:, 2])
    return {
        "batch": batch,
        "steps_per_call": steps,
        "physics_steps_per_s": batch * steps * repeats / elapsed,
        "compile_s": compile_s,
        "finite": bool(np.all(np.isfinite(z))),
        "trunk_height_mean": float(np.nanmean(z)),
    }


def mujoco_c_rate(mj_model: mujoco.MjModel, batch: int, steps: int) -> dict:
    """MuJoCo C physics steps/s of the same model and batch (mujoco.rollout, all host cores)."""
    from mujoco import rollout

    nthread = os.cpu_count() or 1
    datas = [mujoco.MjData(mj_model) for _ in range(nthread)]
    d = mujoco.MjData(mj_model)
    mujoco.mj_resetDataKeyframe(mj_model, d, 0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.zeros(mujoco.mj_stateSize(mj_model, spec))
    mujoco.mj_getState(mj_model, d, state, spec)
    initial = np.tile(state, (batch, 1))
    control = np.tile(d.ctrl, (batch, steps, 1))
    rollout.rollout(mj_model, datas, initial, control[:, :1])  # warm-up
    t0 = time.perf_counter()
    rollout.rollout(mj_model, datas, initial, control)
    elapsed = time.perf_counter() - t0
    return {"batch": batch, "threads": nthread, "physics_steps_per_s": batch * steps / elapsed}


def switch_schedule(batch: int, chunks: int, seed: int) -> np.ndarray:
    """[chunks, B, 3] NaVILA commands, one per 0.5 s chunk: every row cycles turn (random
    side) -> stop -> forward -> a random command, each row starting at its own phase, so every
    row makes the turn -> stop -> forward switches and every other transition occurs too."""
    rng = np.random.default_rng(seed)
    turn = np.where(rng.random((chunks, batch)) < 0.5, 1, 2)  # COMMANDS rows 1/2: left/right
    anything = rng.integers(0, 4, (chunks, batch))
    phase = (np.arange(chunks)[:, None] + np.arange(batch)[None, :]) % 4
    index = np.choose(phase, [turn, np.full_like(turn, 3), np.zeros_like(turn), anything])
    return COMMANDS[index]


def schedule_counts(schedule: np.ndarray) -> dict:
    """Command switches in a [T, B, 3] schedule: changes between chunks, and turn -> stop ->
    forward triples."""
    kind = np.where(schedule[..., 0] > 0, 0, np.where(schedule[..., 2] != 0, 1, 2))  # fwd/turn/stop
    changed = np.any(schedule[1:] != schedule[:-1], axis=-1)
    triple = (kind[:-2] == 1) & (kind[1:-1] == 2) & (kind[2:] == 0)
    return {"command_switches": int(changed.sum()), "turn_stop_forward": int(triple.sum())}


def office_falls(policy, batch: int, chunks: int, seed: int, family: str) -> dict:
    """Falls of the Go2 body in `family` scenes under switch_schedule's NaVILA commands, one
    per 0.5 s chunk (policy: a Go2Policy, or a GaitConfig for the trot controller)."""
    from benchmarks.bench_world import batch_inputs
    from rtnav.envs.bodies.go2_body import Go2Body, Go2Config
    from rtnav.envs.world import build_world

    if isinstance(policy, gait.GaitConfig):
        body = Go2Body(Go2Config(controller="gait", gait=policy))
    else:
        body = Go2Body(policy=policy)
    scenes, starts = batch_inputs(family, batch, 64, seed)
    world, _ = build_world(scenes, body)
    init, step = jax.jit(body.init), jax.jit(body.step)
    state = init(world, jnp.asarray(starts), jax.random.PRNGKey(seed))
    schedule = switch_schedule(batch, chunks, seed)
    poses = [np.asarray(body.pose(state))]
    fall_chunk = np.full(batch, -1, np.int32)
    t0 = time.perf_counter()
    state = step(world, state, jnp.asarray(schedule[0]), jax.random.PRNGKey(0))
    jax.block_until_ready(state.data.qpos)
    compile_s = time.perf_counter() - t0
    elapsed = 0.0
    for t in range(chunks):
        if t:
            t0 = time.perf_counter()
            state = step(world, state, jnp.asarray(schedule[t]), jax.random.PRNGKey(t))
            jax.block_until_ready(state.data.qpos)
            elapsed += time.perf_counter() - t0
        poses.append(np.asarray(body.pose(state)))
        fallen = np.asarray(state.fallen)
        fall_chunk = np.where(fallen & (fall_chunk < 0), t, fall_chunk)
    reasons = np.asarray(state.fall_reason)
    physics = body.n_ctrl * body.n_sub
    contacts = np.asarray(state.contacts)
    return {
        "physics": "mjx",
        "family": family,
        "batch": batch,
        "chunks_per_row": chunks,
        "chunks_total": batch * chunks,
        **schedule_counts(schedule),
        "rows_fallen": int(np.asarray(state.fallen).sum()),
        "fall_reasons": {str(k): int((reasons == k).sum()) for k in np.unique(reasons)},
        "rows_with_wall_contact": int((contacts > 0).sum()),
        "contact_physics_steps": int(contacts.sum()),
        "chunk_motion": evaluate.chunk_motion(np.stack(poses), schedule, fall_chunk),
        "compile_s": compile_s,
        "chunk_s": elapsed / max(chunks - 1, 1),
        "physics_steps_per_s": batch * physics * (chunks - 1) / elapsed if chunks > 1 else None,
    }


def office_falls_mujoco(
    policy, batch: int, chunks: int, seed: int, family: str, threads: int | None = None
) -> dict:
    """office_falls on MuJoCo C: the same scenes, starts and switch schedule, each row's world
    compiled from its scene's MJCF and stepped by mujoco.mj_step on `threads` host threads,
    the policy in JAX on the host (rtnav.envs.go2.world_mujoco)."""
    from benchmarks.bench_world import batch_inputs
    from rtnav.envs.go2.world_mujoco import MuJoCoWorldWalk

    scenes, starts = batch_inputs(family, batch, 64, seed)
    walk = MuJoCoWorldWalk(scenes, policy, threads=threads)
    schedule = switch_schedule(batch, chunks, seed)
    result = walk.walk(starts, schedule)
    reasons = result.fall_reason
    physics = walk.n_ctrl * walk.n_sub
    return {
        "physics": "mujoco_c",
        "threads": walk.threads,
        "family": family,
        "batch": batch,
        "chunks_per_row": chunks,
        "chunks_total": batch * chunks,
        **schedule_counts(schedule),
        "rows_fallen": int(result.fallen.sum()),
        "fall_reasons": {str(k): int((reasons == k).sum()) for k in np.unique(reasons)},
        "rows_with_wall_contact": int((result.contacts > 0).sum()),
        "contact_physics_steps": int(result.contacts.sum()),
        "chunk_motion": evaluate.chunk_motion(result.poses, schedule, result.fall_chunk),
        "chunk_s": result.seconds / chunks,
        "physics_steps_per_s": batch * physics * chunks / result.seconds,
    }


SIMS = {"mjx": "mjx", "mujoco_c": "mujoco"}  # result key -> evaluate.PHYSICS name


def sim2sim(policy, folder, args, env: dict) -> dict:
    """Tracking at NaVILA's commands and office falls in MJX and in MuJoCo C (see --sim2sim)."""
    tracking, falls = {}, {}
    for sim, physics in SIMS.items():
        t0 = time.perf_counter()
        tr = evaluate.navila_tracking(
            policy, args.track_batch, args.track_seconds, args.track_settle, args.seed, physics
        )
        tracking[sim] = {**tr, "wall_s": time.perf_counter() - t0}
        print(
            f"tracking ({sim}): lin {tr['mean_lin_error_mps']:.3f} m/s, ang "
            f"{tr['mean_ang_error_radps']:.3f} rad/s, falls {tr['falls']}",
            flush=True,
        )
    walk = {"mjx": office_falls, "mujoco_c": office_falls_mujoco}
    for sim, go in walk.items():
        t0 = time.perf_counter()
        f = go(policy, args.fall_batch, args.fall_chunks, args.seed, args.family)
        falls[sim] = {**f, "wall_s": time.perf_counter() - t0}
        print(
            f"office ({sim}): {f['rows_fallen']} fallen rows in {f['chunks_total']} chunks, "
            f"{f['rows_with_wall_contact']} rows touched a wall",
            flush=True,
        )
    pick = {
        "tracking_lin_error_mps": (tracking, "mean_lin_error_mps"),
        "tracking_ang_error_radps": (tracking, "mean_ang_error_radps"),
        "tracking_falls": (tracking, "falls"),
        "office_chunks": (falls, "chunks_total"),
        "office_rows_fallen": (falls, "rows_fallen"),
        "office_rows_with_wall_contact": (falls, "rows_with_wall_contact"),
        "office_contact_physics_steps": (falls, "contact_physics_steps"),
    }
    summary = {name: {sim: src[sim][key] for sim in SIMS} for name, (src, key) in pick.items()}
    return {
        "benchmark": "go2_sim2sim",
        "what": "sim-to-sim gap of the trained Go2 policy: tracking error at NaVILA's commands "
        "(flat floor, no observation noise) and falls / scene contacts over 0.5 s office chunks "
        "under switch_schedule (turn -> stop -> forward), MJX beside MuJoCo C from the same "
        "commands, scenes, starts and schedule",
        "controller": "policy",
        "policy": "the bundled policy (envs/go2/policy)" if args.policy is None else str(folder),
        "policy_step": policy.meta.step,
        "summary": summary,
        "tracking": tracking,
        "falls": falls,
        "load_average_at_end": list(os.getloadavg()),
        "environment": env,
    }


END_FALLEN_CODE = 4  # rtnav.evaluation end reason "fallen" (codes.json in every run directory)


def roundtrip_summary(folder: Path, wall_s: float | None = None) -> dict:
    """Per-row figures of one `rtnav eval` run directory from its episode and step tables:
    Outbound successes, SR_ret|out and AR_ret|out (rtnav.evaluation.table1.table_one), falls
    (legs ending "fallen"), scene contacts (the body's counter at the Return's end: physics
    steps touching a scene box, and those steps times the body's physics step) and decision
    rows; throughput from `wall_s` (the command's
    wall seconds, default wall.json's) and from the batch files' modification times."""
    from rtnav.evaluation.results import read_tables
    from rtnav.evaluation.table1 import table_one

    folder = Path(folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    config = json.loads((folder / "config.json").read_text())
    batches = sorted(int(k) for k in manifest["batches"])
    files = {int(k): v["file"] for k, v in manifest["batches"].items()}
    episodes = read_tables(folder / "episodes", batches, files)
    steps = read_tables(folder / "steps", batches, files)
    codes = json.loads((folder / "codes.json").read_text())["end_reason"]
    if codes.get(str(END_FALLEN_CODE)) != "fallen":
        raise ValueError(f"{folder}: end reason {END_FALLEN_CODE} is not 'fallen' in codes.json")
    names = list(config["configurations"])
    # The body's contact counter counts physics steps; their length differs between bodies.
    dt = config["go2"]["spec"]["timestep"] if config["body"] == "go2" else config["kinematic"]["dt"]
    table = {r["configuration"]: r for r in table_one(episodes, names)}
    rows = {}
    for name in names:
        sel = episodes["configuration"] == name
        rows[name] = {
            "episodes": table[name]["episodes"],
            "outbound_successes": table[name]["outbound"],
            "sr_ret_given_out": table[name]["sr"],
            "ar_ret_given_out": table[name]["ar"],
            "return_successes": table[name]["successes"],
            "return_falls": int((episodes["return_end_reason"][sel] == END_FALLEN_CODE).sum()),
            "episodes_with_contact": int((episodes["contacts"][sel] > 0).sum()),
            "contact_physics_steps": int(episodes["contacts"][sel].sum()),
            "contact_seconds": float(episodes["contacts"][sel].sum() * dt),
            "decisions": int((steps["configuration"] == name).sum()),
        }
    first = episodes["configuration"] == names[0]  # the Outbound is shared by every row
    n_rows = int(len(episodes["configuration"]))
    if wall_s is None and (folder / "wall.json").is_file():
        wall_s = float(json.loads((folder / "wall.json").read_text())["wall_s"])
    out = {
        "run": folder.name,
        "cohort": config.get("cohort"),
        "seed": config.get("seed"),
        "body_settings": (
            {k: config["go2"][k] for k in ("controller", "chunk", "level_sensor")}
            if config["body"] == "go2"
            else {
                k: config["kinematic"][k]
                for k in ("lag", "gain_noise", "lin_noise", "yaw_noise", "dt")
            }
        ),  # fmt: skip
        "physics_dt_s": dt,
        "body": config["body"],
        "family": config["family"],
        "episodes": int(config["episodes"]),
        "batches": len(batches),
        "configurations": names,
        "outbound_successes": int(episodes["outbound_success"][first].sum()),
        "outbound_falls": int((episodes["outbound_end_reason"][first] == END_FALLEN_CODE).sum()),
        "return_falls": int((episodes["return_end_reason"] == END_FALLEN_CODE).sum()),
        "rows": rows,
        "episode_configurations": n_rows,
        "decision_rows": int(len(steps["configuration"])),
        "wall_s": wall_s,
    }
    if wall_s:
        out["episode_configurations_per_min"] = 60.0 * n_rows / wall_s
        out["decision_steps_per_s"] = len(steps["configuration"]) / wall_s
    # Per-batch wall time: config.json is written as the run starts, each batch file as it ends.
    stamps = [(folder / "config.json").stat().st_mtime]
    stamps += [(folder / "episodes" / files[b]).stat().st_mtime for b in batches]
    per_batch = np.diff(stamps)
    out["batch_wall_s_from_file_times"] = [float(x) for x in per_batch]
    if len(batches) > 1:
        later = episodes["batch"] != batches[0]
        later_steps = steps["batch"] != batches[0]
        t = float(per_batch[1:].sum())
        out["steady_state"] = {
            "what": "batches after the first (compiled programs reused), from file times",
            "wall_s": t,
            "episode_configurations_per_min": 60.0 * int(later.sum()) / t,
            "decision_steps_per_s": int(later_steps.sum()) / t,
        }
    return out


def paired_bodies(a: dict, b: dict, folder_a: Path, folder_b: Path) -> dict:
    """Per row: exact McNemar p of Return success between two runs of the same episodes
    (episodes whose Outbound succeeded in both)."""
    from rtnav.evaluation.metrics import mcnemar_exact
    from rtnav.evaluation.results import read_tables

    def table(folder):
        m = json.loads((Path(folder) / "manifest.json").read_text())
        bs_ = sorted(int(k) for k in m["batches"])
        return read_tables(Path(folder) / "episodes", bs_, {int(k): v["file"] for k, v in
                                                             m["batches"].items()})  # fmt: skip

    ta, tb = table(folder_a), table(folder_b)
    out = {}
    for name in a["configurations"]:
        sa, sb = ta["configuration"] == name, tb["configuration"] == name
        ia, ib = np.argsort(ta["episode_id"][sa]), np.argsort(tb["episode_id"][sb])
        if not np.array_equal(ta["episode_id"][sa][ia], tb["episode_id"][sb][ib]):
            raise ValueError(f"{name}: the two runs hold different episodes")
        both = ta["outbound_success"][sa][ia] & tb["outbound_success"][sb][ib]
        ra = ta["return_success"][sa][ia][both].astype(bool)
        rb = tb["return_success"][sb][ib][both].astype(bool)
        test = mcnemar_exact(ra, rb)
        out[name] = {
            "episodes_outbound_in_both": int(both.sum()),
            f"return_successes_{a['body']}": int(ra.sum()),
            f"return_successes_{b['body']}": int(rb.sum()),
            "discordant": [int((ra & ~rb).sum()), int((~ra & rb).sum())],
            "mcnemar_p": float(test.p_value),
        }
    return out


def run_roundtrips(args, out_dir: Path) -> dict[str, dict]:
    """`rtnav eval` for each body of --roundtrip-bodies, timed (the process's wall seconds,
    start-up and compilation included); each run's directory is out_dir/<body>."""
    import subprocess
    import sys

    runs = {}
    for body in args.roundtrip_bodies.split(","):
        folder = out_dir / body
        cmd = [
            sys.executable, "-m", "rtnav.cli.main", "eval", "--body", body,
            "--episodes", str(args.roundtrip_episodes),
            "--batch-episodes", str(args.roundtrip_batch), "--seed", str(args.seed),
            "--family", args.family, "--out", str(folder),
        ]  # fmt: skip
        if args.roundtrip_cohort:
            cmd += ["--cohort", args.roundtrip_cohort]
        print(" ".join(cmd[2:]), flush=True)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True)
        wall = time.perf_counter() - t0
        (folder / "wall.json").write_text(json.dumps({"body": body, "wall_s": wall}) + "\n")
        runs[body] = {"folder": folder, "command": "rtnav " + " ".join(cmd[3:]), "wall_s": wall}
    return runs


def roundtrip(args, env: dict) -> dict:
    """The --roundtrip section: summaries of the given (or freshly run) go2 and kinematic runs
    of the same episodes, side by side."""
    if args.roundtrip_runs:
        runs = {}
        for item in args.roundtrip_runs.split(","):
            body, _, folder = item.partition("=")
            runs[body] = {"folder": Path(folder), "command": None, "wall_s": None}
    else:
        runs = run_roundtrips(args, Path(args.roundtrip_dir))
    bodies = {}
    for body, run in runs.items():
        bodies[body] = roundtrip_summary(run["folder"], run["wall_s"])
        template = args.roundtrip_command
        bodies[body]["command"] = run["command"] or (
            template.format(body=body) if template else None
        )
        if "steady_state" in bodies[body] and bodies[body]["batches"] < 2:
            del bodies[body]["steady_state"]
    section = {
        "device": args.roundtrip_device or env["device_kind"],
        "bodies": bodies,
    }
    if {"go2", "kinematic"} <= set(bodies):
        section["go2_vs_kinematic"] = paired_bodies(
            bodies["go2"], bodies["kinematic"], runs["go2"]["folder"], runs["kinematic"]["folder"]
        )
    for extra in args.roundtrip_steady or []:
        body, _, folder = extra.partition("=")
        section.setdefault("larger_runs", {})[body] = {
            **roundtrip_summary(Path(folder)),
            "command": args.roundtrip_steady_command,
        }
    return section


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", default="256,1024,4096,8192", help="physics batch sizes")
    ap.add_argument("--physics-steps", type=int, default=100, help="steps per jitted call")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per batch size")
    ap.add_argument("--c-steps", type=int, default=100, help="MuJoCo C steps per row")
    ap.add_argument("--no-c", action="store_true", help="skip MuJoCo C")
    ap.add_argument("--policy", default=None, help="policy folder (default: the bundled one)")
    ap.add_argument("--controller", default="policy", choices=("policy", "gait"), help="the walker")
    ap.add_argument("--track-batch", type=int, default=16, help="rows per NaVILA command")
    ap.add_argument("--track-seconds", type=float, default=4.0)
    ap.add_argument("--track-settle", type=float, default=1.0)
    ap.add_argument("--fall-batch", type=int, default=64, help="office rows")
    ap.add_argument("--fall-chunks", type=int, default=16, help="0.5 s chunks per row")
    ap.add_argument("--family", default="office")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--roundtrip",
        default=None,
        metavar="SECTION",
        help="summarise go2 vs kinematic round trips into --out under this section name (e.g. "
        "h100, cpu): the runs of --roundtrip-runs, else fresh `rtnav eval` runs (timed)",
    )
    ap.add_argument("--roundtrip-runs", default=None, help="body=DIR,... existing run directories")
    ap.add_argument(
        "--roundtrip-steady",
        action="append",
        help="body=DIR: a larger run of several batches (its steady-state throughput)",
    )
    ap.add_argument("--roundtrip-device", default=None, help="device name of --roundtrip-runs")
    ap.add_argument(
        "--roundtrip-steady-command", default=None, help="the command of --roundtrip-steady"
    )
    ap.add_argument(
        "--roundtrip-command",
        default=None,
        help="the command that made --roundtrip-runs, with {body} (recorded as given)",
    )
    ap.add_argument("--roundtrip-bodies", default="go2,kinematic")
    ap.add_argument("--roundtrip-episodes", type=int, default=8)
    ap.add_argument("--roundtrip-batch", type=int, default=8, help="episodes per batch")
    ap.add_argument(
        "--roundtrip-cohort", default=None, help="rtnav eval --cohort of fresh runs (default: its)"
    )
    ap.add_argument("--roundtrip-dir", default="runs/go2_roundtrip", help="fresh runs go here")
    ap.add_argument(
        "--sim2sim",
        action="store_true",
        help="tracking and office falls in MJX and in MuJoCo C side by side (learned policy; "
        "no physics-rate section); default --out benchmarks/results/go2_sim2sim_<backend>.json",
    )
    ap.add_argument(
        "--out", default=None, help="JSON (default benchmarks/results/go2_<backend>.json)"
    )
    args = ap.parse_args()
    enable_compilation_cache()
    env = environment()
    if args.roundtrip:
        out = args.out or "benchmarks/results/go2_roundtrip.json"
        record = json.loads(Path(out).read_text()) if Path(out).is_file() else {}
        record.update(
            {
                "benchmark": "go2_roundtrip",
                "what": "the paper's rows with the Go2 body (MJX, trained locomotion policy) "
                "beside the kinematic stand-in on the same episodes; the VLA policy is the "
                "behavioural surrogate (a stand-in, not a VLM) in every row",
            }
        )
        where = env if not args.roundtrip_runs else {"summarised_on": env}
        record.setdefault("sections", {})[args.roundtrip] = {
            **roundtrip(args, env),
            "environment": where,
        }
        write_result(out, record)
        print(f"wrote {out} [{args.roundtrip}]")
        return
    if args.sim2sim:
        if args.controller != "policy":
            raise SystemExit("--sim2sim measures the learned policy (drop --controller gait)")
        folder = args.policy or policy_io.bundled_policy_dir()
        try:
            policy = policy_io.load_policy(folder)
        except (FileNotFoundError, ValueError) as err:
            raise SystemExit(f"{err} (train one with `rtnav locomotion train`)") from err
        out = args.out or f"benchmarks/results/go2_sim2sim_{env['backend']}.json"
        write_result(out, sim2sim(policy, folder, args, env))
        print(f"wrote {out}")
        return
    mj_model = mujoco.MjModel.from_xml_string(training_mjcf(Go2Spec()))

    physics = []
    for b in parse_ints(args.batch):
        row = {"mjx": mjx_rate(mj_model, b, args.physics_steps, args.repeats)}
        if not args.no_c:
            row["mujoco_c"] = mujoco_c_rate(mj_model, b, args.c_steps)
        physics.append(row)
        c = row.get("mujoco_c", {}).get("physics_steps_per_s")
        print(
            f"B={b:6d}  MJX {row['mjx']['physics_steps_per_s']:12,.0f} steps/s"
            + (f"  MuJoCo C {c:12,.0f} steps/s" if c else "")
            + f"  (compile {row['mjx']['compile_s']:.1f} s)",
            flush=True,
        )

    folder = args.policy or policy_io.bundled_policy_dir()
    tracking = falls = None
    policy = None
    controller = args.controller
    if controller == "gait":
        policy = gait.GaitConfig()
    else:
        try:
            policy = policy_io.load_policy(folder)
        except FileNotFoundError:
            note = f"no policy at {folder}: train one (rtnav locomotion train) to measure"
            tracking = falls = {"skipped": note}
            print(note)
    if policy is not None:
        tracking = evaluate.navila_tracking(
            policy, args.track_batch, args.track_seconds, args.track_settle, args.seed
        )
        print(
            f"tracking: lin {tracking['mean_lin_error_mps']:.3f} m/s, ang "
            f"{tracking['mean_ang_error_radps']:.3f} rad/s, falls {tracking['falls']}"
        )
        falls = office_falls(policy, args.fall_batch, args.fall_chunks, args.seed, args.family)
        print(f"office: {falls['rows_fallen']} fallen rows in {falls['chunks_total']} chunks")

    out = args.out or f"benchmarks/results/go2_{env['backend']}.json"
    write_result(
        out,
        {
            "benchmark": "go2",
            "what": "MJX vs MuJoCo C physics steps/s on the Go2 training model; tracking error "
            "at NaVILA's commands (flat floor, no noise); falls over 0.5 s chunks in scenes",
            "controller": controller,
            "gait_config": dataclasses.asdict(policy) if controller == "gait" else None,
            "policy": str(folder) if controller == "policy" and policy is not None else None,
            "policy_step": policy.meta.step if controller == "policy" and policy else None,
            "load_average_at_end": list(os.getloadavg()),
            "physics": physics,
            "tracking": tracking,
            "falls": falls,
            "environment": env,
        },
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
