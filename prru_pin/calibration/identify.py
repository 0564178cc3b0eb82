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
Levenberg-Marquardt) and ``"trf"`` (SciPy's trust-region reflective), both through
``scipy.optimize.least_squares``.

Memory: up to one block of poses (:data:`prru_pin.kinematics.BLOCK_ROWS`, 4,096) the solver
is given the weighted Jacobian itself. A larger fit never holds it: the rows are solved and
differentiated a block at a time and the Jacobian is reduced to the triangular factor of
``[J | r]`` by one QR update per block (:meth:`CalibrationProblem.factor`); the solver is given
the same least-squares problem in ``n + 1`` rows (:class:`_Objective`), and the ranks,
conditioning, weak directions and covariances, functions of ``J^T J`` alone, are taken from the
factor. A robust loss is then fitted by iteratively reweighted least squares (the weights
``rho'`` fixed per round). What grows with the rows is a few arrays per row: the residuals, the
configurations and the measured frames (about 0.5 kB a pose), not rows times unknowns.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin
import scipy.optimize
from numpy.typing import ArrayLike

from ..conventional import ConventionalResult, build_conventional_model, identify_conventional
from ..conventions import DEVICE_PARAMETERS
from ..error_model import ErrorModel, build_error_model, chain_exp, stacked_local_twist_jacobian
from ..exceptions import (
    ConvergenceError,
    IdentifiabilityError,
    InvalidValueError,
    MeasurementError,
)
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
from ..kinematics import (
    ForwardKinematics,
    WarmStarts,
    row_blocks,
    solve_forward_kinematics_blocks,
)
from ..measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements, PoseMeasurement
from ..model import ClosedLoopModel
from ..results import FitSummary
from .diagnostics import (
    MarkerNoise,
    NoiseCheck,
    Outlier,
    check_noise,
    estimate_noise,
    leverage,
    marker_noise,
    outliers,
    warnings_of,
)
from .prior import Prior, WeakDirection, check_device, weak_directions
from .registration import guess_marker_points, initial_registration

#: Typical magnitude of an unknown (1 mm, 1 mrad): the solvers' ``x_scale``.
_TYPICAL_ERROR = 1e-3
#: The default prior of the placement parameters: 1 mm, 1 mrad.
DEFAULT_PRIOR = Prior()
#: At most this many fits when the noise is estimated (the first at the start value).
NOISE_ROUNDS = 10
#: The noise estimate has settled when a round changes it by at most this fraction: 5 % is
#: about the estimate's own statistical spread at 100 rows (``1 / sqrt(2 * 100)`` = 7 %).
NOISE_RTOL = 0.05
#: Smallest noise estimate [m or rad]: below 1 nm / 1 nrad residuals are the rounding of the data
#: and the closures' tolerance (1e-12) times lever arms, not a measurement noise.
NOISE_FLOOR = 1e-9
#: The nested unknown sets of :func:`calibrate` (``level=``), smallest first: the frames that
#: register the data (device and measured frame); + one zero offset per actuated joint; the
#: whole set with the prior (see :func:`level_parameters`, and :mod:`.selection` for the choice).
LEVELS = ("registration", "offsets", "full")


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


def _offset_indices(em: ErrorModel) -> list[int]:
    """Per actuated joint, the index of its zero offset in the full parameter vector: the
    component of its own placement error along its axis (a rotation about it for a revolute, a
    translation along it for a prismatic joint; the placement's twist is in the joint's frame at
    zero, where the axis is). An axis off the frame's x, y, z takes its largest component."""
    out = []
    for name in em.clm.actuated_joints:
        block = em.block(name)
        axis = em.clm.joint_axis(name)
        comp = (3 if em.clm.joint_kind(name) == "revolute" else 0) + int(np.argmax(np.abs(axis)))
        if comp in block.components:
            out.append(block.start + block.components.index(comp))
    return out


def level_parameters(cp: CalibrationParameters, level: str) -> CalibrationParameters:
    """The unknowns of one of the nested :data:`LEVELS`.

    - ``"registration"``: the device directions and the measured frame's own block (a camera or
      marker frame on the tool, the reflector): the nominal robot, registered;
    - ``"offsets"``: + one zero offset per actuated joint (:func:`_offset_indices`);
    - ``"full"``: ``cp`` itself (the minimal set, its weak directions held by the prior).

    :func:`calibrate` fits the smaller levels by maximum likelihood (no prior). The smaller sets
    are taken from the complete error model, not from ``cp``: a joint offset the device frame or
    the measured frame absorbs (the first joint's, the last one's about the tool axis) is
    dropped by :func:`calibrate` from the Jacobian (``identifiable_columns``).

    Raises:
        InvalidValueError: an unknown level.
    """
    if level not in LEVELS:
        raise InvalidValueError("level", level, ", ".join(LEVELS))
    if level == "full":
        return cp
    em, block = cp.em, cp.em.measured_block
    chosen = set(range(block.start, block.start + block.size))
    if level == "offsets":
        chosen |= set(_offset_indices(em))
    idx = np.array(sorted(chosen), dtype=int)
    device = len(cp.indices)
    return dataclasses.replace(
        cp,
        indices=idx,
        names=tuple(em.names[i] for i in idx) + cp.names[device:],
        units=tuple(em.units[i] for i in idx) + cp.units[device:],
        held=(),
    )


@dataclass(frozen=True)
class Evaluation:
    """The robot and its predictions at one unknown vector (:meth:`CalibrationProblem.evaluate`).

    Attributes:
        model: ``em.apply(params)``.
        params: (em.n,) the full parameters; xi: (6,) the device twist.
        device_M_base: ``device_M_base_initial * exp6(xi)``.
        residual: (m * kind.dim,) the weighted residuals.
        q: (m, nq) [m or rad] the assembled configuration of every row.
        rotations: (m, 3, 3), translations: (m, 3) [m]: ``oMplatform`` of every row (arrays,
            not one object per row: a million rows' ``pin.SE3`` objects take 0.2 GB).
        closure_residuals: (m,) [m and rad] and iterations: (m,) of every row's solve.
    """

    model: ClosedLoopModel
    params: np.ndarray
    xi: np.ndarray
    device_M_base: pin.SE3
    residual: np.ndarray
    q: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    closure_residuals: np.ndarray
    iterations: np.ndarray

    def oMplatform(self, k: int) -> pin.SE3:
        """The measured frame in ``base`` at row ``k``."""
        return pin.SE3(self.rotations[k], self.translations[k])

    @property
    def solutions(self) -> tuple[ForwardKinematics, ...]:
        """The forward kinematics of every row, as objects (built on each request)."""
        return tuple(
            ForwardKinematics(
                self.q[k], self.oMplatform(k), float(self.closure_residuals[k]), int(it)
            )
            for k, it in enumerate(self.iterations)
        )


class CalibrationProblem:
    """Weighted residuals and the analytic Jacobian of a calibration, for any least-squares solver.

    Unknowns ``x`` (:class:`CalibrationParameters`): the identified placement parameters, then the
    device twist. Forward kinematics is warm-started from the previous evaluation (each row from
    its previous solution: :class:`prru_pin.kinematics.WarmStarts`); ``warm`` may bring the
    solutions of the nominal model (the registration's), which the first evaluation starts from.

    Memory is bounded by the unknowns, not the rows: rows are solved and differentiated one
    block (:func:`prru_pin.kinematics.row_blocks`) at a time, and :meth:`factor` reduces the
    Jacobian to its triangular factor block by block (a QR update per block), so that a fit of
    more than one block never holds the (m * kind.dim, n) Jacobian (:func:`calibrate`).

    Attributes:
        unknowns: the unknowns; em: the error model; measurements: the data.
        device_M_base_initial: the registration ``xi`` perturbs.
        noise_position, noise_orientation: the noise std [m], [rad] the residuals are divided by.
        scales: (kind.dim,) per residual row a factor of its unit's noise (a marker's own std
            over the pooled one; 1 by default).
        weights: (kind.dim,) 1 / (noise * scales) [1/m, 1/rad].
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
        scales: np.ndarray | None = None,
    ):
        self.unknowns, self.em, self.measurements = unknowns, unknowns.em, measurements
        self.device_M_base_initial = device_M_base_initial
        self.noise_position, self.noise_orientation = noise_position, noise_orientation
        kind = self.em.kind
        self.scales = np.ones(kind.dim) if scales is None else np.asarray(scales, dtype=float)
        self.weights = kind.weights(noise_position, noise_orientation) / self.scales
        self.n_jacobians = 0
        self._q: np.ndarray | None = None
        self._warm = WarmStarts() if warm is None else warm
        self._last: tuple[np.ndarray, Evaluation] | None = None
        self._jac: tuple[np.ndarray, np.ndarray] | None = None
        self._factor: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def configurations(self) -> np.ndarray:
        """(m, nq) the configurations of the last evaluation."""
        if self._q is None:
            self.evaluate(np.zeros(self.unknowns.n))
        return np.array(self._q)

    @property
    def n_rows(self) -> int:
        """Number of residual rows (m * kind.dim)."""
        return self.measurements.n * self.em.kind.dim

    @property
    def blockwise(self) -> bool:
        """Whether the rows are more than one block: the fit then works on :meth:`factor`."""
        return len(row_blocks(self.measurements.n)) > 1

    def evaluate(self, x: np.ndarray) -> Evaluation:
        """The model, predictions and residual at ``x`` (cached for the last ``x``)."""
        if self._last is not None and np.array_equal(x, self._last[0]):
            return self._last[1]
        full, xi = self.unknowns.split(x)
        clm = self.em.apply(full)
        dMb = self.device_M_base_initial * pin.exp6(xi)
        kind, values = self.em.measure(full), self.measurements.values
        m, dim = self.measurements.n, kind.dim
        q, rot, trans = np.empty((m, clm.nq)), np.empty((m, 3, 3)), np.empty((m, 3))
        res, closure, its = np.empty(m * dim), np.empty(m), np.empty(m, dtype=int)
        self._last = None  # the previous evaluation's arrays are not kept beside the new ones
        # each row from its previous solution and the factors found there (the first time from
        # home): a model one LM step away needs chord steps, not new Jacobians
        actuators = self.measurements.actuators
        for b, fks in solve_forward_kinematics_blocks(clm, actuators, warm=self._warm):
            for k, fk in enumerate(fks, b.start):
                q[k], rot[k], trans[k] = fk.q, fk.oMplatform.rotation, fk.oMplatform.translation
                closure[k], its[k] = fk.closure_residual, fk.iterations
                res[dim * k : dim * k + dim] = kind.residual(dMb * fk.oMplatform, values[k])
        res.reshape(m, dim)[:] *= self.weights
        self._q = q
        ev = Evaluation(clm, full, xi, dMb, res, q, rot, trans, closure, its)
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
        blocks = [self._jacobian_rows(ev, b) for b in row_blocks(self.measurements.n)]
        jac = blocks[0] if len(blocks) == 1 else np.vstack(blocks)
        self._jac = (x.copy(), jac)
        return jac.copy()

    def factor(self, x: np.ndarray, row_weights: np.ndarray | None = None) -> np.ndarray:
        """(n + 1, n + 1) the upper-triangular factor ``R`` of ``[J | r]`` (``Q R``), the
        weighted Jacobian and residual at ``x``, updated one block of rows at a time: memory of
        the unknowns squared and one block, whatever the rows. ``R[:n, :n]`` has the Jacobian's
        ``J^T J``, ``R[:n, n]`` is ``Q^T r`` and ``|R[n, n]|`` the residual's part outside the
        Jacobian's columns. ``row_weights``: (m * kind.dim,) factors of the rows (a robust
        loss's IRLS weights; None: 1); the factor without them is cached for the last ``x``."""
        if row_weights is None and self._factor is not None:
            if np.array_equal(x, self._factor[0]):
                return self._factor[1].copy()
        self.n_jacobians += 1
        ev = self.evaluate(x)
        dim = self.em.kind.dim
        out = np.zeros((0, self.unknowns.n + 1))
        for b in row_blocks(self.measurements.n):
            rows = slice(dim * b.start, dim * b.stop)
            block = np.column_stack([self._jacobian_rows(ev, b), ev.residual[rows]])
            if row_weights is not None:
                block *= row_weights[rows, None]
            out = _triangular(np.vstack([out, block]))
        if row_weights is None:
            self._factor = (x.copy(), out)
        return out.copy()

    def gram_factor(self, x: np.ndarray) -> np.ndarray:
        """(rows, n) a matrix with the weighted Jacobian's ``J^T J`` at ``x``: ``J`` itself for
        one block of rows, else the triangular ``R`` of :meth:`factor` (n, n). Rank,
        conditioning, singular values and covariances are functions of ``J^T J`` alone."""
        if not self.blockwise:
            return self.jacobian(x)
        return self.factor(x)[:-1, :-1]

    def _jacobian_rows(self, ev: Evaluation, b: slice) -> np.ndarray:
        """(kind.dim * poses, n) the weighted Jacobian rows of the poses ``b``."""
        cp, kind = self.unknowns, self.em.measure(ev.params)
        # d(placement)/d(params) at params != 0: one block-diagonal Jexp6 product for all poses
        J_twist = chain_exp(
            self.em, ev.params, stacked_local_twist_jacobian(self.em, ev.model, ev.q[b])
        )[:, cp.indices]
        Jexp_dev = pin.Jexp6(ev.xi)[:, list(cp.device_components)]
        values = self.measurements.values
        rows = []
        for j, k in enumerate(range(b.start, b.stop)):
            oMp = ev.oMplatform(k)
            dMm = ev.device_M_base * oMp
            T = kind.twist_jacobian(dMm, values[k])
            # device: dMb exp(eta) moves the predicted frame by Ad(oMp^-1) eta
            J_dev = T @ oMp.inverse().action @ Jexp_dev
            J_place = T @ J_twist[6 * j : 6 * j + 6]
            if kind.points_unknown:  # marker points move the readings, not the frame
                J_place += self.em.points_jacobian(kind, dMm, values[k])[:, cp.indices]
            rows.append(np.hstack([J_place, J_dev]) * self.weights[:, None])
        return np.vstack(rows)


def _triangular(A: np.ndarray) -> np.ndarray:
    """(k, k) the upper-triangular ``R`` of the QR of ``A`` (rows, k), padded with zero rows
    when ``A`` has fewer rows than columns."""
    R = np.asarray(np.linalg.qr(A, mode="r"))
    k = R.shape[1]
    return R if R.shape[0] == k else np.vstack([R, np.zeros((k - R.shape[0], k))])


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
        scale: float = 1.0,
    ):
        self.fun = fun
        self.rho = rho  # the loss: the cost is 0.5 s^2 sum(rho(r^2 / s^2)), as the solver's
        self.scale = scale
        self.floor = floor  # below it the fit is not at the noise level yet: let the solver finish
        self.calls = 0
        self.best_x = x_start.copy()
        self.best_cost = np.inf
        self.history: list[float] = []

    def __call__(self, x: np.ndarray) -> np.ndarray:
        r = self.fun(x)
        self.calls += 1
        s2 = self.scale**2
        cost = 0.5 * s2 * float(np.sum(self.rho(r * r / s2)))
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
#: their scale is a robust std of the residuals (the MAD; see the module doc).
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


#: Derivatives ``rho'(z)`` of the robust :data:`LOSSES`: the IRLS weights of a blockwise fit.
_LOSS_SLOPES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "soft_l1": lambda z: 1 / np.sqrt(1 + z),
    "huber": lambda z: np.where(z <= 1, 1.0, 1 / np.sqrt(np.maximum(z, 1.0))),
    "cauchy": lambda z: 1 / (1 + z),
}


class _Objective:
    """The residual a solver sees: the data rows, then the prior rows ``x / sigma`` (MAP).

    With more than one block of rows (:attr:`CalibrationProblem.blockwise`) the solver sees
    the same least-squares problem in ``n + 1`` rows: at every point the residual
    ``|r| e_1`` and, where the solver asks for the Jacobian, ``H [R; 0]``, with ``R`` the
    triangular factor of ``[J | r]`` (:meth:`CalibrationProblem.factor`) and ``H`` the
    reflection that takes its last column ``Q^T r`` to ``|r| e_1``. Norms, ``J^T J`` and
    ``J^T r`` are the whole problem's, so a Gauss-Newton, Levenberg-Marquardt or trust-region
    solver takes the same steps (to rounding), in memory of the unknowns, not the rows.
    ``row_weights`` (rows of the data then the prior): fixed factors of the rows (the IRLS of
    a blockwise robust fit).
    """

    def __init__(
        self,
        problem: CalibrationProblem,
        prior_sigma: np.ndarray | None,
        row_weights: np.ndarray | None = None,
    ):
        self.problem = problem
        n = problem.unknowns.n
        self.prior = None
        self.row_weights = row_weights
        if prior_sigma is not None:  # placement unknowns only: the device has no prior
            self.prior = np.zeros((len(prior_sigma), n))
            self.prior[np.arange(len(prior_sigma)), np.arange(len(prior_sigma))] = 1 / prior_sigma

    def weighted(self, row_weights: np.ndarray) -> _Objective:
        """The same objective with its rows multiplied by ``row_weights``."""
        out = _Objective(self.problem, None, row_weights)
        out.prior = self.prior
        return out

    def residual(self, x: np.ndarray) -> np.ndarray:
        r = self.problem.residual(x)
        return r if self.prior is None else np.concatenate([r, self.prior @ x])

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        J = self.problem.jacobian(x)
        return J if self.prior is None else np.vstack([J, self.prior])

    def gram_factor(self, x: np.ndarray) -> np.ndarray:
        """A matrix with the ``J^T J`` of :meth:`jacobian` (data and prior rows): the Jacobian
        itself for one block of rows, else an (n, n) triangular factor."""
        if not self.problem.blockwise:
            return self.jacobian(x)
        R = self.problem.gram_factor(x)
        return R if self.prior is None else _triangular(np.vstack([R, self.prior]))

    def solver_residual(self, x: np.ndarray) -> np.ndarray:
        """The residual the solver is given: the rows, or ``|r| e_1`` (r weighted)."""
        r = self.residual(x)
        if not self.problem.blockwise:
            return r
        if self.row_weights is not None:
            r = r * self.row_weights
        out = np.zeros(self.problem.unknowns.n + 1)
        out[0] = math.sqrt(float(r @ r))
        return out

    def solver_jacobian(self, x: np.ndarray) -> np.ndarray:
        """The Jacobian the solver is given, consistent with :meth:`solver_residual`."""
        if not self.problem.blockwise:
            return self.jacobian(x)
        w = self.row_weights
        n_data = self.problem.n_rows
        R = self.problem.factor(x, None if w is None else w[:n_data])
        if self.prior is not None:
            prior = np.column_stack([self.prior, self.prior @ x])
            if w is not None:
                prior *= w[n_data:, None]
            R = _triangular(np.vstack([R, prior]))
        return _reflect_to_first(R[:, -1]) @ R[:, :-1]


def _reflect_to_first(c: np.ndarray) -> np.ndarray:
    """(k, k) the orthogonal (Householder) matrix ``H`` with ``H c = |c| e_1``."""
    alpha = float(np.linalg.norm(c))
    v = c.astype(float)
    tail = float(v[1:] @ v[1:])
    if tail == 0.0 and v[0] >= 0.0:
        return np.eye(len(c))
    # v_1 = c_1 - |c| without cancellation when c_1 > 0
    v[0] = -tail / (v[0] + alpha) if v[0] > 0 else v[0] - alpha
    return np.eye(len(c)) - 2.0 * np.outer(v, v) / float(v @ v)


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
    loss_scale: float = 1.0,
) -> _Solution:
    """Run a registered solver with the statistical stop (``loss_scale``: the robust loss's
    scale in units of the weighted residuals)."""
    problem = objective.problem
    n = problem.unknowns.n
    if loss != "linear" and problem.blockwise:
        return _solve_irls(
            objective,
            x_start,
            solver=solver,
            loss=loss,
            max_nfev=max_nfev,
            floor=floor,
            loss_scale=loss_scale,
        )
    rho = LOSSES[loss]
    fun = objective.solver_residual
    tracker = _CostTracker(fun, x_start, floor=floor, rho=rho, scale=loss_scale)
    jac_before = problem.n_jacobians
    options: dict = dict(SOLVERS[solver])
    if loss != "linear":
        options["loss"] = loss
        options["f_scale"] = loss_scale
    try:
        sol = scipy.optimize.least_squares(
            tracker,
            x_start,
            jac=objective.solver_jacobian,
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


#: Rounds of a blockwise robust fit (IRLS), and the largest change of a row's weight that ends
#: them (measured on 300 poses: the fit within 1e-3 of its std of SciPy's robust trust-region
#: fit, in 11-12 rounds; tests/test_identify.py).
_IRLS_ROUNDS = 20
_IRLS_TOL = 1e-4


def _solve_irls(
    objective: _Objective,
    x_start: np.ndarray,
    *,
    solver: str,
    loss: str,
    max_nfev: int,
    floor: float,
    loss_scale: float,
) -> _Solution:
    """A robust fit of more than one block of rows: iteratively reweighted least squares.

    The rows' weights ``rho'(r^2 / s^2)`` are fixed at the current point and the weighted
    least-squares problem is solved (blockwise: :class:`_Objective`), until no weight changes
    by more than :data:`_IRLS_TOL` (at most :data:`_IRLS_ROUNDS` rounds). Its fixed point is
    the robust loss's minimum: the gradients ``sum rho' r dr/dx`` are the same.
    """
    slope = _LOSS_SLOPES[loss]
    x, njev, nfev = x_start, 0, 0
    r = objective.residual(x) / loss_scale
    weights = slope(r * r)
    for count in range(1, _IRLS_ROUNDS + 1):
        inner = objective.weighted(np.sqrt(weights))
        sol = _solve(inner, x, solver=solver, loss="linear", max_nfev=max_nfev, floor=floor)
        x, njev, nfev = sol.x, njev + sol.njev, nfev + sol.nfev
        r = objective.residual(x) / loss_scale
        new = slope(r * r)
        change = float(np.max(np.abs(new - weights), initial=0.0))
        weights = new
        if change <= _IRLS_TOL:
            message = f"IRLS: the weights settled after {count} rounds ({sol.message})"
            return _Solution(x, sol.converged, message, njev, nfev)
    message = (
        f"IRLS: the weights still changed by {change:.2g} after {_IRLS_ROUNDS} rounds "
        f"({sol.message})"
    )
    return _Solution(x, False, message, njev, nfev)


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
        covariance: (k, k) covariance of ``x`` at the solution, at the noise the residuals show:
            ``(J^T J / s2 + P^T P)^-1`` with ``J`` the weighted Jacobian, ``P`` the prior rows of
            a MAP fit (none for ML) and ``s2`` the reduced chi-square of the data rows (1 when
            the noise is estimated, or right).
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
        level: the unknown set (one of :data:`LEVELS`).
        noise: per residual unit (``"m"``, ``"rad"``) the noise std the fit weighted with [m or
            rad] (the given value, or the settled estimate).
        noise_given: per unit the value given by the caller, None where it was estimated.
        noise_estimate: per unit the estimate from the final residuals [m or rad] (reduced
            chi-square 1, :func:`prru_pin.calibration.diagnostics.estimate_noise`).
        noise_rounds: fits run (1 when the noise was given and the loss is linear).
        noise_markers: per marker of a set (``marker1`` ..) the position std [m] the fit
            weighted its rows with, when the markers were weighted each with its own; empty when
            they were weighted with the pooled ``noise["m"]``.
        marker_noise: per marker the estimate from the final residuals [m] and the test of
            whether they differ (:func:`prru_pin.calibration.diagnostics.marker_noise`); None
            for readings that are not a set of 2 or more markers.
        effective_unknowns: the unknowns the data rows pay for: the trace of the hat matrix
            (``k`` for ML, fewer for a MAP fit whose prior holds some directions).
        loss_scale: a robust loss's scale in weighted-residual units (1 when the noise is
            estimated: the weights are then the MAD's; 1 for the linear loss).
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
    level: str
    noise: dict[str, float]
    noise_given: dict[str, float | None]
    noise_estimate: dict[str, float]
    noise_rounds: int
    effective_unknowns: float
    loss_scale: float
    q: np.ndarray = field(repr=False)
    noise_markers: dict[str, float] = field(default_factory=dict)
    marker_noise: MarkerNoise | None = None

    @property
    def noise_scales(self) -> np.ndarray:
        """(kind.dim,) per residual row the factor of its unit's noise the fit weighted with
        (a marker's own std over the pooled one; 1 when pooled)."""
        kind = self.unknowns.em.kind
        scales = np.ones(kind.dim)
        for name, rows in kind.noise_groups:
            if name in self.noise_markers:
                scales[list(rows)] = self.noise_markers[name] / self.noise["m"]
        return scales

    @property
    def unknown_names(self) -> tuple[str, ...]:
        """Names of ``x``."""
        return self.unknowns.names

    @property
    def unknown_units(self) -> tuple[str, ...]:
        """Units of ``x`` (``"m"`` or ``"rad"``)."""
        return self.unknowns.units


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


def _reweighted(
    problem: CalibrationProblem, noise: dict[str, float], scales: np.ndarray
) -> CalibrationProblem:
    """The same problem weighted with another noise (the same unknowns and registration); the
    old one's cached evaluation and factors are dropped (it is not evaluated again, and its
    per-row arrays would stay beside the new one's: 0.3 GB a million rows)."""
    out = CalibrationProblem(
        problem.unknowns,
        problem.measurements,
        problem.device_M_base_initial,
        noise_position=noise["m"],
        noise_orientation=noise["rad"],
        warm=problem._warm,  # the rows' last solutions: the model is the same
        scales=scales,
    )
    problem._last = problem._jac = problem._factor = None
    return out


def _effective_unknowns(objective: _Objective, x: np.ndarray) -> float:
    """The trace of the hat matrix of the data rows: ``tr((J^T J + P^T P)^-1 J^T J)``, the
    number of unknowns the data pay for (``k`` without a prior)."""
    J = objective.problem.gram_factor(x)
    if objective.prior is None:
        return float(J.shape[1])
    F = J.T @ J
    return float(np.trace(np.linalg.solve(F + objective.prior.T @ objective.prior, F)))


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


def _statistics(objective: _Objective, x: np.ndarray, n_effective: float) -> _Statistics:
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
    admissible: str = "components",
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
    t0, chosen, steps = time.perf_counter(), _choose_solver(solver, loss), _steps(unknowns, level)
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
    rounds = _fit_rounds(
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
    scales, given = _given_marker_noise(meas.kind, marker_noise, given)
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
    noise, loss_scale, scales = _next_noise(
        r0, kind, noise, problem.scales, estimated, loss != "linear", 6.0, split=False
    )
    if estimated:
        problem = _reweighted(problem, noise, scales)
    return _Start(problem, noise, loss_scale, given, estimated, split, r0, weights0)


class _Rounds(NamedTuple):
    """The last fit of the noise rounds of :func:`calibrate`, and how they ended."""

    problem: CalibrationProblem
    fit: tuple
    noise: dict[str, float]
    loss_scale: float
    fits: int
    settled: bool
    change: float


def _steps(unknowns: str, level: str) -> tuple[int, ...]:
    """The derivation steps of an unknown set (checked, with the level)."""
    if unknowns not in _UNKNOWN_SETS:
        raise InvalidValueError("unknowns", unknowns, " or ".join(_UNKNOWN_SETS))
    if level not in LEVELS:
        raise InvalidValueError("level", level, ", ".join(LEVELS))
    return ALL_STEPS if unknowns == "identifiable" else (STEP_COMMUTING, STEP_OFFSET)


def _fit_rounds(
    problem, solver, loss, prior, max_nfev, noise, loss_scale, estimated, travel
) -> _Rounds:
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


def _noise_rounds(problem, solver, loss, prior, max_nfev, noise, loss_scale, estimated) -> _Rounds:
    """The rounds of :func:`_fit_rounds`, unwrapped."""
    kind = problem.em.kind
    robust = loss != "linear"
    (estimated, split), x = estimated, np.zeros(problem.unknowns.n)
    count = 0
    rows = np.isin(kind.residual_units, estimated)
    while True:
        count += 1
        fit = _fit(problem, solver, loss, prior, max_nfev, x, loss_scale)
        objective, x = fit[0], fit[1]
        if not (estimated or robust):
            return _Rounds(problem, fit, noise, loss_scale, count, True, 0.0)
        n_eff = _effective_unknowns(objective, x)
        new_noise, new_scale, scales = _next_noise(
            problem.residual(x), kind, noise, problem.scales, estimated, robust, n_eff, split
        )
        # the change of each row's std (a marker's own or its unit's) and of the robust scale
        ratio = problem.weights / _weights(kind, new_noise, scales)
        change = max([*np.abs(ratio[rows] - 1).tolist(), abs(new_scale / loss_scale - 1)])
        if change <= NOISE_RTOL or count == NOISE_ROUNDS:
            return _Rounds(problem, fit, noise, loss_scale, count, change <= NOISE_RTOL, change)
        noise, loss_scale = new_noise, new_scale
        problem = _reweighted(problem, noise, scales)


def _weights(kind, noise: dict[str, float], scales: np.ndarray) -> np.ndarray:
    """(kind.dim,) the row weights [1/m, 1/rad] of a noise and its rows' factors."""
    return kind.weights(noise["m"], noise["rad"]) / scales


#: The named choices of ``marker_noise`` (:func:`calibrate`).
_MARKER_NOISE = ("auto", "pooled")


def _given_marker_noise(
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


def _next_noise(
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
        weights = _weights(kind, noise, scales)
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


def _fit(
    problem: CalibrationProblem,
    solver: str,
    loss: str,
    prior: Prior | None,
    max_nfev: int,
    x0: np.ndarray,
    loss_scale: float,
):
    """ML, or MAP then ML once every direction is identified, from ``x0``; see
    :func:`calibrate`."""
    cp = problem.unknowns
    n_place = len(cp.indices)
    J0 = problem.gram_factor(x0)
    # the statistical stop applies at the noise level only: 0.5 chi-square / dof above 0.25
    # (noise-free data converge far below it, by the solver's own tests)
    floor = 0.25 * max(problem.n_rows - cp.n, 1)
    opts: dict = dict(
        solver=solver, loss=loss, max_nfev=max_nfev, floor=floor, loss_scale=loss_scale
    )
    ml = _Objective(problem, None)
    if prior is None:
        check_identifiable(J0, cp.names)
        sol = _solve(ml, x0, **opts)
        return ml, sol.x, sol, ()
    check_device(J0, cp.names, list(range(n_place, cp.n)))
    block = cp.em.measured_block
    # the measured frame's own block registers the data, and a joint's zero offset is set by
    # software, not machined (tens of mrad on real arms): their wide prior never binds (.prior)
    own = set(range(block.start, block.start + block.size)) | set(_offset_indices(cp.em))
    sigma = prior.sigma(cp.units[:n_place], tuple(int(i) in own for i in cp.indices))
    if not weak_directions(J0, cp.names, sigma, n_place):
        sol = _solve(ml, x0, **opts)
        weak = weak_directions(problem.gram_factor(sol.x), cp.names, sigma, n_place)
        return ml, sol.x, sol, weak
    mapped = _Objective(problem, sigma)
    sol = _solve(mapped, x0, **opts)
    weak = weak_directions(problem.gram_factor(sol.x), cp.names, sigma, n_place)
    if weak:  # the data still see some directions too little: keep the MAP point
        return mapped, sol.x, sol, weak
    # identified at the solution (e.g. a reflector off the axis it was guessed on): polish by ML
    polished = _solve(ml, sol.x, **opts)
    total = polished._replace(njev=sol.njev + polished.njev, nfev=sol.nfev + polished.nfev)
    return ml, polished.x, total, ()


def _result(
    problem, objective, x, sol, weak, cost0, solver, loss, prior, t0, level, given, estimated
) -> CalibrationResult:
    """The result of a fit, with its statistics and diagnostics."""
    cp, kind = problem.unknowns, problem.em.kind
    n_eff = _effective_unknowns(objective, x)
    stats = _statistics(objective, x, n_eff)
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
    with the conventional parameters (:func:`prru_pin.conventional.identify_conventional`).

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
