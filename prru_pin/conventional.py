"""The conventional (ideal-joint, inverse-kinematics) error model: the paper's baseline.

Kong et al. compare their complete, minimal and continuous model with the model obtained by
differentiating each limb's inverse kinematics with IDEAL joints: axes parallel, perpendicular and
intersecting as designed, passive-joint errors ignored. For a lower-mobility (1T2R) manipulator a
limb's inverse kinematics is two equations: its actuation equation and its constraint equation
(the U centre stays in the limb plane, see below). The residual of the model is, per pose and
limb, the measured actuator value minus the inverse kinematics of the measured platform pose, and
the constraint of that pose; what it cannot represent (axis tilts, U-joint offsets, ...) leaves a
floor that the complete model does not have.

Limb geometry (everything in ``base`` unless stated; one PRRU limb = P, R1, R2, R3, R4):

- the rail: base point ``b`` and unit direction ``u``; the carriage point (origin of R1) is
  ``p1 = b + (q + q0) u`` with ``q`` the actuator and ``q0`` its zero offset;
- R1 and R2 axes are parallel to ``w``, the design tangent (R1 axis at home) projected
  perpendicular to ``u``; ``L1`` is the distance between the R1 and R2 axes;
- link 2 joins the R2 axis to the U centre ``c`` (R3 and R4 axes intersect there), length ``L2``,
  perpendicular to ``w``; its direction ``e2`` makes the fixed design angle ``beta`` about ``w``
  with the R3 axis ``s``;
- the R4 axis ``n`` is fixed in the platform; the R3 axis is perpendicular to ``w`` and ``n``.

Closed-form inverse kinematics of a limb for a platform pose ``oMp``: ``c = oMp c_p``, ``n = R_p
n_p``, ``s = +-normalise(w x n)`` (the sign of the nominal home), ``e2 = Rot(w, beta) s``,
``p2 = c - L2 e2``; the carriage solves ``|P_w (b + t u - p2)| = L1`` (``P_w`` projects
perpendicular to ``w``: only the distance between the parallel R1 and R2 axes is fixed), a
quadratic in ``t = q + q0`` whose root is the one of the nominal branch.

Constraint equation of a limb (:func:`conventional_constraints`): the R1 and R2 axes are parallel
to ``w`` and both links perpendicular to it, so the carriage point, the R2 axis and the U centre
lie in the limb plane through ``p1`` perpendicular to ``w``: ``g = w . (c - p1) = 0``, and since
``w _|_ u``, ``g = w . (c - b)`` whatever the actuator. The 3 actuation and 3 constraint equations
together fix the 6-D platform pose.

Parameters, 13 per limb, named ``limb{i}.<name>`` (``i`` = 1, 2, ... in the order of
``clm.actuated_joints``), in this order:

=================  ====  ===========================================================================
name               unit  meaning
=================  ====  ===========================================================================
``b_x, b_y, b_z``  m     rail base point ``b`` (carriage point at actuator 0 when ``q0 = 0``)
``u_rot_r``        rad   rail tilt: rotation of ``u`` about ``r0 = t0 x u0`` (limb radial at home)
``u_rot_t``        rad   rail tilt: rotation of ``u`` about the design tangent ``t0``
``q0``             m     actuator zero offset (redundant with ``b`` along ``u``)
``L1``             m     R1 -> R2 axis distance
``L2``             m     R2 axis -> U centre
``c_x, c_y, c_z``  m     U centre in the platform (measured) frame
``n_rot_s``        rad   rotation of the R4 direction about the home R3 axis (platform frame)
``n_rot_t``        rad   rotation of the R4 direction about ``n0 x s0`` (platform frame)
=================  ====  ===========================================================================

The rotations are exponential coordinates of a rotation perpendicular to the nominal direction
(``u = exp3(u_rot_r r0 + u_rot_t t0) u0``), so every angle is 0 on the nominal robot. Design
constants (not identified): the design tangent ``t0`` (hence ``w``), ``beta``, the branches. The
device registration adds the 6 unknowns :data:`~prru_pin.conventions.DEVICE_PARAMETERS`
(``device.vx`` .. ``device.wz``): ``device_M_base = device_M_base_initial * exp6(xi)``.

Why the constraint rows matter (see :func:`identify_conventional`): a slide of a rail along its R1
axis (``b`` along ``w``) leaves the actuation equation unchanged but moves the limb's plane, hence
the platform's constrained (parasitic) motion. Only the constraint ``g`` sees it: an actuator-only
fit (``constraint_residuals=False``) keeps the limb-plane offsets (one per limb) at nominal, so its
actuator residual is tiny while its forward-kinematics poses stay off in the constrained
directions.

Weighting of the identification (:func:`identify_conventional`): none. Both rows are in metres
and of the same sensitivity to the measured pose (``g`` moves one to one with the U centre along
``w``, the actuation through the O(1) IK Jacobian), and the fit is governed by the ideal-joint
model's structural floor rather than by the noise, so a noise-based weighting has nothing to gain.

Redundancies, resolved by the identifiable subset (the :data:`PIVOT_GROUPS` make the offsets and
rail base points carry them): each ``q0`` with ``b`` along its rail (exact: ``g`` depends on
neither since ``w _|_ u``); the base translation with the registration (exact); base rotations with
the rail tilts and base points (with vertical rails the two horizontal ones, exact to first order
only: the design tangent ``w`` breaks them at second order, far too weakly to identify them).
``b`` along ``w`` enters ``g`` directly and is identified with the constraint rows; without them
it is invisible (one more exact redundancy per limb). ``rank_tol`` must sit between the smallest
``|R_kk|`` of the kept columns and the finite-difference noise of the exact redundancies.

What these choices give on the shipped 3-PRRU (redundancies found, residual levels, margins of
the rank decision) is measured in the README, "The conventional model".
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import scipy.linalg
import scipy.optimize
from numpy.typing import ArrayLike

from .conventions import DEVICE_BLOCK, DEVICE_PARAMETERS, TWIST_UNITS
from .exceptions import (
    IdentifiabilityError,
    InvalidValueError,
    MeasurementError,
    UnknownNameError,
    UnreachablePoseError,
)
from .kinematics import solve_closure
from .measures import measurement_kind
from .model import ClosedLoopModel
from .results import FitSummary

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
_LIMB_UNITS = ("m", "m", "m", "rad", "rad", "m", "m", "m", "m", "m", "m", "rad", "rad")
_NP = len(LIMB_PARAMETERS)
#: Relative tolerance of the ideal-joint checks on the nominal model (parallel, perpendicular,
#: intersecting axes) [m / m and rad].
_DESIGN_TOL = 1e-9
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
        lengths = th.reshape(-1, _NP)[:, 6:8]
        if (lengths <= 0).any():
            raise InvalidValueError("theta (L1, L2)", lengths.tolist(), "positive lengths [m]")
        return th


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
        limb = dict(zip(LIMB_PARAMETERS, _LIMB_UNITS, strict=True))
        return tuple(device.get(n) or limb[n.split(".", 1)[1]] for n in self.identified)

    @property
    def x(self) -> np.ndarray:
        """(len(identified),) [m, rad] identified values, in the order of ``identified``."""
        names = self.names + DEVICE_PARAMETERS
        values = np.concatenate([self.theta, self.xi])
        return values[[names.index(name) for name in self.identified]]


# --------------------------------------------------------------------------------------------
# Building the model
# --------------------------------------------------------------------------------------------
def _unit(v: np.ndarray) -> np.ndarray:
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
    u0, t0 = _unit(axes[0]), _unit(axes[1])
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
    axes[3], axes[4] = _unit(axes[3]), _unit(axes[4])
    p1, p2, c_w = oMi[1].translation, oMi[2].translation, oMi[4].translation
    _check_ideal_limb(actuator, axes, (p1, p2, c_w), model.jointPlacements[j4].translation)
    u0, t0, s0, n_w = _unit(axes[0]), _unit(axes[1]), axes[3], axes[4]
    # link directions in the joint placements: the conventional lengths scale them
    L1 = float(np.linalg.norm(p2 - p1))
    L2 = float(np.linalg.norm(c_w - p2))
    e2 = (c_w - p2) / L2
    q_home = float(clm.q_home[clm.actuated_idx][k])
    b = p1 - q_home * u0
    pMj1 = model.frames[clm.measured_frame_id].placement.inverse()  # platform <- carrier R4
    pMu, end_frame, anchor_frame, end_placement = _limb_end(model, closure, pMj1)
    n0 = _unit(pMu.rotation @ clm.joint_axis(model.names[j4]))
    s0_p = data.oMf[clm.measured_frame_id].rotation.T @ s0
    s0_p = _unit(s0_p - (s0_p @ n0) * n0)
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
        link1_dir=_unit(model.jointPlacements[j2].translation),
        link2_dir=_unit(model.jointPlacements[j3].translation),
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
    units = _LIMB_UNITS * len(limbs)
    values0 = np.concatenate([values for _, values in designs])
    return ConventionalModel(clm, names, units, values0, limbs, carrier)


# --------------------------------------------------------------------------------------------
# Inverse kinematics
# --------------------------------------------------------------------------------------------
def _limb_geometry(
    lb: LimbDesign, th: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float, np.ndarray, np.ndarray]:
    """(b, u, w, q0, L1, L2, c_p, n_p) of one limb from its 13 parameters."""
    u = pin.exp3(lb.rail_axes @ th[3:5]) @ lb.u0
    w = _unit(lb.t0 - (lb.t0 @ u) * u)
    n_p = pin.exp3(lb.n_axes @ th[11:13]) @ lb.n0
    return th[0:3], u, w, th[5], th[6], th[7], th[8:11], n_p


def _ik_batch(
    cm: ConventionalModel, theta: np.ndarray, R: np.ndarray, p: np.ndarray, *, strict: bool
) -> np.ndarray:
    """Ideal IK of m poses (R (m, 3, 3), p (m, 3)) -> (m, n_limbs) actuators [m].

    ``strict`` raises on a negative discriminant (unreachable pose); otherwise it is clipped at 0
    (keeps the least-squares residual finite during trial steps).
    """
    out = np.empty((R.shape[0], len(cm.limbs)))
    for k, lb in enumerate(cm.limbs):
        b, u, w, q0, L1, L2, c_p, n_p = _limb_geometry(lb, theta[_NP * k : _NP * (k + 1)])
        c = R @ c_p + p
        n = R @ n_p
        s = np.cross(w, n)
        s *= lb.s_sign / np.linalg.norm(s, axis=1, keepdims=True)
        e2 = np.cos(lb.beta) * s + np.sin(lb.beta) * np.cross(w, s)  # Rot(w, beta) s, s _|_ w
        d = c - L2 * e2 - b
        d -= np.outer(d @ w, w)
        ud = d @ u
        disc = ud**2 - np.einsum("ij,ij->i", d, d) + L1**2
        if strict and (disc < 0).any():
            raise UnreachablePoseError(
                f"conventional inverse kinematics of {lb.name}",
                float(-disc.min()),
                0,
                0.0,
                hint="the link of length L1 cannot reach the rail (negative discriminant)",
            )
        out[:, k] = ud + lb.branch * np.sqrt(np.maximum(disc, 0.0)) - q0
    return out


def _constraint_batch(
    cm: ConventionalModel, theta: np.ndarray, R: np.ndarray, p: np.ndarray
) -> np.ndarray:
    """Limb-plane constraints of m poses (R (m, 3, 3), p (m, 3)) -> (m, n_limbs) [m].

    ``g_i = w_i . (c_i - p1_i)`` with ``c_i = R c_p + p`` the U centre: the signed distance of the
    U centre from the plane through the carriage point perpendicular to the R1/R2 axes, 0 for
    every assembled configuration of an ideal-joint limb (both links are perpendicular to ``w``).
    ``w _|_ u``, so ``w . p1 = w . (b + (q + q0) u) = w . b``: the constraint needs no actuator.
    """
    out = np.empty((R.shape[0], len(cm.limbs)))
    for k, lb in enumerate(cm.limbs):
        b, _, w, _, _, _, c_p, _ = _limb_geometry(lb, theta[_NP * k : _NP * (k + 1)])
        out[:, k] = (R @ c_p + p - b) @ w
    return out


def _as_se3(value: object, name: str) -> pin.SE3:
    if not isinstance(value, pin.SE3):
        raise InvalidValueError(name, type(value).__name__, "a pinocchio.SE3")
    return value


def conventional_constraints(
    cm: ConventionalModel, theta: ArrayLike, oMplatform: pin.SE3
) -> np.ndarray:
    """Ideal-joint constraint equations of a platform pose (the limb planes).

    For an ideal PRRU limb the carriage point, the R2 axis and the U centre lie in the plane
    through the carriage point perpendicular to ``w`` (R1 and R2 axes parallel to ``w``, both
    links perpendicular to it): ``g_i = w_i . (oMplatform c_p,i - p1_i) = 0``. Together with the
    actuation equations (:func:`conventional_ik`) they are the limb's inverse kinematics of a
    lower-mobility (1T2R) manipulator: the 3 actuations and the 3 constraints fix the 6-D pose.

    Args:
        cm: the conventional model.
        theta: (n,) [m, rad] conventional parameters.
        oMplatform: pose of the measured frame in ``base``.

    Returns:
        (n_act,) [m] signed distances of the U centres from their limb planes (0 on any pose the
        model with ``theta`` reaches).

    Raises:
        InvalidValueError: bad ``theta`` or a pose that is not a ``pinocchio.SE3``.
    """
    th = cm.check_parameters(theta)
    M = _as_se3(oMplatform, "oMplatform")
    return _constraint_batch(cm, th, M.rotation[None], M.translation[None])[0]


def conventional_ik(cm: ConventionalModel, theta: ArrayLike, oMplatform: pin.SE3) -> np.ndarray:
    """Ideal-joint inverse kinematics of a platform pose.

    Args:
        cm: the conventional model.
        theta: (n,) [m, rad] conventional parameters (``cm.values0`` for the nominal robot).
        oMplatform: pose of the measured frame in ``base``.

    Returns:
        (n_act,) [m] actuator positions, in the order of ``clm.actuated_joints`` (limits are not
        checked: a measured pose may sit slightly outside them).

    Raises:
        InvalidValueError: bad ``theta`` or a pose that is not a ``pinocchio.SE3``.
        UnreachablePoseError: a link of length ``L1`` cannot reach its rail.
    """
    th = cm.check_parameters(theta)
    M = _as_se3(oMplatform, "oMplatform")
    return _ik_batch(cm, th, M.rotation[None], M.translation[None], strict=True)[0]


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
        b, u, w, q0, L1, L2, c_p, _ = _limb_geometry(lb, th[_NP * k : _NP * (k + 1)])
        jP, _, j2, j3, _ = lb.joints
        # rail rotation: (u0, t0) -> (u, w), so the P axis is u and the R1/R2 axes are w
        correction = _frame_on(u, w) @ _frame_on(lb.u0, lb.t0).T
        rot = correction @ nominal.model.jointPlacements[jP].rotation
        model.jointPlacements[jP] = pin.SE3(rot, b + q0 * u - rot @ lb.r1_offset)
        for j, length, direction in ((j2, L1, lb.link1_dir), (j3, L2, lb.link2_dir)):
            M = nominal.model.jointPlacements[j]
            model.jointPlacements[j] = pin.SE3(M.rotation, length * direction)
        pMu.append(pin.SE3(pin.exp3(lb.n_axes @ th[_NP * k + 11 : _NP * k + 13]) @ lb.pRu0, c_p))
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


# --------------------------------------------------------------------------------------------
# Identification
# --------------------------------------------------------------------------------------------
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
        return self.actuators - _ik_batch(self.cm, x[:n], R, p, strict=False)

    def constraints(self, x: np.ndarray) -> np.ndarray:
        """(m, n_act) [m] limb-plane constraints ``g`` of the measured poses."""
        n = self.cm.n
        R, p = self.poses(x[n:])
        return _constraint_batch(self.cm, x[:n], R, p)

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
    M0 = _as_se3(device_M_base_initial, "device_M_base_initial")
    bMd0 = M0.inverse()
    R0 = bMd0.rotation @ R_d  # base_M_device_initial * device_M_platform
    p0 = p_d @ bMd0.rotation.T + bMd0.translation
    return _ConventionalProblem(cm, a, R0, p0, bool(constraint_residuals)), M0


def _check_solver_options(method: str, max_nfev: int, rank_tol: float) -> None:
    """Raise :class:`InvalidValueError` on an unknown method or an out-of-range limit."""
    if method not in ("lm", "trf"):
        raise InvalidValueError("method", method, "'lm' or 'trf'")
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
) -> tuple[np.ndarray, scipy.optimize.OptimizeResult]:
    """Least squares over ``x[free]`` from ``x_start``: (the solution ``x``, the solver's report).

    ``scipy.optimize.least_squares`` with the finite-difference Jacobian, ``x_scale="jac"`` and
    tolerances at 1e-15 (the evaluation limit or the stagnation of rounding stops it).
    """
    kwargs = {"x_scale": "jac"} if method == "lm" else {"x_scale": "jac", "tr_solver": "exact"}
    sol = scipy.optimize.least_squares(
        problem.subset_residual,
        x_start[free],
        jac=problem.subset_jacobian,
        args=(x_start, free),
        method=method,
        max_nfev=max_nfev,
        ftol=1e-15,
        xtol=1e-15,
        gtol=1e-15,
        **kwargs,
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
    sol: scipy.optimize.OptimizeResult,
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
        iterations=int(sol.njev or 0),
        nfev=int(sol.nfev),
        cost_initial=cost_initial,
        cost_final=float(0.5 * res @ res),
        converged=bool(sol.success),
        message=str(sol.message),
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
    constraints are cheap, vectorised over the poses); the solver is
    ``scipy.optimize.least_squares`` (Levenberg-Marquardt by default). ``std`` comes from the
    covariance ``s2 inv(J^T J)`` at the solution (see :class:`ConventionalResult`).

    Args:
        cm: the conventional model.
        actuators: (m, n_act) [m] measured actuator positions.
        poses_device: m measured poses of the measured frame in the device frame:
            ``pinocchio.SE3`` list, (m, 7) ``xyz`` + quaternion ``xyzw``, or (m, 4, 4).
        device_M_base_initial: first guess of the registration (``base`` in the device frame).
        max_nfev: limit of residual evaluations of the solver.
        rank_tol: relative threshold of the rank decision (see above).
        method: ``"lm"`` or ``"trf"`` (``scipy.optimize.least_squares``).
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


__all__ = [
    "LIMB_PARAMETERS",
    "RANK_TOL",
    "ConventionalModel",
    "ConventionalResult",
    "LimbDesign",
    "build_conventional_model",
    "conventional_constraints",
    "conventional_ik",
    "conventional_to_model",
    "identify_conventional",
]
