"""vla-evaluation-harness's model-server protocol (`vla-eval` on PyPI), client side.

Messages are vla-eval's own (`vla_eval.protocol.messages`): msgpack maps
    {"type": str, "payload": map, "seq": int, "timestamp": float}
over one WebSocket per session, numpy arrays through its safe codec (only bool/int/uint/float
dtypes, nothing unpickled), images as its JPEG image dicts. A session per rtnav row and server:

    client -> HELLO {harness_version, protocol_version, benchmark: "rtnav"}
    server -> HELLO {model_server, observation_params, ...} (same seq)
    client -> EPISODE_START {"task": {"name", "instruction", "phase", "row_id"}}  (each leg)
    client -> OBSERVATION (payload below); server -> ACTION (same seq) or ERROR
    client -> EPISODE_END {} (when the row starts its next leg, or at end_rows)

OBSERVATION payload of one decision (frames oldest first, after history padding):
    images: {"front": current frame} ({} without frames); history: [older frames];
    task_description: instruction + hint; prompt: the whole prompt (PromptConfig);
    instruction, hint (str or None), phase ("outbound" / "return"), leg_step (int);
    rtnav_observation: {Observation field: array of this row} and rtnav_key (uint32 [2], the
        runner's decision key, when given) -- only to servers whose HELLO asks for them with
        observation_params {"rtnav_observation": true} (rtnav's own `serve-policy`:
        privileged fields, for surrogates and experts only).
ACTION payload: {"text": str} (parsed by NaVILA's parser) and/or {"kind": int, "chunks": int}
(rtnav's vocabulary, used when valid).

vla-eval's `Connection` class is not used on this side: it accepts messages of any size and
reconnects on its own schedule (up to a minute), where the pool needs bounded messages and its
own timeout, retry and failover; its message codec is used as it is. Incoming messages are
bounded by `max_message_bytes` (larger: REPLY_OVERSIZED); undecodable ones are
REPLY_MALFORMED. Either way the session is dropped and reopened on the next request.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rtnav.policies.remote.images import Frames
from rtnav.policies.remote.pool import Job, ServerFault
from rtnav.policies.remote.reasons import RemoteReason
from rtnav.policies.remote.reply import RemoteReply

DEFAULT_MAX_MESSAGE_BYTES = 1 << 20  # actions are a few bytes; HELLO carries specs
OBSERVATION_PARAM = "rtnav_observation"
"""The observation_params key by which a server asks for the privileged Observation row."""
KEY_FIELD = "rtnav_key"
"""Payload key of the runner's decision key (uint32 [2]), sent with the privileged row."""

MISSING = (
    "the vla-eval protocol needs the optional 'remote' dependencies "
    "(vla-eval, websockets, msgpack): pip install 'rtnav[remote]'"
)


def require_vla_eval():
    """vla_eval.protocol.messages, or ImportError naming the extra to install."""
    try:
        import websockets  # noqa: F401
        from vla_eval.protocol import messages
    except ImportError as err:
        raise ImportError(f"{MISSING} ({err})") from err
    return messages


class _Unusable(Exception):
    def __init__(self, problem: RemoteReason, detail: str):
        super().__init__(detail)
        self.problem = problem


@dataclass(frozen=True)
class VlaEvalRequest:
    """One row's decision before encoding. leg: the row's leg number (a change sends
    EPISODE_START first); task: EPISODE_START's task map; fields: the observation payload
    without images; frames: [H, W, 3] uint8, oldest first; private: payload entries sent only
    to servers asking for the privileged observation (rtnav_observation, rtnav_key)."""

    leg: int
    task: dict
    fields: dict
    frames: Frames
    private: dict


def check_endpoint(endpoint: str) -> str:
    if not endpoint.startswith(("ws://", "wss://")):
        raise ValueError(f"vla-eval server endpoint must be a ws:// URL, got {endpoint!r}")
    return endpoint


def reply_from_payload(payload: Any) -> RemoteReply:
    """The RemoteReply of an ACTION payload ({"text"} and/or {"kind", "chunks"})."""
    if not isinstance(payload, dict):
        raise _Unusable(RemoteReason.REPLY_MALFORMED, "ACTION payload is not a map")
    text, kind, chunks = payload.get("text"), payload.get("kind"), payload.get("chunks")
    if text is not None and not isinstance(text, str):
        raise _Unusable(RemoteReason.REPLY_MALFORMED, "ACTION 'text' is not a string")
    if text is None and kind is None and chunks is None:
        raise _Unusable(RemoteReason.REPLY_MALFORMED, "ACTION has neither 'text' nor 'kind'")
    return RemoteReply(text=text, kind=kind, chunks=chunks)


class _Session:
    """One WebSocket session of one row on one server."""

    def __init__(self, ws, messages):
        self.ws = ws
        self.messages = messages
        self.info: dict = {}
        self.seq = 0
        self.leg: int | None = None
        self.wants_observation = False

    def hello(self, info: Any) -> None:
        """Take the server's HELLO payload (its observation_params say what it needs)."""
        self.info = info if isinstance(info, dict) else {}
        params = self.info.get("observation_params")
        self.wants_observation = bool(isinstance(params, dict) and params.get(OBSERVATION_PARAM))

    async def send(self, kind, payload: dict) -> int:
        m = self.messages
        self.seq += 1
        await self.ws.send(m.pack_message(m.Message(type=kind, payload=payload, seq=self.seq)))
        return self.seq

    async def reply(self, seq: int, also_errors: tuple[int, ...] = ()):
        """The next message answering `seq` (stale ones are skipped)."""
        from websockets.exceptions import ConnectionClosed

        m = self.messages
        while True:
            try:
                data = await self.ws.recv()
            except ConnectionClosed as err:
                if err.sent is not None and err.sent.code == 1009:  # we refused a big message
                    raise _Unusable(RemoteReason.REPLY_OVERSIZED, str(err)) from None
                raise ServerFault(RemoteReason.DISCONNECTED, f"connection closed: {err}") from None
            if isinstance(data, str):
                raise _Unusable(RemoteReason.REPLY_MALFORMED, "text frame, not msgpack")
            try:
                msg = m.unpack_message(data)
            except ValueError as err:
                raise _Unusable(RemoteReason.REPLY_MALFORMED, str(err)[:200]) from None
            if msg.type == m.MessageType.ERROR and msg.seq in (seq, *also_errors):
                raise ServerFault(RemoteReason.SERVER_ERROR, str(msg.payload)[:500])
            if msg.seq == seq:
                return msg

    async def close(self) -> None:
        """Closing handshake (bounded by close_timeout)."""
        with contextlib.suppress(Exception):
            await self.ws.close()

    def abort(self) -> None:
        """Drop the connection at once (after a fault: no handshake with a hung server)."""
        with contextlib.suppress(Exception):
            self.ws.transport.abort()


class VlaEvalTransport:
    """Pool transport of the vla-eval protocol (sticky: sessions hold server-side state)."""

    sticky = True
    # vla-eval servers take sessions concurrently and may batch them (PredictModelServer's
    # max_batch_size; rtnav serve-policy: 32); a one-at-a-time server just queues them.
    default_concurrency = 32

    def __init__(
        self,
        max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES,
        open_timeout_s: float = 10.0,
    ):
        self.messages = require_vla_eval()
        if max_message_bytes < 64:
            raise ValueError(f"max_message_bytes must be >= 64, got {max_message_bytes}")
        self.max_message_bytes = max_message_bytes
        self.open_timeout_s = open_timeout_s
        self._sessions: dict[tuple[str, Hashable], _Session] = {}

    # ------------------------------------------------------------------ encoding

    @staticmethod
    def encode_frames(frames: Frames) -> dict:
        """images/history entries of a payload: vla-eval's JPEG image dicts."""
        from vla_eval.protocol.image_codec import encode_image

        encoded = [encode_image(np.ascontiguousarray(f), "jpeg") for f in frames]
        return {
            "images": {"front": encoded[-1]} if encoded else {},
            "history": encoded[:-1],
        }

    async def prepare(self, job: Job) -> None:
        if job.prepared is None:
            req: VlaEvalRequest = job.payload
            loop = asyncio.get_running_loop()
            images = await loop.run_in_executor(None, self.encode_frames, req.frames)
            job.prepared = {**req.fields, **images}

    # ------------------------------------------------------------------ requests

    async def _open(self, endpoint: str) -> _Session:
        from websockets.asyncio.client import connect
        from websockets.exceptions import InvalidHandshake

        m = self.messages
        try:
            ws = await connect(
                endpoint,
                max_size=self.max_message_bytes,
                open_timeout=self.open_timeout_s,
                ping_interval=None,  # model servers may hold the GIL for long (JIT warm-up)
                compression=None,
                close_timeout=1.0,
            )
        except TimeoutError as err:  # connected (or not) but no handshake within open_timeout
            raise ServerFault(RemoteReason.TIMEOUT, f"{endpoint}: opening: {err}") from None
        except (OSError, InvalidHandshake) as err:
            raise ServerFault(RemoteReason.UNREACHABLE, f"{endpoint}: {err}") from None
        session = _Session(ws, m)
        try:
            seq = await session.send(m.MessageType.HELLO, m.make_hello_payload(benchmark="rtnav"))
            hello = await session.reply(seq)
            if hello.type != m.MessageType.HELLO:
                raise ServerFault(RemoteReason.UNREACHABLE, f"{endpoint}: no HELLO reply")
        except BaseException:
            session.abort()
            raise
        session.hello(hello.payload)
        return session

    async def request(self, endpoint: str, job: Job) -> RemoteReply:
        m = self.messages
        key = (endpoint, job.row_key)
        req: VlaEvalRequest = job.payload
        session = self._sessions.get(key)
        try:
            if session is None:
                session = await self._open(endpoint)
                self._sessions[key] = session
            starts: tuple[int, ...] = ()
            if session.leg != req.leg:
                if session.leg is not None:
                    await session.send(m.MessageType.EPISODE_END, {})
                starts = (await session.send(m.MessageType.EPISODE_START, {"task": req.task}),)
                session.leg = req.leg
            payload = dict(job.prepared)
            if session.wants_observation:
                payload.update(req.private)
            seq = await session.send(m.MessageType.OBSERVATION, payload)
            msg = await session.reply(seq, also_errors=starts)
            if msg.type != m.MessageType.ACTION:
                raise _Unusable(RemoteReason.REPLY_MALFORMED, f"{msg.type.value} in reply")
            return reply_from_payload(msg.payload)
        except _Unusable as err:
            self._drop(key)
            return RemoteReply(problem=err.problem, detail=str(err))
        except BaseException as err:  # faults, timeouts (cancellation): the session is spent
            self._drop(key)
            from websockets.exceptions import WebSocketException

            if isinstance(err, OSError | WebSocketException):
                raise ServerFault(RemoteReason.DISCONNECTED, f"{endpoint}: {err}") from None
            raise

    def _drop(self, key) -> None:
        session = self._sessions.pop(key, None)
        if session is not None:
            session.abort()

    async def end_rows(self, row_keys: list[Hashable], results: list[dict]) -> None:
        """EPISODE_END (with its result map) on every open session of these rows."""
        m = self.messages
        by_row = dict(zip(row_keys, results, strict=True))
        for (endpoint, row_key), session in list(self._sessions.items()):
            if row_key in by_row and session.leg is not None:
                try:
                    await session.send(m.MessageType.EPISODE_END, by_row[row_key])
                    session.leg = None
                except Exception:
                    self._drop((endpoint, row_key))

    async def aclose(self) -> None:
        sessions, self._sessions = list(self._sessions.values()), {}
        await asyncio.gather(*(s.close() for s in sessions), return_exceptions=True)
