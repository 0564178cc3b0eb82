"""Measurement kinds, one small class per kind, and the container of measured data.

A measurement kind says what a measuring device reads from the robot's measured frame and how
a model's prediction is compared with it. With ``device_M_measured`` (``dMm``) the predicted
measured frame in the device's frame, a kind is its math, five members it must write (the
abstract members of :class:`MeasurementKind`):

- ``name``: its registry name (``--measure NAME``);
- ``residual_units``: the unit of each residual row (``"m"`` or ``"rad"``; ``dim`` rows);
- :meth:`MeasurementKind.predict`: the values the device reads for ``dMm`` (noise-free);
- :meth:`MeasurementKind.residual`: ``r(dMm, measured)`` (dim,), zero for a perfect model, in
  SI units;
- :meth:`MeasurementKind.twist_jacobian`: ``dr / dnu`` (dim, 6) for ``dMm -> dMm exp(nu)``,
  ``nu`` a twist of the measured frame in its own (LOCAL) frame. The device registration's
  Jacobian follows from it (``device_M_base -> device_M_base exp(xi)`` moves ``dMm`` by
  ``nu = Ad(oMm^-1) xi``), and so does the identification Jacobian of any error parameter.

Everything else has a default that a kind overrides only where it differs:

- the error model: ``weights`` (1 / noise by the residual's units), ``block_components`` (the
  components of the measured frame's own error twist the kind sees; default all six, a point
  three), ``device_components``, and for a marker set whose points are unknown
  (:attr:`MeasurementKind.points_unknown`) the points, 3 per marker, with
  :meth:`MeasurementKind.points_jacobian`;
- the file schema: the CSV ``columns`` (default: one per residual row, named after the kind)
  and their units, detection from a file's columns, a row check;
- simulation: the noise of a reading by its columns' units, error norms;
- registration: the points and frames a rigid registration and the unit diagnosis use
  (default: none).

Kinds are registered by name with :func:`register_measurement` (which checks the class and
refuses a name another class holds unless ``replace=True``); :func:`measurement_kind` resolves a
name, :func:`detect_kind` the columns of a file. Adding a kind is one subclass (in its own module
or here) plus its registration; nothing else asks which kind it holds.
:func:`prru_pin.testing.check_measurement_kind` checks a kind's shapes, units and Jacobians.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar, NamedTuple, TypeVar, overload

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._registry import Registry
from ._unit_checks import quaternion_order_problem, spread_problem
from .conventions import POINT_LABELS, TWIST_LABELS
from .exceptions import InvalidValueError, MeasurementError

#: Default measurement noise of a laser tracker: 10 um per axis [m], 20 urad per axis [rad].
NOISE_POSITION = 10e-6
NOISE_ORIENTATION = 20e-6
#: Units of a residual row (a length, an angle; weighted by the position or orientation noise).
RESIDUAL_UNITS = ("m", "rad")
#: Units of a CSV column (``""``: no unit, e.g. a quaternion's components: neither scaled nor
#: given noise by the defaults).
COLUMN_UNITS = ("m", "rad", "")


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


_REGISTRY: Registry[type[MeasurementKind]] = Registry("measurement kind", "name", MeasurementKind)
_K = TypeVar("_K", bound=type[MeasurementKind])


@overload
def register_measurement(cls: _K, *, replace: bool = False) -> _K: ...
@overload
def register_measurement(cls: None = None, *, replace: bool = False) -> Callable[[_K], _K]: ...
def register_measurement(cls=None, *, replace=False):
    """Class decorator (``@register_measurement`` or ``@register_measurement(replace=True)``):
    make a measurement kind available by name and in file detection.

    Raises:
        RegistrationError: not a :class:`MeasurementKind`, a required member left undefined
            (the message names it), an empty ``name``, or a name another class holds (without
            ``replace=True``; the message names that class).
    """
    return _REGISTRY.decorator(cls, replace)


def measurement_kinds() -> tuple[str, ...]:
    """Names of the registered measurement kinds."""
    return tuple(_REGISTRY)


def measurement_kind(
    kind: str | MeasurementKind, *, reflector: ArrayLike | None = None
) -> MeasurementKind:
    """A measurement kind from its name (or as given), measuring ``reflector`` when it is a point.

    Raises:
        UnknownNameError: no kind of that name.
    """
    if isinstance(kind, MeasurementKind):
        return kind.with_reflector(reflector) if reflector is not None else kind
    return _REGISTRY.lookup(kind)().with_reflector(reflector)


def detect_kind(columns: Sequence[str], source: str) -> MeasurementKind | None:
    """The kind whose columns a file has: the registered kind with the most columns all present.

    Returns:
        The kind, or None when no kind's columns are all present (see :func:`missing_columns`).

    Raises:
        MeasurementError: a kind's columns are only partly present beyond the detected kind's
            (e.g. some of a pose's quaternion columns); the message names both kinds' columns.
    """
    names = set(columns)
    found = [k for k in (cls.from_columns(names) for cls in _REGISTRY.values()) if k is not None]
    if not found:
        return None
    best = max(found, key=lambda k: k.width)
    partial = [
        k
        for k in _fixed_kinds()
        if set(best.columns) < set(k.columns) and set(k.columns) & names - set(best.columns)
    ]
    if partial:  # the one closest to complete is the likeliest intent
        k = min(partial, key=lambda k: len(set(k.columns) - names))
        have = [c for c in k.columns if c in names and c not in best.columns]
        missing = [c for c in k.columns if c not in names]
        raise MeasurementError(
            source,
            f"only some {k.name} columns: has {', '.join(have)}, missing "
            f"{', '.join(missing)}; give all of {', '.join(k.columns)} ({k.name} "
            f"measurements) or none ({best.name})",
        )
    return best


class _Fixed(NamedTuple):
    name: str
    columns: tuple[str, ...]


def _fixed_kinds() -> list[_Fixed]:
    """The registered kinds whose columns do not depend on their configuration."""
    fixed = ((k.name, k.fixed_columns()) for k in _REGISTRY.values())
    return [_Fixed(name, columns) for name, columns in fixed if columns is not None]


def missing_columns(columns: Sequence[str]) -> tuple[str, ...]:
    """The absent columns of the registered kind that is closest to complete."""
    names = set(columns)
    # the kind sharing the most columns with the file, then the one missing the fewest
    closest = min(
        _fixed_kinds(),
        key=lambda k: (-len(set(k.columns) & names), len(set(k.columns) - names)),
    )
    return tuple(c for c in closest.columns if c not in names)


def kinds_description() -> str:
    """Every registered kind with its columns, for messages."""
    return "; ".join(f"{k.name}: {k.columns_text()}" for k in _REGISTRY.values())


def _reflector(value: ArrayLike | None) -> np.ndarray:
    point = np.zeros(3) if value is None else np.asarray(value, dtype=float).reshape(-1)
    if point.shape != (3,) or not np.isfinite(point).all():
        raise InvalidValueError("reflector", np.asarray(value).tolist(), "3 finite values [m]")
    point.setflags(write=False)
    return point


@register_measurement
@dataclass(frozen=True, eq=False)
class PoseMeasurement(MeasurementKind):
    """The full pose of the measured frame: position [m] and unit quaternion ``x, y, z, w``.

    .. math:: r = \\log_6\\big((^dM_m)^{-1} \\, ^dM_{measured}\\big), \\quad
              \\frac{\\partial r}{\\partial \\nu} = -J_{\\log_6}(E) \\, Ad(E^{-1})

    a twist of the predicted measured frame (linear [m], angular [rad]).
    """

    name: ClassVar[str] = "pose"
    reads_local_twist: ClassVar[bool] = True
    columns: ClassVar[tuple[str, ...]] = ("x", "y", "z", "qx", "qy", "qz", "qw")
    column_units: ClassVar[tuple[str, ...]] = ("m", "m", "m", "", "", "", "")
    residual_units: ClassVar[tuple[str, ...]] = ("m", "m", "m", "rad", "rad", "rad")

    def predict(self, dMm: pin.SE3) -> np.ndarray:
        return pin.SE3ToXYZQUAT(dMm)

    def residual(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        return pin.log6(dMm.actInv(pin.XYZQUATToSE3(measured))).vector

    def twist_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        E = dMm.actInv(pin.XYZQUATToSE3(measured))
        return -pin.Jlog6(E) @ E.inverse().action

    def reading_jacobian(self, dMm: pin.SE3) -> np.ndarray:
        # exactly the identity: the reading of a pose is the local twist itself (the generic rule
        # would go through a quaternion round trip, off by rounding)
        return np.eye(6)

    def add_noise(self, value, rng, noise_position, noise_orientation) -> np.ndarray:
        dMm = pin.XYZQUATToSE3(value)
        noisy = pin.SE3(
            dMm.rotation @ pin.exp3(rng.normal(0, noise_orientation, 3)),
            dMm.translation + rng.normal(0, noise_position, 3),
        )
        return pin.SE3ToXYZQUAT(noisy)

    def errors(self, dMm: pin.SE3, measured: np.ndarray) -> tuple[float, float]:
        meas = pin.XYZQUATToSE3(measured)
        return (
            float(np.linalg.norm(dMm.translation - meas.translation)),
            float(np.linalg.norm(pin.log3(dMm.rotation.T @ meas.rotation))),
        )

    def point(self, dMm: pin.SE3) -> np.ndarray:
        return dMm.translation.copy()

    def measured_point(self, measured: np.ndarray) -> np.ndarray:
        return np.asarray(measured[:3], dtype=float)

    def measured_frame(self, measured: np.ndarray) -> pin.SE3:
        return pin.XYZQUATToSE3(measured)

    def diagnose(self, oMplatform: Sequence[pin.SE3], measured: np.ndarray) -> str | None:
        # the points' spread first, then the quaternion order (relative rotations: frame-free)
        plain = super().diagnose(oMplatform, measured)
        if plain is not None or len(measured) < 3:
            return plain
        return quaternion_order_problem([P.rotation for P in oMplatform], measured[:, 3:7])

    def check_row(self, values: np.ndarray, tol: float) -> tuple[np.ndarray, str | None]:
        quat = values[3:7]
        scale = float(np.abs(quat).max())  # scaled: a huge component must not overflow the norm
        norm = scale * float(np.linalg.norm(quat / scale)) if scale > 0 else 0.0
        if abs(norm - 1.0) > tol:
            return values, (
                f"quaternion (qx, qy, qz, qw) = {tuple(quat.tolist())} has norm {norm!r}; "
                f"expected a unit quaternion (| norm - 1 | <= {tol:g})"
            )
        # within a few ulps of 1 the quaternion is left as read: write -> read is exact
        if abs(norm - 1.0) > 8 * np.finfo(float).eps:
            values = values.copy()
            values[3:7] = quat / norm
        return values, None


@register_measurement
@dataclass(frozen=True, eq=False)
class PointMeasurement(MeasurementKind):
    """One point of the measured frame (a reflector), ``x, y, z`` [m] in the device frame.

    .. math:: r = p_{measured} - {}^dM_m \\, p, \\quad
              \\frac{\\partial r}{\\partial \\nu} = -R_{dm} \\, [I \\; -[p]_\\times]

    Attributes:
        reflector: (3,) [m] the point in the measured frame (nominal; its error is the measured
            frame's translation block).
    """

    name: ClassVar[str] = "position"
    columns: ClassVar[tuple[str, ...]] = ("x", "y", "z")
    residual_units: ClassVar[tuple[str, ...]] = ("m", "m", "m")
    block_components: ClassVar[tuple[int, ...]] = (0, 1, 2)
    block_labels: ClassVar[tuple[str, ...]] = POINT_LABELS

    reflector: np.ndarray = dataclasses.field(default_factory=lambda: _reflector(None))

    def __post_init__(self) -> None:
        object.__setattr__(self, "reflector", _reflector(self.reflector))

    def block_map(self) -> np.ndarray:
        # a twist (v, w) of the frame moves the point by v + w x p: the translation block's share
        return np.hstack([np.eye(3), -pin.skew(self.reflector)])

    def predict(self, dMm: pin.SE3) -> np.ndarray:
        return dMm.act(self.reflector)

    def residual(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        return measured - dMm.act(self.reflector)

    def twist_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        return -dMm.rotation @ np.hstack([np.eye(3), -pin.skew(self.reflector)])

    def point(self, dMm: pin.SE3) -> np.ndarray:
        return dMm.act(self.reflector)

    def measured_point(self, measured: np.ndarray) -> np.ndarray | None:
        return np.asarray(measured, dtype=float)


@dataclass(frozen=True, eq=False)
class Measurements:
    """Measured values of one kind, with the actuator positions of each row.

    The arrays are copied to read-only float arrays. ``eq=False``: instances compare by identity.

    Attributes:
        actuators: (m, n_act) [m or rad] actuator positions, in ``clm.actuated_joints`` order.
        values: (m, kind.width) the readings, in the device frame, columns ``kind.columns``.
        kind: the measurement kind.
        source: where they come from (a file path, or ``"<array>"``).
        held: actuated joints the source did not list, with the value [m or rad] they were held
            at (their column of ``actuators`` holds it on every row).
        notes: what the reader of the source noted, one line each (columns it did not use, held
            joints, dropped duplicate markers, readings set to a limit; see
            :func:`prru_pin.formats.measurements.read_measurements`).

    Raises:
        MeasurementError: arrays of inconsistent shapes, no rows, or non-finite values.
    """

    actuators: np.ndarray
    values: np.ndarray
    kind: MeasurementKind = dataclasses.field(default_factory=PoseMeasurement)
    source: str = "<array>"
    held: tuple[tuple[str, float], ...] = ()
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        src = str(self.source)
        if not isinstance(self.kind, MeasurementKind):
            raise InvalidValueError("kind", self.kind, f"a MeasurementKind ({kinds_description()})")
        act = _matrix(self.actuators, "actuators", None, None, src)
        values = _matrix(self.values, "values", act.shape[0], self.kind.width, src)
        object.__setattr__(self, "source", src)
        object.__setattr__(self, "actuators", act)
        object.__setattr__(self, "values", values)

    @property
    def n(self) -> int:
        """Number of measurements (rows)."""
        return self.actuators.shape[0]

    @property
    def n_actuators(self) -> int:
        """Number of actuators per row."""
        return self.actuators.shape[1]

    def subset(self, idx: int | slice | Sequence[int] | np.ndarray) -> Measurements:
        """The measurements of some rows (same kind and source), in the order given.

        Args:
            idx: row indices (0-based), a slice, or an (m,) boolean mask.

        Raises:
            InvalidValueError: indices out of range, a mask of the wrong length, or no row.
        """
        valid = (
            f"row indices in [0, {self.n}) or a boolean mask of {self.n} values, selecting >= 1 row"
        )
        try:
            rows = np.atleast_1d(np.arange(self.n)[idx])
        except (IndexError, TypeError, ValueError) as exc:
            raise InvalidValueError("idx", idx, valid) from exc
        if rows.size == 0:
            raise InvalidValueError("idx", idx, valid)
        return Measurements(
            self.actuators[rows], self.values[rows], self.kind, self.source, self.held
        )


def _matrix(value, name: str, rows: int | None, cols: int | None, source: str) -> np.ndarray:
    """A read-only float copy of a 2-D array of the given shape (None: any, >= 1), all finite."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MeasurementError(source, f"{name} is not a numeric array: {exc}") from exc
    want = f"({'m' if rows is None else rows}, {'k' if cols is None else cols})"
    if (
        arr.ndim != 2
        or arr.shape[0] == 0
        or arr.shape[1] == 0
        or (rows is not None and arr.shape[0] != rows)
        or (cols is not None and arr.shape[1] != cols)
    ):
        raise MeasurementError(source, f"{name} has shape {arr.shape}; expected {want}, non-empty")
    if not np.isfinite(arr).all():
        r, c = np.argwhere(~np.isfinite(arr))[0]
        raise MeasurementError(source, f"{name}[{r}, {c}] = {float(arr[r, c])!r} is not finite")
    arr.setflags(write=False)
    return arr


__all__ = [
    "COLUMN_UNITS",
    "NOISE_ORIENTATION",
    "NOISE_POSITION",
    "RESIDUAL_UNITS",
    "MeasurementKind",
    "Measurements",
    "PointMeasurement",
    "PoseMeasurement",
    "detect_kind",
    "kinds_description",
    "measurement_kind",
    "measurement_kinds",
    "missing_columns",
    "register_measurement",
]
