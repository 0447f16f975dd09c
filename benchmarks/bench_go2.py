"""Go2 benchmark: physics steps/s (MJX vs MuJoCo C on the same model), velocity tracking at
NaVILA's commands, falls over 0.5 s chunks in office scenes. Writes JSON with device and
versions.

    python -m benchmarks.bench_go2 --batch 256,1024,4096,8192             # a GPU
    python -m benchmarks.bench_go2 --batch 1,4 --physics-steps 20 --track-batch 1 \\
        --track-seconds 1 --fall-batch 2 --fall-chunks 2                   # CPU smoke run

Physics: the training model (Go2 on a floor, home-pose targets, feet in contact), B rows of
`--physics-steps` steps per jitted call; MuJoCo C runs the same model and batch through
mujoco.rollout on every host core. Tracking and falls run the walker `--controller` picks:
"policy" (the default: the bundled learned policy or --policy; without one those sections say
so and hold no figures) or "gait" (the hand-built trot controller, rtnav.envs.go2.gait, only
when named). The JSON says which ran.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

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
    t0 = time.perf_counter()
    state = step(world, state, jnp.asarray(schedule[0]), jax.random.PRNGKey(0))
    jax.block_until_ready(state.data.qpos)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for t in range(1, chunks):
        state = step(world, state, jnp.asarray(schedule[t]), jax.random.PRNGKey(t))
    jax.block_until_ready(state.data.qpos)
    elapsed = time.perf_counter() - t0
    reasons = np.asarray(state.fall_reason)
    physics = body.n_ctrl * body.n_sub
    return {
        "physics": "mjx",
        "family": family,
        "batch": batch,
        "chunks_per_row": chunks,
        "chunks_total": batch * chunks,
        **schedule_counts(schedule),
        "rows_fallen": int(np.asarray(state.fallen).sum()),
        "fall_reasons": {str(k): int((reasons == k).sum()) for k in np.unique(reasons)},
        "rows_with_wall_contact": int((np.asarray(state.contacts) > 0).sum()),
        "compile_s": compile_s,
        "chunk_s": elapsed / max(chunks - 1, 1),
        "physics_steps_per_s": batch * physics * (chunks - 1) / elapsed if chunks > 1 else None,
    }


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
        "--out", default=None, help="JSON (default benchmarks/results/go2_<backend>.json)"
    )
    args = ap.parse_args()
    enable_compilation_cache()
    env = environment()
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
