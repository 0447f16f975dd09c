"""The vla-eval protocol: rtnav policies served by vla-eval's own server classes, message
schema and sessions seen from a vla-eval ModelServer, failover, unusable replies."""

import asyncio
import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

pytest.importorskip("vla_eval")

from typer.testing import CliRunner  # noqa: E402
from vla_eval.model_servers.base import ModelServer  # noqa: E402
from vla_eval.protocol import messages as m  # noqa: E402

from rtnav.cli.main import app  # noqa: E402
from rtnav.envs import row_keys  # noqa: E402
from rtnav.policies.actions import LEFT, RIGHT, check_actions, format_action  # noqa: E402
from rtnav.policies.oracle_expert import OracleExpert  # noqa: E402
from rtnav.policies.policy import Action  # noqa: E402
from rtnav.policies.remote.pool import PoolConfig  # noqa: E402
from rtnav.policies.remote.reasons import RemoteReason  # noqa: E402
from rtnav.policies.remote.remote_policy import RemoteConfig, RemotePolicy  # noqa: E402
from rtnav.policies.remote.serve import BackgroundServer, PolicyModelServer  # noqa: E402
from rtnav.policies.surrogate import SurrogatePolicy  # noqa: E402
from rtnav.reason_codes import Reason  # noqa: E402
from tests.rtnav.remote_fixtures import observation  # noqa: E402


def remote(urls, **pool) -> RemotePolicy:
    cfg = RemoteConfig(servers=tuple(urls), protocol="vla-eval", pool=PoolConfig(**pool))
    return RemotePolicy(cfg)


class Recorder(ModelServer):
    """A vla-eval ModelServer that logs what arrives and answers the instruction as text."""

    def __init__(self, wants_observation: bool = False):
        self.wants_observation = wants_observation
        self.events: list[tuple[str, str, object]] = []  # (kind, session, payload)

    def get_observation_params(self):
        return {"rtnav_observation": True} if self.wants_observation else {}

    async def on_episode_start(self, config, ctx):
        self.events.append(("start", ctx.session_id, config))

    async def on_episode_end(self, result, ctx):
        self.events.append(("end", ctx.session_id, result))

    async def on_observation(self, obs, ctx):
        self.events.append(("obs", ctx.session_id, obs))
        await ctx.send_action({"text": obs["instruction"]})

    def of(self, kind):
        return [(s, p) for k, s, p in self.events if k == kind]


def test_served_oracle_matches_the_in_process_oracle():
    b = 4
    obs = observation(b)
    oracle = OracleExpert()
    _, local = jax.jit(oracle.act)(
        oracle.init(b, jax.random.PRNGKey(0)), obs, jax.random.PRNGKey(1)
    )
    with BackgroundServer(PolicyModelServer(OracleExpert(), max_batch_size=1)) as url:
        with remote([url]) as pol:
            d = pol.decide(obs, ["follow the path"] * b, key=jax.random.PRNGKey(1))
    np.testing.assert_array_equal(d.kind, np.asarray(local.kind))
    np.testing.assert_array_equal(d.chunks, np.asarray(local.chunks))
    assert (d.reason == Reason.PARSE_OK).all() and not d.infra_failed.any()
    assert d.text == [format_action(k, c) for k, c in zip(d.kind, d.chunks, strict=True)]


def test_sessions_legs_and_observation_schema():
    rec = Recorder()
    frames = np.zeros((2, 16, 2, 24, 3), np.uint8)  # flat colours: JPEG keeps them closely
    frames[:, :, 0] = (200, 40, 40)
    frames[:, :, 1] = (30, 60, 210)
    texts = [format_action(LEFT, 2), format_action(RIGHT, 3)]
    with BackgroundServer(rec) as url, remote([url]) as pol:
        first = pol.decide(observation(2, 0), texts, [None, "[hint]"], frames, row_ids=[5, 9])
        pol.decide(observation(2, 1), texts, None, frames, row_ids=[5, 9])
        pol.decide(observation(2, 0, phase=2), texts, None, None, row_ids=[5, 9])  # new legs
        pol.end_rows([5], [{"success": True}])
        pol.decide(observation(1, 3, phase=2), texts[1:], None, None, row_ids=[9])
    np.testing.assert_array_equal(first.kind, [LEFT, RIGHT])
    np.testing.assert_array_equal(first.chunks, [2, 3])
    starts = rec.of("start")
    assert len(starts) == 4  # two rows x two legs, on one session per row
    sessions = {s for s, _ in starts}
    assert sessions == {s for s, _ in rec.of("obs")} and len(sessions) == 2
    tasks = sorted((p["task"]["row_id"], p["task"]["phase"]) for _, p in starts)
    assert tasks == [(5, "outbound"), (5, "return"), (9, "outbound"), (9, "return")]
    ends = [p for _, p in rec.of("end")]
    # Two leg changes, end_rows of row 5, and the server's own cleanup of row 9 at close.
    assert {"success": True} in ends and ends.count({}) == 3
    obs = [p for _, p in rec.of("obs")]
    assert len(obs) == 7
    o = next(p for p in obs if p["hint"] == "[hint]")
    assert o["task_description"] == f"{texts[1]} [hint]" and o["instruction"] == texts[1]
    assert o["prompt"].count("<image>") == 8 and o["leg_step"] == 0 and o["phase"] == "outbound"
    assert o["images"]["front"].shape == (16, 24, 3) and o["images"]["front"].dtype == np.uint8
    assert len(o["history"]) == 7 and (o["history"][0] == 0).all()  # padded in front, black
    assert np.abs(o["images"]["front"].astype(int) - frames[1, :, 1]).mean() < 4
    assert np.abs(o["history"][-1].astype(int) - frames[1, :, 0]).mean() < 4
    assert all("rtnav_observation" not in p for p in obs)  # this server did not ask
    assert obs[-1]["images"] == {} and obs[-1]["history"] == []


def test_privileged_row_only_to_servers_that_ask():
    rec = Recorder(wants_observation=True)
    obs = observation(2, 0)
    with BackgroundServer(rec) as url, remote([url]) as pol:
        pol.decide(obs, ["stop", "stop"], key=jax.random.split(jax.random.PRNGKey(7), 2))
    sent = [p for _, p in rec.of("obs")]
    by_yaw = sorted(sent, key=lambda p: float(p["rtnav_observation"]["pose"][2]))
    for i, p in enumerate(by_yaw):
        row = p["rtnav_observation"]
        np.testing.assert_array_equal(row["pose"], obs.pose[i])
        np.testing.assert_array_equal(row["path"], obs.path[i])
        assert row["phase"].dtype == np.int32 and row["path_mask"].dtype == bool
        want = jax.random.split(jax.random.PRNGKey(7), 2)[i]  # each row its own key
        np.testing.assert_array_equal(p["rtnav_key"], np.asarray(want))


@struct.dataclass
class _RowState:
    leg_step: jax.Array


class DicePolicy:
    """Draws every action from the row's own key: tells whether each row's key arrives."""

    name, jittable, needs_rgb = "dice", True, False

    def init(self, batch, key):
        return _RowState(jnp.zeros((batch,), jnp.int32))

    def reset(self, state, rows, key):
        return state

    def act(self, state, obs, key):
        keys = row_keys.per_row(key, obs.leg_step.shape[0])
        kind = jax.vmap(lambda k: jax.random.randint(k, (), 0, 3))(keys).astype(jnp.int32)
        return state, Action(kind=kind, chunks=jnp.ones_like(kind) + (obs.leg_step % 3))


def test_served_policies_decide_from_each_rows_key():
    b, rows = 12, list(range(40, 52))
    obs = observation(b, leg_step=1)
    keys = jax.random.split(jax.random.PRNGKey(5), b)
    with BackgroundServer(PolicyModelServer(DicePolicy(), max_batch_size=4)) as url:
        with remote([url]) as pol:
            d = pol.decide(obs, ["go"] * b, key=keys, row_ids=rows)
            again = pol.decide(obs, ["go"] * b, key=keys, row_ids=rows)
            other = pol.decide(obs, ["go"] * b, key=keys[::-1], row_ids=rows)
            one = pol.decide(obs, ["go"] * b, key=jax.random.PRNGKey(5), row_ids=rows)
    # What the policy draws in process from these per-row keys, however the server batched
    # the concurrent sessions.
    _, want = DicePolicy().act(_RowState(jnp.zeros((b,), jnp.int32)), obs, keys)
    np.testing.assert_array_equal(d.kind, np.asarray(want.kind))
    np.testing.assert_array_equal(d.chunks, 2)
    np.testing.assert_array_equal(again.kind, d.kind)
    assert (other.kind != d.kind).any()
    # One key for the sub-batch: each row gets it folded with its row id.
    folded = row_keys.fold_rows(jnp.broadcast_to(jax.random.PRNGKey(5), (b, 2)), jnp.array(rows))
    _, want_one = DicePolicy().act(_RowState(jnp.zeros((b,), jnp.int32)), obs, folded)
    np.testing.assert_array_equal(one.kind, np.asarray(want_one.kind))


def test_served_surrogate_matches_the_documented_derivation():
    b, rows = 4, [20, 21, 22, 23]
    obs = observation(b, leg_step=3, phase=2)
    keys = jax.random.split(jax.random.PRNGKey(3), b)
    server = PolicyModelServer(SurrogatePolicy(), max_batch_size=1)  # one compiled shape
    with BackgroundServer(server) as url, remote([url]) as pol:
        d = pol.decide(obs, ["go"] * b, key=keys, row_ids=rows)
    check_actions(d.kind, d.chunks)
    assert not d.infra_failed.any()
    # Each row decided directly, batch 1: a state drawn from the row's salted key, then act
    # with the row's key.
    for i in range(b):
        row = jax.tree.map(lambda x, i=i: x[i : i + 1], obs)
        _, a = server._act(server._fresh_state(keys[i]), row, keys[i][None])
        assert (d.kind[i], d.chunks[i]) == (int(a.kind[0]), int(a.chunks[0]))


def test_failover_moves_rows_and_restarts_their_sessions():
    recs = [Recorder(), Recorder()]
    servers = [BackgroundServer(r) for r in recs]
    urls = [s.start() for s in servers]
    texts = [format_action(LEFT, 1)] * 4
    try:
        with remote(urls, retry_backoff_s=0.0, revive_after_s=60.0) as pol:
            d1 = pol.decide(observation(4, 0), texts)
            assert sorted(d1.server.tolist()) == [0, 0, 1, 1]
            d2 = pol.decide(observation(4, 1), texts)
            np.testing.assert_array_equal(d2.server, d1.server)  # sticky sessions
            servers[0].stop()
            d3 = pol.decide(observation(4, 2), texts)
    finally:
        for s in servers:
            s.stop()
    assert not d3.infra_failed.any() and (d3.server == 1).all()
    assert (d3.kind == LEFT).all()
    moved = (d1.server == 0).sum()
    # Rows in flight on the stopped server failed once; rows still waiting for it went
    # straight to the live server once it was marked dead.
    assert set(d3.attempts[d1.server == 0].tolist()) <= {1, 2} and d3.attempts.max() == 2
    assert (d3.attempts[d1.server == 1] == 1).all()
    # The moved rows began a session on server 1 mid-leg: EPISODE_START before their decision.
    assert len(recs[1].of("start")) == 2 + moved


class RawServer:
    """A WebSocket server that greets like vla-eval, then answers observations with `reply`."""

    def __init__(self, reply):
        from websockets.asyncio.server import serve

        self.reply = reply
        self.loop = asyncio.new_event_loop()
        ready = threading.Event()

        async def main():
            self.server = await serve(self.handle, "127.0.0.1", 0, max_size=None)
            self.port = self.server.sockets[0].getsockname()[1]
            ready.set()
            await self.server.serve_forever()

        self.thread = threading.Thread(target=self.loop.run_until_complete, args=(main(),))
        self.thread.daemon = True
        self.thread.start()
        ready.wait(10)
        self.url = f"ws://127.0.0.1:{self.port}"

    async def handle(self, ws):
        async for data in ws:
            msg = m.unpack_message(data)
            if msg.type == m.MessageType.HELLO:
                hello = m.Message(m.MessageType.HELLO, m.make_hello_payload(), seq=msg.seq)
                await ws.send(m.pack_message(hello))
            elif msg.type == m.MessageType.OBSERVATION and self.reply is not None:
                await ws.send(self.reply(msg.seq))

    def close(self):
        self.loop.call_soon_threadsafe(self.server.close)
        self.thread.join(10)


def _action(payload):
    return lambda seq: m.pack_message(m.Message(m.MessageType.ACTION, payload, seq=seq))


@pytest.mark.parametrize(
    "reply, reason",
    [
        (lambda seq: b"\xc1 not msgpack", RemoteReason.REPLY_MALFORMED),
        (lambda seq: "a text frame", RemoteReason.REPLY_MALFORMED),
        (_action({}), RemoteReason.REPLY_MALFORMED),
        (_action({"text": 42}), RemoteReason.REPLY_MALFORMED),
        (_action({"text": "x" * (2 << 20)}), RemoteReason.REPLY_OVERSIZED),
        (_action({"text": "nothing useful"}), Reason.PARSE_FALLBACK),
        (_action({"kind": 9, "chunks": 1}), RemoteReason.REPLY_MALFORMED),
        (_action({"kind": 2, "chunks": 3, "text": "ignored"}), Reason.PARSE_OK),
    ],
)
def test_unusable_vla_eval_replies(reply, reason):
    server = RawServer(reply)
    try:
        with remote([server.url]) as pol:
            d = pol.decide(observation(1), ["go"])
    finally:
        server.close()
    assert not d.infra_failed[0] and d.reason[0] == int(reason)
    if reason != Reason.PARSE_OK:
        assert (d.kind[0], d.chunks[0]) == (0, 1)  # NaVILA's fallback: forward 25 cm
    else:
        assert (d.kind[0], d.chunks[0]) == (RIGHT, 3)


def test_server_errors_are_retried_then_infrastructure_failures():
    def error(seq):
        return m.pack_message(m.Message(m.MessageType.ERROR, {"error": "boom"}, seq=seq))

    server = RawServer(error)
    try:
        with remote([server.url], max_attempts=2, retry_backoff_s=0.0) as pol:
            d = pol.decide(observation(2), ["go", "go"])
            assert pol.health()[0]["alive"]  # it answered: alive, but no action
    finally:
        server.close()
    assert d.infra_failed.all() and (d.reason == RemoteReason.SERVER_ERROR).all()
    assert (d.attempts == 2).all() and "boom" in d.detail[0]


class _Drop(Exception):
    """Raised by a RawServer reply to close the session instead of answering."""


def _drop(seq):
    raise _Drop


def test_vla_eval_infrastructure_failures_are_told_apart():
    """Nothing listening: UNREACHABLE; a session that never answers: TIMEOUT; a server
    closing the session instead of answering: DISCONNECTED."""
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        free = f"ws://127.0.0.1:{sock.getsockname()[1]}"
    cfg = dict(max_attempts=2, retry_backoff_s=0.0, revive_after_s=0.01, request_timeout_s=0.5)
    with remote([free], **cfg) as pol:
        d = pol.decide(observation(1), ["go"])
    assert d.infra_failed[0] and d.reason[0] == RemoteReason.UNREACHABLE, d.detail

    silent = RawServer(None)  # greets, then never answers an observation
    dropper = RawServer(_drop)
    try:
        for server, want in ((silent, RemoteReason.TIMEOUT), (dropper, RemoteReason.DISCONNECTED)):
            with remote([server.url], **cfg) as pol:
                d = pol.decide(observation(1), ["go"])
            assert d.infra_failed[0] and d.reason[0] == int(want), (want, d.detail)
            assert Reason(int(d.reason[0])).name == "REMOTE_" + want.name
    finally:
        silent.close()
        dropper.close()


def test_serve_policy_cli_rejects_bad_options():
    runner = CliRunner()
    bad = runner.invoke(app, ["serve-policy", "--policy", "gpt"])
    assert bad.exit_code == 2 and "unknown policy" in bad.output
    bad = runner.invoke(app, ["serve-policy", "--port", "70000"])
    assert bad.exit_code == 2 and "port" in bad.output


def test_policy_protocol_act_carries_row_ids_in_its_state():
    rec = Recorder()
    key = jax.random.PRNGKey(0)
    texts = [format_action(LEFT, k % 3 + 1) for k in range(6)]
    with BackgroundServer(rec) as url, remote([url]) as pol:
        assert pol.jittable is False and pol.needs_rgb
        state = pol.reset(pol.init(6, key), jnp.ones((6,), bool), key)
        sub = jax.tree.map(lambda x: x[jnp.array([4, 1])], state)  # the runner's sub-batch
        obs = jax.tree.map(jnp.asarray, observation(2))
        new, action = pol.act(sub, obs, key, instructions=[texts[4], texts[1]])
    np.testing.assert_array_equal(new.row_id, [4, 1])
    np.testing.assert_array_equal(action.kind, [LEFT, LEFT])
    np.testing.assert_array_equal(action.chunks, [2, 2])
    assert action.reason.dtype == jnp.int32 and action.infra_failed.dtype == bool
    assert sorted(p["task"]["row_id"] for _, p in rec.of("start")) == [1, 4]
