"""What the residuals of a fit say about the data: outlying rows and whether the noise is right.

Residuals are divided by the given noise, so at a right noise model each component is a standard
normal variable:

- a row is an **outlier** when one of its normalised components exceeds
  :data:`OUTLIER_THRESHOLD` (5: a chance of 6e-7 per component for Gaussian noise, so about one
  false alarm in 3,000 fits of 100 poses) times the robust scale of the residuals of its unit
  (1.4826 times their median absolute value: 1 when the noise is as given, and insensitive to
  the outliers themselves; with a wrong noise every row would otherwise be an outlier);
- the **reduced chi-square** of the other rows, ``sum(r^2) / (rows - unknowns)``, is 1 when the
  noise is as given; outside [1/4, 4] (the noise off by more than a factor 2) the fit warns and
  estimates the noise per unit from the residual rms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A normalised residual component beyond this many noise stds marks its row as an outlier.
OUTLIER_THRESHOLD = 5.0
#: The reduced chi-square outside [1 / CHI2_FACTOR, CHI2_FACTOR] means the given noise is wrong.
CHI2_FACTOR = 4.0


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
        dof: degrees of freedom (inlier residual rows minus unknowns, at least 1).
        estimated: per residual unit (``"m"``, ``"rad"``) the noise std [m or rad] that the
            residuals suggest: the given one times the rms of the normalised residuals.
        plausible: the reduced chi-square is within [1/4, 4].
    """

    reduced_chi_square: float
    dof: int
    estimated: dict[str, float]
    plausible: bool


def robust_scale(residual: np.ndarray, dim: int, units: tuple[str, ...]) -> np.ndarray:
    """(dim,) per row component, the robust std of the normalised residuals of its unit."""
    rows = np.abs(residual.reshape(-1, dim))
    unit_arr = np.array(units)
    scale = np.ones(dim)
    for u in dict.fromkeys(units):
        cols = unit_arr == u
        mad = float(np.median(rows[:, cols]))
        scale[cols] = 1.4826 * mad if mad > 0 else 1.0
    return scale


def outliers(residual: np.ndarray, dim: int, units: tuple[str, ...]) -> tuple[Outlier, ...]:
    """The outlying rows of a normalised residual (m * dim,), in row order (see the module doc).

    ``Outlier.normalised`` is in stds of the given noise.
    """
    rows = np.abs(residual.reshape(-1, dim))
    scaled = (rows / robust_scale(residual, dim, units)).max(axis=1)
    worst = rows.max(axis=1)
    return tuple(
        Outlier(int(k) + 1, float(worst[k])) for k in np.flatnonzero(scaled > OUTLIER_THRESHOLD)
    )


def check_noise(
    residual: np.ndarray,
    dim: int,
    units: tuple[str, ...],
    noise: dict[str, float],
    n_unknowns: int,
    excluded: tuple[Outlier, ...] = (),
) -> NoiseCheck:
    """The reduced chi-square of a normalised residual without its outlier rows.

    Args:
        residual: (m * dim,) residuals divided by the noise.
        dim: rows per measurement.
        units: (dim,) unit of each row (``"m"`` or ``"rad"``).
        noise: the given noise std per unit [m or rad].
        n_unknowns: the number of fitted unknowns.
        excluded: rows left out (the outliers).
    """
    rows = residual.reshape(-1, dim)
    keep = np.ones(len(rows), dtype=bool)
    keep[[o.row - 1 for o in excluded]] = False
    r = rows[keep]
    dof = max(r.size - n_unknowns, 1)
    chi2 = float(np.sum(r**2)) / dof
    unit_arr = np.array(units)
    estimated = {
        u: float(noise[u] * np.sqrt(np.mean(r[:, unit_arr == u] ** 2)))
        for u in dict.fromkeys(units)
        if r[:, unit_arr == u].size
    }
    return NoiseCheck(chi2, dof, estimated, 1 / CHI2_FACTOR <= chi2 <= CHI2_FACTOR)


def warnings_of(
    found: tuple[Outlier, ...],
    check: NoiseCheck,
    noise: dict[str, float],
    converged: bool,
    message: str,
) -> tuple[str, ...]:
    """The warning lines a fit owes its user (empty when all is well)."""
    out = []
    if not converged:
        out.append(f"the fit did not converge ({message}); the result is the last iterate")
    if found:
        shown = ", ".join(f"{o.row} ({o.normalised:.1f} sigma)" for o in found[:10])
        more = f" and {len(found) - 10} more" if len(found) > 10 else ""
        out.append(
            f"{len(found)} outlier row(s) beyond {OUTLIER_THRESHOLD:g} noise stds: rows {shown}"
            f"{more}; re-fit with a robust loss (--loss soft_l1) or without these rows"
        )
    if not check.plausible:
        est = ", ".join(
            f"{noise[u]:.3g} {u} given, the residuals suggest {v:.3g} {u}"
            for u, v in check.estimated.items()
        )
        out.append(
            f"reduced chi-square {check.reduced_chi_square:.3g} (1 when the noise is right): "
            f"the given noise looks wrong ({est}); pass the estimate "
            "(--noise-position, --noise-orientation) or look for a model or data problem"
        )
    return tuple(out)


__all__ = [
    "CHI2_FACTOR",
    "OUTLIER_THRESHOLD",
    "NoiseCheck",
    "Outlier",
    "check_noise",
    "outliers",
    "robust_scale",
    "warnings_of",
]
