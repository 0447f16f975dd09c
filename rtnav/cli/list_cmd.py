"""`rtnav list [WHAT]`: the names a run takes (configurations and their fields, scene
families, policies, bodies, reliability models), each with one line, read from the registries
in code: the built-in configurations and their dataclass fields (with the comment beside each
field), the scene-family table, and the names rtnav.settings accepts."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import sys
import textwrap

import typer

from rtnav.cli.errors import user_errors

# The class behind each name rtnav.build constructs (make_policy, make_body), read for its
# description; tests/rtnav/test_cli_list.py checks these keys are rtnav.settings' POLICIES
# and BODIES, so a new name cannot be left out.
POLICY_CLASSES = {
    "surrogate": "rtnav.policies.surrogate:SurrogatePolicy",
    "oracle_expert": "rtnav.policies.oracle_expert:OracleExpert",
    "remote": "rtnav.policies.remote.remote_policy:RemotePolicy",
}
WIDTH = 100  # characters per listing line

BODY_CLASSES = {
    "kinematic": "rtnav.envs.bodies.kinematic:KinematicBody",
    "go2": "rtnav.envs.bodies.go2_body:Go2Body",
}


def _first_sentence(text: str | None) -> str:
    """The first sentence (or line) of a docstring or note, whitespace collapsed."""
    flat = " ".join((text or "").split())
    end = flat.find(". ")
    return flat if end < 0 else flat[: end + 1]


def _class_line(path: str) -> str:
    """A class's own `description` (a class attribute), else its docstring's first sentence,
    else (a docstring that points there) its module's."""
    module, name = path.split(":")
    cls = getattr(importlib.import_module(module), name)
    own = inspect.getattr_static(cls, "description", None)
    if isinstance(own, str):
        return own
    doc = _first_sentence(cls.__doc__)
    if not doc or "module docstring" in doc:
        doc = _first_sentence(sys.modules[cls.__module__].__doc__)
    return doc


def configurations() -> list[tuple[str, str]]:
    """Each built-in configuration: what it sets beyond the all-off row (fields compared with
    Configuration's defaults), and whether it is a paper row."""
    from rtnav.evaluation import configurations as C

    plain = C.Configuration("plain")
    words = _choice_words()
    out = []
    for name, row in C.BUILTIN.items():
        parts = []
        for f in dataclasses.fields(row):
            v, base = getattr(row, f.name), getattr(plain, f.name)
            if f.name == "name" or v == base:
                continue
            if f.name in words:
                parts.append(f"{f.name}={words[f.name][v]}")
            elif isinstance(v, bool):
                parts.append(f.name if v else f"{f.name}=off")
            else:
                parts.append(f"{f.name}={v:g}" if isinstance(v, float) else f"{f.name}={v}")
        what = ", ".join(parts) or "no route estimate and no interface (the policy alone)"
        out.append((name, ("the paper's row; " if name in C.PAPER_TABLE else "") + what))
    return out


def _choice_words() -> dict[str, dict[int, str]]:
    """Integer fields that `NAME:key=value` takes by word: estimate (ESTIMATE_*) and gate
    (GATE_*), value -> word, from the constants' names."""
    from rtnav.evaluation import configurations as C

    out: dict[str, dict[int, str]] = {}
    for key, prefix in (("estimate", "ESTIMATE_"), ("gate", "GATE_")):
        names = sorted((getattr(C, n), n) for n in C.__all__ if n.startswith(prefix))
        out[key] = {v: n.removeprefix(prefix).lower() for v, n in names}
    return out


def configuration_fields() -> list[tuple[str, str]]:
    """Each field `NAME:key=value` overrides: its values, default and the comment beside it in
    the Configuration dataclass."""
    from rtnav.evaluation.configurations import Configuration
    from rtnav.settings_doc import field_notes

    notes = field_notes(Configuration)
    words = _choice_words()
    plain = Configuration("plain")
    out = []
    for f in dataclasses.fields(Configuration):
        if f.name == "name":
            continue
        default = getattr(plain, f.name)
        if f.name in words:
            values, shown = "|".join(words[f.name].values()), words[f.name][default]
        elif isinstance(default, bool):
            values, shown = "on|off", "on" if default else "off"
        elif isinstance(default, int | float):
            values, shown = "number", f"{default:g}"
        else:
            values, shown = "text", str(default)
        note = _first_sentence(notes.get(f.name))
        out.append((f"{f.name}={values}", f"default {shown}" + (f"; {note}" if note else "")))
    return out


def families() -> list[tuple[str, str]]:
    """Each scene family with the first line of its layout module's docstring."""
    from rtnav.envs.scenes import FAMILIES
    from rtnav.envs.scenes.generate import _family  # the family table's lookup

    out = []
    for name in FAMILIES:
        builder = _family(name)[0]
        line = _first_sentence(sys.modules[builder.__module__].__doc__)
        out.append((name, line.split(": ", 1)[-1] if "family" in line.split(": ")[0] else line))
    return out


def policies() -> list[tuple[str, str]]:
    from rtnav.settings import POLICIES

    return [(name, _class_line(POLICY_CLASSES[name])) for name in POLICIES]


def bodies() -> list[tuple[str, str]]:
    from rtnav.settings import BODIES

    return [(name, _class_line(BODY_CLASSES[name])) for name in BODIES]


def reliability_models() -> list[tuple[str, str]]:
    """The names `--reliability` takes (rtnav.build.reliability_model): default, heuristic,
    or a checkpoint's path, each described by rtnav.build.reliability_source."""
    from rtnav.build import reliability_source
    from rtnav.reliability.checkpoint import DEFAULT_CHECKPOINT
    from rtnav.settings import EvalSettings

    s = EvalSettings()
    default = reliability_source(dataclasses.replace(s, reliability="default"))
    if not DEFAULT_CHECKPOINT.is_dir():
        default += " (not bundled in this install: an error until one is trained)"
    return [
        ("default", default),
        ("heuristic", reliability_source(dataclasses.replace(s, reliability="heuristic"))),
        ("PATH", "a checkpoint directory written by `rtnav reliability train`"),
    ]


SECTIONS = {
    "configurations": ("configurations (--configs NAME, NAME@p/b/d)", configurations),
    "fields": ("configuration fields (--configs NAME:key=value[:key=value])", configuration_fields),
    "families": ("scene families (--family)", families),
    "policies": ("policies (--policy)", policies),
    "bodies": ("bodies (--body)", bodies),
    "reliability": ("reliability models (--reliability)", reliability_models),
}


def render(what: list[str]) -> str:
    """The listing of the named sections."""
    blocks = []
    for key in what:
        title, entries = SECTIONS[key]
        rows = entries()
        width = min(max(len(n) for n, _ in rows), 32)
        lines = [f"{title}:"]
        pad = " " * (4 + width)
        for name, text in rows:
            if len(name) > width:
                lines.append(f"  {name}")
                lines += textwrap.wrap(text, WIDTH, initial_indent=pad, subsequent_indent=pad)
            else:
                head = f"  {name.ljust(width)}  "
                lines += textwrap.wrap(text, WIDTH, initial_indent=head, subsequent_indent=pad)
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


@user_errors
def list_command(
    what: str = typer.Argument(
        None, help=f"one of {', '.join(SECTIONS)} (default: every one)", show_default=False
    ),
) -> None:
    """List what a run can name: configurations (and the fields NAME:key=value overrides),
    scene families, policies, bodies and reliability models, each with one line."""
    if what is not None and what not in SECTIONS:
        raise ValueError(f"unknown listing {what!r}; choose from {', '.join(SECTIONS)}")
    typer.echo(render([what] if what else list(SECTIONS)))
