"""The import paths of modules that moved into subpackages, kept working (issue 19).

``import prru_pin.io``, ``from prru_pin.sdf import sdf_to_urdf``, ``prru_pin.export`` ... keep
working after the modules moved into the tiers (:mod:`prru_pin.formats`): :func:`install` puts a
finder on :data:`sys.meta_path` that answers an old dotted name (:data:`ALIASES`) with the module
it moved to, imported under its new name. The old name is bound to that same module object
(``prru_pin.io is prru_pin.formats.measurements``), so a monkeypatch through either path is seen
by both, and no warning is given: the old paths are kept, not deprecated.

The package ``__init__`` calls :func:`install` before anything else imports a submodule. This
module imports the standard library only (the console entry point imports the package before its
heavy dependencies).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
from collections.abc import Sequence
from types import ModuleType

#: Old dotted name (relative to ``prru_pin``) -> the module it moved to. Read by
#: ``scripts/_rewrite_imports.py`` (with ``ast``) to rewrite the old paths in the sources.
ALIASES: dict[str, str] = {
    "io": "formats.measurements",
    "sdf": "formats.sdf",
    "onshape": "formats.onshape",
    "mjcf": "formats.mjcf",
    "sidecar": "formats.sidecar",
    "reduction": "formats.reduction",
    "export": "formats.export",
    "mjcf_export": "formats.mjcf_export",
    "bags": "formats.bags",
    "mocap": "formats.mocap",
    "stillness": "formats.stillness",
    "conventional": "calibration.conventional",
}
_PACKAGE = __name__.rpartition(".")[0]


class _AliasLoader(importlib.abc.Loader):
    """Loads an old name as the module of its new name (imported under the new name)."""

    def __init__(self, target: str) -> None:
        self.target = target
        self.target_spec: importlib.machinery.ModuleSpec | None = None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        module = importlib.import_module(self.target)
        self.target_spec = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        """Give the module back its own spec, which the import system set to the old name's.

        The module is already executed; its ``__name__`` stays the new one (the import system
        does not overwrite a set ``__name__``), so pickles, tracebacks and :func:`importlib.reload`
        name the real module.
        """
        module.__spec__ = self.target_spec


class AliasFinder(importlib.abc.MetaPathFinder):
    """A meta path finder mapping each old dotted name of :data:`ALIASES` to its new module."""

    def __init__(self, aliases: dict[str, str], package: str = _PACKAGE) -> None:
        self.targets = {f"{package}.{old}": f"{package}.{new}" for old, new in aliases.items()}

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None = None,
        target: ModuleType | None = None,
    ) -> importlib.machinery.ModuleSpec | None:
        """The spec of an old name (loading its new module), or None for any other name."""
        new = self.targets.get(fullname)
        if new is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _AliasLoader(new))


def install() -> AliasFinder:
    """Put the finder of :data:`ALIASES` on :data:`sys.meta_path` (once; returns it)."""
    for finder in sys.meta_path:
        if isinstance(finder, AliasFinder):
            return finder
    finder = AliasFinder(ALIASES)
    # First: an old name must never reach the path finder (a stale io.py left in an installed
    # tree would shadow the moved module).
    sys.meta_path.insert(0, finder)
    return finder
