"""Complete, continuous error model (product of exponentials, local frames) and its Jacobian.

Error parameters (see README, "Error model"):

- every joint placement ``M_j = model.jointPlacements[j]`` (the URDF joint origin after fixed joints
  are merged) is perturbed on the right: ``M_j -> M_j exp(d_j)``, ``d_j`` a twist in the placement's
  local frame, 6 numbers ``vx, vy, vz`` [m] then ``wx, wy, wz`` [rad];
- each closure's ``frame_b`` gets its own error twist, restricted to the components its closure
  type sees (:attr:`prru_pin.closures.LoopClosure.anchor_components`: all six for ``6d``). The
  error of ``frame_a`` is absorbed by it: only ``aMb`` enters the closure, so perturbing a by
  ``exp(x)`` equals perturbing b by ``exp(-x)``;
- the measured frame gets the components its measurement kind sees
  (:attr:`prru_pin.measures.MeasurementKind.block_components`): a pose all six; a point its three
  translations ``x, y, z`` [m], which move the reflector point (a point has no orientation, so the
  frame's rotations about it are invisible).

Every block is thus a subset of a twist of its placement, applied as ``exp6``. The base frame is
absorbed by the first joint placement of each chain: a base-frame error is a common left factor of
those placements. Parameter order: joints in Pinocchio order, then closure anchors in closure
order, then the measured frame.

Jacobians: at an assembled configuration, the measured frame's variation follows from the closure
equations (implicit function theorem) with the actuated coordinates held:
``dX/dp = Y_p - Y_q[:, passive] G_q[:, passive]^-1 G_p`` with ``G`` the closure and ``Y`` the
measured frame's derivatives; parameter derivatives come from Pinocchio's kinematic regressors.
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
from .exceptions import InvalidValueError, UnknownNameError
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
        components: indices into ``vx, vy, vz, wx, wy, wz`` of its entries.
        labels: the entries' labels (``vx`` .. or ``x, y, z`` for a reflector point).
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

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names, ``"limb2_r3.wy"`` style."""
        return tuple(f"{b.name}.{label}" for b in self.blocks for label in b.labels)

    @property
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
        in the Pinocchio model (and in an exported URDF).

        Args:
            params: (n,) [m, rad] full parameter vector.

        Returns:
            The perturbed model; its ``q_home`` is the nominal home closed on the new model.
        """
        p = self.check_parameters(params)
        model = pin.Model(self.clm.model)
        for b in self.blocks:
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
    model = clm.model
    blocks, start = [], 0

    def add(name: str, placement: Placement, index: int, comps, labels) -> None:
        nonlocal start
        blocks.append(ParameterBlock(name, placement, index, start, tuple(comps), tuple(labels)))
        start += len(comps)

    for jid in range(1, model.njoints):
        add(model.names[jid], Placement.JOINT, jid, _ALL, TWIST_LABELS)
    for c in clm.closures:
        comps = c.anchor_components
        add(c.frame_b, Placement.FRAME, c.frame_b_id, comps, [TWIST_LABELS[i] for i in comps])
    add(
        clm.measured_frame,
        Placement.FRAME,
        clm.measured_frame_id,
        kind.block_components,
        kind.block_labels,
    )
    return ErrorModel(clm, kind, tuple(blocks))


def chain_exp(em: ErrorModel, params: np.ndarray | None, jac: np.ndarray) -> np.ndarray:
    """Derivative with respect to the parameters themselves at ``params != 0``.

    Pinocchio's regressors give derivatives with respect to a local twist at the current
    placement ``M exp(d)``; ``exp(d + e) = exp(d) exp(Jexp6(d) e)`` turns them into derivatives
    with respect to ``d``: each block's columns are right-multiplied by the block's columns of
    ``Jexp6(d)`` (an identity for blocks without rotation: translations commute).

    Args:
        em: the error model.
        params: (n,) [m, rad] the parameters the Jacobian was taken at (None: nominal, no-op).
        jac: (rows, n) a Jacobian with respect to local twists.

    Returns:
        (rows, n) the Jacobian with respect to ``params``.
    """
    if params is None:
        return jac
    out = jac.copy()
    for b in em.blocks:
        values = params[b.slice]
        if max(b.components) >= 3 and np.any(values):
            out[:, b.slice] = jac[:, b.slice] @ pin.Jexp6(b.twist(values))[:, list(b.components)]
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
    # also leaves joint Jacobians and frames at q (G_q has no rows on a closure-free model)
    _, G_q = linearize_closure(clm, q)
    model, data = clm.model, workspace(clm).data
    n_joint_params = 6 * (model.njoints - 1)
    anchors = em.blocks[model.njoints - 1 : model.njoints - 1 + len(clm.closures)]
    G_p = np.zeros((clm.n_constraints, em.n))
    oMf = data.oMf
    for rows, c, anchor in zip(clm.constraint_rows, clm.closures, anchors, strict=True):
        aMb = oMf[c.frame_a_id].actInv(oMf[c.frame_b_id])
        Ra = pin.computeFrameKinematicRegressor(model, data, c.frame_a_id, LOCAL)
        Rb = pin.computeFrameKinematicRegressor(model, data, c.frame_b_id, LOCAL)
        D = c.jacobian(aMb)
        G_p[rows, :n_joint_params] = D @ (Rb - aMb.inverse().action @ Ra)
        G_p[rows, anchor.slice] += D if anchor.size == 6 else D @ anchor.selector
    fid = clm.measured_frame_id
    Y_p = np.zeros((6, em.n))
    Y_p[:, :n_joint_params] = pin.computeFrameKinematicRegressor(model, data, fid, LOCAL)
    measured = em.measured_block
    Y_p[:, measured.slice] = measured.selector
    pas = clm.passive_idx
    if not len(pas):
        return chain_exp(em, params, Y_p)
    # implicit function theorem: G_q[:, pas] dq_pas = -G_p dp
    _, _, dqp_dp, info = dgesv(G_q[:, pas], -G_p)
    if info != 0:
        raise InvalidValueError("configuration", "singular closure", "a non-singular configuration")
    Jm = pin.getFrameJacobian(model, data, fid, LOCAL)
    return chain_exp(em, params, Y_p + Jm[:, pas] @ dqp_dp)


def identification_jacobian(
    em: ErrorModel, clm: ClosedLoopModel, q: np.ndarray, params: np.ndarray | None = None
) -> np.ndarray:
    """Analytic identification Jacobian: d(predicted reading) / d(params), device = ``base``.

    The derivative of ``em.kind``'s reading of the measured frame (a local twist for a pose, the
    reflector point in ``base`` for a point) with the actuators held; see :func:`twist_jacobian`
    for the arguments.

    Returns:
        (kind.dim, n): pose: d(local twist of the measured frame)/d(params), linear rows first;
        point: d(reflector point in ``base``)/d(params) [m per m or rad].
    """
    J = twist_jacobian(em, clm, q, params)
    if em.kind.reads_local_twist:  # a pose: the reading's derivative is the twist's, exactly
        return J
    return em.kind.reading_jacobian(pin.SE3(workspace(clm).measured)) @ J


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
        (reading in ``base`` as ``em.kind.predict``, forward kinematics).
    """
    clm = em.apply(params) if clm is None else clm
    fk = solve_forward_kinematics(clm, np.asarray(actuators, dtype=float), q_guess, tol=CLOSURE_TOL)
    return em.kind.predict(fk.oMplatform), fk


__all__ = [
    "ErrorModel",
    "ParameterBlock",
    "Placement",
    "build_error_model",
    "chain_exp",
    "identification_jacobian",
    "simulate_measurement",
    "stacked_jacobian",
    "twist_jacobian",
]
