"""Packages whose public names load on first use (PEP 562), so that importing one part
of crowdtrack (the CLI's parsers, say) does not import numpy, scipy or OpenCV."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Iterable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, where: Mapping[str, str], submodules: Iterable[str],
                 exported: Iterable[str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``: a name of ``where`` is taken from its
    module on first use, a name of ``submodules`` is that submodule; each is then kept in
    the package's namespace."""
    subs = frozenset(submodules)
    names = tuple(exported)

    def getattr_(name: str) -> Any:
        if name in where:
            value = getattr(importlib.import_module(where[name]), name)
        elif name in subs:
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        setattr(sys.modules[package], name, value)
        return value

    def dir_() -> list[str]:
        return sorted({*vars(sys.modules[package]), *names, *subs})

    return getattr_, dir_
