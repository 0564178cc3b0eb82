"""Validation: errors of a model's predictions against readings, in the device frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..kinematics import solve_forward_kinematics_batch
from ..measures import Measurements
from ..model import ClosedLoopModel
from .registration import initial_registration


@dataclass(frozen=True)
class ErrorSummary:
    """Mean and max of per-pose errors [m], [rad] (NaN orientation for readings without one)."""

    mean_position: float
    max_position: float
    mean_orientation: float
    max_orientation: float

    def to_dict(self) -> dict[str, float]:
        """Plain data (for JSON)."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class PoseErrors:
    """Per-pose errors of a model against measured (or true) readings, in the device frame.

    Attributes:
        position: (m,) [m] distance between predicted and measured point.
        orientation: (m,) [rad] rotation angle between predicted and measured orientation
            (NaN for readings without orientation).
    """

    position: np.ndarray
    orientation: np.ndarray

    def summary(self) -> ErrorSummary:
        """Mean and max of each error [m], [rad]."""
        o = self.orientation
        has_o = bool(o.size) and bool(np.isfinite(o).all())
        nan = float("nan")
        return ErrorSummary(
            mean_position=float(np.mean(self.position)),
            max_position=float(np.max(self.position)),
            mean_orientation=float(np.mean(o)) if has_o else nan,
            max_orientation=float(np.max(o)) if has_o else nan,
        )


def pose_errors(clm: ClosedLoopModel, meas: Measurements, device_M_base: pin.SE3) -> PoseErrors:
    """Errors of a model's predictions against readings in the device frame.

    Args:
        clm: the model.
        meas: the readings (their kind, with its reflector, says what is compared).
        device_M_base: the model's base in the device frame.
    """
    errors = [
        meas.kind.errors(device_M_base * fk.oMplatform, value)
        for fk, value in zip(
            solve_forward_kinematics_batch(clm, meas.actuators), meas.values, strict=True
        )
    ]
    pos, ori = zip(*errors, strict=True)
    return PoseErrors(np.array(pos), np.array(ori))


def validate(
    clm: ClosedLoopModel,
    meas: Measurements,
    *,
    device_M_base: pin.SE3 | None = None,
    reflector: ArrayLike | None = None,
) -> tuple[PoseErrors, pin.SE3]:
    """Errors of a model against measurements.

    Without ``device_M_base`` the device frame is found by rigid registration of the model's
    predictions (6 parameters fitted to the file: say so when reporting).

    Args:
        clm: the model.
        meas: the readings.
        device_M_base: the model's base in the device frame, or None to fit it.
        reflector: (3,) [m] the reflector point (kinds of a point), instead of ``meas.kind``'s.

    Returns:
        (errors, device_M_base used).
    """
    if reflector is not None:
        meas = Measurements(
            meas.actuators, meas.values, meas.kind.with_reflector(reflector), meas.source
        )
    dMb = initial_registration(clm, meas) if device_M_base is None else device_M_base
    return pose_errors(clm, meas, dMb), dMb


__all__ = ["ErrorSummary", "PoseErrors", "pose_errors", "validate"]
