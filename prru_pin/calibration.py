"""Calibration with the CMC error model: registration, identification, validation, compensation.

Frames: measurements are in the measuring device's frame ``device`` (a laser tracker standing
somewhere); ``device_M_base`` places the robot's ``base`` in it. It is unknown: a rigid registration
of the nominal model's predicted positions gives the first guess, then it is refined together with
the minimal error parameters. Because a common left factor of all root placements equals a change
of ``device_M_base``, the 6 base-frame directions are removed from the minimal set (the calibrated
model keeps its base frame where those 6 parameters leave it: at nominal), so the identified
unknowns are ``n_min - 6`` placement parameters plus the 6 of the device registration.

Residuals: pose measurements give ``log6(oMpred^-1 oMmeasured)`` (local twist of the predicted
measured frame, linear [m] then angular [rad]); position measurements give the point difference in
``base`` [m]. Each is divided by its measurement noise standard deviation.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import scipy.optimize

from .error_model import ErrorModel, build_error_model, chain_exp, identification_jacobian
from .exceptions import InvalidValueError, MeasurementError
from .identifiability import (
    MinimalParameters,
    RemovedParameter,
    base_frame_directions,
    check_identifiable,
    minimal_parameters,
    remove_directions,
)
from .io import Measurements
from .kinematics import (
    DEFAULT_TASK,
    POSE_COMPONENTS,
    ForwardKinematics,
    pose_components,
    sample_workspace,
    solve_forward_kinematics,
    solve_inverse_kinematics,
)
from .model import ClosedLoopModel

#: Default measurement noise of a laser tracker: 10 um per axis, 20 urad per axis.
NOISE_POSITION = 10e-6
NOISE_ORIENTATION = 20e-6
#: Default error magnitudes of a simulated robot: every placement component ~N(0, sigma).
ERROR_POSITION = 1e-3
ERROR_ORIENTATION = 1e-3
DEVICE_BLOCK = "device"
_TYPICAL_ERROR = 1e-3
_TWIST = ("vx", "vy", "vz", "wx", "wy", "wz")


# --------------------------------------------------------------------------------------------
# Parameter set of a calibration: minimal placement parameters + device registration
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CalibrationParameters:
    """The unknowns of a calibration.

    Attributes:
        em: the complete error model.
        minimal: its minimal set (base frame included).
        indices: (k,) indices into the full parameter vector that are identified.
        removed_base: the 6 minimal parameters given up to the device registration, with why.
        names, units: of the identified unknowns: ``indices`` then ``device.vx .. device.wz``.
    """

    em: ErrorModel
    minimal: MinimalParameters
    indices: np.ndarray
    removed_base: tuple[RemovedParameter, ...]
    names: tuple[str, ...]
    units: tuple[str, ...]

    @property
    def n(self) -> int:
        """Number of identified unknowns (placement parameters + 6)."""
        return len(self.indices) + 6

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full parameter vector (em.n,) and device twist (6,) of an unknown vector (n,)."""
        full = np.zeros(self.em.n)
        full[self.indices] = x[:-6]
        return full, x[-6:]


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
    names = em.names
    dev_names = tuple(f"{DEVICE_BLOCK}.{c}" for c in _TWIST)
    return CalibrationParameters(
        em=em,
        minimal=minimal,
        indices=indices,
        removed_base=removed,
        names=tuple(names[i] for i in indices) + dev_names,
        units=tuple(em.units[i] for i in indices) + ("m",) * 3 + ("rad",) * 3,
    )


# --------------------------------------------------------------------------------------------
# Rigid registration
# --------------------------------------------------------------------------------------------
def register_points(points_base: np.ndarray, points_device: np.ndarray) -> pin.SE3:
    """Least-squares rigid transform ``device_M_base`` with ``p_device ≈ device_M_base * p_base``.

    Kabsch / Umeyama without scale, SVD-based (proper rotation enforced).

    Args:
        points_base: (m, 3) [m] points in ``base``.
        points_device: (m, 3) [m] the same points measured in ``device``.

    Returns:
        device_M_base.

    Raises:
        MeasurementError: fewer than 3 points or (near) collinear points.
    """
    a = np.asarray(points_base, dtype=float)
    b = np.asarray(points_device, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 3:
        raise MeasurementError(
            "registration", f"needs >= 3 matching points, got {a.shape} and {b.shape}"
        )
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    H = (a - ca).T @ (b - cb)
    U, s, Vt = np.linalg.svd(H)
    if s[1] < 1e-9 * max(s[0], 1e-300):
        raise MeasurementError(
            "registration", "the measured points are collinear: the frame is undetermined"
        )
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T
    return pin.SE3(R, cb - R @ ca)


# --------------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Simulation:
    """A simulated calibration experiment.

    Attributes:
        measurements: the noisy measurements (device frame).
        params_true: (n,) [m, rad] the true robot's full error parameters.
        device_M_base: the true placement of ``base`` in the device frame.
        truth: the true robot's model.
        em: the error model the truth was built with.
        q_true: (m, nq) the true configurations.
        poses_true_device: (m, 7) noise-free measured poses (xyz + quaternion xyzw) or (m, 3).
    """

    measurements: Measurements
    params_true: np.ndarray
    device_M_base: pin.SE3
    truth: ClosedLoopModel
    em: ErrorModel
    q_true: np.ndarray
    poses_true_device: np.ndarray


def random_device_placement(rng: np.random.Generator) -> pin.SE3:
    """A laser-tracker placement 1.5-3 m away from the base, any heading, a few degrees of tilt."""
    heading = rng.uniform(-math.pi, math.pi)
    distance = rng.uniform(1.5, 3.0)
    R = pin.rpy.rpyToMatrix(*rng.normal(0, 0.05, 2), rng.uniform(-math.pi, math.pi))
    base_in_device = np.array(
        [distance * math.cos(heading), distance * math.sin(heading), rng.uniform(-0.5, 0.5)]
    )
    return pin.SE3(R, base_in_device)


def random_errors(
    em: ErrorModel, rng: np.random.Generator, sigma_position: float, sigma_orientation: float
) -> np.ndarray:
    """(n,) full error vector with every linear component ~N(0, sigma_position) [m] and every
    angular one ~N(0, sigma_orientation) [rad]."""
    sig = np.array([sigma_position if u == "m" else sigma_orientation for u in em.units])
    return rng.normal(0.0, 1.0, em.n) * sig


def simulate(
    clm: ClosedLoopModel,
    n_poses: int = 100,
    *,
    seed: int = 0,
    measure: str = "pose",
    error_position: float = ERROR_POSITION,
    error_orientation: float = ERROR_ORIENTATION,
    noise_position: float = NOISE_POSITION,
    noise_orientation: float = NOISE_ORIENTATION,
    device_M_base: pin.SE3 | None = None,
    reflector: np.ndarray | None = None,
    params_true: np.ndarray | None = None,
    actuators: np.ndarray | None = None,
    truth: ClosedLoopModel | None = None,
) -> Simulation:
    """Simulate measurements of a true robot = nominal + random errors on every placement.

    Args:
        clm: the nominal model.
        n_poses: number of poses (ignored when ``actuators`` is given).
        seed: seed of every random draw.
        measure: ``"pose"`` or ``"position"``.
        error_position, error_orientation: std of every linear [m] / angular [rad] error component.
        noise_position: std of the position noise per axis [m].
        noise_orientation: std of the orientation noise per axis [rad] (local rotation vector).
        device_M_base: base in the device frame; None draws a random tracker placement.
        reflector: (3,) [m] reflector point in the measured frame (position measure).
        params_true: (n,) use these errors instead of drawing them.
        actuators: (m, n_act) use these actuator positions instead of sampling the workspace.
        truth: measure this true robot instead (``params_true`` is then only recorded; e.g. a
            pose-measure truth measured with a position reflector).

    Returns:
        The simulation, measurements included.
    """
    rng = np.random.default_rng(seed)
    em = build_error_model(clm, measure, reflector=reflector)
    if truth is None:
        if params_true is None:
            params_true = random_errors(em, rng, error_position, error_orientation)
        truth = em.apply(params_true)
    elif params_true is None:
        params_true = np.full(em.n, np.nan)  # unknown: the caller built the truth
    dMb = random_device_placement(rng) if device_M_base is None else device_M_base
    if actuators is None:
        actuators = sample_workspace(clm, n_poses, seed=seed + 1).actuators
    actuators = np.atleast_2d(np.asarray(actuators, dtype=float))
    qs, clean, pos, quat = [], [], [], []
    for fk in forward_all(truth, actuators):
        qs.append(fk.q)
        dMm = dMb * fk.oMplatform
        if measure == "pose":
            clean.append(pin.SE3ToXYZQUAT(dMm))
            noisy = pin.SE3(
                dMm.rotation @ pin.exp3(rng.normal(0, noise_orientation, 3)),
                dMm.translation + rng.normal(0, noise_position, 3),
            )
            xyzq = pin.SE3ToXYZQUAT(noisy)
            pos.append(xyzq[:3])
            quat.append(xyzq[3:])
        else:
            p = dMm.act(em.reflector)
            clean.append(p)
            pos.append(p + rng.normal(0, noise_position, 3))
    meas = Measurements(
        actuators=actuators.copy(),
        positions=np.array(pos),
        quaternions=np.array(quat) if measure == "pose" else None,
        source=f"simulation(seed={seed})",
    )
    return Simulation(meas, params_true, dMb, truth, em, np.array(qs), np.array(clean))


# --------------------------------------------------------------------------------------------
# Identification
# --------------------------------------------------------------------------------------------
@dataclass
class CalibrationResult:
    """Result of a CMC calibration.

    Attributes:
        params: (n,) [m, rad] identified full error parameters (zeros outside the identified set).
        model: the calibrated model (``em.apply(params)``).
        device_M_base: identified placement of ``base`` in the device frame.
        unknowns: the identified parameter set.
        x: (k,) identified unknowns (placement parameters then device twist relative to the
            initial registration).
        std: (k,) their standard deviations from the covariance (noise-weighted), same units.
        iterations: Jacobian evaluations of Levenberg-Marquardt; nfev: residual evaluations.
        converged: False when the evaluation limit stopped the fit; message: why it stopped.
        cost_initial, cost_final: 0.5 * sum of squared weighted residuals.
        condition_number: of the weighted Jacobian with unit-norm columns at the solution.
        observability_index: O1 = (prod sigma_i)^(1/k) / sqrt(rows) of the weighted Jacobian.
        rms_position, rms_orientation: training residual rms per axis [m], [rad].
        seconds: wall time of the identification.
        device_M_base_initial: the rigid-registration first guess.
    """

    params: np.ndarray
    model: ClosedLoopModel
    device_M_base: pin.SE3
    unknowns: CalibrationParameters
    x: np.ndarray
    std: np.ndarray
    iterations: int
    nfev: int
    cost_initial: float
    cost_final: float
    condition_number: float
    observability_index: float
    rms_position: float
    rms_orientation: float
    seconds: float
    device_M_base_initial: pin.SE3
    converged: bool
    message: str
    q: np.ndarray = field(repr=False)


class _Problem:
    """Residuals and analytic Jacobian of a calibration, with FK warm starts between calls."""

    def __init__(
        self, cp: CalibrationParameters, meas: Measurements, dMb0: pin.SE3, sigma_p, sigma_o
    ):
        self.cp, self.em, self.meas = cp, cp.em, meas
        self.dMb0 = dMb0
        self.pose = meas.measure == "pose"
        self.w = _noise_weights(meas.measure, sigma_p, sigma_o)
        self.q = None
        self.n_jacobians = 0
        self.meas_dev = meas.poses() if self.pose else meas.positions
        self._cache_x = None
        self._jac_x = self._jac = None

    def _evaluate(self, x: np.ndarray):
        if self._cache_x is not None and np.array_equal(x, self._cache_x):
            return self._cache
        full, xi = self.cp.split(x)
        clm = self.em.apply(full)
        dMb = self.dMb0 * pin.exp6(xi)
        bMd = dMb.inverse()
        q_new, res, parts = [], [], []
        for k, a in enumerate(self.meas.actuators):
            guess = None if self.q is None else self.q[k]
            fk = solve_forward_kinematics(clm, a, guess if guess is not None else clm.q_home)
            q_new.append(fk.q)
            if self.pose:
                meas_base = bMd * self.meas_dev[k]
                E = fk.oMplatform.actInv(meas_base)
                res.append(pin.log6(E).vector * self.w)
                parts.append((fk, meas_base, E))
            else:
                meas_base = bMd.act(self.meas_dev[k])
                pred = fk.oMplatform.act(self.em.reflector)
                res.append((meas_base - pred) * self.w)
                parts.append((fk, meas_base, None))
        self.q = np.array(q_new)
        self._cache_x = x.copy()
        self._cache = (clm, full, xi, np.concatenate(res), parts)
        return self._cache

    def residual(self, x: np.ndarray) -> np.ndarray:
        return self._evaluate(x)[3]

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        if self._jac_x is not None and np.array_equal(x, self._jac_x):
            # MINPACK's first request repeats calibrate's rank check at x0; a copy, because
            # solvers may factor the returned array in place
            return self._jac.copy()
        self.n_jacobians += 1
        clm, full, xi, _, parts = self._evaluate(x)
        # d(placement)/d(params) at params != 0: one block-diagonal Jexp6 product for all poses
        J_all = chain_exp(
            self.em,
            full,
            np.vstack([identification_jacobian(self.em, clm, fk.q) for fk, _, _ in parts]),
        )[:, self.cp.indices]
        Jexp_dev = pin.Jexp6(xi)
        m = self.em.n_measure
        rows = []
        for k, (_, meas_base, E) in enumerate(parts):
            J = J_all[m * k : m * k + m]
            if self.pose:
                # r = log6(E), E = pred^-1 meas_base: pred -> pred exp(nu) gives -Jlog6 Ad(E^-1) nu;
                # device: dMb -> dMb exp(xi) moves meas_base to exp(-xi) meas_base
                Jl = pin.Jlog6(E)
                J_par = -Jl @ E.inverse().action @ J
                J_dev = -Jl @ meas_base.inverse().action
            else:
                J_par = -J
                J_dev = -np.hstack([np.eye(3), -pin.skew(meas_base)])
            rows.append(np.hstack([J_par, J_dev @ Jexp_dev]) * self.w[:, None])
        self._jac_x, self._jac = x.copy(), np.vstack(rows)
        return self._jac.copy()


#: Stop when the best cost (0.5 chi-square) improved by less than this over the last evaluations:
#: a chi-square change below 1 is no significant improvement (1 sigma along one direction).
#: MINPACK's relative tests alone let LM creep for hundreds of evaluations along the weakly
#: identified, curved valleys of position-only data, and held-out errors grow meanwhile
#: (measured: 6.4 um after 10 evaluations, 7.1 um after 222; see README).
_COST_TOL = 0.5
_COST_WINDOW = 4
#: Relative difference of two costs that is rounding: 600 residuals summed in float64.
_COST_ROUNDING = 1e-10


class _StatisticalStopError(Exception):
    """Raised by :class:`_CostTracker` to end the fit."""


class _CostTracker:
    """Residual wrapper that remembers the best point and ends a statistically finished fit."""

    def __init__(self, fun, floor: float):
        self.fun = fun
        self.floor = floor  # below it the fit is not at the noise level yet: let MINPACK finish
        self.calls = 0
        self.best_x = None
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


def _noise_weights(measure: str, sigma_position: float, sigma_orientation: float) -> np.ndarray:
    """(6,) or (3,) residual weights 1/sigma of one pose or point [1/m, 1/rad]."""
    w = np.r_[np.full(3, 1 / sigma_position), np.full(3, 1 / sigma_orientation)]
    return w if measure == "pose" else w[:3]


def min_poses(n_unknowns: int, measure: str) -> int:
    """Fewest poses whose rows can reach the unknowns' count (rows per pose: 6 or 3)."""
    return math.ceil(n_unknowns / (6 if measure == "pose" else 3))


def calibrate(
    clm: ClosedLoopModel,
    meas: Measurements,
    *,
    reflector: np.ndarray | None = None,
    noise_position: float = NOISE_POSITION,
    noise_orientation: float = NOISE_ORIENTATION,
    device_M_base: pin.SE3 | None = None,
    max_nfev: int = 50,
) -> CalibrationResult:
    """Identify the minimal CMC parameters and the device registration from measurements.

    Args:
        clm: the nominal model.
        meas: measurements (device frame); pose or position according to their columns.
        reflector: (3,) [m] nominal reflector point in the measured frame (position measure).
        noise_position, noise_orientation: measurement noise std [m], [rad] used as weights.
        device_M_base: initial registration; None computes it by rigid registration of the
            nominal model's predicted positions.
        max_nfev: limit of residual evaluations of Levenberg-Marquardt.

    Returns:
        The calibration result.

    Raises:
        MeasurementError: too few poses for the unknowns.
        IdentifiabilityError: the poses cannot identify the set (names the unseen directions).
        ConvergenceError: a forward-kinematics solve failed during the fit.
    """
    t0 = time.perf_counter()
    em = build_error_model(clm, meas.measure, reflector=reflector)
    cp = calibration_parameters(em)
    need = min_poses(cp.n, meas.measure)
    if meas.n < need:
        raise MeasurementError(
            meas.source, f"{meas.n} poses for {cp.n} unknowns: at least {need} poses are needed"
        )
    dMb0 = (
        initial_registration(
            clm,
            meas,
            reflector=em.reflector,
            noise_position=noise_position,
            noise_orientation=noise_orientation,
        )
        if device_M_base is None
        else device_M_base
    )
    problem = _Problem(cp, meas, dMb0, noise_position, noise_orientation)
    x0 = np.zeros(cp.n)
    r0 = problem.residual(x0)
    J0 = problem.jacobian(x0)
    check_identifiable(J0, cp.names)
    # the rule applies at the noise level only: 0.5 chi-square / dof above 0.25 (noise-free data
    # converge far below it, by MINPACK's own tests)
    tracker = _CostTracker(problem.residual, floor=0.25 * max(len(r0) - cp.n, 1))
    try:
        sol = scipy.optimize.least_squares(
            tracker,
            x0,
            jac=problem.jacobian,
            method="lm",
            # typical magnitude of each unknown (1 mm, 1 mrad): MINPACK's first trust region is
            # 100 such units; the default (column norms of J) makes it ~1e-5 and LM crawls
            x_scale=np.full(cp.n, _TYPICAL_ERROR),
            max_nfev=max_nfev,
            xtol=1e-10,
            ftol=1e-10,
            gtol=1e-10,
        )
        x, status, message = sol.x, int(sol.status), str(sol.message)
        njev, nfev = int(sol.njev or 0), int(sol.nfev)
    except _StatisticalStopError:
        x, status = tracker.best_x, 5
        message = (
            f"the cost improved by less than {_COST_TOL} over {_COST_WINDOW} evaluations "
            "(statistically insignificant)"
        )
        njev, nfev = problem.n_jacobians, tracker.calls
    J = problem.jacobian(x)
    r = problem.residual(x)
    full, xi = cp.split(x)
    model = problem._evaluate(x)[0]
    dof = max(len(r) - cp.n, 1)
    s2 = float(r @ r) / dof  # reduced chi-square: 1 when the noise model is right
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    cov = (Vt.T / sv**2) @ Vt * s2
    std = np.sqrt(np.diag(cov))
    scaled = J / np.linalg.norm(J, axis=0)
    svs = np.linalg.svd(scaled, compute_uv=False)
    rows = r.reshape(meas.n, -1) / problem.w
    seconds = time.perf_counter() - t0
    return CalibrationResult(
        params=full,
        model=model,
        device_M_base=dMb0 * pin.exp6(xi),
        unknowns=cp,
        x=x,
        std=std,
        iterations=njev,
        nfev=nfev,
        converged=status > 0,
        message=message,
        cost_initial=0.5 * float(r0 @ r0),
        cost_final=0.5 * float(r @ r),
        condition_number=float(svs[0] / svs[-1]),
        observability_index=float(np.exp(np.mean(np.log(sv))) / math.sqrt(len(r))),
        rms_position=float(np.sqrt(np.mean(rows[:, :3] ** 2))),
        rms_orientation=float(np.sqrt(np.mean(rows[:, 3:] ** 2)))
        if meas.measure == "pose"
        else float("nan"),
        seconds=seconds,
        device_M_base_initial=dMb0,
        q=problem.q.copy(),
    )


def initial_registration(
    clm: ClosedLoopModel,
    meas: Measurements,
    *,
    reflector: np.ndarray | None = None,
    noise_position: float = NOISE_POSITION,
    noise_orientation: float = NOISE_ORIENTATION,
) -> pin.SE3:
    """Rigid registration ``device_M_base`` of a model's predictions to the measurements.

    Points: Kabsch (the least-squares optimum for positions). Poses: Kabsch, then Gauss-Newton on
    the noise-weighted pose residuals ``log6(pred^-1 base_M_device meas)`` of the 6 registration
    parameters alone (the model's forward kinematics is computed once). One measured pose fixes
    the frame, so pose data whose points cannot be registered (fewer than 3, or collinear) start
    from the first pose, ``meas_0 * pred_0^-1``, instead.

    Raises:
        MeasurementError: position data with fewer than 3 or collinear points.
    """
    point = np.zeros(3) if reflector is None else np.asarray(reflector, dtype=float)
    fks = forward_all(clm, meas.actuators)
    points = np.array([fk.oMplatform.act(point) for fk in fks])
    if meas.quaternions is None:
        return register_points(points, meas.positions)
    poses = meas.poses()
    try:
        dMb = register_points(points, meas.positions)
    except MeasurementError:
        dMb = poses[0] * fks[0].oMplatform.inverse()
    w = _noise_weights("pose", noise_position, noise_orientation)
    for _ in range(20):
        bMd = dMb.inverse()
        res, jac = [], []
        for fk, m in zip(fks, poses, strict=True):
            meas_base = bMd * m
            E = fk.oMplatform.actInv(meas_base)
            res.append(pin.log6(E).vector * w)
            jac.append(-pin.Jlog6(E) @ meas_base.inverse().action * w[:, None])
        step = np.linalg.lstsq(np.vstack(jac), -np.concatenate(res), rcond=None)[0]
        dMb = dMb * pin.exp6(step)
        if np.abs(step).max() < 1e-12:
            break
    return dMb


def forward_all(clm: ClosedLoopModel, actuators: np.ndarray) -> list[ForwardKinematics]:
    """Forward kinematics of every actuator row, each warm-started from the previous solution."""
    out, q = [], None
    for a in np.atleast_2d(actuators):
        fk = solve_forward_kinematics(clm, a, q if q is not None else clm.q_home)
        out.append(fk)
        q = fk.q
    return out


# --------------------------------------------------------------------------------------------
# Reports (plain data for JSON)
# --------------------------------------------------------------------------------------------
def pose_payload(aMb: pin.SE3) -> dict:
    """Position, quaternion xyzw, roll-pitch-yaw and rotation vector of a transform."""
    xyzq = pin.SE3ToXYZQUAT(aMb)
    return {
        "position": xyzq[:3].tolist(),
        "quaternion_xyzw": xyzq[3:].tolist(),
        "rpy": pin.rpy.matrixToRpy(aMb.rotation).tolist(),
        "rotation_vector": pin.log3(aMb.rotation).tolist(),
    }


def truth_payload(sim: Simulation) -> dict:
    """The true robot of a simulation: full parameters by name, device frame, reflector."""
    em = sim.em
    return {
        "measure": em.measure,
        "parameters": {n: float(v) for n, v in zip(em.names, sim.params_true, strict=True)},
        "units": dict(zip(em.names, em.units, strict=True)),
        "parameter_convention": "M_j -> M_j exp(d_j), d_j = (vx, vy, vz [m], wx, wy, wz [rad]) in "
        "the placement's local frame; point blocks translate the measured frame [m]",
        "device_frame": {"base_in_device": pose_payload(sim.device_M_base)},
        "reflector": em.reflector.tolist(),
    }


def report_payload(result: CalibrationResult, meas: Measurements) -> dict:
    """Plain-data report of a CMC calibration (for JSON)."""
    cp = result.unknowns
    train = pose_errors(
        result.model,
        meas.actuators,
        measured_array(meas),
        result.device_M_base,
        reflector=cp.em.reflector,
    )
    return {
        "model": "cmc",
        "measure": meas.measure,
        "poses": meas.n,
        "n_unknowns": cp.n,
        "n_minimal_with_base": cp.minimal.n,
        "parameters": [
            {"name": n, "value": float(v), "std": float(s), "unit": u}
            for n, v, s, u in zip(cp.names, result.x, result.std, cp.units, strict=True)
        ],
        "removed_for_device_frame": [{"name": r.name, "reason": r.reason} for r in cp.removed_base],
        "device_frame": {
            "base_in_device": pose_payload(result.device_M_base),
            "initial_registration": pose_payload(result.device_M_base_initial),
        },
        "iterations": result.iterations,
        "nfev": result.nfev,
        "converged": result.converged,
        "stop_reason": result.message,
        "cost_initial": result.cost_initial,
        "cost_final": result.cost_final,
        "condition_number": result.condition_number,
        "observability_index": result.observability_index,
        "rms_position": result.rms_position,
        "rms_orientation": result.rms_orientation,
        "seconds": result.seconds,
        "training_errors": train.summary(),
    }


def calibrate_conventional(clm: ClosedLoopModel, meas: Measurements, *, max_nfev: int = 200):
    """Calibrate the conventional (IK-based, ideal-joint) model from pose measurements.

    The registration starts from the same rigid registration as :func:`calibrate` and is refined
    with the conventional parameters (:func:`prru_pin.conventional.identify_conventional`).

    Returns:
        :class:`prru_pin.conventional.ConventionalResult` (``.model``, ``.device_M_base``, ...).

    Raises:
        MeasurementError: position-only data (the IK residual needs the measured orientation).
    """
    from .conventional import build_conventional_model, identify_conventional

    if meas.quaternions is None:
        raise MeasurementError(
            meas.source,
            "the conventional model is identified from the inverse kinematics of measured poses: "
            "it needs the qx, qy, qz, qw columns (use --model cmc for position-only data)",
        )
    dMb0 = initial_registration(clm, meas)
    cm = build_conventional_model(clm)
    return identify_conventional(cm, meas.actuators, meas.poses(), dMb0, max_nfev=max_nfev)


def conventional_report_payload(result, meas: Measurements) -> dict:
    """Plain-data report of a conventional calibration (for JSON)."""
    train = pose_errors(result.model, meas.actuators, measured_array(meas), result.device_M_base)
    return {
        "model": "conventional",
        "measure": meas.measure,
        "poses": meas.n,
        "n_unknowns": len(result.identified),
        "identified": list(result.identified),
        "fixed_at_nominal": list(result.fixed),
        "parameters": {n: float(v) for n, v in zip(result.names, result.theta, strict=True)},
        "device_frame": {"base_in_device": pose_payload(result.device_M_base)},
        "iterations": result.iterations,
        "nfev": result.function_evaluations,
        "cost_initial": result.initial_cost,
        "cost_final": result.final_cost,
        "rms_actuator_residual": result.rms_residual,
        "success": result.success,
        "seconds": result.seconds,
        "rms_constraint_residual": result.rms_constraint,
        "training_errors": train.summary(),
    }


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PoseErrors:
    """Per-pose errors of a model against measured (or true) poses, in the device frame.

    Attributes:
        position: (m,) [m] distance between predicted and measured point.
        orientation: (m,) [rad] rotation angle between predicted and measured orientation
            (NaN for position-only data).
    """

    position: np.ndarray
    orientation: np.ndarray

    def summary(self) -> dict[str, float]:
        """Mean and max of each error [m], [rad]."""
        o = self.orientation
        has_o = o.size and np.isfinite(o).all()
        return {
            "mean_position": float(np.mean(self.position)),
            "max_position": float(np.max(self.position)),
            "mean_orientation": float(np.mean(o)) if has_o else float("nan"),
            "max_orientation": float(np.max(o)) if has_o else float("nan"),
        }


def pose_errors(
    clm: ClosedLoopModel,
    actuators: np.ndarray,
    measured: np.ndarray,
    device_M_base: pin.SE3,
    *,
    reflector: np.ndarray | None = None,
) -> PoseErrors:
    """Errors of a model's predictions against measurements in the device frame.

    Args:
        clm: the model.
        actuators: (m, n_act) [m or rad].
        measured: (m, 7) xyz + quaternion xyzw, or (m, 3) points, in the device frame.
        device_M_base: the model's base in the device frame.
        reflector: (3,) [m] reflector point in the measured frame (points).
    """
    point = np.zeros(3) if reflector is None else np.asarray(reflector, dtype=float)
    measured = np.atleast_2d(measured)
    pos, ori = [], []
    for fk, m in zip(forward_all(clm, actuators), measured, strict=True):
        dMm = device_M_base * fk.oMplatform
        if measured.shape[1] == 7:
            meas = pin.XYZQUATToSE3(m)
            pos.append(np.linalg.norm(dMm.translation - meas.translation))
            ori.append(np.linalg.norm(pin.log3(dMm.rotation.T @ meas.rotation)))
        else:
            pos.append(np.linalg.norm(dMm.act(point) - m))
            ori.append(np.nan)
    return PoseErrors(np.array(pos), np.array(ori))


def measured_array(meas: Measurements) -> np.ndarray:
    """(m, 7) xyz + quaternion xyzw or (m, 3) points of measurements."""
    if meas.quaternions is None:
        return meas.positions.copy()
    return np.hstack([meas.positions, meas.quaternions])


def validate(
    clm: ClosedLoopModel,
    meas: Measurements,
    *,
    device_M_base: pin.SE3 | None = None,
    reflector: np.ndarray | None = None,
) -> tuple[PoseErrors, pin.SE3]:
    """Errors of a model against a measurement file.

    Without ``device_M_base`` the device frame is found by rigid registration of the model's
    predicted points (6 parameters fitted to the file: say so when reporting).

    Returns:
        (errors, device_M_base used).
    """
    dMb = (
        initial_registration(clm, meas, reflector=reflector)
        if device_M_base is None
        else device_M_base
    )
    return pose_errors(clm, meas.actuators, measured_array(meas), dMb, reflector=reflector), dMb


# --------------------------------------------------------------------------------------------
# Compensation
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class CompensationResult:
    """Achieved task errors on the true robot when commanding with a model.

    Attributes:
        targets: (m, 3) task targets ``z`` [m], ``rx``, ``ry`` [rad] in the reference base.
        commands: (m, n_act) actuator commands from the model's inverse kinematics.
        task_errors: (m, 3) achieved minus target task components.
        position_errors: (m,) [m] distance between achieved and model-predicted platform origin.
    """

    targets: np.ndarray
    commands: np.ndarray
    task_errors: np.ndarray
    position_errors: np.ndarray


def compensate(
    model: ClosedLoopModel,
    truth: ClosedLoopModel,
    targets: np.ndarray,
    *,
    device_M_model: pin.SE3,
    device_M_truth: pin.SE3,
    task: tuple[str, ...] = DEFAULT_TASK,
) -> CompensationResult:
    """Command task targets with a model's inverse kinematics and measure them on the truth.

    The achieved pose is mapped into the model's base through the device frame:
    ``model_base_M_platform = device_M_model^-1 * device_M_truth * truth_base_M_platform``.

    Args:
        model: the model used to compute the commands (nominal or calibrated).
        truth: the true robot.
        targets: (m, 3) task values [m, rad].
        device_M_model: the model's base in the device frame (identified registration).
        device_M_truth: the true robot's base in the device frame.
        task: task component names.
    """
    idx = [POSE_COMPONENTS.index(c) for c in task]
    mMt = device_M_model.inverse() * device_M_truth
    cmds, errs, perr = [], [], []
    q_model = q_truth = None
    for target in np.atleast_2d(targets):
        ik = solve_inverse_kinematics(model, target, task=task, q_guess=q_model)
        q_model = ik.q
        fk = solve_forward_kinematics(truth, ik.actuators, q_truth)
        q_truth = fk.q
        achieved = mMt * fk.oMplatform
        cmds.append(ik.actuators)
        errs.append(pose_components(achieved)[idx] - target)
        perr.append(np.linalg.norm(achieved.translation - ik.oMplatform.translation))
    return CompensationResult(
        np.atleast_2d(targets), np.array(cmds), np.array(errs), np.array(perr)
    )


# --------------------------------------------------------------------------------------------
# Pose selection
# --------------------------------------------------------------------------------------------
def select_poses(
    clm: ClosedLoopModel,
    pool_q: np.ndarray,
    n: int,
    *,
    measure: str = "pose",
    reflector: np.ndarray | None = None,
    noise_position: float = NOISE_POSITION,
    noise_orientation: float = NOISE_ORIENTATION,
) -> np.ndarray:
    """Choose ``n`` calibration poses from a pool by greedy D-optimality of the minimal model.

    Maximises ``log det(J_S^T W J_S)`` of the noise-weighted identification Jacobian of the
    calibration unknowns (minimal placement parameters + device registration), adding one pose
    at a time (rank-``rows`` update of the information matrix, started from a small ridge so the
    first poses are well defined).

    Args:
        clm: the nominal model.
        pool_q: (p, nq) assembled candidate configurations.
        n: number of poses to select (<= p).
        measure: ``"pose"`` or ``"position"``.

    Returns:
        (n,) indices into the pool, in selection order.
    """
    pool_q = np.atleast_2d(pool_q)
    if not 1 <= n <= len(pool_q):
        raise InvalidValueError("n", n, f"1 .. {len(pool_q)} (pool size)")
    em = build_error_model(clm, measure, reflector=reflector)
    cp = calibration_parameters(em)
    w = _noise_weights(measure, noise_position, noise_orientation)
    blocks = []
    for q in pool_q:
        J = identification_jacobian(em, clm, q)[:, cp.indices]
        oMm = _measured_pose(clm, q)
        if measure == "pose":
            J_dev = oMm.inverse().action  # device twist seen in the measured frame
        else:
            J_dev = np.hstack([np.eye(3), -pin.skew(oMm.act(em.reflector))])
        blocks.append(np.hstack([J, J_dev]) * w[:, None])
    scale = np.linalg.norm(np.vstack(blocks), axis=0)  # unit-free: columns normalised
    blocks = [b / scale for b in blocks]
    info = np.eye(cp.n) * 1e-6
    chosen: list[int] = []
    available = set(range(len(pool_q)))
    for _ in range(n):
        inv = np.linalg.inv(info)
        best, best_gain = -1, -np.inf
        for i in available:
            B = blocks[i]
            gain = np.linalg.slogdet(np.eye(B.shape[0]) + B @ inv @ B.T)[1]
            if gain > best_gain:
                best, best_gain = i, gain
        chosen.append(best)
        available.remove(best)
        info += blocks[best].T @ blocks[best]
    return np.array(chosen)


def _measured_pose(clm: ClosedLoopModel, q: np.ndarray) -> pin.SE3:
    pin.framesForwardKinematics(clm.model, clm.data, q)
    return pin.SE3(clm.data.oMf[clm.measured_frame_id])


__all__ = [
    "ERROR_ORIENTATION",
    "ERROR_POSITION",
    "NOISE_ORIENTATION",
    "NOISE_POSITION",
    "CalibrationParameters",
    "CalibrationResult",
    "CompensationResult",
    "PoseErrors",
    "Simulation",
    "calibrate",
    "calibrate_conventional",
    "calibration_parameters",
    "compensate",
    "conventional_report_payload",
    "forward_all",
    "initial_registration",
    "measured_array",
    "min_poses",
    "pose_errors",
    "pose_payload",
    "random_device_placement",
    "random_errors",
    "register_points",
    "report_payload",
    "select_poses",
    "simulate",
    "truth_payload",
    "validate",
]
