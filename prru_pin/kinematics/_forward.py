"""Forward kinematics of one actuator vector: a direct Newton solve, else a continuation in
actuator steps on the start's assembly mode; the assembled home of a model; the measured pose.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..exceptions import AssemblyModeError, ConvergenceError, InvalidValueError
from ..model import ClosedLoopModel
from ._closure import closure_residual, linearize, linearize_closure, newton_closure
from ._policy import CLOSURE_TOL, NEWTON_POLICY
from ._results import ForwardKinematics
from ._state import (
    Linearization,
    Workspace,
    checked_actuators,
    checked_configuration,
    inf_norm,
    share_workspace,
    workspace,
)

#: Most continuation steps a forward-kinematics solve takes (100 m or rad at the default 1 cm).
FK_MAX_STEPS = 10_000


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

    One Newton solve from ``q_guess`` (or from home when None); if that fails or lands on
    another assembly mode than its start's, a continuation from the same start in actuator
    steps of at most ``max_step``. Each solve starts with a first-order predictor along the
    closure.

    Assembly mode: the sign of det(J_p), the passive closure Jacobian, at the start and at the
    solution. An overconstrained (redundant) closure system is solved in least squares (its
    equations are consistent at an assembled configuration: the solution closes every loop),
    and its J_p is not square: the start's sign is that of ``det(W^T J_p V)``, with W and V
    orthonormal bases of the range and row space of J_p at the model's home (+1 there), and
    each Newton solve (each continuation step) carries it to its end with the bases of its own
    start (:func:`relative_sign`), since the range of J_p turns with the pose on a non-planar
    mechanism (a Delta's turns past 90 degrees from home's with +-2.4 rad actuators, where the
    home bases see a false singularity). It changes exactly where J_p loses rank, as det(J_p)
    does for a square system.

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
    target = checked_actuators(clm, ws, actuators)
    if q_guess is None:  # the compiled solver linearises home itself (cheaper than a lookup)
        start = clm.q_home
        lin = None if ws.kernel is not None else home_linearization(ws, start)
    else:
        start, lin = checked_configuration(clm, q_guess), None
    # a direct Newton first (from home too: about 4 steps where the continuation takes 30); the
    # continuation only when it fails or leaves the start's assembly mode
    q_sol, err, iterations, sign0, sign = newton_closure(
        ws, start, target, tol, NEWTON_POLICY.max_iter, lin
    )
    # a branch change without an actuator move: the continuation's one step would be this solve
    if err <= tol and (sign0 == sign or np.array_equal(target, start[ws.act])):
        return _finish(ws, q_sol, err, iterations, sign0, sign, check_assembly_mode)
    try:
        return continuation(ws, start, target, tol, max_step, iterations, check_assembly_mode)
    except ConvergenceError as exc:
        # the model loaded with a warning (singular or inconsistent closures): name that cause
        exc.args = (str(exc) + clm.caution_hint(),)
        raise


def home_linearization(ws: Workspace, home: np.ndarray) -> Linearization | None:
    """The linearisation at a home (kept in ws.home: every solve from home starts there), or
    None for a robot without closures."""
    if not ws.closures:
        return None
    if ws.home is None or ws.home.key != home.tobytes():
        ws.home = linearize(ws, home)
    return ws.home


def continuation(ws: Workspace, start, target, tol, max_step, iterations, check):
    """Forward kinematics by continuation from ``start`` in actuator steps of ``max_step``."""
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
        # the last step at the target itself (a_start + (target - a_start) is not, to rounding)
        a_k = target if k == n_steps else a_start + (target - a_start) * (k / n_steps)
        q, err, it, s0, s = newton_closure(ws, q, a_k, tol, NEWTON_POLICY.max_iter)
        if k == 1:
            sign0 = sign = s0
        # each step's branch change, decided between its own two ends (s0 s: the same for a
        # square system, where signs are absolute; an overconstrained system's are relative)
        sign = s if s0 == 0.0 else sign * s * s0
        iterations += it
        if err > tol:
            raise ConvergenceError(
                "forward kinematics (loop closure)",
                err,
                iterations,
                tol,
                hint=f"continuation stopped at step {k}/{n_steps}, actuators {a_k.tolist()}",
            )
    return _finish(ws, q, err, iterations, sign0, sign, check)


def _finish(ws: Workspace, q, err, iterations, sign0, sign, check) -> ForwardKinematics:
    if check and sign0 != sign:
        raise AssemblyModeError(sign0, sign)
    # SE3.copy(): a quarter of the cost of pin.SE3(ws.measured)
    return ForwardKinematics(q, ws.measured.copy(), err, iterations)


def assemble_home(clm: ClosedLoopModel, q_guess: ArrayLike | None = None) -> ClosedLoopModel:
    """The model with its home configuration closed on its own placements.

    Args:
        clm: a model whose ``q_home`` (or ``q_guess``) is near an assembled configuration.
        q_guess: (nq,) [m or rad] where to start instead of ``clm.q_home``; its actuated
            coordinates are held.

    Returns:
        ``clm`` itself when its home is assembled to :data:`CLOSURE_TOL` (and no guess is given),
        else a new model whose ``q_home`` is; it shares ``clm``'s :class:`Workspace` (the same
        Pinocchio model: the workspace's caches are keyed by configuration, and the reference
        basis of an overconstrained system's assembly mode stays the first model's).

    Raises:
        ConvergenceError: the loops cannot be closed from there.
    """
    start = clm.q_home if q_guess is None else checked_configuration(clm, q_guess)
    if not clm.closures:
        return clm if q_guess is None else replace(clm, q_home=start)
    if q_guess is None and inf_norm(closure_residual(clm, start)) <= CLOSURE_TOL:
        return clm
    ws = workspace(clm)
    q, err, it, _, _ = newton_closure(
        ws, start, start[ws.act], CLOSURE_TOL, NEWTON_POLICY.closure_max_iter
    )
    if err > CLOSURE_TOL:
        hint = _assembly_hint(clm, q) + clm.caution_hint()
        raise ConvergenceError("loop closure", err, it, CLOSURE_TOL, hint=hint)
    assembled = replace(clm, q_home=q)
    # the same Pinocchio model and declarations: the workspace (data, last linearisation) fits
    # both, and a perturbed model (ErrorModel.apply, every LM step) then builds one, not two
    share_workspace(assembled, clm)
    return assembled


#: Least-squares stationarity of a closure system that does not close: the gradient J_p^T r
#: below this fraction of |J_p| |r| (rounding leaves 1e-12; a descent direction left, O(1)).
_STATIONARY_RTOL = 1e-6


#: Inconsistency [m or rad] that rounded numbers explain (6 significant digits of a 1 m robot
#: leave ~1e-6); more is a contradiction between the closures themselves.
_ROUNDING_INCONSISTENCY = 1e-4


def _assembly_hint(clm: ClosedLoopModel, q: np.ndarray) -> str:
    """Why a home does not assemble: inconsistent overconstrained loops (a least-squares
    stationary point left with a residual), or loops the start is too far from."""
    res, jac = linearize_closure(clm, q)
    jac_p = jac[:, clm.passive_idx]
    gradient = float(np.linalg.norm(jac_p.T @ res))
    scale = float(np.linalg.norm(jac_p, 2) * np.linalg.norm(res))
    if clm.n_constraints > len(clm.passive_idx) and gradient <= _STATIONARY_RTOL * scale:
        left = inf_norm(res)
        why = (
            "the file's geometry does not close them exactly (numbers rounded by an exporter?): "
            "correct it, or declare closures with fewer equations (3d or revolute, not 6d)"
            if left <= _ROUNDING_INCONSISTENCY
            else "the closures contradict each other: check their frames"
        )
        return (
            f"the overconstrained loops are inconsistent: their least-squares residual stops at "
            f"{left:.1e} (a stationary point); {why}"
        )
    _, worst = max(
        zip(clm.constraint_rows, clm.closures, strict=True), key=lambda rc: inf_norm(res[rc[0]])
    )
    return (
        f"the loops do not close near the file's home (worst: {worst.name}, {worst.frame_a} and "
        f"{worst.frame_b}): check the closure's frames and the joint origins"
    )


def measured_pose(clm: ClosedLoopModel, q: ArrayLike) -> pin.SE3:
    """Pose ``oMplatform`` of the measured frame in ``base`` at a configuration (no closure solve).

    Args:
        clm: the model.
        q: (nq,) [m or rad].
    """
    q = checked_configuration(clm, q)
    ws = workspace(clm)
    pin.framesForwardKinematics(ws.model, ws.data, q)
    return ws.measured.copy()
