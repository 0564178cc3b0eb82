"""Velocity kinematics: the platform Jacobian (actuator rates -> twist of the measured frame)
and the conditioning of a configuration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..exceptions import InvalidValueError
from ..model import ClosedLoopModel
from ._closure import factorize
from ._results import Conditioning
from ._state import LOCAL, checked_configuration, residual_and_jacobian, workspace
from ._task import default_task, task_indices


def platform_jacobian(
    clm: ClosedLoopModel, q: ArrayLike, *, reference: str = "local"
) -> np.ndarray:
    """Platform Jacobian: actuator rates -> twist of the measured frame.

    From the closure constraints ``Jc_p dq_p + Jc_a dq_a = 0``:
    ``J = Jm_a - Jm_p Jc_p^-1 Jc_a``, with ``Jm`` the measured frame's Jacobian (``Jc_p^-1`` the
    least-squares inverse of an overconstrained system's passive columns).

    Args:
        clm: the model.
        q: (nq,) [m or rad] an assembled configuration.
        reference: ``"local"`` (twist in the measured frame) or ``"world"`` (linear velocity of
            the frame origin and angular velocity, both in ``base`` axes: Pinocchio's
            LOCAL_WORLD_ALIGNED).

    Returns:
        (6, n_act) [m/s and rad/s per m/s or rad/s], linear rows first.
    """
    frames = {"local": LOCAL, "world": pin.ReferenceFrame.LOCAL_WORLD_ALIGNED}
    if reference not in frames:
        raise InvalidValueError("reference", reference, "'local' or 'world'")
    q = checked_configuration(clm, q)
    ws = workspace(clm)
    jac_c = residual_and_jacobian(ws, q)[1]
    Jm = pin.getFrameJacobian(ws.model, ws.data, clm.measured_frame_id, frames[reference])
    act, pas = ws.act, ws.pas
    if not clm.closures:
        return Jm[:, act]
    # the inverse, or for an overconstrained system the least-squares solution: exact, since
    # the actuated columns move the residual within the range of the passive ones
    dqp_dqa = -factorize(jac_c[:, pas])[0].dot(jac_c[:, act])
    return Jm[:, act] + Jm[:, pas] @ dqp_dqa


def conditioning(
    clm: ClosedLoopModel, q: ArrayLike, *, task: Sequence[str] | None = None
) -> Conditioning:
    """Conditioning and singularity measures of a configuration; see :class:`Conditioning`.

    A robot without closures has closure condition number 1 and smallest singular value inf
    (nothing to invert). ``task`` defaults to :func:`default_task`; a model with neither a declared
    task nor a default one (not 3 or 6 actuators) gets the condition of its whole pose Jacobian
    (6 x n_act: how evenly the actuators move the measured frame).
    """
    if task is not None:
        idx = task_indices(tuple(task), len(clm.actuated_joints))
    else:
        try:
            idx = task_indices(default_task(clm), len(clm.actuated_joints))
        except InvalidValueError:  # no task to condition: the closure measures need none
            idx = list(range(6))
    q = checked_configuration(clm, q)
    ws = workspace(clm)
    jac_c = residual_and_jacobian(ws, q)[1]
    if clm.closures:
        sv = np.linalg.svd(jac_c[:, ws.pas], compute_uv=False)
        closure_cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    else:
        sv = np.array([math.inf])
        closure_cond = 1.0
    try:
        J = platform_jacobian(clm, q, reference="local")
        oMp = ws.measured
        jac_pose = np.vstack([oMp.rotation @ J[:3], pin.Jlog3(oMp.rotation) @ J[3:]])
        st = np.linalg.svd(jac_pose[idx], compute_uv=False)
        task_cond = float(st[0] / st[-1]) if st[-1] > 0 else math.inf
    except np.linalg.LinAlgError:
        task_cond = math.inf
    return Conditioning(closure_cond, float(sv[-1]), task_cond)
