"""Lazy package exports (PEP 562): a package names its entry points once, and a submodule's
objects are imported on first use, so importing one light module of a package (a settings
dataclass, say) does not import the package's heavy modules."""

from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(
    package: str, exports: dict[str, tuple[str, ...]]
) -> tuple[Callable[[str], object], Callable[[], list[str]], list[str]]:
    """(__getattr__, __dir__, __all__) for `package`: exports maps a submodule (relative
    name) to the names it provides; a name given twice raises ValueError."""
    where: dict[str, str] = {}
    for module, names in exports.items():
        for name in names:
            if name in where:
                raise ValueError(f"{package}: {name} exported by {where[name]} and {module}")
            where[name] = module
    public = sorted(where)

    def __getattr__(name: str):
        if name in where:
            return getattr(importlib.import_module(f"{package}.{where[name]}"), name)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return public

    return __getattr__, __dir__, public
