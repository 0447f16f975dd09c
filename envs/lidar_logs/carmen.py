"""Reader of CARMEN 2-D laser logs (.log or gzip-compressed .log.gz).

Records, one a line, whitespace separated:
  FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_timestamp
  ODOM x y theta tv rv accel ipc_timestamp hostname logger_timestamp
FLASER: n range readings in metres, then the laser pose (in the logs of corrected poses: the
corrected pose) and the odometry pose (x m, y m, theta rad). Reading i points at
first_beam + i * fov / n in the laser frame, counter-clockwise; the defaults (fov 180 deg,
first beam -fov/2) give -90 + i deg for n = 180, the convention of the public corrected logs
(intel, aces, infinite-corridor). Lines starting with '#' and records of any other type (PARAM,
NEFF, SYNC, RLASER, TRUEPOS, ...) are skipped and counted; a FLASER or ODOM record with the wrong
number of fields, a non-numeric or non-finite value, or a beam count unlike the file's first
scan, and a line that is no record at all, raise `CarmenFormatError` naming the file and line.

No return: a reading at or above the no-return threshold, or at or below `min_range`, is not a
return. `no_return="auto"` takes the file's largest reading as the marker when it occurs at
least `marker_min_count` times and in at least `marker_min_fraction` of all readings (intel:
81.83, 4,172 times; aces: 50, 620 times; a real far return does not repeat to the centimetre
across scans, so infinite-corridor, whose maximum 51.16 occurs twice, has no marker); a number
sets the threshold; None: every positive reading is a return.
"""

from __future__ import annotations

import gzip
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FLASER_EXTRA = 9  # x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_timestamp
ODOM_FIELDS = 10  # ODOM x y theta tv rv accel ipc_timestamp hostname logger_timestamp
_RECORD = re.compile(r"[A-Z][A-Z0-9_]*\Z")


class CarmenFormatError(ValueError):
    """A malformed line; the message starts with 'file:line:'."""


@dataclass(frozen=True)
class ReaderConfig:
    """How readings are turned into beams and returns. Angles in degrees, ranges in metres."""

    fov_deg: float = 180.0
    """Field of view spanned by the n readings (beam spacing fov / n)."""
    first_beam_deg: float | None = None
    """Angle of reading 0; None: -fov / 2."""
    no_return: float | str | None = "auto"
    """'auto' (detect the marker), a threshold (readings >= it are no returns) or None."""
    marker_min_fraction: float = 1e-3
    """'auto': the largest reading is a marker when at least this fraction of readings ..."""
    marker_min_count: int = 10
    """... and at least this many readings have it."""
    min_range: float = 0.0
    """Readings at or below this are no returns (0 is a no-return in many loggers)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.fov_deg <= 360.0:
            raise ValueError(f"ReaderConfig.fov_deg must be in (0, 360], got {self.fov_deg}")
        if isinstance(self.no_return, str) and self.no_return != "auto":
            raise ValueError(f"ReaderConfig.no_return must be 'auto', a number or None, got "
                             f"{self.no_return!r}")  # fmt: skip
        if isinstance(self.no_return, int | float) and not self.no_return > 0:
            raise ValueError(f"ReaderConfig.no_return must be > 0, got {self.no_return}")
        if not 0.0 < self.marker_min_fraction <= 1.0 or self.marker_min_count < 1:
            raise ValueError(
                "ReaderConfig needs marker_min_fraction in (0, 1], marker_min_count >= 1"
            )
        if self.min_range < 0:
            raise ValueError(f"ReaderConfig.min_range must be >= 0, got {self.min_range}")

    @property
    def first_beam(self) -> float:
        """Degrees."""
        return -self.fov_deg / 2 if self.first_beam_deg is None else self.first_beam_deg


@dataclass(frozen=True)
class OdomRecords:
    """ODOM records, in file order. pose: [M, 3] (x m, y m, theta rad); tv m/s, rv rad/s,
    accel m/s^2 and timestamps s: [M]."""

    pose: np.ndarray
    tv: np.ndarray
    rv: np.ndarray
    accel: np.ndarray
    timestamp: np.ndarray
    logger_timestamp: np.ndarray


@dataclass(frozen=True)
class CarmenLog:
    """The FLASER scans of a log, in file order (N scans of n readings).

    ranges: [N, n] metres as read; valid: [N, n] bool returns (see the module docstring);
    angles: [n] radians, laser frame, CCW; pose: [N, 3] laser pose (corrected pose in the
    corrected logs); odometry: [N, 3] the record's odometry pose; timestamp /
    logger_timestamp: [N] seconds; line: [N] 1-based line numbers; no_return: the threshold
    used (None: none); skipped: record type -> lines skipped.
    """

    path: str
    ranges: np.ndarray
    valid: np.ndarray
    angles: np.ndarray
    pose: np.ndarray
    odometry: np.ndarray
    timestamp: np.ndarray
    logger_timestamp: np.ndarray
    line: np.ndarray
    odom: OdomRecords
    no_return: float | None
    config: ReaderConfig
    skipped: dict[str, int] = field(default_factory=dict)

    @property
    def num_scans(self) -> int:
        return int(self.ranges.shape[0])

    @property
    def num_beams(self) -> int:
        return int(self.ranges.shape[1])

    @property
    def name(self) -> str:
        """File name without .log / .log.gz."""
        name = Path(self.path).name
        for suffix in (".gz", ".log"):
            name = name.removesuffix(suffix)
        return name


def beam_angles(num_beams: int, config: ReaderConfig = ReaderConfig()) -> np.ndarray:
    """[num_beams] radians: first_beam + i * fov / num_beams."""
    step = config.fov_deg / num_beams
    return np.deg2rad(config.first_beam + step * np.arange(num_beams, dtype=np.float64))


def _open_text(path: Path):
    with open(path, "rb") as f:
        magic = f.read(2)
    if magic == b"\x1f\x8b":
        return gzip.open(path, "rt", encoding="utf-8", errors="replace")
    return open(path, encoding="utf-8", errors="replace")


def _floats(tokens: list[str], where: str, what: str) -> list[float]:
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not _is_float(t))
        raise CarmenFormatError(f"{where}: {what}: {bad!r} is not a number") from None
    if not all(math.isfinite(v) for v in values):
        raise CarmenFormatError(f"{where}: {what}: non-finite value")
    return values


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def _parse_flaser(tok: list[str], where: str, beams: int | None):
    try:
        n = int(tok[1]) if len(tok) > 1 else -1
    except ValueError:
        raise CarmenFormatError(
            f"{where}: FLASER beam count {tok[1]!r} is not an integer"
        ) from None
    if n < 1:
        raise CarmenFormatError(f"{where}: FLASER needs a positive beam count, got {tok[1:2]}")
    if beams is not None and n != beams:
        raise CarmenFormatError(f"{where}: FLASER has {n} readings, the first scan had {beams}")
    want = 2 + n + FLASER_EXTRA
    if len(tok) != want:
        raise CarmenFormatError(
            f"{where}: FLASER with {n} readings needs {want} fields, got {len(tok)}"
        )
    ranges = _floats(tok[2 : 2 + n], where, "FLASER reading")
    rest = _floats(tok[2 + n : 2 + n + 6] + [tok[-3], tok[-1]], where, "FLASER pose/timestamp")
    return n, ranges, rest


def _parse_odom(tok: list[str], where: str) -> list[float]:
    if len(tok) != ODOM_FIELDS:
        raise CarmenFormatError(f"{where}: ODOM needs {ODOM_FIELDS} fields, got {len(tok)}")
    return _floats(tok[1:8] + [tok[9]], where, "ODOM value")


def detect_no_return(
    ranges: np.ndarray, min_fraction: float = 1e-3, min_count: int = 10
) -> float | None:
    """The no-return marker of readings [N, n]: their maximum if at least min_count and
    min_fraction of them equal it, else None."""
    if ranges.size == 0:
        return None
    top = float(np.max(ranges))
    count = int(np.sum(ranges == top))
    return top if count >= min_count and count / ranges.size >= min_fraction else None


def read_carmen(path: str | Path, config: ReaderConfig = ReaderConfig()) -> CarmenLog:
    """Reads the FLASER and ODOM records of a CARMEN log (.log or .log.gz)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such log file: {path}")
    ranges, rest, lines, odom = [], [], [], []
    skipped: dict[str, int] = {}
    beams: int | None = None
    with _open_text(path) as f:
        for lineno, text in enumerate(f, start=1):
            tok = text.split()
            if not tok or tok[0].startswith("#"):
                continue
            where = f"{path}:{lineno}"
            kind = tok[0]
            if kind == "FLASER":
                beams, r, x = _parse_flaser(tok, where, beams)
                ranges.append(r)
                rest.append(x)
                lines.append(lineno)
            elif kind == "ODOM":
                odom.append(_parse_odom(tok, where))
            elif _RECORD.match(kind):
                skipped[kind] = skipped.get(kind, 0) + 1
            else:
                raise CarmenFormatError(f"{where}: not a CARMEN record: {text.strip()[:40]!r}")
    if not ranges:
        raise CarmenFormatError(f"{path}: no FLASER records")
    r = np.asarray(ranges, np.float64)
    x = np.asarray(rest, np.float64).reshape(-1, 8)
    o = np.asarray(odom, np.float64).reshape(-1, 8)
    if config.no_return == "auto":
        marker = detect_no_return(r, config.marker_min_fraction, config.marker_min_count)
    else:
        marker = None if config.no_return is None else float(config.no_return)
    valid = r > config.min_range
    if marker is not None:
        valid &= r < marker
    return CarmenLog(
        path=str(path), ranges=r, valid=valid, angles=beam_angles(r.shape[1], config),
        pose=x[:, 0:3], odometry=x[:, 3:6], timestamp=x[:, 6], logger_timestamp=x[:, 7],
        line=np.asarray(lines, np.int64),
        odom=OdomRecords(pose=o[:, 0:3], tv=o[:, 3], rv=o[:, 4], accel=o[:, 5],
                         timestamp=o[:, 6], logger_timestamp=o[:, 7]),
        no_return=marker, config=config, skipped=skipped,
    )  # fmt: skip
