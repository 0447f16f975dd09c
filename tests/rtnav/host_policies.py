"""Host policies of the runner tests: the oracle expert behind act_host, with injectable
infrastructure failures, and a frame provider that records what the runner asks of it."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.policies.actions import STOP
from rtnav.policies.oracle_expert import OracleExpert, OracleState
from rtnav.policies.remote.reasons import RemoteReason


class Decision(NamedTuple):
    kind: np.ndarray
    chunks: np.ndarray
    reason: np.ndarray
    infra_failed: np.ndarray


class HostOracle:
    """The oracle expert as a host policy (jittable False): act_host runs the oracle's jitted
    act on the gathered numpy sub-batch; each row's progress is kept here, reset at a leg's
    first decision (leg_step 0), as the runner resets the jittable oracle's state.

    faults: (instruction text, row id, leg_step) triples whose call reports infra_failed (with
    reason REMOTE_TIMEOUT, as a remote policy's timed-out call).
    calls: one dict per act_host call (rows, phase, leg_step, instructions, hints, shown).
    """

    name = "host_oracle"
    jittable = False

    def __init__(self, needs_rgb: bool = False):
        self.needs_rgb = needs_rgb
        self._oracle = OracleExpert()
        self._act = jax.jit(self._oracle.act)
        self.progress: dict[int, np.float32] = {}
        self.faults: set[tuple[str, int, int]] = set()
        self.calls: list[dict] = []
        self.images: list = []

    def init(self, batch: int, key: jax.Array):
        del batch, key
        return None  # the state lives here, by row id

    def reset(self, state, rows: jax.Array, key: jax.Array):
        del rows, key
        return state

    def act_host(self, obs, instructions, hints, images, row_ids, key=None) -> Decision:
        rows = np.asarray(row_ids)
        step = np.asarray(obs.leg_step)
        self.calls.append(
            {
                "rows": rows.copy(),
                "phase": np.asarray(obs.phase).copy(),
                "leg_step": step.copy(),
                "instruction_id": np.asarray(obs.instruction_id).copy(),
                "instructions": list(instructions),
                "hints": list(hints),
                "shown": np.asarray(obs.hint_shown).copy(),
            }
        )
        self.images.append(images)
        progress = np.array(
            [0.0 if s == 0 else self.progress[int(r)] for r, s in zip(rows, step, strict=True)],
            np.float32,
        )
        state, action = self._act(OracleState(progress=jnp.asarray(progress)), obs, key)
        infra = np.array(
            [
                (text, int(r), int(s)) in self.faults
                for text, r, s in zip(instructions, rows, step, strict=True)
            ],
            bool,
        )
        new_progress = np.asarray(state.progress)
        for i, r in enumerate(rows):
            if not infra[i]:
                self.progress[int(r)] = new_progress[i]
        kind = np.where(infra, STOP, np.asarray(action.kind)).astype(np.int32)
        chunks = np.where(infra, 0, np.asarray(action.chunks)).astype(np.int32)
        reason = np.where(infra, int(RemoteReason.TIMEOUT), 0).astype(np.int32)
        return Decision(kind, chunks, reason, infra)


class RecordingFrames:
    """A frame provider that records every call and returns one tag per row."""

    def __init__(self):
        self.legs: list[tuple[np.ndarray, int]] = []
        self.calls: list[dict] = []
        self.captures: list[dict] = []

    def start_leg(self, scene_ids, scenes, leg):
        assert set(np.asarray(scene_ids).tolist()) <= set(scenes)
        self.legs.append((np.asarray(scene_ids).copy(), leg))

    def capture(self, rows, pose, t_seconds):
        leg = len(self.legs) - 1
        self.captures.append({"rows": np.asarray(rows).copy(), "t": t_seconds, "leg": leg})

    def __call__(self, rows, pose, t_seconds, phase_changed_rows):
        self.calls.append(
            {
                "rows": np.asarray(rows).copy(),
                "pose": np.asarray(pose).copy(),
                "t": t_seconds,
                "changed": np.asarray(phase_changed_rows).copy(),
                "leg": len(self.legs) - 1,  # index into self.legs (both legs start at t = 0)
            }
        )
        return [("frame", int(r), t_seconds) for r in rows]
