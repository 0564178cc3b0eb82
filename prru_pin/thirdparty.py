"""The closed-loop descriptions published by others that the zoo has rows for
(:data:`THIRDPARTY`, names ``thirdparty:<source>/<robot>``), and their loading: the URDF with
its loop sidecar (:mod:`prru_pin.formats.sidecar`) from the package's ``urdf/thirdparty`` folder,
whose README gives for each source its URL, commit, licence and what was changed.
:mod:`prru_pin.zoo` imports these names too (their home before this module)."""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass
from pathlib import Path

from .exceptions import UnknownNameError
from .formats.sidecar import declare_sidecar_closures
from .loading import load_model_from_string
from .model import ClosedLoopModel

#: Prefix of the third-party rows' names; their folder in the ``prru_pin.urdf`` data package.
THIRDPARTY_PREFIX = "thirdparty:"
THIRDPARTY_FOLDER = "thirdparty"


@dataclass(frozen=True)
class ThirdParty:
    """A closed-loop description published by others, as the zoo loads it.

    Attributes:
        name: ``thirdparty:<source>/<robot>``; look-ups ignore case.
        description: one line for people.
        folder: ``<source>/<robot>``, in the package's ``urdf/thirdparty`` folder.
        measured_frame: the measured link (the files declare none).
        locked: joints held (``load_model``'s ``locked``): the idle spins the published loops
            leave (two coaxial revolutes, a rod's spin between two balls).
        urdf: the URDF file of the folder; sidecar: its loop sidecar (Gepetto's YAML).
    """

    name: str
    description: str
    folder: str
    measured_frame: str
    locked: tuple[str, ...] = ()
    urdf: str = "robot.urdf"
    sidecar: str = "robot.yaml"

    @property
    def path(self) -> Path:
        """The URDF file."""
        files = importlib.resources.files("prru_pin.urdf").joinpath(THIRDPARTY_FOLDER)
        return Path(str(files)) / self.folder / self.urdf


def _gepetto(robot: str, description: str, measured: str, *locked: str, **kw: str) -> ThirdParty:
    name = f"{THIRDPARTY_PREFIX}gepetto/{robot}"
    return ThirdParty(name, description, f"gepetto/{robot}", measured, tuple(locked), **kw)


#: The third-party rows (Gepetto/example-parallel-robots; ``urdf/thirdparty/gepetto/README.md``).
THIRDPARTY: tuple[ThirdParty, ...] = (
    _gepetto(
        "5bar_linkage",
        "planar five-bar, its hinge a 6d loop between two coaxial spins (one held)",
        "effector",
        "closedloop1_B",
    ),
    _gepetto(
        "5bar_linkage_iso3d",
        "spatial five-bar closed by a ball (3d) loop",
        "effector",
    ),
    _gepetto(
        "5bar_linkage_iso6d",
        "spatial five-bar, S = 3 revolutes, closed by a 6d loop",
        "effector",
    ),
    _gepetto(
        "robot_delta",
        "planar Delta-like 2-DOF with a parallelogram, 3 hinge loops (spins held)",
        "eff",
        "closedloop*_B",
    ),
    _gepetto(
        "talos_like",
        "TALOS-like leg, ankle driven by an S-S rod (6d loop; one ball revolute held), "
        "passive joints re-zeroed at an assembled pose",
        "foot",
        "ankle_rod_2_rev2",
        urdf="robot_assembled.urdf",
    ),
    _gepetto(
        "cassie_like",
        "Cassie-like leg, knee and ankle driven by S-S rods (6d loops; a ball revolute of each "
        "held), passive joints re-zeroed at an assembled pose",
        "foot",
        "foot_2_half_planta_rode_2_rev2",
        "tigh_half_hachil_rode_2_rev2",
        urdf="robot_assembled.urdf",
    ),
)


def thirdparty_names() -> tuple[str, ...]:
    """Names of the third-party rows, in the zoo's order."""
    return tuple(t.name for t in THIRDPARTY)


def thirdparty(name: str) -> ThirdParty:
    """The third-party entry of a name (case ignored).

    Raises:
        UnknownNameError: no such entry (the message lists the names).
    """
    for t in THIRDPARTY:
        if t.name.lower() == name.lower():
            return t
    raise UnknownNameError("third-party description", name, thirdparty_names())


def load_thirdparty(name: str) -> ClosedLoopModel:
    """Load a third-party description as the zoo does: the URDF with its sidecar's loops and
    motors (:func:`prru_pin.formats.sidecar.declare_sidecar_closures`), its measured frame and
    locks.

    Raises:
        UnknownNameError: no such entry.
        UrdfError, ConvergenceError: the description does not load or its home does not close.
    """
    entry = thirdparty(name)
    path = entry.path
    xml = declare_sidecar_closures(
        path.read_text(encoding="utf-8"), path.with_name(entry.sidecar), source=str(path)
    )
    return load_model_from_string(
        xml, source=str(path), measured_frame=entry.measured_frame, locked=entry.locked
    )


__all__ = [
    "THIRDPARTY",
    "THIRDPARTY_FOLDER",
    "THIRDPARTY_PREFIX",
    "ThirdParty",
    "load_thirdparty",
    "thirdparty",
    "thirdparty_names",
]
