"""The closure solvers' Newton policy: one frozen set of tolerances and limits that the Python
Newton (:mod:`prru_pin.kinematics._closure`) and the compiled one (:mod:`._kernel`) both read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..exceptions import InvalidValueError


@dataclass(frozen=True, slots=True)
class NewtonPolicy:
    """Tolerances and limits of the loop-closure Newton solves (SI units: m, rad).

    Attributes:
        tol: closure residual required at return of every solve [m and rad, inf-norm].
        max_iter: Newton iterations of one forward-kinematics solve (the direct solve, each
            continuation step, each batch row).
        closure_max_iter: Newton iterations of a closure at fixed actuators
            (:func:`~prru_pin.kinematics.solve_closure`'s default, the assembly of a home).
        max_step: largest joint change per Newton step [rad or m, inf-norm]: keeps Newton on
            its assembly mode (inverse kinematics clips its steps to it too).
        max_predictor_step: longest first-order predictor step [rad or m, 2-norm]: the tangent
            of the closure followed further than this from an assembled start is no better a
            start than the start itself. From home to the corners of the 3-PRRU's +-0.1 m box
            the tangent step is up to ~0.4 rad.
        chord_reach: predictor step [rad or m, 2-norm] beyond which its point is linearised
            rather than evaluated: the start's factors contract a chord step there by about
            the step length (measured on the 3-PRRU: 1 mm warm starts take 2.3 mrad steps that
            contract 3e-3), too slowly beyond 0.01 (Python solver only: the compiled one
            takes fresh factors at every point).
        chord_steps: chord steps that the factors may still need: after a step that took the
            residual from e0 to e1, they are kept if steps contracting as much (e1 / e0 each)
            reach the tolerance in at most this many more, else the next trial point is
            linearised. A linearisation costs about four forward-kinematics passes (~20 us
            against ~5 us); along 1 mm warm starts 3 re-evaluates them every ~25 solves, at
            3.8 passes per solve (2: 2.9 passes and a Jacobian every third solve; 4: 4.3
            passes, one in 200), and from home it takes 1.4 linearisations and 3.5 passes (2:
            1.9 and 2.5; 5: 1.1 and 4.4): 3 is the cheapest for both (Python solver only).
        max_halvings: halvings of a step that does not lower the residual (the backtracking
            line search) before the solve stops.
        rank_rtol: relative threshold of the rank decisions of the least-squares steps
            (:func:`prru_pin._linalg.numeric_rank`). The dependent rows of an overconstrained
            closure system (a planar mechanism's out-of-plane rows) are zero to rounding,
            ~1e-16 of the largest singular value; a configuration that the solvers can close
            to 1e-12 has a condition number far below 1e9 (~20 on the 3-PRRU, <= 1e3 for
            workspace samples). 1e-9 is six orders of magnitude from both.

    Raises:
        InvalidValueError: a field that is not finite and positive (an integer >= 1 for the
            counts).
    """

    tol: float = 1e-12
    max_iter: int = 30
    closure_max_iter: int = 50
    max_step: float = 0.2
    max_predictor_step: float = 0.5
    chord_reach: float = 0.01
    chord_steps: int = 3
    max_halvings: int = 30
    rank_rtol: float = 1e-9

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type == "int":
                if not (type(value) is int and value >= 1):
                    raise InvalidValueError(f.name, value, "an integer >= 1")
            elif not (type(value) in (float, int) and math.isfinite(value) and value > 0):
                raise InvalidValueError(f.name, value, "a finite number > 0")


#: The policy every closure solve follows.
NEWTON_POLICY = NewtonPolicy()
#: Closure residual required at return of every solve [m and rad, inf-norm]
#: (``NEWTON_POLICY.tol``).
CLOSURE_TOL = NEWTON_POLICY.tol
