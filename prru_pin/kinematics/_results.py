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
