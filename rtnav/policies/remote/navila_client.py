"""NaVILA-Bench's VLM server protocol, client side.

One TCP connection per request, as NaVILA-Bench's evaluation client does: send one frame
(rtnav.policies.remote.framing) whose body is the JSON object
    {"images": [base64 JPEG, ...], "query": "<task text>"}
(frames oldest first, the current frame last), then read one frame whose body is the model's
output as a JSON string; the server closes the connection. The server builds NaVILA's prompt
around `query` itself, so `query` is the task (instruction + hint) unless configured otherwise.

Replies are bounded (`max_reply_bytes`): a larger one is not read (REPLY_OVERSIZED), a body
that is not a JSON string is REPLY_MALFORMED; both still count as answers from a live server.
No reply at all raises ServerFault for the pool to retry: UNREACHABLE when no connection opens
(refused, no route), DISCONNECTED when it drops before a whole reply (reset, closed early).
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass

from rtnav.policies.remote.framing import FrameTooLarge, IncompleteFrame, encode_frame, read_frame
from rtnav.policies.remote.images import Frames, jpeg_base64
from rtnav.policies.remote.navila_messages import decode_reply, encode_request
from rtnav.policies.remote.pool import Job, ServerFault
from rtnav.policies.remote.reasons import RemoteReason
from rtnav.policies.remote.reply import RemoteReply

DEFAULT_MAX_REPLY_BYTES = 64 * 1024  # NaVILA decodes at most 512 tokens: a few KB of JSON
DEFAULT_MAX_REQUEST_BYTES = 64 * 1024 * 1024


@dataclass(frozen=True)
class NavilaRequest:
    """One row's request before encoding: frames [H, W, 3] uint8 (oldest first), query text."""

    frames: Frames
    query: str


def parse_endpoint(endpoint: str) -> tuple[str, int]:
    """'host:port' (or 'tcp://host:port') -> (host, port)."""
    text = endpoint.removeprefix("tcp://")
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"NaVILA server endpoint must be host:port, got {endpoint!r}")
    return host.strip("[]"), int(port)


class NavilaTransport:
    """Pool transport of NaVILA's framing (stateless, so not sticky)."""

    sticky = False
    default_concurrency = 1  # NaVILA-Bench's server handles one connection at a time

    def __init__(
        self,
        jpeg_quality: int = 75,
        max_reply_bytes: int = DEFAULT_MAX_REPLY_BYTES,
        max_request_bytes: int = DEFAULT_MAX_REQUEST_BYTES,
    ):
        if not 1 <= jpeg_quality <= 95:
            raise ValueError(f"jpeg_quality must be in 1..95, got {jpeg_quality}")
        if max_reply_bytes < 2 or max_request_bytes < 2:
            raise ValueError("message bounds must be at least 2 bytes")
        self.jpeg_quality = jpeg_quality
        self.max_reply_bytes = max_reply_bytes
        self.max_request_bytes = max_request_bytes

    def encode(self, request: NavilaRequest) -> bytes:
        """The framed request (JPEG encoding included)."""
        body = encode_request(jpeg_base64(request.frames, self.jpeg_quality), request.query)
        if len(body) > self.max_request_bytes:
            raise ValueError(
                f"request of {len(body)} bytes exceeds max_request_bytes={self.max_request_bytes}"
            )
        return encode_frame(body)

    async def prepare(self, job: Job) -> None:
        if job.prepared is None:
            # JPEG encoding releases the GIL: rows encode in parallel while others are served.
            loop = asyncio.get_running_loop()
            job.prepared = await loop.run_in_executor(None, self.encode, job.payload)

    async def request(self, endpoint: str, job: Job) -> RemoteReply:
        host, port = parse_endpoint(endpoint)
        try:
            reader, writer = await asyncio.open_connection(host, port)
        except OSError as err:
            raise ServerFault(RemoteReason.UNREACHABLE, f"{endpoint}: {err}") from None
        try:
            writer.write(job.prepared)
            await writer.drain()
            body = await read_frame(reader, self.max_reply_bytes)
        except FrameTooLarge as err:
            return RemoteReply(problem=RemoteReason.REPLY_OVERSIZED, detail=str(err))
        except (IncompleteFrame, ConnectionError, OSError) as err:
            # Connected, then dropped: the server died or closed mid-reply.
            raise ServerFault(RemoteReason.DISCONNECTED, f"{endpoint}: {err}") from None
        finally:
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()
        try:
            return RemoteReply(text=decode_reply(body))
        except ValueError as err:
            return RemoteReply(problem=RemoteReason.REPLY_MALFORMED, detail=str(err))

    async def aclose(self) -> None:
        return None
