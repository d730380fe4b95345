"""
Names a package serves from its submodules on first use (PEP 562).

``tethered_ukf.bag`` and ``tethered_ukf.sim`` keep their heavy parts (rosbags' reader and
writer, the simulator and scipy) out of an import that only needs their light ones: a
command that refuses a bad option must not wait for them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any

__all__ = ['lazy_names']


def lazy_names(package: str, names: Mapping[str, str], namespace: Mapping[str, Any]
               ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """
    Return a package's ``__getattr__`` and ``__dir__`` for names of its submodules.

    Parameters
    ----------
    package
        The package's ``__name__``.
    names
        Name -> the submodule (relative to the package) that defines it.
    namespace
        The package's ``globals()``, for ``__dir__``.

    """
    def __getattr__(name: str) -> Any:
        if name in names:
            return getattr(import_module(f'.{names[name]}', package), name)
        raise AttributeError(f'module {package!r} has no attribute {name!r}')

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(names))

    return __getattr__, __dir__
