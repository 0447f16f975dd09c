"""The robot bodies a study can run, by name: (module, class name) each. A body whose module
does not import, or that cannot be built here (the Go2 body without its trained locomotion
policy), is "not available in this build" and the report says so instead of showing rows."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from rtnav.envs.bodies.body import Body

BODIES: dict[str, tuple[str, str]] = {
    "kinematic": ("rtnav.envs.bodies.kinematic", "KinematicBody"),
    "go2": ("rtnav.envs.bodies.go2_body", "Go2Body"),
}
"""name -> (module, class). Each body takes its table of the settings (`kinematic`, `go2`): the
Go2 walks under its trained policy unless the settings name the trot controller."""


@dataclass(frozen=True)
class BodyChoice:
    """A requested body: the built Body, or why it is not available (`unavailable`)."""

    name: str
    body: Body | None
    unavailable: str | None = None


def make_body(name: str, settings: Any) -> BodyChoice:
    """The body called `name` (settings: rtnav.settings.EvalSettings), or its unavailability.
    An unknown name raises ValueError."""
    if name not in BODIES:
        raise ValueError(f"unknown body {name!r}; choose from {', '.join(BODIES)}")
    module_name, attr = BODIES[name]
    try:
        cls = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as err:
        return BodyChoice(name, None, f"{module_name}.{attr}: {err}")
    try:
        body = cls(getattr(settings, name))
    except FileNotFoundError as err:  # e.g. the Go2 body without its trained locomotion policy
        return BodyChoice(name, None, str(err))
    return BodyChoice(name, body)


def parse_bodies(text: str) -> list[str]:
    """'kinematic,go2' -> names (checked, no repeats)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError("no body named")
    for n in names:
        if n not in BODIES:
            raise ValueError(f"unknown body {n!r}; choose from {', '.join(BODIES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"body named twice in {text!r}")
    return names
