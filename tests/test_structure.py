"""The project's structure, checked over its source: dependencies point one way (kernels <-
envs <- rtnav's core packages <- train_reliability <- cli, in the layer order below), every
package's exports resolve, no two classes or modules share a name, and no file cites a file
outside the repository."""

from __future__ import annotations

import ast
import importlib
import re
import subprocess
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Bottom to top: a unit may import units of lower layers and itself, nothing else.
LAYERS = [
    ("kernels",),
    ("envs",),
    ("rtnav._exports", "rtnav.reason_codes", "rtnav.protocol", "rtnav.compile_cache", "rtnav.viz"),
    ("rtnav.policies",),
    ("rtnav.memory", "rtnav.reliability"),
    ("rtnav.tracking",),
    ("rtnav.interfaces",),
    ("rtnav.evaluation",),
    ("rtnav.settings",),
    ("rtnav.build", "rtnav.settings_doc"),
    ("rtnav.logs", "rtnav.reproduce", "rtnav.distributed"),
    ("train_reliability",),
    ("rtnav.cli",),
    ("rtnav.__main__",),  # `python -m rtnav`: the command line
]
LAYER = {unit: i for i, units in enumerate(LAYERS) for unit in units}
SOURCE_ROOTS = ("rtnav", "kernels", "envs", "train_reliability")
PACKAGES = (
    "rtnav.memory", "rtnav.reliability", "rtnav.tracking", "rtnav.interfaces",
    "rtnav.evaluation", "rtnav.logs",
)  # fmt: skip


def _sources() -> list[Path]:
    return sorted(p for r in SOURCE_ROOTS for p in (ROOT / r).rglob("*.py"))


def _unit_of_file(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("").parts
    if rel[0] != "rtnav":
        return rel[0]
    if len(rel) == 2:
        return "rtnav." + rel[1] if rel[1] != "__init__" else "rtnav"
    return "rtnav." + rel[1]


def _unit_of_module(name: str) -> str | None:
    parts = name.split(".")
    if parts[0] != "rtnav" or len(parts) == 1 or parts[1].startswith("__"):
        return None  # not ours, or the package root (its version)
    if parts[1] in ("kernels", "envs", "train_reliability"):
        return parts[1]
    return "rtnav." + parts[1]


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "rtnav":
                found |= {f"rtnav.{a.name}" for a in node.names}
            else:
                found.add(node.module)
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    return found


def test_dependencies_point_one_way():
    wrong = []
    for path in _sources():
        unit = _unit_of_file(path)
        if unit == "rtnav":
            continue
        assert unit in LAYER, f"{path.relative_to(ROOT)}: unit {unit} has no layer"
        for name in _imports(path):
            dep = _unit_of_module(name)
            if dep is None or dep == unit:
                continue
            assert dep in LAYER, f"{path.relative_to(ROOT)} imports {name}: no layer"
            if LAYER[dep] >= LAYER[unit]:
                wrong.append(f"{path.relative_to(ROOT)} ({unit}) imports {name} ({dep})")
    assert not wrong, "imports against the layer order:\n" + "\n".join(wrong)


@pytest.mark.parametrize("package", PACKAGES)
def test_package_exports_resolve(package):
    module = importlib.import_module(package)
    assert module.__all__, package
    for name in module.__all__:
        assert getattr(module, name) is not None, f"{package}.{name}"


def test_no_two_classes_or_modules_share_a_name():
    classes, modules = defaultdict(list), defaultdict(list)
    for path in _sources():
        rel = str(path.relative_to(ROOT))
        if path.name != "__init__.py":
            modules[path.stem].append(rel)
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ClassDef):
                classes[node.name].append(rel)
    twice = {k: v for k, v in classes.items() if len(v) > 1}
    assert not twice, f"classes defined twice: {twice}"
    twice = {k: v for k, v in modules.items() if len(v) > 1}
    assert not twice, f"module names used twice: {twice}"


def test_nothing_cites_a_file_outside_the_repository():
    tracked = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True
    ).stdout.split()
    if not tracked:
        pytest.skip("not a git checkout")
    # Built from parts so that this file does not itself name what it looks for.
    outside = "shared"
    banned = (
        "PAPER" + ".md", "DESIGN" + ".md", "../" + outside, outside + "/seed", outside + "/data",
    )  # fmt: skip
    hits = []
    for rel in tracked:
        if not rel.endswith((".py", ".md", ".toml")) or rel.startswith("benchmarks/results"):
            continue
        text = (ROOT / rel).read_text(errors="replace")
        hits += [f"{rel}: {b}" for b in banned if b in text]
    assert not hits, hits


def test_the_docs_name_files_that_exist():
    pattern = (
        r"\b(?:rtnav|envs|kernels|train_reliability|benchmarks|tests)/[\w/]+\.(?:py|json|md)\b"
    )

    missing = []
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for rel in sorted(set(re.findall(pattern, doc.read_text()))):
            if not (ROOT / rel).exists():
                missing.append(f"{doc.name}: {rel}")
    assert not missing, missing
