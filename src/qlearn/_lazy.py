"""Names a package offers but imports on first use (PEP 562), so that importing it stays cheap.

`qlearn`, `qlearn.cli`, `qlearn.agents`, `qlearn.training` and `qlearn.runs` import without JAX:
each maps the names it offers to the modules that define them, and `lazy_names` makes the
package's `__getattr__` and `__dir__` from that map.
"""

from __future__ import annotations

import importlib
import sys
from typing import Callable


def homes_of(modules: dict[str, tuple[str, ...]]) -> dict[str, str]:
    """{module: (name, ...)} turned into {name: module}."""
    return {name: module for module, names in modules.items() for name in names}


def lazy_names(package: str, homes: dict[str, str], remember: bool = False) -> tuple[Callable, Callable]:
    """`(__getattr__, __dir__)` for `package`, whose names `homes` maps to their modules.

    Args:
        package: the package's `__name__`.
        homes: {name: module that defines it}.
        remember: store each name in the package once read, so later reads skip `__getattr__`
            (then a test's monkeypatch of the defining module is not seen through the package).
    """

    def __getattr__(name: str):
        if name not in homes:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(homes[name]), name)
        if remember:
            setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(homes))

    return __getattr__, __dir__
