"""A pool of policy servers: concurrent dispatch of a batch of row requests, with faults handled.

One asyncio event loop, in a thread the pool owns, runs every request; `ServerPool.run` is a
blocking call from the host loop that returns when every job of the batch has an outcome.

Dispatch: each server takes up to `concurrency` requests at a time (default: the transport's
own, 1 for NaVILA-Bench's server, which answers one connection at a time, more for vla-eval
servers, which may batch concurrent sessions); a free server takes the next ready job, the
least busy server first. Sticky transports (sessions with server-side state, as
vla-eval's) keep a row on the server that answered it last, as long as that server is alive.

Faults: a request that runs past `request_timeout_s` (TIMEOUT), whose server cannot be
reached (UNREACHABLE: refused, no route) or drops the connection before a whole reply
(DISCONNECTED) marks that server dead and is retried on another one after a backoff
(`retry_backoff_s`, doubling per attempt). A dead server is left alone for `revive_after_s`
(doubling per consecutive death, up to `revive_max_s`) while others are alive, and then tried
again with one real request; if it answers it is back in the pool. When no server is alive,
retries go to the dead ones at the jobs' own backoff, so an unreachable pool fails its rows
after `max_attempts` quickly instead of waiting out the rests. A server that answers with an
error message stays alive, but the job is still retried elsewhere. A job ends as failed (no
server could answer: the caller's infrastructure failure) after `max_attempts` attempts, or
when it has waited `row_deadline_s` since the batch began. Every job gets exactly one outcome:
a late reply of a timed-out attempt is discarded with its cancelled task.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import threading
from collections.abc import Coroutine, Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from rtnav.policies.remote.reasons import INFRASTRUCTURE, RemoteReason


@dataclass(frozen=True)
class PoolConfig:
    """Timeouts and retry policy of a server pool (seconds)."""

    request_timeout_s: float = 60.0  # one request; a VLM decoding 512 tokens may take seconds
    max_attempts: int = 4  # attempts per job before it fails
    retry_backoff_s: float = 0.1  # wait before the 2nd attempt; doubles per attempt
    retry_backoff_max_s: float = 2.0
    revive_after_s: float = 2.0  # a dead server's first rest; doubles per consecutive death
    revive_max_s: float = 60.0
    row_deadline_s: float = 600.0  # a job without a reply this long after its batch began fails
    concurrency: int | None = None  # requests in flight per server (None: the transport's)

    def __post_init__(self) -> None:
        for name in ("request_timeout_s", "row_deadline_s", "revive_after_s", "revive_max_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PoolConfig.{name} must be > 0, got {getattr(self, name)}")
        for name in ("retry_backoff_s", "retry_backoff_max_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"PoolConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("max_attempts", "concurrency"):
            value = getattr(self, name)
            if name == "concurrency" and value is None:
                continue
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"PoolConfig.{name} must be an int >= 1, got {value}")


class ServerFault(Exception):
    """A request got no usable reply from its server: retry it elsewhere.

    kind: UNREACHABLE / TIMEOUT / DISCONNECTED (the server counts as dead) or SERVER_ERROR
    (alive)."""

    def __init__(self, kind: RemoteReason, detail: str):
        if kind not in INFRASTRUCTURE:
            raise ValueError(f"not a fault kind: {kind!r}")
        super().__init__(f"{kind.name.lower()}: {detail}")
        self.kind = kind
        self.detail = detail

    @property
    def server_down(self) -> bool:
        return self.kind != RemoteReason.SERVER_ERROR


@dataclass
class Job:
    """One row's request. row_key: the row's identity across batches (sticky sessions);
    payload: what the transport sends; prepared: the transport's encoding, made once."""

    row_key: Hashable
    payload: Any
    prepared: Any = None


@dataclass(frozen=True)
class JobResult:
    """reply: the transport's reply (None when failed); fault: the last fault when no server
    answered (an infrastructure RemoteReason; TIMEOUT when the row deadline passed before any
    attempt ended), else None; attempts: requests
    sent for the job; server: index of the server that answered (-1 if none)."""

    reply: Any
    fault: RemoteReason | None
    attempts: int
    server: int
    detail: str = ""

    @property
    def failed(self) -> bool:
        return self.fault is not None


class Transport(Protocol):
    """How requests travel. Raise ServerFault (or OSError) when the server gave no reply."""

    sticky: bool  # rows keep their server (server-side session state)
    default_concurrency: int  # requests in flight per server unless PoolConfig says

    async def prepare(self, job: Job) -> None:
        """Encode job.payload into job.prepared (runs before any attempt, outside timeouts)."""
        ...

    async def request(self, endpoint: str, job: Job) -> Any:
        """Send one prepared job to one server and return its reply."""
        ...

    async def aclose(self) -> None:
        """Release connections."""
        ...


@dataclass
class ServerHealth:
    """What the pool knows of one server."""

    endpoint: str
    alive: bool = True
    dead_until: float = 0.0  # loop time after which a dead server may be probed
    deaths: int = 0  # consecutive deaths (sets the rest before the next probe)
    in_flight: int = 0
    answered: int = 0
    faults: int = 0

    def as_dict(self) -> dict:
        return {
            "endpoint": self.endpoint,
            "alive": self.alive,
            "answered": self.answered,
            "faults": self.faults,
            "deaths": self.deaths,
        }


@dataclass
class _JobState:
    index: int
    job: Job
    attempts: int = 0
    not_before: float = 0.0
    ready: bool = False
    last_fault: ServerFault | None = None
    done: bool = field(default=False)


class _LoopThread:
    """An asyncio event loop running in a daemon thread."""

    def __init__(self, name: str):
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name=name, daemon=True)
        self.thread.start()

    def call(self, coro: Coroutine) -> Any:
        if threading.current_thread() is self.thread:
            coro.close()
            raise RuntimeError("ServerPool.run called from the pool's own event loop")
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result()

    def stop(self) -> None:
        if not self.loop.is_closed():
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(timeout=10)
            self.loop.close()


class ServerPool:
    """Servers at `endpoints` reached through `transport`; see the module docstring."""

    def __init__(
        self,
        endpoints: Sequence[str],
        transport: Transport,
        config: PoolConfig | None = None,
    ):
        endpoints = list(endpoints)
        if not endpoints:
            raise ValueError("a server pool needs at least one endpoint")
        if len(set(endpoints)) != len(endpoints):
            raise ValueError(f"duplicate server endpoints: {endpoints}")
        self.config = config or PoolConfig()
        self.transport = transport
        self.servers = [ServerHealth(e) for e in endpoints]
        self.concurrency = self.config.concurrency or transport.default_concurrency
        self._affinity: dict[Hashable, int] = {}
        self._turn = itertools.count()
        self._thread = _LoopThread("rtnav-server-pool")
        self._closed = False

    # ------------------------------------------------------------------ public

    def run(self, jobs: Sequence[Job]) -> list[JobResult]:
        """Serve a batch of jobs; one JobResult per job, in order (blocking)."""
        if self._closed:
            raise RuntimeError("the server pool is closed")
        jobs = list(jobs)
        if not jobs:
            return []
        keys = [j.row_key for j in jobs]
        if len(set(keys)) != len(keys):
            raise ValueError("a batch may hold one job per row_key")
        return self._thread.call(self._run(jobs))

    def call(self, coro: Coroutine) -> Any:
        """Run a coroutine on the pool's loop (for transports' side messages)."""
        return self._thread.call(coro)

    def health(self) -> list[dict]:
        """Per server: endpoint, alive, answered, faults, deaths."""
        return [s.as_dict() for s in self.servers]

    def close(self) -> None:
        """Close the transport's connections and stop the loop (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._thread.call(self._aclose())
        finally:
            self._thread.stop()

    def __enter__(self) -> ServerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ loop side

    async def _aclose(self) -> None:
        await self.transport.aclose()
        await asyncio.get_running_loop().shutdown_default_executor()

    def _pick(self, row_key: Hashable, now: float) -> int | None:
        """The server for a ready job now, or None (wait)."""
        limit = self.concurrency
        if self.transport.sticky:
            home = self._affinity.get(row_key)
            if home is not None and self.servers[home].alive:
                return home if self.servers[home].in_flight < limit else None
        n = len(self.servers)
        if not any(s.alive for s in self.servers):
            # Nothing alive: try the dead ones at the job's own pace, not at their rest's.
            free = [i for i, s in enumerate(self.servers) if s.in_flight < limit]
            return min(free, key=lambda i: self.servers[i].dead_until) if free else None
        start = next(self._turn) % n  # rotate ties so equal servers share the load evenly
        best = None
        for i in (start + k for k in range(n)):
            s = self.servers[i % n]
            if not s.alive:
                if s.dead_until <= now and s.in_flight == 0:
                    return i % n  # a due probe: a revived server comes back at once
                continue
            if s.in_flight < limit and (best is None or s.in_flight < self.servers[best].in_flight):
                best = i % n
        return best

    def _mark_dead(self, s: ServerHealth, probe: bool, now: float) -> None:
        # Several in-flight requests of one dying server fail together: count one death.
        if s.alive or probe:
            c = self.config
            s.dead_until = now + min(c.revive_after_s * 2.0**s.deaths, c.revive_max_s)
            s.deaths += 1
        s.alive = False

    async def _run(self, jobs: list[Job]) -> list[JobResult]:
        loop = asyncio.get_running_loop()
        c = self.config
        start = loop.time()
        states = [_JobState(i, j) for i, j in enumerate(jobs)]
        results: list[JobResult | None] = [None] * len(jobs)
        waiting: list[_JobState] = list(states)
        wake = asyncio.Event()
        tasks: set[asyncio.Task] = set()
        remaining = len(jobs)

        def finish(st: _JobState, result: JobResult) -> None:
            nonlocal remaining
            if st.done:  # would be a lost or double-counted request: a bug, say so
                raise RuntimeError(f"job {st.index} finished twice")
            st.done = True
            results[st.index] = result
            remaining -= 1

        def failed(st: _JobState, detail: str | None = None) -> JobResult:
            # The last attempt's fault says why; a job out of time before any attempt ended
            # (servers busy, or its one attempt still running) timed out.
            fault = st.last_fault
            kind = fault.kind if fault is not None else RemoteReason.TIMEOUT
            text = detail or (fault.detail if fault is not None else "no server was available")
            if fault is not None and detail:
                text = f"{detail}; last fault: {fault}"
            return JobResult(None, kind, st.attempts, -1, text)

        async def prepare(st: _JobState) -> None:
            await self.transport.prepare(st.job)
            st.ready = True
            wake.set()

        async def attempt(st: _JobState, index: int) -> None:
            server = self.servers[index]
            probe = not server.alive
            st.attempts += 1
            fault: ServerFault | None = None
            try:
                reply = await asyncio.wait_for(
                    self.transport.request(server.endpoint, st.job), c.request_timeout_s
                )
            except ServerFault as err:
                fault = err
            except TimeoutError:
                detail = f"no reply within {c.request_timeout_s} s"
                fault = ServerFault(RemoteReason.TIMEOUT, detail)
            except ConnectionRefusedError as err:
                fault = ServerFault(RemoteReason.UNREACHABLE, f"{type(err).__name__}: {err}")
            except ConnectionError as err:  # reset, aborted, closed (a transport's raw error)
                fault = ServerFault(RemoteReason.DISCONNECTED, f"{type(err).__name__}: {err}")
            except OSError as err:
                fault = ServerFault(RemoteReason.UNREACHABLE, f"{type(err).__name__}: {err}")
            finally:
                server.in_flight -= 1
            now = loop.time()
            if fault is None:
                server.alive, server.deaths = True, 0
                server.answered += 1
                if self.transport.sticky:
                    self._affinity[st.job.row_key] = index
                finish(st, JobResult(reply, None, st.attempts, index))
            else:
                server.faults += 1
                if fault.server_down:
                    self._mark_dead(server, probe, now)
                self._affinity.pop(st.job.row_key, None)
                st.last_fault = fault
                if st.attempts >= c.max_attempts:
                    finish(st, failed(st))
                else:
                    backoff = c.retry_backoff_s * 2.0 ** (st.attempts - 1)
                    st.not_before = now + min(backoff, c.retry_backoff_max_s)
                    waiting.append(st)
            wake.set()

        errors: list[BaseException] = []

        def done(task: asyncio.Task) -> None:
            tasks.discard(task)
            if not task.cancelled() and task.exception() is not None:
                errors.append(task.exception())  # bad input in prepare, or a bug: raise it
                wake.set()

        def spawn(coro: Coroutine) -> None:
            task = loop.create_task(coro)
            tasks.add(task)
            task.add_done_callback(done)

        for st in states:
            spawn(prepare(st))
        try:
            while remaining:
                if errors:
                    raise errors[0]
                now = loop.time()
                deadline = start + c.row_deadline_s
                next_event = deadline
                still: list[_JobState] = []
                for st in waiting:
                    if now >= deadline:
                        why = f"no reply within the row deadline ({c.row_deadline_s} s)"
                        finish(st, failed(st, why))
                        continue
                    if not st.ready or st.not_before > now:
                        if st.ready:
                            next_event = min(next_event, st.not_before)
                        still.append(st)
                        continue
                    index = self._pick(st.job.row_key, now)
                    if index is None:
                        still.append(st)
                        continue
                    self.servers[index].in_flight += 1  # reserve the slot before the task runs
                    spawn(attempt(st, index))
                waiting[:] = still
                for s in self.servers:
                    if not s.alive and s.dead_until > now:
                        next_event = min(next_event, s.dead_until)
                if not remaining:
                    break
                wake.clear()
                timeout = max(next_event - now, 0.0) if math.isfinite(next_event) else None
                try:
                    await asyncio.wait_for(wake.wait(), timeout)
                except TimeoutError:
                    pass
        finally:
            for task in list(tasks):
                task.cancel()
            if tasks:
                await asyncio.gather(*tasks, return_exceptions=True)
        return results  # type: ignore[return-value]
