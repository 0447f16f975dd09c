"""Read and write VLN-CE R2R episode files (`.json` or `.json.gz`).

A file is `{"episodes": [...], "instruction_vocab": {"word_list": [...]}}`; each episode has
episode_id, trajectory_id, scene_id, start_position [x, y, z], start_rotation (unit quaternion
[x, y, z, w]), goals [{position, radius}], reference_path [[x, y, z], ...],
instruction {instruction_text, instruction_tokens} and info. Our extra fields (family,
scene_seed, reverse_instruction) and the geodesic distance travel in `info`, so writing our
episodes and reading them back gives equal Episodes.

Coordinate conventions (the `convention` argument; anything else is a ValueError):

| quantity        | ours (rtnav)                       | "habitat" file                        |
|-----------------|------------------------------------|---------------------------------------|
| axes            | x east, y north, z up              | x right, y up, -z forward             |
| position        | (x, y, z)                          | (hx, hy, hz) = (x, z, -y)             |
| ours from file  | (x, y, z) = (hx, -hz, hy)          |                                       |
| heading         | yaw CCW about +z from +x           | theta about +y; theta = 0 faces -z    |
| yaw <-> theta   | yaw = theta + pi/2                 | q = [0, sin(theta/2), 0, cos(theta/2)]|

A "rtnav" file stores our own coordinates, positions (x, y, z) as they are and
q = [0, 0, sin(yaw/2), cos(yaw/2)]. Reading takes the yaw of the agent's forward axis from any
unit quaternion (a small tilt is ignored); positions lose their height (our episodes are 2-D,
written at z = 0).
"""

from __future__ import annotations

import gzip
import json
import math
import os
import re
import tempfile
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rtnav.envs.episodes import Episode

CONVENTIONS = ("habitat", "rtnav")
_TOKEN = re.compile(r"[a-z0-9]+(?:['-][a-z0-9]+)*")
PAD, UNK = "<PAD>", "<UNK>"


def _check_convention(convention: str) -> None:
    if convention not in CONVENTIONS:
        raise ValueError(f"unknown coordinate convention {convention!r}; use one of {CONVENTIONS}")


def _check_suffix(path: Path) -> bool:
    """True for .json.gz, False for .json; anything else is a ValueError."""
    name = path.name.lower()
    if name.endswith(".json.gz"):
        return True
    if name.endswith(".json"):
        return False
    raise ValueError(f"episode file must end in .json or .json.gz: {path}")


def to_file_position(xy: np.ndarray, convention: str) -> np.ndarray:
    """Our positions xy [..., 2] (z = 0) -> file positions [..., 3] float64."""
    xy = np.asarray(xy, dtype=np.float64)
    zero = np.zeros(xy.shape[:-1])
    if convention == "habitat":
        return np.stack([xy[..., 0], zero, -xy[..., 1]], axis=-1) + 0.0  # + 0.0: no -0.0
    return np.stack([xy[..., 0], xy[..., 1], zero], axis=-1)


def from_file_position(p: np.ndarray, convention: str) -> np.ndarray:
    """File positions [..., 3] -> our (x, y, z) [..., 3] float64."""
    p = np.asarray(p, dtype=np.float64)
    if convention == "habitat":
        return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)
    return p.copy()


def yaw_to_quaternion(yaw: float, convention: str) -> list[float]:
    """Our yaw (rad) -> the file's start_rotation [x, y, z, w]."""
    if convention == "habitat":
        theta = float(yaw) - math.pi / 2.0
        return [0.0, math.sin(theta / 2.0), 0.0, math.cos(theta / 2.0)]
    return [0.0, 0.0, math.sin(float(yaw) / 2.0), math.cos(float(yaw) / 2.0)]


def quaternion_to_yaw(q: Sequence[float], convention: str) -> float:
    """The file's start_rotation [x, y, z, w] -> our yaw (rad) of the agent's forward axis."""
    x, y, z, w = (float(v) for v in q)
    if convention == "habitat":
        # Forward = R(q) (0, 0, -1) in Habitat; ours is (fx, -fz).
        fx = -2.0 * (x * z + w * y)
        fz = -(1.0 - 2.0 * (x * x + y * y))
        return math.atan2(-fz, fx)
    # Forward = R(q) (1, 0, 0).
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def tokenize(text: str) -> list[str]:
    """Lower-case word tokens of an instruction (punctuation dropped)."""
    return _TOKEN.findall(text.lower())


def _episode_json(ep: Episode, vocab: dict[str, int], convention: str) -> dict[str, Any]:
    pos = to_file_position(ep.start[:2], convention).tolist()
    return {
        "episode_id": int(ep.episode_id),
        "trajectory_id": int(ep.trajectory_id),
        "scene_id": ep.scene_id,
        "start_position": pos,
        "start_rotation": yaw_to_quaternion(float(ep.start[2]), convention),
        "goals": [
            {
                "position": to_file_position(ep.goal, convention).tolist(),
                "radius": float(ep.goal_radius),
            }
        ],
        "reference_path": to_file_position(ep.path, convention).tolist(),
        "instruction": {
            "instruction_text": ep.instruction,
            "instruction_tokens": [vocab[t] for t in tokenize(ep.instruction)],
        },
        "info": {
            "geodesic_distance": float(ep.geodesic_distance),
            "family": ep.family,
            "scene_seed": int(ep.scene_seed),
            "reverse_instruction": ep.reverse_instruction,
        },
    }


def write_vlnce(
    path: str | os.PathLike, episodes: Sequence[Episode], convention: str = "habitat"
) -> Path:
    """Write episodes to a VLN-CE R2R file atomically (temporary file, then os.replace).

    Returns the path written. Duplicate episode ids are a ValueError.
    """
    _check_convention(convention)
    path = Path(path)
    gz = _check_suffix(path)
    ids = [int(ep.episode_id) for ep in episodes]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise ValueError(f"duplicate episode_id {dup} in the episodes to write")
    words = sorted({t for ep in episodes for t in tokenize(ep.instruction)})
    word_list = [PAD, UNK, *words]
    vocab = {w: k for k, w in enumerate(word_list)}
    doc = {
        "episodes": [_episode_json(ep, vocab, convention) for ep in episodes],
        "instruction_vocab": {
            "word_list": word_list,
            "num_vocab": len(word_list),
            "PAD_INDEX": 0,
            "UNK_INDEX": 1,
        },
    }
    data = json.dumps(doc, allow_nan=False).encode("utf-8")
    if gz:
        data = gzip.compress(data, mtime=0)  # mtime 0: same episodes, same bytes
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


class _Fields:
    """Typed access to one episode's JSON object; errors name the episode and the field."""

    def __init__(self, obj: Any, index: int) -> None:
        if not isinstance(obj, dict):
            raise ValueError(f"episode #{index}: not a JSON object")
        self.obj = obj
        eid = obj.get("episode_id")
        self.name = f"episode {eid!r}" if eid is not None else f"episode #{index} (no episode_id)"

    def fail(self, field: str, why: str) -> ValueError:
        return ValueError(f"{self.name}: field {field!r} {why}")

    def get(self, field: str, default: Any = ..., obj: Any = None, parent: str = "") -> Any:
        """obj[field] (obj defaults to the episode); parent prefixes the field in errors."""
        src = self.obj if obj is None else obj
        if field not in src:
            if default is ...:
                raise self.fail(f"{parent}.{field}" if parent else field, "is missing")
            return default
        return src[field]

    def integer(self, field: str, value: Any = ...) -> int:
        v = self.get(field) if value is ... else value
        if isinstance(v, bool) or not isinstance(v, int):
            if isinstance(v, str) and re.fullmatch(r"-?\d+", v):
                return int(v)
            raise self.fail(field, f"must be an integer, got {v!r}")
        return v

    def number(self, field: str, v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(field, f"must be a finite number, got {v!r}")
        return float(v)

    def vector(self, field: str, v: Any, n: int) -> list[float]:
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(field, f"must be a list of {n} numbers, got {v!r}")
        return [self.number(field, x) for x in v]

    def text(self, field: str, v: Any) -> str:
        if not isinstance(v, str):
            raise self.fail(field, f"must be a string, got {v!r}")
        return v


def _parse_episode(obj: Any, index: int, convention: str) -> Episode:
    f = _Fields(obj, index)
    eid = f.integer("episode_id")
    traj = f.integer("trajectory_id", f.get("trajectory_id", eid))
    scene_id = f.text("scene_id", f.get("scene_id"))

    start = from_file_position(f.vector("start_position", f.get("start_position"), 3), convention)
    q = f.vector("start_rotation", f.get("start_rotation"), 4)
    if abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-3:
        raise f.fail("start_rotation", f"must be a unit quaternion [x, y, z, w], got {q!r}")
    yaw = quaternion_to_yaw(q, convention)

    goals = f.get("goals")
    if not isinstance(goals, list) or not goals or not isinstance(goals[0], dict):
        raise f.fail("goals", f"must be a non-empty list of {{position, radius}}, got {goals!r}")
    goal = from_file_position(
        f.vector("goals.position", f.get("position", obj=goals[0], parent="goals"), 3), convention
    )
    radius = f.number("goals.radius", f.get("radius", 3.0, obj=goals[0], parent="goals"))
    if radius <= 0:
        raise f.fail("goals.radius", f"must be positive, got {radius!r}")

    ref = f.get("reference_path")
    if not isinstance(ref, list) or len(ref) < 2:
        raise f.fail("reference_path", "must be a list of at least 2 [x, y, z] points")
    path = from_file_position(
        np.array([f.vector("reference_path", p, 3) for p in ref]), convention
    )[:, :2]

    instr = f.get("instruction")
    if not isinstance(instr, dict):
        raise f.fail("instruction", f"must be an object with instruction_text, got {instr!r}")
    text = f.text(
        "instruction.instruction_text", f.get("instruction_text", obj=instr, parent="instruction")
    )

    info = f.get("info", {})
    if not isinstance(info, dict):
        raise f.fail("info", f"must be an object, got {info!r}")
    geo = info.get("geodesic_distance")
    geodesic = (
        f.number("info.geodesic_distance", geo)
        if geo is not None
        else float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    )
    return Episode(
        episode_id=eid,
        trajectory_id=traj,
        scene_id=scene_id,
        family=f.text("info.family", info.get("family", "")),
        scene_seed=f.integer("info.scene_seed", info.get("scene_seed", -1)),
        start=np.array([start[0], start[1], yaw]),
        goal=goal[:2],
        path=path,
        geodesic_distance=geodesic,
        instruction=text,
        reverse_instruction=f.text("info.reverse_instruction", info.get("reverse_instruction", "")),
        goal_radius=radius,
    )


def read_vlnce(path: str | os.PathLike, convention: str = "habitat") -> list[Episode]:
    """Episodes of a VLN-CE R2R file, in our frame. Every error is a one-line ValueError that
    starts with the path: an unreadable file (damaged gzip or deflate data, not UTF-8, not
    JSON, nested deeper than the parser goes), or a malformed episode (its id and field)."""
    _check_convention(convention)
    path = Path(path)
    gz = _check_suffix(path)
    raw = path.read_bytes()
    try:
        doc = json.loads(gzip.decompress(raw) if gz else raw)
    except (OSError, EOFError, zlib.error, UnicodeDecodeError, json.JSONDecodeError) as e:
        # zlib.error: damaged deflate data behind a valid gzip header (not an OSError).
        raise ValueError(f"{path}: not a readable JSON episode file ({e})") from None
    except RecursionError:
        raise ValueError(
            f"{path}: not a readable JSON episode file (nested deeper than the JSON parser's "
            "recursion limit)"
        ) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("episodes"), list):
        raise ValueError(f"{path}: top level must be an object with an 'episodes' list")
    try:
        episodes = [_parse_episode(obj, k, convention) for k, obj in enumerate(doc["episodes"])]
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    ids = [ep.episode_id for ep in episodes]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise ValueError(f"{path}: duplicate episode_id {dup}")
    return episodes
