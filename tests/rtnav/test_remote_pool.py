"""RemotePolicy over a pool of real NaVILA-protocol servers on loopback: concurrency,
server deaths, timeouts, and unusable replies."""

import socket
import threading
import time

import numpy as np
import pytest

from rtnav.policies.actions import FORWARD, LEFT, RIGHT, STOP, format_action
from rtnav.policies.remote.framing import recv_frame
from rtnav.policies.remote.navila_server import NavilaServer, echo
from rtnav.policies.remote.pool import PoolConfig
from rtnav.policies.remote.reasons import RemoteReason, is_infrastructure, names_table
from rtnav.policies.remote.remote_policy import RemoteConfig, RemotePolicy
from rtnav.reason_codes import Reason
from tests.rtnav.remote_fixtures import ServerProcess, observation

ACTIONS = [(FORWARD, 1), (FORWARD, 3), (LEFT, 2), (RIGHT, 1), (LEFT, 3), (STOP, 0)]


def instructions(b: int) -> list[str]:
    """Row i's instruction is its expected action's text (the echo server returns it)."""
    return [f"{format_action(*ACTIONS[i % len(ACTIONS)])} (row {i})" for i in range(b)]


def expected(b: int) -> tuple[np.ndarray, np.ndarray]:
    kc = np.array([ACTIONS[i % len(ACTIONS)] for i in range(b)])
    return kc[:, 0], kc[:, 1]


def policy(endpoints, **pool) -> RemotePolicy:
    return RemotePolicy(RemoteConfig(servers=tuple(endpoints), pool=PoolConfig(**pool)))


class Timeline:
    """Wraps a responder and records each request's (start, end) on a shared clock."""

    def __init__(self, respond=echo, latency=0.0):
        self.respond, self.latency = respond, latency
        self.spans, self._lock = [], threading.Lock()

    def __call__(self, images, query):
        t0 = time.monotonic()
        time.sleep(self.latency)
        with self._lock:
            self.spans.append((t0, time.monotonic()))
        return self.respond(images, query)

    def max_overlap(self) -> int:
        events = sorted([(s, 1) for s, _ in self.spans] + [(e, -1) for _, e in self.spans])
        depth = best = 0
        for _, d in events:
            depth += d
            best = max(best, depth)
        return best


def test_pool_serves_a_batch_in_parallel():
    latency, b = 0.2, 16
    timeline = Timeline(latency=latency)
    servers = [NavilaServer(timeline).start() for _ in range(4)]
    try:
        with policy([s.endpoint for s in servers]) as pol:
            t0 = time.monotonic()
            d = pol.decide(observation(b), instructions(b))
            elapsed = time.monotonic() - t0
    finally:
        for s in servers:
            s.close()
    kind, chunks = expected(b)
    np.testing.assert_array_equal(d.kind, kind)
    np.testing.assert_array_equal(d.chunks, chunks)
    assert not d.infra_failed.any() and (d.attempts == 1).all()
    assert np.bincount(d.server).tolist() == [4, 4, 4, 4]  # least-busy dispatch spreads evenly
    assert timeline.max_overlap() == 4  # four requests were in the servers at once
    assert elapsed < 10 * latency  # ~4 latencies, not 16 (behaviour, generous bound)


def test_killed_server_rows_are_retried_once_each(tmp_path):
    b, latency = 12, 0.15
    procs = [ServerProcess(latency=latency, log=tmp_path / f"s{i}.log") for i in range(3)]
    try:
        pol = policy([p.endpoint for p in procs], revive_after_s=0.3, retry_backoff_s=0.01)
        out = {}
        worker = threading.Thread(
            target=lambda: out.setdefault("d", pol.decide(observation(b), instructions(b)))
        )
        worker.start()
        victim = procs[1]
        victim.wait_started(1)  # it holds a request in flight: kill it mid-request
        victim.kill()
        worker.join(timeout=30)
        d = out["d"]
        kind, chunks = expected(b)
        np.testing.assert_array_equal(d.kind, kind)  # each row got its own reply
        np.testing.assert_array_equal(d.chunks, chunks)
        assert not d.infra_failed.any()
        assert (d.server != 1).all()  # the killed server delivered nothing
        assert (d.attempts == 2).sum() >= 1 and d.attempts.max() == 2
        # Every row was answered exactly once by a live server: no loss, no double count.
        done = procs[0].lines("reply") + procs[2].lines("reply")
        assert sorted(done) == sorted(instructions(b))
        assert pol.health()[1]["alive"] is False

        # Back on the same port: after its rest the pool tries it again and it serves.
        revived = ServerProcess(port=victim.port, latency=0.0, log=tmp_path / "s1b.log")
        procs.append(revived)
        time.sleep(0.35)
        d2 = pol.decide(observation(b, leg_step=1), instructions(b))
        assert not d2.infra_failed.any()
        assert (d2.server == 1).any() and revived.lines("reply")
        assert pol.health()[1]["alive"] is True
        pol.close()
    finally:
        for p in procs:
            p.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_no_server_can_answer_is_an_infrastructure_failure():
    endpoint = f"127.0.0.1:{_free_port()}"  # nothing listens there
    with policy([endpoint], max_attempts=3, retry_backoff_s=0.0, revive_after_s=0.01) as pol:
        kind, chunks, reason, infra = pol.act_host(observation(3), instructions(3), None, None)
    assert infra.all()
    assert (reason == RemoteReason.UNREACHABLE).all() and is_infrastructure(reason).all()
    assert (kind == STOP).all() and (chunks == 0).all()  # placeholder, not to be executed
    assert names_table()[int(RemoteReason.UNREACHABLE)] == "REMOTE_UNREACHABLE"


def test_timeouts_fail_over_to_a_live_server():
    slow = NavilaServer(latency_s=1.0, concurrent=True).start()
    fast = NavilaServer().start()
    try:
        cfg = dict(request_timeout_s=0.15, retry_backoff_s=0.0, revive_after_s=30.0)
        with policy([slow.endpoint, fast.endpoint], **cfg) as pol:
            d = pol.decide(observation(4), instructions(4))
        with policy([slow.endpoint], max_attempts=2, **cfg) as alone:
            only_slow = alone.decide(observation(2), instructions(2))
    finally:
        slow.close()
        fast.close()
    assert not d.infra_failed.any() and (d.server == 1).all()
    np.testing.assert_array_equal(d.kind, expected(4)[0])
    assert only_slow.infra_failed.all()
    assert (only_slow.reason == RemoteReason.TIMEOUT).all()


class RawServer:
    """Answers every connection with fixed raw bytes (a broken or hostile server)."""

    def __init__(self, raw: bytes):
        self.raw = raw
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.endpoint = f"127.0.0.1:{self.sock.getsockname()[1]}"
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            with conn:
                recv_frame(conn, 1 << 26)
                conn.sendall(self.raw)

    def close(self):
        self.sock.close()


@pytest.mark.parametrize(
    "respond, reason",
    [
        (lambda i, q: b"\x00\xffgarbage", RemoteReason.REPLY_MALFORMED),
        (lambda i, q: b'{"action": "stop"}', RemoteReason.REPLY_MALFORMED),
        (lambda i, q: "I like turtles", Reason.PARSE_FALLBACK),
        (lambda i, q: "move forward " + "9" * 100_000, RemoteReason.REPLY_OVERSIZED),
    ],
)
def test_unusable_replies_fall_back_with_a_reason(respond, reason):
    with NavilaServer(respond) as server, policy([server.endpoint]) as pol:
        d = pol.decide(observation(2), ["go", "go"])
    assert not d.infra_failed.any()  # the server answered: not an infrastructure failure
    assert (d.reason == int(reason)).all()
    assert (d.kind == FORWARD).all() and (d.chunks == 1).all()  # NaVILA's fallback


def test_lying_and_truncated_frames():
    huge = RawServer((2**40).to_bytes(8, "big"))  # announces a terabyte, sends nothing
    cut = RawServer((100).to_bytes(8, "big") + b"ten bytes!")  # then closes
    try:
        with policy([huge.endpoint], request_timeout_s=5.0) as pol:
            d = pol.decide(observation(1), ["go"])
        assert d.reason[0] == RemoteReason.REPLY_OVERSIZED and not d.infra_failed[0]
        with policy(
            [cut.endpoint], max_attempts=2, retry_backoff_s=0.0, revive_after_s=0.01
        ) as pol:
            d = pol.decide(observation(1), ["go"])
        # Connected, then closed mid-reply: not "unreachable".
        assert d.infra_failed[0] and d.reason[0] == RemoteReason.DISCONNECTED
        assert d.attempts[0] == 2 and "closed after" in d.detail[0]
    finally:
        huge.close()
        cut.close()


def test_query_carries_task_or_prompt_and_bad_inputs_raise():
    got = []

    def respond(images, query):
        got.append((len(images), query))
        return "stop"

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (2, 16, 3, 16, 3), dtype=np.uint8)
    with NavilaServer(respond) as server:
        with policy([server.endpoint]) as pol:
            d = pol.decide(observation(2), ["go", "back"], [None, "[hint]"], frames)
            assert (d.kind == STOP).all()
            with pytest.raises(ValueError, match="hints"):
                pol.decide(observation(2), ["a", "b"], ["only one"])
            with pytest.raises(ValueError, match="rows"):
                pol.decide(observation(3), ["a", "b"])
            with pytest.raises(ValueError, match="row_ids"):
                pol.decide(observation(2), ["a", "b"], row_ids=[4, 4])
        cfg = RemoteConfig(servers=(server.endpoint,), query="prompt")
        with RemotePolicy(cfg) as pol:
            pol.decide(observation(1), ["go"], None, None)
    assert sorted(got[:2]) == [(8, "back [hint]"), (8, "go")]  # 3 frames padded to 8
    assert got[2][0] == 0 and got[2][1].count("<image>") == 8 and '"go"' in got[2][1]
    with pytest.raises(ValueError, match="host:port"):
        RemoteConfig(servers=("nowhere",))
    with pytest.raises(ValueError, match="ws://"):
        RemoteConfig(servers=("127.0.0.1:1",), protocol="vla-eval")


class SilentServer:
    """Accepts connections and reads requests but never answers (a hung model server)."""

    def __init__(self):
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.endpoint = f"127.0.0.1:{self.sock.getsockname()[1]}"
        self.conns = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)  # kept open, never answered

    def close(self):
        self.sock.close()
        for c in self.conns:
            c.close()


def test_each_infrastructure_failure_has_its_own_code():
    """No listener: UNREACHABLE; a hung server: TIMEOUT; a server dropping the connection
    mid-reply: DISCONNECTED; all infrastructure (no action), each named REMOTE_<fault>."""
    silent = SilentServer()
    dropper = RawServer((50).to_bytes(8, "big") + b'"move')  # 6 of 50 bytes, then closes
    cases = [
        (f"127.0.0.1:{_free_port()}", RemoteReason.UNREACHABLE),
        (silent.endpoint, RemoteReason.TIMEOUT),
        (dropper.endpoint, RemoteReason.DISCONNECTED),
    ]
    try:
        for endpoint, want in cases:
            cfg = dict(max_attempts=2, retry_backoff_s=0.0, revive_after_s=0.01)
            with policy([endpoint], request_timeout_s=0.3, **cfg) as pol:
                d = pol.decide(observation(2), ["go", "go"])
            assert d.infra_failed.all() and (d.reason == int(want)).all(), (want, d.detail)
            assert is_infrastructure(d.reason).all() and (d.kind == STOP).all()
            assert names_table()[int(want)] == "REMOTE_" + want.name
            assert Reason(int(want)).name == "REMOTE_" + want.name
    finally:
        silent.close()
        dropper.close()


def test_rows_out_of_time_before_any_attempt_time_out():
    """Rows still queued for a busy server when the row deadline passes timed out (they were
    never refused); the row being served gets its answer."""
    slow = NavilaServer(latency_s=0.8).start()
    try:
        cfg = dict(request_timeout_s=5.0, row_deadline_s=0.4, concurrency=1)
        with policy([slow.endpoint], **cfg) as pol:
            d = pol.decide(observation(3), instructions(3))
    finally:
        slow.close()
    served = ~d.infra_failed
    assert served.sum() == 1 and d.attempts[served][0] == 1
    assert (d.reason[~served] == RemoteReason.TIMEOUT).all() and (d.attempts[~served] == 0).all()
    assert all("row deadline" in d.detail[i] for i in np.flatnonzero(~served))
