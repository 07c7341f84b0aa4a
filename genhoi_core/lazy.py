"""Package attributes loaded on first use (PEP 562), for packages whose submodules are costly to import."""

from __future__ import annotations

import importlib
from typing import Callable


def lazy_attributes(package: str, exports: dict[str, str],
                    module_globals: dict) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package``: ``exports`` maps a name to its submodule.

    Usage, in the package's ``__init__.py``::

        __getattr__, __dir__ = lazy_attributes(__name__, _EXPORTS, globals())
    """
    def __getattr__(name: str):
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{module}"), name)

    def __dir__() -> list[str]:
        return sorted(set(module_globals) | set(exports))

    return __getattr__, __dir__
