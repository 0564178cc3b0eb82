"""Identification of the minimal CMC parameters and the device registration from measurements.

Frames: readings are in the measuring device's frame ``device`` (a laser tracker standing
somewhere); ``device_M_base`` places the robot's ``base`` in it. It is unknown: a rigid
registration (:mod:`.registration`) gives ``device_M_base_initial``, then it is refined together
with the minimal error parameters as ``device_M_base = device_M_base_initial * exp6(xi)``, ``xi``
the unknowns ``device.vx .. device.wz``. Because a common left factor of all root placements
equals a change of ``device_M_base``, the 6 base-frame directions are removed from the minimal set
(the calibrated model keeps its base frame where those 6 parameters leave it: at nominal).

Residuals: the measurement kind's (:meth:`prru_pin.measures.MeasurementKind.residual`) of the
predicted measured frame ``device_M_base * oMplatform`` against each reading, divided by the
noise. Unless it is given, the noise is estimated from the fit's own residuals
(:func:`prru_pin.calibration.diagnostics.estimate_noise`: a reduced chi-square of 1 with the
degrees of freedom the fit uses, the trace of its hat matrix for a MAP fit), starting from the
residuals of the nominal model at the rigid registration, and the fit is repeated at the estimate
until it settles (at most :data:`NOISE_ROUNDS` fits, :data:`NOISE_RTOL` relative change). The
markers of a set (``marker_noise="auto"``) get their own position std where the fit's residuals
say they differ (:func:`prru_pin.calibration.diagnostics.marker_noise`: Bartlett's test of equal
variances at :data:`prru_pin.calibration.diagnostics.MARKER_ALPHA`), the pooled one otherwise;
the decision is taken again each round from the fit's residuals (never from the nominal model's,
whose errors are not noise). A robust loss's scale is the MAD of the residuals (a given noise
only weighs the units). Solvers are registered by name (:data:`SOLVERS`): ``"lm"`` (MINPACK
Levenberg-Marquardt) and ``"trf"`` (SciPy's trust-region reflective), both through the one
least-squares layer that the conventional fit uses too (:mod:`prru_pin.calibration._lsq`; each
model's tolerances from one table, :data:`prru_pin.calibration._lsq.TOLERANCES`).

Memory: up to one block of poses (:data:`prru_pin.kinematics.BLOCK_ROWS`, 4,096) the solver
is given the weighted Jacobian itself. A larger fit never holds it: the rows are solved and
differentiated a block at a time and the Jacobian is reduced to the triangular factor of
``[J | r]`` by one QR update per block (:meth:`CalibrationProblem.factor`); the solver is given
the same least-squares problem in ``n + 1`` rows
(:class:`~prru_pin.calibration._blockwise.Objective`), and the ranks,
conditioning, weak directions and covariances, functions of ``J^T J`` alone, are taken from the
factor. A robust loss is then fitted by iteratively reweighted least squares (the weights
``rho'`` fixed per round). What grows with the rows is a few arrays per row: the residuals, the
configurations and the measured frames (about 0.5 kB a pose), not rows times unknowns.

The pieces, each in a private module behind this one: :mod:`._problem` (the unknowns,
:class:`CalibrationProblem`), :mod:`._blockwise` (what the solver is given), :mod:`._robust`
(the direct solve or IRLS), :mod:`._rounds` (ML or MAP, the noise rounds, the statistics),
:mod:`._lsq` (the least-squares layer) and :mod:`._result` (:class:`CalibrationResult`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..error_model import DEFAULT_ADMISSIBLE, build_error_model
from ..exceptions import IdentifiabilityError, InvalidValueError, MeasurementError
from ..identifiability import (
    ALL_STEPS,
    STEP_COMMUTING,
    STEP_OFFSET,
    identifiable_columns,
)
from ..kinematics import WarmStarts, row_blocks
from ..measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements, PoseMeasurement
from ..model import ClosedLoopModel
from ..results import FitSummary
from ._lsq import LOSSES, SOLVERS, choose_solver
from ._problem import (
    LEVELS,
    CalibrationParameters,
    CalibrationProblem,
    Evaluation,
    calibration_parameters,
    level_parameters,
)
from ._result import CalibrationResult
from ._rounds import (
    NOISE_FLOOR,
    NOISE_ROUNDS,
    NOISE_RTOL,
    effective_unknowns,
    fit_rounds,
    given_marker_noise,
    next_noise,
    statistics,
)
from .conventional import ConventionalResult, build_conventional_model, identify_conventional
from .diagnostics import (
    check_noise,
    estimate_noise,
    leverage,
    marker_noise,
    outliers,
    warnings_of,
)
from .prior import Prior
from .registration import guess_marker_points, initial_registration

#: The default prior of the placement parameters: 1 mm, 1 mrad.
DEFAULT_PRIOR = Prior()


def _identifiable_problem(
    problem: CalibrationProblem, keep_measured: bool = False
) -> CalibrationProblem:
    """The problem restricted to the unknowns its weighted Jacobian identifies at the start.

    ``keep_measured``: the measured frame's own block is kept before any column it makes
    redundant (a level's joint offset about the tool axis, whose prior would bind where the
    frame's does not), when the data identify it with the device frame.
    """
    cp = problem.unknowns
    device_cols = tuple(range(len(cp.indices), cp.n))
    J0 = problem.gram_factor(np.zeros(cp.n))
    block = cp.em.measured_block
    own = tuple(k for k, i in enumerate(cp.indices) if block.start <= i < block.start + block.size)
    try:
        keep = identifiable_columns(
            J0, cp.names, required=(own if keep_measured else ()) + device_cols
        )
    except IdentifiabilityError:  # the frame's block is not identified with the device's
        keep = identifiable_columns(J0, cp.names, required=device_cols)
    return CalibrationProblem(
        cp.restricted(keep),
        problem.measurements,
        problem.device_M_base_initial,
        noise_position=problem.noise_position,
        noise_orientation=problem.noise_orientation,
        scales=problem.scales,
    )


#: The unknown sets of :func:`calibrate`.
_UNKNOWN_SETS = ("minimal", "identifiable")


def min_poses(n_unknowns: int, rows_per_pose: int) -> int:
    """Fewest poses whose rows can reach the unknowns' count."""
    return math.ceil(n_unknowns / rows_per_pose)


def calibrate(
    clm: ClosedLoopModel,
    meas: Measurements,
    *,
    reflector: ArrayLike | None = None,
    noise_position: float | None = None,
    noise_orientation: float | None = None,
    device_M_base: pin.SE3 | None = None,
    max_nfev: int = 50,
    solver: str | None = None,
    loss: str = "linear",
    prior: Prior | None = DEFAULT_PRIOR,
    unknowns: str = "minimal",
    level: str = "full",
    marker_noise: str | Mapping[str, float] = "auto",
    admissible: str = DEFAULT_ADMISSIBLE,
) -> CalibrationResult:
    """Identify the minimal CMC parameters and the device registration from measurements.

    The fit never refuses data that calibrate what they see: with a ``prior``, directions that
    the data see too little (:func:`prru_pin.calibration.prior.weak_directions`, decided at the
    start and again at the solution) are held near it by a MAP fit; when every direction is
    identified the prior is dropped and the result is the maximum-likelihood fit. Only data that
    do not determine the device registration (no prior) are refused.

    Args:
        clm: the nominal model.
        meas: measurements (device frame), of any registered kind.
        reflector: (3,) [m] nominal reflector point in the measured frame (kinds of a point);
            default the one ``meas.kind`` carries.
        noise_position, noise_orientation: measurement noise std [m], [rad] used as weights;
            None (default) estimates it from the residuals (see the module doc).
        device_M_base: initial registration; None computes it by rigid registration of the
            nominal model's predictions.
        max_nfev: limit of residual evaluations of the solver (per stage).
        solver: a name of :data:`SOLVERS`; None: ``"lm"``, or ``"trf"`` with a robust loss.
        loss: a name of :data:`LOSSES` (its scale a robust std of the residuals).
        prior: the prior of the placement parameters (``level="full"`` only: the smaller
            levels are maximum-likelihood fits); None refuses data that do not identify every
            parameter (``IdentifiabilityError``), the behaviour without a prior.
        unknowns: ``"minimal"``: the analytic minimal set; ``"identifiable"``: the part of it the
            data identify at the start (:func:`prru_pin.identifiability.identifiable_columns`,
            the device directions required), the rest held at nominal (``result.unknowns.held``).
        level: the unknown set, one of :data:`LEVELS` (:func:`level_parameters`); ``"full"``
            is the set ``unknowns`` names. :func:`prru_pin.calibration.selection.select_model`
            chooses it from the data.
        marker_noise: the position noise of a marker set's markers: ``"auto"`` (default): each
            marker its own std where the fit's residuals say they differ (only when the
            position noise is estimated; see the module doc), else the pooled one;
            ``"pooled"``: one std for all; a mapping ``{"marker1": std, ..}`` [m]: given stds
            (the position noise is then given: ``noise_position``, when not given, is their
            root mean square).
        admissible: the error model of a redundant closure system (``"auto"``, ``"components"``
            or ``"subspace"``: :func:`prru_pin.error_model.build_error_model`); the one used is
            ``result.unknowns.em.admissible``.

    Returns:
        The calibration result (its ``warnings`` say what to look at).

    Raises:
        InvalidValueError: an unknown loss, solver, unknown set, level, ``admissible``, or a
            ``marker_noise`` neither ``"auto"``, ``"pooled"`` nor a positive std per marker.
        MeasurementError: too few poses for the unknowns.
        IdentifiabilityError: the device registration is undetermined, or (``prior=None``) the
            poses cannot identify the set (names the unseen directions).
        ConvergenceError: a forward-kinematics solve failed during the fit.
    """
    t0, chosen, steps = time.perf_counter(), choose_solver(solver, loss), _steps(unknowns, level)
    given = {"m": noise_position, "rad": noise_orientation}
    start = _start(
        clm, meas, reflector, device_M_base, (steps, level, admissible), given, marker_noise, loss
    )
    problem, noise, loss_scale, given, estimated, split, r0, weights0 = start
    kind = problem.em.kind
    if unknowns == "identifiable" or level != "full":
        problem = _identifiable_problem(problem, keep_measured=level != "full")
    # the smaller levels are maximum-likelihood fits: their unknowns (pruned to what the data
    # identify) are few, and a prior on a joint offset would hold it where the data move it
    # (a real arm's offsets are several mrad; a noise estimated large at the start keeps the
    # prior binding round after round)
    prior = prior if level == "full" else None
    travel = _travel_note(clm, meas)
    rounds = fit_rounds(
        problem, chosen, loss, prior, max_nfev, noise, loss_scale, (estimated, split), travel
    )
    problem, (objective, x, sol, weak), noise, loss_scale = rounds[:4]
    cost0 = _cost_at(r0, kind, weights0, problem.weights)
    result = _result(
        problem, objective, x, sol, weak, cost0, chosen, loss, prior, t0, level, given, estimated
    )
    result = dataclasses.replace(result, noise_rounds=rounds.fits, loss_scale=loss_scale)
    notes = list(result.warnings)
    if not rounds.settled:
        notes.append(
            f"the noise estimate had not settled after {NOISE_ROUNDS} fits (last change "
            f"{rounds.change:.1%}); pass --noise-position / --noise-orientation to fix it"
        )
    if travel:
        notes.append(travel)
    return dataclasses.replace(result, warnings=tuple(notes))


class _Start(NamedTuple):
    """The problem of :func:`calibrate` weighted at the start, and how its noise is found."""

    problem: CalibrationProblem
    noise: dict[str, float]
    loss_scale: float
    given: dict[str, float | None]
    estimated: tuple[str, ...]
    split: bool
    r0: np.ndarray
    weights0: np.ndarray


def _start(clm, meas, reflector, device_M_base, model, given, marker_noise, loss) -> _Start:
    """The problem at the nominal model and the rigid registration, weighted with the noise its
    residuals show where it is not given (they hold the model's errors too: an upper bound the
    rounds come down from; pooled over the markers, whose differences there are the model's
    errors, not their noise). ``model``: (steps, level, admissible) of the unknowns."""
    scales, given = given_marker_noise(meas.kind, marker_noise, given)
    noise = {
        "m": NOISE_POSITION if given["m"] is None else given["m"],
        "rad": NOISE_ORIENTATION if given["rad"] is None else given["rad"],
    }
    problem = _problem(clm, meas, reflector, device_M_base, noise["m"], noise["rad"], model, scales)
    kind = problem.em.kind
    units = tuple(dict.fromkeys(kind.residual_units))
    estimated = tuple(u for u in units if given[u] is None)
    split = marker_noise == "auto" and "m" in estimated and bool(kind.noise_groups)
    r0 = problem.residual(np.zeros(problem.unknowns.n))
    weights0 = problem.weights
    noise, loss_scale, scales = next_noise(
        r0, kind, noise, problem.scales, estimated, loss != "linear", 6.0, split=False
    )
    if estimated:
        problem = problem.reweighted(noise, scales)
    return _Start(problem, noise, loss_scale, given, estimated, split, r0, weights0)


def _steps(unknowns: str, level: str) -> tuple[int, ...]:
    """The derivation steps of an unknown set (checked, with the level)."""
    if unknowns not in _UNKNOWN_SETS:
        raise InvalidValueError("unknowns", unknowns, " or ".join(_UNKNOWN_SETS))
    if level not in LEVELS:
        raise InvalidValueError("level", level, ", ".join(LEVELS))
    return ALL_STEPS if unknowns == "identifiable" else (STEP_COMMUTING, STEP_OFFSET)


def _cost_at(r0: np.ndarray, kind, weights0: np.ndarray, weights: np.ndarray) -> float:
    """0.5 chi-square of the start residual ``r0`` (weighted with ``weights0``) at the final
    ``weights`` (kind.dim,) [1/m, 1/rad]."""
    raw = r0.reshape(-1, kind.dim) / weights0
    r = (raw * weights).ravel()
    return 0.5 * float(r @ r)


def _problem(clm, meas, reflector, device_M_base, noise_position, noise_orientation, model, scales):
    """The calibration problem: unknowns (``model``: steps, level and admissible mode of the
    error model), data, initial registration, weights (``scales``: the rows' factors of their
    unit's noise, or None)."""
    steps, level, admissible = model
    kind = meas.kind if reflector is None else meas.kind.with_reflector(reflector)
    # the nominal solutions of the marker guess start the registration's, and those the fit's
    # first evaluation: one cold FK batch per calibration
    warm = WarmStarts()
    kind = guess_marker_points(clm, meas, kind, warm=warm)  # unknown marker points: a guess
    em = build_error_model(clm, kind, admissible=admissible)
    cp = level_parameters(calibration_parameters(em, steps), level)
    need = min_poses(cp.n, kind.dim)
    if meas.n < need:
        raise MeasurementError(
            meas.source, f"{meas.n} poses for {cp.n} unknowns: at least {need} poses are needed"
        )
    if device_M_base is None:
        device_M_base = initial_registration(
            clm,
            meas,
            kind=kind,
            noise_position=noise_position,
            noise_orientation=noise_orientation,
            warm=warm,
        )
    return CalibrationProblem(
        cp,
        meas,
        device_M_base,
        noise_position=noise_position,
        noise_orientation=noise_orientation,
        warm=warm,
        scales=scales,
    )


#: Actuators that move over less than this fraction of their range cannot calibrate the robot.
_MIN_TRAVEL = 0.01


def _travel_note(clm: ClosedLoopModel, meas: Measurements) -> str | None:
    """A note when the actuators barely move (often: metres read as millimetres), else None."""
    lim = clm.actuator_limits
    span = lim[:, 1] - lim[:, 0]
    moved = np.ptp(meas.actuators, axis=0)
    held = {name for name, _ in meas.held}
    free = [
        k
        for k, name in enumerate(clm.actuated_joints)
        if name not in held and np.isfinite(span[k]) and span[k] > 0
    ]
    if not free:
        return None
    worst = max(moved[k] / span[k] for k in free)
    if worst >= _MIN_TRAVEL:
        return None
    return (
        f"the actuators barely move (at most {worst:.2%} of their range): the poses see little "
        "of the robot (read in the wrong units? --units mm reads prismatic actuators in "
        "millimetres)"
    )


def _result(
    problem, objective, x, sol, weak, cost0, solver, loss, prior, t0, level, given, estimated
) -> CalibrationResult:
    """The result of a fit, with its statistics and diagnostics."""
    cp, kind = problem.unknowns, problem.em.kind
    n_eff = effective_unknowns(objective, x)
    stats = statistics(objective, x, n_eff)
    ev = problem.evaluate(x)
    units = kind.residual_units
    # the outlier test studentizes the residuals with each row's leverage (:mod:`.diagnostics`)
    spans = row_blocks(problem.measurements.n)  # one block: the Jacobian the fit cached
    blocks = (
        [problem.jacobian(x)] if len(spans) == 1 else (problem._jacobian_rows(ev, b) for b in spans)
    )
    G = objective.gram_factor(x)
    found = outliers(ev.residual, kind.dim, units, leverage(blocks, G.T @ G))
    noise = {"m": problem.noise_position, "rad": problem.noise_orientation}
    scales = problem.scales
    check = check_noise(ev.residual, kind.dim, units, noise, n_eff, found, scale=scales)
    robust = loss != "linear"
    estimate = estimate_noise(
        ev.residual, kind.dim, units, noise, n_eff, robust=robust, excluded=found, scale=scales
    )
    markers = marker_noise(
        ev.residual,
        problem.weights,
        kind.noise_groups,
        n_eff,
        robust=robust,
        excluded=found,
        floor=NOISE_FLOOR,
    )
    own = {  # the stds the markers were weighted with, when not the pooled one
        name: float(noise["m"] * scales[rows[0]])
        for name, rows in kind.noise_groups
        if not np.all(scales == 1)
    }
    notes = warnings_of(
        found, check, noise, sol.converged, sol.message, loss=loss, estimated=estimated
    )
    return CalibrationResult(
        params=ev.params,
        model=ev.model,
        device_M_base=ev.device_M_base,
        device_M_base_initial=problem.device_M_base_initial,
        unknowns=cp,
        x=x,
        std=stats.std,
        covariance=stats.covariance,
        fit=FitSummary(
            iterations=sol.njev,
            nfev=sol.nfev,
            cost_initial=cost0,
            cost_final=0.5 * float(ev.residual @ ev.residual),
            converged=sol.converged,
            message=sol.message,
            seconds=time.perf_counter() - t0,
        ),
        condition_number=stats.condition_number,
        observability_index=stats.observability_index,
        rms_position=stats.rms_position,
        rms_orientation=stats.rms_orientation,
        loss=loss,
        solver=solver,
        prior=prior,
        map_fit=objective.prior is not None,
        weak=weak,
        outliers=found,
        noise_check=check,
        warnings=notes,
        level=level,
        noise={u: noise[u] for u in dict.fromkeys(units)},
        noise_given={u: given[u] for u in dict.fromkeys(units)},
        noise_estimate=estimate,
        noise_rounds=1,
        effective_unknowns=n_eff,
        loss_scale=1.0,
        q=problem.configurations,
        noise_markers=own,
        marker_noise=markers,
    )


def calibrate_conventional(
    clm: ClosedLoopModel, meas: Measurements, *, max_nfev: int = 200
) -> ConventionalResult:
    """Calibrate the conventional (IK-based, ideal-joint) model from pose measurements.

    The registration starts from the same rigid registration as :func:`calibrate` and is refined
    with the conventional parameters
    (:func:`prru_pin.calibration.conventional.identify_conventional`).

    Raises:
        InvalidValueError: a robot that is not a PRRU design (it has no conventional model),
            said before anything is asked of the data.
        MeasurementError: readings that are not poses (the IK residual needs the orientation).
    """
    cm = build_conventional_model(clm)
    frames = [meas.kind.measured_frame(v) for v in meas.values]
    if any(f is None for f in frames):
        raise MeasurementError(
            meas.source,
            "the conventional model is identified from the inverse kinematics of measured poses: "
            f"it needs pose readings, with the columns {', '.join(PoseMeasurement.columns)} "
            f"(this data holds {meas.kind.name} readings: use --model cmc for them)",
        )
    device_M_base = initial_registration(clm, meas)
    return identify_conventional(
        cm, meas.actuators, frames, device_M_base_initial=device_M_base, max_nfev=max_nfev
    )


__all__ = [
    "DEFAULT_PRIOR",
    "LEVELS",
    "LOSSES",
    "NOISE_FLOOR",
    "NOISE_ROUNDS",
    "NOISE_RTOL",
    "SOLVERS",
    "CalibrationParameters",
    "CalibrationProblem",
    "CalibrationResult",
    "Evaluation",
    "calibrate",
    "calibrate_conventional",
    "calibration_parameters",
    "level_parameters",
    "min_poses",
]
