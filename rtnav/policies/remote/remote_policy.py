"""RemotePolicy: a host-side Policy whose decisions come from a pool of external VLA servers.

For the runner (host loop), one call per decision on the sub-batch of rows that need one:

    policy = RemotePolicy(RemoteConfig(servers=("127.0.0.1:54321", "127.0.0.1:54322")))
    kind, chunks, reason, infra_failed = policy.act_host(
        obs_numpy,      # Observation of the sub-batch, numpy leaves, leading axis b
        instructions,   # list of b str: the current leg's instruction text of each row
        hints,          # list of b (str or None): the formatted route hint shown this step
        images,         # None, uint8 [b, H, F, W, 3], or a list of b per-row frame entries
        row_ids=rows,   # [b] int: each row's index in the run's batch (stable across calls)
        key=keys,       # optional per-row PRNG keys of the decision (sent only to serve-policy)
    )

Returns four [b] numpy arrays: kind int32 and chunks int32 (NaVILA vocabulary of
rtnav.policies.actions), reason int32 (the parser's codes 10-13 of rtnav.reason_codes, or the
remote codes 8xx of rtnav.policies.remote.reasons) and infra_failed bool. Where infra_failed
is True no server produced an action: the row's (STOP, 0) is a placeholder that must not be
executed; the runner ends that row as an infrastructure failure (its own outcome, never a
navigation failure) so --resume reruns it. Unusable replies from a live server (unparseable
text, malformed or oversized messages) are not infrastructure failures: they get NaVILA's
fallback, forward 25 cm, with a reason code saying why.

`images` frames are oldest first with the current frame last; rows with fewer than
`prompt.n_frames` frames get black frames in front (as NaVILA-Bench pads), rows without
frames send an empty image list. A new leg of a row is the decision with `leg_step == 0`
(sessionful servers get EPISODE_START then). The call blocks until every row has an outcome;
the pool serves the rows concurrently (see rtnav.policies.remote.pool for timeouts, retries
and how dead servers are taken out and tried again). `decide()` returns the same with the
raw text, attempts and answering server per row, for logs.

Protocols: "navila" (NaVILA-Bench's framing, rtnav.policies.remote.navila_client; endpoints
"host:port") and "vla-eval" (vla-evaluation-harness's WebSocket protocol,
rtnav.policies.remote.vla_eval_protocol; endpoints "ws://host:port"; needs `rtnav[remote]`).

In the Policy protocol it is a host policy (jittable=False): `act(state, obs, key, *,
instructions, hints, images)` does the same on jax arrays, with the row ids carried in its
state (so gathering the state's rows for a sub-batch carries them along), and returns a
RemoteAction (kind, chunks, reason, infra_failed).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from rtnav.envs import row_keys
from rtnav.policies.actions import STOP
from rtnav.policies.policy import PHASE_NAMES, Observation
from rtnav.policies.remote.images import pad_history, row_frames
from rtnav.policies.remote.navila_client import (
    DEFAULT_MAX_REPLY_BYTES,
    NavilaRequest,
    NavilaTransport,
    parse_endpoint,
)
from rtnav.policies.remote.pool import Job, PoolConfig, ServerPool
from rtnav.policies.remote.prompt import PromptConfig
from rtnav.policies.remote.reply import reply_action

PROTOCOLS = ("navila", "vla-eval")


@dataclass(frozen=True)
class RemoteConfig:
    """servers: endpoints ("host:port" for navila, "ws://host:port" for vla-eval).
    query: what NaVILA's `query` field carries: "task" (instruction + hint; NaVILA's server
        wraps its own prompt around it) or "prompt" (the whole PromptConfig prompt).
    pad_history: front-pad short frame histories to prompt.n_frames with black frames.
    jpeg_quality: NaVILA JPEG quality (Pillow's default 75, as NaVILA-Bench's client);
        vla-eval images use that package's JPEG codec (quality 95).
    max_reply_bytes: bound on a NaVILA reply body; max_message_bytes: on a vla-eval message.
    pool: timeouts and retries; pool.concurrency None means the protocol's requests in flight
        per server (navila 1: NaVILA-Bench's server is sequential; vla-eval 32).
    """

    servers: tuple[str, ...]
    protocol: str = "navila"
    prompt: PromptConfig = field(default_factory=PromptConfig)
    pool: PoolConfig = field(default_factory=PoolConfig)
    query: str = "task"
    pad_history: bool = True
    jpeg_quality: int = 75
    max_reply_bytes: int = DEFAULT_MAX_REPLY_BYTES
    max_message_bytes: int = 1 << 20
    needs_rgb: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.servers, str):
            raise ValueError("RemoteConfig.servers must be a sequence of endpoints, not one str")
        object.__setattr__(self, "servers", tuple(self.servers))
        if not self.servers:
            raise ValueError("RemoteConfig.servers is empty")
        if self.protocol not in PROTOCOLS:
            raise ValueError(
                f"RemoteConfig.protocol must be one of {PROTOCOLS}, got {self.protocol!r}"
            )
        if self.query not in ("task", "prompt"):
            raise ValueError(f"RemoteConfig.query must be 'task' or 'prompt', got {self.query!r}")
        for endpoint in self.servers:
            if self.protocol == "navila":
                parse_endpoint(endpoint)
            elif not endpoint.startswith(("ws://", "wss://")):
                raise ValueError(f"vla-eval server endpoint must be a ws:// URL, got {endpoint!r}")


@struct.dataclass
class RemoteState:
    """row_id: [B] int32, each row's identity for server sessions (init: 0..B-1)."""

    row_id: jax.Array


@struct.dataclass
class RemoteAction:
    """An Action (kind, chunks: [B] int32) plus reason: [B] int32 and infra_failed: [B] bool."""

    kind: jax.Array
    chunks: jax.Array
    reason: jax.Array
    infra_failed: jax.Array


class HostDecision(NamedTuple):
    """Per row of a sub-batch, numpy [b]: kind, chunks (int32), reason (int32), infra_failed."""

    kind: np.ndarray
    chunks: np.ndarray
    reason: np.ndarray
    infra_failed: np.ndarray


class RemoteDecisions(NamedTuple):
    """HostDecision's arrays plus, per row: text (the model's output, None if none), attempts
    (requests sent), server (index of the answering server, -1 if none), detail (why)."""

    kind: np.ndarray
    chunks: np.ndarray
    reason: np.ndarray
    infra_failed: np.ndarray
    text: list
    attempts: np.ndarray
    server: np.ndarray
    detail: list


def _key_data(key, rows: np.ndarray) -> np.ndarray | None:
    """uint32 [B, 2] data of each row's PRNG key, or None. key: per-row keys ([B, 2] raw or [B]
    typed), or one key, folded with each row's id (so rows never share a key)."""
    if key is None:
        return None
    if jnp.issubdtype(jnp.asarray(key).dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    data = np.asarray(key)
    if data.dtype != np.uint32 or data.shape not in ((2,), (len(rows), 2)):
        raise ValueError(
            f"key must be one PRNG key (uint32 [2]) or one per row (uint32 [{len(rows)}, 2]), "
            f"got {data.dtype} {data.shape}"
        )
    if data.shape == (2,):
        data = np.asarray(row_keys.fold_rows(jnp.broadcast_to(data, (len(rows), 2)), rows))
    return data


def _transport(config: RemoteConfig):
    if config.protocol == "navila":
        return NavilaTransport(config.jpeg_quality, config.max_reply_bytes)
    from rtnav.policies.remote.vla_eval_protocol import VlaEvalTransport

    return VlaEvalTransport(config.max_message_bytes)


def describe(config: RemoteConfig) -> str:
    """One line naming the external policy of a config (without connecting)."""
    n = len(config.servers)
    return (
        f"external VLA policy behind {n} server{'s' if n != 1 else ''} ({config.protocol} "
        f"protocol: {', '.join(config.servers)})"
    )


class RemotePolicy:
    """Host policy served by external VLA servers (see the module docstring)."""

    jittable = False
    fitted = None  # rtnav fits nothing of an external policy

    def __init__(self, config: RemoteConfig):
        self.config = config
        self.name = f"remote-{config.protocol}"
        self.description = describe(config)
        self.needs_rgb = config.needs_rgb
        self.pool = ServerPool(config.servers, _transport(config), config.pool)
        self._legs: dict[int, int] = {}

    # ------------------------------------------------------------------ Policy protocol

    def init(self, batch: int, key: jax.Array) -> RemoteState:
        del key  # the servers own their randomness
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        return RemoteState(row_id=jnp.arange(batch, dtype=jnp.int32))

    def reset(self, state: RemoteState, rows: jax.Array, key: jax.Array) -> RemoteState:
        del rows, key  # a new leg shows as leg_step == 0 at its first decision
        return state

    def act(
        self,
        state: RemoteState,
        obs: Observation,
        key: jax.Array,
        *,
        instructions: Sequence[str],
        hints: Sequence[str | None] | None = None,
        images=None,
    ) -> tuple[RemoteState, RemoteAction]:
        """One decision for every row of obs (host call; blocks on the servers)."""
        host = jax.device_get(obs)
        rows = np.asarray(state.row_id)
        d = self.act_host(host, instructions, hints, images, row_ids=rows, key=key)
        action = RemoteAction(
            kind=jnp.asarray(d.kind),
            chunks=jnp.asarray(d.chunks),
            reason=jnp.asarray(d.reason),
            infra_failed=jnp.asarray(d.infra_failed),
        )
        return state, action

    # ------------------------------------------------------------------ host calls

    def act_host(
        self,
        obs: Observation,
        instructions: Sequence[str],
        hints: Sequence[str | None] | None = None,
        images=None,
        row_ids: Sequence[int] | np.ndarray | None = None,
        key: jax.Array | np.ndarray | None = None,
    ) -> HostDecision:
        """(kind, chunks, reason, infra_failed), each [b], for a sub-batch (module docstring)."""
        return HostDecision(*self.decide(obs, instructions, hints, images, row_ids, key)[:4])

    def decide(
        self,
        obs: Observation,
        instructions: Sequence[str],
        hints: Sequence[str | None] | None = None,
        images=None,
        row_ids: Sequence[int] | np.ndarray | None = None,
        key: jax.Array | np.ndarray | None = None,
    ) -> RemoteDecisions:
        """act_host with per-row text, attempts, answering server and detail. `key` (the
        runner's per-row decision keys, or one key folded with each row id) goes only to
        servers serving rtnav policies (serve-policy), each row its own."""
        if isinstance(instructions, str) or not isinstance(instructions, Sequence):
            raise ValueError("instructions must be a list of str, one per row")
        b = len(instructions)
        if b == 0:
            e = np.zeros((0,), np.int32)
            return RemoteDecisions(e, e, e, e.astype(bool), [], e, e, [])
        leg_step = np.asarray(obs.leg_step).reshape(-1)
        phase = np.asarray(obs.phase).reshape(-1)
        if leg_step.shape[0] != b or phase.shape[0] != b:
            raise ValueError(f"obs has {leg_step.shape[0]} rows, instructions {b}")
        if hints is None:
            hints = [None] * b
        if isinstance(hints, str) or len(hints) != b:
            raise ValueError(f"hints must be a list of {b} (str or None)")
        rows = np.arange(b) if row_ids is None else np.asarray(row_ids).reshape(-1)
        if rows.shape[0] != b or len(set(rows.tolist())) != b:
            raise ValueError(f"row_ids must be {b} distinct ints")
        key_data = _key_data(key, rows)
        frames = row_frames(images, b)
        if self.config.pad_history:
            frames = [pad_history(f, self.config.prompt.n_frames) for f in frames]
        for r, step in zip(rows.tolist(), leg_step.tolist(), strict=True):
            if step == 0:
                self._legs[r] = self._legs.get(r, 0) + 1
        jobs = []
        for i in range(b):
            r = int(rows[i])
            k = None if key_data is None else key_data[i]
            request = self._request(obs, i, r, instructions[i], hints[i], frames[i], k)
            jobs.append(Job(r, request))
        results = self.pool.run(jobs)

        kind = np.zeros((b,), np.int32)
        chunks = np.zeros((b,), np.int32)
        reason = np.zeros((b,), np.int32)
        infra = np.zeros((b,), bool)
        texts, details = [], []
        for i, res in enumerate(results):
            if res.failed:
                kind[i], chunks[i], reason[i], infra[i] = STOP, 0, int(res.fault), True
                texts.append(None)
                details.append(res.detail)
            else:
                kind[i], chunks[i], reason[i] = reply_action(res.reply)
                texts.append(res.reply.text)
                details.append(res.reply.detail)
        attempts = np.array([r.attempts for r in results], np.int32)
        server = np.array([r.server for r in results], np.int32)
        return RemoteDecisions(kind, chunks, reason, infra, texts, attempts, server, details)

    def _request(self, obs: Observation, i: int, row_id: int, instruction, hint, frames, key):
        """The transport's request of sub-batch row i."""
        prompt = self.config.prompt
        task = prompt.task(instruction, hint)
        if self.config.protocol == "navila":
            query = task if self.config.query == "task" else prompt.prompt(instruction, hint)
            return NavilaRequest(frames, query)
        from rtnav.policies.remote.vla_eval_protocol import (
            KEY_FIELD,
            OBSERVATION_PARAM,
            VlaEvalRequest,
        )

        phase = PHASE_NAMES[int(np.asarray(obs.phase).reshape(-1)[i])]
        fields = {
            "task_description": task,
            "prompt": prompt.prompt(instruction, hint),
            "instruction": instruction,
            "hint": hint,
            "phase": phase,
            "leg_step": int(np.asarray(obs.leg_step).reshape(-1)[i]),
        }
        private = {
            OBSERVATION_PARAM: {
                f.name: np.array(np.asarray(getattr(obs, f.name))[i])
                for f in dataclasses.fields(obs)
            }
        }
        if key is not None:
            private[KEY_FIELD] = key
        return VlaEvalRequest(
            leg=self._legs.get(row_id, 0),
            task={"name": "rtnav", "instruction": instruction, "phase": phase, "row_id": row_id},
            fields=fields,
            frames=frames,
            private=private,
        )

    # ------------------------------------------------------------------ lifecycle

    def end_rows(self, row_ids: Sequence[int], results: Sequence[dict] | None = None) -> None:
        """Tell sessionful servers these rows' legs ended (EPISODE_END with `results`)."""
        if self.config.protocol != "vla-eval":
            return
        keys = [int(r) for r in row_ids]
        maps = [dict(r) for r in results] if results is not None else [{} for _ in keys]
        self.pool.call(self.pool.transport.end_rows(keys, maps))

    def health(self) -> list[dict]:
        """Per server: endpoint, alive, answered, faults, deaths."""
        return self.pool.health()

    def close(self) -> None:
        self.pool.close()

    def __enter__(self) -> RemotePolicy:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
