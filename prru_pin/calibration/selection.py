"""Model size from the data: nested unknown sets and prior strengths chosen by cross-validation.

A fit from few poses must not be worse than a smaller model. :func:`select_model` fits the nested
:data:`prru_pin.calibration.identify.LEVELS` on all the data:

- ``"registration"``: the device frame and the measured frame's own block (the nominal robot,
  registered);
- ``"offsets"``: + one zero offset per actuated joint;
- ``"full"``: the minimal set, its weak directions held by the prior, once per **prior
  strength**: the prior's placement stds times each of :data:`PRIOR_SCALES` (0.3, 1, 3, 10: a
  factor about 3 apart, from a prior 3 times tighter than the given one, near the registration,
  to one 10 times wider, near the maximum-likelihood fit). The given prior (1 mm, 1 mrad by
  default: a machining tolerance) is a guess of the robot's build; a real arm's placement errors
  can be several times larger (measured, ``scripts/real_robots.py --split all``: on the
  published UR10 and TALOS data a 3 and a 10 times wider prior are kept, held out 4.0-4.3 mm
  against 7.3-9.1 mm with the given prior, and 0.8-1.4 mm against 1.9-2.1 mm), and the data say
  which strength predicts best. The candidates are nested: each is a smaller model than the next
  (a tighter prior holds more of the set at the design).

Each candidate is scored by a **K-fold cross-validated error of the measured quantity**: the
poses are split into ``K = min(folds, poses)`` folds (seeded permutation, folds by pose), or one
pose per fold (leave-one-pose-out) when a K-fold training set would have too few poses for the
largest level the data fit; each fold's poses are predicted by the candidate fitted on the other
poses (its own device registration fitted (started from the nominal model's rigid registration
on all the poses, a start only), the noise fixed at the all-data fit's (each marker's of a set
too, when it weighted them each with its own), so that every fold weighs the rows alike). The
score is the root mean square of the held-out residual components, each unit divided by the
noise estimate of the smallest level fitted, and each marker of a set by its own factor of it
where the full fit with the given prior weighted them each with its own std: the held-out rows
weigh as the fit weighed them (only the relative weight of positions, orientations and markers
depends on it; for a position-only kind of equal markers the score is the held-out position RMS
over one constant), with a standard error from the spread of the per-pose mean squares
(``SE(score) = SE(mean square) / (2 score)``). The outlier rows of the full fit with the given
prior (:func:`prru_pin.calibration.diagnostics.outliers`) are left out of every score.

**Why 10 folds.** A K-fold score is the error of a fit on ``(K - 1) / K`` of the poses; a larger
model loses more from the poses it is not given, so with few poses a small K favours the smaller
models (at 17 poses, 5 folds train on 13-14). :data:`FOLDS` = 10 trains on 90 % of them, the
choice of leave-one-pose-out on the three published data sets (measured: the same candidate on
each of their 12 splits), at a third of its cost for 30 poses.

**The rule.** The candidate kept is the smallest whose held-out mean square exceeds the best
candidate's by at most one standard error of that excess (the "one standard error" rule,
paired: both are scored on the same held-out poses, so the standard error is that of the
per-pose difference, which the pose-to-pose spread common to all candidates does not inflate):
a larger model, or a weaker prior, must earn its freedom by more than the noise of the
comparison. A candidate is kept only when its score is below every smaller one's, so the kept
candidate is never worse in cross-validation than a smaller one. A candidate that cannot be
fitted (too few poses for its unknowns, on all the data or in a fold) is not one.

**Rules measured against this one** (each candidate's all-data fit held out, and its per-pose
cross-validated mean squares, on the 12 published splits of ``scripts/real_robots.py``; kept
aside: random halves of the same sets with seeds 1-3, and the 10 noisy UR5 poses of
``tests/test_selection.py`` with seeds 2-8, whose truth is known). Strictly no worse than both
smaller baselines, this rule: 10 of the 12 splits (12 within 2 paired SE), 6 of the 9 halves
(TIAGo's three keep the registration, 0.3-2.8 SE above the offsets), 5 of the 7 simulations (the
other two by at most 8 %). Leave-one-pose-out keeps the same candidates everywhere; 10 or 5
folds averaged over 5 seeded assignments change 1 and 2 of the 12 choices, for the worse; the
lowest score alone, and "keep the offsets unless another candidate beats them by one standard
error", do as well or a little better on the real data (10 of 12, 7 of 9) and worse on the
simulations (5 and 4 of 7, up to 29 % worse). The rule the other way round (the largest
candidate within one paired standard error of the best: ties to the larger model, which a
fold's smaller training set penalises) passes 11 of 12 and 8 of 9, but on the simulations it
keeps priors 1-3 times wider than the given one and is worse than the registration or the
offsets on 4 of 7 (by up to 119 %): it gives up what the rule is for, so it is not used. No
candidate passes the TIAGo even split strictly: the best, the offsets level, is 0.1 % above
the baseline's offsets fit (4.461 against 4.456 mm; the markers weighted each by its own noise).

**Many poses.** Beyond :data:`SELECTION_POSES` poses (2,000: 12,000 residuals of a pose kind)
the candidates are fitted and scored on a seeded subsample of that many poses (``seed``, the
folds' seed), and the kept candidate (its level and prior strength) is then fitted once on all
the poses: the table is the subsample's, ``selection_poses`` says how many, and the result is
the all-data fit. A choice on every pose costs up to 66 all-data fits (6 candidates, 10 folds
each); on the subsample it costs the same whatever the file's size (94 s for the 3-PRRU on 2
shared cores). At 2,000 simulated 3-PRRU poses the scores' standard errors are 0.7-1.2 % of
the scores, and the four prior strengths of the full level score alike.

**What a cross-validated error predicts.** The CV RMS is the error of a model fitted on
``(K - 1) / K`` of the poses, at poses it did not see, against the readings: the expected
held-out error of a fit of that size on new poses of the same distribution, noise included (the
readings are noisy: at the noise floor it is about the noise, not zero). With few poses it is
pessimistic for the all-data fit, which has more poses than each fold's. It cannot separate
candidates whose held-out errors differ by less than its standard error: on 17 poses of a
1.5-2.7 mm motion-capture noise (TIAGo) the registration's and the offsets' held-out means differ
by 0.06-0.46 mm, about one paired standard error (0.18-0.71 mm) or less, and the choice between
such candidates is a draw.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._json import to_json
from ..exceptions import ConvergenceError, IdentifiabilityError, InvalidValueError, MeasurementError
from ..kinematics import solve_forward_kinematics_batch
from ..measures import Measurements
from ..model import ClosedLoopModel
from .identify import DEFAULT_PRIOR, LEVELS, CalibrationResult, calibrate, min_poses
from .prior import Prior

#: Default number of cross-validation folds (fewer poses: leave-one-pose-out; module doc).
FOLDS = 10

#: Default multiples of the prior's placement stds tried for the full level (module doc).
PRIOR_SCALES = (0.3, 1.0, 3.0, 10.0)

#: Most poses the model size is chosen on: a seeded subsample of a larger file (module doc).
SELECTION_POSES = 2000


@dataclass(frozen=True)
class LevelScore:
    """One row of the model-size table: a level, and for the full level one prior strength.

    Attributes:
        level: one of :data:`LEVELS`.
        label: the row's name: the level, with ``(prior xS)`` for a full level's strength.
        prior_scale: the factor on the prior's placement stds (NaN: no prior, a smaller level's
            or the full level's maximum-likelihood fit).
        unknowns: the unknowns fitted on all the data (0 when not fitted).
        effective_unknowns: the unknowns the data pay for (fewer than ``unknowns`` where the
            prior holds some directions; NaN when not fitted).
        training_rms_position, training_rms_orientation: all-data fit's residual rms per axis
            [m], [rad] (NaN when not fitted or the kind has no such rows).
        cv_rms_position, cv_rms_orientation: cross-validated held-out residual rms per axis [m],
            [rad] over the scored rows (NaN likewise, or when a fold could not be fitted).
        score: the cross-validated RMS of the residuals in units of the reference noise (NaN
            when not scored); standard_error: its standard error.
        excess, excess_standard_error: the mean over poses of this row's held-out mean square
            (reference-noise units) minus the best row's, and its standard error (paired: the
            same poses).
        chosen: the kept row.
        why: the reason it was kept or not (or why it could not be scored).
    """

    level: str
    label: str
    prior_scale: float
    unknowns: int
    effective_unknowns: float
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
        result: the all-data calibration of the kept row.
        level: the kept level (one of :data:`LEVELS`).
        table: one row per candidate tried, smallest first.
        folds: the number of cross-validation folds (``poses``: leave-one-pose-out).
        seed: the seed of the folds' permutation.
        rule: the choice rule, in words.
        excluded_rows: 1-based data rows left out of the scores (the full fit's outliers).
        label: the kept row's label (``level``, or ``"full (prior x3)"``).
        prior_scale: the kept row's factor on the prior's placement stds (NaN: no prior).
        selection_poses: the poses the candidates were fitted and scored on: all of them, or
            a seeded subsample of :data:`SELECTION_POSES` (``result`` is fitted on all).
    """

    result: CalibrationResult
    level: str
    table: tuple[LevelScore, ...]
    folds: int
    seed: int
    rule: str
    excluded_rows: tuple[int, ...] = ()
    label: str = ""
    prior_scale: float = float("nan")
    selection_poses: int = 0

    def to_dict(self) -> dict[str, object]:
        """Plain data for a JSON report."""
        return {
            "level": self.level,
            "label": self.label,
            "prior_scale": self.prior_scale,
            "selection_poses": self.selection_poses,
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
    "the smallest candidate (level, then the full level's prior from the tightest to the "
    "widest) whose cross-validated mean square (seeded K-fold by pose, residuals in units of "
    "the noise) exceeds the best candidate's by at most one standard error of the per-pose "
    "difference, and whose score is below every smaller candidate's"
)


@dataclass(frozen=True)
class _Candidate:
    """A level and the factor on the prior's placement stds of its fit (NaN: no prior)."""

    level: str
    scale: float = float("nan")

    @property
    def label(self) -> str:
        return self.level if np.isnan(self.scale) else f"{self.level} (prior x{self.scale:g})"

    def options(self, options: dict) -> dict:
        """The keyword arguments of :func:`calibrate` for this candidate."""
        if np.isnan(self.scale):
            return {**options, "level": self.level}
        return {**options, "level": self.level, "prior": options["prior"].scaled(self.scale)}


def _candidates(
    ordered: tuple[str, ...], prior: Prior | None, scales: tuple[float, ...]
) -> dict[str, _Candidate]:
    """The candidates by label, smallest first: one per level, the full level once per scale
    (tightest prior first) when it has a prior."""
    out: list[_Candidate] = []
    for level in ordered:
        if level == "full" and prior is not None:
            out.extend(_Candidate(level, float(s)) for s in sorted(scales))
        else:
            out.append(_Candidate(level))
    return {c.label: c for c in out}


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
    """A candidate that cannot be fitted on some fold's poses."""


def _cross_validate(
    clm: ClosedLoopModel,
    meas: Measurements,
    options: dict,
    fitted: CalibrationResult,
    folds: tuple[np.ndarray, ...],
) -> np.ndarray:
    """(m, dim) the held-out residuals [m, rad] of every pose, each from the fold leaving it out
    (``options``: the candidate's keyword arguments of :func:`calibrate`)."""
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
                clm, train, **{**options, **noise}, device_M_base=fitted.device_M_base_initial
            )
            out[held] = _held_out_residuals(fold, meas.subset(held))
        except (MeasurementError, IdentifiabilityError, ConvergenceError) as exc:
            raise _UnscoredError(f"a fold of {train.n} poses cannot be fitted ({exc})") from exc
    return out


def _choose(per_pose, ordered, fits, reasons):
    """(best, kept, scores, excess) from the per-pose held-out mean squares of each candidate.

    ``scores[label]`` is (RMS, its standard error); ``excess[label]`` the paired mean-square
    excess over the best candidate and its standard error (the same held-out poses for all).
    """
    scores: dict[str, tuple[float, float]] = {}
    for label, e in per_pose.items():
        score = float(np.sqrt(np.mean(e)))
        se_mean = float(np.std(e, ddof=1) / np.sqrt(len(e)))
        scores[label] = (score, se_mean / (2 * score) if score > 0 else 0.0)
    excess: dict[str, tuple[float, float]] = {}
    if not scores:  # nothing could be cross-validated: the smallest candidate that fits
        kept = next(lv for lv in ordered if lv in fits)
        reasons[kept] = reasons.get(kept, "") + "; kept: the smallest candidate that fits"
        return "", kept, scores, excess
    best = min(scores, key=lambda lv: scores[lv][0])
    for label, e in per_pose.items():
        d = e - per_pose[best]
        excess[label] = (float(np.mean(d)), float(np.std(d, ddof=1) / np.sqrt(len(d))))
    scored = [lv for lv in ordered if lv in scores]
    kept = next(
        (
            lv
            for k, lv in enumerate(scored)
            if excess[lv][0] <= excess[lv][1]
            and all(scores[lv][0] < scores[s][0] for s in scored[:k])
        ),
        best,  # a tie with a smaller candidate (equal scores): the best itself
    )
    return best, kept, scores, excess


def _why(label, ordered, reasons, best, kept, over, over_se) -> str:
    """The table's reason for a candidate: kept, rejected (and how), or not fitted."""
    if label in reasons:
        return reasons[label]
    if label == kept:
        if label == best:
            return "the best cross-validated RMS"
        return (
            f"within one paired standard error of the best ({best}): mean square "
            f"{over:.3g} above it, standard error {over_se:.3g}"
        )
    if ordered.index(label) < ordered.index(kept):
        if over <= over_se:  # within the error of the best, but not below a smaller candidate
            return (
                f"within one paired standard error of the best ({best}), but its score is not "
                "below every smaller candidate's"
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


def _fit_levels(
    clm, meas, candidates: dict[str, _Candidate], options
) -> tuple[dict[str, CalibrationResult], dict[str, str]]:
    """The all-data fit of each candidate that can be fitted, and why the others cannot; the
    full level's wider priors are skipped once a full fit is maximum likelihood (its data
    identify every direction, so no wider prior binds either: the same fit).

    Raises:
        ConvergenceError: no candidate fits and one diverged (its hint says what to check).
        MeasurementError: no candidate fits (too few poses for each).
    """
    fits: dict[str, CalibrationResult] = {}
    reasons: dict[str, str] = {}
    diverged: ConvergenceError | None = None
    identified = False  # a full fit whose data identify every direction: no prior binds
    for label, candidate in candidates.items():
        if identified and candidate.level == "full":  # a wider prior: the same ML fit again
            continue
        try:
            fits[label] = calibrate(clm, meas, **candidate.options(options))
            identified = candidate.level == "full" and not fits[label].map_fit
        except MeasurementError as exc:  # too few poses for its unknowns: not a candidate
            reasons[label] = f"not fitted: {exc}"
        except ConvergenceError as exc:  # the fit left the assembling region: not a candidate
            reasons[label] = f"not fitted: {exc}"
            diverged = exc
    if not fits and diverged is not None:
        raise diverged
    if not fits:
        raise MeasurementError(
            meas.source, "; ".join(f"{lv}: {why}" for lv, why in reasons.items())
        )
    return fits, reasons


def _anchor(fits: dict[str, CalibrationResult], candidates: dict[str, _Candidate]) -> str:
    """The label of the full fit with the prior as given (scale 1), else the largest fitted:
    its outliers are left out of every score and its marker weights weigh the scores."""
    given = [lb for lb, c in candidates.items() if lb in fits and c.scale == 1.0]
    return given[0] if given else [lb for lb in candidates if lb in fits][-1]


def _table(candidates, fits, residuals, inliers, units, chosen) -> list[LevelScore]:
    """The rows of the table, smallest candidate first (``chosen``: :func:`_choose`'s result
    and the reasons)."""
    best, kept, scores, excess, reasons = chosen
    ordered = list(candidates)
    nan = float("nan")
    rows = []
    for label, candidate in candidates.items():
        fit = fits.get(label)
        res = residuals.get(label)
        score, se = scores.get(label, (nan, nan))
        over, over_se = excess.get(label, (nan, nan))
        rows.append(
            LevelScore(
                level=candidate.level,
                label=label,
                prior_scale=candidate.scale,
                unknowns=0 if fit is None else fit.unknowns.n,
                effective_unknowns=nan if fit is None else float(fit.effective_unknowns),
                training_rms_position=nan if fit is None else fit.rms_position,
                training_rms_orientation=nan if fit is None else fit.rms_orientation,
                cv_rms_position=nan if res is None else _rms(res[inliers], units, "m"),
                cv_rms_orientation=nan if res is None else _rms(res[inliers], units, "rad"),
                score=score,
                standard_error=se,
                excess=over,
                excess_standard_error=over_se,
                chosen=label == kept,
                why=_why(label, ordered, reasons, best, kept, over, over_se),
            )
        )
    return rows


def select_model(
    clm: ClosedLoopModel,
    meas: Measurements,
    *,
    levels: tuple[str, ...] = LEVELS,
    folds: int = FOLDS,
    seed: int = 0,
    prior_scales: tuple[float, ...] = PRIOR_SCALES,
    reflector: ArrayLike | None = None,
    max_poses: int = SELECTION_POSES,
    **options,
) -> ModelSelection:
    """Fit the nested candidates and keep the one the cross-validated error chooses (module doc).

    Args:
        clm: the nominal model.
        meas: the measurements (device frame).
        levels: the levels to try, a subset of :data:`LEVELS` (tried smallest first).
        folds: cross-validation folds (``min(folds, poses)``; >= 2).
        seed: seed of the folds.
        prior_scales: the factors (> 0) on the prior's placement stds tried for the full level
            (``(1.0,)``: the prior as given only); unused with ``prior=None``.
        reflector: (3,) [m] nominal reflector point (kinds of a point), as :func:`calibrate`.
        max_poses: most poses the candidates are fitted and scored on (>= 2): a file with more
            is chosen on a seeded subsample of this many, and the kept candidate fitted on all.
        **options: the other keyword arguments of :func:`calibrate` (noise, solver, loss,
            prior, ...), used for every fit.

    Returns:
        The kept candidate's all-data fit and the table.

    Raises:
        InvalidValueError: an unknown level, no or a non-positive prior scale, fewer than 2
            poses or folds, or a ``max_poses`` that is not an integer >= 2.
        MeasurementError: no level can be fitted (too few poses for each).
        ConvergenceError: no level can be fitted and one left the region where the robot
            assembles (a candidate that diverges while another fits is only not one).
        IdentifiabilityError: as :func:`calibrate` on all the data (``prior=None`` and data
            that do not identify a level: the refusal asked for).
    """
    if not levels or any(lv not in LEVELS for lv in levels):
        raise InvalidValueError("levels", list(levels), f"a subset of {', '.join(LEVELS)}")
    if not prior_scales:
        raise InvalidValueError("prior_scales", list(prior_scales), "one factor > 0 or more")
    options = {"prior": DEFAULT_PRIOR, **options, "reflector": reflector}
    if options["prior"] is not None:
        for s in prior_scales:  # refused before any fit
            options["prior"].scaled(s)
    if isinstance(max_poses, bool) or not isinstance(max_poses, int) or max_poses < 2:
        raise InvalidValueError("max_poses", max_poses, "an integer >= 2")
    ordered = tuple(lv for lv in LEVELS if lv in levels)
    candidates = _candidates(ordered, options["prior"], tuple(prior_scales))
    split = fold_indices(meas.n, folds, seed)
    if meas.n > max_poses:
        return _on_subsample(clm, meas, levels, folds, seed, prior_scales, max_poses, options)
    fits, reasons = _fit_levels(clm, meas, candidates, options)
    candidates = {lb: c for lb, c in candidates.items() if lb in fits or lb in reasons}
    fitted = [lb for lb in candidates if lb in fits]
    anchor = fits[_anchor(fits, candidates)]
    # few poses: leave one pose out when a K-fold training set is too small for a level that the
    # data fit (every candidate is then scored on the same split)
    largest = fits[fitted[-1]]
    need = min_poses(largest.unknowns.n, largest.unknowns.em.kind.dim)
    if meas.n - max(len(f) for f in split) < need <= meas.n - 1:
        split = fold_indices(meas.n, meas.n, seed)
    residuals: dict[str, np.ndarray] = {}
    for label in fitted:
        try:
            residuals[label] = _cross_validate(
                clm, meas, candidates[label].options(options), fits[label], split
            )
        except _UnscoredError as exc:
            reasons[label] = f"not scored: {exc}"
    reference = fits[fitted[0]]
    units = np.array(reference.unknowns.em.kind.residual_units)
    scale = _score_noise(reference, anchor)
    # the outlier rows of the full fit (its residuals the closest to the noise) are left out of
    # every score: one gross error would otherwise decide the comparison
    excluded = [o.row - 1 for o in anchor.outliers]
    inliers = np.setdiff1d(np.arange(meas.n), excluded)
    per_pose = {
        label: np.mean((res[inliers] / scale) ** 2, axis=1) for label, res in residuals.items()
    }
    best, kept, scores, excess = _choose(per_pose, list(candidates), fits, reasons)
    rows = _table(
        candidates, fits, residuals, inliers, units, (best, kept, scores, excess, reasons)
    )
    return ModelSelection(
        fits[kept],
        candidates[kept].level,
        tuple(rows),
        len(split),
        seed,
        _RULE,
        tuple(int(k) + 1 for k in excluded),
        kept,
        candidates[kept].scale,
        meas.n,
    )


def _on_subsample(clm, meas, levels, folds, seed, prior_scales, max_poses, options):
    """:func:`select_model` on a seeded subsample of ``max_poses`` poses, the kept candidate
    then fitted on all of them (``options``: with the prior and the reflector)."""
    rows = np.sort(np.random.default_rng(seed).choice(meas.n, max_poses, replace=False))
    chosen = select_model(
        clm,
        meas.subset(rows),
        levels=levels,
        folds=folds,
        seed=seed,
        prior_scales=prior_scales,
        max_poses=max_poses,
        **options,
    )
    kept = _Candidate(chosen.level, chosen.prior_scale)
    result = calibrate(clm, meas, **kept.options(options))
    excluded = tuple(int(rows[k - 1]) + 1 for k in chosen.excluded_rows)  # the file's rows
    return dataclasses.replace(chosen, result=result, excluded_rows=excluded)


__all__ = [
    "FOLDS",
    "PRIOR_SCALES",
    "SELECTION_POSES",
    "LevelScore",
    "ModelSelection",
    "fold_indices",
    "select_model",
]
