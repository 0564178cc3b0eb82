"""Public names of a package imported on first use (PEP 562): the package's and its tiers'.

:func:`lazy_attributes` makes the module ``__getattr__`` and ``__dir__`` of a package whose
``__init__`` imports none of its modules: a public name loads its module on first use (then it is
kept in the package), and a submodule name imports that submodule. Standard library only: the
console entry point imports the package before numpy and Pinocchio.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping, MutableMapping


def lazy_attributes(
    package: str,
    module_of: Mapping[str, str],
    public: Iterable[str],
    namespace: MutableMapping[str, object],
) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of a lazy package.

    Args:
        package: the package's dotted name (its ``__name__``).
        module_of: public name -> the module (relative to ``package``) that defines it.
        public: the package's ``__all__``.
        namespace: the package's ``globals()``, where a loaded name is kept.

    Returns:
        ``(__getattr__, __dir__)``, to assign at the package's top level.
    """

    def getattr_(name: str) -> object:
        """A public name, or a submodule, imported on first use (then kept in the package)."""
        module = module_of.get(name)
        if module is not None:
            value = getattr(importlib.import_module(f".{module}", package), name)
            namespace[name] = value
            return value
        if not name.startswith("__"):  # ``package.submodule`` without importing it first
            try:
                return importlib.import_module(f".{name}", package)
            except ModuleNotFoundError as exc:
                if exc.name != f"{package}.{name}":  # a dependency of the submodule: its error
                    raise
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def dir_() -> list[str]:
        return sorted({*namespace, *public})

    return getattr_, dir_


__all__ = ["lazy_attributes"]
