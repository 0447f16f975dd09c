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
A log cut mid-write is still read: when its last line has no line end and does not parse, that
line is dropped with a `CarmenPartialLineWarning` (a malformed line anywhere else is refused).
A truncated or corrupt gzip stream, or a file that cannot be read, raises `CarmenFormatError`
naming the file and what is wrong.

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
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FLASER_EXTRA = 9  # x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_timestamp
ODOM_FIELDS = 10  # ODOM x y theta tv rv accel ipc_timestamp hostname logger_timestamp
_RECORD = re.compile(r"[A-Z][A-Z0-9_]*\Z")
_PARSED = ("FLASER", "ODOM")  # record types read; a cut last line may end inside their name


class CarmenFormatError(ValueError):
    """A malformed line (the message starts with 'file:line:'), or an unreadable, truncated or
    corrupt file (the message starts with 'file:')."""


class CarmenPartialLineWarning(UserWarning):
    """The log's last line was cut mid-write (no line end, does not parse) and was dropped."""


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
    used (None: none); skipped: record type -> lines skipped; partial_line: see the module
    docstring.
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
    partial_line: int | None = None
    """1-based number of a last line dropped as cut mid-write, or None."""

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


def _read_lines(path: Path):
    """(line number, text) of every line; CarmenFormatError for a file that cannot be read
    to its end (truncated or corrupt gzip, I/O error)."""
    try:
        with _open_text(path) as f:
            yield from enumerate(f, start=1)
    except EOFError:
        raise CarmenFormatError(
            f"{path}: truncated gzip file (the compressed stream ends before its end marker; "
            "the file is incomplete)"
        ) from None
    except (gzip.BadGzipFile, zlib.error) as err:
        raise CarmenFormatError(f"{path}: corrupt gzip data ({err})") from None
    except OSError as err:
        raise CarmenFormatError(f"{path}: cannot read: {err.strerror or err}") from None


def read_carmen(path: str | Path, config: ReaderConfig = ReaderConfig()) -> CarmenLog:
    """Reads the FLASER and ODOM records of a CARMEN log (.log or .log.gz)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such log file: {path}")
    ranges, rest, lines, odom = [], [], [], []
    skipped: dict[str, int] = {}
    beams: int | None = None
    partial: int | None = None
    for lineno, text in _read_lines(path):
        tok = text.split()
        if not tok or tok[0].startswith("#"):
            continue
        where = f"{path}:{lineno}"
        kind = tok[0]
        try:
            if kind == "FLASER":
                n, r, x = _parse_flaser(tok, where, beams)
            elif kind == "ODOM":
                o = _parse_odom(tok, where)
            elif not _RECORD.match(kind):
                raise CarmenFormatError(f"{where}: not a CARMEN record: {text.strip()[:40]!r}")
            elif not text.endswith("\n") and any(k.startswith(kind) for k in _PARSED):
                raise CarmenFormatError(f"{where}: {kind!r} is a cut record type")
        except CarmenFormatError as err:
            if text.endswith("\n"):
                raise
            # Only the last line can lack its line end: a log cut mid-write. Drop the line.
            partial = lineno
            warnings.warn(
                f"{where}: last line is incomplete (the log was cut mid-write), dropped: "
                f"{str(err).removeprefix(where + ': ')}",
                CarmenPartialLineWarning,
                stacklevel=2,
            )
            continue
        if kind == "FLASER":
            beams = n
            ranges.append(r)
            rest.append(x)
            lines.append(lineno)
        elif kind == "ODOM":
            odom.append(o)
        else:
            skipped[kind] = skipped.get(kind, 0) + 1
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
        no_return=marker, config=config, skipped=skipped, partial_line=partial,
    )  # fmt: skip
