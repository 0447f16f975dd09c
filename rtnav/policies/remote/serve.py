"""Serve any rtnav Policy (the surrogate included) as a vla-eval model server.

`PolicyModelServer` is a `vla_eval.model_servers.predict.PredictModelServer`: vla-eval's own
server (`vla_eval.model_servers.serve.serve`) runs it, so anything that speaks that protocol
(rtnav's RemotePolicy with protocol "vla-eval", or vla-eval's harness) can drive it. Its HELLO
asks for the privileged Observation row (observation_params {"rtnav_observation": true}):
rtnav policies read poses and paths, not images.

Each WebSocket session is one rtnav row: EPISODE_START begins a leg (a fresh batch-1 policy
state), each OBSERVATION is one decision. Observations of concurrent sessions are batched
(vla-eval's predict_batch, up to `max_batch_size`, padded to powers of two so a jitted policy
compiles a few shapes only) and answered with {"kind", "chunks", "text"}.

Randomness: a client that sends `rtnav_key` (one row's uint32 key data, as RemotePolicy does
with the runner's per-row keys) gets that row's decisions drawn from it; the rows of a batch are
decided in one call with one key each (the Policy protocol's per-row keys), so results do not
depend on batching. Without it the server draws from `seed`, a per-batch counter and the row
id. A new leg's state is drawn from the row's key folded with RESET_SALT.

vla-eval's server accepts incoming messages of any size (its choice, for image payloads):
bind it to loopback or a trusted network (the CLI's default host is 127.0.0.1).
"""

from __future__ import annotations

import dataclasses
import threading
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.policies.actions import check_actions, format_action
from rtnav.policies.policy import Observation, Policy
from rtnav.policies.remote.vla_eval_protocol import KEY_FIELD, MISSING, OBSERVATION_PARAM

try:
    from vla_eval.model_servers.predict import PredictModelServer
    from vla_eval.model_servers.serve import serve
except ImportError as err:
    raise ImportError(f"{MISSING} ({err})") from err

RESET_SALT = 0x7E5E7
OBSERVATION_FIELDS = tuple(f.name for f in dataclasses.fields(Observation))


def _bucket(n: int, cap: int) -> int:
    size = 1
    while size < n:
        size *= 2
    return max(n, min(size, cap))


@dataclass
class _Row:
    """One session's leg: the client's row id and the policy state (batch 1, numpy)."""

    row_id: int
    state: Any = None


def observation_row(fields: Any) -> Observation:
    """A batch-1 Observation of one `rtnav_observation` map; ValueError when incomplete."""
    if not isinstance(fields, dict):
        raise ValueError(
            f"observation lacks '{OBSERVATION_PARAM}' (this server serves rtnav policies, "
            "which read the privileged Observation)"
        )
    missing = [n for n in OBSERVATION_FIELDS if n not in fields]
    if missing:
        raise ValueError(f"'{OBSERVATION_PARAM}' lacks fields {missing}")
    return Observation(**{n: np.asarray(fields[n])[None] for n in OBSERVATION_FIELDS})


class PolicyModelServer(PredictModelServer):
    """An rtnav Policy behind vla-eval's model-server protocol (see the module docstring)."""

    def __init__(
        self,
        policy: Policy,
        seed: int = 0,
        max_batch_size: int = 32,
        max_wait_time: float = 0.002,
    ) -> None:
        if max_batch_size < 1:
            raise ValueError(f"max_batch_size must be >= 1, got {max_batch_size}")
        # max_batch_size > 1 makes vla-eval batch concurrent sessions into predict_batch.
        super().__init__(max_batch_size=max_batch_size, max_wait_time=max_wait_time)
        self.policy = policy
        self.seed = seed
        self._rows: dict[str, _Row] = {}
        self._batches = 0
        self._lock = threading.Lock()
        if policy.jittable:
            self._init = jax.jit(policy.init, static_argnums=0)
            self._reset = jax.jit(policy.reset)
            self._act = jax.jit(policy.act)
        else:
            self._init, self._reset, self._act = policy.init, policy.reset, policy.act

    def get_observation_params(self) -> dict[str, Any]:
        return {OBSERVATION_PARAM: True}

    async def on_episode_start(self, config: dict[str, Any], ctx) -> None:
        task = config.get("task") if isinstance(config, dict) else None
        row_id = task.get("row_id", 0) if isinstance(task, dict) else 0
        if isinstance(row_id, bool) or not isinstance(row_id, int):
            raise ValueError(f"task row_id must be an int, got {row_id!r}")
        self._rows[ctx.session_id] = _Row(row_id)
        await super().on_episode_start(config, ctx)

    async def on_episode_end(self, result: dict[str, Any], ctx) -> None:
        self._rows.pop(ctx.session_id, None)
        await super().on_episode_end(result, ctx)

    # ------------------------------------------------------------------ inference

    def _key(self, obs: dict, row: _Row) -> jax.Array:
        """The session's decision key: the client's (`rtnav_key`, one row's key), else one
        drawn from `seed`, the batch counter and the row id."""
        data = obs.get(KEY_FIELD)
        if data is None:
            base = jax.random.fold_in(jax.random.PRNGKey(self.seed), self._batches)
            return jax.random.fold_in(base, row.row_id)
        data = np.asarray(data)
        if data.dtype != np.uint32 or data.shape != (2,):
            raise ValueError(f"'{KEY_FIELD}' must be uint32 [2], got {data.dtype} {data.shape}")
        return jnp.asarray(data)

    def _fresh_state(self, key: jax.Array):
        """A new leg's batch-1 state, drawn from the row's key folded with RESET_SALT."""
        keys = jax.random.fold_in(key, RESET_SALT)[None]
        return jax.device_get(self._init(1, keys))

    def predict_batch(self, obs_batch: list[dict], ctx_batch: list) -> list[dict]:
        """One decision per session, all of them in one call, each row with its own key."""
        with self._lock:
            self._batches += 1
            rows, observations, keys = [], [], []
            for obs, ctx in zip(obs_batch, ctx_batch, strict=True):
                row = self._rows.get(ctx.session_id)
                if row is None:
                    raise ValueError("OBSERVATION before EPISODE_START")
                observations.append(observation_row(obs.get(OBSERVATION_PARAM)))
                keys.append(self._key(obs, row))
                rows.append(row)
            return self._decide(rows, observations, keys)

    def _decide(self, rows: list[_Row], observations: list[Observation], keys) -> list[dict]:
        for row, key in zip(rows, keys, strict=True):
            if row.state is None:
                row.state = self._fresh_state(key)
        n = len(rows)
        order = [*range(n), *[n - 1] * (_bucket(n, self.max_batch_size) - n)]

        def stack(*leaves):  # pad by repeating the last row: a few compiled shapes only
            return np.concatenate([np.asarray(leaves[i]) for i in order], axis=0)

        state = jax.tree.map(stack, *[r.state for r in rows])
        obs = jax.tree.map(stack, *observations)
        row_keys = jnp.stack([keys[i] for i in order])
        new_state, action = self._act(state, obs, row_keys)
        new_state, kind, chunks = jax.device_get((new_state, action.kind, action.chunks))
        kind, chunks = np.asarray(kind)[:n], np.asarray(chunks)[:n]
        check_actions(kind, chunks)
        replies = []
        for j, row in enumerate(rows):
            row.state = jax.tree.map(lambda x, j=j: x[j : j + 1], new_state)
            k, c = int(kind[j]), int(chunks[j])
            replies.append({"kind": k, "chunks": c, "text": format_action(k, c)})
        return replies


def serve_policy(
    policy: Policy,
    host: str = "127.0.0.1",
    port: int = 8000,
    seed: int = 0,
    max_batch_size: int = 32,
) -> None:
    """Serve `policy` on ws://host:port until interrupted (blocking)."""
    serve(PolicyModelServer(policy, seed, max_batch_size), host=host, port=port)


class BackgroundServer:
    """A vla-eval model server on host:port (0: a free port) in a background thread.

    with BackgroundServer(PolicyModelServer(OracleExpert())) as url:
        ...  # url == "ws://127.0.0.1:<port>"
    """

    def __init__(self, model_server, host: str = "127.0.0.1", port: int = 0):
        self.model_server = model_server
        self.host = host
        self.port = port
        self._portal_cm = None
        self._future = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self) -> str:
        from anyio.from_thread import start_blocking_portal
        from vla_eval.model_servers.serve import serve_async

        self._portal_cm = start_blocking_portal()
        portal = self._portal_cm.__enter__()
        self._future, self.port = portal.start_task(
            serve_async, self.model_server, self.host, self.port
        )
        return self.url

    def stop(self) -> None:
        if self._future is not None:
            self._future.cancel()
            self._future = None
        if self._portal_cm is not None:
            self._portal_cm.__exit__(None, None, None)
            self._portal_cm = None

    def __enter__(self) -> str:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
