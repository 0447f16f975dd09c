"""Writer of CARMEN logs (FLASER or ROBOTLASER1 scans, RAWLASER1, ODOM and PARAM records), the
inverse of `carmen.read_carmen` (field orders in its module docstring).

Used to turn simulated scans into a log and by the reader's tests. Values are written with
repr (shortest round-trip float text), so reading a written log back gives the same floats.
"""

from __future__ import annotations

import gzip
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class LaserFields:
    """The configuration fields of a ROBOTLASER1 / RAWLASER1 record: radians, metres."""

    start_angle: float
    fov: float
    resolution: float
    maximum_range: float = 81.9
    accuracy: float = 0.01
    laser_type: int = 0
    remission_mode: int = 0

    def text(self) -> str:
        vals = (self.start_angle, self.fov, self.resolution, self.maximum_range, self.accuracy)
        return f"{self.laser_type} {' '.join(_num(v) for v in vals)} {self.remission_mode}"


HEADER = (
    "# CARMEN laser log written by rtnav\n"
    "# message formats defined: PARAM SYNC ODOM FLASER RLASER TRUEPOS\n"
)


def _num(x: float) -> str:
    return repr(float(x))


def write_carmen(
    path: str | Path,
    ranges: np.ndarray,
    pose: np.ndarray,
    *,
    odometry: np.ndarray | None = None,
    timestamp: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    no_return: float | None = None,
    odom_pose: np.ndarray | None = None,
    odom_timestamp: np.ndarray | None = None,
    params: dict[str, str] | None = None,
    hostname: str = "sim",
    record: str = "FLASER",
    laser: LaserFields | None = None,
    laser_pose: np.ndarray | None = None,
    rawlaser: bool = False,
) -> Path:
    """Writes a log (gzip-compressed when path ends in .gz), atomically.

    ranges: [N, n] metres; pose: [N, 3] robot poses (FLASER's first pose, ROBOTLASER1's robot
    pose); odometry: [N, 3] FLASER's second pose (None: = pose); timestamp: [N] seconds (None:
    0, 1, 2, ...); valid: [N, n] bool, readings that are not returns are written as
    `no_return` (required with valid); odom_pose [M, 3] and odom_timestamp [M]: ODOM records,
    each written before the first scan that is not earlier. params: PARAM name -> value lines
    at the top. record: "FLASER" or "ROBOTLASER1" scans; laser: the laser fields of
    ROBOTLASER1 / RAWLASER1 records (required for them); laser_pose: [N, 3] ROBOTLASER1's laser
    pose (None: = pose); rawlaser: also a RAWLASER1 record (no pose) before each scan.
    """
    if record not in ("FLASER", "ROBOTLASER1"):
        raise ValueError(f"record must be FLASER or ROBOTLASER1, got {record!r}")
    if (record == "ROBOTLASER1" or rawlaser) and laser is None:
        raise ValueError("ROBOTLASER1 and RAWLASER1 records need the laser fields")
    path = Path(path)
    r = np.asarray(ranges, np.float64)
    if r.ndim != 2 or r.shape[1] < 1:
        raise ValueError(f"ranges must be [N, n], got shape {r.shape}")
    n_scans = r.shape[0]
    pose = np.asarray(pose, np.float64)
    odometry = pose if odometry is None else np.asarray(odometry, np.float64)
    laser_pose = pose if laser_pose is None else np.asarray(laser_pose, np.float64)
    if any(a.shape != (n_scans, 3) for a in (pose, odometry, laser_pose)):
        raise ValueError(f"pose, odometry and laser_pose must be [{n_scans}, 3]")
    ts = np.arange(n_scans, dtype=np.float64) if timestamp is None else np.asarray(timestamp)
    if valid is not None:
        if no_return is None:
            raise ValueError("valid needs a no_return marker to write the non-returns with")
        r = np.where(np.asarray(valid, bool), r, float(no_return))
    o_pose = np.zeros((0, 3)) if odom_pose is None else np.asarray(odom_pose, np.float64)
    o_ts = np.zeros((0,)) if odom_timestamp is None else np.asarray(odom_timestamp)
    if o_pose.shape[0] != o_ts.shape[0]:
        raise ValueError("odom_pose and odom_timestamp must have the same length")
    lines = [HEADER]
    lines += [f"PARAM {k} {v} nohost 0\n" for k, v in (params or {}).items()]
    j = 0
    for i in range(n_scans):
        while j < o_ts.shape[0] and o_ts[j] <= ts[i]:
            x, y, t = (_num(v) for v in o_pose[j])
            lines.append(f"ODOM {x} {y} {t} 0 0 0 {_num(o_ts[j])} {hostname} {_num(o_ts[j])}\n")
            j += 1
        vals = " ".join(_num(v) for v in r[i])
        p = " ".join(_num(v) for v in pose[i])
        q = " ".join(_num(v) for v in odometry[i])
        t = _num(ts[i])
        if rawlaser:
            lines.append(f"RAWLASER1 {laser.text()} {r.shape[1]} {vals} 0 {t} {hostname} {t}\n")
        if record == "FLASER":
            lines.append(f"FLASER {r.shape[1]} {vals} {p} {q} {t} {hostname} {t}\n")
        else:
            lp = " ".join(_num(v) for v in laser_pose[i])
            lines.append(
                f"ROBOTLASER1 {laser.text()} {r.shape[1]} {vals} 0 {lp} {p} 0 0 0 0 0 "
                f"{t} {hostname} {t}\n"
            )
    for k in range(j, o_ts.shape[0]):
        x, y, t = (_num(v) for v in o_pose[k])
        lines.append(f"ODOM {x} {y} {t} 0 0 0 {_num(o_ts[k])} {hostname} {_num(o_ts[k])}\n")
    text = "".join(lines)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    if path.suffix == ".gz":
        with gzip.open(tmp, "wt", encoding="utf-8") as f:
            f.write(text)
    else:
        tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path
