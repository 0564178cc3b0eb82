"""The conventional model's closed-form inverse kinematics and limb-plane constraints.

See :mod:`prru_pin.calibration.conventional` for the equations.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ...exceptions import InvalidValueError, UnreachablePoseError
from ._model import PER_LIMB, ConventionalModel, limb_geometry


def ik_batch(
    cm: ConventionalModel, theta: np.ndarray, R: np.ndarray, p: np.ndarray, *, strict: bool
) -> np.ndarray:
    """Ideal IK of m poses (R (m, 3, 3), p (m, 3)) -> (m, n_limbs) actuators [m].

    ``strict`` raises on a negative discriminant (unreachable pose); otherwise it is clipped at 0
    (keeps the least-squares residual finite during trial steps).
    """
    out = np.empty((R.shape[0], len(cm.limbs)))
    for k, lb in enumerate(cm.limbs):
        b, u, w, q0, L1, L2, c_p, n_p = limb_geometry(lb, theta[PER_LIMB * k : PER_LIMB * (k + 1)])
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


def constraint_batch(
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
        b, _, w, _, _, _, c_p, _ = limb_geometry(lb, theta[PER_LIMB * k : PER_LIMB * (k + 1)])
        out[:, k] = (R @ c_p + p - b) @ w
    return out


def as_se3(value: object, name: str) -> pin.SE3:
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
    M = as_se3(oMplatform, "oMplatform")
    return constraint_batch(cm, th, M.rotation[None], M.translation[None])[0]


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
    M = as_se3(oMplatform, "oMplatform")
    return ik_batch(cm, th, M.rotation[None], M.translation[None], strict=True)[0]


__all__ = ["as_se3", "constraint_batch", "conventional_constraints", "conventional_ik", "ik_batch"]
