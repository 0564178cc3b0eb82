"""Several reflectors per pose, the usual practice with laser trackers; and poses from them.

A nest of ``k`` reflectors is fixed on the platform at known points ``p_1 .. p_k`` of the
measured frame; each pose is read as ``k`` points in the device frame, CSV columns
``x1, y1, z1, x2, ..., zk`` [m]. The error model gives the nest one error twist of the measured
frame (the nest's rigid placement error); the points' positions inside the nest are taken as
known (measured on a coordinate measuring machine, say). With ``k >= 3`` points off one line the
readings fix the whole frame, and :func:`poses_from_reflectors` turns each row into a pose.

.. math:: r = [\\ldots, p^{d}_{i,measured} - {}^dM_m p_i, \\ldots], \\quad
          \\frac{\\partial r_i}{\\partial \\nu} = -R_{dm} \\, [I \\; -[p_i]_\\times]
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .conventions import TWIST_LABELS
from .exceptions import InvalidValueError, MeasurementError
from .measures import MeasurementKind, Measurements, PoseMeasurement, register_measurement

#: Points closer to one line than this [m] (second singular value of the centred nest) do not fix
#: a rotation about it.
_COLLINEAR = 1e-6


def _points(value: ArrayLike | None) -> np.ndarray:
    pts = np.zeros((0, 3)) if value is None else np.array(value, dtype=float)
    if pts.ndim == 1 and pts.size == 3:
        pts = pts.reshape(1, 3)
    if pts.ndim != 2 or pts.shape[1:] != (3,) or not np.isfinite(pts).all():
        raise InvalidValueError(
            "reflectors",
            np.asarray(value).tolist(),
            "(k, 3) finite points [m] in the measured frame",
        )
    pts.setflags(write=False)
    return pts


@register_measurement
@dataclass(frozen=True, eq=False)
class ReflectorsMeasurement(MeasurementKind):
    """``k`` reflectors of a nest on the measured frame, each read as a point [m].

    Attributes:
        reflectors: (k, 3) [m] the points in the measured frame; empty until given (a file only
            tells how many there are: ``count``).
        count: the number of reflectors when ``reflectors`` is not given yet.
    """

    name: ClassVar[str] = "reflectors"
    block_components: ClassVar[tuple[int, ...]] = (0, 1, 2, 3, 4, 5)
    block_labels: ClassVar[tuple[str, ...]] = TWIST_LABELS

    reflectors: np.ndarray = dataclasses.field(default_factory=lambda: _points(None))
    count: int = 0

    def __post_init__(self) -> None:
        pts = _points(self.reflectors)
        object.__setattr__(self, "reflectors", pts)
        object.__setattr__(self, "count", len(pts) if len(pts) else int(self.count))

    @classmethod
    def from_columns(cls, names: set[str]) -> ReflectorsMeasurement | None:
        k = 0
        while {f"x{k + 1}", f"y{k + 1}", f"z{k + 1}"} <= names:
            k += 1
        return cls(count=k) if k else None

    @classmethod
    def columns_text(cls) -> str:
        return "x1, y1, z1, x2, ..., zk (k reflectors)"

    # the columns and rows depend on k: properties over the base class's class constants
    @property
    def columns(self) -> tuple[str, ...]:  # type: ignore[override]
        return tuple(f"{c}{i}" for i in range(1, self.count + 1) for c in "xyz")

    @property
    def column_units(self) -> tuple[str, ...]:  # type: ignore[override]
        return ("m",) * (3 * self.count)

    @property
    def dim(self) -> int:  # type: ignore[override]
        return 3 * self.count

    @property
    def residual_units(self) -> tuple[str, ...]:  # type: ignore[override]
        return ("m",) * (3 * self.count)

    def with_reflector(self, reflector: ArrayLike | None) -> ReflectorsMeasurement:
        pts = _points(reflector)
        if self.count and len(pts) != self.count:
            raise InvalidValueError(
                "reflectors", pts.tolist(), f"{self.count} points, one per reflector of the data"
            )
        return ReflectorsMeasurement(pts)

    def require_configured(self) -> None:
        if not len(self.reflectors):
            raise MeasurementError(
                "reflectors",
                f"the readings come from {self.count} reflectors whose points in the measured "
                f"frame are not given: pass them (reflector=(k, 3) points; --reflector X Y Z, "
                f"once per reflector)",
            )

    def predict(self, dMm: pin.SE3) -> np.ndarray:
        return (self.reflectors @ dMm.rotation.T + dMm.translation).ravel()

    def residual(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        return measured - self.predict(dMm)

    def twist_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        R = dMm.rotation
        return np.vstack([-R @ np.hstack([np.eye(3), -pin.skew(p)]) for p in self.reflectors])

    def weights(self, noise_position: float, noise_orientation: float) -> np.ndarray:
        return np.full(self.dim, 1 / noise_position)

    def add_noise(self, value, rng, noise_position, noise_orientation) -> np.ndarray:
        return value + rng.normal(0, noise_position, self.dim)

    def errors(self, dMm: pin.SE3, measured: np.ndarray) -> tuple[float, float]:
        gaps = (measured - self.predict(dMm)).reshape(-1, 3)
        frame = self.measured_frame(measured)
        angle = (
            float(np.linalg.norm(pin.log3(dMm.rotation.T @ frame.rotation)))
            if frame is not None
            else float("nan")
        )
        return float(np.mean(np.linalg.norm(gaps, axis=1))), angle

    def point(self, dMm: pin.SE3) -> np.ndarray:
        return dMm.act(self.reflectors.mean(axis=0))

    def measured_point(self, measured: np.ndarray) -> np.ndarray | None:
        return np.asarray(measured, dtype=float).reshape(-1, 3).mean(axis=0)

    def measured_frame(self, measured: np.ndarray) -> pin.SE3 | None:
        """The measured frame that puts the nest on the readings (Kabsch), or None with fewer
        than 3 reflectors off one line."""
        if len(self.reflectors) < 3:
            return None
        a, b = self.reflectors, np.asarray(measured, dtype=float).reshape(-1, 3)
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        if np.linalg.svd(a - ca, compute_uv=False)[1] < _COLLINEAR:
            return None
        U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
        R = Vt.T @ D @ U.T
        return pin.SE3(R, cb - R @ ca)


def poses_from_reflectors(meas: Measurements) -> Measurements:
    """Pose readings from readings of a nest of 3 or more reflectors (one Kabsch fit per row).

    Args:
        meas: readings of a :class:`ReflectorsMeasurement` with its points given.

    Returns:
        The same rows as :class:`prru_pin.measures.PoseMeasurement` readings of the measured
        frame in the device frame (see :func:`pose_noise` for their noise).

    Raises:
        MeasurementError: not a reflector nest, its points not given, or fewer than 3 points off
            one line.
    """
    kind = meas.kind
    if not isinstance(kind, ReflectorsMeasurement):
        raise MeasurementError(meas.source, f"{kind.name} readings are no reflector nest")
    kind.require_configured()
    frames = [kind.measured_frame(v) for v in meas.values]
    if any(f is None for f in frames):
        raise MeasurementError(
            meas.source,
            f"a pose needs 3 or more reflectors off one line; the nest has {len(kind.reflectors)}",
        )
    values = np.array([pin.SE3ToXYZQUAT(f) for f in frames if f is not None])
    return Measurements(meas.actuators, values, PoseMeasurement(), meas.source, meas.held)


def pose_noise(
    reflectors: Sequence[Sequence[float]] | np.ndarray, noise: float
) -> tuple[float, float]:
    """First-order noise of a pose fitted to a nest: (position [m], orientation [rad]) std.

    With ``k`` points of isotropic noise ``noise`` per axis, the centroid has ``noise / sqrt(k)``
    per axis and a rotation about an axis ``noise / sqrt(sum of squared distances of the points
    to that axis)``; this returns the worst axis.
    """
    pts = _points(reflectors)
    centred = pts - pts.mean(axis=0)
    inertia = np.trace(centred.T @ centred) * np.eye(3) - centred.T @ centred
    smallest = float(np.linalg.eigvalsh(inertia)[0])
    return noise / np.sqrt(len(pts)), noise / np.sqrt(max(smallest, 1e-300))


__all__ = ["ReflectorsMeasurement", "pose_noise", "poses_from_reflectors"]
