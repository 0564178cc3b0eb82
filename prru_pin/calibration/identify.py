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
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import scipy.optimize
from numpy.typing import ArrayLike

from ..conventional import ConventionalResult, build_conventional_model, identify_conventional
from ..conventions import DEVICE_PARAMETERS
from ..error_model import ErrorModel, build_error_model, chain_exp, twist_jacobian
from ..exceptions import InvalidValueError, MeasurementError
from ..identifiability import (
    MinimalParameters,
    RemovedParameter,
    base_frame_directions,
    check_identifiable,
    identifiable_columns,
    minimal_parameters,
    remove_directions,
)
from ..kinematics import ForwardKinematics, solve_forward_kinematics
from ..measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements, PoseMeasurement
from ..model import ClosedLoopModel
from ..results import FitSummary
from .registration import initial_registration

#: Typical magnitude of an unknown (1 mm, 1 mrad): the solvers' ``x_scale``.
_TYPICAL_ERROR = 1e-3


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


def calibration_parameters(em: ErrorModel) -> CalibrationParameters:
    """The minimal set with the base frame handed over to the device registration.

    The base-frame direction ``c`` (a left factor ``exp(c)`` of every root placement) is reduced
    modulo the analytic null space and pivoted out of the minimal set, as in step 2 of the
    derivation.
    """
    minimal = minimal_parameters(em)
    indices, removed = remove_directions(
        minimal, base_frame_directions(em), "{label}: absorbed by the device registration"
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
    device twist. Forward kinematics is warm-started from the previous evaluation.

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
    ):
        self.unknowns, self.em, self.measurements = unknowns, unknowns.em, measurements
        self.device_M_base_initial = device_M_base_initial
        self.noise_position, self.noise_orientation = noise_position, noise_orientation
        self.weights = self.em.kind.weights(noise_position, noise_orientation)
        self.n_jacobians = 0
        self._q: list[np.ndarray] | None = None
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
        fks, res = [], []
        for k, a in enumerate(self.measurements.actuators):
            fk = solve_forward_kinematics(clm, a, clm.q_home if self._q is None else self._q[k])
            fks.append(fk)
            res.append(kind.residual(dMb * fk.oMplatform, values[k]) * self.weights)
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
            np.vstack([twist_jacobian(self.em, ev.model, fk.q) for fk in ev.solutions]),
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

    def __init__(self, fun: Callable[[np.ndarray], np.ndarray], floor: float):
        self.fun = fun
        self.floor = floor  # below it the fit is not at the noise level yet: let the solver finish
        self.calls = 0
        self.best_x: np.ndarray | None = None
        self.best_cost = np.inf
        self.history: list[float] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        r = self.fun(x)
        self.calls += 1
        cost = 0.5 * float(r @ r)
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


def _solve(problem: CalibrationProblem, solver: str, max_nfev: int, floor: float):
    """Run a registered solver with the statistical stop; returns (x, converged, message, njev,
    nfev)."""
    if solver not in SOLVERS:
        raise InvalidValueError("solver", solver, " or ".join(SOLVERS))
    n = problem.unknowns.n
    tracker = _CostTracker(problem.residual, floor=floor)
    try:
        sol = scipy.optimize.least_squares(
            tracker,
            np.zeros(n),
            jac=problem.jacobian,
            # typical magnitude of each unknown (1 mm, 1 mrad): MINPACK's first trust region is
            # 100 such units; the default (column norms of J) makes it ~1e-5 and LM crawls
            x_scale=np.full(n, _TYPICAL_ERROR),
            max_nfev=max_nfev,
            xtol=1e-10,
            ftol=1e-10,
            gtol=1e-10,
            **SOLVERS[solver],
        )
        return sol.x, int(sol.status) > 0, str(sol.message), int(sol.njev or 0), int(sol.nfev)
    except _StatisticalStopError:
        message = (
            f"the cost improved by less than {_COST_TOL} over {_COST_WINDOW} evaluations "
            "(statistically insignificant)"
        )
        return tracker.best_x, True, message, problem.n_jacobians, tracker.calls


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


def _statistics(problem: CalibrationProblem, x: np.ndarray) -> _Statistics:
    """Standard deviations, conditioning and training rms at the solution."""
    J, r = problem.jacobian(x), problem.residual(x)
    kind = problem.em.kind
    dof = max(len(r) - problem.unknowns.n, 1)
    s2 = float(r @ r) / dof  # reduced chi-square: 1 when the noise model is right
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    cov = (Vt.T / sv**2) @ Vt * s2
    svs = np.linalg.svd(J / np.linalg.norm(J, axis=0), compute_uv=False)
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
    solver: str = "lm",
    unknowns: str = "minimal",
) -> CalibrationResult:
    """Identify the minimal CMC parameters and the device registration from measurements.

    Args:
        clm: the nominal model.
        meas: measurements (device frame), of any registered kind.
        reflector: (3,) [m] nominal reflector point in the measured frame (kinds of a point);
            default the one ``meas.kind`` carries.
        noise_position, noise_orientation: measurement noise std [m], [rad] used as weights.
        device_M_base: initial registration; None computes it by rigid registration of the
            nominal model's predictions.
        max_nfev: limit of residual evaluations of the solver.
        solver: a name of :data:`SOLVERS`.
        unknowns: ``"minimal"``: the analytic minimal set (refused when the data do not identify
            all of it); ``"identifiable"``: the part of it the data identify at the start
            (:func:`prru_pin.identifiability.identifiable_columns` of the weighted Jacobian, the
            device directions required), the rest held at nominal and listed in
            ``result.unknowns.held``.

    Returns:
        The calibration result.

    Raises:
        MeasurementError: too few poses for the unknowns.
        IdentifiabilityError: the poses cannot identify the set (names the unseen directions).
        ConvergenceError: a forward-kinematics solve failed during the fit.
    """
    t0 = time.perf_counter()
    kind = meas.kind if reflector is None else meas.kind.with_reflector(reflector)
    cp = calibration_parameters(build_error_model(clm, kind))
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
        )
    problem = CalibrationProblem(
        cp,
        meas,
        device_M_base,
        noise_position=noise_position,
        noise_orientation=noise_orientation,
    )
    if unknowns not in _UNKNOWN_SETS:
        raise InvalidValueError("unknowns", unknowns, " or ".join(_UNKNOWN_SETS))
    r0 = problem.residual(np.zeros(cp.n))
    if unknowns == "identifiable":
        problem = _identifiable_problem(problem)
        cp = problem.unknowns
    x0 = np.zeros(cp.n)
    check_identifiable(problem.jacobian(x0), cp.names)
    # the statistical stop applies at the noise level only: 0.5 chi-square / dof above 0.25
    # (noise-free data converge far below it, by the solver's own tests)
    floor = 0.25 * max(len(r0) - cp.n, 1)
    x, converged, message, njev, nfev = _solve(problem, solver, max_nfev, floor)
    stats = _statistics(problem, x)
    ev = problem.evaluate(x)
    return CalibrationResult(
        params=ev.params,
        model=ev.model,
        device_M_base=ev.device_M_base,
        device_M_base_initial=device_M_base,
        unknowns=cp,
        x=x,
        std=stats.std,
        covariance=stats.covariance,
        fit=FitSummary(
            iterations=njev,
            nfev=nfev,
            cost_initial=0.5 * float(r0 @ r0),
            cost_final=0.5 * float(ev.residual @ ev.residual),
            converged=converged,
            message=message,
            seconds=time.perf_counter() - t0,
        ),
        condition_number=stats.condition_number,
        observability_index=stats.observability_index,
        rms_position=stats.rms_position,
        rms_orientation=stats.rms_orientation,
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
