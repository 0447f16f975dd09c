"""docs/settings.md, generated from the settings schema (rtnav.settings.EvalSettings): every
TOML table and key with its default and the comment beside it in the code, then the values
that are fixed in code (constants of the method and of the log format).

    python -m rtnav.settings_doc > docs/settings.md

tests/test_settings_doc.py fails when the file and the code disagree, so the defaults stay
defined once, in their modules.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import textwrap

from rtnav.settings import EvalSettings

# (module, attribute path, what it is): values that no TOML key changes.
FIXED = (
    ("rtnav.protocol", "CHUNK_SECONDS", "s, one action chunk"),
    ("rtnav.protocol", "FORWARD_SPEED", "m/s while an action moves forward"),
    ("rtnav.protocol", "TURN_RATE", "rad/s while an action turns"),
    ("rtnav.policies.actions", "FORWARD_CM", "cm, the forward magnitudes the parser allows"),
    ("rtnav.policies.actions", "TURN_DEG", "deg, the turn magnitudes the parser allows"),
    ("rtnav.policies.actions", "MAX_CHUNKS", "chunks of the longest action"),
    ("rtnav.memory.odometry", "DEFAULT_ODOMETRY.dt", "s, the dead-reckoning step"),
    ("rtnav.memory.odometry", "DEFAULT_ODOMETRY.source", "the dead reckoning the runner uses"),
    ("rtnav.reliability.guard", "PAPER_THRESHOLDS", "r_pose, r_bearing, r_distance: the "
     "guard's default thresholds (per row: configuration name @p/b/d)"),
    ("rtnav.reliability.guard", "PAPER_RELOC_CONFIDENCE", "hint/arbiter authorised above this "
     "(per row: the configuration's reloc_confidence)"),
    ("rtnav.reliability.guard", "DEFAULT_GUARD.fail_open_after", "consecutive vetoed "
     "promotions before the guard opens"),
    ("rtnav.reliability.guard", "BEARING_BAD_DEG", "deg, a bearing label's tolerance"),
    ("rtnav.reliability.guard", "DISTANCE_BAD_M", "m, a distance label's tolerance"),
    ("rtnav.tracking.tracker_features", "FEATURE_SCHEMA_VERSION", "the tracker's decision "
     "features; reliability checkpoints of another version are refused"),
    ("rtnav.tracking.edge_refinement", "EDGE_CHUNKS", "chunks of the edge registrations"),
    ("rtnav.evaluation.metrics", "SUCCESS_RADIUS", "m, from ProtocolConfig.success_radius"),
    ("rtnav.evaluation.metrics", "NDTW_THRESHOLD", "m, the nDTW normaliser"),
    ("rtnav.evaluation.episode_pool", "EPISODES_PER_SCENE", "episodes drawn per scene"),
    ("rtnav.evaluation.cohort", "PAPER_CANDIDATE_RATIO", "candidates per cohort route"),
    ("rtnav.evaluation.runner", "PATH_WIDTH", "reference path points kept per episode"),
)  # fmt: skip


def field_notes(cls) -> dict[str, str]:
    """field name -> the comment on its line or the string literal after it, in cls's source."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    lines = source.splitlines()
    body = ast.parse(source).body[0].body
    notes = {}
    for i, node in enumerate(body):
        if not isinstance(node, ast.AnnAssign) or not isinstance(node.target, ast.Name):
            continue
        line = lines[node.end_lineno - 1]
        note = line.split("#", 1)[1].strip() if "  # " in line else ""
        above, k = [], node.lineno - 2
        while k >= 0 and lines[k].strip().startswith("#"):
            above.insert(0, lines[k].strip().lstrip("#").strip())
            k -= 1
        note = " ".join([*above, note]).strip()
        nxt = body[i + 1] if i + 1 < len(body) else None
        if isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant):
            if isinstance(nxt.value.value, str):
                note = " ".join(nxt.value.value.split())
        notes[node.target.id] = note.replace("|", "/")
    return notes


def _value(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.10g}"
    return str(v)


def tables(obj, name: str = "") -> list[tuple[str, type, list[tuple[str, str, str]]]]:
    """(table name, class, [(key, default, note)]) for obj and every nested config."""
    notes = field_notes(type(obj))
    rows, nested = [], []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            nested += tables(value, f"{name}.{f.name}" if name else f.name)
        else:
            rows.append((f.name, _value(value), notes.get(f.name, "")))
    return [(name, type(obj), rows), *nested]


def _attribute(module: str, path: str):
    obj = importlib.import_module(module)
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def render() -> str:
    out = [
        "# Settings",
        "",
        "Every setting of `rtnav eval` and the tools built on it, from the schema in",
        "`rtnav/settings.py` (generated by `python -m rtnav.settings_doc`; a test keeps it in",
        "step with the code). Pass a TOML file with `--config FILE`; a table per component,",
        "nested as below; command-line options override the file. Each run writes its resolved",
        "settings to `config.json` beside its results.",
        "",
        "Per-row values are not settings but parts of a configuration name (`--configs`): guard",
        "thresholds `online@0.7/0.68/0.74`, field overrides `full_oracle:stuck_recovery=on`",
        "(rtnav/evaluation/configurations.py).",
        "",
    ]
    for name, cls, rows in tables(EvalSettings()):
        title = f"[{name}]" if name else "top level"
        out += [f"## {title}", "", f"`{cls.__module__}.{cls.__qualname__}`", ""]
        out += ["| key | default | note |", "|---|---|---|"]
        out += [f"| `{k}` | `{v}` | {n} |" for k, v, n in rows]
        out.append("")
    out += [
        "## Fixed in code",
        "",
        "No TOML key changes these; they are the method's constants or part of the log format.",
        "",
        "| value | where | what |",
        "|---|---|---|",
    ]
    for module, path, what in FIXED:
        out.append(f"| `{_value(_attribute(module, path))}` | `{module}.{path}` | {what} |")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(render(), end="")
