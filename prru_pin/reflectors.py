"""Several reflectors (markers) per pose: a laser tracker's nest, a motion-capture cluster.

``k`` markers are fixed on the platform at points ``p_1 .. p_k`` of the measured frame; each pose
is read as ``k`` points in the device frame, CSV columns ``x1, y1, z1, x2, ..., zk`` [m].

- Points known (given, e.g. measured on a coordinate measuring machine): the error model gives
  the nest one error twist of the measured frame (its rigid placement error). With ``k >= 3``
  points off one line the readings fix the whole frame, and :func:`poses_from_reflectors` turns
  each row into a pose.
- Points unknown (a motion-capture cluster as it comes; ``points_known=False``, the default when
  no point is given): the measured block is the points themselves, 3 unknowns per marker
  (``marker1.x .. markerk.z`` [m], displacements from their first guess in the measured frame).
  A rigid motion of all points is a change of the measured frame, so the frame's twist is not
  kept besides them; for ``k = 1`` they are the translation block of one reflector. The first
  guess comes from the data: :func:`prru_pin.calibration.registration.guess_marker_points`.

.. math:: r = [\\ldots, p^{d}_{i,measured} - {}^dM_m p_i, \\ldots], \\quad
          \\frac{\\partial r_i}{\\partial \\nu} = -R_{dm} \\, [I \\; -[p_i]_\\times], \\quad
          \\frac{\\partial r_i}{\\partial p_i} = -R_{dm}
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
    """``k`` reflectors (markers) on the measured frame, each read as a point [m].

    Attributes:
        reflectors: (k, 3) [m] the points in the measured frame: the points when known, their
            first guess when not; empty when not given (a file only tells how many there are:
            ``count``; the calibration guesses them from the data).
        count: the number of reflectors when ``reflectors`` is not given.
        points_known: whether the points are known (the nest has one rigid error twist) or
            identified (3 unknowns per marker); default: known when given.

    Raises:
        InvalidValueError: points that are not (k, 3) finite values, or points said to be known
            and not given.
    """

    name: ClassVar[str] = "reflectors"

    reflectors: np.ndarray = dataclasses.field(default_factory=lambda: _points(None))
    count: int = 0
    points_known: bool | None = None

    def __post_init__(self) -> None:
        pts = _points(self.reflectors)
        object.__setattr__(self, "reflectors", pts)
        object.__setattr__(self, "count", len(pts) if len(pts) else int(self.count))
        known = bool(len(pts)) if self.points_known is None else bool(self.points_known)
        if known and not len(pts) and self.count:
            raise InvalidValueError(
                "reflectors",
                [],
                f"the {self.count} points [m] in the measured frame when points_known=True, "
                "or points_known=False (the points are then identified)",
            )
        object.__setattr__(self, "points_known", known)

    @classmethod
    def from_columns(cls, names: set[str]) -> ReflectorsMeasurement | None:
        k = 0
        while {f"x{k + 1}", f"y{k + 1}", f"z{k + 1}"} <= names:
            k += 1
        return cls(count=k) if k else None

    @classmethod
    def columns_text(cls) -> str:
        return "x1, y1, z1, x2, ..., zk (k reflectors)"

    @classmethod
    def fixed_columns(cls) -> None:
        return None  # k columns of each coordinate: the count is read from the file

    @property
    def columns(self) -> tuple[str, ...]:
        return tuple(f"{c}{i}" for i in range(1, self.count + 1) for c in "xyz")

    @property
    def residual_units(self) -> tuple[str, ...]:
        return ("m",) * (3 * self.count)

    @property
    def points(self) -> np.ndarray:
        """(k, 3) [m] the points the predictions use: ``reflectors``, or the frame's origin for
        each marker when unknown and not guessed yet (as one reflector without a point)."""
        return self.reflectors if len(self.reflectors) else np.zeros((self.count, 3))

    @property
    def points_unknown(self) -> bool:
        return not self.points_known

    # the measured block: the frame's twist, or 3 point unknowns per marker (x, y, z each)
    @property
    def block_components(self) -> tuple[int, ...]:
        return (0, 1, 2) * self.count if self.points_unknown else (0, 1, 2, 3, 4, 5)

    @property
    def block_labels(self) -> tuple[str, ...]:
        if not self.points_unknown:
            return TWIST_LABELS
        return tuple(f"marker{i}.{c}" for i in range(1, self.count + 1) for c in "xyz")

    @property
    def noise_groups(self) -> tuple[tuple[str, tuple[int, ...]], ...]:
        """Each marker's 3 residual rows (``marker1`` ..), when there are 2 or more to compare
        (a half-occluded marker, or one far from the cameras, is read less well)."""
        if self.count < 2:
            return ()
        return tuple((f"marker{i + 1}", (3 * i, 3 * i + 1, 3 * i + 2)) for i in range(self.count))

    def block_map(self) -> np.ndarray:
        if not self.points_unknown:
            return np.eye(6)
        # a twist (v, w) of the frame moves marker i by v + w x p_i
        return np.vstack([np.hstack([np.eye(3), -pin.skew(p)]) for p in self.points])

    @property
    def takes_reflector(self) -> bool:
        return True  # its points are the reflectors (one --reflector per marker)

    def with_reflector(self, reflector: ArrayLike | None) -> ReflectorsMeasurement:
        pts = self._matching(reflector)
        return ReflectorsMeasurement(pts)

    def with_points_guess(self, guess: ArrayLike) -> ReflectorsMeasurement:
        """The kind with its points unknown, started from ``guess`` (k, 3) [m]."""
        return ReflectorsMeasurement(self._matching(guess), points_known=False)

    def with_points_moved(self, displacements: np.ndarray) -> ReflectorsMeasurement:
        if not self.points_unknown:
            return self
        moved = self.points + np.asarray(displacements, dtype=float).reshape(self.count, 3)
        return ReflectorsMeasurement(moved, points_known=False)

    def points_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        if not self.points_unknown:
            return np.zeros((self.dim, 0))
        return -np.kron(np.eye(self.count), dMm.rotation)

    def _matching(self, value: ArrayLike | None) -> np.ndarray:
        pts = _points(value)
        if self.count and len(pts) != self.count:
            raise InvalidValueError(
                "reflectors", pts.tolist(), f"{self.count} points, one per reflector of the data"
            )
        return pts

    def require_configured(self) -> None:
        if not self.count:
            raise MeasurementError(
                "reflectors",
                "no reflector: give their points (reflector=(k, 3) points; --reflector X Y Z, "
                "once per reflector) or their count (count=k, points identified)",
            )

    def predict(self, dMm: pin.SE3) -> np.ndarray:
        return (self.points @ dMm.rotation.T + dMm.translation).ravel()

    def residual(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        return measured - self.predict(dMm)

    def twist_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        R = dMm.rotation
        return np.vstack([-R @ np.hstack([np.eye(3), -pin.skew(p)]) for p in self.points])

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
        return dMm.act(self.points.mean(axis=0))

    def measured_point(self, measured: np.ndarray) -> np.ndarray | None:
        return np.asarray(measured, dtype=float).reshape(-1, 3).mean(axis=0)

    def measured_frame(self, measured: np.ndarray) -> pin.SE3 | None:
        """The measured frame that puts the nest (its points, or their guess) on the readings
        (Kabsch), or None with fewer than 3 reflectors off one line."""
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
        meas: readings of a :class:`ReflectorsMeasurement` with its points known.

    Returns:
        The same rows as :class:`prru_pin.measures.PoseMeasurement` readings of the measured
        frame in the device frame (see :func:`pose_noise` for their noise).

    Raises:
        MeasurementError: not a reflector nest, its points not known, or fewer than 3 points
            off one line.
    """
    kind = meas.kind
    if not isinstance(kind, ReflectorsMeasurement):
        raise MeasurementError(meas.source, f"{kind.name} readings are no reflector nest")
    if kind.points_unknown:
        raise MeasurementError(
            meas.source,
            f"the {kind.count} reflectors' points in the measured frame are unknown: give them "
            "(reflector=(k, 3) points; --reflector X Y Z, once per reflector), e.g. those a "
            "calibration identified",
        )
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
