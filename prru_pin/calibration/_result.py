"""The result of a CMC calibration (:class:`CalibrationResult`), returned by
:func:`prru_pin.calibration.identify.calibrate` and exported there."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..model import ClosedLoopModel
from ..results import FitSummary
from ._problem import CalibrationParameters
from .diagnostics import MarkerNoise, NoiseCheck, Outlier
from .prior import Prior, WeakDirection


@dataclass(frozen=True)
class CalibrationResult:
    """Result of a CMC calibration.

    Attributes:
        params: (n,) [m, rad] identified full error parameters (zeros outside the identified set).
        model: the calibrated model (``em.apply(params)``).
        device_M_base: identified placement of ``base`` in the device frame.
        device_M_base_initial: the rigid-registration first guess.
        unknowns: the identified parameter set.
        x: (k,) identified unknowns (placement parameters then the device twist ``xi``).
        std: (k,) their standard deviations from the covariance (noise-weighted), same units.
        covariance: (k, k) covariance of ``x`` at the solution, at the noise the residuals show:
            ``(J^T J / s2 + P^T P)^-1`` with ``J`` the weighted Jacobian, ``P`` the prior rows of
            a MAP fit (none for ML) and ``s2`` the reduced chi-square of the data rows (1 when
            the noise is estimated, or right).
        fit: iterations, evaluations, costs (0.5 chi-square), convergence, wall time.
        condition_number: of the weighted Jacobian with unit-norm columns at the solution.
        observability_index: O1 = (prod sigma_i)^(1/k) / sqrt(rows) of the weighted Jacobian.
        rms_position, rms_orientation: training residual rms per axis [m], [rad] (NaN when the
            kind has no orientation rows).
        loss, solver: the loss and the solver used.
        prior: the prior of the placement parameters, or None (a maximum-likelihood fit).
        map_fit: True when the returned point is a MAP fit (the prior rows included): some
            directions were weak at the solution (``weak``); False when every direction was
            identified and the prior was dropped (maximum likelihood).
        weak: the weak directions at the solution (:mod:`.prior`), weakest first.
        outliers: the training rows beyond 5 noise stds (:mod:`.diagnostics`).
        noise_check: the reduced chi-square of the inlier rows and the noise it suggests.
        warnings: what the user should know (non-convergence, outliers, a wrong noise), one
            line each (the weak directions are in ``weak``: they are expected, not a fault).
        level: the unknown set (one of :data:`LEVELS`).
        noise: per residual unit (``"m"``, ``"rad"``) the noise std the fit weighted with [m or
            rad] (the given value, or the settled estimate).
        noise_given: per unit the value given by the caller, None where it was estimated.
        noise_estimate: per unit the estimate from the final residuals [m or rad] (reduced
            chi-square 1, :func:`prru_pin.calibration.diagnostics.estimate_noise`).
        noise_rounds: fits run (1 when the noise was given and the loss is linear).
        noise_markers: per marker of a set (``marker1`` ..) the position std [m] the fit
            weighted its rows with, when the markers were weighted each with its own; empty when
            they were weighted with the pooled ``noise["m"]``.
        marker_noise: per marker the estimate from the final residuals [m] and the test of
            whether they differ (:func:`prru_pin.calibration.diagnostics.marker_noise`); None
            for readings that are not a set of 2 or more markers.
        effective_unknowns: the unknowns the data rows pay for: the trace of the hat matrix
            (``k`` for ML, fewer for a MAP fit whose prior holds some directions).
        loss_scale: a robust loss's scale in weighted-residual units (1 when the noise is
            estimated: the weights are then the MAD's; 1 for the linear loss).
        q: (m, nq) the assembled configurations of the training rows.
    """

    params: np.ndarray
    model: ClosedLoopModel
    device_M_base: pin.SE3
    device_M_base_initial: pin.SE3
    unknowns: CalibrationParameters
    x: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    fit: FitSummary
    condition_number: float
    observability_index: float
    rms_position: float
    rms_orientation: float
    loss: str
    solver: str
    prior: Prior | None
    map_fit: bool
    weak: tuple[WeakDirection, ...]
    outliers: tuple[Outlier, ...]
    noise_check: NoiseCheck
    warnings: tuple[str, ...]
    level: str
    noise: dict[str, float]
    noise_given: dict[str, float | None]
    noise_estimate: dict[str, float]
    noise_rounds: int
    effective_unknowns: float
    loss_scale: float
    q: np.ndarray = field(repr=False)
    noise_markers: dict[str, float] = field(default_factory=dict)
    marker_noise: MarkerNoise | None = None

    @property
    def noise_scales(self) -> np.ndarray:
        """(kind.dim,) per residual row the factor of its unit's noise the fit weighted with
        (a marker's own std over the pooled one; 1 when pooled)."""
        kind = self.unknowns.em.kind
        scales = np.ones(kind.dim)
        for name, rows in kind.noise_groups:
            if name in self.noise_markers:
                scales[list(rows)] = self.noise_markers[name] / self.noise["m"]
        return scales

    @property
    def unknown_names(self) -> tuple[str, ...]:
        """Names of ``x``."""
        return self.unknowns.names

    @property
    def unknown_units(self) -> tuple[str, ...]:
        """Units of ``x`` (``"m"`` or ``"rad"``)."""
        return self.unknowns.units


__all__ = ["CalibrationResult"]
