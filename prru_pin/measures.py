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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar, NamedTuple, TypeVar, overload

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._measurement_kind import MeasurementKind
from ._registry import Registry
from ._unit_checks import quaternion_order_problem
from .conventions import POINT_LABELS
from .exceptions import InvalidValueError, MeasurementError

#: Default measurement noise of a laser tracker: 10 um per axis [m], 20 urad per axis [rad].
NOISE_POSITION = 10e-6
NOISE_ORIENTATION = 20e-6
#: Units of a residual row (a length, an angle; weighted by the position or orientation noise).
RESIDUAL_UNITS = ("m", "rad")
#: Units of a CSV column (``""``: no unit, e.g. a quaternion's components: neither scaled nor
#: given noise by the defaults).
COLUMN_UNITS = ("m", "rad", "")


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
