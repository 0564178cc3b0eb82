"""What the kinematics solvers return: typed results, public and internal.

Arrays are in SI units (m for prismatic joints, rad for revolute ones), configurations in
Pinocchio's order (see :mod:`prru_pin.kinematics`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin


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


class ClosureFrames(NamedTuple):
    """One closure's frames at a configuration (a :class:`ClosureState`'s).

    Attributes:
        aMb: placement of frame_b in frame_a (``oMa^-1 oMb``).
        regressor_a, regressor_b: (6, 6 (njoints - 1)) Pinocchio's LOCAL kinematic regressors
            of frame_a and frame_b: d(the frame's local twist, linear first [m, rad]) / d(the
            local twists of the joints' placements ``parent_M_joint`` [m, rad]), 6 columns per
            joint in joint order.
    """

    aMb: pin.SE3
    regressor_a: np.ndarray
    regressor_b: np.ndarray


class ClosureState(NamedTuple):
    """The closure system at a configuration, as a value (:func:`closure_state`).

    Attributes:
        residual: (n_constraints,) [m, rad] the stacked closure residual, rows
            ``clm.constraint_rows`` (as :func:`closure_residual`).
        jacobian: (n_constraints, nv) its exact Jacobian, d(residual) / dv (as
            :func:`closure_jacobian`).
        frames: per closure, in ``clm.closures`` order, its :class:`ClosureFrames`.
    """

    residual: np.ndarray
    jacobian: np.ndarray
    frames: tuple[ClosureFrames, ...]


class KinematicState(NamedTuple):
    """The model's kinematic state at a configuration, as a value (:func:`kinematic_state`):
    what the error model reads of it. Later kinematics calls on the model do not change it.

    Attributes:
        closure: the closure system there (no rows and no frames for a robot without closures).
        oMmeasured: placement of the measured frame in ``base``.
        measured_regressor: (6, 6 (njoints - 1)) the measured frame's LOCAL kinematic regressor
            (as :attr:`ClosureFrames.regressor_a`).
        measured_passive_jacobian: (6, n_pas) the passive columns (``clm.passive_idx``) of the
            measured frame's LOCAL Jacobian [m/s and rad/s per m/s or rad/s of each coordinate]:
            how it moves with the coordinates that the closures move ((6, 0) for a robot
            without passive joints).
    """

    closure: ClosureState
    oMmeasured: pin.SE3
    measured_regressor: np.ndarray
    measured_passive_jacobian: np.ndarray


class ClosureSolve(NamedTuple):
    """One Newton solve of the loop closure (the Python solver's and the compiled one's).

    Attributes:
        q: (nq,) [m or rad] the last configuration (assembled when ``err <= tol``).
        err: inf-norm of the closure residual there [m and rad].
        iterations: Newton iterations spent (both solvers', when the Python one took over).
        sign_guess: assembly-mode sign at the guess (0: singular there).
        sign: assembly-mode sign of the last factors; a branch change is ``sign != sign_guess``.
    """

    q: np.ndarray
    err: float
    iterations: int
    sign_guess: float
    sign: float


#: ``new_result(ClosureSolve, (q, err, iterations, sign_guess, sign))``: a named tuple made from a
#: tuple at a third of its constructor's cost (~0.3 us against ~1 us, on a warm forward
#: kinematics of ~20 us that returns one per closure solve).
new_result = tuple.__new__
