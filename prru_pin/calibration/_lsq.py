"""The one least-squares layer of the calibration: the CMC fit and the conventional fit run here.

:func:`least_squares` runs ``scipy.optimize.least_squares`` with a registered solver
(:data:`SOLVERS`: ``"lm"``, MINPACK's Levenberg-Marquardt, and ``"trf"``, SciPy's trust-region
reflective), a robust loss (:data:`LOSSES`) and the stopping tolerances of the model being
fitted, read from one table (:data:`TOLERANCES`), and returns a :class:`Solution`. A fit at the
noise level may also end statistically (:class:`StatisticalStop`).

Why each model keeps its own row of :data:`TOLERANCES`: the CMC fit (``"cmc"``) is weighted by
the noise and ends where the cost stops improving significantly, so its tolerances (1e-10) only
end noise-free fits, and its unknowns are scaled by their typical magnitude (1 mm, 1 mrad: the
default scale, the Jacobian's column norms, makes MINPACK's first trust region ~1e-5 and LM
crawls). The conventional fit (``"conventional"``) meets the ideal-joint model's structural floor,
not the noise; it runs to the evaluation limit or the stagnation of rounding (1e-15) with the
Jacobian's column scaling (``x_scale="jac"``). One table keeps the demo's and the benchmark's
figures of both models as they were.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np
import scipy.optimize

from ..exceptions import InvalidValueError


@dataclass(frozen=True)
class Tolerances:
    """Stopping tolerances and scaling of the unknowns of one model's fit.

    Attributes:
        xtol, ftol, gtol: ``scipy.optimize.least_squares``'s relative tolerances of the step,
            the cost and the gradient (unitless).
        x_scale: the typical magnitude of an unknown [m or rad] (every unknown the same), or
            ``"jac"``: the inverse column norms of the Jacobian, updated along the fit.
    """

    xtol: float
    ftol: float
    gtol: float
    x_scale: float | str

    def options(self, n: int) -> dict[str, Any]:
        """The keyword arguments of ``scipy.optimize.least_squares`` for ``n`` unknowns."""
        scale = self.x_scale if isinstance(self.x_scale, str) else np.full(n, self.x_scale)
        return {"xtol": self.xtol, "ftol": self.ftol, "gtol": self.gtol, "x_scale": scale}


#: The tolerances of each model's fit (see the module doc for why they differ).
TOLERANCES: Mapping[str, Tolerances] = MappingProxyType(
    {
        "cmc": Tolerances(xtol=1e-10, ftol=1e-10, gtol=1e-10, x_scale=1e-3),
        "conventional": Tolerances(xtol=1e-15, ftol=1e-15, gtol=1e-15, x_scale="jac"),
    }
)

#: Solver options per registered solver name (``scipy.optimize.least_squares`` methods).
SOLVERS: dict[str, dict[str, object]] = {
    "lm": {"method": "lm"},
    "trf": {"method": "trf", "tr_solver": "exact"},
}
#: Robust losses (``scipy.optimize.least_squares``), as ``rho(z)`` of a squared residual ``z``.
LOSSES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "linear": lambda z: z,
    "soft_l1": lambda z: 2 * (np.sqrt(1 + z) - 1),
    "huber": lambda z: np.where(z <= 1, z, 2 * np.sqrt(z) - 1),
    "cauchy": np.log1p,
}


def choose_solver(solver: str | None, loss: str) -> str:
    """The solver name of a fit: ``solver``, or by default ``"lm"`` (``"trf"`` with a robust loss).

    Raises:
        InvalidValueError: an unknown loss or solver, or LM with a robust loss.
    """
    if loss not in LOSSES:
        raise InvalidValueError("loss", loss, ", ".join(LOSSES))
    chosen = ("lm" if loss == "linear" else "trf") if solver is None else solver
    if chosen not in SOLVERS:
        raise InvalidValueError("solver", chosen, ", ".join(SOLVERS))
    if chosen == "lm" and loss != "linear":
        raise InvalidValueError(
            "solver", chosen, f"trf with the robust loss {loss!r} (MINPACK's LM has no loss)"
        )
    return chosen


#: Stop when the best cost (0.5 chi-square) improved by less than this over the last evaluations:
#: a chi-square change below 1 is no significant improvement (1 sigma along one direction).
#: MINPACK's relative tests alone let LM creep along the weakly identified, curved valleys of
#: position-only data while held-out errors grow (README, "Calibration").
COST_TOL = 0.5
COST_WINDOW = 4
#: Relative difference of two costs that is rounding: 600 residuals summed in float64.
_COST_ROUNDING = 1e-10


class _StatisticalStopError(Exception):
    """Raised by :class:`StatisticalStop` to end the fit."""


class StatisticalStop:
    """Residual wrapper that remembers the best point and ends a statistically finished fit.

    Args:
        fun: the residual ``fun(x, *args)``, weighted by the noise (unitless).
        x_start: (n,) the start point.
        floor: the cost (0.5 chi-square) above which the fit is at the noise level; below it the
            solver's own tests end the fit.
        rho: the loss, ``rho(z)`` of the squared residuals.
        scale: the loss's scale (weighted-residual units).
    """

    def __init__(
        self,
        fun: Callable[..., np.ndarray],
        x_start: np.ndarray,
        floor: float,
        rho: Callable[[np.ndarray], np.ndarray],
        scale: float = 1.0,
    ):
        self.fun = fun
        self.rho = rho  # the loss: the cost is 0.5 s^2 sum(rho(r^2 / s^2)), as the solver's
        self.scale = scale
        self.floor = floor  # below it the fit is not at the noise level yet: let the solver finish
        self.calls = 0
        self.best_x = x_start.copy()
        self.best_cost = np.inf
        self.history: list[float] = []

    def __call__(self, x: np.ndarray, *args: object) -> np.ndarray:
        r = self.fun(x, *args)
        self.calls += 1
        s2 = self.scale**2
        cost = 0.5 * s2 * float(np.sum(self.rho(r * r / s2)))
        # costs equal to rounding are ties and the later point wins: otherwise which of two
        # equally good points is returned depends on the rounding of the data (e.g. its frame)
        if cost <= self.best_cost * (1 + _COST_ROUNDING):
            self.best_x = x.copy()
            self.best_cost = min(cost, self.best_cost)
        self.history.append(self.best_cost)
        h = self.history
        stalled = len(h) > COST_WINDOW + 1 and h[-COST_WINDOW - 1] - h[-1] < COST_TOL
        if stalled and self.best_cost > self.floor:
            raise _StatisticalStopError
        return r


class Solution(NamedTuple):
    """How a least-squares fit ended.

    Attributes:
        x: (n,) the solution, in the unknowns' units.
        converged: the solver's tests (or the statistical stop) were met.
        message: why it stopped.
        njev: Jacobian evaluations.
        nfev: residual evaluations.
    """

    x: np.ndarray
    converged: bool
    message: str
    njev: int
    nfev: int


def least_squares(
    fun: Callable[..., np.ndarray],
    x_start: np.ndarray,
    jac: Callable[..., np.ndarray],
    *,
    tol: Tolerances,
    solver: str,
    max_nfev: int,
    loss: str = "linear",
    loss_scale: float = 1.0,
    args: Sequence[object] = (),
    stop_floor: float | None = None,
    jacobian_count: Callable[[], int] | None = None,
) -> Solution:
    """Minimise ``0.5 sum(rho(r^2))`` of ``r = fun(x, *args)`` with a registered solver.

    Args:
        fun: (n,) -> (rows,) the residual.
        x_start: (n,) the start point.
        jac: (n,) -> (rows, n) its Jacobian.
        tol: the model's tolerances (:data:`TOLERANCES`).
        solver: a name of :data:`SOLVERS`.
        max_nfev: limit of residual evaluations.
        loss, loss_scale: a name of :data:`LOSSES` and its scale (residual units).
        args: extra arguments of ``fun`` and ``jac``.
        stop_floor: with a value, the fit also ends statistically (:class:`StatisticalStop`,
            this its ``floor``).
        jacobian_count: the Jacobian evaluations so far (a caching problem's count, which a
            repeated request at one point does not raise); the statistical stop reports the
            increase. Needed with ``stop_floor``.

    Returns:
        The solution and how the fit ended.
    """
    options: dict[str, Any] = {**SOLVERS[solver], **tol.options(x_start.size)}
    if loss != "linear":
        options["loss"] = loss
        options["f_scale"] = loss_scale
    if stop_floor is None:
        sol = scipy.optimize.least_squares(
            fun, x_start, jac=jac, args=tuple(args), max_nfev=max_nfev, **options
        )
        return Solution(
            sol.x, int(sol.status) > 0, str(sol.message), int(sol.njev or 0), int(sol.nfev)
        )
    if jacobian_count is None:
        raise InvalidValueError("jacobian_count", None, "a counter with stop_floor")
    tracker = StatisticalStop(fun, x_start, floor=stop_floor, rho=LOSSES[loss], scale=loss_scale)
    jac_before = jacobian_count()
    try:
        sol = scipy.optimize.least_squares(
            tracker, x_start, jac=jac, args=tuple(args), max_nfev=max_nfev, **options
        )
    except _StatisticalStopError:
        message = (
            f"the cost improved by less than {COST_TOL} over {COST_WINDOW} evaluations "
            "(statistically insignificant)"
        )
        return Solution(tracker.best_x, True, message, jacobian_count() - jac_before, tracker.calls)
    return Solution(sol.x, int(sol.status) > 0, str(sol.message), int(sol.njev or 0), int(sol.nfev))


__all__ = [
    "COST_TOL",
    "COST_WINDOW",
    "LOSSES",
    "SOLVERS",
    "TOLERANCES",
    "Solution",
    "StatisticalStop",
    "Tolerances",
    "choose_solver",
    "least_squares",
]
