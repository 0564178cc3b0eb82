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

from ._fit import PIVOT_GROUPS, RANK_TOL, ConventionalResult, identify_conventional
from ._ik import conventional_constraints, conventional_ik
from ._model import (
    LIMB_PARAMETERS,
    ConventionalModel,
    LimbDesign,
    build_conventional_model,
    conventional_to_model,
)

__all__ = [
    "LIMB_PARAMETERS",
    "PIVOT_GROUPS",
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
