"""Identification of the conventional parameters and the device registration from measured
poses (:func:`identify_conventional`), on the calibration's shared least-squares layer.

See :mod:`prru_pin.calibration.conventional` for the residual, the weighting and the
redundancies the identifiable subset resolves.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import scipy.linalg
from numpy.typing import ArrayLike

from ...conventions import DEVICE_BLOCK, DEVICE_PARAMETERS, TWIST_UNITS
from ...exceptions import IdentifiabilityError, InvalidValueError, MeasurementError
from ...measures import measurement_kind
from ...model import ClosedLoopModel
from ...results import FitSummary
from .._lsq import SOLVERS, TOLERANCES, Solution, least_squares
from ._ik import as_se3, constraint_batch, ik_batch
from ._model import LIMB_PARAMETERS, LIMB_UNITS, ConventionalModel, conventional_to_model

#: Central-difference step of the identification Jacobian [m or rad]: truncation error ~h^2 ~1e-12,
#: rounding ~eps |q| / h ~1e-11, both far below the 1e-6 rank threshold.
_FD_STEP = 1e-6
#: Relative preference per column position inside a pivoting group (deterministic tie-break).
_TIE_BREAK = 1e-3
#: Default relative threshold of the rank decision; see :func:`identify_conventional`.
RANK_TOL = 1e-6
#: Pivoting groups of the identifiable-subset QR, most preferred first: the pivoting stays inside
#: a group until the group is exhausted, so the redundancies are resolved by fixing the least
#: preferred parameters (the actuator offsets, then the rail base points, which carry the base
#: frame's gauge); the device registration is always kept (its first guess is rough).
PIVOT_GROUPS = ("device", "links and platform", "rail tilts", "rail base points", "offsets")
_GROUP_OF = {
    p: PIVOT_GROUPS.index(g)
    for p, g in zip(
        LIMB_PARAMETERS,
        ("rail base points",) * 3
        + ("rail tilts",) * 2
        + ("offsets",)
        + ("links and platform",) * 7,
        strict=True,
    )
}


@dataclass(frozen=True)
class ConventionalResult:
    """Result of :func:`identify_conventional`.

    Shares with the CMC result ``unknown_names``, ``x``, ``std``, ``fit``, ``model``,
    ``device_M_base`` and ``device_M_base_initial``.

    Attributes:
        theta: (n,) [m, rad] identified conventional parameters (fixed ones at nominal).
        names: (n,) their names (``cm.names``).
        device_M_base: identified registration (``base`` in the device frame).
        device_M_base_initial: the registration the fit started from.
        xi: (6,) [m, rad] the right perturbation of ``device_M_base_initial``:
            ``device_M_base = device_M_base_initial * exp6(xi)``.
        identified: names of the identified unknowns (``limb{i}.*`` and ``device.*``), in
            parameter order (``cm.names`` then ``DEVICE_PARAMETERS``).
        fixed: names held at nominal (unidentifiable at the start), group by group in parameter
            order.
        rank: numerical rank of the scaled start Jacobian (= ``len(identified)``).
        pivot_order: (n + 6,) names in the QR's column order: the identified ones as pivoted,
            then ``fixed``.
        r_diagonal: (n + 6,) ``|R_kk|`` of the unit-scaled start Jacobian in ``pivot_order``.
        std: (len(identified),) standard deviations of the identified unknowns, in the order of
            ``identified`` and in their units ([m] or [rad]): ``sqrt(diag(s2 inv(J^T J)))`` with
            ``J`` the Jacobian of the identified columns at the solution and ``s2 = r.r /
            max(rows - k, 1)`` the variance of the fitted residual ``r`` (unweighted, [m]; ``rows``
            its length, ``k = len(identified)``). When the residual is mostly the ideal-joint
            model's structural floor rather than noise (non-ideal joints), they are a scale of the
            local conditioning, not confidence intervals.
        fit: how the solver went (iterations, evaluations, costs ``0.5 * sum(r^2)`` [m^2] of the
            fitted residual at start and end, convergence, wall time of
            :func:`identify_conventional` from validation to the built model [s]).
        rms_residual: root mean square actuator residual at the end [m].
        residuals: (m, n_act) [m] final ``q_measured - conventional_ik``.
        rms_constraint: root mean square of ``constraints`` [m].
        constraints: (m, n_act) [m] final limb-plane constraints ``g_i`` of the measured poses
            (:func:`conventional_constraints`; computed even when they were not fitted).
        constraint_residuals: whether the constraint rows were in the fitted residual.
        model: :func:`conventional_to_model` of ``theta`` (FK poses in the identified ``base``).
    """

    theta: np.ndarray
    names: tuple[str, ...]
    device_M_base: pin.SE3
    device_M_base_initial: pin.SE3
    xi: np.ndarray
    identified: tuple[str, ...]
    fixed: tuple[str, ...]
    rank: int
    pivot_order: tuple[str, ...]
    r_diagonal: np.ndarray
    std: np.ndarray
    fit: FitSummary
    rms_residual: float
    residuals: np.ndarray
    rms_constraint: float
    constraints: np.ndarray
    constraint_residuals: bool
    model: ClosedLoopModel = field(repr=False)

    @property
    def unknown_names(self) -> tuple[str, ...]:
        """Names of the identified unknowns (``identified``)."""
        return self.identified

    @property
    def unknown_units(self) -> tuple[str, ...]:
        """Unit (``"m"`` or ``"rad"``) of each identified unknown."""
        device = dict(zip(DEVICE_PARAMETERS, TWIST_UNITS, strict=True))
        limb = dict(zip(LIMB_PARAMETERS, LIMB_UNITS, strict=True))
        return tuple(device.get(n) or limb[n.split(".", 1)[1]] for n in self.identified)

    @property
    def x(self) -> np.ndarray:
        """(len(identified),) [m, rad] identified values, in the order of ``identified``."""
        names = self.names + DEVICE_PARAMETERS
        values = np.concatenate([self.theta, self.xi])
        return values[[names.index(name) for name in self.identified]]


def _poses_arrays(poses: object, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(R (m, 3, 3), p (m, 3)) from SE3 poses, (m, 7) xyz+quaternion xyzw or (m, 4, 4).

    The array widths are those of the ``"pose"`` and ``"position"`` measurement kinds
    (:mod:`prru_pin.measures`); position-only data is refused with a :class:`MeasurementError`.
    """
    pose_kind, point_kind = measurement_kind("pose"), measurement_kind("position")
    position_only = MeasurementError(
        "poses_device",
        "position-only measurements are not supported by the conventional model: its residual "
        "is the actuator value minus the inverse kinematics of the measured pose, which needs the "
        "platform orientation; give full 6-D poses (pinocchio.SE3, (m, 7) xyz + quaternion xyzw, "
        "or (m, 4, 4)), or calibrate position data with the complete error model "
        "(build_error_model(clm, 'position'))",
    )
    if isinstance(poses, np.ndarray) or (
        isinstance(poses, Sequence) and len(poses) and not isinstance(poses[0], pin.SE3)
    ):
        try:
            arr = np.asarray(poses, dtype=float)
        except (TypeError, ValueError) as exc:
            raise InvalidValueError("poses_device", "not numeric", "pinocchio.SE3 poses") from exc
        if (arr.ndim == 2 and arr.shape[1] == point_kind.width) or arr.shape == (point_kind.width,):
            raise position_only
        if arr.ndim == 2 and arr.shape[1] == pose_kind.width:
            poses = [pose_kind.measured_frame(row) for row in arr]
        elif arr.ndim == 3 and arr.shape[1:] == (4, 4):
            poses = [pin.SE3(a[:3, :3], a[:3, 3]) for a in arr]
        else:
            raise InvalidValueError(
                "poses_device", f"array of shape {arr.shape}", "(m, 7) or (m, 4, 4) poses"
            )
    if not isinstance(poses, Sequence) or not all(isinstance(P, pin.SE3) for P in poses):
        raise InvalidValueError("poses_device", type(poses).__name__, "a list of pinocchio.SE3")
    if len(poses) != m:
        raise InvalidValueError("poses_device", f"{len(poses)} poses", f"{m} (one per row)")
    R = np.array([P.rotation for P in poses])
    p = np.array([P.translation for P in poses])
    if not (np.isfinite(R).all() and np.isfinite(p).all()):
        raise InvalidValueError("poses_device", "non-finite values", "finite poses")
    return R, p


def _group(name: str) -> int:
    """Index in :data:`PIVOT_GROUPS` of an unknown's name (``limb{i}.*`` or ``device.*``)."""
    head, comp = name.split(".")
    return PIVOT_GROUPS.index(DEVICE_BLOCK) if head == DEVICE_BLOCK else _GROUP_OF[comp]


def _select_columns(
    J: np.ndarray, groups: list[int], tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rank-revealing column selection: column-pivoted QR restricted to priority groups.

    Columns are scaled to unit norm (zero columns stay zero). Group after group, the group's
    columns are projected perpendicular to the columns already kept and factored by
    ``scipy.linalg.qr(pivoting=True)``; a pivoted column is kept while ``|R_kk| > tol`` (its
    distance, in units of its own norm, from the span of the kept ones). Exact ties inside a
    group go to the earlier column (the k-th column of a group is weighted ``1 - 1e-3 k``).

    Returns:
        (kept column indices in pivot order, fixed column indices (group by group, in column
        order), ``|R_kk|`` of the whole factorisation in the order kept-then-fixed).
    """
    norms = np.linalg.norm(J, axis=0)
    Js = J / np.where(norms > 0, norms, 1.0)
    groups_arr = np.asarray(groups)
    kept: list[int] = []
    fixed: list[int] = []
    basis = np.zeros((J.shape[0], 0))
    for g in sorted(set(groups)):
        cols = np.flatnonzero(groups_arr == g)
        A = Js[:, cols] - basis @ (basis.T @ Js[:, cols])
        # exact ties (e.g. b_x and b_y of a limb both act only through its radial direction) are
        # broken by column order, not by rounding: weights 1, 1 - 1e-3, ... (the rank decision
        # is unaffected: the weights stay within a few percent of 1)
        A = A * (1.0 - _TIE_BREAK * np.arange(cols.size))
        _, R, piv = scipy.linalg.qr(A, mode="economic", pivoting=True)
        diag = np.zeros(cols.size)
        diag[: min(R.shape)] = np.abs(np.diag(R))
        # pivoted-QR diagonals do not increase: the pivots before the first one <= tol are kept
        small = np.flatnonzero(diag <= tol)
        k = int(small[0]) if small.size else cols.size
        kept += cols[piv[:k]].tolist()
        fixed += sorted(cols[piv[k:]].tolist())  # below threshold the pivot order is noise
        basis = np.linalg.qr(Js[:, kept])[0] if kept else basis
    order = kept + fixed
    R_all = scipy.linalg.qr(Js[:, order], mode="r")[0]
    r_diag = np.zeros(len(order))
    r_diag[: min(R_all.shape)] = np.abs(np.diag(R_all))
    return np.array(kept, dtype=int), np.array(fixed, dtype=int), r_diag


@dataclass(frozen=True)
class _ConventionalProblem:
    """The fitted residual of the identification and its Jacobian, over ``x = [theta, xi]``.

    ``x`` holds the ``cm.n`` conventional parameters then the 6 registration unknowns ``xi``
    (``device_M_base = device_M_base_initial * exp6(xi)``, so ``base_M_device = exp6(-xi) *
    base_M_device_initial``). The residual, in metres and unweighted, is per pose and limb
    ``[q_measured - q_IK(X), g(X)]`` (``[q_measured - q_IK(X)]`` alone without the constraint
    rows), ``X`` the measured pose in ``base``.

    Attributes:
        cm: the conventional model.
        actuators: (m, n_act) [m] measured actuator positions.
        R0: (m, 3, 3) measured platform orientations in ``base`` of the initial registration.
        p0: (m, 3) [m] measured platform positions in ``base`` of the initial registration.
        constraint_residuals: whether the limb-plane constraint rows are in the residual.
    """

    cm: ConventionalModel
    actuators: np.ndarray
    R0: np.ndarray
    p0: np.ndarray
    constraint_residuals: bool

    @property
    def rows(self) -> int:
        """Length of the residual vector."""
        return self.actuators.size * (2 if self.constraint_residuals else 1)

    def poses(self, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R (m, 3, 3), p (m, 3)): the measured poses in ``base`` of the registration ``xi``."""
        E = pin.exp6(-xi)  # base_M_device = exp6(-xi) * base_M_device_initial
        return E.rotation @ self.R0, self.p0 @ E.rotation.T + E.translation

    def actuator_residuals(self, x: np.ndarray) -> np.ndarray:
        """(m, n_act) [m] ``q_measured - q_IK`` (negative discriminants clipped)."""
        n = self.cm.n
        R, p = self.poses(x[n:])
        return self.actuators - ik_batch(self.cm, x[:n], R, p, strict=False)

    def constraints(self, x: np.ndarray) -> np.ndarray:
        """(m, n_act) [m] limb-plane constraints ``g`` of the measured poses."""
        n = self.cm.n
        R, p = self.poses(x[n:])
        return constraint_batch(self.cm, x[:n], R, p)

    def residual(self, x: np.ndarray) -> np.ndarray:
        """(rows,) [m] the fitted residual, pose after pose, limb after limb."""
        r_act = self.actuator_residuals(x)
        if not self.constraint_residuals:
            return r_act.ravel()
        return np.stack([r_act, self.constraints(x)], axis=-1).ravel()

    def jacobian(self, x: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(rows, len(cols)) central finite difference of :meth:`residual` in ``x[cols]``."""
        J = np.empty((self.rows, cols.size))
        for k, col in enumerate(cols):
            xp, xm = x.copy(), x.copy()
            xp[col] += _FD_STEP
            xm[col] -= _FD_STEP
            J[:, k] = (self.residual(xp) - self.residual(xm)) / (2 * _FD_STEP)
        return J

    def subset_residual(self, z: np.ndarray, x_start: np.ndarray, free: np.ndarray) -> np.ndarray:
        """:meth:`residual` with ``x[free] = z``, the other unknowns at ``x_start``."""
        return self.residual(_embed(x_start, free, z))

    def subset_jacobian(self, z: np.ndarray, x_start: np.ndarray, free: np.ndarray) -> np.ndarray:
        """:meth:`jacobian` of the ``free`` columns with ``x[free] = z``."""
        return self.jacobian(_embed(x_start, free, z), free)


def _embed(x_start: np.ndarray, free: np.ndarray, z: np.ndarray) -> np.ndarray:
    """A copy of ``x_start`` with ``x[free] = z``."""
    x = x_start.copy()
    x[free] = z
    return x


@dataclass(frozen=True)
class _Subset:
    """The identifiable subset chosen at the start (indices into ``x``).

    Attributes:
        kept: identified columns, in pivot order.
        fixed: columns held at nominal, group by group in column order.
        r_diagonal: ``|R_kk|`` of the unit-scaled start Jacobian in the order kept-then-fixed.
    """

    kept: np.ndarray
    fixed: np.ndarray
    r_diagonal: np.ndarray

    @property
    def free(self) -> np.ndarray:
        """The identified columns in parameter order."""
        return np.sort(self.kept)


def _validated_problem(
    cm: ConventionalModel,
    actuators: ArrayLike,
    poses_device: object,
    device_M_base_initial: object,
    constraint_residuals: bool,
) -> tuple[_ConventionalProblem, pin.SE3]:
    """Check the measurements and express the measured poses in the initial ``base``.

    Returns:
        (the problem, ``device_M_base_initial``).

    Raises:
        InvalidValueError: wrong shapes, non-finite values, a registration that is not an SE3.
        MeasurementError: position-only data.
    """
    n_act = len(cm.limbs)
    a = np.asarray(actuators, dtype=float)
    if a.ndim != 2 or a.shape[1] != n_act or a.shape[0] < 1 or not np.isfinite(a).all():
        raise InvalidValueError(
            "actuators", f"shape {a.shape}", f"(m, {n_act}) finite values, m >= 1 [m]"
        )
    R_d, p_d = _poses_arrays(poses_device, a.shape[0])
    M0 = as_se3(device_M_base_initial, "device_M_base_initial")
    bMd0 = M0.inverse()
    R0 = bMd0.rotation @ R_d  # base_M_device_initial * device_M_platform
    p0 = p_d @ bMd0.rotation.T + bMd0.translation
    return _ConventionalProblem(cm, a, R0, p0, bool(constraint_residuals)), M0


def _check_solver_options(method: str, max_nfev: int, rank_tol: float) -> None:
    """Raise :class:`InvalidValueError` on an unknown method or an out-of-range limit."""
    if method not in SOLVERS:
        raise InvalidValueError("method", method, " or ".join(f"'{name}'" for name in SOLVERS))
    if not (int(max_nfev) >= 1 and 0 < rank_tol < 1):
        raise InvalidValueError("max_nfev / rank_tol", (max_nfev, rank_tol), ">= 1 / in (0, 1)")


def _select_identifiable(
    problem: _ConventionalProblem, x_start: np.ndarray, names: tuple[str, ...], rank_tol: float
) -> _Subset:
    """The identifiable subset at ``x_start``: group-restricted pivoted QR of the Jacobian.

    Pivoting within the :data:`PIVOT_GROUPS` (device, then L1/L2/c/n, rail tilts, rail base
    points, offsets); see :func:`_select_columns`.

    Raises:
        IdentifiabilityError: nothing is identifiable (rank 0).
    """
    J0 = problem.jacobian(x_start, np.arange(x_start.size))
    kept, fixed, r_diag = _select_columns(J0, [_group(nm) for nm in names], rank_tol)
    if kept.size == 0:
        raise IdentifiabilityError(0, x_start.size, ["every conventional parameter"])
    return _Subset(kept, fixed, r_diag)


def _solve(
    problem: _ConventionalProblem,
    x_start: np.ndarray,
    free: np.ndarray,
    method: str,
    max_nfev: int,
) -> tuple[np.ndarray, Solution]:
    """Least squares over ``x[free]`` from ``x_start``: (the solution ``x``, how it ended).

    The shared least-squares layer with the finite-difference Jacobian and the
    ``"conventional"`` tolerances (:data:`prru_pin.calibration._lsq.TOLERANCES`: 1e-15 and
    ``x_scale="jac"``, the evaluation limit or the stagnation of rounding stops it).
    """
    sol = least_squares(
        problem.subset_residual,
        x_start[free],
        problem.subset_jacobian,
        tol=TOLERANCES["conventional"],
        solver=method,
        max_nfev=max_nfev,
        args=(x_start, free),
    )
    return _embed(x_start, free, sol.x), sol


def _standard_deviations(
    problem: _ConventionalProblem, x: np.ndarray, free: np.ndarray
) -> np.ndarray:
    """(len(free),) standard deviations of ``x[free]`` from the covariance at ``x``.

    ``sqrt(diag(s2 inv(J^T J)))`` with ``J`` the Jacobian of the ``free`` columns at ``x`` and
    ``s2 = r.r / max(rows - k, 1)``; ``inv(J^T J)`` is evaluated from the triangular factor of the
    column-scaled ``J`` (no squared condition number). A singular ``J`` gives ``inf``.
    """
    r = problem.residual(x)
    J = problem.jacobian(x, free)
    s2 = float(r @ r) / max(J.shape[0] - J.shape[1], 1)
    norms = np.linalg.norm(J, axis=0)
    scale = np.where(norms > 0, norms, 1.0)
    R = scipy.linalg.qr(J / scale, mode="r")[0][: J.shape[1]]
    try:
        R_inv = scipy.linalg.solve_triangular(R, np.eye(R.shape[0]))
    except np.linalg.LinAlgError:
        return np.full(free.size, np.inf)
    return np.sqrt(s2 * np.sum(R_inv**2, axis=1)) / scale


def _assemble_result(
    problem: _ConventionalProblem,
    x: np.ndarray,
    sol: Solution,
    subset: _Subset,
    device_M_base_initial: pin.SE3,
    cost_initial: float,
    t_start: float,
) -> ConventionalResult:
    """The :class:`ConventionalResult` of the solution ``x`` (builds its Pinocchio model)."""
    cm = problem.cm
    names = cm.names + DEVICE_PARAMETERS
    free = subset.free
    res = problem.residual(x)
    r_act = problem.actuator_residuals(x)
    g = problem.constraints(x)
    theta, xi = x[: cm.n], x[cm.n :].copy()
    std = _standard_deviations(problem, x, free)
    model = conventional_to_model(cm, theta)
    fit = FitSummary(
        iterations=sol.njev,
        nfev=sol.nfev,
        cost_initial=cost_initial,
        cost_final=float(0.5 * res @ res),
        converged=sol.converged,
        message=sol.message,
        seconds=time.perf_counter() - t_start,
    )
    return ConventionalResult(
        theta=theta,
        names=cm.names,
        device_M_base=device_M_base_initial * pin.exp6(xi),
        device_M_base_initial=device_M_base_initial,
        xi=xi,
        identified=tuple(names[k] for k in free),
        fixed=tuple(names[k] for k in subset.fixed),
        rank=int(free.size),
        pivot_order=tuple(names[k] for k in np.concatenate([subset.kept, subset.fixed])),
        r_diagonal=subset.r_diagonal,
        std=std,
        fit=fit,
        rms_residual=float(np.sqrt(np.mean(r_act**2))),
        residuals=r_act,
        rms_constraint=float(np.sqrt(np.mean(g**2))),
        constraints=g,
        constraint_residuals=problem.constraint_residuals,
        model=model,
    )


def identify_conventional(
    cm: ConventionalModel,
    actuators: ArrayLike,
    poses_device: Sequence[pin.SE3] | ArrayLike,
    device_M_base_initial: pin.SE3,
    *,
    max_nfev: int = 200,
    rank_tol: float = RANK_TOL,
    method: str = "lm",
    constraint_residuals: bool = True,
) -> ConventionalResult:
    """Identify the conventional parameters and the device registration from measured poses.

    Unknowns: ``theta`` (``cm.n``) and the right perturbation ``xi`` (6, named
    :data:`~prru_pin.conventions.DEVICE_PARAMETERS`) of the registration, ``device_M_base =
    device_M_base_initial * exp6(xi)``. Residual ([m]), with ``X = base_M_device * pose_device``
    the measured pose in ``base``: per pose and limb, ``[q_measured - q_IK(X), g(X)]`` (actuation,
    :func:`conventional_ik`, and limb-plane constraint, :func:`conventional_constraints`),
    ``2 m n_act`` rows; with ``constraint_residuals=False`` the actuation rows alone (``m n_act``;
    the previous, actuator-only conventional model).

    Identifiable subset (chosen once, at the start ``theta = values0``, ``xi = 0``): the columns of
    the Jacobian are scaled to unit norm and selected by a column-pivoted QR
    (``scipy.linalg.qr(pivoting=True)``) whose pivoting stays inside the :data:`PIVOT_GROUPS`,
    most preferred first (device registration; L1, L2, c, n; rail tilts; rail base points;
    offsets): each group's columns are projected perpendicular to the columns already kept and a
    pivot is kept while ``|R_kk| > rank_tol``, i.e. while its distance from the span of the kept
    columns exceeds ``rank_tol`` times its own norm. The rest are fixed at nominal and reported.
    Weighting (none) and the redundancies the subset resolves: see the module doc.

    The Jacobian is a central finite difference (step 1e-6 m / rad; the closed-form IK and
    constraints are cheap, vectorised over the poses); the solver is the calibration's
    least-squares layer (:func:`prru_pin.calibration._lsq.least_squares`, Levenberg-Marquardt by
    default, the ``"conventional"`` tolerances of its one table). ``std`` comes from the
    covariance ``s2 inv(J^T J)`` at the solution (see :class:`ConventionalResult`).

    Args:
        cm: the conventional model.
        actuators: (m, n_act) [m] measured actuator positions.
        poses_device: m measured poses of the measured frame in the device frame:
            ``pinocchio.SE3`` list, (m, 7) ``xyz`` + quaternion ``xyzw``, or (m, 4, 4).
        device_M_base_initial: first guess of the registration (``base`` in the device frame).
        max_nfev: limit of residual evaluations of the solver.
        rank_tol: relative threshold of the rank decision (see above).
        method: ``"lm"`` or ``"trf"`` (:data:`prru_pin.calibration._lsq.SOLVERS`).
        constraint_residuals: include the limb-plane constraint rows (default); False fits the
            actuator residual alone.

    Returns:
        The identified parameters, registration, subset, standard deviations, residuals and fit.

    Raises:
        InvalidValueError: wrong shapes, non-finite values, or bad options.
        MeasurementError: position-only data (the IK-based residual needs full poses).
        IdentifiabilityError: the data identify nothing (rank 0).
    """
    t_start = time.perf_counter()
    problem, M0 = _validated_problem(
        cm, actuators, poses_device, device_M_base_initial, constraint_residuals
    )
    _check_solver_options(method, max_nfev, rank_tol)
    x_start = np.concatenate([cm.values0, np.zeros(6)])
    subset = _select_identifiable(problem, x_start, cm.names + DEVICE_PARAMETERS, rank_tol)
    r0 = problem.residual(x_start)
    x, sol = _solve(problem, x_start, subset.free, method, int(max_nfev))
    return _assemble_result(problem, x, sol, subset, M0, float(0.5 * r0 @ r0), t_start)


__all__ = ["PIVOT_GROUPS", "RANK_TOL", "ConventionalResult", "identify_conventional"]
