"""Helpers of the remote-policy tests: observations, NaVILA servers in their own processes."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rtnav.policies.policy import Observation


def observation(b: int, leg_step: int = 0, phase: int = 0, yaw=None) -> Observation:
    """A host Observation of b rows on a straight 5 m path along +x (numpy leaves)."""
    z = np.zeros((b,), np.float32)
    path = np.stack([np.linspace(0, 5, 6), np.zeros(6)], -1).astype(np.float32)
    path = np.repeat(path[None], b, 0)
    pose = np.zeros((b, 3), np.float32)
    pose[:, 2] = np.linspace(-1.0, 1.0, b) if yaw is None else yaw
    return Observation(
        phase=np.full((b,), phase, np.int32),
        leg_step=np.full((b,), leg_step, np.int32),
        instruction_id=np.zeros((b,), np.int32),
        path=path,
        path_mask=np.ones((b, 6), bool),
        goal=path[:, -1].copy(),
        pose=pose,
        hint_shown=np.zeros((b,), bool),
        hint_direction=np.zeros((b,), np.int32),
        hint_bearing=z,
        hint_distance=z,
        hint_remaining=z,
    )


class ServerProcess:
    """`python -m rtnav.policies.remote.navila_server` in a child process (echo responder)."""

    def __init__(self, port: int = 0, latency: float = 0.0, log: Path | None = None):
        cmd = [sys.executable, "-m", "rtnav.policies.remote.navila_server", "--port", str(port)]
        cmd += ["--latency", str(latency)]
        if log is not None:
            cmd += ["--log", str(log)]
        self.log = log
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
        )
        line = self.proc.stdout.readline()  # "listening on host:port"
        if not line.startswith("listening on "):
            self.proc.kill()
            raise RuntimeError(f"server did not start: {line!r}")
        self.endpoint = line.split()[-1]
        self.port = int(self.endpoint.rsplit(":", 1)[1])

    def lines(self, event: str) -> list[str]:
        if self.log is None or not self.log.exists():
            return []
        rows = [ln.split("\t", 1) for ln in self.log.read_text().splitlines()]
        return [q for e, q in rows if e == event]

    def wait_started(self, n: int = 1, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while len(self.lines("start")) < n:
            if time.monotonic() > deadline:
                raise TimeoutError("server started no request")
            time.sleep(0.005)

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(timeout=10)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.kill()
