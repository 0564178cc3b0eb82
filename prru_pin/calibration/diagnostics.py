"""What the residuals of a fit say about the data: outlying rows and whether the noise is right.

Residuals are divided by the given noise, so at a right noise model each component is a standard
normal variable:

- a row is an **outlier** when one of its normalised components exceeds
  :data:`OUTLIER_THRESHOLD` (5: a chance of 6e-7 per component for Gaussian noise, so about one
  false alarm in 3,000 fits of 100 poses) times the robust scale of the residuals of its unit
  (1.4826 times their median absolute value: 1 when the noise is as given, and insensitive to
  the outliers themselves; with a wrong noise every row would otherwise be an outlier). The
  components are **studentized** first (:func:`leverage`): a fitted residual component has the
  variance ``sigma^2 (1 - h)``, ``h`` its diagonal entry of the linearised fit's hat matrix, so it
  is divided by ``sqrt(1 - h)`` (per component of each reading's block of rows; a component the
  unknowns fit exactly, ``1 - h`` at rounding level, carries no test and is left out of the
  median too). Without it, on few poses the rows the unknowns nearly fit (``h`` near 1) have
  residuals far below the noise, they pull the median down, and ordinary rows at 2-3 noise stds
  were flagged. A reading's components are tested one by one: a gross error shared by several
  components (a position error along no axis of the reading's frame) is found by its largest;
- the **reduced chi-square** of the other rows, ``sum(r^2) / (rows - unknowns)``, is 1 when the
  noise is as given; outside [1/4, 4] (the noise off by more than a factor 2) a fit at a given
  noise warns and names the estimate.

**The noise estimate** (:func:`estimate_noise`) is the std per unit (``"m"``, ``"rad"``) that
makes the reduced chi-square 1: each unit's inlier rows lose the same fraction of degrees of
freedom, ``1 - unknowns / rows`` (``unknowns`` the effective number of a MAP fit: the trace of its
hat matrix), so ``sigma_u^2 = sum(res_u^2) / (rows_u (1 - unknowns / rows))``. For a robust loss
the root mean square is replaced by the MAD (1.4826 times the median absolute residual, over every
row: the outliers barely move it), so the loss's scale is a robust std of the residuals.

**Per marker of a set** (:func:`marker_noise`): each marker's 3 residual rows give its own
estimate by the same rule (the same fraction of degrees of freedom lost to the unknowns), and
Bartlett's test (the likelihood-ratio test of equal variances, with its small-sample correction)
says whether the markers differ: under equal noise its statistic is chi-square with
``markers - 1`` degrees of freedom, and the markers are taken to differ only when its chance is
below :data:`MARKER_ALPHA` (1e-3: one needless split in 1,000 fits of equal markers). Otherwise
the pooled estimate stands. With the MAD (a robust loss) each estimate counts
:data:`MAD_EFFICIENCY` of its rows' degrees of freedom (the MAD's efficiency at the normal).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy import stats

from ..exceptions import InvalidValueError

#: A normalised residual component beyond this many noise stds marks its row as an outlier.
OUTLIER_THRESHOLD = 5.0
#: The reduced chi-square outside [1 / CHI2_FACTOR, CHI2_FACTOR] means the given noise is wrong.
CHI2_FACTOR = 4.0
#: 1 / (the median absolute value of a standard normal): MAD to std.
_MAD_TO_STD = 1.4826
#: The markers of a set get their own noise when equal noise explains their residuals' spread
#: with a chance below this (Bartlett's test; see the module doc).
MARKER_ALPHA = 1e-3
#: Asymptotic efficiency of the MAD as a std estimate at the normal: its degrees of freedom.
MAD_EFFICIENCY = 0.37
#: ``1 - h`` at or below this: the unknowns fit the row exactly (its residual is rounding).
_EXACT_FIT = 1e-9


@dataclass(frozen=True)
class Outlier:
    """A data row whose residual is beyond :data:`OUTLIER_THRESHOLD` noise stds.

    Attributes:
        row: 1-based data row (the file's row count, header not counted).
        normalised: the largest normalised residual component of the row (in noise stds).
    """

    row: int
    normalised: float


@dataclass(frozen=True)
class NoiseCheck:
    """The reduced chi-square of the inlier rows and the noise it suggests.

    Attributes:
        reduced_chi_square: ``sum(r^2) / dof`` over the inlier rows (1: the noise is as given).
        dof: degrees of freedom (inlier residual rows minus the (effective) unknowns, at least
            1; fractional for a MAP fit).
        estimated: per residual unit (``"m"``, ``"rad"``) the noise std [m or rad] that the
            residuals suggest (:func:`estimate_noise` of the inlier rows).
        plausible: the reduced chi-square is within [1/4, 4].
    """

    reduced_chi_square: float
    dof: float
    estimated: dict[str, float]
    plausible: bool


@dataclass(frozen=True)
class MarkerNoise:
    """The noise of each marker of a set, and whether the markers differ (see the module doc).

    Attributes:
        estimate: per marker (``marker1`` ..) the std [m] its residuals show.
        dof: per marker the degrees of freedom of its estimate.
        statistic: Bartlett's statistic (chi-square with ``markers - 1`` dof under equal noise).
        p_value: the chance of a statistic as large under equal noise.
        differ: ``p_value < MARKER_ALPHA``: each marker is weighted with its own std.
    """

    estimate: dict[str, float]
    dof: dict[str, float]
    statistic: float
    p_value: float
    differ: bool


def marker_noise(
    residual: np.ndarray,
    weights: np.ndarray,
    groups: tuple[tuple[str, tuple[int, ...]], ...],
    n_unknowns: float,
    *,
    robust: bool = False,
    excluded: tuple[Outlier, ...] = (),
    floor: float = 0.0,
) -> MarkerNoise | None:
    """The noise std of each marker of a set and Bartlett's test of their equality.

    Args:
        residual: (m * dim,) weighted residuals (the raw ones times ``weights``).
        weights: (dim,) the weight of each residual row [1/m].
        groups: the markers, as ``(name, residual row indices)`` (``kind.noise_groups``).
        n_unknowns: the (effective) number of fitted unknowns.
        robust: the MAD of every row instead of the rms of the inlier rows.
        excluded: the outlier rows (left out as in :func:`estimate_noise`).
        floor: smallest std [m] (below it residuals are rounding, not noise).

    Returns:
        The estimates and the test; None with fewer than 2 markers.
    """
    if len(groups) < 2:
        return None
    dim = len(weights)
    few = 2 * len(excluded) <= residual.size // dim
    rows = _inliers(residual, dim, excluded) if few and not robust else residual.reshape(-1, dim)
    raw = rows / weights
    kept = max(1.0 - n_unknowns / raw.size, 1.0 / raw.size) if raw.size else 1.0
    variance, dof = {}, {}
    for name, index in groups:
        cols = raw[:, list(index)]
        spread = (
            _MAD_TO_STD * float(np.median(np.abs(cols)))
            if robust
            else float(np.sqrt(np.mean(cols**2)))
        )
        variance[name] = max(spread**2 / kept, floor**2, 1e-300)
        dof[name] = max(cols.size * kept * (MAD_EFFICIENCY if robust else 1.0), 1.0)
    nu, var = np.array(list(dof.values())), np.array(list(variance.values()))
    pooled = float(nu @ var / nu.sum())
    k = len(groups)
    correction = 1 + (np.sum(1 / nu) - 1 / nu.sum()) / (3 * (k - 1))
    statistic = float((nu.sum() * np.log(pooled) - nu @ np.log(var)) / correction)
    p_value = float(stats.chi2.sf(statistic, k - 1))
    return MarkerNoise(
        {n: float(np.sqrt(v)) for n, v in variance.items()},
        dof,
        statistic,
        p_value,
        p_value < MARKER_ALPHA,
    )


def leverage(jacobian_blocks: Iterable[np.ndarray], information: np.ndarray) -> np.ndarray:
    """The diagonal of the hat matrix of a linearised least-squares fit, one block of rows at a
    time: ``h_i = J_i (J^T J + P^T P)^-1 J_i^T`` for each residual row ``i``.

    Args:
        jacobian_blocks: the (rows_b, k) noise-weighted Jacobian rows of the data, in row order
            (blocks of whole measurements).
        information: (k, k) ``J^T J`` of the data rows plus ``P^T P`` of a MAP fit's prior rows.

    Returns:
        (rows,) the leverages, each in [0, 1] (their sum: the effective number of unknowns).
    """
    inverse = np.linalg.pinv(information, hermitian=True)  # a singular one: the minimum norm fit
    parts = [np.einsum("ij,jk,ik->i", J, inverse, J) for J in jacobian_blocks]
    return np.clip(np.concatenate(parts) if parts else np.zeros(0), 0.0, 1.0)


def studentized(residual: np.ndarray, leverages: np.ndarray | None) -> np.ndarray:
    """(rows,) ``residual / sqrt(1 - h)`` (:func:`leverage`); a row the unknowns fit exactly
    (``1 - h`` at rounding level) carries no test of the data and is NaN; None: unchanged.

    Raises:
        InvalidValueError: ``leverages`` not one per residual row.
    """
    if leverages is None:
        return residual
    if leverages.shape != residual.shape:
        raise InvalidValueError(
            "leverages", f"shape {leverages.shape}", f"one per residual row, {residual.shape}"
        )
    free = 1.0 - leverages
    exact = free <= _EXACT_FIT
    return np.where(exact, np.nan, residual / np.sqrt(np.where(exact, 1.0, free)))


def robust_scale(residual: np.ndarray, dim: int, units: tuple[str, ...]) -> np.ndarray:
    """(dim,) per row component, the robust std of the normalised residuals of its unit (NaN
    components, rows fitted exactly: left out)."""
    rows = np.abs(residual.reshape(-1, dim))
    unit_arr = np.array(units)
    scale = np.ones(dim)
    for u in dict.fromkeys(units):
        cols = rows[:, unit_arr == u]
        cols = cols[~np.isnan(cols)]
        mad = float(np.median(cols)) if cols.size else 0.0
        scale[unit_arr == u] = _MAD_TO_STD * mad if mad > 0 else 1.0
    return scale


def outliers(
    residual: np.ndarray,
    dim: int,
    units: tuple[str, ...],
    leverages: np.ndarray | None = None,
) -> tuple[Outlier, ...]:
    """The outlying rows of a normalised residual, in row order (see the module doc).

    Args:
        residual: (m * dim,) residuals divided by the noise.
        dim: rows per measurement.
        units: (dim,) unit of each row (``"m"`` or ``"rad"``).
        leverages: (m * dim,) each row's diagonal entry of the fit's hat matrix
            (:func:`leverage`): the components are studentized, and those the unknowns fit
            exactly are left out; None: taken as they are.

    Returns:
        The outliers; ``Outlier.normalised`` is the (studentized) residual in stds of the noise
        the residuals were divided by.

    Raises:
        InvalidValueError: ``leverages`` not one per residual row.
    """
    student = studentized(residual, leverages)
    rows = np.abs(student.reshape(-1, dim))
    scaled = np.nan_to_num(rows / robust_scale(student, dim, units)).max(axis=1)
    worst = np.nan_to_num(rows).max(axis=1)
    return tuple(
        Outlier(int(k) + 1, float(worst[k])) for k in np.flatnonzero(scaled > OUTLIER_THRESHOLD)
    )


def _inliers(residual: np.ndarray, dim: int, excluded: tuple[Outlier, ...]) -> np.ndarray:
    rows = residual.reshape(-1, dim)
    keep = np.ones(len(rows), dtype=bool)
    keep[[o.row - 1 for o in excluded]] = False
    return rows[keep]


def estimate_noise(
    residual: np.ndarray,
    dim: int,
    units: tuple[str, ...],
    noise: dict[str, float],
    n_unknowns: float,
    *,
    robust: bool = False,
    excluded: tuple[Outlier, ...] = (),
    scale: np.ndarray | None = None,
) -> dict[str, float]:
    """The noise std per unit that makes the reduced chi-square 1 (see the module doc).

    Args:
        residual: (m * dim,) residuals divided by the noise ``noise`` (times ``scale``).
        dim: rows per measurement.
        units: (dim,) unit of each row (``"m"`` or ``"rad"``).
        noise: the noise std per unit [m or rad] the residuals were divided by.
        n_unknowns: the (effective) number of fitted unknowns.
        robust: the MAD of every row instead of the rms of the inlier rows.
        excluded: the outlier rows (left out of the rms, unless they are more than half the
            rows; the MAD keeps every row).
        scale: (dim,) per row a factor of its unit's noise (each marker's own std over the
            pooled one); default 1: the estimate is the pooled std of the unit.

    Returns:
        Per unit with rows, the estimated std [m or rad].
    """
    # more than half the rows "outlying" is a misfit of the model, not gross errors: keep them
    few = 2 * len(excluded) <= residual.size // dim
    r = _inliers(residual, dim, excluded) if few and not robust else residual.reshape(-1, dim)
    if scale is not None:
        r = r * scale
    # each unit loses the same fraction of its rows to the unknowns (at least one row kept)
    kept = max(1.0 - n_unknowns / r.size, 1.0 / r.size) if r.size else 1.0
    unit_arr = np.array(units)
    out = {}
    for u in dict.fromkeys(units):
        cols = r[:, unit_arr == u]
        if not cols.size:
            continue
        spread = (
            _MAD_TO_STD * float(np.median(np.abs(cols)))
            if robust
            else float(np.sqrt(np.mean(cols**2)))
        )
        out[u] = float(noise[u] * spread / np.sqrt(kept))
    return out


def check_noise(
    residual: np.ndarray,
    dim: int,
    units: tuple[str, ...],
    noise: dict[str, float],
    n_unknowns: float,
    excluded: tuple[Outlier, ...] = (),
    scale: np.ndarray | None = None,
) -> NoiseCheck:
    """The reduced chi-square of a normalised residual without its outlier rows.

    Args:
        residual: (m * dim,) residuals divided by the noise.
        dim: rows per measurement.
        units: (dim,) unit of each row (``"m"`` or ``"rad"``).
        noise: the given noise std per unit [m or rad].
        n_unknowns: the (effective) number of fitted unknowns.
        excluded: rows left out (the outliers).
        scale: (dim,) per row a factor of its unit's noise (:func:`estimate_noise`).
    """
    r = _inliers(residual, dim, excluded)
    dof = max(r.size - n_unknowns, 1)
    chi2 = float(np.sum(r**2)) / dof
    estimated = estimate_noise(
        residual, dim, units, noise, n_unknowns, excluded=excluded, scale=scale
    )
    return NoiseCheck(chi2, dof, estimated, 1 / CHI2_FACTOR <= chi2 <= CHI2_FACTOR)


def warnings_of(
    found: tuple[Outlier, ...],
    check: NoiseCheck,
    noise: dict[str, float],
    converged: bool,
    message: str,
    *,
    loss: str = "linear",
    estimated: tuple[str, ...] = (),
) -> tuple[str, ...]:
    """The warning lines a fit owes its user (empty when all is well).

    Args:
        found: the outlier rows.
        check: the noise check of the inlier rows.
        noise: the noise std per unit [m or rad] the fit weighted with.
        converged, message: the solver's verdict and message.
        loss: the fit's loss: with a robust one the outliers were down-weighted (nothing to
            advise).
        estimated: the units whose noise was estimated from the residuals (no given value to
            judge: the chi-square is 1 by construction).
    """
    out = []
    if not converged:
        out.append(f"the fit did not converge ({message}); the result is the last iterate")
    if found:
        shown = ", ".join(f"{o.row} ({o.normalised:.1f} noise stds)" for o in found[:10])
        more = f" and {len(found) - 10} more" if len(found) > 10 else ""
        advice = (
            "re-fit with a robust loss (--loss soft_l1) or without these rows"
            if loss == "linear"
            else f"the robust loss ({loss}) down-weighted them"
        )
        out.append(
            f"{len(found)} outlier row(s), a residual beyond {OUTLIER_THRESHOLD:g} times the "
            f"residuals' robust std (1.4826 MAD): rows {shown}{more}; {advice}"
        )
    given = [u for u in check.estimated if u not in estimated]
    if not check.plausible and (given or not (check.estimated or estimated)):
        est = ", ".join(
            f"{noise[u]:.3g} {u} given, the residuals suggest {check.estimated[u]:.3g} {u}"
            for u in given
        )
        what = f"({est})" if est else "(no inlier row is left to estimate it from)"
        out.append(
            f"reduced chi-square {check.reduced_chi_square:.3g} (1 when the noise is right): "
            f"the given noise looks wrong {what}; leave --noise-position and "
            "--noise-orientation out to estimate it from the data, or look for a model or data "
            "problem"
        )
    return tuple(out)


__all__ = [
    "CHI2_FACTOR",
    "MAD_EFFICIENCY",
    "MARKER_ALPHA",
    "OUTLIER_THRESHOLD",
    "MarkerNoise",
    "NoiseCheck",
    "Outlier",
    "check_noise",
    "estimate_noise",
    "leverage",
    "marker_noise",
    "outliers",
    "robust_scale",
    "studentized",
    "warnings_of",
]
