"""Fuzz tests of the file readers and the remote reply path: random and damaged inputs get a
clean rejection (the reader's documented error type, a ValueError for every one here) or a
correct result, never another exception; a damaged run directory keeps its intact batches.

Each property runs twice: a fast derandomised profile in the default suite and a long random
one under `pytest -m slow` (tests/rtnav/fuzz_inputs.py). A defect found in a reader owned
elsewhere is listed as a fuzz_inputs.KnownDefect (reported, with a strict xfail case that
starts failing once it is fixed), so the fuzz tests still fail on any other defect; none is
listed now: the defects found so far are fixed and pinned by
test_former_defects_are_one_line_errors.
"""

from __future__ import annotations

import asyncio
import gzip
import json
import shutil
import socket
import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtnav.envs.lidar_logs.carmen import CarmenFormatError, read_carmen
from rtnav.envs.lidar_logs.carmen_write import write_carmen
from tests.rtnav.fuzz_inputs import FAST, SLOW, damaged, mutated_json

# ---------------------------------------------------------------------------- CARMEN logs


def _carmen_bytes(gz: bool) -> bytes:
    rng = np.random.default_rng(0)
    n = 12
    pose = np.cumsum(rng.normal(0, 0.3, (n, 3)), axis=0)
    ranges = np.round(rng.uniform(0.5, 8.0, (n, 20)), 2)
    with tempfile.TemporaryDirectory() as tmp:
        path = write_carmen(
            Path(tmp) / ("a.log.gz" if gz else "a.log"), ranges, pose,
            odom_pose=pose[::3], odom_timestamp=100.0 + np.arange(4),
            params={"a": "b", "laser_front_laser_fov": "180", "laser_front_laser_resolution": "9"},
        )  # fmt: skip
        return path.read_bytes()


CARMEN_PLAIN = _carmen_bytes(False)
CARMEN_GZ = _carmen_bytes(True)


def _read_carmen_bytes(data: bytes, name: str):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_bytes(data)
        try:
            return read_carmen(path)
        except CarmenFormatError as err:
            assert str(err).startswith(str(path)), err  # names the file
            assert "\n" not in str(err)
            return None


def check_carmen_cut(cut: int) -> None:
    """A plain log cut at any byte keeps every whole line before the cut, exactly."""
    import warnings

    data = CARMEN_PLAIN[:cut]
    full = _read_carmen_bytes(CARMEN_PLAIN, "full.log")
    whole = [ln for ln in data.split(b"\n")[:-1] if ln.startswith(b"FLASER")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        log = _read_carmen_bytes(data, "cut.log")
    if not whole and log is None:
        return  # no whole scan: "no FLASER records"
    assert log is not None, f"cut at {cut} lost the log"
    assert log.num_scans in (len(whole), len(whole) + 1)
    np.testing.assert_array_equal(log.ranges[: len(whole)], full.ranges[: len(whole)])


def check_carmen_damaged(data: bytes, gz: bool) -> None:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _read_carmen_bytes(data, "d.log.gz" if gz else "d.log")


@settings(FAST, max_examples=60)
@given(st.integers(0, len(CARMEN_PLAIN)))
def test_carmen_cut_fast(cut):
    check_carmen_cut(cut)


@pytest.mark.slow
@settings(SLOW, max_examples=600)
@given(st.integers(0, len(CARMEN_PLAIN)))
def test_carmen_cut_slow(cut):
    check_carmen_cut(cut)


@settings(FAST, max_examples=60)
@given(st.booleans().flatmap(lambda gz: st.tuples(
    damaged(CARMEN_GZ if gz else CARMEN_PLAIN), st.just(gz))))  # fmt: skip
def test_carmen_damaged_fast(case):
    check_carmen_damaged(*case)


@pytest.mark.slow
@settings(SLOW, max_examples=1500)
@given(st.booleans().flatmap(lambda gz: st.tuples(
    damaged(CARMEN_GZ if gz else CARMEN_PLAIN), st.just(gz))))  # fmt: skip
def test_carmen_damaged_slow(case):
    check_carmen_damaged(*case)


# ---------------------------------------------------------------------------- VLN-CE episodes


def _vlnce_doc() -> dict:
    from rtnav.envs.episodes import scene_episodes
    from rtnav.envs.scenes import make_scene
    from rtnav.envs.vlnce import write_vlnce

    episodes = scene_episodes(make_scene("office", 0), 2, 0)
    with tempfile.TemporaryDirectory() as tmp:
        return json.loads(write_vlnce(Path(tmp) / "e.json", episodes).read_text())


VLNCE_DOC = _vlnce_doc()
VLNCE_TEXT = json.dumps(VLNCE_DOC).encode()


def check_vlnce(data: bytes, gz: bool) -> None:
    from rtnav.envs.vlnce import read_vlnce

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / ("e.json.gz" if gz else "e.json")
        path.write_bytes(data)
        try:
            read_vlnce(path)
        except ValueError as err:  # anything else is a defect
            assert str(err).startswith(str(path)), err  # names the file
            assert "\n" not in str(err).strip(), err


def _vlnce_inputs():
    as_bytes = st.one_of(
        damaged(VLNCE_TEXT),
        mutated_json(VLNCE_DOC).map(lambda d: json.dumps(d).encode()),
        st.binary(max_size=64),
    )
    return st.tuples(as_bytes, st.booleans()).flatmap(
        lambda c: st.one_of(
            st.just((gzip.compress(c[0]), True) if c[1] else (c[0], False)),
            damaged(gzip.compress(c[0])).map(lambda b: (b, True)),
        )
    )


@settings(FAST, max_examples=80)
@given(_vlnce_inputs())
def test_vlnce_fast(case):
    check_vlnce(*case)


@pytest.mark.slow
@settings(SLOW, max_examples=1500)
@given(_vlnce_inputs())
def test_vlnce_slow(case):
    check_vlnce(*case)


# ---------------------------------------------------------------------------- checkpoints


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def _damage_folder(draw, root: Path, json_files: tuple[str, ...] = ()) -> str:
    """Damage one file of a copied folder (bytes, JSON nodes, or delete it); says what."""
    rel = draw(st.sampled_from(_files(root)))
    path = root / rel
    op = draw(st.sampled_from(["bytes", "delete"] + (["json"] if rel in json_files else [])))
    if op == "delete":
        path.unlink()
    elif op == "json":
        path.write_text(json.dumps(draw(mutated_json(json.loads(path.read_text())))))
    else:
        path.write_bytes(draw(damaged(path.read_bytes())))
    return f"{op} {rel}"


def check_reliability_checkpoint(data) -> None:
    """A damaged checkpoint is a CheckpointError / SchemaMismatch (ValueErrors), or loads
    exactly the original arrays (damage to a file the model does not read)."""
    from rtnav.reliability.checkpoint import (
        DEFAULT_CHECKPOINT,
        array_digest,
        checkpoint_tree,
        load_reliability,
    )

    want = array_digest(checkpoint_tree(load_reliability(DEFAULT_CHECKPOINT)))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ckpt"
        shutil.copytree(DEFAULT_CHECKPOINT, root)
        what = _damage_folder(data.draw, root)
        try:
            model = load_reliability(root)
        except ValueError as err:
            assert "\n" not in str(err).strip(), (what, err)
            return
        assert array_digest(checkpoint_tree(model)) == want, f"{what}: damaged model loaded"


@settings(FAST, max_examples=12)
@given(st.data())
def test_reliability_checkpoint_fast(data):
    check_reliability_checkpoint(data)


@pytest.mark.slow
@settings(SLOW, max_examples=300)
@given(st.data())
def test_reliability_checkpoint_slow(data):
    check_reliability_checkpoint(data)


def _go2_params(policy) -> list[np.ndarray]:
    import jax

    return [np.asarray(x) for x in jax.tree_util.tree_leaves(policy.params)]


def check_go2_policy(data) -> None:
    """A damaged Go2 policy folder is a one-line ValueError / FileNotFoundError naming the
    folder or file, or loads the original weights (params are checksummed in network.json,
    so a flipped byte in a data file never loads as other weights)."""
    from rtnav.envs.go2 import policy_io

    src = policy_io.bundled_policy_dir()
    want = _go2_params(policy_io.load_policy(src))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "policy"
        shutil.copytree(src, root)
        what = _damage_folder(data.draw, root, json_files=(policy_io.NETWORK_JSON,))
        try:
            loaded = policy_io.load_policy(root)
        except (ValueError, FileNotFoundError) as err:
            assert str(root) in str(err) and "\n" not in str(err), (what, err)
            return
        except Exception as err:
            raise AssertionError(f"{what}: {type(err).__name__}: {err}") from err
    got = _go2_params(loaded)
    same = len(got) == len(want) and all(
        g.shape == w.shape and np.array_equal(g, w, equal_nan=True)
        for g, w in zip(got, want, strict=True)
    )
    assert same, f"{what}: loaded other weights"


@settings(FAST, max_examples=12)
@given(st.data())
def test_go2_policy_fast(data):
    check_go2_policy(data)


@pytest.mark.slow
@settings(SLOW, max_examples=300)
@given(st.data())
def test_go2_policy_slow(data):
    check_go2_policy(data)


# ---------------------------------------------------------------------------- run directories

CONFIG = {"test": "fuzz", "seed": 0}


def _batch_tables(index: int) -> tuple[dict, dict]:
    rng = np.random.default_rng(index)
    n, m = 3, 7
    episodes = {
        "batch": np.full(n, index, np.int32),
        "episode_id": np.arange(n, dtype=np.int64) + 10 * index,
        "configuration": np.array(["language_only"] * n),
        "outbound_success": rng.random(n) < 0.5,
        "return_distance": rng.random(n).astype(np.float32),
    }
    steps = {
        "batch": np.full(m, index, np.int32),
        "t": np.arange(m, dtype=np.int32),
        "x": rng.normal(size=m).astype(np.float32),
        "policy_reason": np.full(m, 10, np.int32),
    }
    return episodes, steps


def _make_run(root: Path, batches: int = 3):
    from rtnav.evaluation.results import RunDir

    rd = RunDir(root, CONFIG, resume=False)
    for i in range(batches):
        rd.commit_batch(i, *_batch_tables(i), {"episodes": 3})
    return rd


def _snapshot(root: Path) -> dict[str, bytes]:
    return {rel: (root / rel).read_bytes() for rel in _files(root)}


def check_run_dir(data) -> None:
    """Damage one file of a saved run: a resume either refuses in one line (a damaged
    manifest) having changed nothing, or keeps every intact batch byte for byte, names the
    damaged one with a reason and reruns it; reading the kept batches gives their tables."""
    from rtnav.evaluation.results import MANIFEST, TABLES, RunDir

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "run"
        rd = _make_run(root)
        files = rd.files()
        target = data.draw(
            st.one_of(
                st.tuples(st.sampled_from(TABLES), st.sampled_from(sorted(files))),
                st.just(("manifest", -1)),
            )
        )
        if target[0] == "manifest":
            path = root / MANIFEST
        else:
            path = root / target[0] / files[target[1]]
        before = path.read_bytes()
        op = data.draw(st.sampled_from(["bytes", "delete"]))
        if op == "delete":
            path.unlink()
        else:
            after = data.draw(damaged(before))
            if after == before:
                return
            path.write_bytes(after)
        snap = _snapshot(root)
        try:
            resumed = RunDir(root, CONFIG, resume=True)
        except ValueError as err:
            assert target[0] == "manifest", f"{target}: {err}"
            assert "\n" not in str(err).strip()
            assert _snapshot(root) == snap  # a refused resume changes nothing
            return
        if target[0] == "manifest":  # still a readable manifest of the same run
            return
        reasons = resumed.rerun_reasons()
        assert set(reasons) == {target[1]}, (target, reasons)
        assert f"{target[0]}/{files[target[1]]}" in reasons[target[1]]
        kept = resumed.clean()
        assert kept == set(files) - {target[1]}
        for rel, content in snap.items():
            if rel.startswith(TABLES) and rel != f"{target[0]}/{files[target[1]]}":
                assert (root / rel).read_bytes() == content, rel
        # The damaged batch reruns: its tables commit again, every batch reads back.
        resumed.commit_batch(target[1], *_batch_tables(target[1]), {"episodes": 3})
        assert RunDir(root, CONFIG, resume=True).clean() == set(files)
        got = resumed.episode_table()
        want = [_batch_tables(i)[0] for i in sorted(files)]
        for k in want[0]:
            np.testing.assert_array_equal(got[k], np.concatenate([w[k] for w in want]))


@settings(FAST, max_examples=40)
@given(st.data())
def test_run_dir_fast(data):
    check_run_dir(data)


@pytest.mark.slow
@settings(SLOW, max_examples=800)
@given(st.data())
def test_run_dir_slow(data):
    check_run_dir(data)


# ---------------------------------------------------------------------------- server replies


class _RawServer:
    """A NaVILA-protocol peer that answers each connection with `raw`, then closes."""

    def __init__(self):
        self.raw = b""
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.endpoint = f"127.0.0.1:{self.sock.getsockname()[1]}"
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        from rtnav.policies.remote.framing import recv_frame

        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            with conn:
                try:
                    recv_frame(conn, 1 << 26)
                    conn.sendall(self.raw)
                except OSError:
                    pass

    def close(self):
        self.sock.close()


def _framed(body: bytes) -> bytes:
    return len(body).to_bytes(8, "big") + body


NAVILA_REPLIES = st.one_of(
    st.binary(max_size=40),
    st.binary(max_size=200).map(_framed),
    st.text(max_size=60).map(lambda t: _framed(json.dumps(t).encode())),
    st.sampled_from(["move forward 50 cm", "turn left 30 degrees", "stop", "STOP."]).map(
        lambda t: _framed(json.dumps(t).encode())
    ),
    st.tuples(st.integers(0, 2**64 - 1), st.binary(max_size=40)).map(
        lambda c: c[0].to_bytes(8, "big") + c[1]  # a header that lies about the length
    ),
    damaged(_framed(json.dumps("move forward 75 cm").encode())),
)


def _check_decision(d, i: int = 0) -> None:
    from rtnav.policies.actions import STOP
    from rtnav.policies.remote.reasons import is_infrastructure
    from rtnav.policies.remote.reply import valid_action
    from rtnav.reason_codes import names_table

    kind, chunks, reason = int(d.kind[i]), int(d.chunks[i]), int(d.reason[i])
    assert reason in names_table(), reason
    assert bool(d.infra_failed[i]) == bool(is_infrastructure(reason))
    if d.infra_failed[i]:
        assert (kind, chunks) == (STOP, 0)
    else:
        assert valid_action(kind, chunks), (kind, chunks)


@pytest.fixture(scope="module")
def navila_peer():
    from rtnav.policies.remote.pool import PoolConfig
    from rtnav.policies.remote.remote_policy import RemoteConfig, RemotePolicy

    server = _RawServer()
    pool = PoolConfig(request_timeout_s=0.5, max_attempts=1, revive_after_s=0.01)
    policy = RemotePolicy(RemoteConfig(servers=(server.endpoint,), pool=pool))
    yield server, policy
    policy.close()
    server.close()


def check_navila_reply(peer, raw: bytes) -> None:
    """Whatever a NaVILA server sends back, the row gets a valid action with a named reason
    code (or is an infrastructure failure, with a placeholder never executed)."""
    from tests.rtnav.remote_fixtures import observation

    server, policy = peer
    server.raw = raw
    _check_decision(policy.decide(observation(1), ["go"]))


@settings(FAST, max_examples=50)
@given(raw=NAVILA_REPLIES)
def test_navila_replies_fast(navila_peer, raw):
    check_navila_reply(navila_peer, raw)


@pytest.mark.slow
@settings(SLOW, max_examples=800)
@given(raw=NAVILA_REPLIES)
def test_navila_replies_slow(navila_peer, raw):
    check_navila_reply(navila_peer, raw)


def _frame_reader_case(raw: bytes, limit: int) -> None:
    """read_frame on any byte stream: the announced body, or FrameTooLarge / IncompleteFrame."""
    from rtnav.policies.remote.framing import FrameTooLarge, IncompleteFrame, read_frame

    async def go():
        reader = asyncio.StreamReader()
        reader.feed_data(raw)
        reader.feed_eof()
        return await read_frame(reader, limit)

    try:
        body = asyncio.run(go())
    except (FrameTooLarge, IncompleteFrame):
        return
    assert body == raw[8 : 8 + int.from_bytes(raw[:8], "big")]


@settings(FAST, max_examples=100)
@given(NAVILA_REPLIES, st.integers(2, 1 << 12))
def test_frame_reader_fast(raw, limit):
    _frame_reader_case(raw, limit)


msgpack_leaf = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(), st.text(max_size=8),
    st.binary(max_size=8),
)  # fmt: skip
MSGPACK = st.recursive(
    msgpack_leaf,
    lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)


@st.composite
def vla_eval_messages(draw):
    """Raw WebSocket data a vla-eval server might send: garbage, text, any msgpack value,
    well-formed messages with random payloads and types."""
    import msgpack

    seq = draw(st.sampled_from([1, 2, "1", None]))
    kind = draw(st.sampled_from(["action", "error", "hello", "observation", "bogus", 3]))
    payload = draw(st.one_of(MSGPACK, st.fixed_dictionaries(
        {}, optional={"text": MSGPACK | st.text(max_size=20), "kind": MSGPACK | st.integers(-2, 6),
                      "chunks": MSGPACK | st.integers(-1, 4)})))  # fmt: skip
    message = {"type": kind, "payload": payload, "seq": seq, "timestamp": 0.0}
    return draw(
        st.one_of(
            st.binary(max_size=40),
            st.text(max_size=20),
            MSGPACK.map(lambda v: msgpack.packb(v)),
            st.just(msgpack.packb(message)),
            damaged(msgpack.packb(message)),
        )
    )


def check_vla_eval_reply(data) -> None:
    """A vla-eval session's reply path on arbitrary data: a RemoteReply whose action is
    valid, or the transport's own unusable / fault outcomes, never another exception."""
    pytest.importorskip("vla_eval")
    from rtnav.policies.remote.pool import ServerFault
    from rtnav.policies.remote.reply import reply_action, valid_action
    from rtnav.policies.remote.vla_eval_protocol import (
        _Session,
        _Unusable,
        reply_from_payload,
        require_vla_eval,
    )
    from rtnav.reason_codes import names_table

    class FakeSocket:
        def __init__(self, items):
            self.items = list(items)

        async def recv(self):
            if not self.items:
                raise TimeoutError("nothing more")  # the pool's timeout ends such a wait
            return self.items.pop(0)

    session = _Session(FakeSocket(data), require_vla_eval())

    async def go():
        msg = await session.reply(1)
        return reply_from_payload(msg.payload) if msg.type.value == "action" else None

    try:
        reply = asyncio.run(go())
    except (_Unusable, ServerFault, TimeoutError):
        return
    if reply is not None:
        kind, chunks, reason = reply_action(reply)
        assert valid_action(kind, chunks) and reason in names_table()


@settings(FAST, max_examples=100)
@given(st.lists(vla_eval_messages(), min_size=1, max_size=3))
def test_vla_eval_replies_fast(data):
    check_vla_eval_reply(data)


@pytest.mark.slow
@settings(SLOW, max_examples=3000)
@given(st.lists(vla_eval_messages(), min_size=1, max_size=3))
def test_vla_eval_replies_slow(data):
    check_vla_eval_reply(data)


# ---------------------------------------------------------------------------- former defects


def _go2_meta_without_key(tmp: Path) -> Path:
    from rtnav.envs.go2 import policy_io

    root = tmp / "policy"
    shutil.copytree(policy_io.bundled_policy_dir(), root)
    meta = json.loads((root / policy_io.NETWORK_JSON).read_text())
    del meta["hidden_layer_sizes"]
    (root / policy_io.NETWORK_JSON).write_text(json.dumps(meta))
    return root


def _go2_damaged_metadata(tmp: Path) -> Path:
    from rtnav.envs.go2 import policy_io

    root = tmp / "policy"
    shutil.copytree(policy_io.bundled_policy_dir(), root)
    (root / "params" / "_METADATA").write_bytes(b"{")
    return root


def _go2_flipped_data_byte(tmp: Path) -> Path:
    from rtnav.envs.go2 import policy_io

    root = tmp / "policy"
    shutil.copytree(policy_io.bundled_policy_dir(), root)
    data = max(
        (p for p in (root / "params").rglob("*") if p.is_file()), key=lambda p: p.stat().st_size
    )
    flipped = bytearray(data.read_bytes())
    flipped[len(flipped) // 2] ^= 0x10
    data.write_bytes(bytes(flipped))
    return root


def _vlnce_bad_deflate(tmp: Path) -> Path:
    path = tmp / "e.json.gz"
    path.write_bytes(gzip.compress(VLNCE_TEXT)[:10] + b"\xff" * 32)
    return path


def _vlnce_deep(tmp: Path) -> Path:
    path = tmp / "e.json"
    path.write_text('{"episodes": ' + "[" * 100_000 + "]" * 100_000 + "}")
    return path


@pytest.mark.parametrize(
    "make, read",
    [
        (_go2_meta_without_key, "go2"),
        (_go2_damaged_metadata, "go2"),
        (_go2_flipped_data_byte, "go2"),
        (_vlnce_bad_deflate, "vlnce"),
        (_vlnce_deep, "vlnce"),
    ],
)
def test_former_defects_are_one_line_errors(tmp_path, make, read):
    """Each defect the fuzz tests found (and since fixed) is a clean ValueError /
    FileNotFoundError of one line that names the file or folder."""
    path = make(tmp_path)
    if read == "go2":
        from rtnav.envs.go2.policy_io import load_policy as reader
    else:
        from rtnav.envs.vlnce import read_vlnce as reader
    try:
        reader(path)
    except (ValueError, FileNotFoundError) as err:
        assert str(path) in str(err) and "\n" not in str(err), err
        return
    except Exception as err:
        raise AssertionError(f"{type(err).__name__}: {err}") from err
    raise AssertionError(f"{path} was read")
