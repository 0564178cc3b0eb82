"""The error model's Jacobians: parameters from local twists, twist, closure and identification
Jacobians, simulated measurements."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike
from scipy.linalg.lapack import dgesv

from ..exceptions import InvalidValueError
from ..kinematics import (
    CLOSURE_TOL,
    ClosureState,
    ForwardKinematics,
    KinematicState,
    closure_state,
    compiled_local_twist_jacobians,
    kinematic_state,
    kinematic_states,
    measured_pose,
    solve_forward_kinematics,
)
from ..model import ClosedLoopModel
from ._blocks import ErrorModel


def chain_exp(em: ErrorModel, params: np.ndarray | None, jac: np.ndarray) -> np.ndarray:
    """Derivative with respect to the parameters themselves, from one with respect to the blocks'
    local twists.

    Pinocchio's regressors give derivatives with respect to a local twist at the current
    placement ``M exp(d)``; ``exp(d + e) = exp(d) exp(Jexp6(d) e)`` turns them into derivatives
    with respect to ``d``: each block's six columns are right-multiplied by the block's columns of
    ``Jexp6(d)``. At ``d = 0`` (or for a block without rotation: translations commute) that is
    picking the block's components. A block with only some components needs all six columns
    (``Jexp6`` mixes them), hence the local layout. Unknown marker points move no frame: their
    columns are zero (see :meth:`ErrorModel.points_jacobian`).

    Args:
        em: the error model.
        params: (n,) [m, rad] the parameters the Jacobian was taken at (None: nominal).
        jac: (rows, em.n_local) a Jacobian with respect to the blocks' local twists (6 columns per
            block, :attr:`ErrorModel.local_index`).

    Returns:
        (rows, n) the Jacobian with respect to ``params``.
    """
    if em.coupling is not None:
        return _coupled_chain_exp(em, em.coupling, params, jac)
    out = jac[:, em.local_index]
    if em.kind.points_unknown:
        out[:, em.measured_block.slice] = 0.0
    if params is None:
        return out
    for k, b in enumerate(em.blocks):
        if em.kind.points_unknown and b is em.measured_block:
            continue
        values = params[b.slice]
        if b.size and max(b.components) >= 3 and np.any(values):
            Jexp = pin.Jexp6(b.twist(values))
            out[:, b.slice] = jac[:, 6 * k : 6 * k + 6] @ Jexp[:, list(b.components)]
    return out


def _coupled_chain_exp(
    em: ErrorModel, L: np.ndarray, params: np.ndarray | None, jac: np.ndarray
) -> np.ndarray:
    """:func:`chain_exp` of a coupled error model (``L = em.coupling``): each block's six local
    columns times ``Jexp6`` of its twist (``L @ params``), then times ``L``."""
    if params is not None:
        twists = em.local_twists(params)
        jac = jac.copy()
        for k in range(len(em.blocks)):
            tw = twists[6 * k : 6 * k + 6]
            if np.any(tw[3:]):  # translations commute: Jexp6 of a pure translation is I
                jac[:, 6 * k : 6 * k + 6] = jac[:, 6 * k : 6 * k + 6] @ pin.Jexp6(tw)
    out = jac @ L
    if em.kind.points_unknown:
        out[:, em.measured_block.slice] = 0.0
    return out


def twist_jacobian(
    em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray, params: np.ndarray | None = None
) -> np.ndarray:
    """Analytic Jacobian of the measured frame's local twist at an assembled configuration.

    Args:
        em: the error model.
        clm: the model whose placements the Jacobian is taken at: ``em.clm`` (nominal) or
            ``em.apply(params)``.
        q: (nq,) [m, rad] configuration assembled on ``clm`` (closure residual <= 1e-12).
        params: (n,) the parameters ``clm`` was built with (None for the nominal model); used to
            differentiate ``exp(d_j)`` exactly at ``d_j != 0``.

    Returns:
        (6, n) d(local twist of the measured frame, in the measured frame) / d(params), linear
        rows first. Actuated coordinates are held; passive ones follow the closures.
    """
    return chain_exp(em, params, local_twist_jacobian(em, clm, q))


def local_twist_jacobian(em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray) -> np.ndarray:
    """:func:`twist_jacobian` with respect to the blocks' whole local twists, before
    :func:`chain_exp`.

    Returns:
        (6, em.n_local) d(local twist of the measured frame) / d(local twist of each block's
        placement), 6 columns per block in block order; the same arguments as
        :func:`twist_jacobian`.
    """
    q = np.asarray(q, dtype=float)
    compiled = _compiled_row(em, clm, q)
    return _local_twist_jacobian(em, clm, q) if compiled is None else compiled


def stacked_local_twist_jacobian(
    em: ErrorModel, clm: ClosedLoopModel, configurations: np.ndarray
) -> np.ndarray:
    """:func:`local_twist_jacobian` of each assembled configuration (m, nq) [m or rad], stacked:
    (6 m, em.n_local).

    A square closure system takes the compiled solver's Jacobian (one call for all rows; it
    differentiates the closures' Newton residual, which vanishes where theirs does: at an
    assembled q the two agree to the closure tolerance, tested); anything else, and any row it
    leaves (a singular closure Jacobian), Pinocchio's regressors row by row.
    """
    Q = np.atleast_2d(configurations)
    stacked = compiled_local_twist_jacobians(clm, Q, em.n_local, em.closure_columns)
    if stacked is not None:
        return stacked
    return np.vstack(
        [_state_local_twist_jacobian(em, clm, state) for state in kinematic_states(clm, Q)]
    )


def _local_twist_and_pose(
    em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray
) -> tuple[np.ndarray, pin.SE3]:
    """:func:`local_twist_jacobian` at q and the measured frame's placement ``oMmeasured``
    there."""
    q = np.asarray(q, dtype=float)
    compiled = _compiled_row(em, clm, q)
    if compiled is not None:
        return compiled, measured_pose(clm, q)
    state = kinematic_state(clm, q)
    return _state_local_twist_jacobian(em, clm, state), state.oMmeasured


def _compiled_row(em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray) -> np.ndarray | None:
    """(6, em.n_local) the compiled solver's :func:`local_twist_jacobian` at q, or None where
    it does not apply (:func:`~prru_pin.kinematics.compiled_local_twist_jacobians`)."""
    return compiled_local_twist_jacobians(clm, q[None, :], em.n_local, em.closure_columns)


def _local_twist_jacobian(em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray) -> np.ndarray:
    """:func:`local_twist_jacobian` from Pinocchio's kinematic regressors."""
    return _state_local_twist_jacobian(em, clm, kinematic_state(clm, q))


def _state_local_twist_jacobian(
    em: ErrorModel, clm: ClosedLoopModel, state: KinematicState
) -> np.ndarray:
    """:func:`_local_twist_jacobian` from the kinematic state at q."""
    Y_p = np.zeros((6, em.n_local))
    # joint blocks come first, one per joint in joint order: the regressor's columns as they are
    Y_p[:, : 6 * (clm.model.njoints - 1)] = state.measured_regressor
    Y_p[:, em.n_local - 6 :] = np.eye(6)  # the measured frame's own twist: the last block
    Jm_pas = state.measured_passive_jacobian
    if not Jm_pas.shape[1]:
        return Y_p
    # implicit function theorem: G_q[:, pas] dq_pas = -G_p dp, so the measured frame moves by
    # Jm_pas G_pas^-1 (-G_p) dp: its 6 rows solved first (6 right-hand sides, not n_local)
    G_pas = state.closure.jacobian[:, clm.passive_idx]
    return Y_p - _passive_rows(G_pas, Jm_pas) @ _parameter_jacobian(em, clm, state.closure)


def closure_jacobians(
    em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(n_eq, nv) closure Jacobian ``G_q`` and (n_eq, em.n_local) parameter Jacobian ``G_p`` at
    q, with respect to the blocks' local twists.

    Each closure's rows differentiate its residual for right perturbations: the joint
    placements through the kinematic regressors of frame_b and frame_a
    (``xi = v_b - Ad(bMa) v_a``), frame_b's block directly and frame_a's block as ``-Ad(bMa)``
    of it.
    """
    state = closure_state(clm, q)  # no rows on a closure-free model
    return state.jacobian, _parameter_jacobian(em, clm, state)


def _parameter_jacobian(em: ErrorModel, clm: ClosedLoopModel, state: ClosureState) -> np.ndarray:
    """``G_p`` of :func:`closure_jacobians` from the closure system at q."""
    n_joint = 6 * (clm.model.njoints - 1)
    G_p = np.zeros((clm.n_constraints, em.n_local))
    for rows, c, frames, (b_start, a_start) in zip(
        clm.constraint_rows, clm.closures, state.frames, em.closure_columns, strict=True
    ):
        D = c.jacobian(frames.aMb)
        bMa_action = frames.aMb.inverse().action
        G_p[rows, :n_joint] = D @ (frames.regressor_b - bMa_action @ frames.regressor_a)
        G_p[rows, b_start : b_start + 6] = D
        if a_start is not None:
            G_p[rows, a_start : a_start + 6] = -D @ bMa_action
    return G_p


def _passive_rows(G_pas: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``rows G_pas^-1`` (k, n_eq) for a square closure system, else ``rows pinv(G_pas)``.

    A redundant system's rows are dependent; for an admissible right-hand side r (in the range
    of ``G_pas``) the least-squares solution ``pinv(G_pas) r`` is the exact one, unique since
    ``G_pas`` has full column rank at an assembled, non-singular configuration. Solved as the
    transposed system ``G_pas^T X = rows^T`` (the minimum-norm solution when ``G_pas`` is tall:
    ``X^T = rows pinv(G_pas)``).
    """
    if G_pas.shape[0] == G_pas.shape[1]:
        _, _, x, info = dgesv(G_pas.T, rows.T)
        if info == 0:
            return x.T
    else:
        x, _, rank, _ = np.linalg.lstsq(G_pas.T, rows.T, rcond=None)
        if rank == G_pas.shape[1]:
            return x.T
    raise InvalidValueError("configuration", "singular closure", "a non-singular configuration")


def identification_jacobian(
    em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray, params: np.ndarray | None = None
) -> np.ndarray:
    """Analytic identification Jacobian: d(predicted reading) / d(params), device = ``base``.

    The derivative of ``em.kind``'s reading of the measured frame (a local twist for a pose, the
    reflector point in ``base`` for a point) with the actuators held; see :func:`twist_jacobian`
    for the arguments.

    Returns:
        (kind.dim, n): pose: d(local twist of the measured frame)/d(params), linear rows first;
        point: d(reflector point in ``base``)/d(params) [m per m or rad] (a marker set: each
        marker's, the unknown points' columns included).
    """
    if em.kind.reads_local_twist:  # a pose: the reading's derivative is the twist's, exactly
        return twist_jacobian(em, clm, q, params)
    local, oMm = _local_twist_and_pose(em, clm, q)
    kind = em.measure(params)
    J = kind.reading_jacobian(oMm) @ chain_exp(em, params, local)
    if kind.points_unknown:  # the reading moves with the points: minus the residual's derivative
        J -= em.points_jacobian(kind, oMm, kind.predict(oMm))
    return J


def stacked_jacobian(
    em: ErrorModel,
    configurations: Sequence[np.ndarray] | np.ndarray,
    clm: ClosedLoopModel | None = None,
    params: np.ndarray | None = None,
) -> np.ndarray:
    """Identification Jacobians of several configurations stacked: (m * kind.dim, n)."""
    clm = em.clm if clm is None else clm
    return np.vstack([identification_jacobian(em, clm, q, params) for q in configurations])


def simulate_measurement(
    em: ErrorModel,
    params: ArrayLike,
    actuators: ArrayLike,
    *,
    clm: ClosedLoopModel | None = None,
    q_guess: np.ndarray | None = None,
) -> tuple[np.ndarray, ForwardKinematics]:
    """Noise-free reading of the robot ``nominal + params`` at given actuator positions.

    Args:
        em: the error model.
        params: (n,) [m, rad] error parameters of the robot.
        actuators: (n_act,) [m or rad].
        clm: ``em.apply(params)`` if already built (saves its construction).
        q_guess: warm start for the forward kinematics.

    Returns:
        (reading in ``base`` as ``em.measure(params).predict``, forward kinematics).
    """
    clm = em.apply(params) if clm is None else clm
    fk = solve_forward_kinematics(clm, np.asarray(actuators, dtype=float), q_guess, tol=CLOSURE_TOL)
    return em.measure(params).predict(fk.oMplatform), fk
