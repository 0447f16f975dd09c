"""docs/settings.md is the schema's own rendering, and every component's table is reachable
from a TOML file (the interfaces and the Oracle's target rule included)."""

from __future__ import annotations

from pathlib import Path

import pytest

from rtnav import settings
from rtnav.settings_doc import render, tables

DOC = Path(__file__).resolve().parents[2] / "docs" / "settings.md"


def test_the_settings_doc_is_the_schemas_rendering():
    assert DOC.read_text() == render(), (
        "regenerate: python -m rtnav.settings_doc > docs/settings.md"
    )


def test_every_table_is_settable_from_toml(tmp_path):
    for name, _cls, rows in tables(settings.EvalSettings()):
        if not name or not rows or name == "remote":
            continue
        key, default, _ = rows[0]
        path = tmp_path / f"{name}.toml"
        if default in ("true", "false"):
            value = "false" if default == "true" else "true"
        elif default.startswith(("[", '"')):
            continue
        elif default == "None":  # an optional setting, unset by default: set it
            value = "0.1"
        else:
            number = float(default)
            value = (
                repr(number * 0.5 if number else 0.1) if "." in default else str(int(number) + 1)
            )
        path.write_text(f"[{name}]\n{key} = {value}\n")
        s = settings.load(path)
        got = s
        for part in name.split("."):
            got = getattr(got, part)
        assert str(getattr(got, key)).lower() != default.lower(), (name, key)


def test_interface_settings_reach_the_engine_settings(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[interfaces.verifier]\nmax_defers = 7\n[oracle]\nreach = 0.5\n")
    s = settings.load(path)
    assert s.interfaces.verifier.max_defers == 7 and s.oracle.reach == 0.5
    with pytest.raises(ValueError, match="unknown setting interfaces.verifier.+nope"):
        path.write_text("[interfaces.verifier]\nnope = 1\n")
        settings.load(path)
