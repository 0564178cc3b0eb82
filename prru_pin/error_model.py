"""Complete, continuous error model (product of exponentials, local frames) and its Jacobian.

Error parameters (see README, "Error model"):

- every joint placement ``M_j = model.jointPlacements[j]`` (the URDF joint origin after fixed joints
  are merged) is perturbed on the right: ``M_j -> M_j exp(d_j)``, ``d_j`` a twist in the placement's
  local frame, 6 numbers ``vx, vy, vz`` [m] then ``wx, wy, wz`` [rad];
- each closure's ``frame_b`` gets its own error twist, restricted to the components its closure
  type sees (:attr:`prru_pin.closures.LoopClosure.anchor_components`: all six for ``6d``). For a
  rigid closure the error of ``frame_a`` is absorbed by it: only ``aMb`` enters the closure, so
  perturbing a by ``exp(x)`` equals perturbing b by ``exp(-x)``. A closure that lets the frames
  turn (a ball, a hinge) keeps some of frame_a's components apart: they get a block of frame_a
  (:attr:`prru_pin.closures.LoopClosure.frame_a_components`, a ball's centre in each body);
- the measured frame gets the components its measurement kind sees
  (:attr:`prru_pin.measures.MeasurementKind.block_components`): a pose all six; a point its three
  translations ``x, y, z`` [m], which move the reflector point (a point has no orientation, so the
  frame's rotations about it are invisible). A marker set whose points are unknown
  (:attr:`prru_pin.measures.MeasurementKind.points_unknown`) has the points instead, 3 per marker
  (``marker1.x`` .. [m], displacements in the measured frame): a rigid motion of all of them is a
  change of the measured frame, so the frame's twist is not kept besides them. They move no
  frame of the robot (:meth:`ErrorModel.apply` leaves them out, their twist-Jacobian columns are
  zero): they move the readings, through :meth:`ErrorModel.measure`.

An overconstrained (redundant) closure system, whose equations are dependent (planar mechanisms,
parallelograms), assembles only for errors that keep the equations consistent: a component of a
placement error is kept when it moves the closure residual only within the range of the passive
closure Jacobian at generic assembled poses (for a planar mechanism: the in-plane translations and
the rotation about the normal), see :func:`admissible_components`.

Every block is thus a subset of a twist of its placement, applied as ``exp6``. The base frame is
absorbed by the first joint placement of each chain: a base-frame error is a common left factor of
those placements. Parameter order: joints in Pinocchio order, then closure anchors in closure
order (frame_b's block, then frame_a's when it has one), then the measured frame.

Jacobians: at an assembled configuration, the measured frame's variation follows from the closure
equations (implicit function theorem) with the actuated coordinates held:
``dX/dp = Y_p - Y_q[:, passive] G_q[:, passive]^+ G_p`` with ``G`` the closure and ``Y`` the
measured frame's derivatives (``^+`` the inverse, or for a redundant system the least-squares
solution in the closure Jacobian's row space, exact for admissible errors); parameter derivatives
come from Pinocchio's kinematic regressors.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike
from scipy.linalg.lapack import dgesv

from .conventions import TWIST_LABELS, TWIST_UNITS
from .exceptions import InvalidValueError, PrruError, UnknownNameError
from .kinematics import (
    CLOSURE_TOL,
    LOCAL,
    ForwardKinematics,
    assemble_home,
    linearize_closure,
    solve_forward_kinematics,
    workspace,
)
from .measures import MeasurementKind, measurement_kind
from .model import ClosedLoopModel

_ALL = (0, 1, 2, 3, 4, 5)


class Placement(enum.Enum):
    """What a parameter block perturbs."""

    JOINT = "joint"  #: a joint placement ``model.jointPlacements[index]``
    FRAME = "frame"  #: a frame placement ``model.frames[index].placement``


@dataclass(frozen=True)
class ParameterBlock:
    """One placement's error parameters: some components of a twist of that placement.

    Attributes:
        name: joint or frame (link) name.
        placement: what it perturbs (a joint or a frame placement).
        index: Pinocchio joint id or frame id.
        start: index of the block's first entry in the parameter vector.
        components: indices into ``vx, vy, vz, wx, wy, wz`` of its entries (the marker points of
            a measured block whose points are unknown: ``x, y, z`` of each marker, 0 1 2 each).
        labels: the entries' labels (``vx`` .. or ``x, y, z`` for a reflector point,
            ``marker1.x`` .. for unknown marker points).
    """

    name: str
    placement: Placement
    index: int
    start: int
    components: tuple[int, ...]
    labels: tuple[str, ...]

    @property
    def size(self) -> int:
        """Number of entries."""
        return len(self.components)

    @functools.cached_property
    def selector(self) -> np.ndarray:
        """(6, size) the columns of the 6x6 identity for the block's components (read-only)."""
        cols = np.eye(6)[:, list(self.components)]
        cols.setflags(write=False)
        return cols

    @property
    def slice(self) -> slice:
        """The block's entries in a parameter vector."""
        return slice(self.start, self.start + self.size)

    @property
    def units(self) -> tuple[str, ...]:
        """Unit of each entry."""
        return tuple(TWIST_UNITS[c] for c in self.components)

    def twist(self, values: np.ndarray) -> np.ndarray:
        """(6,) the placement twist of the block's entries (zeros elsewhere)."""
        full = np.zeros(6)
        full[list(self.components)] = values
        return full

    def error(self, values: np.ndarray) -> pin.SE3:
        """``exp6`` of the block's twist (an exact translation when it has no rotation)."""
        if len(self.components) == 6:  # the common case, on the hot path of every LM step
            return pin.exp6(values)
        if not self.components:  # a placement whose every error the loops cannot absorb
            return pin.SE3.Identity()
        if max(self.components) < 3:
            return pin.SE3(np.eye(3), self.twist(values)[:3])
        return pin.exp6(self.twist(values))


@dataclass(frozen=True, eq=False)
class ErrorModel:
    """The complete error model of a closed-loop robot and one measurement kind.

    Attributes:
        clm: the nominal model (never mutated).
        kind: the measurement kind (its block of the measured frame, its residual).
        blocks: the parameter blocks, in parameter order.
    """

    clm: ClosedLoopModel
    kind: MeasurementKind
    blocks: tuple[ParameterBlock, ...]

    @functools.cached_property
    def n(self) -> int:
        """Number of (full) error parameters."""
        return self.blocks[-1].start + self.blocks[-1].size

    @property
    def measured_block(self) -> ParameterBlock:
        """The block of the measured frame (the last one)."""
        return self.blocks[-1]

    @functools.cached_property
    def names(self) -> tuple[str, ...]:
        """Parameter names, ``"limb2_r3.wy"`` style; unknown marker points ``"marker1.x"``."""
        points = self.measured_block if self.kind.points_unknown else None
        return tuple(
            label if b is points else f"{b.name}.{label}" for b in self.blocks for label in b.labels
        )

    def measure(self, params: ArrayLike | None) -> MeasurementKind:
        """The measurement kind of the robot ``nominal + params``: ``kind`` with its marker
        points moved by the measured block when they are unknown, else ``kind`` itself.

        Args:
            params: (n,) [m, rad] full parameter vector, or None (nominal).
        """
        if params is None or not self.kind.points_unknown:
            return self.kind
        p = self.check_parameters(params)
        return self.kind.with_points_moved(p[self.measured_block.slice])

    def points_jacobian(
        self, kind: MeasurementKind, dMm: pin.SE3, measured: np.ndarray
    ) -> np.ndarray:
        """(kind.dim, n) d residual / d params of the unknown marker points (zero columns
        elsewhere) at a prediction ``dMm``: what the twist Jacobian does not carry.

        Args:
            kind: :meth:`measure` at the parameters.
            dMm: the predicted measured frame in the device frame.
            measured: (kind.width,) the reading.
        """
        out = np.zeros((kind.dim, self.n))
        if self.kind.points_unknown:
            out[:, self.measured_block.slice] = kind.points_jacobian(dMm, measured)
        return out

    @functools.cached_property
    def units(self) -> tuple[str, ...]:
        """Unit of each parameter (``"m"`` or ``"rad"``)."""
        return tuple(u for b in self.blocks for u in b.units)

    def block(self, name: str) -> ParameterBlock:
        """The block of a joint or frame name."""
        for b in self.blocks:
            if b.name == name:
                return b
        raise UnknownNameError("parameter block", name, [b.name for b in self.blocks])

    def index(self, name: str) -> int:
        """Index of a parameter name (``"limb2_r3.wy"``)."""
        names = self.names
        if name not in names:
            raise UnknownNameError("parameter", name, names)
        return names.index(name)

    @functools.cached_property
    def closure_columns(self) -> tuple[tuple[int, int | None], ...]:
        """Per closure, in closure order: the first local-layout column of its frame_b block and
        of its frame_a block (None for a closure whose frame_a errors are frame_b's)."""
        start = {
            b.index: 6 * k for k, b in enumerate(self.blocks) if b.placement is Placement.FRAME
        }
        return tuple(
            (start[c.frame_b_id], start.get(c.frame_a_id) if c.frame_a_components else None)
            for c in self.clm.closures
        )

    @functools.cached_property
    def local_index(self) -> np.ndarray:
        """(n,) the column of each parameter in the local-twist layout: 6 columns per block, in
        block order (block k's twist component c is column 6 k + c)."""
        return np.array(
            [6 * k + c for k, b in enumerate(self.blocks) for c in b.components], dtype=int
        )

    @functools.cached_property
    def n_local(self) -> int:
        """Number of columns of the local-twist layout (6 per block)."""
        return 6 * len(self.blocks)

    def check_parameters(self, params: ArrayLike) -> np.ndarray:
        """Validate a full parameter vector: (n,) finite."""
        p = np.asarray(params, dtype=float).reshape(-1)
        if p.shape != (self.n,) or not np.isfinite(p).all():
            raise InvalidValueError("parameters", f"shape {p.shape}", f"{self.n} finite values")
        return p

    def apply(self, params: ArrayLike) -> ClosedLoopModel:
        """A new closed-loop model with the error parameters applied (the nominal one is kept).

        A point block (position measure) moves the measured frame by ``(x, y, z)`` in its own axes,
        which moves the reflector point by the same vector: the whole calibrated robot then lives
        in the Pinocchio model (and in an exported URDF). Unknown marker points are no part of
        the robot: they are left out (see :meth:`measure`).

        Args:
            params: (n,) [m, rad] full parameter vector.

        Returns:
            The perturbed model; its ``q_home`` is the nominal home closed on the new model.
        """
        p = self.check_parameters(params)
        model = pin.Model(self.clm.model)
        points = self.measured_block if self.kind.points_unknown else None
        for b in self.blocks:
            if b is points:
                continue
            error = b.error(p[b.slice])
            if b.placement is Placement.JOINT:
                model.jointPlacements[b.index] = model.jointPlacements[b.index] * error
            else:
                frame = model.frames[b.index]
                frame.placement = frame.placement * error
                model.frames[b.index] = frame
        return assemble_home(dataclasses.replace(self.clm, model=model), self.clm.q_home)


def build_error_model(
    clm: ClosedLoopModel,
    measure: str | MeasurementKind = "pose",
    *,
    reflector: ArrayLike | None = None,
) -> ErrorModel:
    """The complete error model of a model: every joint placement, closure anchor, measured frame.

    Args:
        clm: the nominal model.
        measure: a measurement kind or its name (:func:`prru_pin.measures.measurement_kinds`).
        reflector: (3,) [m] nominal reflector point in the measured frame (kinds of a point);
            default the frame's origin.

    Returns:
        The error model.

    Raises:
        UnknownNameError: unknown measurement kind.
        InvalidValueError: bad reflector.
    """
    kind = measurement_kind(measure, reflector=reflector)
    kind.require_configured()
    em = ErrorModel(clm, kind, _blocks(clm, kind, None))
    if clm.n_constraints <= len(clm.passive_idx):  # a square closure system: every error assembles
        return em
    return ErrorModel(clm, kind, _blocks(clm, kind, admissible_components(em)))


def _blocks(
    clm: ClosedLoopModel, kind: MeasurementKind, keep: dict[tuple[Placement, int], set] | None
) -> tuple[ParameterBlock, ...]:
    """The parameter blocks in parameter order; ``keep`` restricts the components of the
    placements it names (the admissible ones of a redundant closure system)."""
    model = clm.model
    blocks: list[ParameterBlock] = []
    start = 0

    def add(name: str, placement: Placement, index: int, comps, labels=None) -> None:
        nonlocal start
        pairs = list(zip(comps, labels or [TWIST_LABELS[i] for i in comps], strict=True))
        if keep is not None and (placement, index) in keep:
            pairs = [(c, label) for c, label in pairs if c in keep[placement, index]]
        kept, kept_labels = tuple(c for c, _ in pairs), tuple(label for _, label in pairs)
        blocks.append(ParameterBlock(name, placement, index, start, kept, kept_labels))
        start += len(kept)

    for jid in range(1, model.njoints):
        add(model.names[jid], Placement.JOINT, jid, _ALL)
    for c in clm.closures:
        add(c.frame_b, Placement.FRAME, c.frame_b_id, c.anchor_components)
        if c.frame_a_components:
            add(c.frame_a, Placement.FRAME, c.frame_a_id, c.frame_a_components)
    # the measured frame is in no closure: its block is never restricted
    add(
        clm.measured_frame,
        Placement.FRAME,
        clm.measured_frame_id,
        kind.block_components,
        kind.block_labels,
    )
    names = [b.name for b in blocks]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise InvalidValueError(
            "error model",
            f"frames {', '.join(duplicated)} carry two parameter blocks",
            "closures whose frames are distinct links, and a measured frame in no closure",
        )
    return tuple(blocks)


#: A component is admissible when the closure residual it moves leaves the range of the passive
#: closure Jacobian by at most this much [m or rad per m or rad]: columns are O(0.1 - 1), rounding
#: leaves 1e-15, an inadmissible (out-of-plane) error leaves O(lever arm) >= 1e-3.
_ADMISSIBLE_TOL = 1e-9
#: Generic assembled poses the admissibility is decided at (besides home), seeded.
_ADMISSIBILITY_POSES = 3


def admissible_components(
    em: ErrorModel, configurations: Sequence[np.ndarray] | None = None
) -> dict[tuple[Placement, int], set[int]]:
    """The error components that keep a redundant closure system assemblable.

    A placement error ``dp`` keeps the loops closable with the actuators held when the closure
    residual it causes, ``G_p dp``, lies in the range of the passive closure Jacobian
    ``G_q[:, passive]``: the passive joints then absorb it. Each component (one column of
    ``G_p``) is tested at home and at generic poses (actuators drawn uniformly in half of their
    range, seeded), by the part of its column outside that range. Errors on placements in no loop
    (serial parts, the measured frame) are always kept.

    First order is not enough where the loops' consistency is itself a symmetry of the design
    (a Delta's parallelograms keep its platform from turning: a bar made longer by 1 mm still
    passes the first-order test, and breaks the loops by 1e-6): every component that passes it and
    moves a loop is then applied alone, at the prior's scale (1 mm or 1 mrad), and kept only if
    the loops still close at home to the solver's tolerance.

    Args:
        em: the (unrestricted) error model.
        configurations: assembled configurations to decide at; None: home and a few generic poses.

    Returns:
        ``{(placement, index): admissible components}`` for every block of ``em``.
    """
    clm = em.clm
    qs = list(configurations) if configurations is not None else _generic_poses(clm)
    outside, moved = np.zeros(em.n), np.zeros(em.n)
    pas = clm.passive_idx
    for q in qs:
        G_q, G_local = _closure_jacobians(em, clm, q)
        G_p = G_local[:, em.local_index]
        moved = np.maximum(moved, np.abs(G_p).max(axis=0))
        U, sv, _ = np.linalg.svd(G_q[:, pas], full_matrices=False)
        U = U[:, sv > sv[0] * 1e-10]  # the range: rank-revealing, rounding-level values dropped
        out = G_p - U @ (U.T @ G_p)
        outside = np.maximum(outside, np.linalg.norm(out, axis=0))
    keep = {}
    for b in em.blocks:
        kept = set()
        for k, c in enumerate(b.components):
            i = b.start + k
            if outside[i] <= _ADMISSIBLE_TOL and (moved[i] == 0.0 or _closes_when_applied(em, i)):
                kept.add(c)
        keep[b.placement, b.index] = kept
    return keep


#: The finite error each first-order admissible component is tried at [m or rad]: the prior's.
_ADMISSIBILITY_STEP = 1e-3


def _closes_when_applied(em: ErrorModel, index: int) -> bool:
    """Whether the loops still close at home with parameter ``index`` alone at 1 mm / 1 mrad."""
    params = np.zeros(em.n)
    params[index] = _ADMISSIBILITY_STEP
    try:
        em.apply(params)  # assembles the home of the perturbed model, or raises
    except PrruError:
        return False
    return True


def _generic_poses(clm: ClosedLoopModel) -> list[np.ndarray]:
    """Home and up to :data:`_ADMISSIBILITY_POSES` seeded generic assembled configurations."""
    rng = np.random.default_rng(0)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    half = 0.25 * (lim[:, 1] - lim[:, 0])
    qs = [clm.q_home]
    for _ in range(_ADMISSIBILITY_POSES):
        a = np.clip(home + rng.uniform(-half, half), lim[:, 0], lim[:, 1])
        try:
            qs.append(solve_forward_kinematics(clm, a).q)
        except PrruError:  # out of reach or another assembly mode: home and the others decide
            continue
    return qs


def chain_exp(em: ErrorModel, params: np.ndarray | None, jac: np.ndarray) -> np.ndarray:
    """Derivative with respect to the parameters themselves, from one with respect to the blocks'
    local twists.

    Pinocchio's regressors give derivatives with respect to a local twist at the current
    placement ``M exp(d)``; ``exp(d + e) = exp(d) exp(Jexp6(d) e)`` turns them into derivatives
    with respect to ``d``: each block's six columns are right-multiplied by the block's columns of
    ``Jexp6(d)``. At ``d = 0`` (or for a block without rotation: translations commute) that is
    picking the block's components. A block with only some components needs all six columns
    (``Jexp6`` mixes them), hence the local layout. Unknown marker points move no frame: their
    columns are zero (see :meth:`ErrorModel.points_jacobian`).

    Args:
        em: the error model.
        params: (n,) [m, rad] the parameters the Jacobian was taken at (None: nominal).
        jac: (rows, em.n_local) a Jacobian with respect to the blocks' local twists (6 columns per
            block, :attr:`ErrorModel.local_index`).

    Returns:
        (rows, n) the Jacobian with respect to ``params``.
    """
    out = jac[:, em.local_index]
    if em.kind.points_unknown:
        out[:, em.measured_block.slice] = 0.0
    if params is None:
        return out
    for k, b in enumerate(em.blocks):
        if em.kind.points_unknown and b is em.measured_block:
            continue
        values = params[b.slice]
        if b.size and max(b.components) >= 3 and np.any(values):
            Jexp = pin.Jexp6(b.twist(values))
            out[:, b.slice] = jac[:, 6 * k : 6 * k + 6] @ Jexp[:, list(b.components)]
    return out


def twist_jacobian(
    em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray, params: np.ndarray | None = None
) -> np.ndarray:
    """Analytic Jacobian of the measured frame's local twist at an assembled configuration.

    Args:
        em: the error model.
        clm: the model whose placements the Jacobian is taken at: ``em.clm`` (nominal) or
            ``em.apply(params)``.
        q: (nq,) [m, rad] configuration assembled on ``clm`` (closure residual <= 1e-12).
        params: (n,) the parameters ``clm`` was built with (None for the nominal model); used to
            differentiate ``exp(d_j)`` exactly at ``d_j != 0``.

    Returns:
        (6, n) d(local twist of the measured frame, in the measured frame) / d(params), linear
        rows first. Actuated coordinates are held; passive ones follow the closures.
    """
    return chain_exp(em, params, local_twist_jacobian(em, clm, q))


def local_twist_jacobian(em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray) -> np.ndarray:
    """:func:`twist_jacobian` with respect to the blocks' whole local twists, before
    :func:`chain_exp`.

    Returns:
        (6, em.n_local) d(local twist of the measured frame) / d(local twist of each block's
        placement), 6 columns per block in block order; the same arguments as
        :func:`twist_jacobian`. Leaves ``workspace(clm).data``'s frames at q.
    """
    return stacked_local_twist_jacobian(em, clm, np.asarray(q, dtype=float)[None, :])


def stacked_local_twist_jacobian(
    em: ErrorModel, clm: ClosedLoopModel, configurations: np.ndarray
) -> np.ndarray:
    """:func:`local_twist_jacobian` of each assembled configuration (m, nq) [m or rad], stacked:
    (6 m, em.n_local).

    A square closure system takes the compiled solver's Jacobian (one call for all rows; it
    differentiates the closures' Newton residual, which vanishes where theirs does: at an
    assembled q the two agree to the closure tolerance, tested); anything else, and any row it
    leaves (a singular closure Jacobian), Pinocchio's regressors row by row. Leaves
    ``workspace(clm).data``'s frames at the last row.
    """
    ws = workspace(clm)
    Q = np.atleast_2d(configurations)
    if ws.kernel is not None and len(Q):
        stacked = ws.kernel.local_twist_jacobians(Q, em.n_local, em.closure_columns)
        if stacked is not None:
            pin.framesForwardKinematics(clm.model, ws.data, Q[-1])
            return stacked
    return np.vstack([_local_twist_jacobian(em, clm, q) for q in Q])


def _local_twist_jacobian(em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray) -> np.ndarray:
    """:func:`local_twist_jacobian` from Pinocchio's kinematic regressors."""
    model, data = clm.model, workspace(clm).data
    if clm.closures:
        G_q, G_p = _closure_jacobians(em, clm, q)  # leaves data at q
    else:  # a serial or tree robot: the regressor needs the placements only
        pin.framesForwardKinematics(model, data, q)
    fid = clm.measured_frame_id
    Y_p = np.zeros((6, em.n_local))
    # joint blocks come first, one per joint in joint order: the regressor's columns as they are
    Y_p[:, : 6 * (model.njoints - 1)] = pin.computeFrameKinematicRegressor(model, data, fid, LOCAL)
    Y_p[:, em.n_local - 6 :] = np.eye(6)  # the measured frame's own twist: the last block
    pas = clm.passive_idx
    if not len(pas):
        return Y_p
    # implicit function theorem: G_q[:, pas] dq_pas = -G_p dp, so the measured frame moves by
    # Jm_pas G_pas^-1 (-G_p) dp: its 6 rows solved first (6 right-hand sides, not n_local)
    Jm = pin.getFrameJacobian(model, data, fid, LOCAL)
    return Y_p - _passive_rows(G_q[:, pas], Jm[:, pas]) @ G_p


def _closure_jacobians(
    em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(n_eq, nv) closure Jacobian ``G_q`` and (n_eq, em.n_local) parameter Jacobian ``G_p`` at
    q, with respect to the blocks' local twists.

    Leaves ws.data with joint Jacobians and frames at q. Each closure's rows differentiate its
    residual for right perturbations: the joint placements through the kinematic regressors of
    frame_b and frame_a (``xi = v_b - Ad(bMa) v_a``), frame_b's block directly and frame_a's block
    as ``-Ad(bMa)`` of it.
    """
    _, G_q = linearize_closure(clm, q)  # G_q has no rows on a closure-free model
    model, data = clm.model, workspace(clm).data
    n_joint = 6 * (model.njoints - 1)
    G_p = np.zeros((clm.n_constraints, em.n_local))
    oMf = data.oMf
    for rows, c, (b_start, a_start) in zip(
        clm.constraint_rows, clm.closures, em.closure_columns, strict=True
    ):
        aMb = oMf[c.frame_a_id].actInv(oMf[c.frame_b_id])
        Ra = pin.computeFrameKinematicRegressor(model, data, c.frame_a_id, LOCAL)
        Rb = pin.computeFrameKinematicRegressor(model, data, c.frame_b_id, LOCAL)
        D = c.jacobian(aMb)
        bMa_action = aMb.inverse().action
        G_p[rows, :n_joint] = D @ (Rb - bMa_action @ Ra)
        G_p[rows, b_start : b_start + 6] = D
        if a_start is not None:
            G_p[rows, a_start : a_start + 6] = -D @ bMa_action
    return G_q, G_p


def _passive_rows(G_pas: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``rows G_pas^-1`` (k, n_eq) for a square closure system, else ``rows pinv(G_pas)``.

    A redundant system's rows are dependent; for an admissible right-hand side r (in the range
    of ``G_pas``) the least-squares solution ``pinv(G_pas) r`` is the exact one, unique since
    ``G_pas`` has full column rank at an assembled, non-singular configuration. Solved as the
    transposed system ``G_pas^T X = rows^T`` (the minimum-norm solution when ``G_pas`` is tall:
    ``X^T = rows pinv(G_pas)``).
    """
    if G_pas.shape[0] == G_pas.shape[1]:
        _, _, x, info = dgesv(G_pas.T, rows.T)
        if info == 0:
            return x.T
    else:
        x, _, rank, _ = np.linalg.lstsq(G_pas.T, rows.T, rcond=None)
        if rank == G_pas.shape[1]:
            return x.T
    raise InvalidValueError("configuration", "singular closure", "a non-singular configuration")


def identification_jacobian(
    em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray, params: np.ndarray | None = None
) -> np.ndarray:
    """Analytic identification Jacobian: d(predicted reading) / d(params), device = ``base``.

    The derivative of ``em.kind``'s reading of the measured frame (a local twist for a pose, the
    reflector point in ``base`` for a point) with the actuators held; see :func:`twist_jacobian`
    for the arguments.

    Returns:
        (kind.dim, n): pose: d(local twist of the measured frame)/d(params), linear rows first;
        point: d(reflector point in ``base``)/d(params) [m per m or rad] (a marker set: each
        marker's, the unknown points' columns included).
    """
    J = twist_jacobian(em, clm, q, params)
    if em.kind.reads_local_twist:  # a pose: the reading's derivative is the twist's, exactly
        return J
    kind, oMm = em.measure(params), pin.SE3(workspace(clm).measured)
    J = kind.reading_jacobian(oMm) @ J
    if kind.points_unknown:  # the reading moves with the points: minus the residual's derivative
        J -= em.points_jacobian(kind, oMm, kind.predict(oMm))
    return J


def stacked_jacobian(
    em: ErrorModel,
    configurations: Sequence[np.ndarray] | np.ndarray,
    clm: ClosedLoopModel | None = None,
    params: np.ndarray | None = None,
) -> np.ndarray:
    """Identification Jacobians of several configurations stacked: (m * kind.dim, n)."""
    clm = em.clm if clm is None else clm
    return np.vstack([identification_jacobian(em, clm, q, params) for q in configurations])


def simulate_measurement(
    em: ErrorModel,
    params: ArrayLike,
    actuators: ArrayLike,
    *,
    clm: ClosedLoopModel | None = None,
    q_guess: np.ndarray | None = None,
) -> tuple[np.ndarray, ForwardKinematics]:
    """Noise-free reading of the robot ``nominal + params`` at given actuator positions.

    Args:
        em: the error model.
        params: (n,) [m, rad] error parameters of the robot.
        actuators: (n_act,) [m or rad].
        clm: ``em.apply(params)`` if already built (saves its construction).
        q_guess: warm start for the forward kinematics.

    Returns:
        (reading in ``base`` as ``em.measure(params).predict``, forward kinematics).
    """
    clm = em.apply(params) if clm is None else clm
    fk = solve_forward_kinematics(clm, np.asarray(actuators, dtype=float), q_guess, tol=CLOSURE_TOL)
    return em.measure(params).predict(fk.oMplatform), fk


__all__ = [
    "ErrorModel",
    "ParameterBlock",
    "Placement",
    "admissible_components",
    "build_error_model",
    "chain_exp",
    "identification_jacobian",
    "local_twist_jacobian",
    "simulate_measurement",
    "stacked_jacobian",
    "twist_jacobian",
]
