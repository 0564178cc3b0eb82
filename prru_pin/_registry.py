"""Registries of named extension classes, each class checked when it registers.

A registry maps a name, read from a class attribute of the registered class (``name`` of a
measurement kind, ``type`` of a closure type), to the class. :meth:`Registry.add` refuses, with a
:class:`prru_pin.exceptions.RegistrationError`, a class that is not a subclass of the registry's
base, that leaves abstract members (the ones an extension must write) or other required members
undefined, whose name is no non-empty string, or whose name another class holds already, unless
``replace=True``. Registering a class again (the same module and qualified name: a module
reloaded) replaces it silently.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Generic, TypeVar

from .exceptions import RegistrationError, UnknownNameError

_C = TypeVar("_C", bound=type)


def _qualified(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


class Registry(dict[str, _C], Generic[_C]):
    """Classes by name (a dict: read it as one; register with :meth:`add`).

    Args:
        what: what it holds, for messages (``"measurement kind"``).
        key: the class attribute holding the name (``"name"``, ``"type"``).
        base: the class every registered class derives from.
        required: class attributes a class must define besides its abstract members (class
            constants without a default, e.g. ``dim``).
    """

    def __init__(self, what: str, key: str, base: type, required: Sequence[str] = ()):
        super().__init__()
        self.what = what
        self.key = key
        self.base = base
        self.required = tuple(required)

    def add(self, cls: _C, *, replace: bool = False) -> _C:
        """Register ``cls`` under its name; returns it (for use in a class decorator).

        Raises:
            RegistrationError: see the module doc; the message names the existing class of a
                duplicate name.
        """
        name = getattr(cls, self.key, None) if isinstance(cls, type) else None
        if not isinstance(cls, type) or not issubclass(cls, self.base):
            raise RegistrationError(
                self.what,
                name,
                cls if isinstance(cls, type) else type(cls),
                f"not a subclass of {_qualified(self.base)}",
            )
        if not isinstance(name, str) or not name.strip():
            raise RegistrationError(
                self.what, name, cls, f"its {self.key} must be a non-empty string"
            )
        missing = sorted(
            {*getattr(cls, "__abstractmethods__", ())} if inspect.isabstract(cls) else set()
        ) + [m for m in self.required if not hasattr(cls, m)]
        if missing:
            raise RegistrationError(
                self.what, name, cls, f"it does not define {', '.join(missing)}"
            )
        existing = self.get(name)
        if existing is not None and not replace and _qualified(existing) != _qualified(cls):
            raise RegistrationError(
                self.what,
                name,
                cls,
                f"{name!r} is {_qualified(existing)} already; pass replace=True to replace it",
            )
        self[name] = cls
        return cls

    def decorator(self, cls: _C | None, replace: bool) -> _C | Callable[[_C], _C]:
        """:meth:`add` as a class decorator, bare (``@register``) or called
        (``@register(replace=True)``)."""
        if cls is None:
            return lambda c: self.add(c, replace=replace)
        return self.add(cls, replace=replace)

    def lookup(self, name: str) -> _C:
        """The class registered under ``name``.

        Raises:
            UnknownNameError: no class of that name (the message lists the registered names).
        """
        if name not in self:
            raise UnknownNameError(self.what, name, tuple(self))
        return self[name]


__all__ = ["Registry"]
