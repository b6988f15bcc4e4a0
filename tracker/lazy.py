"""A package's names imported when first used (PEP 562's module ``__getattr__``).

For the packages whose modules bring heavy libraries (scipy.spatial,
scipy.stats, filterpy): their light names (options, result types) are
imported with the package, the heavy ones only by the first caller that
uses them, so that a run which never does that work never pays for it.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping

__all__ = ["lazy_names"]


def lazy_names(package: str, names: Mapping[str, str]) -> Callable[[str], object]:
    """The ``__getattr__`` of ``package``: each of ``names`` imported from its module on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    names : mapping of str to str
        Name -> the module holding it (absolute, or relative to ``package``).

    Returns
    -------
    callable
        To be bound as the package's ``__getattr__``; it raises
        AttributeError for any other name, as a module does.
    """
    def __getattr__(name: str) -> object:
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(names[name], package), name)
        setattr(sys.modules[package], name, value)  # found directly next time
        return value

    return __getattr__
