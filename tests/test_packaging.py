"""What a wheel of the project holds: every folder of Python code is a package that setup.py
finds (mapped into the rtnav namespace), and the bundled data files are named in
pyproject.toml's package data. Building the wheel itself is checked where setuptools and
wheel are importable."""

from __future__ import annotations

import fnmatch
import importlib.util
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _setup_module():
    spec = importlib.util.spec_from_file_location("rtnav_setup", ROOT / "setup.py")
    module = importlib.util.module_from_spec(spec)
    import setuptools

    real = setuptools.setup
    setuptools.setup = lambda **kwargs: None  # read the module, do not run setup()
    try:
        spec.loader.exec_module(module)
    finally:
        setuptools.setup = real
    return module


def _code_folders() -> dict[str, Path]:
    """rtnav package name -> folder, for every folder holding .py files under the roots."""
    setup = _setup_module()
    out = {}
    for name, folder in setup.ROOTS.items():
        base = ROOT / folder
        for py in base.rglob("*.py"):
            d = py.parent
            if "__pycache__" in d.parts:
                continue
            rel = d.relative_to(base)
            out[".".join([name, *rel.parts])] = d
    return out


def test_every_code_folder_is_a_found_package():
    setup = _setup_module()
    found = set(setup.packages())
    folders = _code_folders()
    missing_init = sorted(n for n, d in folders.items() if not (d / "__init__.py").is_file())
    assert not missing_init, f"folders of Python code without __init__.py: {missing_init}"
    assert set(folders) <= found, f"not installed: {sorted(set(folders) - found)}"


def test_bundled_data_is_package_data():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    data = config["tool"]["setuptools"]["package-data"]
    bundled = [
        ROOT / "rtnav" / "reliability" / "reliability_model",
        ROOT / "rtnav" / "reliability" / "log_reliability_model",
        ROOT / "rtnav" / "reliability" / "reliability_model_config.json",
        ROOT / "rtnav" / "policies" / "surrogate_params.json",
    ]
    for path in bundled:
        files = [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()]
        assert files, path
        for f in files:
            rel = f.relative_to(ROOT)
            package = "rtnav." + ".".join(rel.parts[1:-1][:1]) if len(rel.parts) > 2 else "rtnav"
            inner = "/".join(rel.parts[2:]) if len(rel.parts) > 2 else rel.parts[-1]
            globs = data.get(package, [])
            assert any(fnmatch.fnmatch(inner, g) for g in globs), (str(rel), package, globs)


def test_the_wheel_holds_every_package(tmp_path):
    pytest.importorskip("wheel")
    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(tmp_path), str(ROOT)],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    (wheel,) = tmp_path.glob("rtnav-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    packages = {n.rsplit("/", 1)[0].replace("/", ".") for n in names if n.endswith("__init__.py")}
    assert set(_code_folders()) <= packages
    assert "rtnav/reliability/reliability_model/_CHECKPOINT_METADATA" in names
    assert not any(n.startswith(("envs/", "kernels/", "tests/")) for n in names)
