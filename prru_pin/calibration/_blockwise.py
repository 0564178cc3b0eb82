"""The blockwise view of a CMC calibration problem: what a least-squares solver is given.

Up to one block of rows (:data:`prru_pin.kinematics.BLOCK_ROWS`) the solver is given the
weighted residual and Jacobian themselves. A larger fit never holds the Jacobian: the solver is
given the same least-squares problem in ``n + 1`` rows built from the triangular factor of
``[J | r]`` (:meth:`prru_pin.calibration.identify.CalibrationProblem.factor`) and one
reflection (:func:`reflect_to_first`); see :class:`Objective`.
"""

from __future__ import annotations

import math

import numpy as np

from ._problem import CalibrationProblem, triangular


class Objective:
    """The residual a solver sees: the data rows, then the prior rows ``x / sigma`` (MAP).

    With more than one block of rows (:attr:`CalibrationProblem.blockwise`) the solver sees
    the same least-squares problem in ``n + 1`` rows: at every point the residual
    ``|r| e_1`` and, where the solver asks for the Jacobian, ``H [R; 0]``, with ``R`` the
    triangular factor of ``[J | r]`` (:meth:`CalibrationProblem.factor`) and ``H`` the
    reflection that takes its last column ``Q^T r`` to ``|r| e_1``. Norms, ``J^T J`` and
    ``J^T r`` are the whole problem's, so a Gauss-Newton, Levenberg-Marquardt or trust-region
    solver takes the same steps (to rounding), in memory of the unknowns, not the rows.
    ``row_weights`` (rows of the data then the prior): fixed factors of the rows (the IRLS of
    a blockwise robust fit).
    """

    def __init__(
        self,
        problem: CalibrationProblem,
        prior_sigma: np.ndarray | None,
        row_weights: np.ndarray | None = None,
    ):
        self.problem = problem
        n = problem.unknowns.n
        self.prior = None
        self.row_weights = row_weights
        if prior_sigma is not None:  # placement unknowns only: the device has no prior
            self.prior = np.zeros((len(prior_sigma), n))
            self.prior[np.arange(len(prior_sigma)), np.arange(len(prior_sigma))] = 1 / prior_sigma

    def weighted(self, row_weights: np.ndarray) -> Objective:
        """The same objective with its rows multiplied by ``row_weights``."""
        out = Objective(self.problem, None, row_weights)
        out.prior = self.prior
        return out

    def residual(self, x: np.ndarray) -> np.ndarray:
        """The data rows, then the prior rows (unitless)."""
        r = self.problem.residual(x)
        return r if self.prior is None else np.concatenate([r, self.prior @ x])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """d :meth:`residual` / d x (rows, n)."""
        J = self.problem.jacobian(x)
        return J if self.prior is None else np.vstack([J, self.prior])

    def gram_factor(self, x: np.ndarray) -> np.ndarray:
        """A matrix with the ``J^T J`` of :meth:`jacobian` (data and prior rows): the Jacobian
        itself for one block of rows, else an (n, n) triangular factor."""
        if not self.problem.blockwise:
            return self.jacobian(x)
        R = self.problem.gram_factor(x)
        return R if self.prior is None else triangular(np.vstack([R, self.prior]))

    def solver_residual(self, x: np.ndarray) -> np.ndarray:
        """The residual the solver is given: the rows, or ``|r| e_1`` (r weighted)."""
        r = self.residual(x)
        if not self.problem.blockwise:
            return r
        if self.row_weights is not None:
            r = r * self.row_weights
        out = np.zeros(self.problem.unknowns.n + 1)
        out[0] = math.sqrt(float(r @ r))
        return out

    def solver_jacobian(self, x: np.ndarray) -> np.ndarray:
        """The Jacobian the solver is given, consistent with :meth:`solver_residual`."""
        if not self.problem.blockwise:
            return self.jacobian(x)
        w = self.row_weights
        n_data = self.problem.n_rows
        R = self.problem.factor(x, None if w is None else w[:n_data])
        if self.prior is not None:
            prior = np.column_stack([self.prior, self.prior @ x])
            if w is not None:
                prior *= w[n_data:, None]
            R = triangular(np.vstack([R, prior]))
        return reflect_to_first(R[:, -1]) @ R[:, :-1]


def reflect_to_first(c: np.ndarray) -> np.ndarray:
    """(k, k) the orthogonal (Householder) matrix ``H`` with ``H c = |c| e_1``."""
    alpha = float(np.linalg.norm(c))
    v = c.astype(float)
    tail = float(v[1:] @ v[1:])
    if tail == 0.0 and v[0] >= 0.0:
        return np.eye(len(c))
    # v_1 = c_1 - |c| without cancellation when c_1 > 0
    v[0] = -tail / (v[0] + alpha) if v[0] > 0 else v[0] - alpha
    return np.eye(len(c)) - 2.0 * np.outer(v, v) / float(v @ v)


__all__ = ["Objective", "reflect_to_first"]
