"""The packages' public faces, loaded on first use (PEP 562).

A package's ``__init__`` names what users script against and where it lives::

    __all__, __getattr__, __dir__ = public(__name__, {"Execution": "cosim.execution", ...})

``import cosim`` then costs nothing, ``cosim.Execution`` imports ``cosim.execution`` the first
time it is asked for, and ``from cosim import Execution`` works as for an eager import.  For
type checkers the ``__init__`` repeats the names in an ``if TYPE_CHECKING:`` block;
``tests/test_public.py`` checks that both lists agree and that every name resolves
(``docs/design.md``, the public face).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def public(package: str, where: Mapping[str, str]
           ) -> tuple[list[str], Callable[[str], Any], Callable[[], list[str]]]:
    """``(__all__, __getattr__, __dir__)`` for ``package`` exporting ``where``'s names, each
    from its module."""
    namespace = importlib.import_module(package).__dict__

    def dir_() -> list[str]:
        return sorted(set(namespace) | set(where))

    return list(where), moved(package, where), dir_


def moved(module: str, where: Mapping[str, str]) -> Callable[[str], Any]:
    """A ``__getattr__`` for ``module`` that finds each name of ``where`` in its module on
    first use (a public face's names, or names that moved to another module and stay
    importable from the old one without an import cycle)."""
    namespace = importlib.import_module(module).__dict__

    def getattr_(name: str) -> Any:
        home = where.get(name)
        if home is None:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(home), name)
        namespace[name] = value  # found once; later lookups do not come here
        return value

    return getattr_
