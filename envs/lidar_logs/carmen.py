"""Reader of CARMEN 2-D laser logs (.log or gzip-compressed .log.gz).

Records, one a line, whitespace separated (angles of the laser messages in radians, ranges and
positions in metres, poses x y theta):
  FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_timestamp
  ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy
      remission_mode n r_1 .. r_n m e_1 .. e_m laser_x laser_y laser_theta robot_x robot_y
      robot_theta tv rv forward_safety_dist side_safety_dist turn_axis ipc_timestamp hostname
      logger_timestamp
  RAWLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy
      remission_mode n r_1 .. r_n m e_1 .. e_m ipc_timestamp hostname logger_timestamp
  ODOM x y theta tv rv accel ipc_timestamp hostname logger_timestamp
  PARAM name value hostname timestamp
(the order CARMEN's logger writes and its log reader parses: the laser configuration first,
then the n ranges, then m remission values, m often 0; the field of view is the span from the
first beam to the last, so a 180-reading SICK scan at 1 deg says 179 deg).

Scans: the FLASER records, or, in a log without any, the ROBOTLASER1 records (front laser).
`pose` is the robot pose of a scan: FLASER's first pose (called the laser pose by CARMEN, but
the robot pose to which its map tools and GMapping add the laser's mounting offset; in the
public corrected logs the corrected pose), ROBOTLASER1's robot pose; `odometry` is FLASER's
second pose (ROBOTLASER1: its robot pose again). The laser sits `geometry.offset` metres ahead
of the robot (`robot_frontlaser_offset`); `sensor.scan_points` adds it where scan points are
made, so points and pose are in the robot frame (the public logs have offset 0.0).

Beam geometry: reading i points at first_beam + i * step (degrees, laser frame,
counter-clockwise, 0 straight ahead), resolved in this order (`LaserGeometry.source`):
1. "override": any of ReaderConfig.first_beam_deg / beam_step_deg / fov_deg / inclusive set.
   The step is beam_step_deg, else fov_deg / (n - 1) when inclusive, fov_deg / n otherwise
   (inclusive: the last beam at +fov/2; a missing fov or inclusive comes from the log's own
   geometry when it has one, else inclusive is False and the fov must be given); the first
   beam is first_beam_deg, else minus half the span (-(n - 1) * step / 2 inclusive,
   -n * step / 2 otherwise).
2. "ROBOTLASER1" / "RAWLASER1": start_angle and angular_resolution of the first such record with
   the scans' number of readings (every later one must agree), maximum_range as the range.
3. "PARAM": laser_front_laser_fov F and laser_front_laser_resolution r (degrees, CARMEN's laser
   module) together: step r, first beam -F/2, inclusive when (n - 1) r = F, one step short when
   n r = F (any other pair is refused); one of them alone adjusts the reading-count rule
   below (F replaces its 180 deg span, r its step).
4. "reading count" (the SICK LMS conventions of CARMEN's laser module): 180 or 360 readings:
   first beam -90 deg, step 180 / n (-90 .. +89 deg for 180, the convention of the public
   corrected logs, which gives the sharpest map of intel); 181 or 361 readings: -90 .. +90 deg
   inclusive, step 180 / (n - 1).
Any other count with neither message fields nor both PARAM keys (a 270, 541 or 1081-reading
scanner, say) is refused: ReaderConfig.first_beam_deg / beam_step_deg / fov_deg / inclusive
(`rtnav logs --first-beam --beam-step --fov --inclusive`) set it.
Offset: ReaderConfig.laser_offset, else PARAM robot_frontlaser_offset, else 0. Maximum range:
ReaderConfig.laser_max_range, else the laser message's maximum_range, else PARAM
robot_front_laser_max, else none; a reading at or above it is no return.

Lines starting with '#' and records of any other type (NEFF, SYNC, RLASER, ROBOTLASER2,
TRUEPOS, ...) are skipped and counted; PARAM lines are kept in `params` (a key this reader uses
with a non-numeric value, or set twice to different values, is refused). A scan, ODOM or laser
record with the wrong number of fields, a non-numeric or non-finite value, or a beam count
unlike the file's first scan, and a line that is no record at all, raise `CarmenFormatError`
naming the file and line. A log cut mid-write is still read: when its last line has no line
end and does not parse, that line is dropped with a `CarmenPartialLineWarning` (a malformed
line anywhere else is refused). A truncated or corrupt gzip stream, or a file that cannot be
read, raises `CarmenFormatError` naming the file and what is wrong.

No return: a reading at or above the no-return threshold or the laser's maximum range, or at
or below `min_range`, is not a return. `no_return="auto"` takes the file's largest reading as
the marker when it occurs at least `marker_min_count` times and in at least
`marker_min_fraction` of all readings (intel: 81.83, 4,172 times; aces: 50, 620 times; a real
far return does not repeat to the centimetre across scans, so infinite-corridor, whose maximum
51.16 occurs twice, has no marker); a number sets the threshold; None: every positive reading
is a return.
"""

from __future__ import annotations

import gzip
import math
import re
import warnings
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

FLASER_EXTRA = 9  # x y theta odom_x odom_y odom_theta ipc_timestamp hostname logger_timestamp
ODOM_FIELDS = 10  # ODOM x y theta tv rv accel ipc_timestamp hostname logger_timestamp
LASER_CONFIG = 7  # laser_type start_angle fov angular_resolution maximum_range accuracy mode
ROBOTLASER_EXTRA = 14  # laser pose, robot pose, tv rv fwd side turn_axis, timestamp host logger
RAWLASER_EXTRA = 3  # ipc_timestamp hostname logger_timestamp
_RECORD = re.compile(r"[A-Z][A-Z0-9_]*\Z")
_PARSED = ("FLASER", "ODOM", "ROBOTLASER1", "RAWLASER1", "PARAM")  # a cut line may end in them

COUNT_RULE = {180: False, 360: False, 181: True, 361: True}
"""Reading counts whose convention the count alone decides: n -> inclusive (a 180 deg span from
-90 deg; inclusive: the last beam at +90, else one step short of it)."""
PARAM_OFFSET = ("robot_frontlaser_offset",)
PARAM_MAX_RANGE = ("robot_front_laser_max",)
PARAM_RESOLUTION = ("laser_front_laser_resolution",)
PARAM_FOV = ("laser_front_laser_fov",)
PARAM_KEYS = PARAM_OFFSET + PARAM_MAX_RANGE + PARAM_RESOLUTION + PARAM_FOV
"""The PARAM keys read (CARMEN's robot and laser modules: metres, degrees)."""
OPTIONS = (
    "ReaderConfig.first_beam_deg / beam_step_deg / fov_deg / inclusive "
    "(rtnav logs --first-beam / --beam-step / --fov / --inclusive)"
)


class CarmenFormatError(ValueError):
    """A malformed line (the message starts with 'file:line:'), or an unreadable, truncated or
    corrupt file, or a beam convention that cannot be decided (the message starts with
    'file:')."""


class CarmenPartialLineWarning(UserWarning):
    """The log's last line was cut mid-write (no line end, does not parse) and was dropped."""


@dataclass(frozen=True)
class ReaderConfig:
    """How readings are turned into beams and returns. Angles in degrees, ranges in metres.
    The beam fields override the log's own convention (see the module docstring); None: the
    log's."""

    fov_deg: float | None = None
    """Field of view spanned by the readings (step fov / n, or fov / (n - 1) inclusive)."""
    first_beam_deg: float | None = None
    """Angle of reading 0; None: minus half the span."""
    beam_step_deg: float | None = None
    """Angle between readings; None: from fov_deg / inclusive or the log."""
    inclusive: bool | None = None
    """The last reading at +fov/2 (True) or one step short of it (False)."""
    laser_offset: float | None = None
    """m, the laser's forward mounting offset on the robot; None: PARAM robot_frontlaser_offset
    or 0."""
    laser_max_range: float | None = None
    """m, the laser's maximum range (readings at or above it are no returns); None: the log's
    (laser message or PARAM robot_front_laser_max) or none."""
    no_return: float | str | None = "auto"
    """'auto' (detect the marker), a threshold (readings >= it are no returns) or None."""
    marker_min_fraction: float = 1e-3
    """'auto': the largest reading is a marker when at least this fraction of readings ..."""
    marker_min_count: int = 10
    """... and at least this many readings have it."""
    min_range: float = 0.0
    """Readings at or below this are no returns (0 is a no-return in many loggers)."""

    def __post_init__(self) -> None:
        if self.fov_deg is not None and not 0.0 < self.fov_deg <= 360.0:
            raise ValueError(f"ReaderConfig.fov_deg must be in (0, 360], got {self.fov_deg}")
        if self.beam_step_deg is not None and not 0.0 < self.beam_step_deg <= 360.0:
            raise ValueError(
                f"ReaderConfig.beam_step_deg must be in (0, 360], got {self.beam_step_deg}"
            )
        if self.first_beam_deg is not None and not abs(self.first_beam_deg) <= 360.0:
            raise ValueError(
                f"ReaderConfig.first_beam_deg must be in [-360, 360], got {self.first_beam_deg}"
            )
        if self.laser_offset is not None and not math.isfinite(self.laser_offset):
            raise ValueError(f"ReaderConfig.laser_offset must be finite, got {self.laser_offset}")
        if self.laser_max_range is not None and not 0.0 < self.laser_max_range < math.inf:
            raise ValueError(
                f"ReaderConfig.laser_max_range must be > 0, got {self.laser_max_range}"
            )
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
    def overrides_beams(self) -> bool:
        return any(
            v is not None
            for v in (self.fov_deg, self.first_beam_deg, self.beam_step_deg, self.inclusive)
        )


@dataclass(frozen=True)
class LaserGeometry:
    """The resolved laser convention of a log: reading i at first_beam_deg + i * beam_step_deg
    (laser frame, CCW), the laser `offset` m ahead of the robot, readings at or above
    `max_range` m no returns (None: no such limit). The sources say where each came from:
    "override", "ROBOTLASER1", "RAWLASER1", "PARAM", "reading count" (offset and max range
    also "default": 0 / none)."""

    source: str
    num_beams: int
    first_beam_deg: float
    beam_step_deg: float
    offset: float = 0.0
    offset_source: str = "default"
    max_range: float | None = None
    max_range_source: str = "default"

    @property
    def last_beam_deg(self) -> float:
        return self.first_beam_deg + (self.num_beams - 1) * self.beam_step_deg

    def angles(self) -> np.ndarray:
        """[num_beams] radians."""
        i = np.arange(self.num_beams, dtype=np.float64)
        return np.deg2rad(self.first_beam_deg + self.beam_step_deg * i)

    def as_dict(self) -> dict:
        return dict(asdict(self), last_beam_deg=self.last_beam_deg)

    def describe(self) -> str:
        """One line: source, first / last beam, step, offset, max range."""
        top = "none" if self.max_range is None else f"{self.max_range:g} m"
        return (
            f"beams {self.first_beam_deg:g} .. {self.last_beam_deg:g} deg, step "
            f"{self.beam_step_deg:g} deg ({self.source}); laser offset {self.offset:g} m "
            f"({self.offset_source}); max range {top} ({self.max_range_source})"
        )


@dataclass(frozen=True)
class LaserMessage:
    """The configuration fields of a ROBOTLASER1 / RAWLASER1 record (radians, metres)."""

    kind: str
    line: int
    num_beams: int
    start_angle: float
    fov: float
    resolution: float
    maximum_range: float

    def same(self, other: LaserMessage) -> bool:
        a = (self.start_angle, self.fov, self.resolution, self.maximum_range)
        b = (other.start_angle, other.fov, other.resolution, other.maximum_range)
        close = (math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-9) for x, y in zip(a, b, strict=True))
        return all(close)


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
    """The scans of a log, in file order (N scans of n readings).

    ranges: [N, n] metres as read; valid: [N, n] bool returns (see the module docstring);
    angles: [n] radians, laser frame, CCW (`geometry.angles()`); pose: [N, 3] robot pose
    (corrected pose in the corrected logs); odometry: [N, 3] the record's odometry pose;
    timestamp / logger_timestamp: [N] seconds; line: [N] 1-based line numbers; no_return: the
    threshold used (None: none); geometry: the resolved laser convention; scan_record: the
    record type of the scans; params: PARAM name -> value (first value); skipped: record type
    -> lines skipped; partial_line: see the module docstring.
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
    geometry: LaserGeometry
    scan_record: str = "FLASER"
    params: dict[str, str] = field(default_factory=dict)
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


def _param(params: dict[str, str], keys: tuple[str, ...]) -> tuple[str, float] | None:
    for k in keys:
        if k in params:
            return k, float(params[k])
    return None


def _span_rule(n: int, config: ReaderConfig, inclusive: bool, fov: float) -> tuple[float, float]:
    """(first, step) of n readings spanning fov deg, inclusive or one step short."""
    step = config.beam_step_deg
    if step is None:
        step = fov / (n - 1) if inclusive and n > 1 else fov / n
    span = step * (n - 1 if inclusive else n)
    first = -span / 2 if config.first_beam_deg is None else config.first_beam_deg
    return first, step


def resolve_geometry(
    num_beams: int,
    config: ReaderConfig = ReaderConfig(),
    params: dict[str, str] | None = None,
    message: LaserMessage | None = None,
    where: str = "log",
) -> LaserGeometry:
    """The laser convention of n readings (module docstring); CarmenFormatError (one line,
    starting with `where`) when it cannot be decided. params: PARAM values (numeric for the
    keys in PARAM_KEYS); message: the log's ROBOTLASER1 / RAWLASER1 fields for these
    readings."""
    n = num_beams
    params = params or {}
    fov_p, res_p = _param(params, PARAM_FOV), _param(params, PARAM_RESOLUTION)
    base = None  # (source, first, step, inclusive, span)
    if message is not None:
        first, step = math.degrees(message.start_angle), math.degrees(message.resolution)
        fov = math.degrees(message.fov)  # CARMEN's: first to last beam
        base = (message.kind, first, step, math.isclose(fov, (n - 1) * step, rel_tol=1e-6), fov)
    elif fov_p and res_p:
        (kf, f), (kr, r) = fov_p, res_p
        if math.isclose((n - 1) * r, f, rel_tol=1e-6):
            base = ("PARAM", -f / 2, r, True, f)
        elif math.isclose(n * r, f, rel_tol=1e-6):
            base = ("PARAM", -f / 2, r, False, f)
        elif not config.overrides_beams:
            raise CarmenFormatError(
                f"{where}: PARAM {kf} {f:g} and {kr} {r:g} fit neither {n} readings "
                f"({n} x {r:g} deg) nor {n - 1} steps; set {OPTIONS}"
            )
    elif n in COUNT_RULE:
        inclusive = COUNT_RULE[n]
        steps = n - 1 if inclusive else n
        if res_p:
            step = res_p[1]
            fov = step * steps
        else:
            fov = 180.0 if fov_p is None else fov_p[1]
            step = fov / steps
        source = "PARAM" if fov_p or res_p else "reading count"
        base = (source, -fov / 2, step, inclusive, fov)
    if config.overrides_beams:
        inclusive = config.inclusive
        if inclusive is None:
            inclusive = base[3] if base else False
        fov = config.fov_deg if config.fov_deg is not None else (base[4] if base else None)
        if config.beam_step_deg is None and fov is None:
            raise CarmenFormatError(
                f"{where}: the beam step of {n} readings cannot be decided from the log; "
                "set ReaderConfig.beam_step_deg or fov_deg (rtnav logs --beam-step / --fov)"
            )
        if (
            config.beam_step_deg is None
            and config.fov_deg is None
            and config.inclusive is None
            and base is not None
        ):
            first, step = config.first_beam_deg, base[2]  # only the first beam overridden
        else:
            first, step = _span_rule(n, config, inclusive, fov if fov is not None else 0.0)
        source = "override"
    elif base is None:
        raise CarmenFormatError(
            f"{where}: cannot decide the beam angles of {n} readings (no ROBOTLASER1 / "
            f"RAWLASER1 fields, no PARAM laser_front_laser_fov with laser_front_laser_resolution;"
            f" the reading count decides only 180 / 181 / 360 / 361); set {OPTIONS}"
        )
    else:
        source, first, step = base[0], base[1], base[2]
    if step * (n - 1) > 360.0 + 1e-9:
        raise CarmenFormatError(
            f"{where}: {n} readings {step:g} deg apart span more than 360 deg; set {OPTIONS}"
        )
    if config.laser_offset is not None:
        offset, offset_source = float(config.laser_offset), "override"
    elif (got := _param(params, PARAM_OFFSET)) is not None:
        offset, offset_source = got[1], "PARAM"
    else:
        offset, offset_source = 0.0, "default"
    if config.laser_max_range is not None:
        top, top_source = float(config.laser_max_range), "override"
    elif message is not None and message.maximum_range > 0:
        top, top_source = float(message.maximum_range), message.kind
    elif (got := _param(params, PARAM_MAX_RANGE)) is not None and got[1] > 0:
        top, top_source = got[1], "PARAM"
    else:
        top, top_source = None, "default"
    return LaserGeometry(
        source=source, num_beams=n, first_beam_deg=float(first), beam_step_deg=float(step),
        offset=offset, offset_source=offset_source, max_range=top, max_range_source=top_source,
    )  # fmt: skip


def beam_angles(num_beams: int, config: ReaderConfig = ReaderConfig(), **kwargs) -> np.ndarray:
    """[num_beams] radians of `resolve_geometry(num_beams, config, **kwargs)`."""
    return resolve_geometry(num_beams, config, **kwargs).angles()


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


def _count(tok: list[str], i: int, where: str, kind: str, what: str, least: int) -> int:
    try:
        n = int(tok[i]) if len(tok) > i else -1
    except ValueError:
        raise CarmenFormatError(f"{where}: {kind} {what} {tok[i]!r} is not an integer") from None
    if n < least:
        raise CarmenFormatError(
            f"{where}: {kind} needs a {'positive' if least else 'non-negative'} {what}, "
            f"got {tok[i : i + 1]}"
        )
    return n


def _check_beams(n: int, beams: int | None, where: str, kind: str) -> None:
    if beams is not None and n != beams:
        raise CarmenFormatError(f"{where}: {kind} has {n} readings, the first scan had {beams}")


def _parse_flaser(tok: list[str], where: str, beams: int | None):
    n = _count(tok, 1, where, "FLASER", "beam count", 1)
    _check_beams(n, beams, where, "FLASER")
    want = 2 + n + FLASER_EXTRA
    if len(tok) != want:
        raise CarmenFormatError(
            f"{where}: FLASER with {n} readings needs {want} fields, got {len(tok)}"
        )
    ranges = _floats(tok[2 : 2 + n], where, "FLASER reading")
    rest = _floats(tok[2 + n : 2 + n + 6] + [tok[-3], tok[-1]], where, "FLASER pose/timestamp")
    return n, ranges, rest


def _parse_laser(tok: list[str], where: str, lineno: int, beams: int | None):
    """ROBOTLASER1 / RAWLASER1: (n, ranges, [robot pose, robot pose, timestamps] or None,
    LaserMessage)."""
    kind = tok[0]
    extra = ROBOTLASER_EXTRA if kind == "ROBOTLASER1" else RAWLASER_EXTRA
    if len(tok) < 2 + LASER_CONFIG:
        raise CarmenFormatError(
            f"{where}: {kind} needs at least {2 + LASER_CONFIG} fields, got {len(tok)}"
        )
    _count(tok, 1, where, kind, "laser type", 0)
    cfg = _floats(tok[2:7], where, f"{kind} laser configuration")
    _count(tok, 7, where, kind, "remission mode", 0)
    n = _count(tok, 8, where, kind, "beam count", 1)
    if kind == "ROBOTLASER1":
        _check_beams(n, beams, where, kind)
    m = _count(tok, 9 + n, where, kind, "remission count", 0)
    want = 10 + n + m + extra
    if len(tok) != want:
        raise CarmenFormatError(
            f"{where}: {kind} with {n} readings and {m} remissions needs {want} fields, "
            f"got {len(tok)}"
        )
    start, fov, res, top, _ = cfg
    if not res > 0 or not fov > 0:
        raise CarmenFormatError(
            f"{where}: {kind} needs a positive field of view and angular resolution, got "
            f"{fov:g} and {res:g} rad"
        )
    ranges = _floats(tok[9 : 9 + n], where, f"{kind} reading")
    _floats(tok[10 + n : 10 + n + m], where, f"{kind} remission")
    msg = LaserMessage(kind, lineno, n, start, fov, res, top)
    if kind != "ROBOTLASER1":
        _floats([tok[-3], tok[-1]], where, f"{kind} timestamp")
        return n, ranges, None, msg
    p = 10 + n + m
    vals = _floats(tok[p : p + 11] + [tok[-3], tok[-1]], where, f"{kind} pose/timestamp")
    robot = vals[3:6]
    return n, ranges, robot + robot + vals[11:13], msg


def _parse_odom(tok: list[str], where: str) -> list[float]:
    if len(tok) != ODOM_FIELDS:
        raise CarmenFormatError(f"{where}: ODOM needs {ODOM_FIELDS} fields, got {len(tok)}")
    return _floats(tok[1:8] + [tok[9]], where, "ODOM value")


def _parse_param(tok: list[str], where: str, params: dict[str, str]) -> tuple[str, str] | None:
    """(name, value) of a PARAM line, checked when this reader uses the key; None: no value."""
    if len(tok) < 3:
        if len(tok) == 2 and tok[1] in PARAM_KEYS:
            raise CarmenFormatError(f"{where}: PARAM {tok[1]} has no value")
        return None
    name, value = tok[1], tok[2]
    if name in PARAM_KEYS:
        (v,) = _floats([value], where, f"PARAM {name}")
        if name not in PARAM_OFFSET and not v > 0:
            raise CarmenFormatError(f"{where}: PARAM {name} must be > 0, got {value}")
        if name in PARAM_FOV and v > 360:
            raise CarmenFormatError(f"{where}: PARAM {name} must be <= 360 deg, got {value}")
        if name in params and float(params[name]) != v:
            raise CarmenFormatError(
                f"{where}: PARAM {name} {value} contradicts its earlier value {params[name]}"
            )
    return name, value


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


@dataclass
class _Scans:
    ranges: list = field(default_factory=list)
    rest: list = field(default_factory=list)
    lines: list = field(default_factory=list)
    beams: int | None = None


def _laser_message(messages: dict[str, list[LaserMessage]], n: int, path: Path):
    """The ROBOTLASER1 (else RAWLASER1) fields for n readings; every such record must agree."""
    for kind in ("ROBOTLASER1", "RAWLASER1"):
        same_count = [m for m in messages.get(kind, []) if m.num_beams == n]
        if same_count:
            first = same_count[0]
            for m in same_count[1:]:
                if not m.same(first):
                    raise CarmenFormatError(
                        f"{path}:{m.line}: {kind} laser configuration (start angle, field of "
                        f"view, resolution, maximum range) differs from line {first.line}'s"
                    )
            return first
    return None


def read_carmen(path: str | Path, config: ReaderConfig = ReaderConfig()) -> CarmenLog:
    """Reads the scans (FLASER, else ROBOTLASER1), ODOM and PARAM records of a CARMEN log
    (.log or .log.gz) and resolves its laser convention (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such log file: {path}")
    scans = {"FLASER": _Scans(), "ROBOTLASER1": _Scans()}
    odom: list = []
    params: dict[str, str] = {}
    messages: dict[str, list[LaserMessage]] = {}
    skipped: dict[str, int] = {}
    partial: int | None = None
    for lineno, text in _read_lines(path):
        tok = text.split()
        if not tok or tok[0].startswith("#"):
            continue
        where = f"{path}:{lineno}"
        kind = tok[0]
        try:
            if kind == "FLASER":
                n, r, x = _parse_flaser(tok, where, scans[kind].beams)
            elif kind in ("ROBOTLASER1", "RAWLASER1"):
                n, r, x, msg = _parse_laser(tok, where, lineno, scans["ROBOTLASER1"].beams)
            elif kind == "ODOM":
                o = _parse_odom(tok, where)
            elif kind == "PARAM":
                kv = _parse_param(tok, where, params)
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
        if kind in ("ROBOTLASER1", "RAWLASER1"):
            messages.setdefault(kind, []).append(msg)
        if kind in scans and x is not None:
            s = scans[kind]
            s.beams = n
            s.ranges.append(r)
            s.rest.append(x)
            s.lines.append(lineno)
        elif kind == "ODOM":
            odom.append(o)
        elif kind == "PARAM":
            if kv is not None:
                params.setdefault(*kv)
        elif kind != "RAWLASER1":
            skipped[kind] = skipped.get(kind, 0) + 1
    record = "FLASER" if scans["FLASER"].ranges or not scans["ROBOTLASER1"].ranges else None
    record = record or "ROBOTLASER1"
    s = scans[record]
    if not s.ranges:
        raise CarmenFormatError(f"{path}: no FLASER or ROBOTLASER1 records")
    r = np.asarray(s.ranges, np.float64)
    x = np.asarray(s.rest, np.float64).reshape(-1, 8)
    o = np.asarray(odom, np.float64).reshape(-1, 8)
    geometry = resolve_geometry(
        r.shape[1], config, params, _laser_message(messages, r.shape[1], path), str(path)
    )
    if config.no_return == "auto":
        marker = detect_no_return(r, config.marker_min_fraction, config.marker_min_count)
    else:
        marker = None if config.no_return is None else float(config.no_return)
    valid = r > config.min_range
    if marker is not None:
        valid &= r < marker
    if geometry.max_range is not None:
        valid &= r < geometry.max_range
    if record == "FLASER" and "ROBOTLASER1" in messages:
        skipped["ROBOTLASER1"] = len(messages["ROBOTLASER1"])  # read for their fields only
    if "RAWLASER1" in messages:
        skipped["RAWLASER1"] = len(messages["RAWLASER1"])
    return CarmenLog(
        path=str(path), ranges=r, valid=valid, angles=geometry.angles(),
        pose=x[:, 0:3], odometry=x[:, 3:6], timestamp=x[:, 6], logger_timestamp=x[:, 7],
        line=np.asarray(s.lines, np.int64),
        odom=OdomRecords(pose=o[:, 0:3], tv=o[:, 3], rv=o[:, 4], accel=o[:, 5],
                         timestamp=o[:, 6], logger_timestamp=o[:, 7]),
        no_return=marker, config=config, geometry=geometry, scan_record=record, params=params,
        skipped=skipped, partial_line=partial,
    )  # fmt: skip
