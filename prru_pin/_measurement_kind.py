"""The measurement-kind protocol: :class:`MeasurementKind`, its required members and defaults.

The protocol is described in :mod:`prru_pin.measures`, which exports the class with the registry
and the shipped kinds; this module holds the class alone (numpy, Pinocchio and the unit checks).
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._unit_checks import spread_problem
from .conventions import TWIST_LABELS


@dataclass(frozen=True, eq=False)
class MeasurementKind(ABC):
    """What a measuring device reads from the measured frame; see the module doc.

    Five members are required (abstract): ``name``, :attr:`residual_units`, :meth:`predict`,
    :meth:`residual`, :meth:`twist_jacobian`. The others are optional parts with defaults, in
    four groups: the error model (:attr:`dim` .. :attr:`noise_groups`), the file schema
    (:attr:`columns` .. :meth:`check_row`), simulation (:meth:`add_noise` ..
    :meth:`with_reflector`) and registration (:meth:`point` .. :meth:`diagnose`).

    Kinds are values: two kinds are equal when they are of the same class with equal fields
    (e.g. the same reflector point).
    """

    #: Registry name (``--measure NAME``).
    name: ClassVar[str]
    #: Device-registration directions (indices into ``vx .. wz``) the measurement determines.
    device_components: ClassVar[tuple[int, ...]] = (0, 1, 2, 3, 4, 5)
    #: The reading's derivative is the measured frame's local twist itself
    #: (:meth:`reading_jacobian` is the identity): the identification Jacobian skips it.
    reads_local_twist: ClassVar[bool] = False

    def _key(self) -> tuple[bytes, ...]:
        return tuple(
            np.asarray(getattr(self, f.name), dtype=float).tobytes()
            for f in dataclasses.fields(self)
        )

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash((type(self), self._key()))

    @property
    @abstractmethod
    def residual_units(self) -> tuple[str, ...]:
        """Unit of each residual row (``"m"`` or ``"rad"``), ``dim`` of them."""

    @abstractmethod
    def predict(self, dMm: pin.SE3) -> np.ndarray:
        """(width,) noise-free reading of a device that sees the measured frame at ``dMm``."""

    @abstractmethod
    def residual(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        """(dim,) measured minus predicted [m, rad] (a twist for poses)."""

    @abstractmethod
    def twist_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        """(dim, 6) d residual / d nu for ``dMm -> dMm exp(nu)`` (nu LOCAL, linear first)."""

    # ---- the error model: weights, the measured block, the marker points of a marker set
    @property
    def dim(self) -> int:
        """Rows of the residual of one measurement (``len(residual_units)``)."""
        return len(self.residual_units)

    def weights(self, noise_position: float, noise_orientation: float) -> np.ndarray:
        """(dim,) residual weights 1 / sigma [1/m, 1/rad]: by each row's unit."""
        sigma = {"m": noise_position, "rad": noise_orientation}
        return np.array([1 / sigma[u] for u in self.residual_units])

    @property
    def block_components(self) -> tuple[int, ...]:
        """Indices (into ``vx .. wz``) of the measured frame's error twist the measurement sees
        (default: all six; fewer when the reading cannot tell some apart, e.g. a point)."""
        return (0, 1, 2, 3, 4, 5)

    @property
    def block_labels(self) -> tuple[str, ...]:
        """Parameter labels of :attr:`block_components` (``platform.<label>``)."""
        return tuple(TWIST_LABELS[i] for i in self.block_components)

    def block_map(self) -> np.ndarray:
        """(len(block_components), 6) the measured frame's block entries equivalent to a local
        twist of the frame (what the measurement sees of it)."""
        return np.eye(6)[list(self.block_components)]

    def reading_jacobian(self, dMm: pin.SE3) -> np.ndarray:
        """(dim, 6) derivative of the reading for ``dMm -> dMm exp(nu)`` at a perfect prediction:
        minus :meth:`twist_jacobian` there (the residual is measured minus predicted)."""
        return -self.twist_jacobian(dMm, self.predict(dMm))

    @property
    def points_unknown(self) -> bool:
        """Whether the measured block holds the kind's own unknowns, the points of its markers
        in the measured frame (3 per marker), instead of a twist of the frame (default: no)."""
        return False

    def points_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        """(dim, 3 k) d residual / d (marker point displacements) for kinds whose points are
        unknown; (dim, 0) for the others."""
        return np.zeros((self.dim, 0))

    def with_points_moved(self, displacements: np.ndarray) -> MeasurementKind:
        """The kind with its marker points moved by (3 k,) [m] displacements in the measured
        frame (kinds whose points are unknown; the others have none: returned as they are)."""
        return self

    @property
    def noise_groups(self) -> tuple[tuple[str, tuple[int, ...]], ...]:
        """The parts of a reading that may have a noise of their own (a marker set: each
        marker's 3 residual rows), as ``(name, residual row indices)``; empty (the default) when
        the reading has one noise per residual unit."""
        return ()

    # ---- the file schema: CSV columns and units, detection from a file's columns, a row check
    @property
    def columns(self) -> tuple[str, ...]:
        """CSV columns of one measurement, in order (default: ``name``, or ``name1 .. namek``)."""
        if self.dim == 1:
            return (self.name,)
        return tuple(f"{self.name}{i}" for i in range(1, self.dim + 1))

    @property
    def column_units(self) -> tuple[str, ...]:
        """Unit of each column: ``"m"`` (a length: scaled when a file is in other units),
        ``"rad"`` or ``""`` (default: the residual's, one column per row)."""
        return self.residual_units

    @property
    def width(self) -> int:
        """Values per measurement (``len(columns)``)."""
        return len(self.columns)

    @classmethod
    def fixed_columns(cls) -> tuple[str, ...] | None:
        """The columns of every kind of this class, or None when they depend on its
        configuration (a number of markers); default: those of ``cls()``."""
        return cls().columns

    @classmethod
    def from_columns(cls, names: set[str]) -> MeasurementKind | None:
        """The kind a file with these columns holds, configured from them; None when they do
        not all appear. Kinds with fixed columns need not override it."""
        columns = cls.fixed_columns()
        return cls() if columns is not None and set(columns) <= names else None

    @classmethod
    def columns_text(cls) -> str:
        """The kind's columns, for messages."""
        return ", ".join(cls.fixed_columns() or ())

    def check_row(self, values: np.ndarray, tol: float) -> tuple[np.ndarray, str | None]:
        """A reading as read from a file, normalised, and what is wrong with it (None: fine).

        Args:
            values: (width,) the values of one row, in ``columns`` order.
            tol: the tolerance of a unit check, for kinds that have one (quaternions).
        """
        return values, None

    # ---- simulation: a noisy reading, error norms, the configuration a prediction needs
    def add_noise(
        self,
        value: np.ndarray,
        rng: np.random.Generator,
        noise_position: float,
        noise_orientation: float,
    ) -> np.ndarray:
        """(width,) a noisy reading of a noise-free ``value`` (simulation): a normal draw per
        column, of the noise of its unit (none for a column without one)."""
        sigma = {"m": noise_position, "rad": noise_orientation, "": 0.0}
        return value + rng.normal(0.0, np.array([sigma[u] for u in self.column_units]))

    def errors(self, dMm: pin.SE3, measured: np.ndarray) -> tuple[float, float]:
        """(position error [m], orientation error [rad] or NaN) of a prediction: the norms of
        the residual's rows in m and in rad (NaN without such rows)."""
        r = self.residual(dMm, measured)
        norms = []
        for unit in ("m", "rad"):
            rows = [i for i, u in enumerate(self.residual_units) if u == unit]
            norms.append(float(np.linalg.norm(r[rows])) if rows else float("nan"))
        return norms[0], norms[1]

    def require_configured(self) -> None:  # noqa: B027 - a hook: most kinds need nothing
        """Raise when the kind lacks what it needs to predict readings (default: nothing)."""

    @property
    def takes_reflector(self) -> bool:
        """Whether the kind measures points of the measured frame that :meth:`with_reflector`
        sets (a ``reflector`` field; a pose measures none)."""
        return "reflector" in {f.name for f in dataclasses.fields(self)}

    def with_reflector(self, reflector: ArrayLike | None) -> MeasurementKind:
        """The same kind measuring another point of the measured frame: its ``reflector`` field
        replaced (``dataclasses.replace``, so validated as at construction); kinds without
        one are returned as they are."""
        if not self.takes_reflector:
            return self
        # the field is a subclass's: the changes go by name, as replace() takes them
        return dataclasses.replace(self, **{"reflector": reflector})

    # ---- registration: the points and frames a rigid registration and the unit check use
    def point(self, dMm: pin.SE3) -> np.ndarray | None:
        """(3,) the measured point of a prediction, for a rigid registration (None: no point)."""
        return None

    def measured_point(self, measured: np.ndarray) -> np.ndarray | None:
        """(3,) the measured point of a reading (None: the kind reads no 3-D point)."""
        return None

    def measured_frame(self, measured: np.ndarray) -> pin.SE3 | None:
        """The measured frame of a reading when it fixes one (a pose), else None."""
        return None

    def diagnose(self, oMplatform: Sequence[pin.SE3], measured: np.ndarray) -> str | None:
        """What makes readings unfit for a model's predictions, when it is plain (None: nothing).

        Frame-free checks, before any registration: the distances between the measured points
        against the predicted ones (a file in millimetres reads 1000 times farther apart).

        Args:
            oMplatform: m predicted measured frames in ``base``.
            measured: (m, width) the readings.
        """
        points = [self.measured_point(v) for v in measured]
        if len(points) < 2 or points[0] is None:
            return None
        return spread_problem(np.array([self.point(P) for P in oMplatform]), np.array(points))


__all__ = ["MeasurementKind"]
