"""The summary of a least-squares fit, shared by every identification (CMC and conventional)."""

from __future__ import annotations

from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class FitSummary:
    """How a least-squares identification went; the same fields for every model.

    Attributes:
        iterations: Jacobian evaluations of the solver.
        nfev: residual evaluations of the solver.
        cost_initial: ``0.5 * sum(residual**2)`` at the start (weighted residuals, unitless for
            CMC; metres squared for the conventional model's unweighted residual).
        cost_final: the same at the solution.
        converged: True when the solver stopped by a convergence test (not by its evaluation
            limit).
        message: why it stopped.
        seconds: wall time of the identification [s].
    """

    iterations: int
    nfev: int
    cost_initial: float
    cost_final: float
    converged: bool
    message: str
    seconds: float

    def to_dict(self) -> dict[str, object]:
        """Plain data (for JSON)."""
        return asdict(self)


__all__ = ["FitSummary"]
