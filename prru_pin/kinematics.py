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
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv, dgetrs

from .exceptions import (
    AssemblyModeError,
    ConvergenceError,
    InvalidValueError,
    UnreachablePoseError,
)
from .model import ClosedLoopModel, check_configuration

LOCAL = pin.ReferenceFrame.LOCAL
WORLD = pin.ReferenceFrame.WORLD
#: Closure residual required at return of every solve [m and rad, inf-norm].
CLOSURE_TOL = 1e-12
#: Closure residual of workspace samples [m and rad]: rounding level, for rank decisions.
_POLISH_TOL = 1e-14
#: Names of the pose components that an inverse-kinematics target may prescribe.
POSE_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")
#: Default inverse-kinematics task of the 3-PRRU (1T2R): height and tilt about x and y.
DEFAULT_TASK = ("z", "rx", "ry")


@dataclass(frozen=True)
class ForwardKinematics:
    """Result of a loop-closure solve.

    Attributes:
        q: (nq,) [m or rad] the assembled configuration.
        oMplatform: pose of the measured frame in ``base``.
        closure_residual: inf-norm of the closure residual at ``q`` [m and rad].
        iterations: Newton iterations spent (all continuation steps together).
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


def closure_residual(clm: ClosedLoopModel, q: np.ndarray) -> np.ndarray:
    """Stacked closure residuals ``log6(aMb)`` of all closures.

    Args:
        clm: the model.
        q: (nq,) [m or rad].

    Returns:
        (6K,) [m, rad] twists in each closure's frame_a.
    """
    q = check_configuration(clm, q)
    pin.framesForwardKinematics(clm.model, clm.data, q)
    return _residual(clm)


def closure_jacobian(clm: ClosedLoopModel, q: np.ndarray) -> np.ndarray:
    """Exact Jacobian of :func:`closure_residual`.

    Args:
        clm: the model.
        q: (nq,) [m or rad].

    Returns:
        (6K, nv) d(log6(aMb)) / dv, rows in frame_a of each closure.
    """
    q = check_configuration(clm, q)
    return _residual_and_jacobian(clm, q)[1]


def _residual(clm: ClosedLoopModel) -> np.ndarray:
    """Residual from the frame placements already in ``clm.data``."""
    if not clm.closures:
        return np.zeros(0)
    oMf = clm.data.oMf
    return np.concatenate([pin.log6(oMf[a].actInv(oMf[b])).vector for a, b in clm._closure_frames])


def _residual_and_jacobian(clm: ClosedLoopModel, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Residual and exact Jacobian at q; leaves clm.data with joint Jacobians and frames at q."""
    model, data = clm.model, clm.data
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    oMf = data.oMf
    if not clm.closures:  # a serial or tree robot: nothing to close
        return np.zeros(0), np.zeros((0, model.nv))
    res, rows = [], []
    for a, b in clm._closure_frames:
        oMa, oMb = oMf[a], oMf[b]
        aMb = oMa.actInv(oMb)
        # right perturbation of aMb: xi = v_b - Ad(bMa) v_a = Ad(bMo) (Jw_b - Jw_a) dq, with
        # v local twists and Jw spatial (WORLD) Jacobians: one adjoint product instead of two
        dJ = pin.getFrameJacobian(model, data, b, WORLD) - pin.getFrameJacobian(
            model, data, a, WORLD
        )
        res.append(pin.log6(aMb).vector)
        rows.append(pin.Jlog6(aMb) @ (oMb.inverse().action @ dJ))
    return np.concatenate(res), np.vstack(rows)


def _lu_det_sign(lu: np.ndarray, piv: np.ndarray) -> float:
    """Sign of det from a LAPACK LU factorization (0 when singular)."""
    negative = np.count_nonzero(lu.diagonal() < 0) + np.count_nonzero(piv != _ARANGE[: piv.size])
    return 0.0 if not lu.diagonal().all() else (-1.0 if negative % 2 else 1.0)


_ARANGE = np.arange(256, dtype=np.int32)


#: Largest passive-joint change per Newton step [rad or m]: keeps Newton on its assembly mode.
_MAX_NEWTON_STEP = 0.2


def _newton_closure(
    clm: ClosedLoopModel, q: np.ndarray, tol: float, max_iter: int
) -> tuple[np.ndarray, float, int, float, float]:
    """Newton on the passive coordinates (actuated ones held), with chord steps and backtracking.

    The Jacobian is re-evaluated only when the residual stops contracting fast: a chord step
    (reusing the LU factors) costs a forward-kinematics pass instead of a Jacobian.

    Returns (q, residual inf-norm, iterations, det sign at the start, det sign at the end).
    """
    pas = clm.passive_idx
    q = q.copy()
    res, jac = _residual_and_jacobian(clm, q)
    if not clm.closures:
        return q, 0.0, 0, 1.0, 1.0
    err = np.abs(res).max()
    lu, piv, step, _ = dgesv(jac[:, pas], -res)
    sign0 = sign = _lu_det_sign(lu, piv)
    it = 0
    while err > tol and it < max_iter:
        it += 1
        norm = np.abs(step).max()
        if not np.isfinite(norm):
            break
        if norm > _MAX_NEWTON_STEP:
            step *= _MAX_NEWTON_STEP / norm
        for _ in range(30):  # backtracking line search on the inf-norm of the residual
            q_new = q.copy()
            q_new[pas] += step
            pin.framesForwardKinematics(clm.model, clm.data, q_new)
            res_new = _residual(clm)
            err_new = np.abs(res_new).max()
            if err_new < err:
                break
            step *= 0.5
        else:
            break
        q, res, err_prev, err = q_new, res_new, err, err_new
        if err <= tol:
            break
        if err < 0.1 * err_prev:  # fast contraction: chord step with the old factors
            step, _ = dgetrs(lu, piv, -res)
        else:
            res, jac = _residual_and_jacobian(clm, q)
            lu, piv, step, _ = dgesv(jac[:, pas], -res)
            sign = _lu_det_sign(lu, piv)
    return q, float(err), it, sign0, sign


def solve_closure(
    clm: ClosedLoopModel, q_guess: np.ndarray, *, tol: float = CLOSURE_TOL, max_iter: int = 50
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
    q0 = check_configuration(clm, q_guess)
    q, err, it, _, _ = _newton_closure(clm, q0, tol, max_iter)
    if err > tol:
        raise ConvergenceError("loop closure", err, it, tol)
    return ForwardKinematics(q, pin.SE3(clm.data.oMf[clm.measured_frame_id]), err, it)


def solve_forward_kinematics(
    clm: ClosedLoopModel,
    actuators: np.ndarray,
    q_guess: np.ndarray | None = None,
    *,
    tol: float = CLOSURE_TOL,
    max_step: float = 0.01,
    check_assembly_mode: bool = True,
) -> ForwardKinematics:
    """Forward kinematics: actuator positions -> platform pose and full configuration.

    With ``q_guess`` the solve is warm-started from it (one Newton solve; if that fails, a
    continuation from it). Without, it continues from home in actuator steps of at most
    ``max_step``, with a first-order predictor at each step.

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
    target = clm.check_actuators(actuators)
    act = clm.actuated_idx
    iterations = 0
    if q_guess is not None:
        start = check_configuration(clm, q_guess)
        q = start.copy()
        q[act] = target
        # det sign at the warm start (actuators moved) stands for the guess's: both are within
        # one small step of each other, far from a singularity in a well-conditioned workspace
        q_sol, err, iterations, sign0, sign = _newton_closure(clm, q, tol, 30)
        if err <= tol:
            return _finish(clm, q_sol, err, iterations, sign0, sign, check_assembly_mode)
    else:
        start = clm.q_home
    q = start.copy()
    a_start = start[act]
    n_steps = max(1, math.ceil(np.max(np.abs(target - a_start)) / max_step))
    err, sign0 = 0.0, None
    for k in range(1, n_steps + 1):
        a_k = a_start + (target - a_start) * (k / n_steps)
        q = _predict(clm, q, a_k)
        q, err, it, s0, sign = _newton_closure(clm, q, tol, 30)
        sign0 = s0 if sign0 is None else sign0
        iterations += it
        if err > tol:
            raise ConvergenceError(
                "forward kinematics (loop closure)",
                err,
                iterations,
                tol,
                hint=f"continuation stopped at step {k}/{n_steps}, actuators {a_k.tolist()}",
            )
    return _finish(clm, q, err, iterations, sign0, sign, check_assembly_mode)


def _finish(clm, q, err, iterations, sign0, sign, check) -> ForwardKinematics:
    if check and sign0 != sign:
        raise AssemblyModeError(sign0, sign)
    oMp = pin.SE3(clm.data.oMf[clm.measured_frame_id])
    return ForwardKinematics(q, oMp, float(err), iterations)


def _predict(clm: ClosedLoopModel, q: np.ndarray, actuators: np.ndarray) -> np.ndarray:
    """First-order predictor: move the actuators and the passive joints along the closure."""
    act, pas = clm.actuated_idx, clm.passive_idx
    jac = _residual_and_jacobian(clm, q)[1]
    da = actuators - q[act]
    q_new = q.copy()
    q_new[act] = actuators
    try:
        q_new[pas] -= np.linalg.solve(jac[:, pas], jac[:, act] @ da)
    except np.linalg.LinAlgError:
        pass  # singular start: Newton from the unpredicted point
    return q_new


def pose_components(oMplatform: pin.SE3) -> np.ndarray:
    """(6,) ``x, y, z`` [m] and rotation vector ``rx, ry, rz`` [rad] of a pose in ``base``."""
    return np.concatenate([oMplatform.translation, pin.log3(oMplatform.rotation)])


def default_task(clm: ClosedLoopModel) -> tuple[str, ...]:
    """Task components prescribed by inverse kinematics when none are given.

    3 actuators: ``("z", "rx", "ry")`` (the 3-PRRU's 1T2R motion); 6: the full pose.

    Raises:
        InvalidValueError: any other actuator count (give ``task`` explicitly).
    """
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


def _task_residual_and_jacobian(clm, q, idx):
    """Closure plus task residual and Jacobian at q (frames already updated by the call)."""
    res_c, jac_c = _residual_and_jacobian(clm, q)
    oMp = clm.data.oMf[clm.measured_frame_id]
    Jm = pin.getFrameJacobian(clm.model, clm.data, clm.measured_frame_id, LOCAL)
    # d(position)/dv = R Jv ; d(log3 R)/dv = Jlog3(R) Jw (right perturbation)
    jac_pose = np.vstack([oMp.rotation @ Jm[:3], pin.Jlog3(oMp.rotation) @ Jm[3:]])
    return res_c, jac_c, pose_components(oMp)[idx], jac_pose[idx]


def solve_inverse_kinematics(
    clm: ClosedLoopModel,
    target: np.ndarray,
    *,
    task: tuple[str, ...] | None = None,
    q_guess: np.ndarray | None = None,
    tol: float = CLOSURE_TOL,
    max_iter: int = 60,
) -> InverseKinematics:
    """Inverse kinematics: prescribed pose components -> actuator positions and configuration.

    The 3-PRRU platform has 3 degrees of freedom (1T2R): the target prescribes ``task`` (default
    ``z`` [m], ``rx``, ``ry`` [rad], see the module doc); the other (parasitic) components follow
    from the mechanism and are returned in ``oMplatform``. Closure and task equations are solved
    together by damped Newton on all coordinates, from ``q_guess`` or from home with the target
    approached in steps.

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
        InvalidValueError: bad task or target shape.
        UnreachablePoseError: no assembled configuration reaches the target (residual given).
        ActuatorLimitError: the solution needs an actuator outside its limits.
    """
    task = default_task(clm) if task is None else tuple(task)
    idx = _task_indices(task, len(clm.actuated_joints))
    goal = np.asarray(target, dtype=float).reshape(-1)
    if goal.shape != (len(idx),) or not np.all(np.isfinite(goal)):
        raise InvalidValueError("target", goal.tolist(), f"{len(idx)} finite values for {task}")
    q = clm.q_home.copy() if q_guess is None else check_configuration(clm, q_guess).copy()
    pin.framesForwardKinematics(clm.model, clm.data, q)
    start = pose_components(clm.data.oMf[clm.measured_frame_id])[idx]
    # continuation: 5 mm / 10 mrad per step keeps Newton in its basin on this mechanism
    scale = np.array([0.005 if POSE_COMPONENTS[i] in "xyz" else 0.01 for i in idx])
    n_steps = max(1, math.ceil(np.max(np.abs(goal - start) / scale)))
    iterations = 0
    err = np.inf
    for k in range(1, n_steps + 1):
        goal_k = start + (goal - start) * (k / n_steps)
        final = k == n_steps
        q, err, it = _newton_task(clm, q, idx, goal_k, tol if final else 1e-9, max_iter)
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
    actuators = q[clm.actuated_idx]
    clm.check_actuators(actuators)
    oMp = pin.SE3(clm.data.oMf[clm.measured_frame_id])
    return InverseKinematics(actuators, q, oMp, tuple(task), goal, float(err), iterations)


def _newton_task(clm, q, idx, goal, tol, max_iter):
    def evaluate(qq):
        res_c, jac_c, val, jac_t = _task_residual_and_jacobian(clm, qq, idx)
        return np.concatenate([res_c, val - goal]), np.vstack([jac_c, jac_t])

    res, jac = evaluate(q)
    err = np.max(np.abs(res))
    lam = 0.0
    it = 0
    while err > tol and it < max_iter:
        it += 1
        if lam == 0.0:
            step = np.linalg.lstsq(jac, -res, rcond=None)[0]
        else:
            step = np.linalg.solve(jac.T @ jac + lam * np.eye(jac.shape[1]), -jac.T @ res)
        norm = np.max(np.abs(step))
        if norm > 0.2:
            step *= 0.2 / norm
        res_new, jac_new = evaluate(q + step)
        err_new = np.max(np.abs(res_new))
        if err_new < err:
            q, res, jac, err = q + step, res_new, jac_new, err_new
            lam = 0.0 if lam < 1e-8 else lam / 10
        else:
            lam = max(1e-6, 10 * lam)
            if lam > 1e6:
                break
    evaluate(q)  # leave clm.data at q
    return q, err, it


def platform_jacobian(
    clm: ClosedLoopModel, q: np.ndarray, *, reference: str = "local"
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
    q = check_configuration(clm, q)
    jac_c = _residual_and_jacobian(clm, q)[1]
    Jm = pin.getFrameJacobian(clm.model, clm.data, clm.measured_frame_id, frames[reference])
    act, pas = clm.actuated_idx, clm.passive_idx
    if not clm.closures:
        return Jm[:, act]
    dqp_dqa = -np.linalg.solve(jac_c[:, pas], jac_c[:, act])
    return Jm[:, act] + Jm[:, pas] @ dqp_dqa


def conditioning(
    clm: ClosedLoopModel, q: np.ndarray, *, task: tuple[str, ...] | None = None
) -> Conditioning:
    """Conditioning and singularity measures of a configuration; see :class:`Conditioning`.

    A robot without closures has closure condition number 1 and smallest singular value inf
    (nothing to invert). ``task`` defaults to :func:`default_task`.
    """
    task = default_task(clm) if task is None else tuple(task)
    idx = _task_indices(task, len(clm.actuated_joints))
    q = check_configuration(clm, q)
    jac_c = _residual_and_jacobian(clm, q)[1]
    if clm.closures:
        sv = np.linalg.svd(jac_c[:, clm.passive_idx], compute_uv=False)
        closure_cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    else:
        sv = np.array([math.inf])
        closure_cond = 1.0
    try:
        J = platform_jacobian(clm, q, reference="local")
        oMp = clm.data.oMf[clm.measured_frame_id]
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
    half_range: float | np.ndarray | None = None,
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
        InvalidValueError: ``n`` < 1.
        ConvergenceError: fewer than ``n`` good samples after ``20 n`` draws.
    """
    if int(n) < 1:
        raise InvalidValueError("n", n, "an integer >= 1")
    rng = np.random.default_rng(seed)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    if half_range is None:
        lo, hi = lim[:, 0], lim[:, 1]
    else:
        lo = np.maximum(home - half_range, lim[:, 0])
        hi = np.minimum(home + half_range, lim[:, 1])
    acts, qs, conds = [], [], []
    draws = 0
    while len(qs) < n:
        draws += 1
        if draws > 20 * n:
            raise ConvergenceError(
                "workspace sampling", len(qs), draws, n, hint="too few assembled samples in the box"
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
    "POSE_COMPONENTS",
    "Conditioning",
    "ForwardKinematics",
    "InverseKinematics",
    "WorkspaceSamples",
    "closure_jacobian",
    "closure_residual",
    "conditioning",
    "default_task",
    "platform_jacobian",
    "pose_components",
    "sample_workspace",
    "solve_closure",
    "solve_forward_kinematics",
    "solve_inverse_kinematics",
]
