"""How the CMC objective is solved: directly, or by IRLS for a blockwise robust fit.

A fit of one block of rows, or with the linear loss, is one call of the shared least-squares
layer (:func:`prru_pin.calibration._lsq.least_squares`, the ``"cmc"`` tolerances, the
statistical stop). A robust loss over more than one block of rows cannot be given to the solver
(it sees ``n + 1`` reduced rows, not the residuals): it is fitted by iteratively reweighted least
squares, the weights ``rho'`` fixed per round (:func:`solve`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ._blockwise import Objective
from ._lsq import TOLERANCES, Solution, least_squares

#: Derivatives ``rho'(z)`` of the robust :data:`LOSSES`: the IRLS weights of a blockwise fit.
LOSS_SLOPES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "soft_l1": lambda z: 1 / np.sqrt(1 + z),
    "huber": lambda z: np.where(z <= 1, 1.0, 1 / np.sqrt(np.maximum(z, 1.0))),
    "cauchy": lambda z: 1 / (1 + z),
}


def solve(
    objective: Objective,
    x_start: np.ndarray,
    *,
    solver: str,
    loss: str,
    max_nfev: int,
    floor: float,
    loss_scale: float = 1.0,
) -> Solution:
    """Run a registered solver with the statistical stop.

    Args:
        objective: the residual the solver sees.
        x_start: (n,) the start point [m, rad].
        solver: a name of :data:`prru_pin.calibration._lsq.SOLVERS`.
        loss: a name of :data:`prru_pin.calibration._lsq.LOSSES`.
        max_nfev: limit of residual evaluations (per IRLS round).
        floor: the cost (0.5 chi-square) above which the statistical stop applies.
        loss_scale: the robust loss's scale in units of the weighted residuals.
    """
    if loss != "linear" and objective.problem.blockwise:
        return _solve_irls(
            objective,
            x_start,
            solver=solver,
            loss=loss,
            max_nfev=max_nfev,
            floor=floor,
            loss_scale=loss_scale,
        )
    return _solve_direct(objective, x_start, solver, loss, max_nfev, floor, loss_scale)


def _solve_direct(
    objective: Objective,
    x_start: np.ndarray,
    solver: str,
    loss: str,
    max_nfev: int,
    floor: float,
    loss_scale: float,
) -> Solution:
    """One call of the least-squares layer on the rows the solver is given."""
    problem = objective.problem
    return least_squares(
        objective.solver_residual,
        x_start,
        objective.solver_jacobian,
        tol=TOLERANCES["cmc"],
        solver=solver,
        max_nfev=max_nfev,
        loss=loss,
        loss_scale=loss_scale,
        stop_floor=floor,
        jacobian_count=lambda: problem.n_jacobians,
    )


#: Rounds of a blockwise robust fit (IRLS), and the largest change of a row's weight that ends
#: them (measured on 300 poses: the fit within 1e-3 of its std of SciPy's robust trust-region
#: fit, in 11-12 rounds; tests/test_identify.py).
_IRLS_ROUNDS = 20
_IRLS_TOL = 1e-4


def _solve_irls(
    objective: Objective,
    x_start: np.ndarray,
    *,
    solver: str,
    loss: str,
    max_nfev: int,
    floor: float,
    loss_scale: float,
) -> Solution:
    """A robust fit of more than one block of rows: iteratively reweighted least squares.

    The rows' weights ``rho'(r^2 / s^2)`` are fixed at the current point and the weighted
    least-squares problem is solved (blockwise: :class:`Objective`), until no weight changes
    by more than :data:`_IRLS_TOL` (at most :data:`_IRLS_ROUNDS` rounds). Its fixed point is
    the robust loss's minimum: the gradients ``sum rho' r dr/dx`` are the same.
    """
    slope = LOSS_SLOPES[loss]
    x, njev, nfev = x_start, 0, 0
    r = objective.residual(x) / loss_scale
    weights = slope(r * r)
    for count in range(1, _IRLS_ROUNDS + 1):
        inner = objective.weighted(np.sqrt(weights))
        sol = _solve_direct(inner, x, solver, "linear", max_nfev, floor, 1.0)
        x, njev, nfev = sol.x, njev + sol.njev, nfev + sol.nfev
        r = objective.residual(x) / loss_scale
        new = slope(r * r)
        change = float(np.max(np.abs(new - weights), initial=0.0))
        weights = new
        if change <= _IRLS_TOL:
            message = f"IRLS: the weights settled after {count} rounds ({sol.message})"
            return Solution(x, sol.converged, message, njev, nfev)
    message = (
        f"IRLS: the weights still changed by {change:.2g} after {_IRLS_ROUNDS} rounds "
        f"({sol.message})"
    )
    return Solution(x, False, message, njev, nfev)


__all__ = ["LOSS_SLOPES", "solve"]
