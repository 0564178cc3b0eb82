"""The model's kinematic state at a configuration, as values for the tiers above.

The solvers write into one Pinocchio ``Data`` per model (:class:`Workspace`), which the next
kinematics call on the model overwrites. What the error model reads of a configuration (frame
placements, kinematic regressors, frame Jacobians) it gets from here, computed in one pass of
that data and copied out of it: :func:`closure_state`, :func:`kinematic_state` (of many
configurations: :func:`kinematic_states`); and the compiled solver's Jacobians with respect to
an error model's local twists (:func:`compiled_local_twist_jacobians`).
"""

from __future__ import annotations

import functools

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..exceptions import InvalidValueError
from ..model import ClosedLoopModel
from ._results import ClosureFrames, ClosureState, KinematicState, new_result
from ._state import (
    LOCAL,
    Workspace,
    all_finite,
    checked_configuration,
    residual_and_jacobian,
    workspace,
)


def closure_state(clm: ClosedLoopModel, q: ArrayLike) -> ClosureState:
    """The closure residual, its Jacobian and the closures' frames at a configuration.

    Args:
        clm: the model.
        q: (nq,) [m or rad].

    Returns:
        The closure system at ``q``; see :class:`ClosureState`.
    """
    q = checked_configuration(clm, q)
    return _closure_state(workspace(clm), q)


def _closure_state(ws: Workspace, q: np.ndarray) -> ClosureState:
    """:func:`closure_state` of a checked q (leaves ``ws.data``'s joint Jacobians and frames at
    q, which :func:`kinematic_state` reads on)."""
    res, jac = residual_and_jacobian(ws, q)
    model, data = ws.model, ws.data
    frames = tuple(
        ClosureFrames(
            oMa.actInv(oMb),
            pin.computeFrameKinematicRegressor(model, data, closure.frame_a_id, LOCAL),
            pin.computeFrameKinematicRegressor(model, data, closure.frame_b_id, LOCAL),
        )
        for _, closure, oMa, oMb in ws.closures
    )
    return ClosureState(res, jac, frames)


def kinematic_state(clm: ClosedLoopModel, q: ArrayLike) -> KinematicState:
    """The closure system and the measured frame's placement, regressor and passive Jacobian at
    a configuration, in one pass.

    Args:
        clm: the model.
        q: (nq,) [m or rad].

    Returns:
        The state at ``q``; see :class:`KinematicState`.
    """
    q = checked_configuration(clm, q)
    ws = workspace(clm)
    return _kinematic_state(clm, ws, q, None if ws.closures else _no_closure(ws.model.nv))


def kinematic_states(clm: ClosedLoopModel, configurations: ArrayLike) -> list[KinematicState]:
    """:func:`kinematic_state` of each configuration, checked once for all (the calibration's
    rows: a serial robot's state costs a few microseconds, which a check per row would add to).

    Args:
        clm: the model.
        configurations: (m, nq) [m or rad].

    Returns:
        m states, in row order.

    Raises:
        InvalidValueError: not (m, nq) finite values.
    """
    Q = np.asarray(configurations, dtype=float)
    if Q.ndim != 2 or Q.shape[1] != clm.nq or not all_finite(Q.reshape(-1)):
        raise InvalidValueError("configurations", Q.shape, f"(m, {clm.nq}) finite values")
    ws = workspace(clm)
    no_closure = None if ws.closures else _no_closure(ws.model.nv)
    return [_kinematic_state(clm, ws, q, no_closure) for q in Q]


@functools.cache
def _no_closure(nv: int) -> ClosureState:
    """The closure system of a robot without closures and nv velocity coordinates: no rows, no
    frames (its empty arrays have no entries to change: every such state shares them)."""
    return ClosureState(np.empty(0), np.empty((0, nv)), ())


def _kinematic_state(
    clm: ClosedLoopModel, ws: Workspace, q: np.ndarray, no_closure: ClosureState | None
) -> KinematicState:
    """:func:`kinematic_state` of a checked q; ``no_closure``: :func:`_no_closure` for a robot
    without closures, else None."""
    model, data, fid = ws.model, ws.data, clm.measured_frame_id
    if no_closure is None:
        closure = _closure_state(ws, q)
    else:  # a serial or tree robot: the regressor needs the placements only
        pin.framesForwardKinematics(model, data, q)
        closure = no_closure
    regressor = pin.computeFrameKinematicRegressor(model, data, fid, LOCAL)
    if len(ws.pas):
        passive = pin.getFrameJacobian(model, data, fid, LOCAL)[:, ws.pas]
    else:  # nothing moves with the closures: no joint Jacobians were computed
        passive = _NO_PASSIVE
    # SE3.copy(): a quarter of the cost of pin.SE3(ws.measured); new_result: a third of the
    # named tuple's constructor (a serial robot's state costs a few microseconds)
    return new_result(KinematicState, (closure, ws.measured.copy(), regressor, passive))


#: The measured frame's passive Jacobian without passive joints: (6, 0), no entries to change
#: (shared by every such state; writable, as an in-place product on it must stay a no-op).
_NO_PASSIVE = np.zeros((6, 0))


def compiled_local_twist_jacobians(
    clm: ClosedLoopModel,
    configurations: np.ndarray,
    n_local: int,
    closure_columns: tuple[tuple[int, int | None], ...],
) -> np.ndarray | None:
    """The compiled solver's Jacobians of the measured frame's local twist with respect to an
    error model's blocks' local twists, at assembled configurations, or None where it does not
    apply.

    Args:
        clm: the model the Jacobians are taken at.
        configurations: (m, nq) [m or rad] assembled configurations (m >= 1).
        n_local: the error model's local columns (6 per block, the measured frame's block last).
        closure_columns: per closure, the first local column of frame_b's block and of frame_a's
            (None when frame_a has none).

    Returns:
        (6 m, n_local) stacked, or None: no compiled solver (``PRRU_PIN_COMPILED=0``, a robot
        without closures, a joint or closure type it does not implement), no rows, or a row it
        leaves to Pinocchio's regressors (an overconstrained system, a singular closure
        Jacobian, a closure rotation near pi).
    """
    kernel = workspace(clm).kernel
    if kernel is None:
        return None
    Q = np.atleast_2d(configurations)
    return kernel.local_twist_jacobians(Q, n_local, closure_columns) if len(Q) else None
