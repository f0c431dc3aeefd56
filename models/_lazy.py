"""PEP 562 lazy re-exports for the subpackages' ``__init__`` (the import cost comes at first use).

``import servoforge.models`` must stay cheap (no CasADi graph building, no matplotlib): each
subpackage lists its public names with the submodule that defines them, and the module-level
``__getattr__`` built here imports that submodule on first access.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping
from typing import Any


def lazy_exports(
    package: str, names: Mapping[str, str], submodules: Iterable[str]
) -> tuple[list[str], Callable[[str], Any], Callable[[], list[str]]]:
    """``(__all__, __getattr__, __dir__)`` of a package with lazily imported public names.

    Parameters
    ----------
    package
        The package's ``__name__``.
    names
        Public name -> the submodule (relative, dotted: ``"mfc.simulation"``) defining it.
    submodules
        Public submodules, importable as attributes (``from servoforge.models import plant``).
    """
    subs = tuple(submodules)
    clash = set(names) & set(subs)
    if clash:  # a name shadowing a submodule would change meaning once the submodule loads
        raise ValueError(f"{package}: names equal to submodules: {sorted(clash)}")
    public = sorted(set(names) | set(subs))

    def __getattr__(attr: str) -> Any:
        if attr in names:
            return getattr(importlib.import_module(f"{package}.{names[attr]}"), attr)
        if attr in subs:
            return importlib.import_module(f"{package}.{attr}")
        raise AttributeError(f"module {package!r} has no attribute {attr!r}")

    def __dir__() -> list[str]:
        return public

    return public, __getattr__, __dir__
