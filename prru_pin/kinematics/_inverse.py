"""Inverse kinematics: prescribed pose components -> actuators and configuration, by damped
Newton along a task continuation, and on a serial arm Levenberg-Marquardt restarts from seeded
configurations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._linalg import numeric_rank
from ..exceptions import InvalidValueError, UnreachablePoseError
from ..model import ClosedLoopModel
from ._closure import factorize, keep_factors
from ._policy import CLOSURE_TOL, NEWTON_POLICY
from ._results import InverseKinematics
from ._state import (
    LOCAL,
    Workspace,
    checked_actuators,
    checked_configuration,
    inf_norm,
    residual_and_jacobian,
    residual_from_frames,
    workspace,
)
from ._task import default_task, pose_components, task_indices


class _TaskLinearization(NamedTuple):
    """Closure plus task equations linearised at a configuration (:func:`_task_linearize`).

    Attributes:
        res: (n_eq + n_task,) residual, closure rows then task rows [m and rad]; err: its
            inf-norm.
        jac: (n_eq + n_task, nv) its Jacobian [per m or rad].
        inverse: (nv, n_eq + n_task) its Newton matrix (:func:`~._closure.factorize`).
    """

    res: np.ndarray
    err: float
    jac: np.ndarray
    inverse: np.ndarray


class _TaskSolve(NamedTuple):
    """The end of an inverse-kinematics Newton or Levenberg-Marquardt solve: (nq,) ``q``
    [m or rad] (ws.data's frames there), the residual inf-norm ``err`` and the ``iterations``."""

    q: np.ndarray
    err: float
    iterations: int


class _TaskPath(NamedTuple):
    """The end of a task continuation (:func:`_task_continuation`).

    Attributes:
        q: (nq,) [m or rad] the last configuration; err: its residual inf-norm.
        iterations: iterations spent.
        stopped: the step that did not converge (0: all did, err <= tol).
    """

    q: np.ndarray
    err: float
    iterations: int
    stopped: int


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
        inf_norm(goal - start),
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
    res = residual_from_frames(ws.closures, extra=len(idx))
    res[len(res) - len(idx) :] = pose_components(ws.measured)[idx] - goal
    return res, inf_norm(res)


def _task_linearize(ws: Workspace, frame_id: int, idx, goal, q) -> _TaskLinearization:
    """Residual (closure then task rows), its inf-norm, the Jacobian and its Newton matrix (the
    inverse of a square one, else the minimum-norm least-squares pseudo-inverse: an
    overconstrained closure system makes the system tall; see :func:`factorize`) at q."""
    res_c, jac_c = residual_and_jacobian(ws, q)
    oMp = ws.measured
    Jm = pin.getFrameJacobian(ws.model, ws.data, frame_id, LOCAL)
    # d(position)/dv = R Jv ; d(log3 R)/dv = Jlog3(R) Jw (right perturbation)
    jac_pose = np.vstack([oMp.rotation @ Jm[:3], pin.Jlog3(oMp.rotation) @ Jm[3:]])
    res = np.concatenate([res_c, pose_components(oMp)[idx] - goal])
    jac = np.vstack([jac_c, jac_pose[idx]])
    return _TaskLinearization(res, inf_norm(res), jac, factorize(jac).inverse)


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

    On a serial arm (no closures) the continuation starts only from a regular configuration (a
    UR arm's home is singular); where it is not taken, fails (a path that leaves the workspace)
    or ends outside the limits, Levenberg-Marquardt restarts straight to the target from
    :data:`IK_RESTARTS` seeded configurations (within the limits and one turn; the same on
    every call) and keeps the first solution within the limits; a revolute actuator outside
    them is moved by whole turns into them (the same pose). The residual is checked at the
    returned configuration in every case. An unreachable target on a serial arm costs all
    restarts (0.2 s on a UR5).
    Which solution (elbow up or down, ...) comes back from home is not specified: pass
    ``q_guess`` near the wanted one.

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
        UnreachablePoseError: no assembled configuration reaches the target (residual given:
            on a serial arm the smallest the restarts reached);
            raised before any iteration for a target farther than :data:`IK_MAX_STEPS`
            continuation steps (50 m / 100 rad) from the start, or with prescribed rotation
            components of norm above pi [rad].
        ActuatorLimitError: the solution needs an actuator outside its limits (on a serial
            arm: every solution found, after whole turns).
    """
    task = default_task(clm) if task is None else tuple(task)
    idx = task_indices(task, len(clm.actuated_joints))
    goal = np.asarray(target, dtype=float).reshape(-1)
    if goal.shape != (len(idx),) or not np.isfinite(goal).all():  # no overflow in a dot product
        raise InvalidValueError("target", goal.tolist(), f"{len(idx)} finite values for {task}")
    q = clm.q_home.copy() if q_guess is None else checked_configuration(clm, q_guess).copy()
    ws = workspace(clm)
    pin.framesForwardKinematics(ws.model, ws.data, q)
    start = pose_components(ws.measured)[idx]
    n_steps = _continuation_steps(task, idx, goal, start)
    if not ws.closures:  # a serial arm: every configuration is assembled, restarts are cheap
        return _serial_inverse_kinematics(
            clm, ws, q, task, idx, goal, start, n_steps, tol, max_iter
        )
    q, err, iterations, stopped = _task_continuation(
        clm, ws, q, idx, goal, start, n_steps, tol, max_iter
    )
    if stopped:
        raise UnreachablePoseError(
            "inverse kinematics",
            err,
            iterations,
            tol,
            hint=f"target {dict(zip(task, goal.tolist(), strict=True))} looks unreachable "
            f"(stopped at step {stopped}/{n_steps})",
        )
    return _ik_result(clm, ws, q, task, goal, err, iterations)


def _serial_inverse_kinematics(
    clm: ClosedLoopModel, ws: Workspace, q, task, idx, goal, start, n_steps, tol, max_iter
) -> InverseKinematics:
    """Inverse kinematics of a serial arm: the continuation from a regular start, then, where it
    fails or ends outside the limits, :func:`_serial_restarts`. A singular start (a rank
    decision as in :func:`factorize`: a UR arm's home) has no continuation: whether Newton
    leaves it depends on rounding."""
    jac = _task_linearize(ws, clm.measured_frame_id, idx, goal, q).jac
    sv = np.linalg.svd(jac, compute_uv=False)
    iterations, outside = 0, None
    if numeric_rank(sv, NEWTON_POLICY.rank_rtol) == sv.size:
        q_end, err, iterations, stopped = _task_continuation(
            clm, ws, q, idx, goal, start, n_steps, tol, max_iter
        )
        if not stopped:
            reached = _wrapped_into_limits(clm, ws, q_end, idx, goal, tol)
            if reached is not None:
                return _ik_result(clm, ws, reached[0], task, goal, reached[1], iterations)
            outside = q_end  # reached, but outside the limits
        why = (
            f"the continuation from the start stopped at step {stopped}/{n_steps}"
            if stopped
            else "the continuation from the start ended outside the limits"
        )
    else:
        why = "the start is singular: no continuation from it"
    q, err, iterations = _serial_restarts(
        clm, ws, q, idx, goal, tol, iterations, task, why, outside
    )
    return _ik_result(clm, ws, q, task, goal, err, iterations)


def _ik_result(clm: ClosedLoopModel, ws: Workspace, q, task, goal, err, iterations):
    """The result at q (ws.data's frames at q); raises ActuatorLimitError outside the limits."""
    actuators = checked_actuators(clm, ws, q[ws.act])
    oMp = ws.measured.copy()
    return InverseKinematics(actuators, q, oMp, tuple(task), goal, float(err), iterations)


def _task_continuation(
    clm: ClosedLoopModel, ws: Workspace, q, idx, goal, start, n_steps, tol, max_iter
) -> _TaskPath:
    """Newton along the straight task path from ``start`` to ``goal`` in ``n_steps`` steps.

    Returns:
        (q, err, iterations, stopped): the last configuration, its residual, the iterations
        spent, and the step that did not converge (0: all did, err <= tol).
    """
    iterations = 0
    err = np.inf
    for k in range(1, n_steps + 1):
        final = k == n_steps
        goal_k = goal if final else start + (goal - start) * (k / n_steps)
        q, err, it = _newton_task(clm, ws, q, idx, goal_k, tol if final else 1e-9, max_iter)
        iterations += it
        if not np.isfinite(err) or (err > (tol if final else 1e-9)):
            return _TaskPath(q, err, iterations, k)
    return _TaskPath(q, err, iterations, 0)


#: Restarts of inverse kinematics on a serial arm (no closures) where the continuation from the
#: start is not taken (a singular start) or fails or ends outside the limits: Levenberg-Marquardt
#: straight to the target from seeded configurations (:func:`_seed_ranges`). Home is often
#: singular (a UR arm's zeros are its elbow and wrist singularities: whether Newton leaves it
#: depends on rounding), and a straight task path may leave the workspace: one path is a knife
#: edge. Measured on 3000 random reachable UR5 targets from home (FK of uniform in-limit
#: configurations, rng seeds 1-3): the first restart reaches 90%, at most three 97%, all within
#: 21; a failed restart is a stall where the elbow is straight, on the wrong shoulder side.
IK_RESTARTS = 64


#: Iteration limit of one restart: the same sweep's successful restarts took 16 iterations
#: (median), 49 (99th percentile), 344 at most.
_IK_RESTART_ITER = 200


#: Seed of the restarts' configurations: the same sequence on every call and every machine.
_IK_RESTART_SEED = 20260


#: Half-width of the range the seeds take [rad or m]: one turn covers every pose of a revolute
#: joint; 1 m, a prismatic joint's plausible travel.
_SEED_SPAN = {"revolute": math.pi, "prismatic": 1.0}


#: Levenberg-Marquardt damping, relative to the largest diagonal entry of J^T J: the start
#: (Nielsen's 1e-3), the floor (near a solution the steps are Gauss-Newton's to rounding) and the
#: ceiling (a step 1e-12 of the gradient's: a stationary point that is no solution, a singular
#: configuration beyond which the target lies). A Jacobian of zeros takes the scale 1e-12.
_LM_START, _LM_MIN, _LM_MAX = 1e-3, 1e-15, 1e12


_LM_MIN_SCALE = 1e-12


def _levenberg_marquardt_task(
    clm: ClosedLoopModel, ws: Workspace, q, idx, goal, tol, max_iter
) -> _TaskSolve:
    """Levenberg-Marquardt on closure plus task equations from a far start, with Nielsen's
    damping update (scaled by the gain ratio of each step; no step clipping). From random seeds
    it needs fewer iterations than :func:`_newton_task`, which is tuned for short continuation
    steps (3000 UR5 targets: median 16 against 32, 99th percentile 49 against 390), and fewer
    restarts (at most 21 against 30).

    Returns:
        (q, err, iterations) with ws.data's frames at q.
    """
    fid = clm.measured_frame_id
    res, err, jac, _ = _task_linearize(ws, fid, idx, goal, q)
    jtj, grad, cost = jac.T @ jac, jac.T @ res, res.dot(res)
    scale = max(float(jtj.diagonal().max()), _LM_MIN_SCALE)
    lam, nu, it, at_q = _LM_START * scale, 2.0, 0, True
    eye = np.eye(len(q))
    while err > tol and it < max_iter and lam < _LM_MAX * scale:
        it += 1
        step = np.linalg.solve(jtj + lam * eye, grad)
        res_new = _task_residual(ws, idx, goal, q - step)[0]
        predicted = step.dot(lam * step + grad)  # twice the model's decrease, > 0
        gain = (cost - res_new.dot(res_new)) / predicted if predicted > 0 else -1.0
        if gain > 0:  # NaN (a non-finite trial) is no gain
            q = q - step
            res, err, jac, _ = _task_linearize(ws, fid, idx, goal, q)
            jtj, grad, cost = jac.T @ jac, jac.T @ res, res.dot(res)
            lam = max(lam * max(1 / 3, 1 - (2 * gain - 1) ** 3), _LM_MIN * scale)
            nu, at_q = 2.0, True
        else:
            lam, nu, at_q = lam * nu, 2 * nu, False
    if not at_q:  # the last evaluation was a rejected trial
        pin.framesForwardKinematics(ws.model, ws.data, q)
    return _TaskSolve(q, err, it)


def _seed_ranges(clm: ClosedLoopModel) -> tuple[np.ndarray, np.ndarray]:
    """(n_act,) lower and upper bound [m or rad] of the restart seeds: the limits clipped to
    +-:data:`_SEED_SPAN` (no infinite or huge range; a seed outside the limits only starts a
    solve, whose result is checked against them)."""
    span = np.array([_SEED_SPAN[clm.joint_kind(j)] for j in clm.actuated_joints])
    lower, upper = clm.actuator_limits.T
    # about the range's middle (a finite range), else about 0: a range lying wholly beyond
    # +-span (a prismatic joint at 1.2 .. 1.8 m) must not collapse to one seed outside it
    finite = np.isfinite(lower) & np.isfinite(upper)
    middle = np.zeros_like(lower)
    middle[finite] = 0.5 * (lower[finite] + upper[finite])
    return np.maximum(lower, middle - span), np.minimum(upper, middle + span)


def _wrapped_into_limits(clm: ClosedLoopModel, ws: Workspace, q, idx, goal, tol):
    """q with each revolute actuator outside its limits moved by whole turns into them (the same
    pose), its residual checked again; None when a limit cannot be met that way.

    Returns:
        (q, err) with ws.data's frames at q, or None.
    """
    a = q[ws.act]
    lower, upper = clm.actuator_limits.T
    outside = (a < lower) | (a > upper)
    if not outside.any():
        return q, _task_residual(ws, idx, goal, q)[1]
    turns = 2 * math.pi
    q = q.copy()
    for k in np.flatnonzero(outside).tolist():
        if clm.joint_kind(clm.actuated_joints[k]) != "revolute":
            return None
        value = a[k] + turns * math.ceil((lower[k] - a[k]) / turns)  # the lowest turn above lower
        if value > upper[k]:
            return None
        q[ws.act[k]] = value
    err = _task_residual(ws, idx, goal, q)[1]
    if err > tol:  # the turns' rounding (~1e-15): polish where the tolerance is tighter
        q, err, _ = _newton_task(clm, ws, q, idx, goal, tol, 5)
        if err > tol or not ((q[ws.act] >= lower) & (q[ws.act] <= upper)).all():
            return None
    return q, err


def _serial_restarts(
    clm: ClosedLoopModel,
    ws: Workspace,
    q_start,
    idx,
    goal,
    tol,
    iterations,
    task,
    why: str,
    outside,
) -> _TaskSolve:
    """Inverse kinematics of a serial arm from :data:`IK_RESTARTS` seeded configurations
    (:func:`_seed_ranges`; the other coordinates at their start values), the first solution
    within the limits kept. ``why``: what happened before (for the message); ``outside``: a solution
    outside the limits already found, or None.

    Returns:
        (q, err, iterations) with ws.data's frames at q.

    Raises:
        ActuatorLimitError: every solution found needs an actuator outside its limits (a
            revolute one even after whole turns).
        UnreachablePoseError: no seed reached the target (the smallest residual given).
    """
    lower, upper = _seed_ranges(clm)
    rng = np.random.default_rng(_IK_RESTART_SEED)
    best = np.inf
    for _ in range(IK_RESTARTS):
        q = q_start.copy()
        q[ws.act] = rng.uniform(lower, upper)
        q, err, it = _levenberg_marquardt_task(clm, ws, q, idx, goal, tol, _IK_RESTART_ITER)
        iterations += it
        if err <= tol:
            reached = _wrapped_into_limits(clm, ws, q, idx, goal, tol)
            if reached is not None:
                return _TaskSolve(reached[0], reached[1], iterations)
            outside = q
        elif np.isfinite(err):
            best = min(best, err)
    if outside is not None:
        clm.check_actuators(outside[ws.act])  # raises: the first actuator outside its limits
    raise UnreachablePoseError(
        "inverse kinematics",
        best,
        iterations,
        tol,
        hint=f"target {dict(zip(task, goal.tolist(), strict=True))} looks unreachable ({why}; "
        f"{IK_RESTARTS} restarts from seeded configurations did not converge "
        "either; the residual is the smallest they reached)",
    )


def _newton_task(clm: ClosedLoopModel, ws: Workspace, q, idx, goal, tol, max_iter) -> _TaskSolve:
    """Levenberg-Marquardt on closure plus task equations, all coordinates (a square system, or
    a tall one for an overconstrained closure system).

    Undamped steps take the Newton matrix of :func:`_task_linearize` (the minimum-norm
    least-squares step when the system is tall or singular) and, as in :func:`newton_closure`,
    reuse it while the residual contracts fast (:func:`keep_factors`; chord steps: a
    forward-kinematics pass instead of a Jacobian); a failed chord step is retried with the
    Jacobian at q before any damping. Leaves ws.data's frames at the returned q.
    """
    fid = clm.measured_frame_id
    res, err, jac, inverse = _task_linearize(ws, fid, idx, goal, q)
    lam, it, fresh, at_q = 0.0, 0, True, True  # fresh: jac and inverse are at q
    while err > tol and it < max_iter:
        it += 1
        if lam > 0.0:
            step = np.linalg.solve(jac.T @ jac + lam * np.eye(jac.shape[1]), jac.T @ res)
        else:
            step = inverse.dot(res)
        norm = inf_norm(step)
        if norm > NEWTON_POLICY.max_step:
            step *= NEWTON_POLICY.max_step / norm
        q_new = q - step  # the Newton step of a residual res is -J^-1 res
        res_new, err_new = _task_residual(ws, idx, goal, q_new)
        at_q = False
        if err_new < err:
            fast = keep_factors(err_new, err, tol)
            q, res, err, at_q = q_new, res_new, err_new, True
            lam = 0.0 if lam < 1e-8 else lam / 10
            fresh = False
            if err > tol and (lam > 0.0 or not fast):
                res, err, jac, inverse = _task_linearize(ws, fid, idx, goal, q)
                fresh = True
        elif not fresh:  # a chord step failed: first a Newton step with the Jacobian at q
            res, err, jac, inverse = _task_linearize(ws, fid, idx, goal, q)
            fresh = at_q = True
        else:
            lam = max(1e-6, 10 * lam)
            if lam > 1e6:
                break
    if not at_q:  # the last evaluation was a rejected trial
        pin.framesForwardKinematics(ws.model, ws.data, q)
    return _TaskSolve(q, err, it)
