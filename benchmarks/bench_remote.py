"""Remote-policy decisions per second vs number of model servers, at a fixed model latency.

Each server answers one request at a time after sleeping `--latency` seconds (a model's think
time); RemotePolicy sends batches of `--batch` rows to a pool of N servers. The ideal rate is
N / latency decisions per second; what is lost beyond it is the client's cost (JPEG encoding
of the frames, framing, dispatch) and the servers' (decoding the request).

  navila:   NaVILA-Bench framing, each server its own process
            (`python -m rtnav.policies.remote.navila_server --reply echo`);
            with --frames F each row sends F synthetic SIZE x SIZE frames (NaVILA: 8 x 512).
  vla-eval: vla-evaluation-harness protocol, each server a vla-eval PredictModelServer
            (predict() one at a time, sleeping the latency) in a thread of this process.

    python -m benchmarks.bench_remote --servers 1,2,4,8 --latency 0.3 --batch 32
"""

from __future__ import annotations

import argparse
import logging
import subprocess
import sys
import time
from importlib import metadata

import numpy as np

from benchmarks.common import environment, parse_ints, write_result
from rtnav.policies.policy import Observation
from rtnav.policies.remote.pool import PoolConfig
from rtnav.policies.remote.remote_policy import RemoteConfig, RemotePolicy


def observation(b: int, leg_step: int) -> Observation:
    z = np.zeros((b,), np.float32)
    zi = np.zeros((b,), np.int32)
    return Observation(
        phase=zi,
        leg_step=np.full((b,), leg_step, np.int32),
        instruction_id=zi,
        path=np.zeros((b, 2, 2), np.float32),
        path_mask=np.ones((b, 2), bool),
        goal=np.zeros((b, 2), np.float32),
        pose=np.zeros((b, 3), np.float32),
        hint_shown=np.zeros((b,), bool),
        hint_direction=zi,
        hint_bearing=z,
        hint_distance=z,
        hint_remaining=z,
    )


def frames(b: int, n: int, size: int, seed: int) -> np.ndarray | None:
    """Synthetic camera-like frames [b, size, n, size, 3]: smooth shading plus sensor noise
    (pure noise would make JPEGs several times larger than real images)."""
    if n == 0:
        return None
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:size, 0:size] / size
    out = np.empty((b, size, n, size, 3), np.uint8)
    for i in range(b):
        for f in range(n):
            phase = rng.uniform(0, 2 * np.pi, 3)
            base = 128 + 90 * np.sin(4 * x[..., None] + 3 * y[..., None] + phase)
            out[i, :, f] = np.clip(base + rng.normal(0, 6, base.shape), 0, 255).astype(np.uint8)
    return out


class NavilaProcesses:
    def __init__(self, n: int, latency: float):
        cmd = [sys.executable, "-m", "rtnav.policies.remote.navila_server", "--port", "0"]
        cmd += ["--latency", str(latency)]
        self.procs, self.endpoints = [], []
        for _ in range(n):
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
            self.procs.append(p)
            self.endpoints.append(p.stdout.readline().split()[-1])

    def close(self):
        for p in self.procs:
            p.kill()
            p.wait()


class VlaEvalThreads:
    def __init__(self, n: int, latency: float):
        from vla_eval.model_servers.predict import PredictModelServer

        from rtnav.policies.remote.serve import BackgroundServer

        # Several vla-eval servers share one process here: its backpressure monitor counts
        # their requests together and warns about what is each server's own queue.
        logging.getLogger("vla_eval").setLevel(logging.ERROR)

        class Sleeper(PredictModelServer):
            def predict(self, obs, ctx):
                time.sleep(latency)
                return {"text": obs["instruction"]}

        self.servers = [BackgroundServer(Sleeper()) for _ in range(n)]
        self.endpoints = [s.start() for s in self.servers]

    def close(self):
        for s in self.servers:
            s.stop()


def measure(protocol: str, n: int, args) -> dict:
    servers = (NavilaProcesses if protocol == "navila" else VlaEvalThreads)(n, args.latency)
    b = args.batch
    texts = ["move forward 50 cm"] * b
    imgs = frames(b, args.frames, args.size, args.seed) if protocol == "navila" else None
    cfg = RemoteConfig(
        servers=tuple(servers.endpoints),
        protocol=protocol,
        pool=PoolConfig(request_timeout_s=30.0 + 10 * args.latency),
    )
    try:
        with RemotePolicy(cfg) as pol:
            m = min(n, b)  # one request per server opens every connection path
            warm_imgs = None if imgs is None else imgs[:m]
            warm = pol.decide(observation(m, 0), texts[:m], None, warm_imgs)
            assert not warm.infra_failed.any(), warm.detail
            t0 = time.perf_counter()
            for r in range(args.rounds):
                d = pol.decide(observation(b, r + 1), texts, None, imgs)
                assert not d.infra_failed.any() and (d.kind == 0).all(), d.detail
            elapsed = time.perf_counter() - t0
            per_server = [h["answered"] for h in pol.health()]
    finally:
        servers.close()
    rate = args.rounds * b / elapsed
    ideal = min(n, b) / args.latency
    return {
        "protocol": protocol,
        "servers": n,
        "frames_per_row": args.frames if protocol == "navila" else 0,
        "frame_size": args.size,
        "batch": b,
        "rounds": args.rounds,
        "seconds": elapsed,
        "decisions_per_s": rate,
        "ideal_decisions_per_s": ideal,
        "efficiency": rate / ideal,
        "answered_per_server": per_server,
    }


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--servers", default="1,2,4,8")
    p.add_argument("--latency", type=float, default=0.3, help="model seconds per request")
    p.add_argument("--batch", type=int, default=32, help="rows per decision batch")
    p.add_argument("--rounds", type=int, default=2, help="timed batches per configuration")
    p.add_argument("--frames", default="0,8", help="frames per row (navila), comma-separated")
    p.add_argument("--size", type=int, default=512, help="frame side, pixels")
    p.add_argument("--protocols", default="navila,vla-eval")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="benchmarks/results/remote_cpu.json")
    args = p.parse_args()
    counts = parse_ints(args.servers)
    frame_counts = [int(v) for v in args.frames.split(",")]
    if min(frame_counts) < 0:
        raise SystemExit(f"--frames must be >= 0, got {args.frames!r}")
    results = []
    for protocol in args.protocols.split(","):
        for n_frames in frame_counts if protocol == "navila" else [0]:
            args.frames = n_frames
            for n in counts:
                row = measure(protocol, n, args)
                results.append(row)
                print(
                    f"{protocol:8s} frames {row['frames_per_row']} servers {n}: "
                    f"{row['decisions_per_s']:.2f} decisions/s "
                    f"(ideal {row['ideal_decisions_per_s']:.2f}, {row['efficiency']:.0%})",
                    flush=True,
                )
    write_result(
        args.out,
        {
            "benchmark": "remote",
            "what": "RemotePolicy decisions/s vs servers; each server sleeps the model latency "
            "per request and answers one request at a time",
            "latency_s": args.latency,
            "environment": environment(),
            "remote_versions": {
                n: _version(n) for n in ("vla-eval", "websockets", "msgpack", "pillow")
            },
            "results": results,
        },
    )


if __name__ == "__main__":
    main()
