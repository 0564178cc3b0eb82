"""Predicted accuracy of a calibrated model: "how accurate will my robot be?".

A calibration identifies the unknowns ``x`` (the identified placement parameters
``unknowns.indices``, then the device twist ``xi``) with the covariance ``C``
(:attr:`prru_pin.calibration.CalibrationResult.covariance`, (k, k) [m, rad]^2). To first order a
change ``dx`` moves the calibrated model's predicted measured frame in the device frame,
``P = device_M_base * oMplatform``, by the local twist ``nu = J dx`` (``P -> P exp(nu)``), with

- the placement columns: :func:`prru_pin.error_model.twist_jacobian` at the calibrated
  parameters (the Jacobian of the measured frame with the actuators held, passive joints
  following the closures), restricted to ``unknowns.indices``;
- the device columns: ``device_M_base = device_M_base_initial * exp6(xi)`` moves ``P`` by
  ``Ad(oMplatform^-1) Jexp6(xi)`` restricted to ``unknowns.device_components``,

exactly the Jacobian :meth:`prru_pin.calibration.CalibrationProblem.jacobian` is built from,
without the measurement residual's own Jacobian and without the noise weights. The covariance of
the predicted pose is then ``cov_pose = J C J^T`` (6, 6), in the measured frame (linear [m^2],
angular [rad^2]). :func:`predict_accuracy` reports, per configuration:

- ``position``: ``sqrt(trace(cov_pose[:3, :3]))`` [m], the std (root of the summed per-axis
  variances) of the measured frame's origin;
- ``point``: the same for the point the measurement kind reads (a reflector ``p`` in the measured
  frame: the twist moved to it by ``[I, -skew(p)]``; a marker set: their centroid, moved by the
  unknown points too when they are identified); for a pose it is the origin;
- ``orientation``: ``sqrt(trace(cov_pose[3:, 3:]))`` [rad], the std of the measured frame's
  rotation vector.

For a zero-mean Gaussian error with covariance ``cov_pose`` the expected norm of the position
error is at most ``sqrt(trace)`` (about 0.92 of it for an isotropic 3-D error): the stds are the
figures to compare with held-out mean errors.

Scope (first order, the noise the residuals show): what ``result.covariance`` holds is what is
propagated: the data rows at the noise the fit's residuals estimate (the reduced chi-square of
the data rows scales them to 1, so a noise given far too small does not shrink the prediction,
nor inflate the prior: a MAP fit's prior rows keep their own std), the rows of a prior included
when the fit used one. Model errors the unknowns cannot represent (a smaller level of
:mod:`.selection`) show as noise in the residuals and are propagated as such: the prediction is
the spread of the fitted unknowns, not the bias of a model too small. The unknowns it does
not cover count as exact: minimal parameters held at nominal (``result.unknowns.held``) and the
components a measurement kind has no parameter for. A point (position-only) calibration still
predicts the orientation and the frame origin (the model is complete), but a reflector constrains
the platform's rotations only through the closures and weakly: their stds come out orders of
magnitude above the point's (without a prior they can reach radians, beyond first order), and
the measured frame's own rotation offset, which no point reading sees, is not in them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._json import to_json
from ..error_model import twist_jacobian
from ..kinematics import solve_forward_kinematics_batch
from .identify import CalibrationResult


def _stats(values: np.ndarray) -> tuple[float, float, float]:
    """(mean, median, max) of per-configuration values; NaN when any value is not finite."""
    if not values.size or not np.isfinite(values).all():
        nan = float("nan")
        return nan, nan, nan
    return float(np.mean(values)), float(np.median(values)), float(np.max(values))


@dataclass(frozen=True)
class AccuracySummary:
    """Mean, median and max over the configurations of the predicted stds.

    Attributes:
        mean_position, median_position, max_position: of the measured frame's origin [m].
        mean_point, median_point, max_point: of the measured point [m] (NaN when the kind reads
            no point).
        mean_orientation, median_orientation, max_orientation: of the orientation [rad].
    """

    mean_position: float
    median_position: float
    max_position: float
    mean_point: float
    median_point: float
    max_point: float
    mean_orientation: float
    median_orientation: float
    max_orientation: float

    def to_dict(self) -> dict[str, float]:
        """Plain data [m], [rad] (for JSON; NaN stays NaN here, :meth:`AccuracyPrediction.to_json`
        nulls it)."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class AccuracyPrediction:
    """Predicted accuracy of a calibrated model over a set of configurations.

    Attributes:
        actuators: (m, n_act) [m or rad] the actuator positions predicted at.
        q: (m, nq) [m, rad] their configurations assembled on the calibrated model.
        covariance: (m, 6, 6) ``J C J^T`` of the measured frame's local twist in the device
            frame (linear rows first) [m^2, m rad, rad^2].
        position: (m,) [m] std of the measured frame's origin, ``sqrt(trace(cov[:3, :3]))``.
        point: (m,) [m] std of the measured point (the reflector; the origin for a pose kind;
            NaN for a kind that reads no point).
        orientation: (m,) [rad] std of the orientation, ``sqrt(trace(cov[3:, 3:]))``.
        reflector: (3,) [m] the measured point in the measured frame, or None.
        measure: the measurement kind's name.
    """

    actuators: np.ndarray
    q: np.ndarray
    covariance: np.ndarray
    position: np.ndarray
    point: np.ndarray
    orientation: np.ndarray
    reflector: np.ndarray | None
    measure: str

    @property
    def n(self) -> int:
        """Number of configurations."""
        return len(self.position)

    def summary(self) -> AccuracySummary:
        """Mean, median and max of each per-configuration std [m], [rad]."""
        p, pt, o = _stats(self.position), _stats(self.point), _stats(self.orientation)
        return AccuracySummary(*p, *pt, *o)

    def to_dict(self) -> dict[str, object]:
        """Plain data for a JSON report (units in the keys' documentation: m, rad).

        Returns:
            ``measure``, ``configurations`` (m), ``reflector`` [m] or None, ``units``,
            ``summary`` (:meth:`AccuracySummary.to_dict`) and the per-configuration lists
            ``actuators`` (m, n_act), ``position`` [m], ``point`` [m], ``orientation`` [rad].
        """
        return {
            "measure": self.measure,
            "configurations": self.n,
            "reflector": None if self.reflector is None else self.reflector.tolist(),
            "units": {"position": "m", "point": "m", "orientation": "rad"},
            "summary": self.summary().to_dict(),
            "actuators": self.actuators.tolist(),
            "position": self.position.tolist(),
            "point": self.point.tolist(),
            "orientation": self.orientation.tolist(),
        }

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON text (NaN as null)."""
        return to_json(self.to_dict())

    def plot(self, path: str | Path) -> Path:
        """Write a PNG: the predicted position std per configuration (and of the measured point
        when it differs from the origin) with its mean, and the orientation std below.

        Needs matplotlib (the extra ``[demo]``); the Agg backend is used (no display).

        Args:
            path: the PNG file to write (overwritten).

        Returns:
            The path written.
        """
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        path = Path(path)
        k = np.arange(self.n)
        fig, (ax_p, ax_o) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        curves = [("origin of the measured frame", self.position, "C0")]
        if np.isfinite(self.point).all() and not np.allclose(self.point, self.position):
            curves.append(("measured point", self.point, "C1"))
        for label, values, color in curves:
            mean = float(np.mean(values)) * 1e6
            ax_p.plot(k, values * 1e6, ".-", color=color, label=label)
            ax_p.axhline(mean, color=color, ls="--", label=f"mean {mean:.3g} um")
        if len(curves) > 1:  # a point and a frame origin can differ by decades
            ax_p.set_yscale("log")
        ax_p.set_ylabel("position std [um]")
        ax_p.set_title(f"Predicted accuracy of the calibrated model ({self.measure} calibration)")
        ax_p.legend(loc="upper right", fontsize=8)
        mean_o = float(np.mean(self.orientation)) * 1e6
        ax_o.plot(k, self.orientation * 1e6, ".-", color="C2", label="measured frame")
        ax_o.axhline(mean_o, color="C2", ls="--", label=f"mean {mean_o:.3g} urad")
        ax_o.set_ylabel("orientation std [urad]")
        ax_o.set_xlabel("configuration")
        ax_o.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


def pose_jacobian(result: CalibrationResult, q: np.ndarray, oMplatform: pin.SE3) -> np.ndarray:
    """Jacobian of the predicted measured frame in the device frame with respect to ``x``.

    Args:
        result: the calibration.
        q: (nq,) [m, rad] a configuration assembled on ``result.model``.
        oMplatform: the measured frame in ``base`` at ``q``.

    Returns:
        (6, k) d(local twist of ``device_M_base * oMplatform``, linear rows first) / d x, with
        ``x`` the calibration's unknowns (placement parameters [m, rad], then the device
        twist [m, rad]).
    """
    cp = result.unknowns
    J_place = twist_jacobian(cp.em, result.model, q, result.params)[:, cp.indices]
    _, xi = cp.split(result.x)
    # device_M_base exp(eta) moves the predicted frame by Ad(oMp^-1) eta
    J_dev = oMplatform.inverse().action @ pin.Jexp6(xi)[:, list(cp.device_components)]
    return np.hstack([J_place, J_dev])


def predict_accuracy(result: CalibrationResult, actuators: ArrayLike) -> AccuracyPrediction:
    """Predicted position and orientation std of the calibrated model at actuator positions.

    The configurations are assembled by the forward kinematics of ``result.model`` (the
    calibrated model: the one whose predictions are being rated), each row warm-started from the
    previous one (:func:`prru_pin.kinematics.solve_forward_kinematics_batch`). See the module doc
    for the method and its scope.

    Args:
        result: the calibration (its ``covariance`` (k, k) [m, rad]^2 of the unknowns ``x``).
        actuators: (m, n_act) or (n_act,) [m or rad] actuator positions, in
            ``clm.actuated_joints`` order (e.g. :func:`prru_pin.kinematics.sample_workspace`'s
            ``actuators``, or held-out measurements' ``actuators``).

    Returns:
        The per-configuration stds (position [m], point [m], orientation [rad]) and covariances.

    Raises:
        ActuatorLimitError: actuators outside their limits.
        ConvergenceError: a forward-kinematics solve failed.
    """
    acts = np.atleast_2d(np.asarray(actuators, dtype=float))
    cp = result.unknowns
    kind = cp.em.measure(result.params)  # unknown marker points: the identified ones
    p = kind.point(pin.SE3.Identity())  # the measured point in the measured frame (or None)
    to_point = None if p is None else np.hstack([np.eye(3), -pin.skew(p)])
    # unknown marker points move the measured point (their centroid) without moving the frame:
    # their columns, in the measured frame's axes (the frame's own pose is then only a gauge)
    own = None
    if p is not None and kind.points_unknown:
        origin = pin.SE3.Identity()
        rows = -cp.em.points_jacobian(kind, origin, kind.predict(origin))[:, cp.indices]
        own = np.zeros((3, cp.n))
        own[:, : len(cp.indices)] = rows.reshape(-1, 3, len(cp.indices)).mean(axis=0)
    C = result.covariance
    covs, point_covs, qs = [], [], []
    for fk in solve_forward_kinematics_batch(result.model, acts):
        J = pose_jacobian(result, fk.q, fk.oMplatform)
        covs.append(J @ C @ J.T)
        if to_point is not None and own is not None:
            J_point = to_point @ J + own
            point_covs.append(J_point @ C @ J_point.T)
        qs.append(fk.q)
    cov = np.array(covs)
    if to_point is None:
        point = np.full(len(cov), np.nan)
    else:
        cov_point = to_point @ cov @ to_point.T if own is None else np.array(point_covs)
        point = np.sqrt(np.trace(cov_point, axis1=1, axis2=2))
    return AccuracyPrediction(
        actuators=acts.copy(),
        q=np.array(qs),
        covariance=cov,
        position=np.sqrt(np.trace(cov[:, :3, :3], axis1=1, axis2=2)),
        point=point,
        orientation=np.sqrt(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2)),
        reflector=None if p is None else np.asarray(p, dtype=float),
        measure=kind.name,
    )


__all__ = ["AccuracyPrediction", "AccuracySummary", "pose_jacobian", "predict_accuracy"]
