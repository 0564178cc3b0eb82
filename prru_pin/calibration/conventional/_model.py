"""The conventional model's limbs: design constants read from the nominal robot, and the
ideal-joint Pinocchio model that realises a parameter vector.

See :mod:`prru_pin.calibration.conventional` for the limb geometry and the parameters.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ...exceptions import InvalidValueError, UnknownNameError
from ...kinematics import solve_closure
from ...model import ClosedLoopModel

#: Parameter names of one limb, in order (see the module doc).
LIMB_PARAMETERS = (
    "b_x",
    "b_y",
    "b_z",
    "u_rot_r",
    "u_rot_t",
    "q0",
    "L1",
    "L2",
    "c_x",
    "c_y",
    "c_z",
    "n_rot_s",
    "n_rot_t",
)
#: Unit of each of :data:`LIMB_PARAMETERS`.
LIMB_UNITS = ("m", "m", "m", "rad", "rad", "m", "m", "m", "m", "m", "m", "rad", "rad")
#: Parameters per limb.
PER_LIMB = len(LIMB_PARAMETERS)
#: Relative tolerance of the ideal-joint checks on the nominal model (parallel, perpendicular,
#: intersecting axes) [m / m and rad].
_DESIGN_TOL = 1e-9


@dataclass(frozen=True)
class LimbDesign:
    """Indices and design constants of one PRRU limb (read from the nominal model).

    Attributes:
        name: ``"limb1"``, ... (the parameter prefix).
        actuator: name of the actuated (prismatic) joint.
        joints: Pinocchio joint ids of P, R1, R2, R3, R4.
        u0: (3,) nominal rail direction in ``base``.
        t0: (3,) design tangent = nominal R1 axis in ``base`` (perpendicular to ``u0``).
        rail_axes: (3, 2) rotation axes of ``u_rot_r`` (``t0 x u0``) and ``u_rot_t`` (``t0``).
        beta: [rad] angle about ``w`` from the R3 axis to the link-2 direction.
        s_sign: +1 or -1: ``s = s_sign * normalise(w x n)``.
        branch: +1 or -1: ``t = u.d + branch * sqrt(disc)``.
        n_axes: (3, 2) rotation axes of ``n_rot_s`` and ``n_rot_t`` in the platform frame.
        n0: (3,) nominal R4 axis in the platform frame.
        pRu0: (3, 3) nominal orientation of the U frame (R4 joint frame) in the platform frame.
        link1_dir, link2_dir: (3,) unit translations of the R2 and R3 joint placements.
        r1_offset: (3,) translation of the R1 joint placement (in the carriage frame).
        end_frame: frame id of the limb's closure frame (None for the limb carrying the platform).
        anchor_frame: frame id of the closure's frame on the platform (None for the carrier).
        end_placement: R4 joint -> ``end_frame`` placement (identity for the carrier).
    """

    name: str
    actuator: str
    joints: tuple[int, int, int, int, int]
    u0: np.ndarray
    t0: np.ndarray
    rail_axes: np.ndarray
    beta: float
    s_sign: float
    branch: float
    n_axes: np.ndarray
    n0: np.ndarray
    pRu0: np.ndarray
    link1_dir: np.ndarray
    link2_dir: np.ndarray
    r1_offset: np.ndarray
    end_frame: int | None
    anchor_frame: int | None
    end_placement: pin.SE3 = field(repr=False)


@dataclass(frozen=True)
class ConventionalModel:
    """The conventional ideal-joint model of a closed-loop robot with PRRU limbs.

    Attributes:
        nominal: the nominal closed-loop model it was read from (never mutated).
        names: (n,) parameter names, ``limb{i}.<name>`` (see the module doc), limb after limb.
        units: (n,) ``"m"`` or ``"rad"``.
        values0: (n,) nominal parameter values [m, rad].
        limbs: design constants, one per actuated joint.
        carrier: index in ``limbs`` of the limb the platform hangs from in the Pinocchio tree.
    """

    nominal: ClosedLoopModel
    names: tuple[str, ...]
    units: tuple[str, ...]
    values0: np.ndarray
    limbs: tuple[LimbDesign, ...]
    carrier: int

    @property
    def n(self) -> int:
        """Number of conventional parameters (13 per limb)."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of a parameter name (``"limb2.L1"``)."""
        if name not in self.names:
            raise UnknownNameError("conventional parameter", name, self.names)
        return self.names.index(name)

    def check_parameters(self, theta: ArrayLike) -> np.ndarray:
        """Validate a parameter vector: (n,) finite, lengths ``L1, L2`` positive.

        Raises:
            InvalidValueError: wrong shape, not finite, or a non-positive length.
        """
        th = np.asarray(theta, dtype=float).reshape(-1)
        if th.shape != (self.n,) or not np.isfinite(th).all():
            raise InvalidValueError("theta", f"shape {th.shape}", f"{self.n} finite values")
        lengths = th.reshape(-1, PER_LIMB)[:, 6:8]
        if (lengths <= 0).any():
            raise InvalidValueError("theta (L1, L2)", lengths.tolist(), "positive lengths [m]")
        return th


# --------------------------------------------------------------------------------------------
# Building the model
# --------------------------------------------------------------------------------------------
def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _design_error(what: str, value: float) -> InvalidValueError:
    return InvalidValueError(
        "nominal model",
        f"{what} = {value:.3e}",
        "an ideal PRRU design (the conventional model needs the designed parallel, perpendicular "
        "and intersecting axes; build it from the nominal model, not a perturbed one)",
    )


def _check_small(what: str, value: float, scale: float = 1.0) -> None:
    if abs(value) > _DESIGN_TOL * scale:
        raise _design_error(what, value)


def _limb_chain(clm: ClosedLoopModel, actuator: str) -> tuple[int, int, int, int, int]:
    """Joint ids P, R1..R4 of the serial chain that starts at an actuated joint."""
    model = clm.model
    parents = list(model.parents)
    jid = model.getJointId(actuator)
    chain = [jid]
    topology = (
        "the conventional model is the 3-PRRU's inverse-kinematics limb model: every actuated "
        "joint starts a limb from the base (a prismatic rail, then two links and a U joint: "
        "P-R-R-R-R) closed on the platform, and its parameters are the rails, links and U "
        "centres of those limbs; a robot without such limbs (a serial arm, another mechanism) "
        "has no conventional model: use --model cmc"
    )
    if parents[jid] != 0 or clm.joint_kind(actuator) != "prismatic":
        raise InvalidValueError("limb topology", actuator, topology)
    for _ in range(4):
        children = [k for k in range(1, model.njoints) if parents[k] == chain[-1]]
        if len(children) != 1 or clm.joint_kind(model.names[children[0]]) != "revolute":
            raise InvalidValueError("limb topology", actuator, topology)
        chain.append(children[0])
    if any(parents[k] == chain[-1] for k in range(1, model.njoints)):
        raise InvalidValueError("limb topology", actuator, topology)
    return (chain[0], chain[1], chain[2], chain[3], chain[4])


def _find_carrier_and_closures(
    clm: ClosedLoopModel, chains: Sequence[tuple[int, ...]]
) -> tuple[int, dict[int, tuple[int, int]]]:
    """The limb carrying the measured frame, and the closure frames of every other limb.

    The carrier is the one limb whose R4 joint holds the measured frame. Each closure must join
    the R4 joint of another limb (its end frame) to the carrier's R4 joint (its anchor frame, on
    the platform), in either order of ``frame_a``/``frame_b``; every limb but the carrier needs
    exactly one.

    Returns:
        (carrier index, ``{limb index: (end frame id, anchor frame id)}``).

    Raises:
        InvalidValueError: the measured frame or the closures do not follow that layout.
    """
    model = clm.model
    meas_parent = model.frames[clm.measured_frame_id].parentJoint
    carriers = [k for k, ch in enumerate(chains) if ch[4] == meas_parent]
    if len(carriers) != 1:
        raise InvalidValueError(
            "measured frame", clm.measured_frame, "a frame on the last (R4) joint of one limb"
        )
    carrier = carriers[0]
    closure_of: dict[int, tuple[int, int]] = {}
    for c in clm.closures:
        pa, pb = (model.frames[f].parentJoint for f in (c.frame_a_id, c.frame_b_id))
        for end, anchor, p_end, p_anchor in (
            (c.frame_a_id, c.frame_b_id, pa, pb),
            (c.frame_b_id, c.frame_a_id, pb, pa),
        ):
            limbs = [k for k, ch in enumerate(chains) if ch[4] == p_end and k != carrier]
            if p_anchor == meas_parent and limbs:
                closure_of[limbs[0]] = (end, anchor)
                break
        else:
            raise InvalidValueError(
                "closure", c.name, "a closure between a limb's last joint and the platform"
            )
    if sorted(closure_of) != [k for k in range(len(chains)) if k != carrier]:
        raise InvalidValueError(
            "closures", [c.name for c in clm.closures], "one closure per limb but the carrier"
        )
    return carrier, closure_of


def _check_ideal_limb(
    actuator: str, axes: Sequence[np.ndarray], points: Sequence[np.ndarray], t4: np.ndarray
) -> None:
    """Check the ideal-joint design of a limb at home (raises :func:`_design_error`).

    Args:
        actuator: the limb's actuated joint (for the messages).
        axes: world axes of P, R1, R2, R3, R4 (the last two unit).
        points: world origins of R1, R2 and R4 (``p1``, ``p2``, the U centre).
        t4: translation of the R4 joint placement (R3 -> R4 offset).
    """
    u0, t0 = unit(axes[0]), unit(axes[1])
    p1, p2, c_w = points
    _check_small(f"{actuator}: rail . R1 axis", float(u0 @ t0))
    _check_small(f"{actuator}: |R1 x R2 axes|", float(np.linalg.norm(np.cross(t0, axes[2]))))
    _check_small(f"{actuator}: link 1 along the R1 axis", float(t0 @ (p2 - p1)), 1.0)
    _check_small(f"{actuator}: link 2 along the R2 axis", float(t0 @ (c_w - p2)), 1.0)
    _check_small(f"{actuator}: R3 axis . R2 axis", float(axes[3] @ t0))
    _check_small(f"{actuator}: R4 axis . R3 axis", float(axes[3] @ axes[4]))
    _check_small(f"{actuator}: R3-R4 offset", float(np.linalg.norm(t4)), 1.0)


def _carriage_branch(
    actuator: str, b: np.ndarray, u0: np.ndarray, p2: np.ndarray, L1: float, q_home: float
) -> float:
    """+1 or -1: the root of the carriage quadratic nearest the home actuator value."""
    d = p2 - b
    ud = float(u0 @ d)
    disc = ud**2 - float(d @ d) + L1**2
    if disc <= 0:
        raise _design_error(f"{actuator}: carriage discriminant", disc)
    roots = ud + np.array([1.0, -1.0]) * np.sqrt(disc)
    return 1.0 if abs(roots[0] - q_home) <= abs(roots[1] - q_home) else -1.0


def _limb_end(
    model: pin.Model, closure: tuple[int, int] | None, pMj1: pin.SE3
) -> tuple[pin.SE3, int | None, int | None, pin.SE3]:
    """(platform_M_U, end frame, anchor frame, R4 -> end placement) of a limb at home.

    ``closure`` is None for the carrier (its U frame is the R4 joint holding the platform).
    """
    if closure is None:
        return pMj1, None, None, pin.SE3.Identity()
    end_frame, anchor_frame = closure
    end_placement = pin.SE3(model.frames[end_frame].placement)
    pMu = pMj1 * model.frames[anchor_frame].placement * end_placement.inverse()
    return pMu, end_frame, anchor_frame, end_placement


def _limb_design(
    clm: ClosedLoopModel,
    data: pin.Data,
    k: int,
    chain: tuple[int, int, int, int, int],
    closure: tuple[int, int] | None,
) -> tuple[LimbDesign, np.ndarray]:
    """Design constants and nominal parameter values of limb ``k`` (``data`` at home).

    Returns:
        (the limb's design, its 13 nominal parameter values in :data:`LIMB_PARAMETERS` order).
    """
    model, actuator = clm.model, clm.actuated_joints[k]
    _, j1, j2, j3, j4 = chain
    oMi = [data.oMi[j] for j in chain]
    axes = [oMi[i].rotation @ clm.joint_axis(model.names[j]) for i, j in enumerate(chain)]
    axes[3], axes[4] = unit(axes[3]), unit(axes[4])
    p1, p2, c_w = oMi[1].translation, oMi[2].translation, oMi[4].translation
    _check_ideal_limb(actuator, axes, (p1, p2, c_w), model.jointPlacements[j4].translation)
    u0, t0, s0, n_w = unit(axes[0]), unit(axes[1]), axes[3], axes[4]
    # link directions in the joint placements: the conventional lengths scale them
    L1 = float(np.linalg.norm(p2 - p1))
    L2 = float(np.linalg.norm(c_w - p2))
    e2 = (c_w - p2) / L2
    q_home = float(clm.q_home[clm.actuated_idx][k])
    b = p1 - q_home * u0
    pMj1 = model.frames[clm.measured_frame_id].placement.inverse()  # platform <- carrier R4
    pMu, end_frame, anchor_frame, end_placement = _limb_end(model, closure, pMj1)
    n0 = unit(pMu.rotation @ clm.joint_axis(model.names[j4]))
    s0_p = data.oMf[clm.measured_frame_id].rotation.T @ s0
    s0_p = unit(s0_p - (s0_p @ n0) * n0)
    design = LimbDesign(
        name=f"limb{k + 1}",
        actuator=actuator,
        joints=chain,
        u0=u0,
        t0=t0,
        rail_axes=np.column_stack([np.cross(t0, u0), t0]),
        beta=float(np.arctan2(t0 @ np.cross(s0, e2), s0 @ e2)),
        s_sign=1.0 if s0 @ np.cross(t0, n_w) > 0 else -1.0,
        branch=_carriage_branch(actuator, b, u0, p2, L1, q_home),
        n_axes=np.column_stack([s0_p, np.cross(n0, s0_p)]),
        n0=n0,
        pRu0=pMu.rotation.copy(),
        link1_dir=unit(model.jointPlacements[j2].translation),
        link2_dir=unit(model.jointPlacements[j3].translation),
        r1_offset=model.jointPlacements[j1].translation.copy(),
        end_frame=end_frame,
        anchor_frame=anchor_frame,
        end_placement=end_placement,
    )
    return design, np.concatenate([b, [0.0, 0.0, 0.0, L1, L2], pMu.translation, [0.0, 0.0]])


def build_conventional_model(clm: ClosedLoopModel) -> ConventionalModel:
    """The conventional model of a nominal PRRU robot, with nominal values read from its placements.

    Each actuated joint must start a P-R-R-R-R chain (P, R1, R2, R3, R4) from the base; the measured
    frame hangs from the R4 joint of one limb (the carrier) and each other limb is closed on it by
    one closure. The nominal placements must be ideal: P perpendicular to R1, R1 parallel to R2,
    both links perpendicular to the R1/R2 axes, R3 perpendicular to R2 and intersecting R4 at the
    R4 joint origin, R4 perpendicular to R3.

    Args:
        clm: the nominal model (home configuration assembled).

    Returns:
        The conventional model; ``values0`` reproduces the nominal robot.

    Raises:
        InvalidValueError: the topology or the nominal placements are not an ideal PRRU design.
    """
    data = clm.model.createData()
    pin.framesForwardKinematics(clm.model, data, clm.q_home)
    chains = [_limb_chain(clm, a) for a in clm.actuated_joints]
    carrier, closure_of = _find_carrier_and_closures(clm, chains)
    designs = [
        _limb_design(clm, data, k, chain, closure_of.get(k)) for k, chain in enumerate(chains)
    ]
    limbs = tuple(design for design, _ in designs)
    names = tuple(f"{lb.name}.{p}" for lb in limbs for p in LIMB_PARAMETERS)
    units = LIMB_UNITS * len(limbs)
    values0 = np.concatenate([values for _, values in designs])
    return ConventionalModel(clm, names, units, values0, limbs, carrier)


def limb_geometry(
    lb: LimbDesign, th: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float, np.ndarray, np.ndarray]:
    """(b, u, w, q0, L1, L2, c_p, n_p) of one limb from its 13 parameters."""
    u = pin.exp3(lb.rail_axes @ th[3:5]) @ lb.u0
    w = unit(lb.t0 - (lb.t0 @ u) * u)
    n_p = pin.exp3(lb.n_axes @ th[11:13]) @ lb.n0
    return th[0:3], u, w, th[5], th[6], th[7], th[8:11], n_p


# --------------------------------------------------------------------------------------------
# An ideal-joint Pinocchio model realising theta
# --------------------------------------------------------------------------------------------
def _frame_on(u: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Orthonormal frame (u, t, u x t) as columns (u _|_ t, both unit)."""
    return np.column_stack([u, t, np.cross(u, t)])


def conventional_to_model(cm: ConventionalModel, theta: ArrayLike) -> ClosedLoopModel:
    """An ideal-joint Pinocchio model whose placements realise ``theta``.

    A copy of the nominal model gets, per limb: the rail placement from ``b, u, q0`` (its rotation
    maps the nominal rail direction and design tangent to ``u`` and ``w``, so the R1/R2 axes stay
    parallel to ``w``); the R2 and R3 joint origins at ``L1`` and ``L2`` along the nominal link
    directions; the U frame in the platform at ``c_p`` with orientation ``exp3(n_rot) pRu0`` (the
    minimal rotation taking the nominal R4 axis to ``n_p``, applied to the nominal orientation).
    The measured frame (hanging from the carrier's R4 joint) and the closure anchors are placed
    from those U frames. Its closed-loop FK agrees with :func:`conventional_ik` of the same
    ``theta``.

    Args:
        cm: the conventional model.
        theta: (n,) [m, rad] conventional parameters.

    Returns:
        A new closed-loop model; its ``q_home`` is the nominal home closed on the new placements.

    Raises:
        InvalidValueError: bad ``theta``.
        ConvergenceError: the loops cannot be closed near the nominal home.
    """
    th = cm.check_parameters(theta)
    nominal = cm.nominal
    model = pin.Model(nominal.model)
    pMu = []
    for k, lb in enumerate(cm.limbs):
        b, u, w, q0, L1, L2, c_p, _ = limb_geometry(lb, th[PER_LIMB * k : PER_LIMB * (k + 1)])
        jP, _, j2, j3, _ = lb.joints
        # rail rotation: (u0, t0) -> (u, w), so the P axis is u and the R1/R2 axes are w
        correction = _frame_on(u, w) @ _frame_on(lb.u0, lb.t0).T
        rot = correction @ nominal.model.jointPlacements[jP].rotation
        model.jointPlacements[jP] = pin.SE3(rot, b + q0 * u - rot @ lb.r1_offset)
        for j, length, direction in ((j2, L1, lb.link1_dir), (j3, L2, lb.link2_dir)):
            M = nominal.model.jointPlacements[j]
            model.jointPlacements[j] = pin.SE3(M.rotation, length * direction)
        pMu.append(
            pin.SE3(pin.exp3(lb.n_axes @ th[PER_LIMB * k + 11 : PER_LIMB * k + 13]) @ lb.pRu0, c_p)
        )
    j1Mp = pMu[cm.carrier].inverse()
    _set_frame(model, nominal.measured_frame_id, j1Mp)
    for k, lb in enumerate(cm.limbs):
        if lb.anchor_frame is not None:
            _set_frame(model, lb.anchor_frame, j1Mp * pMu[k] * lb.end_placement)
    clm = dataclasses.replace(nominal, model=model)
    q_home = solve_closure(clm, nominal.q_home).q if clm.closures else nominal.q_home.copy()
    return dataclasses.replace(clm, q_home=q_home)


def _set_frame(model: pin.Model, fid: int, placement: pin.SE3) -> None:
    frame = model.frames[fid]
    frame.placement = placement
    model.frames[fid] = frame


__all__ = [
    "LIMB_PARAMETERS",
    "LIMB_UNITS",
    "PER_LIMB",
    "ConventionalModel",
    "LimbDesign",
    "build_conventional_model",
    "conventional_to_model",
    "limb_geometry",
    "unit",
]
