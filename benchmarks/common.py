"""What every benchmark records beside its figures: device, versions, command, time."""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "brax", "optax", "flax")


def environment() -> dict:
    """Device kind and count, host, Python and package versions."""
    import jax

    devices = jax.devices()
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "backend": jax.default_backend(),
        "device_kind": devices[0].device_kind,
        "device_count": len(devices),
        "host_cpus": os.cpu_count(),
        "load_average": os.getloadavg(),  # other work on the host skews CPU figures
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "versions": versions,
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def _strict(value):
    """value with every non-finite float replaced by None (containers walked)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_strict(v) for v in value]
    return value


def write_result(path: str | Path, result: dict) -> Path:
    """Write result JSON atomically (temporary name, then rename); strict JSON: a NaN or
    infinite float (an undefined figure, e.g. an AUROC without bad rows) is written null."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    text = json.dumps(_strict(result), indent=2, sort_keys=False, allow_nan=False)
    tmp.write_text(text + "\n")
    os.replace(tmp, path)
    return path


def parse_ints(text: str) -> list[int]:
    """'1,16,64' -> [1, 16, 64]."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError as err:
        raise SystemExit(f"expected comma-separated integers, got {text!r}") from err
    if not values or min(values) < 1:
        raise SystemExit(f"expected positive integers, got {text!r}")
    return values
