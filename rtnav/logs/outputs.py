"""Replay a log and write what `rtnav logs replay` and the benchmark keep of it.

Files in the output directory, named after the log (`<log>` = file name without .log.gz):
`<log>_summary.json` (`logs_report.summarise`), `<log>_config.json` (the resolved replay
settings), `<log>_revisits.parquet` (one row per revisit, features included) and `<log>.png`
(`viz.log_view.draw_replay`).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
from collections.abc import Mapping
from pathlib import Path

from rtnav.envs.lidar_logs.carmen import read_carmen
from rtnav.envs.lidar_logs.sensor import scan_points, sensor_config
from rtnav.logs.replay import DEFAULT_REPLAY, ReplayConfig, ReplayResult, replay_log
from rtnav.logs.summary import revisit_rows, summarise
from rtnav.reliability.guard import HeuristicReliability, ReliabilityModel


def config_dict(config: ReplayConfig) -> dict:
    """The resolved replay settings as plain JSON values."""
    return dataclasses.asdict(config)


def load_model(spec: str) -> ReliabilityModel:
    """'package.module:attribute[:argument]': the attribute if it is a model (an object with
    `score`), else what calling it returns (a class or a factory such as a checkpoint loader,
    given the argument if there is one); 'heuristic': the heuristic stand-in."""
    if spec == "heuristic":
        return HeuristicReliability()
    parts = spec.split(":", 2)
    if len(parts) < 2 or not parts[0] or not parts[1]:
        msg = f"model must be 'module:attribute[:argument]' or 'heuristic', got {spec!r}"
        raise ValueError(msg)
    obj = getattr(importlib.import_module(parts[0]), parts[1])
    if len(parts) == 3:
        model = obj(parts[2])
    else:
        model = obj if hasattr(obj, "score") and not isinstance(obj, type) else obj()
    if not hasattr(model, "score"):
        raise ValueError(f"{spec} gives no object with a score(features, names) method")
    return model


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def replay_to_dir(
    log_path: str | Path,
    out_dir: str | Path,
    config: ReplayConfig = DEFAULT_REPLAY,
    models: Mapping[str, ReliabilityModel] | None = None,
    progress: bool = False,
    picture: bool = True,
    table: bool = True,
) -> tuple[dict, ReplayResult]:
    """Replays the log, writes the files of the module docstring; returns (summary, result)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"output directory {out} exists and is not a directory")
    log = read_carmen(log_path, config.reader)  # a bad log fails before anything is made
    result = replay_log(log, config, progress=progress)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(result, models)
    _write_json(out / f"{log.name}_summary.json", summary)
    _write_json(out / f"{log.name}_config.json", config_dict(config))
    if table:
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(pa.table(revisit_rows(result)), out / f"{log.name}_revisits.parquet")
    if picture:
        from rtnav.logs.picture import anchor_map, draw_replay

        pts, msk = scan_points(log, sensor_config(log, max_range=config.max_range))
        draw_replay(result, out / f"{log.name}.png", anchor_map(result, pts, msk))
    return summary, result
