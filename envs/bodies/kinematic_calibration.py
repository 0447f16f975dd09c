"""The kinematic body's fitted parameters: the source of KinematicConfig's lag and noise
defaults.

`kinematic_calibration.json` beside this module holds the fit of the kinematic body's lag,
gain noise and per-chunk velocity offsets to the trained Go2's velocity response under
NaVILA's commands (rtnav.envs.go2.calibrate), with the policy step it was measured on, the
command that wrote it and the measurement summary. `rtnav locomotion calibrate
--write-defaults` rewrites it; KinematicConfig reads FIT (loaded on first use) at import, so
each default is defined once, in the file.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PATH = Path(__file__).with_name("kinematic_calibration.json")
FIELDS = ("lag", "gain_noise", "lin_noise", "yaw_noise")


@dataclass(frozen=True)
class KinematicFit:
    """The fitted KinematicConfig fields: lag s (first-order time constant), gain_noise
    (relative std of executed / commanded speed per chunk), lin_noise m/s and yaw_noise rad/s
    (std of additive per-chunk offsets); policy_step: the Go2 policy they were fitted to."""

    lag: float
    gain_noise: float
    lin_noise: float
    yaw_noise: float
    policy_step: int | None


def load(path: Path = PATH) -> KinematicFit:
    """The fit in `path`; a missing file or a missing, non-numeric or out-of-range field is a
    one-line error naming the file and the field."""
    try:
        record = json.loads(Path(path).read_text())
        fit = record["fit"]
    except FileNotFoundError as err:
        raise FileNotFoundError(
            f"{path} not found: the kinematic body's defaults come from it "
            "(write it with `rtnav locomotion calibrate --write-defaults`)"
        ) from err
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path} is not a kinematic calibration file ({err!r})") from err
    values = {}
    for name in FIELDS:
        v = fit.get(name) if isinstance(fit, dict) else None
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{path}: fit.{name} must be a finite number, got {v!r}")
        if v < 0 or (name == "lag" and v == 0):
            raise ValueError(f"{path}: fit.{name} must be {'> 0' if name == 'lag' else '>= 0'}")
        values[name] = float(v)
    step = record.get("policy_step")
    return KinematicFit(**values, policy_step=int(step) if step is not None else None)


def record_of(
    result: dict[str, Any], command: str, policy: str | None, environment: dict | None = None
) -> dict[str, Any]:
    """The calibration file's content from a rtnav.envs.go2.calibrate.calibrate result (and
    the device and versions it ran on)."""
    fitted = result["fitted_kinematic_config"]
    return {
        "what": "the kinematic body's lag and per-chunk velocity noise fitted to the trained Go2's "
        "velocity response under NaVILA's commands (flat floor, MJX); KinematicConfig's "
        "defaults for these fields come from `fit`",
        "command": command,
        "controller": result["controller"],
        "policy": policy,
        "policy_step": result["policy_step"],
        "fit": {name: float(fitted[name]) for name in FIELDS},
        "warnings": result["warnings"],
        "measurement": {k: v for k, v in result.items() if k != "fitted_kinematic_config"},
        "environment": environment,
    }


def write(record: dict[str, Any], path: Path = PATH) -> Path:
    """Write the record atomically; it must load (so a bad fit never replaces a good one)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    try:
        load(tmp)
    except ValueError:
        tmp.unlink()
        raise
    tmp.replace(path)
    return path


@functools.cache
def _bundled() -> KinematicFit:
    return load(PATH)


def __getattr__(name: str) -> Any:
    # FIT loads on first use, so the calibration command can import this module to write a
    # first file; KinematicConfig's import of FIT fails with load's error without one.
    if name == "FIT":
        return _bundled()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
