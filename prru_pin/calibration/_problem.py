"""The unknowns of a CMC calibration and its residual and analytic Jacobian.

:class:`CalibrationParameters` are the identified unknowns: the minimal placement parameters
(:func:`calibration_parameters`, or one of the nested :data:`LEVELS`, :func:`level_parameters`)
then the device twist ``xi`` (``device_M_base = device_M_base_initial * exp6(xi)``).
:class:`CalibrationProblem` evaluates the noise-weighted residuals and their Jacobian at an
unknown vector, a block of rows at a time (:func:`prru_pin.kinematics.row_blocks`), and reduces
a fit of more than one block to the triangular factor of ``[J | r]``
(:meth:`CalibrationProblem.factor`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..conventions import DEVICE_PARAMETERS
from ..error_model import ErrorModel, chain_exp, stacked_local_twist_jacobian
from ..exceptions import InvalidValueError
from ..identifiability import (
    STEP_COMMUTING,
    STEP_OFFSET,
    MinimalParameters,
    RemovedParameter,
    base_frame_directions,
    minimal_parameters,
    remove_directions,
)
from ..kinematics import (
    ForwardKinematics,
    WarmStarts,
    row_blocks,
    solve_forward_kinematics_blocks,
)
from ..measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements
from ..model import ClosedLoopModel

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


def offset_indices(em: ErrorModel) -> list[int]:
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
    - ``"offsets"``: + one zero offset per actuated joint (:func:`offset_indices`);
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
        chosen |= set(offset_indices(em))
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
            out = triangular(np.vstack([out, block]))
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

    def reweighted(self, noise: dict[str, float], scales: np.ndarray) -> CalibrationProblem:
        """The same problem weighted with another noise (``noise``: per unit ``"m"``, ``"rad"``
        the std [m], [rad]; ``scales``: (kind.dim,) the rows' factors), the same unknowns and
        registration; this one's cached evaluation and factors are dropped (it is not evaluated
        again, and its per-row arrays would stay beside the new one's: 0.3 GB a million rows)."""
        out = CalibrationProblem(
            self.unknowns,
            self.measurements,
            self.device_M_base_initial,
            noise_position=noise["m"],
            noise_orientation=noise["rad"],
            warm=self._warm,  # the rows' last solutions: the model is the same
            scales=scales,
        )
        self._last = self._jac = self._factor = None
        return out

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


def triangular(A: np.ndarray) -> np.ndarray:
    """(k, k) the upper-triangular ``R`` of the QR of ``A`` (rows, k), padded with zero rows
    when ``A`` has fewer rows than columns."""
    R = np.asarray(np.linalg.qr(A, mode="r"))
    k = R.shape[1]
    return R if R.shape[0] == k else np.vstack([R, np.zeros((k - R.shape[0], k))])


__all__ = [
    "LEVELS",
    "CalibrationParameters",
    "CalibrationProblem",
    "Evaluation",
    "calibration_parameters",
    "level_parameters",
    "offset_indices",
    "triangular",
]
