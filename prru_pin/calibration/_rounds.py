"""The rounds of a CMC fit: ML, or MAP then ML (:func:`_fit_once`), refitted at the noise the
residuals show until it settles (:func:`fit_rounds`).

Unless it is given, the noise is estimated from the fit's own residuals
(:func:`prru_pin.calibration.diagnostics.estimate_noise`) and the fit is repeated at the
estimate, at most :data:`NOISE_ROUNDS` fits, until a round changes it by at most
:data:`NOISE_RTOL`; a marker set's markers get their own stds where the residuals say they
differ (:func:`next_noise`). See :mod:`prru_pin.calibration.identify`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np

from ..exceptions import ConvergenceError, InvalidValueError
from ..identifiability import check_identifiable, unit_columns
from ._blockwise import Objective
from ._lsq import Solution
from ._problem import CalibrationProblem, offset_indices
from ._robust import solve
from .diagnostics import estimate_noise, marker_noise, outliers
from .prior import Prior, WeakDirection, check_device, weak_directions

#: At most this many fits when the noise is estimated (the first at the start value).
NOISE_ROUNDS = 10
#: The noise estimate has settled when a round changes it by at most this fraction: 5 % is
#: about the estimate's own statistical spread at 100 rows (``1 / sqrt(2 * 100)`` = 7 %).
NOISE_RTOL = 0.05
#: Smallest noise estimate [m or rad]: below 1 nm / 1 nrad residuals are the rounding of the data
#: and the closures' tolerance (1e-12) times lever arms, not a measurement noise.
NOISE_FLOOR = 1e-9


def effective_unknowns(objective: Objective, x: np.ndarray) -> float:
    """The trace of the hat matrix of the data rows: ``tr((J^T J + P^T P)^-1 J^T J)``, the
    number of unknowns the data pay for (``k`` without a prior)."""
    J = objective.problem.gram_factor(x)
    if objective.prior is None:
        return float(J.shape[1])
    F = J.T @ J
    return float(np.trace(np.linalg.solve(F + objective.prior.T @ objective.prior, F)))


class Statistics(NamedTuple):
    """The statistics of a fit at its solution (:func:`statistics`): the covariance (k, k) and
    standard deviations (k,) of the unknowns [m, rad], the condition number and observability
    index of the weighted Jacobian, and the training rms per unit [m], [rad]."""

    covariance: np.ndarray
    std: np.ndarray
    condition_number: float
    observability_index: float
    rms_position: float
    rms_orientation: float


def statistics(objective: Objective, x: np.ndarray, n_effective: float) -> Statistics:
    """Standard deviations, conditioning and training rms at the solution.

    The covariance is the posterior ``(J^T J / s2 + P^T P)^-1`` (``P`` the prior rows of a MAP
    fit), ``s2`` the reduced chi-square of the data rows with ``n_effective`` unknowns: the data
    rows at the noise their residuals show, the prior at its own (given) std.
    """
    problem = objective.problem
    J, r = objective.gram_factor(x), problem.residual(x)
    kind = problem.em.kind
    dof = max(len(r) - n_effective, 1.0)
    s2 = float(r @ r) / dof  # reduced chi-square: 1 when the noise model is right
    data = problem.gram_factor(x) / math.sqrt(s2) if s2 > 0 else problem.gram_factor(x)
    stacked = data if objective.prior is None else np.vstack([data, objective.prior])
    _, sv_cov, Vt = np.linalg.svd(stacked, full_matrices=False)
    cov = (Vt.T / sv_cov**2) @ Vt
    sv = np.linalg.svd(J, compute_uv=False)
    # the reported condition number: unit-norm columns, rounding-level ones zero (one rule)
    svs = np.linalg.svd(unit_columns(J), compute_uv=False)
    rows = r.reshape(-1, kind.dim) / problem.weights
    units = np.array(kind.residual_units)

    def rms(unit: str) -> float:
        cols = rows[:, units == unit]
        return float(np.sqrt(np.mean(cols**2))) if cols.size else float("nan")

    return Statistics(
        covariance=cov,
        std=np.sqrt(np.diag(cov)),
        condition_number=float(svs[0] / svs[-1]),
        observability_index=float(np.exp(np.mean(np.log(sv))) / math.sqrt(len(r))),
        rms_position=rms("m"),
        rms_orientation=rms("rad"),
    )


class Fit(NamedTuple):
    """One fit (:func:`_fit_once`): the objective it minimised (with the prior rows of a MAP
    fit), the solution ``x`` (n,) [m, rad], how the solver ended, and the weak directions at
    the solution (empty for an ML fit that needs no prior)."""

    objective: Objective
    x: np.ndarray
    solution: Solution
    weak: tuple[WeakDirection, ...]


class Rounds(NamedTuple):
    """The last fit of the noise rounds of :func:`prru_pin.calibration.identify.calibrate`,
    and how they ended."""

    problem: CalibrationProblem
    fit: Fit
    noise: dict[str, float]
    loss_scale: float
    fits: int
    settled: bool
    change: float


def fit_rounds(
    problem, solver, loss, prior, max_nfev, noise, loss_scale, estimated, travel
) -> Rounds:
    """Fit, re-estimate the noise and the robust scale, refit; until they change by at most
    :data:`NOISE_RTOL`, at most :data:`NOISE_ROUNDS` fits. ``estimated``: the units estimated,
    and whether a marker set's markers may get their own stds.

    Raises:
        ConvergenceError: the solver stepped where the loops no longer close (the hint names
            ``travel``, the note of actuators that barely move, and what to check).
    """
    try:
        return _noise_rounds(problem, solver, loss, prior, max_nfev, noise, loss_scale, estimated)
    except ConvergenceError as exc:
        raise ConvergenceError(
            f"calibration ({exc.what})",
            exc.residual,
            exc.iterations,
            exc.tolerance,
            hint=(f"{travel}; " if travel else "")
            + "the fit left the region where the robot assembles: the data do not fit the "
            "model; check the units (--units), the quaternion order, the actuator columns "
            "and the noise",
        ) from exc


def _noise_rounds(problem, solver, loss, prior, max_nfev, noise, loss_scale, estimated) -> Rounds:
    """The rounds of :func:`fit_rounds`, unwrapped."""
    kind = problem.em.kind
    robust = loss != "linear"
    (estimated, split), x = estimated, np.zeros(problem.unknowns.n)
    count = 0
    rows = np.isin(kind.residual_units, estimated)
    while True:
        count += 1
        fit = _fit_once(problem, solver, loss, prior, max_nfev, x, loss_scale)
        objective, x = fit.objective, fit.x
        if not (estimated or robust):
            return Rounds(problem, fit, noise, loss_scale, count, True, 0.0)
        n_eff = effective_unknowns(objective, x)
        new_noise, new_scale, scales = next_noise(
            problem.residual(x), kind, noise, problem.scales, estimated, robust, n_eff, split
        )
        # the change of each row's std (a marker's own or its unit's) and of the robust scale
        ratio = problem.weights / _noise_weights(kind, new_noise, scales)
        change = max([*np.abs(ratio[rows] - 1).tolist(), abs(new_scale / loss_scale - 1)])
        if change <= NOISE_RTOL or count == NOISE_ROUNDS:
            return Rounds(problem, fit, noise, loss_scale, count, change <= NOISE_RTOL, change)
        noise, loss_scale = new_noise, new_scale
        problem = problem.reweighted(noise, scales)


def _noise_weights(kind, noise: dict[str, float], scales: np.ndarray) -> np.ndarray:
    """(kind.dim,) the row weights [1/m, 1/rad] of a noise and its rows' factors."""
    return kind.weights(noise["m"], noise["rad"]) / scales


#: The named choices of ``marker_noise`` (:func:`prru_pin.calibration.identify.calibrate`).
_MARKER_NOISE = ("auto", "pooled")


def given_marker_noise(
    kind, marker_noise: str | Mapping[str, float], given: dict[str, float | None]
) -> tuple[np.ndarray | None, dict[str, float | None]]:
    """The rows' factors of the position noise that given per-marker stds set (None when not
    given), and the given noise (its position value their root mean square, when not given)."""
    if isinstance(marker_noise, str):
        if marker_noise not in _MARKER_NOISE:
            raise InvalidValueError(
                "marker_noise", marker_noise, '"auto", "pooled" or a std [m] per marker'
            )
        return None, given
    groups, stds = dict(kind.noise_groups), dict(marker_noise)
    valid = all(np.isfinite(v) and v > 0 for v in stds.values())
    if not groups or set(stds) != set(groups) or not valid:
        names = ", ".join(groups) or "the markers of a set of 2 or more"
        raise InvalidValueError("marker_noise", stds, f"a positive std [m] for each of {names}")
    pooled = given["m"]
    if pooled is None:
        pooled = float(np.sqrt(np.mean(np.square(list(stds.values())))))
    scales = np.ones(kind.dim)
    for name, rows in groups.items():
        scales[list(rows)] = stds[name] / pooled
    return scales, {**given, "m": pooled}


def next_noise(
    residual: np.ndarray,
    kind,
    noise: dict[str, float],
    scales: np.ndarray,
    estimated: tuple[str, ...],
    robust: bool,
    n_unknowns: float,
    split: bool,
) -> tuple[dict[str, float], float, np.ndarray]:
    """The noise of the next round (the estimated units re-estimated), a robust loss's scale,
    and the rows' factors of their unit's noise (``split``: each marker of a set its own std
    where they differ, else 1; otherwise ``scales`` kept).

    With every unit estimated, the weights carry the robust std and the loss's scale is 1; with
    a given noise the scale is the robust std of the weighted residuals of the given units.
    """
    units = kind.residual_units
    found = () if robust else outliers(residual, kind.dim, units)
    est = estimate_noise(
        residual, kind.dim, units, noise, n_unknowns, robust=robust, excluded=found, scale=scales
    )
    new = dict(noise)
    for u in estimated:
        new[u] = max(est.get(u, noise[u]), NOISE_FLOOR)
    if split:
        weights = _noise_weights(kind, noise, scales)
        markers = marker_noise(
            residual,
            weights,
            kind.noise_groups,
            n_unknowns,
            robust=robust,
            excluded=found,
            floor=NOISE_FLOOR,
        )
        scales = np.ones(kind.dim)
        if markers is not None and markers.differ:
            for name, rows in kind.noise_groups:
                scales[list(rows)] = markers.estimate[name] / new["m"]
    given = [k for k, u in enumerate(units) if u not in estimated]
    if not robust or not given:
        return new, 1.0, scales
    rows = residual.reshape(-1, kind.dim)[:, given]
    kept = max(1.0 - n_unknowns / residual.size, 1.0 / residual.size)
    mad = float(np.median(np.abs(rows)))
    return new, max(1.4826 * mad / math.sqrt(kept), 1e-12) if mad > 0 else 1.0, scales


def _fit_once(
    problem: CalibrationProblem,
    solver: str,
    loss: str,
    prior: Prior | None,
    max_nfev: int,
    x0: np.ndarray,
    loss_scale: float,
) -> Fit:
    """ML, or MAP then ML once every direction is identified, from ``x0`` (n,) [m, rad]; see
    :func:`prru_pin.calibration.identify.calibrate`."""
    cp = problem.unknowns
    n_place = len(cp.indices)
    J0 = problem.gram_factor(x0)
    # the statistical stop applies at the noise level only: 0.5 chi-square / dof above 0.25
    # (noise-free data converge far below it, by the solver's own tests)
    floor = 0.25 * max(problem.n_rows - cp.n, 1)
    opts: dict = dict(
        solver=solver, loss=loss, max_nfev=max_nfev, floor=floor, loss_scale=loss_scale
    )
    ml = Objective(problem, None)
    if prior is None:
        check_identifiable(J0, cp.names)
        sol = solve(ml, x0, **opts)
        return Fit(ml, sol.x, sol, ())
    check_device(J0, cp.names, list(range(n_place, cp.n)))
    block = cp.em.measured_block
    # the measured frame's own block registers the data, and a joint's zero offset is set by
    # software, not machined (tens of mrad on real arms): their wide prior never binds (.prior)
    own = set(range(block.start, block.start + block.size)) | set(offset_indices(cp.em))
    sigma = prior.sigma(cp.units[:n_place], tuple(int(i) in own for i in cp.indices))
    if not weak_directions(J0, cp.names, sigma, n_place):
        sol = solve(ml, x0, **opts)
        weak = weak_directions(problem.gram_factor(sol.x), cp.names, sigma, n_place)
        return Fit(ml, sol.x, sol, weak)
    mapped = Objective(problem, sigma)
    sol = solve(mapped, x0, **opts)
    weak = weak_directions(problem.gram_factor(sol.x), cp.names, sigma, n_place)
    if weak:  # the data still see some directions too little: keep the MAP point
        return Fit(mapped, sol.x, sol, weak)
    # identified at the solution (e.g. a reflector off the axis it was guessed on): polish by ML
    polished = solve(ml, sol.x, **opts)
    total = polished._replace(njev=sol.njev + polished.njev, nfev=sol.nfev + polished.nfev)
    return Fit(ml, polished.x, total, ())


__all__ = [
    "NOISE_FLOOR",
    "NOISE_ROUNDS",
    "NOISE_RTOL",
    "Fit",
    "Rounds",
    "Statistics",
    "effective_unknowns",
    "fit_rounds",
    "given_marker_noise",
    "next_noise",
    "statistics",
]
