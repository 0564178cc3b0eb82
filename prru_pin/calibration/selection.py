"""Model size from the data: nested unknown sets chosen by cross-validation.

A fit from few poses must not be worse than a smaller model. :func:`select_model` fits the nested
:data:`prru_pin.calibration.identify.LEVELS` on all the data:

- ``"registration"``: the device frame and the measured frame's own block (the nominal robot,
  registered);
- ``"offsets"``: + one zero offset per actuated joint;
- ``"full"``: the minimal set, its weak directions held by the prior;

and scores each by a **K-fold cross-validated error of the measured quantity**: the poses are
split into ``K = min(folds, poses)`` folds (seeded permutation, folds by pose), or one pose per
fold (leave-one-pose-out) when a K-fold training set would have too few poses for the largest
level the data fit; each fold's poses are predicted by the level fitted on the other poses (its
own device registration fitted (started from the nominal model's rigid registration on all the
poses, a start only), the noise fixed at the all-data fit's (each marker's of a set too, when
it weighted them each with its own), so that every fold weighs the rows alike). The score is the
root mean square of the held-out residual components, each unit divided by the noise estimate of
the smallest level fitted, and each marker of a set by its own factor of it where the largest
level's fit weighted them each with its own std (its residuals the closest to the noise): the
held-out rows weigh as the fit weighed them (only the relative weight of positions, orientations
and markers depends on it; for a position-only kind of equal markers the score is the held-out
position RMS over one constant), with a standard error from the spread of the per-pose mean squares
(``SE(score) = SE(mean square) / (2 score)``). The outlier rows of the largest level's all-data fit
(:func:`prru_pin.calibration.diagnostics.outliers`) are left out of every score.

**The rule.** The level kept is the smallest whose held-out mean square exceeds the best level's
by at most one standard error of that excess (the "one standard error" rule, paired: both are
scored on the same held-out poses, so the standard error is that of the per-pose difference,
which the pose-to-pose spread common to all levels does not inflate): a larger model must earn
its unknowns by more than the noise of the comparison. A level is kept only when its score is
below every smaller level's, so the kept level is never worse in cross-validation than a smaller
one. A level that cannot be fitted (too few poses for its unknowns, on all the data or in a fold)
is not a candidate.

**What a cross-validated error predicts.** The CV RMS is the error of a model fitted on
``(K - 1) / K`` of the poses, at poses it did not see, against the readings: the expected
held-out error of a fit of that size on new poses of the same distribution, noise included (the
readings are noisy: at the noise floor it is about the noise, not zero). With few poses it is
pessimistic for the all-data fit, which has more poses than each fold's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._json import to_json
from ..exceptions import ConvergenceError, IdentifiabilityError, InvalidValueError, MeasurementError
from ..kinematics import solve_forward_kinematics_batch
from ..measures import Measurements
from ..model import ClosedLoopModel
from .identify import LEVELS, CalibrationResult, calibrate, min_poses

#: Default number of cross-validation folds (fewer poses: leave-one-pose-out).
FOLDS = 5


@dataclass(frozen=True)
class LevelScore:
    """One row of the model-size table.

    Attributes:
        level: one of :data:`LEVELS`.
        unknowns: the unknowns fitted on all the data (0 when not fitted).
        training_rms_position, training_rms_orientation: all-data fit's residual rms per axis
            [m], [rad] (NaN when not fitted or the kind has no such rows).
        cv_rms_position, cv_rms_orientation: cross-validated held-out residual rms per axis [m],
            [rad] over the scored rows (NaN likewise, or when a fold could not be fitted).
        score: the cross-validated RMS of the residuals in units of the reference noise (NaN
            when not scored); standard_error: its standard error.
        excess, excess_standard_error: the mean over poses of this level's held-out mean square
            (reference-noise units) minus the best level's, and its standard error (paired:
            the same poses).
        chosen: the kept level.
        why: the reason it was kept or not (or why it could not be scored).
    """

    level: str
    unknowns: int
    training_rms_position: float
    training_rms_orientation: float
    cv_rms_position: float
    cv_rms_orientation: float
    score: float
    standard_error: float
    excess: float
    excess_standard_error: float
    chosen: bool
    why: str

    def to_dict(self) -> dict[str, object]:
        """Plain data [m], [rad] (NaN for JSON's null)."""
        return dict(self.__dict__)


@dataclass(frozen=True)
class ModelSelection:
    """The model size chosen from the data and the fit of the kept level.

    Attributes:
        result: the all-data calibration of the kept level.
        level: the kept level.
        table: one row per level tried, smallest first.
        folds: the number of cross-validation folds (``poses``: leave-one-pose-out).
        seed: the seed of the folds' permutation.
        rule: the choice rule, in words.
        excluded_rows: 1-based data rows left out of the scores (the largest fit's outliers).
    """

    result: CalibrationResult
    level: str
    table: tuple[LevelScore, ...]
    folds: int
    seed: int
    rule: str
    excluded_rows: tuple[int, ...] = ()

    def to_dict(self) -> dict[str, object]:
        """Plain data for a JSON report."""
        return {
            "level": self.level,
            "folds": self.folds,
            "seed": self.seed,
            "rule": self.rule,
            "excluded_rows": list(self.excluded_rows),
            "table": [row.to_dict() for row in self.table],
        }

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON text (NaN as null)."""
        return to_json(self.to_dict())


_RULE = (
    "the smallest level whose cross-validated mean square (seeded K-fold by pose, residuals in "
    "units of the noise) exceeds the best level's by at most one standard error of the "
    "per-pose difference, and whose score is below every smaller level's"
)


def fold_indices(n_poses: int, folds: int = FOLDS, seed: int = 0) -> tuple[np.ndarray, ...]:
    """The held-out poses of each fold: a seeded permutation dealt into ``min(folds, n_poses)``
    folds (sizes differ by at most one).

    Args:
        n_poses: number of poses (>= 2).
        folds: requested number of folds (>= 2).
        seed: seed of the permutation.

    Returns:
        Per fold, the sorted (k,) indices of its held-out poses.

    Raises:
        InvalidValueError: fewer than 2 poses or folds.
    """
    if n_poses < 2:
        raise InvalidValueError("poses", n_poses, "at least 2 for cross-validation")
    if folds < 2:
        raise InvalidValueError("folds", folds, "at least 2")
    order = np.random.default_rng(seed).permutation(n_poses)
    k = min(folds, n_poses)
    return tuple(np.sort(order[i::k]) for i in range(k))


def _held_out_residuals(result: CalibrationResult, test: Measurements) -> np.ndarray:
    """(m, dim) residuals [m, rad] of a calibration's predictions at held-out readings."""
    kind = result.unknowns.em.measure(result.params)  # unknown marker points: the fitted ones
    fks = solve_forward_kinematics_batch(result.model, test.actuators)
    return np.array(
        [
            kind.residual(result.device_M_base * fk.oMplatform, value)
            for fk, value in zip(fks, test.values, strict=True)
        ]
    )


def _rms(rows: np.ndarray, units: np.ndarray, unit: str) -> float:
    cols = rows[:, units == unit]
    return float(np.sqrt(np.mean(cols**2))) if cols.size else float("nan")


class _UnscoredError(Exception):
    """A level that cannot be fitted on some fold's poses."""


def _cross_validate(
    clm: ClosedLoopModel,
    meas: Measurements,
    level: str,
    fitted: CalibrationResult,
    folds: tuple[np.ndarray, ...],
    options: dict,
) -> np.ndarray:
    """(m, dim) the held-out residuals [m, rad] of every pose, each from the fold leaving it out."""
    out = np.zeros((meas.n, fitted.unknowns.em.kind.dim))
    noise = {
        "noise_position": fitted.noise.get("m", options.get("noise_position")),
        "noise_orientation": fitted.noise.get("rad", options.get("noise_orientation")),
        "marker_noise": fitted.noise_markers or "pooled",
    }
    for held in folds:
        train = meas.subset(np.setdiff1d(np.arange(meas.n), held))
        try:
            fold = calibrate(
                clm,
                train,
                **{**options, **noise},
                level=level,
                device_M_base=fitted.device_M_base_initial,
            )
            out[held] = _held_out_residuals(fold, meas.subset(held))
        except (MeasurementError, IdentifiabilityError, ConvergenceError) as exc:
            raise _UnscoredError(f"a fold of {train.n} poses cannot be fitted ({exc})") from exc
    return out


def _choose(per_pose, ordered, fits, reasons):
    """(best, kept, scores, excess) from the per-pose held-out mean squares of each level.

    ``scores[level]`` is (RMS, its standard error); ``excess[level]`` the paired mean-square
    excess over the best level and its standard error (the same held-out poses for every level).
    """
    scores: dict[str, tuple[float, float]] = {}
    for level, e in per_pose.items():
        score = float(np.sqrt(np.mean(e)))
        se_mean = float(np.std(e, ddof=1) / np.sqrt(len(e)))
        scores[level] = (score, se_mean / (2 * score) if score > 0 else 0.0)
    excess: dict[str, tuple[float, float]] = {}
    if not scores:  # nothing could be cross-validated: the smallest level that fits
        kept = next(lv for lv in ordered if lv in fits)
        reasons[kept] = reasons.get(kept, "") + "; kept: the smallest level that fits"
        return "", kept, scores, excess
    best = min(scores, key=lambda lv: scores[lv][0])
    for level, e in per_pose.items():
        d = e - per_pose[best]
        excess[level] = (float(np.mean(d)), float(np.std(d, ddof=1) / np.sqrt(len(d))))
    scored = [lv for lv in ordered if lv in scores]
    kept = next(
        (
            lv
            for k, lv in enumerate(scored)
            if excess[lv][0] <= excess[lv][1]
            and all(scores[lv][0] < scores[s][0] for s in scored[:k])
        ),
        best,  # a tie with a smaller level (equal scores): the best itself
    )
    return best, kept, scores, excess


def _why(level, ordered, reasons, best, kept, over, over_se) -> str:
    """The table's reason for a level: kept, rejected (and how), or not fitted."""
    if level in reasons:
        return reasons[level]
    if level == kept:
        if level == best:
            return "the best cross-validated RMS"
        return (
            f"within one paired standard error of the best ({best}): mean square "
            f"{over:.3g} above it, standard error {over_se:.3g}"
        )
    if ordered.index(level) < ordered.index(kept):
        if over <= over_se:  # within the error of the best, but not below a smaller level
            return (
                f"within one paired standard error of the best ({best}), but its score is not "
                "below every smaller level's"
            )
        return (
            f"worse than the best ({best}) by more than one paired standard error: mean "
            f"square {over:.3g} above it, standard error {over_se:.3g}"
        )
    return f"larger than {kept}, which is within one paired standard error of the best"


def _score_noise(reference: CalibrationResult, largest: CalibrationResult) -> np.ndarray:
    """(dim,) the std [m or rad] each held-out residual component is divided by: per unit the
    reference's noise estimate, times each marker's own factor where the largest level's fit
    weighted the markers each with its own std."""
    units = reference.unknowns.em.kind.residual_units
    return np.array([reference.noise_estimate.get(u, 1.0) for u in units]) * largest.noise_scales


def _fit_levels(clm, meas, ordered, options) -> tuple[dict[str, CalibrationResult], dict[str, str]]:
    """The all-data fit of each level that can be fitted, and why the others cannot.

    Raises:
        ConvergenceError: no level fits and one diverged (its hint says what to check).
        MeasurementError: no level fits (too few poses for each).
    """
    fits: dict[str, CalibrationResult] = {}
    reasons: dict[str, str] = {}
    diverged: ConvergenceError | None = None
    for level in ordered:
        try:
            fits[level] = calibrate(clm, meas, level=level, **options)
        except MeasurementError as exc:  # too few poses for its unknowns: not a candidate
            reasons[level] = f"not fitted: {exc}"
        except ConvergenceError as exc:  # the fit left the assembling region: not a candidate
            reasons[level] = f"not fitted: {exc}"
            diverged = exc
    if not fits and diverged is not None:
        raise diverged
    if not fits:
        raise MeasurementError(
            meas.source, "; ".join(f"{lv}: {why}" for lv, why in reasons.items())
        )
    return fits, reasons


def select_model(
    clm: ClosedLoopModel,
    meas: Measurements,
    *,
    levels: tuple[str, ...] = LEVELS,
    folds: int = FOLDS,
    seed: int = 0,
    reflector: ArrayLike | None = None,
    **options,
) -> ModelSelection:
    """Fit the nested levels and keep the one the cross-validated error chooses (module doc).

    Args:
        clm: the nominal model.
        meas: the measurements (device frame).
        levels: the levels to try, a subset of :data:`LEVELS` (tried smallest first).
        folds: cross-validation folds (``min(folds, poses)``; >= 2).
        seed: seed of the folds.
        reflector: (3,) [m] nominal reflector point (kinds of a point), as :func:`calibrate`.
        **options: the other keyword arguments of :func:`calibrate` (noise, solver, loss,
            prior, ...), used for every fit.

    Returns:
        The kept level's all-data fit and the table.

    Raises:
        InvalidValueError: an unknown level, or fewer than 2 poses or folds.
        MeasurementError: no level can be fitted (too few poses for each).
        ConvergenceError: no level can be fitted and one left the region where the robot
            assembles (a level that diverges while another fits is only not a candidate).
        IdentifiabilityError: as :func:`calibrate` on all the data (``prior=None`` and data
            that do not identify a level: the refusal asked for).
    """
    if not levels or any(lv not in LEVELS for lv in levels):
        raise InvalidValueError("levels", list(levels), f"a subset of {', '.join(LEVELS)}")
    ordered = tuple(lv for lv in LEVELS if lv in levels)
    split = fold_indices(meas.n, folds, seed)
    options = {**options, "reflector": reflector}
    residuals: dict[str, np.ndarray] = {}
    fits, reasons = _fit_levels(clm, meas, ordered, options)
    # few poses: leave one pose out when a K-fold training set is too small for a level that the
    # data fit (every level is then scored on the same split)
    largest = fits[[lv for lv in ordered if lv in fits][-1]]
    need = min_poses(largest.unknowns.n, largest.unknowns.em.kind.dim)
    if meas.n - max(len(f) for f in split) < need <= meas.n - 1:
        split = fold_indices(meas.n, meas.n, seed)
    for level in fits:
        try:
            residuals[level] = _cross_validate(clm, meas, level, fits[level], split, options)
        except _UnscoredError as exc:
            reasons[level] = f"not scored: {exc}"
    fitted = [lv for lv in ordered if lv in fits]
    reference = fits[fitted[0]]
    kind = reference.unknowns.em.kind
    units = np.array(kind.residual_units)
    scale = _score_noise(reference, fits[fitted[-1]])
    # the outlier rows of the largest fit (its residuals the closest to the noise) are left out
    # of every score: one gross error would otherwise decide the comparison
    excluded = [o.row - 1 for o in fits[fitted[-1]].outliers]
    inliers = np.setdiff1d(np.arange(meas.n), excluded)
    per_pose = {
        level: np.mean((res[inliers] / scale) ** 2, axis=1) for level, res in residuals.items()
    }
    best, kept, scores, excess = _choose(per_pose, ordered, fits, reasons)
    nan = float("nan")
    rows = []
    for level in ordered:
        fit = fits.get(level)
        res = residuals.get(level)
        score, se = scores.get(level, (nan, nan))
        over, over_se = excess.get(level, (nan, nan))
        why = _why(level, ordered, reasons, best, kept, over, over_se)
        rows.append(
            LevelScore(
                level=level,
                unknowns=0 if fit is None else fit.unknowns.n,
                training_rms_position=nan if fit is None else fit.rms_position,
                training_rms_orientation=nan if fit is None else fit.rms_orientation,
                cv_rms_position=nan if res is None else _rms(res[inliers], units, "m"),
                cv_rms_orientation=nan if res is None else _rms(res[inliers], units, "rad"),
                score=score,
                standard_error=se,
                excess=over,
                excess_standard_error=over_se,
                chosen=level == kept,
                why=why,
            )
        )
    return ModelSelection(
        fits[kept], kept, tuple(rows), len(split), seed, _RULE, tuple(int(k) + 1 for k in excluded)
    )


__all__ = ["FOLDS", "LevelScore", "ModelSelection", "fold_indices", "select_model"]
