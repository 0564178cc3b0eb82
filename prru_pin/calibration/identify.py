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
noise. Solvers are registered by name (:data:`SOLVERS`): ``"lm"`` (MINPACK Levenberg-Marquardt)
and ``"trf"`` (SciPy's trust-region reflective), both through ``scipy.optimize.least_squares``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import scipy.optimize
from numpy.typing import ArrayLike

from ..conventional import ConventionalResult, build_conventional_model, identify_conventional
from ..conventions import DEVICE_PARAMETERS
from ..error_model import ErrorModel, build_error_model, chain_exp, stacked_local_twist_jacobian
from ..exceptions import ConvergenceError, InvalidValueError, MeasurementError
from ..identifiability import (
    ALL_STEPS,
    STEP_COMMUTING,
    STEP_OFFSET,
    MinimalParameters,
    RemovedParameter,
    base_frame_directions,
    check_identifiable,
    identifiable_columns,
    minimal_parameters,
    remove_directions,
    unit_columns,
)
from ..kinematics import ForwardKinematics, WarmStarts, solve_forward_kinematics_batch
from ..measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements, PoseMeasurement
from ..model import ClosedLoopModel
from ..results import FitSummary
from .diagnostics import NoiseCheck, Outlier, check_noise, outliers, warnings_of
from .prior import Prior, WeakDirection, check_device, weak_directions
from .registration import initial_registration

#: Typical magnitude of an unknown (1 mm, 1 mrad): the solvers' ``x_scale``.
_TYPICAL_ERROR = 1e-3
#: The default prior of the placement parameters: 1 mm, 1 mrad.
DEFAULT_PRIOR = Prior()


@dataclass(frozen=True)
class CalibrationParameters:
    """The unknowns of a calibration.

    Attributes:
        em: the complete error model.
        minimal: its minimal set (base frame included).
        indices: (k,) indices into the full parameter vector that are identified.
        removed_base: the 6 minimal parameters given up to the device registration, with why.
        device_components: indices into ``vx .. wz`` of the identified device directions.
        names, units: of the identified unknowns: ``indices`` then ``device.*``.
        held: minimal parameters held at nominal because the data do not identify them
            (``unknowns="identifiable"``; empty for the analytic minimal set).
    """

    em: ErrorModel
    minimal: MinimalParameters
    indices: np.ndarray
    removed_base: tuple[RemovedParameter, ...]
    device_components: tuple[int, ...]
    names: tuple[str, ...]
    units: tuple[str, ...]
    held: tuple[str, ...] = ()

    def restricted(self, keep: np.ndarray) -> CalibrationParameters:
        """The same unknowns with only the columns ``keep`` (indices into ``names``) identified;
        every device direction must be kept."""
        n_place = len(self.indices)
        place = [int(i) for i in keep if i < n_place]
        if len(keep) - len(place) != len(self.device_components):
            raise InvalidValueError("keep", list(keep), "every device column")
        cols = place + list(range(n_place, self.n))
        return dataclasses.replace(
            self,
            indices=self.indices[place],
            names=tuple(self.names[i] for i in cols),
            units=tuple(self.units[i] for i in cols),
            held=self.held + tuple(self.names[i] for i in range(n_place) if i not in place),
        )

    @property
    def n(self) -> int:
        """Number of identified unknowns (placement parameters + device directions)."""
        return len(self.indices) + len(self.device_components)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full parameter vector (em.n,) and device twist ``xi`` (6,) of an unknown vector (n,)."""
        full = np.zeros(self.em.n)
        full[self.indices] = x[: len(self.indices)]
        xi = np.zeros(6)
        xi[list(self.device_components)] = x[len(self.indices) :]
        return full, xi


def calibration_parameters(
    em: ErrorModel, steps: Collection[int] = (STEP_COMMUTING, STEP_OFFSET)
) -> CalibrationParameters:
    """The minimal set with the base frame handed over to the device registration.

    The base-frame direction ``c`` (a left factor ``exp(c)`` of every root placement) is reduced
    modulo the analytic null space and pivoted out of the minimal set, as in step 2 of the
    derivation.

    By default only the derivation's geometry-independent steps (1 and 2) remove unknowns. Step 3
    (passive clusters, loops that keep a subgroup) holds for the nominal geometry exactly: three
    revolute axes through one point, a reflector on a wrist axis. A real robot, or a nominal
    guessed far from it, breaks that symmetry at first order, and the directions it frees then
    matter (a reflector guessed 62 mm off, on the UR5's wrist axis: 39.5 um held out without them
    (measured by the derivation's author), 4.6 um with them, ``tests/test_real_data.py``). The
    data decide them: the identification rule holds the weak ones at their prior (MAP).
    ``calibrate(..., unknowns="identifiable")`` starts from every step instead (the exact minimal
    set of the nominal design) and keeps what the data identify.

    Args:
        em: the error model.
        steps: the derivation's steps that remove unknowns
            (:data:`prru_pin.identifiability.ALL_STEPS` for all).
    """
    minimal = minimal_parameters(em, steps=steps)
    indices, removed = remove_directions(
        minimal,
        base_frame_directions(em, steps=steps),
        "{label}: absorbed by the device registration",
    )
    comps = em.kind.device_components
    return CalibrationParameters(
        em=em,
        minimal=minimal,
        indices=indices,
        removed_base=removed,
        device_components=tuple(comps),
        names=tuple(em.names[i] for i in indices) + tuple(DEVICE_PARAMETERS[c] for c in comps),
        units=tuple(em.units[i] for i in indices) + tuple("m" if c < 3 else "rad" for c in comps),
    )


@dataclass(frozen=True)
class Evaluation:
    """The robot and its predictions at one unknown vector (:meth:`CalibrationProblem.evaluate`).

    Attributes:
        model: ``em.apply(params)``.
        params: (em.n,) the full parameters; xi: (6,) the device twist.
        device_M_base: ``device_M_base_initial * exp6(xi)``.
        residual: (m * kind.dim,) the weighted residuals.
        solutions: the forward kinematics of every row.
    """

    model: ClosedLoopModel
    params: np.ndarray
    xi: np.ndarray
    device_M_base: pin.SE3
    residual: np.ndarray
    solutions: tuple[ForwardKinematics, ...]


class CalibrationProblem:
    """Weighted residuals and the analytic Jacobian of a calibration, for any least-squares solver.

    Unknowns ``x`` (:class:`CalibrationParameters`): the identified placement parameters, then the
    device twist. Forward kinematics is warm-started from the previous evaluation (each row from
    its previous solution: :class:`prru_pin.kinematics.WarmStarts`); ``warm`` may bring the
    solutions of the nominal model (the registration's), which the first evaluation starts from.

    Attributes:
        unknowns: the unknowns; em: the error model; measurements: the data.
        device_M_base_initial: the registration ``xi`` perturbs.
        noise_position, noise_orientation: the noise std [m], [rad] the residuals are divided by.
        weights: (kind.dim,) 1 / noise [1/m, 1/rad].
        n_jacobians: Jacobian evaluations so far (a repeated request at the same point is free).
    """

    def __init__(
        self,
        unknowns: CalibrationParameters,
        measurements: Measurements,
        device_M_base_initial: pin.SE3,
        *,
        noise_position: float = NOISE_POSITION,
        noise_orientation: float = NOISE_ORIENTATION,
        warm: WarmStarts | None = None,
    ):
        self.unknowns, self.em, self.measurements = unknowns, unknowns.em, measurements
        self.device_M_base_initial = device_M_base_initial
        self.noise_position, self.noise_orientation = noise_position, noise_orientation
        self.weights = self.em.kind.weights(noise_position, noise_orientation)
        self.n_jacobians = 0
        self._q: list[np.ndarray] | None = None
        self._warm = WarmStarts() if warm is None else warm
        self._last: tuple[np.ndarray, Evaluation] | None = None
        self._jac: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def configurations(self) -> np.ndarray:
        """(m, nq) the configurations of the last evaluation."""
        if self._q is None:
            self.evaluate(np.zeros(self.unknowns.n))
        return np.array(self._q)

    def evaluate(self, x: np.ndarray) -> Evaluation:
        """The model, predictions and residual at ``x`` (cached for the last ``x``)."""
        if self._last is not None and np.array_equal(x, self._last[0]):
            return self._last[1]
        full, xi = self.unknowns.split(x)
        clm = self.em.apply(full)
        dMb = self.device_M_base_initial * pin.exp6(xi)
        kind, values = self.em.kind, self.measurements.values
        # each row from its previous solution and the factors found there (the first time from
        # home): a model one LM step away needs chord steps, not new Jacobians
        fks = solve_forward_kinematics_batch(clm, self.measurements.actuators, warm=self._warm)
        res = [
            kind.residual(dMb * fk.oMplatform, value) * self.weights
            for fk, value in zip(fks, values, strict=True)
        ]
        self._q = [fk.q for fk in fks]
        ev = Evaluation(clm, full, xi, dMb, np.concatenate(res), tuple(fks))
        self._last = (x.copy(), ev)
        return ev

    def residual(self, x: np.ndarray) -> np.ndarray:
        """(m * kind.dim,) weighted residuals (unitless)."""
        return self.evaluate(x).residual

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """(m * kind.dim, n) d residual / d x, analytic (a fresh copy: solvers may factor it)."""
        if self._jac is not None and np.array_equal(x, self._jac[0]):
            return self._jac[1].copy()
        self.n_jacobians += 1
        ev = self.evaluate(x)
        cp, kind = self.unknowns, self.em.kind
        # d(placement)/d(params) at params != 0: one block-diagonal Jexp6 product for all poses
        J_twist = chain_exp(
            self.em,
            ev.params,
            stacked_local_twist_jacobian(
                self.em, ev.model, np.array([fk.q for fk in ev.solutions])
            ),
        )[:, cp.indices]
        Jexp_dev = pin.Jexp6(ev.xi)[:, list(cp.device_components)]
        rows = []
        for k, (fk, value) in enumerate(zip(ev.solutions, self.measurements.values, strict=True)):
            T = kind.twist_jacobian(ev.device_M_base * fk.oMplatform, value)
            # device: dMb exp(eta) moves the predicted frame by Ad(oMp^-1) eta
            J_dev = T @ fk.oMplatform.inverse().action @ Jexp_dev
            rows.append(np.hstack([T @ J_twist[6 * k : 6 * k + 6], J_dev]) * self.weights[:, None])
        jac = np.vstack(rows)
        self._jac = (x.copy(), jac)
        return jac.copy()


#: Stop when the best cost (0.5 chi-square) improved by less than this over the last evaluations:
#: a chi-square change below 1 is no significant improvement (1 sigma along one direction).
#: MINPACK's relative tests alone let LM creep along the weakly identified, curved valleys of
#: position-only data while held-out errors grow (README, "Calibration").
_COST_TOL = 0.5
_COST_WINDOW = 4
#: Relative difference of two costs that is rounding: 600 residuals summed in float64.
_COST_ROUNDING = 1e-10


class _StatisticalStopError(Exception):
    """Raised by :class:`_CostTracker` to end the fit."""


class _CostTracker:
    """Residual wrapper that remembers the best point and ends a statistically finished fit."""

    def __init__(
        self,
        fun: Callable[[np.ndarray], np.ndarray],
        x_start: np.ndarray,
        floor: float,
        rho: Callable[[np.ndarray], np.ndarray],
    ):
        self.fun = fun
        self.rho = rho  # the loss: the cost is 0.5 sum(rho(r^2)), as the solver's
        self.floor = floor  # below it the fit is not at the noise level yet: let the solver finish
        self.calls = 0
        self.best_x = x_start.copy()
        self.best_cost = np.inf
        self.history: list[float] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        r = self.fun(x)
        self.calls += 1
        cost = 0.5 * float(np.sum(self.rho(r * r)))
        # costs equal to rounding are ties and the later point wins: otherwise which of two
        # equally good points is returned depends on the rounding of the data (e.g. its frame)
        if cost <= self.best_cost * (1 + _COST_ROUNDING):
            self.best_x = x.copy()
            self.best_cost = min(cost, self.best_cost)
        self.history.append(self.best_cost)
        h = self.history
        stalled = len(h) > _COST_WINDOW + 1 and h[-_COST_WINDOW - 1] - h[-1] < _COST_TOL
        if stalled and self.best_cost > self.floor:
            raise _StatisticalStopError
        return r


#: Solver options per registered solver name (``scipy.optimize.least_squares`` methods).
SOLVERS: dict[str, dict[str, object]] = {
    "lm": {"method": "lm"},
    "trf": {"method": "trf", "tr_solver": "exact"},
}
#: Robust losses (``scipy.optimize.least_squares``), as ``rho(z)`` of a squared residual ``z``;
#: the residuals are divided by the noise, so the loss's scale is one noise std.
LOSSES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "linear": lambda z: z,
    "soft_l1": lambda z: 2 * (np.sqrt(1 + z) - 1),
    "huber": lambda z: np.where(z <= 1, z, 2 * np.sqrt(z) - 1),
    "cauchy": np.log1p,
}


def _choose_solver(solver: str | None, loss: str) -> str:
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


class _Objective:
    """The residual a solver sees: the data rows, then the prior rows ``x / sigma`` (MAP)."""

    def __init__(self, problem: CalibrationProblem, prior_sigma: np.ndarray | None):
        self.problem = problem
        n = problem.unknowns.n
        self.prior = None
        if prior_sigma is not None:  # placement unknowns only: the device has no prior
            self.prior = np.zeros((len(prior_sigma), n))
            self.prior[np.arange(len(prior_sigma)), np.arange(len(prior_sigma))] = 1 / prior_sigma

    def residual(self, x: np.ndarray) -> np.ndarray:
        r = self.problem.residual(x)
        return r if self.prior is None else np.concatenate([r, self.prior @ x])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        J = self.problem.jacobian(x)
        return J if self.prior is None else np.vstack([J, self.prior])


class _Solution(NamedTuple):
    x: np.ndarray
    converged: bool
    message: str
    njev: int
    nfev: int


def _solve(
    objective: _Objective,
    x_start: np.ndarray,
    *,
    solver: str,
    loss: str,
    max_nfev: int,
    floor: float,
) -> _Solution:
    """Run a registered solver with the statistical stop."""
    problem = objective.problem
    n = problem.unknowns.n
    rho = LOSSES[loss]
    tracker = _CostTracker(objective.residual, x_start, floor=floor, rho=rho)
    jac_before = problem.n_jacobians
    options: dict = dict(SOLVERS[solver])
    if loss != "linear":
        options["loss"] = loss
    try:
        sol = scipy.optimize.least_squares(
            tracker,
            x_start,
            jac=objective.jacobian,
            # typical magnitude of each unknown (1 mm, 1 mrad): MINPACK's first trust region is
            # 100 such units; the default (column norms of J) makes it ~1e-5 and LM crawls
            x_scale=np.full(n, _TYPICAL_ERROR),
            max_nfev=max_nfev,
            xtol=1e-10,
            ftol=1e-10,
            gtol=1e-10,
            **options,
        )
        return _Solution(
            sol.x, int(sol.status) > 0, str(sol.message), int(sol.njev or 0), int(sol.nfev)
        )
    except _StatisticalStopError:
        message = (
            f"the cost improved by less than {_COST_TOL} over {_COST_WINDOW} evaluations "
            "(statistically insignificant)"
        )
        return _Solution(
            tracker.best_x, True, message, problem.n_jacobians - jac_before, tracker.calls
        )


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
        covariance: (k, k) covariance of ``x`` at the solution: ``s2 (J^T J)^-1`` with ``J`` the
            weighted Jacobian and ``s2`` the reduced chi-square (1 when the noise is as given).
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
    q: np.ndarray = field(repr=False)

    @property
    def unknown_names(self) -> tuple[str, ...]:
        """Names of ``x``."""
        return self.unknowns.names

    @property
    def unknown_units(self) -> tuple[str, ...]:
        """Units of ``x`` (``"m"`` or ``"rad"``)."""
        return self.unknowns.units


def _identifiable_problem(problem: CalibrationProblem) -> CalibrationProblem:
    """The problem restricted to the unknowns its weighted Jacobian identifies at the start."""
    cp = problem.unknowns
    device_cols = tuple(range(len(cp.indices), cp.n))
    keep = identifiable_columns(problem.jacobian(np.zeros(cp.n)), cp.names, required=device_cols)
    return CalibrationProblem(
        cp.restricted(keep),
        problem.measurements,
        problem.device_M_base_initial,
        noise_position=problem.noise_position,
        noise_orientation=problem.noise_orientation,
    )


#: The unknown sets of :func:`calibrate`.
_UNKNOWN_SETS = ("minimal", "identifiable")


def min_poses(n_unknowns: int, rows_per_pose: int) -> int:
    """Fewest poses whose rows can reach the unknowns' count."""
    return math.ceil(n_unknowns / rows_per_pose)


class _Statistics(NamedTuple):
    covariance: np.ndarray
    std: np.ndarray
    condition_number: float
    observability_index: float
    rms_position: float
    rms_orientation: float


def _statistics(objective: _Objective, x: np.ndarray) -> _Statistics:
    """Standard deviations, conditioning and training rms at the solution.

    The covariance is ``s2 (J^T J)^-1`` of the objective's Jacobian (with the prior rows of a MAP
    fit: the posterior), ``s2`` the reduced chi-square of the data rows.
    """
    problem = objective.problem
    J, r = objective.jacobian(x), problem.residual(x)
    kind = problem.em.kind
    dof = max(len(r) - problem.unknowns.n, 1)
    s2 = float(r @ r) / dof  # reduced chi-square: 1 when the noise model is right
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    cov = (Vt.T / sv**2) @ Vt * s2
    # the reported condition number: unit-norm columns, rounding-level ones zero (one rule)
    svs = np.linalg.svd(unit_columns(J), compute_uv=False)
    rows = r.reshape(-1, kind.dim) / problem.weights
    units = np.array(kind.residual_units)

    def rms(unit: str) -> float:
        cols = rows[:, units == unit]
        return float(np.sqrt(np.mean(cols**2))) if cols.size else float("nan")

    return _Statistics(
        covariance=cov,
        std=np.sqrt(np.diag(cov)),
        condition_number=float(svs[0] / svs[-1]),
        observability_index=float(np.exp(np.mean(np.log(sv))) / math.sqrt(len(r))),
        rms_position=rms("m"),
        rms_orientation=rms("rad"),
    )


def calibrate(
    clm: ClosedLoopModel,
    meas: Measurements,
    *,
    reflector: ArrayLike | None = None,
    noise_position: float = NOISE_POSITION,
    noise_orientation: float = NOISE_ORIENTATION,
    device_M_base: pin.SE3 | None = None,
    max_nfev: int = 50,
    solver: str | None = None,
    loss: str = "linear",
    prior: Prior | None = DEFAULT_PRIOR,
    unknowns: str = "minimal",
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
        noise_position, noise_orientation: measurement noise std [m], [rad] used as weights.
        device_M_base: initial registration; None computes it by rigid registration of the
            nominal model's predictions.
        max_nfev: limit of residual evaluations of the solver (per stage).
        solver: a name of :data:`SOLVERS`; None: ``"lm"``, or ``"trf"`` with a robust loss.
        loss: a name of :data:`LOSSES` (the scale is one noise std).
        prior: the prior of the placement parameters; None refuses data that do not identify
            every parameter (``IdentifiabilityError``), the behaviour without a prior.
        unknowns: ``"minimal"``: the analytic minimal set; ``"identifiable"``: the part of it the
            data identify at the start (:func:`prru_pin.identifiability.identifiable_columns`,
            the device directions required), the rest held at nominal (``result.unknowns.held``).

    Returns:
        The calibration result (its ``warnings`` say what to look at).

    Raises:
        MeasurementError: too few poses for the unknowns.
        IdentifiabilityError: the device registration is undetermined, or (``prior=None``) the
            poses cannot identify the set (names the unseen directions).
        ConvergenceError: a forward-kinematics solve failed during the fit.
    """
    t0 = time.perf_counter()
    chosen = _choose_solver(solver, loss)
    if unknowns not in _UNKNOWN_SETS:
        raise InvalidValueError("unknowns", unknowns, " or ".join(_UNKNOWN_SETS))
    steps = ALL_STEPS if unknowns == "identifiable" else (STEP_COMMUTING, STEP_OFFSET)
    problem = _problem(
        clm, meas, reflector, device_M_base, noise_position, noise_orientation, steps
    )
    r0 = problem.residual(np.zeros(problem.unknowns.n))
    if unknowns == "identifiable":
        problem = _identifiable_problem(problem)
    travel = _travel_note(clm, meas)
    try:
        stages = _fit(problem, chosen, loss, prior, max_nfev)
    except ConvergenceError as exc:  # the solver stepped where the loops no longer close
        raise ConvergenceError(
            f"calibration ({exc.what})",
            exc.residual,
            exc.iterations,
            exc.tolerance,
            hint=(f"{travel}; " if travel else "")
            + "the fit left the region where the robot assembles: the data do not fit the "
            "model; check the units (--units), the quaternion order, the actuator columns and "
            "the noise",
        ) from exc
    objective, x, sol, weak = stages
    result = _result(problem, objective, x, sol, weak, r0, chosen, loss, prior, t0)
    if travel:
        result = dataclasses.replace(result, warnings=(*result.warnings, travel))
    return result


def _problem(clm, meas, reflector, device_M_base, noise_position, noise_orientation, steps):
    """The calibration problem: unknowns, data, initial registration, weights."""
    kind = meas.kind if reflector is None else meas.kind.with_reflector(reflector)
    cp = calibration_parameters(build_error_model(clm, kind), steps)
    need = min_poses(cp.n, kind.dim)
    if meas.n < need:
        raise MeasurementError(
            meas.source, f"{meas.n} poses for {cp.n} unknowns: at least {need} poses are needed"
        )
    warm = WarmStarts()  # the registration's solutions start the fit's first evaluation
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


def _fit(problem: CalibrationProblem, solver: str, loss: str, prior: Prior | None, max_nfev: int):
    """ML, or MAP then ML once every direction is identified; see :func:`calibrate`."""
    cp = problem.unknowns
    n_place = len(cp.indices)
    x0 = np.zeros(cp.n)
    J0 = problem.jacobian(x0)
    # the statistical stop applies at the noise level only: 0.5 chi-square / dof above 0.25
    # (noise-free data converge far below it, by the solver's own tests)
    floor = 0.25 * max(J0.shape[0] - cp.n, 1)
    ml = _Objective(problem, None)
    if prior is None:
        check_identifiable(J0, cp.names)
        sol = _solve(ml, x0, solver=solver, loss=loss, max_nfev=max_nfev, floor=floor)
        return ml, sol.x, sol, ()
    check_device(J0, cp.names, list(range(n_place, cp.n)))
    block = cp.em.measured_block
    point = {
        f"{block.name}.{label}"
        for c, label in zip(block.components, block.labels, strict=True)
        if c < 3
    }
    sigma = prior.sigma(cp.units[:n_place], tuple(n in point for n in cp.names[:n_place]))
    if not weak_directions(J0, cp.names, sigma, n_place):
        sol = _solve(ml, x0, solver=solver, loss=loss, max_nfev=max_nfev, floor=floor)
        return ml, sol.x, sol, weak_directions(problem.jacobian(sol.x), cp.names, sigma, n_place)
    mapped = _Objective(problem, sigma)
    sol = _solve(mapped, x0, solver=solver, loss=loss, max_nfev=max_nfev, floor=floor)
    weak = weak_directions(problem.jacobian(sol.x), cp.names, sigma, n_place)
    if weak:  # the data still see some directions too little: keep the MAP point
        return mapped, sol.x, sol, weak
    # identified at the solution (e.g. a reflector off the axis it was guessed on): polish by ML
    polished = _solve(ml, sol.x, solver=solver, loss=loss, max_nfev=max_nfev, floor=floor)
    total = polished._replace(njev=sol.njev + polished.njev, nfev=sol.nfev + polished.nfev)
    return ml, polished.x, total, ()


def _result(problem, objective, x, sol, weak, r0, solver, loss, prior, t0) -> CalibrationResult:
    """The result of a fit, with its statistics and diagnostics."""
    cp, kind = problem.unknowns, problem.em.kind
    stats = _statistics(objective, x)
    ev = problem.evaluate(x)
    found = outliers(ev.residual, kind.dim, kind.residual_units)
    noise = {"m": problem.noise_position, "rad": problem.noise_orientation}
    check = check_noise(ev.residual, kind.dim, kind.residual_units, noise, cp.n, found)
    notes = warnings_of(found, check, noise, sol.converged, sol.message)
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
            cost_initial=0.5 * float(r0 @ r0),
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
        q=problem.configurations,
    )


def calibrate_conventional(
    clm: ClosedLoopModel, meas: Measurements, *, max_nfev: int = 200
) -> ConventionalResult:
    """Calibrate the conventional (IK-based, ideal-joint) model from pose measurements.

    The registration starts from the same rigid registration as :func:`calibrate` and is refined
    with the conventional parameters (:func:`prru_pin.conventional.identify_conventional`).

    Raises:
        MeasurementError: readings that are not poses (the IK residual needs the orientation).
    """
    frames = [meas.kind.measured_frame(v) for v in meas.values]
    if any(f is None for f in frames):
        raise MeasurementError(
            meas.source,
            "the conventional model is identified from the inverse kinematics of measured poses: "
            f"it needs pose readings, with the columns {', '.join(PoseMeasurement.columns)} "
            f"(this data holds {meas.kind.name} readings: use --model cmc for them)",
        )
    device_M_base = initial_registration(clm, meas)
    cm = build_conventional_model(clm)
    return identify_conventional(
        cm, meas.actuators, frames, device_M_base_initial=device_M_base, max_nfev=max_nfev
    )


__all__ = [
    "DEFAULT_PRIOR",
    "LOSSES",
    "SOLVERS",
    "CalibrationParameters",
    "CalibrationProblem",
    "CalibrationResult",
    "Evaluation",
    "calibrate",
    "calibrate_conventional",
    "calibration_parameters",
    "min_poses",
]
