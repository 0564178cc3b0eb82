"""Closed-loop kinematics: loop closure, forward and inverse kinematics, velocity, workspace.

Conventions:
- ``q``: (nq,) joint configuration [m for prismatic, rad for revolute], Pinocchio's order; prru_pin
  models have one coordinate per joint, so ``q`` and the tangent ``v`` share indices.
- The closure residual of a 6-D closure is ``log6(aMb)`` with ``aMb = oMa^-1 oMb``: a twist in
  frame_a, linear part first [m], then angular [rad]. All closures are stacked, (6K,).
- ``oMplatform``: the measured frame in ``base`` (Pinocchio's world).
- Platform twists are in the measured frame's LOCAL frame (linear, angular) unless stated.
- Pose components used as inverse-kinematics targets: ``x, y, z`` = position of the measured frame
  in ``base`` [m]; ``rx, ry, rz`` = rotation vector ``log3(oRplatform)`` in ``base`` [rad].
"""

from __future__ import annotations

import math
import operator
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike
from scipy.linalg.lapack import dgetrf, dgetrs

from .conventions import POSE_COMPONENTS
from .exceptions import (
    AssemblyModeError,
    ConvergenceError,
    InvalidValueError,
    UnreachablePoseError,
)
from .model import ClosedLoopModel

LOCAL = pin.ReferenceFrame.LOCAL
WORLD = pin.ReferenceFrame.WORLD
#: Closure residual required at return of every solve [m and rad, inf-norm].
CLOSURE_TOL = 1e-12
#: Closure residual of workspace samples [m and rad]: rounding level, for rank decisions.
_POLISH_TOL = 1e-14
#: Default inverse-kinematics task of the 3-PRRU (1T2R): height and tilt about x and y.
DEFAULT_TASK = ("z", "rx", "ry")


@dataclass(frozen=True)
class ForwardKinematics:
    """Result of a loop-closure solve.

    Attributes:
        q: (nq,) [m or rad] the assembled configuration.
        oMplatform: pose of the measured frame in ``base``.
        closure_residual: inf-norm of the closure residual at ``q`` [m and rad].
        iterations: Newton iterations spent, first-order predictor steps included (all
            continuation steps together).
    """

    q: np.ndarray
    oMplatform: pin.SE3
    closure_residual: float
    iterations: int


@dataclass(frozen=True)
class InverseKinematics:
    """Result of an inverse-kinematics solve.

    Attributes:
        actuators: (n_act,) [m or rad] actuator positions.
        q: (nq,) [m or rad] the assembled configuration.
        oMplatform: pose of the measured frame in ``base`` (parasitic components included).
        task: the prescribed component names; ``target`` their values [m or rad].
        residual: inf-norm of closure and task residuals at ``q``.
        iterations: Newton iterations spent.
    """

    actuators: np.ndarray
    q: np.ndarray
    oMplatform: pin.SE3
    task: tuple[str, ...]
    target: np.ndarray
    residual: float
    iterations: int


@dataclass(frozen=True)
class Conditioning:
    """Conditioning of a configuration (SI units: m, rad).

    Attributes:
        closure_condition: 2-norm condition number of the passive closure Jacobian (the matrix
            that the forward-kinematics Newton inverts); infinite at a parallel singularity.
        closure_min_singular_value: its smallest singular value.
        task_condition: condition number of the map actuator rates -> task rates (``z, rx, ry``
            for the 3-PRRU); infinite at a serial singularity.
    """

    closure_condition: float
    closure_min_singular_value: float
    task_condition: float


def closure_residual(clm: ClosedLoopModel, q: ArrayLike) -> np.ndarray:
    """Stacked closure residuals ``log6(aMb)`` of all closures.

    Args:
        clm: the model.
        q: (nq,) [m or rad].

    Returns:
        (6K,) [m, rad] twists in each closure's frame_a.
    """
    q = _configuration(clm, q)
    ws = workspace(clm)
    pin.framesForwardKinematics(ws.model, ws.data, q)
    return _closure_residual(ws.closures)


def closure_jacobian(clm: ClosedLoopModel, q: ArrayLike) -> np.ndarray:
    """Exact Jacobian of :func:`closure_residual`.

    Args:
        clm: the model.
        q: (nq,) [m or rad].

    Returns:
        (n_constraints, nv) d(residual) / dv (see :class:`prru_pin.closures.LoopClosure`).
    """
    q = _configuration(clm, q)
    return _residual_and_jacobian(workspace(clm), q)[1]


def linearize_closure(clm: ClosedLoopModel, q: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Closure residual and its exact Jacobian in one pass, for code that builds on them.

    Leaves ``workspace(clm).data`` with the joint Jacobians and frame placements at ``q``, so
    that frame Jacobians and kinematic regressors can be read from it without another pass.

    Args:
        clm: the model.
        q: (nq,) [m or rad].

    Returns:
        (6K,) residual [m, rad] and (6K, nv) Jacobian, as :func:`closure_residual` and
        :func:`closure_jacobian`.
    """
    return _residual_and_jacobian(workspace(clm), _configuration(clm, q))


# ------------------------------------------------------------------------------------------
# Solver internals. A warm-started forward kinematics is a few Pinocchio calls of ~1 us each;
# the rest of its ~40 us is Python overhead, so the inner loops avoid every call they can
# (numpy calls on a dozen numbers cost more than plain Python on their floats).
# ------------------------------------------------------------------------------------------
_F64 = np.dtype(np.float64)


def _configuration(clm: ClosedLoopModel, q) -> np.ndarray:
    """``clm.check_configuration``, with a fast path for a float64 (nq,) array (returned as is)."""
    if type(q) is np.ndarray and q.dtype is _F64 and q.shape == (clm.model.nq,) and _all_finite(q):
        return q
    return clm.check_configuration(q)


def _actuators(clm: ClosedLoopModel, ws: Workspace, actuators) -> np.ndarray:
    """``clm.check_actuators``, with a fast path for a float64 array of finite values within the
    limits (returned as is); anything else goes through the full check, which raises."""
    if (
        type(actuators) is np.ndarray
        and actuators.dtype is _F64
        and actuators.shape == ws.act.shape
    ):
        values = actuators.tolist()
        lower, upper = ws.bounds
        if (
            math.isfinite(sum(values))
            and all(map(operator.le, lower, values))
            and all(map(operator.le, values, upper))
        ):
            return actuators
    return clm.check_actuators(actuators)


def _all_finite(v: np.ndarray) -> bool:
    """All entries of a float vector finite (a sum of squares of finite values is finite unless
    it overflows: only then the slower elementwise test)."""
    return math.isfinite(v.dot(v)) or bool(np.isfinite(v).all())


def _inf_norm(v: np.ndarray) -> float:
    """max |v_i| of a non-empty vector (cheaper than numpy on a dozen elements)."""
    return max(map(abs, v.tolist()))


class Workspace:
    """The solvers' state for one model: Pinocchio data and the caches that speed them up.

    One workspace per model (see :func:`workspace`); models are immutable, so nothing here can go
    stale. Not thread-safe: use one model object per thread.

    Attributes:
        data: Pinocchio data that every computation on the model writes into.
        closures: per closure (rows of the residual, the closure, oMa, oMb), the placements being
            references into ``data.oMf`` (not copies): they follow every forward-kinematics pass,
            which saves a vector indexing per frame.
        measured: reference to the measured frame's placement in ``data.oMf``.
        act, pas: (n_act,), (n_pas,) indices of the actuated and passive joints in ``q``.
        bounds: the actuator limits as two lists of floats (lower, upper): a few float comparisons
            cost less than numpy calls on a dozen numbers.
        last: the linearisation at the configuration last returned by a closure solve, or None.
    """

    __slots__ = (
        "__weakref__",
        "act",
        "bounds",
        "closures",
        "data",
        "last",
        "measured",
        "model",
        "pas",
    )

    def __init__(self, clm: ClosedLoopModel):
        self.model = clm.model
        self.data = clm.model.createData()
        oMf = self.data.oMf
        self.closures = tuple(
            (rows, c, oMf[c.frame_a_id], oMf[c.frame_b_id])
            for rows, c in zip(clm.constraint_rows, clm.closures, strict=True)
        )
        self.measured = oMf[clm.measured_frame_id]
        self.act = np.array(clm.actuated_idx)
        self.pas = np.array(clm.passive_idx)
        self.bounds = tuple(clm.actuator_limits.T.tolist())
        self.last: _Linearization | None = None


_WORKSPACES: weakref.WeakKeyDictionary[ClosedLoopModel, Workspace] = weakref.WeakKeyDictionary()


def workspace(clm: ClosedLoopModel) -> Workspace:
    """The solver workspace of a model (created on first use, dropped with the model).

    Code that reads Pinocchio quantities after a kinematics call (frame placements, joint
    Jacobians, kinematic regressors) reads them from ``workspace(clm).data``.
    """
    ws = _WORKSPACES.get(clm)
    if ws is None:
        ws = _WORKSPACES[clm] = Workspace(clm)
    return ws


def _closure_residual(closures, extra: int = 0) -> np.ndarray:
    """Stacked closure residuals from the frame placements already in the workspace's data,
    followed by ``extra`` unset entries for the caller."""
    res = np.empty((closures[-1][0].stop if closures else 0) + extra)
    for rows, closure, oMa, oMb in closures:
        res[rows] = closure.residual(oMa.actInv(oMb))
    return res


def _residual_and_jacobian(ws: Workspace, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Residual and exact Jacobian at q; leaves ws.data with joint Jacobians and frames at q."""
    model, data = ws.model, ws.data
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    closures = ws.closures
    n = closures[-1][0].stop if closures else 0
    res, jac = np.empty(n), np.empty((n, model.nv))
    for rows, closure, oMa, oMb in closures:
        # right perturbation of aMb: xi = v_b - Ad(bMa) v_a = Ad(bMo) (Jw_b - Jw_a) dq, with
        # v local twists and Jw spatial (WORLD) Jacobians: one adjoint product instead of two
        dJ = pin.getFrameJacobian(model, data, closure.frame_b_id, WORLD) - pin.getFrameJacobian(
            model, data, closure.frame_a_id, WORLD
        )
        res[rows], D = closure.linearize(oMa.actInv(oMb))
        jac[rows] = D @ (oMb.actionInverse @ dJ)
    return res, jac


class _Linearization:
    """The closure residual at a configuration and a factorised closure Jacobian to step with.

    Attributes:
        key: ``q.tobytes()`` of the configuration that ``res`` was evaluated at.
        res: (6K,) the residual there.
        jac_act: (6K, n_act) actuated columns of the Jacobian.
        lu, piv: LAPACK LU factors of its passive columns (``dgetrf`` of their transpose).
        sign: sign of their determinant (0 when singular): the assembly mode.
    """

    __slots__ = ("jac_act", "key", "lu", "piv", "res", "sign")

    def __init__(self, key, res, jac_act, lu, piv, sign):
        self.key, self.res, self.jac_act = key, res, jac_act
        self.lu, self.piv, self.sign = lu, piv, sign

    def at(self, q: np.ndarray, res: np.ndarray) -> _Linearization:
        """The same factors with the residual at another configuration (a chord linearisation)."""
        return _Linearization(q.tobytes(), res, self.jac_act, self.lu, self.piv, self.sign)

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """``J_p^-1 rhs`` (the Newton step of a residual ``rhs`` is its negative)."""
        return dgetrs(self.lu, self.piv, rhs, trans=1)[0]


def _linearize(ws: Workspace, q: np.ndarray) -> _Linearization:
    """Evaluate and factorise at q (leaves ws.data at q, as :func:`_residual_and_jacobian`)."""
    res, jac = _residual_and_jacobian(ws, q)
    # LU of J_p^T: the transpose of a C-ordered array is the Fortran-ordered array that LAPACK
    # takes without a copy; det(J_p^T) = det(J_p) and dgetrs(trans=1) solves with J_p itself
    lu, piv, _ = dgetrf(jac.take(ws.pas, 1).T)
    sign = _lu_det_sign(lu, piv)
    return _Linearization(q.tobytes(), res, jac.take(ws.act, 1), lu, piv, sign)


def _linearization(ws: Workspace, q: np.ndarray) -> tuple[_Linearization, bool]:
    """Linearisation at q: the cached one if q is exactly (bit for bit) the last closure
    solution, else a new evaluation. Returns it and whether ws.data's frames are at q (only for
    a new one).

    The cached factors were evaluated during (or before) the solve that returned q, and its
    last step with them contracted fast (else nothing is cached): they are a good Jacobian at q
    and their determinant sign is q's assembly mode. The model's placements never change for a
    given ClosedLoopModel (perturbed models are new ones, with a new workspace).
    """
    last = ws.last
    if last is not None and last.key == q.tobytes():
        return last, False
    return _linearize(ws, q), True


def _lu_det_sign(lu: np.ndarray, piv: np.ndarray) -> float:
    """Sign of det from a LAPACK LU factorization (0 when singular)."""
    diagonal = lu.diagonal().tolist()
    if 0.0 in diagonal:
        return 0.0
    # the sign of a floating-point product is exact (underflow gives +-0, overflow +-inf);
    # each row interchange (piv[i] != i, 0-based) flips it
    swaps = sum(map(operator.ne, piv.tolist(), range(len(diagonal))))
    return math.copysign(1.0, math.prod(diagonal)) * (-1.0 if swaps % 2 else 1.0)


#: Most continuation steps a forward-kinematics solve takes (100 m or rad at the default 1 cm).
FK_MAX_STEPS = 10_000
#: Largest passive-joint change per Newton step [rad or m]: keeps Newton on its assembly mode.
_MAX_NEWTON_STEP = 0.2
#: Contraction of the residual per chord step below which the LU factors are kept. A fresh
#: Jacobian costs about three chord steps; along 1 mm warm starts 0.01 re-evaluates it every
#: ~30 solves (0.1: never, at one more step per solve; 0.001: every solve, at none fewer).
_CHORD_CONTRACTION = 0.01


def _step_size_ok(step: np.ndarray) -> bool:
    """Scale a Newton step down to _MAX_NEWTON_STEP (inf-norm) in place; False if not finite."""
    if step.dot(step) <= _MAX_NEWTON_STEP**2:  # the 2-norm bounds the inf-norm: nothing to do
        return True
    norm = _inf_norm(step)
    if not math.isfinite(norm):
        return False
    if norm > _MAX_NEWTON_STEP:
        step *= _MAX_NEWTON_STEP / norm
    return True


def _evaluate(ws: Workspace, q: np.ndarray) -> tuple[np.ndarray, float]:
    """Residual at q and its inf-norm (one forward-kinematics pass)."""
    pin.framesForwardKinematics(ws.model, ws.data, q)
    res = _closure_residual(ws.closures)
    return res, _inf_norm(res)


def _predict(ws: Workspace, q_start, lin, da):
    """First-order predictor: q_start is an (assembled) q with the actuators moved by da.

    ``r(q) + J_a da + J_p dq_p = 0`` gives the passive joints that follow the actuators along
    the closure: a chord Newton step taken from q's linearisation (no evaluation at q_start).
    Returns (q_pred, residual, inf-norm, inf-norm of the linear estimate of the residual at
    q_start), or None when the step leaves the linear model's reach (too long, or no decrease
    below that estimate).
    """
    res_lin = lin.res + lin.jac_act @ da
    step = lin.solve(res_lin)
    if not step.dot(step) <= _MAX_NEWTON_STEP**2:  # also refuses a nan step
        return None
    q_pred = q_start.copy()
    q_pred[ws.pas] -= step
    res, err = _evaluate(ws, q_pred)
    err_lin = _inf_norm(res_lin)
    return (q_pred, res, err, err_lin) if err < err_lin else None


def _newton_closure(
    ws: Workspace, guess: np.ndarray, actuators: np.ndarray, tol: float, max_iter: int
) -> tuple[np.ndarray, float, int, float, float]:
    """Close the loops from ``guess`` with its actuated coordinates moved to ``actuators``.

    Newton on the passive coordinates, with chord steps and backtracking. A move of the
    actuators starts with the first-order predictor from the guess's linearisation (cached when
    the guess is the last solution: a warm start along a trajectory then needs no Jacobian);
    when the predictor falls short, with new factors at the guess, then Newton from the moved
    actuators. The Jacobian is re-evaluated only when the residual stops contracting fast: a
    chord step (reusing the LU factors) costs a forward-kinematics pass instead of a Jacobian.

    Leaves ws.data's frames at the returned q. Returns (q, residual inf-norm, iterations,
    det sign at the guess, det sign of the last factors).
    """
    act = ws.act
    q = guess.copy()
    q[act] = actuators
    if not ws.closures:  # a serial or tree robot: nothing to close
        pin.framesForwardKinematics(ws.model, ws.data, q)
        return q, 0.0, 0, 1.0, 1.0
    lin, at_q = _linearization(ws, guess)
    sign0 = lin.sign
    da = actuators - guess[act]
    it, fast = 0, True  # fast: the factors fit q (chord steps)
    if not da.any():
        res = lin.res
        err = _inf_norm(res)
    else:
        pred = _predict(ws, q, lin, da)
        if pred is None and not at_q:  # the cached factors were too old: new ones at the guess
            lin = _linearize(ws, guess)
            sign0 = lin.sign
            pred = _predict(ws, q, lin, da)
        if pred is None:  # plain Newton from the moved actuators
            lin = _linearize(ws, q)
            res, err = lin.res, _inf_norm(lin.res)
        else:
            q, res, err, err_lin = pred
            it, fast = 1, err < _CHORD_CONTRACTION * err_lin
        at_q = True
    pas = ws.pas
    while err > tol and it < max_iter:
        if not fast:
            lin = _linearize(ws, q)
            res = lin.res
        it += 1
        step = lin.solve(res)
        if not _step_size_ok(step):
            break
        for _ in range(30):  # backtracking line search on the inf-norm of the residual
            q_new = q.copy()
            q_new[pas] -= step
            res_new, err_new = _evaluate(ws, q_new)
            if err_new < err:
                break
            step *= 0.5
        else:
            break
        fast = err_new < _CHORD_CONTRACTION * err
        q, res, err, at_q = q_new, res_new, err_new, True
    if not at_q:  # a cached linearisation had the loops closed already: nothing evaluated at q
        pin.framesForwardKinematics(ws.model, ws.data, q)
    if err <= tol:  # for a warm start from this solution, if the factors still fit it
        ws.last = lin.at(q, res) if fast else None
    return q, float(err), it, sign0, lin.sign


def solve_closure(
    clm: ClosedLoopModel, q_guess: ArrayLike, *, tol: float = CLOSURE_TOL, max_iter: int = 50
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
    q0 = _configuration(clm, q_guess)
    ws = workspace(clm)
    q, err, it, _, _ = _newton_closure(ws, q0, q0[ws.act], tol, max_iter)
    if err > tol:
        raise ConvergenceError("loop closure", err, it, tol)
    return ForwardKinematics(q, pin.SE3(ws.measured), err, it)


def solve_forward_kinematics(
    clm: ClosedLoopModel,
    actuators: ArrayLike,
    q_guess: ArrayLike | None = None,
    *,
    tol: float = CLOSURE_TOL,
    max_step: float = 0.01,
    check_assembly_mode: bool = True,
) -> ForwardKinematics:
    """Forward kinematics: actuator positions -> platform pose and full configuration.

    One Newton solve from ``q_guess`` (or from home when None); if that fails (or, from home,
    lands on another assembly mode than home's), a continuation from the same start in actuator
    steps of at most ``max_step``. Each solve starts with a first-order predictor along the
    closure.

    Args:
        clm: the model.
        actuators: (n_act,) [m or rad] positions of ``clm.actuated_joints``.
        q_guess: (nq,) [m or rad] an assembled configuration near the solution, or None.
        tol: required closure residual (inf-norm) [m and rad].
        max_step: largest actuator change per continuation step [m or rad].
        check_assembly_mode: raise if the solution is on another assembly mode than the start.

    Returns:
        The configuration, the pose of the measured frame in ``base`` and the residual.

    Raises:
        ActuatorLimitError: actuators outside their limits.
        ConvergenceError: the loops could not be closed to ``tol``.
        AssemblyModeError: the solution left the start's assembly mode.
    """
    ws = workspace(clm)
    target = _actuators(clm, ws, actuators)
    start = clm.q_home if q_guess is None else _configuration(clm, q_guess)
    # a direct Newton first (from home too: about 4 steps where the continuation takes 30); the
    # continuation only when it fails or leaves the start's assembly mode
    q_sol, err, iterations, sign0, sign = _newton_closure(ws, start, target, tol, 30)
    if err <= tol and (q_guess is not None or sign0 == sign):
        return _finish(ws, q_sol, err, iterations, sign0, sign, check_assembly_mode)
    q = start
    a_start = start[ws.act]
    if not (math.isfinite(max_step) and max_step > 0):
        raise InvalidValueError("max_step", max_step, "a finite step > 0 [m or rad]")
    travel = float(np.max(np.abs(target - a_start)))
    if travel / max_step > FK_MAX_STEPS:  # limits of 1e308 in a URDF must not loop for ever
        raise ConvergenceError(
            "forward kinematics (loop closure)",
            math.inf,
            0,
            tol,
            hint=f"the actuators are {travel:.3g} from the start, more than {FK_MAX_STEPS} "
            f"continuation steps of {max_step:g}: give a q_guess near the solution",
        )
    n_steps = max(1, math.ceil(travel / max_step))
    err, sign0, sign = 0.0, 1.0, 1.0
    for k in range(1, n_steps + 1):
        a_k = a_start + (target - a_start) * (k / n_steps)
        q, err, it, s0, sign = _newton_closure(ws, q, a_k, tol, 30)
        sign0 = s0 if k == 1 else sign0
        iterations += it
        if err > tol:
            raise ConvergenceError(
                "forward kinematics (loop closure)",
                err,
                iterations,
                tol,
                hint=f"continuation stopped at step {k}/{n_steps}, actuators {a_k.tolist()}",
            )
    return _finish(ws, q, err, iterations, sign0, sign, check_assembly_mode)


def _finish(ws: Workspace, q, err, iterations, sign0, sign, check) -> ForwardKinematics:
    if check and sign0 != sign:
        raise AssemblyModeError(sign0, sign)
    return ForwardKinematics(q, pin.SE3(ws.measured), err, iterations)


def assemble_home(clm: ClosedLoopModel, q_guess: ArrayLike | None = None) -> ClosedLoopModel:
    """The model with its home configuration closed on its own placements.

    Args:
        clm: a model whose ``q_home`` (or ``q_guess``) is near an assembled configuration.
        q_guess: (nq,) [m or rad] where to start instead of ``clm.q_home``; its actuated
            coordinates are held.

    Returns:
        ``clm`` itself when its home is assembled to :data:`CLOSURE_TOL` (and no guess is given),
        else a new model whose ``q_home`` is; it shares ``clm``'s :class:`Workspace` (the same
        Pinocchio model: nothing in the workspace depends on the home).

    Raises:
        ConvergenceError: the loops cannot be closed from there.
    """
    start = clm.q_home if q_guess is None else _configuration(clm, q_guess)
    if not clm.closures:
        return clm if q_guess is None else replace(clm, q_home=start)
    if q_guess is None and _inf_norm(closure_residual(clm, start)) <= CLOSURE_TOL:
        return clm
    assembled = replace(clm, q_home=solve_closure(clm, start).q)
    # the same Pinocchio model and declarations: the workspace (data, last linearisation) fits
    # both, and a perturbed model (ErrorModel.apply, every LM step) then builds one, not two
    _WORKSPACES[assembled] = workspace(clm)
    return assembled


def measured_pose(clm: ClosedLoopModel, q: ArrayLike) -> pin.SE3:
    """Pose ``oMplatform`` of the measured frame in ``base`` at a configuration (no closure solve).

    Args:
        clm: the model.
        q: (nq,) [m or rad].
    """
    q = _configuration(clm, q)
    ws = workspace(clm)
    pin.framesForwardKinematics(ws.model, ws.data, q)
    return pin.SE3(ws.measured)


def solve_forward_kinematics_batch(
    clm: ClosedLoopModel, actuators: ArrayLike
) -> list[ForwardKinematics]:
    """Forward kinematics of every actuator row, each warm-started from the previous solution.

    Args:
        clm: the model.
        actuators: (m, n_act) [m or rad].

    Returns:
        m solutions, in row order (the first from home).
    """
    out, q = [], clm.q_home
    for a in np.atleast_2d(np.asarray(actuators, dtype=float)):
        fk = solve_forward_kinematics(clm, a, q)
        out.append(fk)
        q = fk.q
    return out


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


def _task_indices(task: tuple[str, ...], n_act: int) -> list[int]:
    bad = [c for c in task if c not in POSE_COMPONENTS]
    if bad or len(set(task)) != len(task) or len(task) != n_act:
        raise InvalidValueError(
            "task", list(task), f"{n_act} distinct names among {', '.join(POSE_COMPONENTS)}"
        )
    return [POSE_COMPONENTS.index(c) for c in task]


#: Continuation step of inverse kinematics per pose component (x, y, z [m], rx, ry, rz [rad]):
#: 5 mm / 10 mrad per step keeps Newton in its basin on this mechanism.
_IK_STEP = np.array([0.005, 0.005, 0.005, 0.01, 0.01, 0.01])
#: Most continuation steps of one inverse-kinematics solve: a target more than 10_000 steps
#: (50 m, or 100 rad) from the start is refused as out of reach before any iteration; at about
#: 0.1 ms per step the cap bounds a solve to about a second.
IK_MAX_STEPS = 10_000
_IK_STEP_LIST = _IK_STEP.tolist()
#: Indices of the rotation-vector components (rx, ry, rz) in the pose components.
_ROTATION = (3, 4, 5)


def _out_of_reach(task, goal, start, why: str) -> UnreachablePoseError:
    target = dict(zip(task, goal.tolist(), strict=True))
    return UnreachablePoseError(
        "inverse kinematics",
        _inf_norm(goal - start),
        0,
        CLOSURE_TOL,
        hint=f"target {target} is out of reach: {why}",
    )


def _continuation_steps(task, idx, goal: np.ndarray, start: np.ndarray) -> int:
    """Continuation steps from the start to a finite goal; refuses a goal out of reach.

    Raises:
        UnreachablePoseError: the prescribed rotation-vector components have a norm above pi (a
            rotation vector ``log3`` never does), or the goal needs more than
            :data:`IK_MAX_STEPS` steps (given: how far the farthest component is).
    """
    g, s = goal.tolist(), start.tolist()  # Python floats: a few us less per solve than numpy
    rot = [k for k, i in enumerate(idx) if i in _ROTATION]
    norm = math.hypot(*(g[k] for k in rot))
    if norm > math.pi:
        names = ", ".join(task[k] for k in rot)
        why = f"the rotation-vector components ({names}) have norm {norm:.6g} rad > pi"
        raise _out_of_reach(task, goal, start, why)
    # a float division overflows to inf, never raises
    steps = [abs(g[k] - s[k]) / _IK_STEP_LIST[i] for k, i in enumerate(idx)]
    worst = max(range(len(steps)), key=steps.__getitem__)
    if not steps[worst] <= IK_MAX_STEPS:
        unit = "rad" if idx[worst] in _ROTATION else "m"
        cap = IK_MAX_STEPS * _IK_STEP_LIST[idx[worst]]
        why = (
            f"{task[worst]} is {abs(g[worst] - s[worst]):.6g} {unit} from the start pose, more "
            f"than the {cap:g} {unit} ({IK_MAX_STEPS} continuation steps) that a solve may travel"
        )
        raise _out_of_reach(task, goal, start, why)
    return max(1, math.ceil(steps[worst]))


def _task_residual(ws: Workspace, idx, goal, q) -> tuple[np.ndarray, float]:
    """Closure then task residuals at q (one forward-kinematics pass) and their inf-norm."""
    pin.framesForwardKinematics(ws.model, ws.data, q)
    res = _closure_residual(ws.closures, extra=len(idx))
    res[len(res) - len(idx) :] = pose_components(ws.measured)[idx] - goal
    return res, _inf_norm(res)


def _task_linearize(ws: Workspace, frame_id: int, idx, goal, q):
    """Residual (closure then task rows), its inf-norm, the square Jacobian and its LU factors
    (``dgetrf`` of the transpose, as in :func:`_linearize`; None when exactly singular) at q."""
    res_c, jac_c = _residual_and_jacobian(ws, q)
    oMp = ws.measured
    Jm = pin.getFrameJacobian(ws.model, ws.data, frame_id, LOCAL)
    # d(position)/dv = R Jv ; d(log3 R)/dv = Jlog3(R) Jw (right perturbation)
    jac_pose = np.vstack([oMp.rotation @ Jm[:3], pin.Jlog3(oMp.rotation) @ Jm[3:]])
    res = np.concatenate([res_c, pose_components(oMp)[idx] - goal])
    jac = np.vstack([jac_c, jac_pose[idx]])
    lu, piv, info = dgetrf(jac.T)
    return res, _inf_norm(res), jac, (None if info > 0 else (lu, piv))


def solve_inverse_kinematics(
    clm: ClosedLoopModel,
    target: ArrayLike,
    *,
    task: Sequence[str] | None = None,
    q_guess: ArrayLike | None = None,
    tol: float = CLOSURE_TOL,
    max_iter: int = 60,
) -> InverseKinematics:
    """Inverse kinematics: prescribed pose components -> actuator positions and configuration.

    The 3-PRRU platform has 3 degrees of freedom (1T2R): the target prescribes ``task`` (default
    ``z`` [m], ``rx``, ``ry`` [rad], see the module doc); the other (parasitic) components follow
    from the mechanism and are returned in ``oMplatform``. Closure and task equations are solved
    together by damped Newton on all coordinates, from ``q_guess`` or from home with the target
    approached in steps (5 mm / 10 mrad each, at most :data:`IK_MAX_STEPS`).

    Args:
        clm: the model.
        target: (n_act,) values of the ``task`` components [m or rad].
        task: names of the prescribed components, one per actuator; None: :func:`default_task`.
        q_guess: (nq,) [m or rad] an assembled configuration near the solution, or None for home.
        tol: required residual (inf-norm) of closure and task equations.
        max_iter: iteration limit per continuation step.

    Returns:
        Actuators, configuration and pose.

    Raises:
        InvalidValueError: bad task or target shape, or a target that is not finite.
        UnreachablePoseError: no assembled configuration reaches the target (residual given);
            raised before any iteration for a target farther than :data:`IK_MAX_STEPS`
            continuation steps (50 m / 100 rad) from the start, or with prescribed rotation
            components of norm above pi [rad].
        ActuatorLimitError: the solution needs an actuator outside its limits.
    """
    task = default_task(clm) if task is None else tuple(task)
    idx = _task_indices(task, len(clm.actuated_joints))
    goal = np.asarray(target, dtype=float).reshape(-1)
    if goal.shape != (len(idx),) or not np.isfinite(goal).all():  # no overflow in a dot product
        raise InvalidValueError("target", goal.tolist(), f"{len(idx)} finite values for {task}")
    q = clm.q_home.copy() if q_guess is None else _configuration(clm, q_guess).copy()
    ws = workspace(clm)
    pin.framesForwardKinematics(ws.model, ws.data, q)
    start = pose_components(ws.measured)[idx]
    n_steps = _continuation_steps(task, idx, goal, start)
    iterations = 0
    err = np.inf
    for k in range(1, n_steps + 1):
        final = k == n_steps
        goal_k = goal if final else start + (goal - start) * (k / n_steps)
        q, err, it = _newton_task(clm, ws, q, idx, goal_k, tol if final else 1e-9, max_iter)
        iterations += it
        if not np.isfinite(err) or (err > (tol if final else 1e-9)):
            raise UnreachablePoseError(
                "inverse kinematics",
                err,
                iterations,
                tol,
                hint=f"target {dict(zip(task, goal.tolist(), strict=True))} looks unreachable "
                f"(stopped at step {k}/{n_steps})",
            )
    actuators = _actuators(clm, ws, q[ws.act])
    oMp = pin.SE3(ws.measured)
    return InverseKinematics(actuators, q, oMp, tuple(task), goal, float(err), iterations)


def _newton_task(clm: ClosedLoopModel, ws: Workspace, q, idx, goal, tol, max_iter):
    """Levenberg-Marquardt on closure plus task equations (a square system, all coordinates).

    Undamped steps solve with the LU factors (least squares when exactly singular) and, as in
    :func:`_newton_closure`, reuse them while the residual contracts fast (chord steps: a
    forward-kinematics pass instead of a Jacobian); a failed chord step is retried with the
    Jacobian at q before any damping. Leaves ws.data's frames at the returned q.
    """
    fid = clm.measured_frame_id
    res, err, jac, lu = _task_linearize(ws, fid, idx, goal, q)
    lam, it, fresh, at_q = 0.0, 0, True, True  # fresh: jac and lu are at q
    while err > tol and it < max_iter:
        it += 1
        if lam > 0.0:
            step = np.linalg.solve(jac.T @ jac + lam * np.eye(jac.shape[1]), jac.T @ res)
        elif lu is None:
            step = np.linalg.lstsq(jac, res, rcond=None)[0]  # the minimum-norm step
        else:
            step = dgetrs(*lu, res, trans=1)[0]
        norm = _inf_norm(step)
        if norm > 0.2:
            step *= 0.2 / norm
        q_new = q - step  # the Newton step of a residual res is -J^-1 res
        res_new, err_new = _task_residual(ws, idx, goal, q_new)
        at_q = False
        if err_new < err:
            fast = err_new < _CHORD_CONTRACTION * err
            q, res, err, at_q = q_new, res_new, err_new, True
            lam = 0.0 if lam < 1e-8 else lam / 10
            fresh = False
            if err > tol and (lam > 0.0 or not fast):
                res, err, jac, lu = _task_linearize(ws, fid, idx, goal, q)
                fresh = True
        elif not fresh:  # a chord step failed: first a Newton step with the Jacobian at q
            res, err, jac, lu = _task_linearize(ws, fid, idx, goal, q)
            fresh = at_q = True
        else:
            lam = max(1e-6, 10 * lam)
            if lam > 1e6:
                break
    if not at_q:  # the last evaluation was a rejected trial
        pin.framesForwardKinematics(ws.model, ws.data, q)
    return q, err, it


def platform_jacobian(
    clm: ClosedLoopModel, q: ArrayLike, *, reference: str = "local"
) -> np.ndarray:
    """Platform Jacobian: actuator rates -> twist of the measured frame.

    From the closure constraints ``Jc_p dq_p + Jc_a dq_a = 0``:
    ``J = Jm_a - Jm_p Jc_p^-1 Jc_a``, with ``Jm`` the measured frame's Jacobian.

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
    q = _configuration(clm, q)
    ws = workspace(clm)
    jac_c = _residual_and_jacobian(ws, q)[1]
    Jm = pin.getFrameJacobian(ws.model, ws.data, clm.measured_frame_id, frames[reference])
    act, pas = ws.act, ws.pas
    if not clm.closures:
        return Jm[:, act]
    dqp_dqa = -np.linalg.solve(jac_c[:, pas], jac_c[:, act])
    return Jm[:, act] + Jm[:, pas] @ dqp_dqa


def conditioning(
    clm: ClosedLoopModel, q: ArrayLike, *, task: Sequence[str] | None = None
) -> Conditioning:
    """Conditioning and singularity measures of a configuration; see :class:`Conditioning`.

    A robot without closures has closure condition number 1 and smallest singular value inf
    (nothing to invert). ``task`` defaults to :func:`default_task`.
    """
    task = default_task(clm) if task is None else tuple(task)
    idx = _task_indices(task, len(clm.actuated_joints))
    q = _configuration(clm, q)
    ws = workspace(clm)
    jac_c = _residual_and_jacobian(ws, q)[1]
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


@dataclass(frozen=True)
class WorkspaceSamples:
    """Assembled configurations sampled over an actuator box.

    Attributes:
        actuators: (n, n_act) [m or rad].
        q: (n, nq) [m or rad] assembled configurations (closure residual <= 1e-14).
        closure_condition: (n,) condition number of the passive closure Jacobian at each sample.
    """

    actuators: np.ndarray
    q: np.ndarray
    closure_condition: np.ndarray


def sample_workspace(
    clm: ClosedLoopModel,
    n: int,
    *,
    seed: int = 0,
    half_range: float | ArrayLike | None = None,
    max_condition: float = 1e3,
) -> WorkspaceSamples:
    """Sample assembled configurations with actuators uniform in a box around home.

    Each sample is solved by forward kinematics with continuation from home (so all samples are on
    home's assembly mode) and polished to a closure residual <= 1e-14 (rank decisions on
    identification Jacobians need the loops closed to rounding level). Samples whose FK fails or
    whose closure Jacobian is worse conditioned than ``max_condition`` are redrawn.

    Args:
        clm: the model.
        n: number of samples.
        seed: seed of ``np.random.default_rng``.
        half_range: half-width of the box around the home actuators [m or rad], scalar or
            (n_act,), clipped to the actuator limits; None uses the whole actuator range.
        max_condition: reject configurations whose closure condition number exceeds it.

    Returns:
        The samples.

    Raises:
        InvalidValueError: ``n`` < 1, or fewer than ``n`` good samples after ``20 n`` draws
            (the message names the box).
    """
    if int(n) < 1:
        raise InvalidValueError("n", n, "an integer >= 1")
    rng = np.random.default_rng(seed)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    if half_range is None:
        lo, hi = lim[:, 0], lim[:, 1]
    else:
        half = np.asarray(half_range, dtype=float)
        lo = np.maximum(home - half, lim[:, 0])
        hi = np.minimum(home + half, lim[:, 1])
    acts: list[np.ndarray] = []
    qs: list[np.ndarray] = []
    conds: list[float] = []
    draws = 0
    while len(qs) < n:
        draws += 1
        if draws > 20 * n:
            raise InvalidValueError(
                "workspace box",
                f"half_range={half_range!r}, max_condition={max_condition}",
                f"a box where assembled configurations exist: only {len(qs)} of {n} found in "
                f"{draws - 1} draws (FK failed or the closure Jacobian was worse conditioned)",
            )
        a = rng.uniform(lo, hi)
        try:
            fk = solve_forward_kinematics(clm, a)
            fk = solve_closure(clm, fk.q, tol=_POLISH_TOL, max_iter=5)
        except (ConvergenceError, AssemblyModeError):
            continue
        cond = conditioning(clm, fk.q).closure_condition
        if cond > max_condition:
            continue
        acts.append(a)
        qs.append(fk.q)
        conds.append(cond)
    return WorkspaceSamples(np.array(acts), np.array(qs), np.array(conds))


__all__ = [
    "CLOSURE_TOL",
    "DEFAULT_TASK",
    "FK_MAX_STEPS",
    "IK_MAX_STEPS",
    "Conditioning",
    "ForwardKinematics",
    "InverseKinematics",
    "Workspace",
    "WorkspaceSamples",
    "assemble_home",
    "closure_jacobian",
    "closure_residual",
    "conditioning",
    "default_task",
    "linearize_closure",
    "measured_pose",
    "platform_jacobian",
    "pose_components",
    "sample_workspace",
    "solve_closure",
    "solve_forward_kinematics",
    "solve_forward_kinematics_batch",
    "solve_inverse_kinematics",
    "workspace",
]
