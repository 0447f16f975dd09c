"""VLN-CE R2R episode files: exact round trips, the Habitat frame, clear errors."""

from __future__ import annotations

import copy
import gzip
import json
import math
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rtnav.envs.episodes import Episode
from rtnav.envs.vlnce import (
    quaternion_to_yaw,
    read_vlnce,
    tokenize,
    write_vlnce,
    yaw_to_quaternion,
)

F32_PI = float(np.float32(math.pi))


def make(k: int, yaw: float, rng: np.random.Generator) -> Episode:
    path = np.cumsum(rng.normal(0.0, 1.0, (int(rng.integers(2, 12)), 2)), axis=0) + [3.0, -2.0]
    return Episode(
        episode_id=2 * k,
        trajectory_id=2 * k + 100,
        scene_id=f"rtnav/office/{k}",
        family="office",
        scene_seed=k,
        start=[path[0, 0], path[0, 1], yaw],
        goal=path[-1],
        path=path,
        geodesic_distance=float(rng.uniform(8, 20)),
        instruction=f"Walk forward {k} meters, turn left and stop next to the sofa.",
        reverse_instruction=f"Turn around and walk {k + 1} meters.",
        goal_radius=3.0,
    )


@pytest.fixture(scope="module")
def pool() -> list[Episode]:
    rng = np.random.default_rng(0)
    yaws = [0.0, math.pi / 2, -math.pi / 2, math.pi, -math.pi, F32_PI, 1e-7, -2.5]
    yaws += list(rng.uniform(-math.pi, math.pi, 200))
    return [make(k, y, rng) for k, y in enumerate(yaws)]


@pytest.mark.parametrize("suffix", [".json", ".json.gz"])
@pytest.mark.parametrize("convention", ["habitat", "rtnav"])
def test_round_trip_is_exact(tmp_path, pool, suffix, convention):
    path = write_vlnce(tmp_path / f"episodes{suffix}", pool, convention)
    back = read_vlnce(path, convention)
    assert len(back) == len(pool)
    for a, b in zip(pool, back, strict=True):
        assert a == b, (a.episode_id, a.start, b.start)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind


def test_yaw_is_wrapped_to_one_representative(pool):
    for ep in pool:
        assert -math.pi < float(ep.start[2]) <= math.pi
    # pi, -pi and float32(pi) all name the same heading and store the same float32.
    assert pool[3].start[2] == pool[4].start[2] == pool[5].start[2]


def test_habitat_frame_hand_computed(tmp_path):
    # Ours: start (1, 2), facing north (yaw pi/2); goal (4, -3). Habitat: y up, -z forward.
    ep = Episode(
        episode_id=4,
        trajectory_id=4,
        scene_id="s",
        family="office",
        scene_seed=0,
        start=[1.0, 2.0, math.pi / 2],
        goal=[4.0, -3.0],
        path=[[1.0, 2.0], [4.0, -3.0]],
        geodesic_distance=5.0,
        instruction="Go.",
    )
    doc = json.loads(write_vlnce(tmp_path / "e.json", [ep]).read_text())
    e = doc["episodes"][0]
    assert e["start_position"] == [1.0, 0.0, -2.0]
    assert e["goals"][0]["position"] == [4.0, 0.0, 3.0] and e["goals"][0]["radius"] == 3.0
    assert e["reference_path"] == [[1.0, 0.0, -2.0], [4.0, 0.0, 3.0]]
    # Facing north is facing habitat -z: no rotation at all.
    np.testing.assert_allclose(e["start_rotation"], [0.0, 0.0, 0.0, 1.0], atol=1e-7)
    # Facing east (yaw 0) is facing habitat +x; check with SciPy's rotation of (0, 0, -1).
    for yaw, forward in ((0.0, [1, 0, 0]), (math.pi, [-1, 0, 0]), (-math.pi / 2, [0, 0, 1])):
        q = yaw_to_quaternion(yaw, "habitat")
        np.testing.assert_allclose(Rotation.from_quat(q).apply([0, 0, -1]), forward, atol=1e-12)
        back = quaternion_to_yaw(q, "habitat")
        assert abs(math.remainder(back - yaw, 2 * math.pi)) < 1e-12


def test_reads_a_habitat_episode_with_tilt_and_height(tmp_path):
    # A quaternion with a little roll: the heading is taken from the forward axis.
    rot = Rotation.from_euler("YX", [30.0, 3.0], degrees=True)  # 30 deg about +y, small tilt
    doc = {
        "episodes": [
            {
                "episode_id": 17,
                "trajectory_id": 5,
                "scene_id": "mp3d/abc/abc.glb",
                "start_position": [2.0, 0.17, 1.0],
                "start_rotation": rot.as_quat().tolist(),
                "goals": [{"position": [-1.0, 0.17, -4.0], "radius": 3.0}],
                "reference_path": [[2.0, 0.17, 1.0], [0.0, 0.17, -2.0], [-1.0, 0.17, -4.0]],
                "instruction": {"instruction_text": "Walk ahead.", "instruction_tokens": [1, 2]},
                "info": {"geodesic_distance": 6.4},
            }
        ]
    }
    (tmp_path / "h.json").write_text(json.dumps(doc))
    (ep,) = read_vlnce(tmp_path / "h.json")
    np.testing.assert_allclose(ep.start[:2], [2.0, -1.0])
    np.testing.assert_allclose(ep.path, [[2.0, -1.0], [0.0, 2.0], [-1.0, 4.0]])
    np.testing.assert_allclose(ep.goal, [-1.0, 4.0])
    fwd = rot.apply([0, 0, -1])
    assert float(ep.start[2]) == pytest.approx(math.atan2(-fwd[2], fwd[0]), abs=1e-6)
    assert float(ep.start[2]) == pytest.approx(math.radians(120.0), abs=2e-3)
    assert ep.family == "" and ep.scene_seed == -1 and ep.reverse_instruction == ""
    assert ep.geodesic_distance == 6.4 and ep.trajectory_id == 5


def test_tokens_index_the_written_vocabulary(tmp_path, pool):
    doc = json.loads(gzip.decompress(write_vlnce(tmp_path / "e.json.gz", pool[:5]).read_bytes()))
    words = doc["instruction_vocab"]["word_list"]
    for e, ep in zip(doc["episodes"], pool[:5], strict=True):
        decoded = [words[t] for t in e["instruction"]["instruction_tokens"]]
        assert decoded == tokenize(ep.instruction)
    assert tokenize("Turn left, then stop.") == ["turn", "left", "then", "stop"]


def broken(doc: dict, edit) -> dict:
    doc = copy.deepcopy(doc)
    edit(doc["episodes"][1])
    return doc


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda e: e.pop("start_position"), "start_position"),
        (lambda e: e.__setitem__("start_position", [1.0, 2.0]), "start_position"),
        (lambda e: e.__setitem__("start_rotation", [0.0, 0.0, 0.0, 2.0]), "start_rotation"),
        (lambda e: e.__setitem__("start_rotation", "north"), "start_rotation"),
        (lambda e: e.__setitem__("goals", []), "goals"),
        (lambda e: e["goals"][0].pop("position"), "goals.position"),
        (lambda e: e["goals"][0].__setitem__("radius", -1.0), "goals.radius"),
        (lambda e: e.__setitem__("reference_path", [[0.0, 0.0, 0.0]]), "reference_path"),
        (lambda e: e["reference_path"].__setitem__(1, [0.0, "x", 0.0]), "reference_path"),
        (lambda e: e["instruction"].pop("instruction_text"), "instruction.instruction_text"),
        (lambda e: e.__setitem__("scene_id", 3), "scene_id"),
        (lambda e: e["info"].__setitem__("scene_seed", 1.5), "info.scene_seed"),
    ],
)
def test_malformed_episode_names_id_and_field(tmp_path, pool, edit, field):
    good = json.loads(write_vlnce(tmp_path / "ok.json", pool[:3]).read_text())
    (tmp_path / "bad.json").write_text(json.dumps(broken(good, edit)))
    with pytest.raises(
        ValueError, match=rf"^{re.escape(str(tmp_path / 'bad.json'))}: episode 2: field '{field}'"
    ):
        read_vlnce(tmp_path / "bad.json")


def test_bad_files_and_flags(tmp_path, pool):
    with pytest.raises(ValueError, match="unknown coordinate convention 'y-up'"):
        write_vlnce(tmp_path / "e.json", pool[:2], convention="y-up")
    with pytest.raises(ValueError, match="unknown coordinate convention"):
        read_vlnce(tmp_path / "e.json", convention="HABITAT")
    with pytest.raises(ValueError, match=r"must end in \.json or \.json\.gz"):
        write_vlnce(tmp_path / "e.txt", pool[:2])
    with pytest.raises(ValueError, match="duplicate episode_id 0"):
        write_vlnce(tmp_path / "e.json", [pool[0], pool[0]])
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="'episodes' list"):
        read_vlnce(tmp_path / "list.json")
    (tmp_path / "junk.json.gz").write_bytes(b"not gzip")
    with pytest.raises(ValueError, match="not a readable JSON episode file"):
        read_vlnce(tmp_path / "junk.json.gz")
    # A valid gzip header before damaged deflate data (zlib's error, not an OSError).
    data = gzip.compress(json.dumps({"episodes": []}).encode() * 20)
    (tmp_path / "deflate.json.gz").write_bytes(data[:10] + b"\xff" * 32)
    with pytest.raises(ValueError, match=r"deflate\.json\.gz: not a readable JSON episode file"):
        read_vlnce(tmp_path / "deflate.json.gz")
    deep = '{"episodes": ' + "[" * 100_000 + "]" * 100_000 + "}"
    (tmp_path / "deep.json").write_text(deep)
    with pytest.raises(ValueError, match=r"deep\.json: not a readable JSON .*recursion limit"):
        read_vlnce(tmp_path / "deep.json")
    missing_id = {"episodes": [{"scene_id": "s"}]}
    (tmp_path / "noid.json").write_text(json.dumps(missing_id))
    with pytest.raises(ValueError, match=r"episode #0 \(no episode_id\): field 'episode_id'"):
        read_vlnce(tmp_path / "noid.json")


def test_failed_write_leaves_the_old_file(tmp_path, pool):
    target = write_vlnce(tmp_path / "e.json", pool[:2])
    before = target.read_bytes()
    bad = Episode(**{**pool[2].__dict__, "geodesic_distance": float("nan")})
    with pytest.raises(ValueError):
        write_vlnce(target, [pool[0], bad])
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.json"]
