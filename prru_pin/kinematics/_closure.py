"""Loop closure: the Newton matrices, the assembly mode, and the Newton solve of the passive
joints (predictor, chord steps, backtracking) that every forward-kinematics solve runs.
"""

from __future__ import annotations

import math
import operator
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike
from scipy.linalg.lapack import dgetrf, dgetri

from .._linalg import numeric_rank
from ..exceptions import ConvergenceError
from ..model import ClosedLoopModel
from ._policy import CLOSURE_TOL, NEWTON_POLICY
from ._results import ClosureSolve, ForwardKinematics, new_result
from ._state import (
    Linearization,
    Workspace,
    checked_configuration,
    inf_norm,
    reference_basis,
    residual_and_jacobian,
    residual_from_frames,
    workspace,
)


def closure_residual(clm: ClosedLoopModel, q: ArrayLike) -> np.ndarray:
    """Stacked closure residuals of all closures (``log6(aMb)`` for a 6-D closure).

    Args:
        clm: the model.
        q: (nq,) [m or rad].

    Returns:
        (n_constraints,) [m, rad], each closure's rows as ``clm.constraint_rows``.
    """
    q = checked_configuration(clm, q)
    ws = workspace(clm)
    pin.framesForwardKinematics(ws.model, ws.data, q)
    return residual_from_frames(ws.closures)


def closure_jacobian(clm: ClosedLoopModel, q: ArrayLike) -> np.ndarray:
    """Exact Jacobian of :func:`closure_residual`.

    Args:
        clm: the model.
        q: (nq,) [m or rad].

    Returns:
        (n_constraints, nv) d(residual) / dv (see :class:`prru_pin.closures.LoopClosure`).
    """
    q = checked_configuration(clm, q)
    return residual_and_jacobian(workspace(clm), q)[1]


def linearize_closure(clm: ClosedLoopModel, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Closure residual and its exact Jacobian in one pass, for code that builds on them
    (with the closures' frames: :func:`closure_state`).

    Args:
        clm: the model.
        q: (nq,) [m or rad].

    Returns:
        (n_constraints,) residual [m, rad] and (n_constraints, nv) Jacobian, as
        :func:`closure_residual` and :func:`closure_jacobian`.
    """
    return residual_and_jacobian(workspace(clm), checked_configuration(clm, q))


class NewtonMatrix(NamedTuple):
    """The Newton matrix of a Jacobian (:func:`factorize`).

    Attributes:
        inverse: (n, m) the matrix that maps a residual to its Newton step (the step is its
            product's negative), for an (m, n) Jacobian.
        rank: the Jacobian's numerical rank.
        sign: sign of its determinant (0 when not square or singular).
    """

    inverse: np.ndarray
    rank: int
    sign: float


def factorize(jac: np.ndarray) -> NewtonMatrix:
    """The matrix that maps a residual to its Newton step (the step is its product's negative),
    the numerical rank, and the sign of the determinant (0 when not square or singular).

    Square: ``J^-1`` from the LU factors with partial pivoting (an explicit inverse: a step is
    then one matrix-vector product, half the cost of a triangular solve's call; the solvers
    check every residual). The LU is of the transpose: the transpose of a C-ordered array is the
    Fortran-ordered array that LAPACK takes without a copy, det(J^T) = det(J), and the inverse of
    J^T is that of J transposed. A nearly singular square matrix keeps its LU steps (long, then
    clipped: they leave a singular configuration, where a least-squares step would stay in it);
    an exactly singular one (a zero pivot), and a non-square one (an overconstrained closure
    system), get the truncated pseudo-inverse from the SVD: the minimum-norm least-squares step,
    rank decided by :attr:`NewtonPolicy.rank_rtol` (:func:`prru_pin._linalg.numeric_rank`).
    """
    if jac.shape[0] == jac.shape[1]:
        lu, piv, _ = dgetrf(jac.T)
        sign = _lu_det_sign(lu, piv)
        if sign != 0.0:
            return NewtonMatrix(dgetri(lu, piv, overwrite_lu=1)[0].T, jac.shape[0], sign)
    U, s, Vt = np.linalg.svd(jac, full_matrices=False)
    rank = numeric_rank(s, NEWTON_POLICY.rank_rtol)
    return NewtonMatrix((Vt[:rank].T / s[:rank]).dot(U[:, :rank].T), rank, 0.0)


def _lu_det_sign(lu: np.ndarray, piv: np.ndarray) -> float:
    """Sign of det from a LAPACK LU factorization (0 when singular: a zero pivot)."""
    diagonal = lu.diagonal().tolist()
    if 0.0 in diagonal:
        return 0.0
    # the sign of a floating-point product is exact (underflow gives +-0, overflow +-inf);
    # each row interchange (piv[i] != i, 0-based) flips it
    swaps = sum(map(operator.ne, piv.tolist(), range(len(diagonal))))
    return math.copysign(1.0, math.prod(diagonal)) * (-1.0 if swaps % 2 else 1.0)


def _assembly_sign(basis, jac_p: np.ndarray, rank: int) -> float:
    """Assembly mode of an overconstrained system: the sign of ``det(W^T J_p V)``, J_p restricted
    to the reference range and row space ``basis = (W, V)`` (:func:`reference_basis`); 0 when
    J_p lost rank.

    It is a polynomial in J_p, so continuous along any path, +1 at the reference and 0 only where
    ``W^T J_p V`` is singular; where the range and row space of J_p stay those of the reference
    (a planar mechanism: the in-plane rows, whatever the pose), that is exactly where J_p loses
    rank: a parallel singularity, as det(J_p) is for a square system.
    """
    W, V = basis
    if rank < W.shape[1]:
        return 0.0
    lu, piv, _ = dgetrf(W.T.dot(jac_p).dot(V))
    return _lu_det_sign(lu, piv)


def linearize(ws: Workspace, q: np.ndarray) -> Linearization:
    """Evaluate and factorise at q (leaves ws.data at q, as :func:`residual_and_jacobian`)."""
    basis = ws.basis
    if basis is None and not ws.square:  # first, since it moves ws.data to q_reference
        basis = ws.basis = reference_basis(ws)
    res, jac = residual_and_jacobian(ws, q, permuted=True)
    n_pas = len(ws.pas)
    jac_p = jac[:, :n_pas]
    inverse, rank, sign = factorize(jac_p)
    if basis is not None:
        sign = _assembly_sign(basis, jac_p, rank)
    steps = np.zeros((len(q), ws.n_eq))
    steps[ws.pas] = inverse
    jac_act = np.ascontiguousarray(jac[:, n_pas:])  # a contiguous product costs half a view's
    if basis is None:
        return Linearization(q.tobytes(), res, inf_norm(res), jac_act, steps, sign, True)
    return Linearization(
        q.tobytes(), res, inf_norm(res), jac_act, steps, sign, True, jac_p.copy(), rank
    )


def relative_sign(start: Linearization, last: Linearization) -> float:
    """Assembly mode of an overconstrained system's factors ``last`` relative to ``start``'s:
    the sign of ``det(W^T J V)``, J the J_p of ``last`` and (W, V) the range and row space of
    ``start``'s (for a full column rank, ``J_start^T J`` itself: W^T = J_start^T and V = I
    give the same sign without an SVD); 0 when ``last`` lost rank.

    +1 at ``start`` itself and continuous along a path on which J_p keeps its rank and its
    range turns by less than 90 degrees from ``start``'s: a solve decides its branch change
    between its two ends, never against home's range, which the pose may turn (a Delta's turns
    past 90 degrees from home's with +-2.4 rad actuators: tests/test_kinematics.py).
    """
    if last is start:
        return 1.0
    J0, J = start.jac_pas, last.jac_pas
    if last.rank < start.rank:
        return 0.0
    if start.rank == J0.shape[1]:
        reduced = J0.T.dot(J)
    else:
        U, _, Vt = np.linalg.svd(J0, full_matrices=False)
        reduced = U[:, : start.rank].T.dot(J).dot(Vt[: start.rank].T)
    lu, piv, _ = dgetrf(reduced)
    return _lu_det_sign(lu, piv)


def cached_linearization(ws: Workspace, q: np.ndarray) -> tuple[Linearization, bool]:
    """Linearisation at q: a cached one if q is exactly (bit for bit) the last closure solution
    or the last start from home, else a new evaluation. Returns it and whether it is new (then
    ws.data's frames are at q).

    The cached factors of a solution were evaluated during (or before) the solve that returned
    q, and its last step with them contracted fast (else nothing is cached): they are a good
    Jacobian at q and their determinant sign is q's assembly mode. The model's placements never
    change for a given ClosedLoopModel (perturbed models are new ones, with a new workspace).
    """
    key = q.tobytes()
    for cached in (ws.last, ws.home):
        if cached is not None and cached.key == key:
            return cached, False
    return linearize(ws, q), True


def keep_factors(err_new: float, err: float, tol: float) -> bool:
    """Whether to keep the factors after a step that took the residual from err to err_new:
    yes when chord steps contracting as this one did reach tol in at most
    :attr:`NewtonPolicy.chord_steps` more steps."""
    n = NEWTON_POLICY.chord_steps
    # tol / e1 >= (e1 / e0)^N without a division or a logarithm: both sides stay far inside the
    # floating-point range for residuals between tol = 1e-12 and 1e70
    return err_new <= tol or (err_new < err and tol * err**n >= err_new ** (n + 1))


def _step_size_ok(step: np.ndarray) -> bool:
    """Scale a Newton step down to :attr:`NewtonPolicy.max_step` (inf-norm) in place; False if
    not finite."""
    max_step = NEWTON_POLICY.max_step
    if step.dot(step) <= max_step**2:  # the 2-norm bounds the inf-norm: nothing to do
        return True
    norm = inf_norm(step)
    if not math.isfinite(norm):
        return False
    if norm > max_step:
        step *= max_step / norm
    return True


def evaluate(ws: Workspace, q: np.ndarray) -> tuple[np.ndarray, float]:
    """Residual at q and its inf-norm (one forward-kinematics pass)."""
    pin.framesForwardKinematics(ws.model, ws.data, q)
    res = np.empty(ws.n_eq)
    for rows, residual, oMa, oMb in ws.residuals:
        res[rows] = residual(oMa.actInv(oMb))
    return res, max(map(abs, res.tolist()))


class _Prediction(NamedTuple):
    """Where the first-order predictor lands (:func:`_predict`).

    Attributes:
        q: (nq,) [m or rad] the predicted configuration.
        res: (n_eq,) [m and rad] the closure residual there; err: its inf-norm.
        err_lin: inf-norm of the linear estimate of the residual at the predictor's start.
        trial: the linearisation at ``q``, or None when it was only evaluated.
    """

    q: np.ndarray
    res: np.ndarray
    err: float
    err_lin: float
    trial: Linearization | None


class _Trial(NamedTuple):
    """An evaluated trial point: (nq,) ``q`` [m or rad], (n_eq,) residual ``res`` [m and rad]
    and its inf-norm ``err``."""

    q: np.ndarray
    res: np.ndarray
    err: float


def _predict(
    ws: Workspace, q_start: np.ndarray, lin: Linearization, da: np.ndarray
) -> _Prediction | None:
    """First-order predictor: q_start is an (assembled) q with the actuators moved by da.

    ``r(q) + J_a da + J_p dq_p = 0`` gives the passive joints that follow the actuators along
    the closure (in least squares for an overconstrained system): a chord Newton step taken from
    q's linearisation (no evaluation at q_start). A step beyond
    :attr:`NewtonPolicy.chord_reach` lands where these factors would contract slowly: its point
    is linearised at once (the residual comes with the Jacobian), else only evaluated. None when
    the step leaves the linear model's reach (longer than
    :attr:`NewtonPolicy.max_predictor_step`, or no decrease below the linear estimate).
    """
    res_lin = lin.res + lin.jac_act.dot(da)
    step = lin.inverse.dot(res_lin)
    length2 = step.dot(step)
    if not length2 <= NEWTON_POLICY.max_predictor_step**2:  # also refuses a nan step
        return None
    q_pred = q_start - step
    trial = linearize(ws, q_pred) if length2 > NEWTON_POLICY.chord_reach**2 else None
    res, err = evaluate(ws, q_pred) if trial is None else (trial.res, trial.err)
    err_lin = inf_norm(res_lin)
    return new_result(_Prediction, (q_pred, res, err, err_lin, trial)) if err < err_lin else None


def newton_closure(
    ws: Workspace,
    guess: np.ndarray,
    actuators: np.ndarray,
    tol: float,
    max_iter: int,
    start: Linearization | None = None,
) -> ClosureSolve:
    """Close the loops from ``guess`` with its actuated coordinates moved to ``actuators``.

    Newton on the passive coordinates, with chord steps and backtracking. A move of the
    actuators starts with the first-order predictor from the guess's linearisation (``start``
    when given, else the cached one when the guess is the last solution: a warm start along a
    trajectory then needs no Jacobian); when the predictor falls short, with new factors at the
    guess, then Newton from the moved actuators. Each trial point is either only evaluated (a
    chord step: one forward-kinematics pass) or linearised at once (its residual comes with the
    Jacobian: never a second pass at one point): linearised after a step that contracted too
    slowly for its factors to be kept (:func:`keep_factors`), except that a fresh Jacobian is
    first trusted for one step (Newton near the solution contracts quadratically).

    The compiled solver (``ws.kernel``, same rules with fresh factors at every point) runs first
    when there is no ``start``; what it does not close is solved here from the same guess.

    Leaves ws.data's frames at the returned q.
    """
    act = ws.act
    spent = 0
    if ws.kernel is not None and start is None:
        solved = ws.kernel.newton(guess, actuators, tol, max_iter)
        # None: a case the compiled solver leaves to this one; not closed (from a guess far from
        # any solution, where the two solvers' paths differ): this one tries from the same guess
        if solved is not None and solved.err <= tol:
            pin.framesForwardKinematics(ws.model, ws.data, solved.q)
            return solved
        spent = 0 if solved is None else solved.iterations
    q = guess.copy()
    q[act] = actuators
    if not ws.closures:  # a serial or tree robot: nothing to close
        pin.framesForwardKinematics(ws.model, ws.data, q)
        return ClosureSolve(q, 0.0, 0, 1.0, 1.0)
    lin, synced = (start, False) if start is not None else cached_linearization(ws, guess)
    sign0, first = lin.sign, lin
    da = actuators - guess[act]
    # renew: linearise the next trial point; exact: lin's factors are at q
    it, renew, exact, res, err = 0, False, lin.exact, lin.res, lin.err
    if da.dot(da):  # the actuators move (a dot product: cheaper than any())
        pred = _predict(ws, q, lin, da)
        if pred is None and not lin.exact:  # the cached factors were too old: new ones
            lin = linearize(ws, guess)
            sign0, first = lin.sign, lin
            pred = _predict(ws, q, lin, da)
        if pred is None:  # plain Newton from the moved actuators
            lin = linearize(ws, q)
            res, err, exact = lin.res, lin.err, True
        else:
            q, res, err, err_lin, trial = pred
            it, exact = 1, trial is not None
            renew = trial is None and not keep_factors(err, err_lin, tol)
            lin = lin if trial is None else trial
        synced = True
    while err > tol and it < max_iter:
        it += 1
        step = lin.inverse.dot(res)
        if not _step_size_ok(step):
            break
        q_new = q - step
        trial = linearize(ws, q_new) if renew else None
        res_new, err_new = evaluate(ws, q_new) if trial is None else (trial.res, trial.err)
        if not err_new < err:
            if not exact:  # chord factors gone stale: new ones at q, and the step again
                lin = linearize(ws, q)
                res, renew, exact, synced = lin.res, False, True, True
                continue
            trial = None
            back = _backtrack(ws, q, step, err)
            if back is None:
                synced = False  # ws.data is at the last rejected trial
                break
            q_new, res_new, err_new = back
        keep = keep_factors(err_new, err, tol)
        # fresh factors are trusted for a step, unless Newton itself (exact factors) was slow
        renew = not keep and (exact or trial is None)
        q, res, err, synced, exact = q_new, res_new, err_new, True, trial is not None
        lin = lin if trial is None else trial
    if not synced:  # nothing (accepted) was evaluated at q
        pin.framesForwardKinematics(ws.model, ws.data, q)
    if err <= tol:  # for a warm start from this solution, if the factors still fit it
        ws.last = lin if exact else (None if renew else lin.at(q, res, err))
    sign = lin.sign
    if first.jac_pas is not None and sign0 != 0.0:  # as the compiled solver: see relative_sign
        sign = sign0 * relative_sign(first, lin)
    return new_result(ClosureSolve, (q, float(err), it + spent, sign0, sign))


def _backtrack(ws: Workspace, q: np.ndarray, step: np.ndarray, err: float) -> _Trial | None:
    """Backtracking line search on the inf-norm of the residual (step halved in place up to
    :attr:`NewtonPolicy.max_halvings` times): the first point that lowers it, or None."""
    for _ in range(NEWTON_POLICY.max_halvings):
        step *= 0.5
        q_new = q - step
        res_new, err_new = evaluate(ws, q_new)
        if err_new < err:
            return _Trial(q_new, res_new, err_new)
    return None


def solve_closure(
    clm: ClosedLoopModel,
    q_guess: ArrayLike,
    *,
    tol: float = CLOSURE_TOL,
    max_iter: int = NEWTON_POLICY.closure_max_iter,
) -> ForwardKinematics:
    """Close the loops from ``q_guess``, holding its actuated coordinates.

    Args:
        clm: the model.
        q_guess: (nq,) [m or rad] starting configuration.
        tol: required closure residual (inf-norm) [m and rad].
        max_iter: Newton iteration limit.

    Returns:
        The assembled configuration.

    Raises:
        ConvergenceError: the residual stays above ``tol``.
    """
    q0 = checked_configuration(clm, q_guess)
    ws = workspace(clm)
    q, err, it, _, _ = newton_closure(ws, q0, q0[ws.act], tol, max_iter)
    if err > tol:
        raise ConvergenceError("loop closure", err, it, tol)
    return ForwardKinematics(q, ws.measured.copy(), err, it)
