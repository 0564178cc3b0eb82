"""Inverse-kinematics tasks: the pose components a target prescribes and their names.

``x, y, z`` = position of the measured frame in ``base`` [m]; ``rx, ry, rz`` = rotation vector
``log3(oRplatform)`` in ``base`` [rad] (:data:`prru_pin.conventions.POSE_COMPONENTS`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..conventions import POSE_COMPONENTS
from ..exceptions import InvalidValueError
from ..model import ClosedLoopModel

#: Default inverse-kinematics task of the 3-PRRU (1T2R): height and tilt about x and y.
DEFAULT_TASK = ("z", "rx", "ry")


def pose_components(oMplatform: pin.SE3) -> np.ndarray:
    """(6,) ``x, y, z`` [m] and rotation vector ``rx, ry, rz`` [rad] of a pose in ``base``."""
    return np.concatenate([oMplatform.translation, pin.log3(oMplatform.rotation)])


def default_task(clm: ClosedLoopModel) -> tuple[str, ...]:
    """Task components prescribed by inverse kinematics when none are given.

    The model's declaration (``<ik_task components="z rx ry"/>``, :attr:`ClosedLoopModel.task`)
    first; else 3 actuators: ``("z", "rx", "ry")`` (the 3-PRRU's 1T2R motion), 6: the full pose.

    Raises:
        InvalidValueError: any other actuator count (give ``task`` explicitly).
    """
    if clm.task:
        return clm.task
    n = len(clm.actuated_joints)
    if n == 3:
        return DEFAULT_TASK
    if n == 6:
        return POSE_COMPONENTS
    raise InvalidValueError("task", None, f"{n} names among {', '.join(POSE_COMPONENTS)}")


def task_indices(task: tuple[str, ...], n_act: int) -> list[int]:
    bad = [c for c in task if c not in POSE_COMPONENTS]
    if bad or len(set(task)) != len(task) or len(task) != n_act:
        raise InvalidValueError(
            "task", list(task), f"{n_act} distinct names among {', '.join(POSE_COMPONENTS)}"
        )
    return [POSE_COMPONENTS.index(c) for c in task]
