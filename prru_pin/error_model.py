"""Complete, continuous error model (product of exponentials, local frames) and its Jacobian.

Error parameters (see README, "Error model"):

- every joint placement ``M_j = model.jointPlacements[j]`` (the URDF joint origin after fixed joints
  are merged) is perturbed on the right: ``M_j -> M_j exp(d_j)``, ``d_j`` a twist in the placement's
  local frame, 6 numbers ``vx, vy, vz`` [m] then ``wx, wy, wz`` [rad];
- each closure's ``frame_b`` gets its own 6-vector (``parent_M_b -> parent_M_b exp(d_b)``). The
  error of ``frame_a`` is absorbed by it: only ``aMb`` enters the closure, so perturbing a by
  ``exp(x)`` equals perturbing b by ``exp(-x)``;
- the measured frame: for pose measurements its own 6-vector; for position measurements a
  3-vector ``x, y, z`` [m], the error of the reflector point in the measured frame (a point has no
  orientation, so the 3 rotations of the frame are absorbed by the point).

The base frame is absorbed by the first joint placement of each chain: a base-frame error is a
common left factor of those placements. Parameter order: joints in Pinocchio order, then closure
anchors in closure order, then the measured frame.

Jacobians: at an assembled configuration, the measurement's variation follows from the closure
equations (implicit function theorem) with the actuated coordinates held:
``dy/dp = Y_p - Y_q[:, passive] G_q[:, passive]^-1 G_p`` with ``G`` the closure and ``Y`` the
measurement derivatives; parameter derivatives come from Pinocchio's kinematic regressors.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv

from .exceptions import InvalidValueError, UnknownNameError
from .kinematics import (
    CLOSURE_TOL,
    LOCAL,
    ForwardKinematics,
    linearize_closure,
    solve_closure,
    solve_forward_kinematics,
)
from .model import ClosedLoopModel

#: Measurement kinds.
MEASURES = ("pose", "position")
_TWIST = ("vx", "vy", "vz", "wx", "wy", "wz")
_POINT = ("x", "y", "z")


@dataclass(frozen=True)
class ParameterBlock:
    """One placement's error parameters.

    Attributes:
        name: joint or frame (link) name.
        kind: ``"joint"`` (joint placement), ``"frame"`` (frame placement, 6-D) or ``"point"``
            (reflector point of the measured frame, 3-D).
        index: Pinocchio joint id or frame id.
        start: index of the block's first entry in the parameter vector.
        size: 6 or 3.
    """

    name: str
    kind: str
    index: int
    start: int
    size: int

    @property
    def slice(self) -> slice:
        """The block's entries in a parameter vector."""
        return slice(self.start, self.start + self.size)


@dataclass
class ErrorModel:
    """The complete error model of a closed-loop robot and one measurement kind.

    Attributes:
        clm: the nominal model (never mutated).
        measure: ``"pose"`` or ``"position"``.
        reflector: (3,) [m] nominal reflector point in the measured frame (position measure).
        blocks: the parameter blocks, in parameter order.
    """

    clm: ClosedLoopModel
    measure: str
    reflector: np.ndarray
    blocks: tuple[ParameterBlock, ...]

    @property
    def n(self) -> int:
        """Number of (full) error parameters."""
        return self.blocks[-1].start + self.blocks[-1].size

    @property
    def n_measure(self) -> int:
        """Rows per pose of a measurement: 6 (pose) or 3 (position)."""
        return 6 if self.measure == "pose" else 3

    @property
    def names(self) -> tuple[str, ...]:
        """Parameter names, ``"limb2_r3.wy"`` style."""
        out = []
        for b in self.blocks:
            comps = _POINT if b.kind == "point" else _TWIST
            out += [f"{b.name}.{c}" for c in comps]
        return tuple(out)

    @property
    def units(self) -> tuple[str, ...]:
        """Unit of each parameter (``"m"`` or ``"rad"``)."""
        out = []
        for b in self.blocks:
            out += ["m"] * 3 if b.kind == "point" else ["m"] * 3 + ["rad"] * 3
        return tuple(out)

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

    def check_parameters(self, params: np.ndarray) -> np.ndarray:
        """Validate a full parameter vector: (n,) finite."""
        p = np.asarray(params, dtype=float).reshape(-1)
        if p.shape != (self.n,) or not np.isfinite(p).all():
            raise InvalidValueError("parameters", f"shape {p.shape}", f"{self.n} finite values")
        return p

    def apply(self, params: np.ndarray) -> ClosedLoopModel:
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
            if b.kind == "joint":
                model.jointPlacements[b.index] = model.jointPlacements[b.index] * pin.exp6(
                    p[b.slice]
                )
                continue
            frame = model.frames[b.index]
            if b.kind == "frame":
                frame.placement = frame.placement * pin.exp6(p[b.slice])
            else:
                frame.placement = frame.placement * pin.SE3(np.eye(3), p[b.slice])
            model.frames[b.index] = frame
        clm = dataclasses.replace(self.clm, model=model, q_home=self.clm.q_home.copy())
        if clm.closures:  # a serial (closure-free) model has nothing to close
            clm.q_home = solve_closure(clm, self.clm.q_home).q
        return clm

    def measure_pose(self, fk: ForwardKinematics) -> np.ndarray:
        """Predicted measurement of an assembled configuration, in ``base``.

        Returns:
            pose measure: (7,) position [m] and quaternion ``xyzw`` of the measured frame;
            position measure: (3,) [m] the reflector point.
        """
        if self.measure == "pose":
            return pin.SE3ToXYZQUAT(fk.oMplatform)
        return fk.oMplatform.act(self.reflector)


def build_error_model(
    clm: ClosedLoopModel, measure: str = "pose", *, reflector: np.ndarray | None = None
) -> ErrorModel:
    """The complete error model of a model: every joint placement, closure anchor, measured frame.

    Args:
        clm: the nominal model.
        measure: ``"pose"`` (6-D pose of the measured frame) or ``"position"`` (one point).
        reflector: (3,) [m] nominal reflector point in the measured frame (position measure);
            default the frame's origin.

    Returns:
        The error model.

    Raises:
        InvalidValueError: unknown measure or bad reflector.
    """
    if measure not in MEASURES:
        raise InvalidValueError("measure", measure, " or ".join(MEASURES))
    refl = np.zeros(3) if reflector is None else np.asarray(reflector, dtype=float).reshape(-1)
    if refl.shape != (3,) or not np.isfinite(refl).all():
        raise InvalidValueError("reflector", refl.tolist(), "3 finite values [m]")
    model = clm.model
    blocks, start = [], 0
    for jid in range(1, model.njoints):
        blocks.append(ParameterBlock(model.names[jid], "joint", jid, start, 6))
        start += 6
    for c in clm.closures:
        blocks.append(ParameterBlock(c.frame_b, "frame", c.frame_b_id, start, 6))
        start += 6
    kind, size = ("frame", 6) if measure == "pose" else ("point", 3)
    blocks.append(ParameterBlock(clm.measured_frame, kind, clm.measured_frame_id, start, size))
    return ErrorModel(clm, measure, refl, tuple(blocks))


def chain_exp(em: ErrorModel, params: np.ndarray | None, jac: np.ndarray) -> np.ndarray:
    """Derivative with respect to the parameters themselves at ``params != 0``.

    Pinocchio's regressors give derivatives with respect to a local twist at the current
    placement ``M exp(d)``; ``exp(d + e) = exp(d) exp(Jexp6(d) e)`` turns them into derivatives
    with respect to ``d``: each 6-column block is right-multiplied by ``Jexp6(d)``.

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
        if b.size == 6 and np.any(params[b.slice]):
            out[:, b.slice] = jac[:, b.slice] @ pin.Jexp6(params[b.slice])
    return out


def identification_jacobian(
    em: ErrorModel,
    clm: ClosedLoopModel,
    q: np.ndarray,
    params: np.ndarray | None = None,
) -> np.ndarray:
    """Analytic identification Jacobian at an assembled configuration.

    Args:
        em: the error model.
        clm: the model whose placements the Jacobian is taken at: ``em.clm`` (nominal) or
            ``em.apply(params)``.
        q: (nq,) [m, rad] configuration assembled on ``clm`` (closure residual <= 1e-12).
        params: (n,) the parameters ``clm`` was built with (None for the nominal model); used to
            differentiate ``exp(d_j)`` exactly at ``d_j != 0``.

    Returns:
        pose measure: (6, n) d(local twist of the measured frame)/d(params), linear rows first,
        in the measured frame; position measure: (3, n) d(reflector point in ``base``)/d(params).
        Actuated coordinates are held; passive ones follow the closure.
    """
    model, data = clm.model, clm.data
    # also leaves joint Jacobians and frames at q (G_q has no rows on a closure-free model)
    _, G_q = linearize_closure(clm, q)
    pas = clm.passive_idx
    n_joint_params = 6 * (model.njoints - 1)
    G_p = np.zeros((clm.n_constraints, em.n))
    oMf = data.oMf
    for k, c in enumerate(clm.closures):
        aMb = oMf[c.frame_a_id].actInv(oMf[c.frame_b_id])
        Ra = pin.computeFrameKinematicRegressor(model, data, c.frame_a_id, LOCAL)
        Rb = pin.computeFrameKinematicRegressor(model, data, c.frame_b_id, LOCAL)
        rows = slice(6 * k, 6 * k + 6)
        Jl = pin.Jlog6(aMb)
        G_p[rows, :n_joint_params] = Jl @ (Rb - aMb.inverse().action @ Ra)
        G_p[rows, em.blocks[model.njoints - 1 + k].slice] += Jl
    fid = clm.measured_frame_id
    Jm = pin.getFrameJacobian(model, data, fid, LOCAL)
    Rm = pin.computeFrameKinematicRegressor(model, data, fid, LOCAL)
    Y_p = np.zeros((6, em.n))
    Y_p[:, :n_joint_params] = Rm
    last = em.blocks[-1]
    if em.measure == "pose":
        Y_p[:, last.slice] = np.eye(6)
        out_map = None
    else:
        # point in base = oMf * point: d = R (v + w x point) for a local twist (v, w)
        out_map = oMf[fid].rotation @ np.hstack([np.eye(3), -pin.skew(em.reflector)])
    J = Y_p
    if len(pas):
        # implicit function theorem: G_q[:, pas] dq_pas = -G_p dp
        _, _, dqp_dp, info = dgesv(G_q[:, pas], -G_p)
        if info != 0:
            raise InvalidValueError(
                "configuration", "singular closure", "a non-singular configuration"
            )
        J = Y_p + Jm[:, pas] @ dqp_dp
    if out_map is not None:
        J = out_map @ J
        J[:, last.slice] += oMf[fid].rotation
    return chain_exp(em, params, J)


def stacked_jacobian(
    em: ErrorModel, configurations: np.ndarray, clm: ClosedLoopModel | None = None, params=None
) -> np.ndarray:
    """Identification Jacobians of several configurations stacked: (m * n_measure, n)."""
    clm = em.clm if clm is None else clm
    return np.vstack([identification_jacobian(em, clm, q, params) for q in configurations])


def simulate_measurement(
    em: ErrorModel,
    params: np.ndarray,
    actuators: np.ndarray,
    *,
    clm: ClosedLoopModel | None = None,
    q_guess: np.ndarray | None = None,
) -> tuple[np.ndarray, ForwardKinematics]:
    """Noise-free measurement of the robot ``nominal + params`` at given actuator positions.

    Args:
        em: the error model.
        params: (n,) [m, rad] error parameters of the robot.
        actuators: (n_act,) [m or rad].
        clm: ``em.apply(params)`` if already built (saves its construction).
        q_guess: warm start for the forward kinematics.

    Returns:
        (measurement, forward kinematics): the measurement as :meth:`ErrorModel.measure_pose`.
    """
    clm = em.apply(params) if clm is None else clm
    fk = solve_forward_kinematics(clm, actuators, q_guess, tol=CLOSURE_TOL)
    return em.measure_pose(fk), fk


__all__ = [
    "MEASURES",
    "ErrorModel",
    "ParameterBlock",
    "build_error_model",
    "chain_exp",
    "identification_jacobian",
    "simulate_measurement",
    "stacked_jacobian",
]
