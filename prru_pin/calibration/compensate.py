"""Compensation: command task targets with a model's inverse kinematics, measure the truth."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..conventions import POSE_COMPONENTS
from ..kinematics import (
    DEFAULT_TASK,
    pose_components,
    solve_forward_kinematics,
    solve_inverse_kinematics,
)
from ..model import ClosedLoopModel


@dataclass(frozen=True)
class CompensationResult:
    """Achieved task errors on the true robot when commanding with a model.

    Attributes:
        targets: (m, k) task targets (e.g. ``z`` [m], ``rx``, ``ry`` [rad]) in the model's base.
        commands: (m, n_act) actuator commands from the model's inverse kinematics.
        task_errors: (m, k) achieved minus target task components.
        position_errors: (m,) [m] distance between achieved and model-predicted platform origin.
    """

    targets: np.ndarray
    commands: np.ndarray
    task_errors: np.ndarray
    position_errors: np.ndarray


def compensate(
    model: ClosedLoopModel,
    truth: ClosedLoopModel,
    targets: ArrayLike,
    *,
    device_M_model: pin.SE3,
    device_M_truth: pin.SE3,
    task: tuple[str, ...] = DEFAULT_TASK,
) -> CompensationResult:
    """Command task targets with a model's inverse kinematics and measure them on the truth.

    The achieved pose is mapped into the model's base through the device frame:
    ``model_base_M_platform = device_M_model^-1 * device_M_truth * truth_base_M_platform``.

    Args:
        model: the model used to compute the commands (nominal or calibrated).
        truth: the true robot.
        targets: (m, k) task values [m, rad].
        device_M_model: the model's base in the device frame (identified registration).
        device_M_truth: the true robot's base in the device frame.
        task: task component names (:data:`prru_pin.conventions.POSE_COMPONENTS`).
    """
    idx = [POSE_COMPONENTS.index(c) for c in task]
    mMt = device_M_model.inverse() * device_M_truth
    cmds, errs, perr = [], [], []
    q_model = q_truth = None
    goals = np.atleast_2d(np.asarray(targets, dtype=float))
    for target in goals:
        ik = solve_inverse_kinematics(model, target, task=task, q_guess=q_model)
        q_model = ik.q
        fk = solve_forward_kinematics(truth, ik.actuators, q_truth)
        q_truth = fk.q
        achieved = mMt * fk.oMplatform
        cmds.append(ik.actuators)
        errs.append(pose_components(achieved)[idx] - target)
        perr.append(np.linalg.norm(achieved.translation - ik.oMplatform.translation))
    return CompensationResult(goals, np.array(cmds), np.array(errs), np.array(perr))


__all__ = ["CompensationResult", "compensate"]
