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
parallelograms, spherical mechanisms), assembles only for errors that keep the equations
consistent. Two ways of keeping them (:func:`build_error_model`, ``admissible``:
``"components"``, ``"subspace"``, and the default ``"auto"``, :data:`DEFAULT_ADMISSIBLE`, which
takes the subspace only where :func:`missed_directions`, a cheap upper bound, says the
components miss directions the measurement sees, every decision of the subspace has a clear gap
in singular values (:data:`_MIN_GAP`; else a :class:`~prru_pin.exceptions.PrruWarning` with the
figures, and the components) and the subspace built then sees more than them: the spherical
and ball-loop mechanisms and Gepetto's robot_delta (59 parameters, 11 coupled); the cheap test
triggers on the library's Delta too, whose subspace adds nothing. Auto's choice and counts are
the same with the compiled and the Python solver and with 1 or 2 BLAS threads on every mechanism
measured (README of ``tests/data/spherical``: its files, the library, the Gepetto rows); a
forced ``"subspace"`` on the library's Delta is not (2 BLAS threads: 1 coupled parameter
compiled, 30 with the Python solver, which warns of a cut without a clear gap)):

- ``"components"``: a component of a placement error is kept when it moves the
  closure residual only within the range of the passive closure Jacobian at generic assembled
  poses and closes the loops alone at the prior's scale (for a planar mechanism: the in-plane
  translations and the rotation about the normal), see :func:`admissible_components`. It loses
  the errors admissible only as combinations: on a spherical mechanism every axis turned about
  the common centre O is exact, and a rotation about O of a placement away from O is a rotation
  plus a translation of its local frame, never one component;
- ``"subspace"``: the exactly admissible subspace. First order: the null space A1 of the stacked
  out-of-range residuals (unit scale: lengths divided by the mechanism's size) at home and
  seeded generic poses. Then the straight lines of A1 that close the loops exactly: the
  second-order residual ``t^2 Q(z)`` of the least-squares closure solve (actuators held) is
  estimated by symmetric differences, exact lines are zeros of Q made exact by Gauss-Newton on
  the closures themselves at 10 poses, and each one restricts the search to the directions
  ``w`` with ``B(z, w) = 0`` (B: Q's bilinear form), starting from the components admissible
  alone. The subspace is written in reduced echelon form: the components admissible alone are
  parameters of their own (as in ``"components"``), the rest pivot on components a pivoted QR
  picks, and a *coupled* parameter is one pivot component (named as any parameter,
  ``limb1_r2.wx``) that drives dependent components of its own and other blocks by fixed
  coefficients (:attr:`ErrorModel.coupling` ``L``, local twists ``= L @ params``): e.g.
  ``limb1_r2.wx`` of a spherical 3-RRR, a rotation of that placement about the centre, its
  ``vy``, ``vz`` following. Every coupled parameter is checked by applying it at 1 mm / 1 mrad
  and closing the loops at home and at the generic poses; one that fails is left out, with a
  :class:`~prru_pin.exceptions.PrruWarning` naming it. The measured frame and unknown marker
  points are never coupled.

Every block is thus a subset of a twist of its placement (with coupling: the twist ``L @ params``
of it), applied as ``exp6``. The base frame is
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
import warnings
import weakref
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

# the package's own measurement kinds registered wherever kinds are resolved by name (the package
# __init__ imports nothing eagerly)
from .. import gauge, reflectors  # noqa: F401
from ..conventions import TWIST_UNITS
from ..exceptions import InvalidValueError, PrruWarning
from ..kinematics import mechanism_size
from ..measures import MeasurementKind, measurement_kind
from ..model import ClosedLoopModel
from ._admissible import (
    ADMISSIBLE_TOL,
    EXACT_POSES,
    admissible_components,
    generic_poses,
    projected,
    row_scale,
)
from ._blocks import ErrorModel, ParameterBlock, Placement, parameter_blocks
from ._jacobian import (
    chain_exp,
    closure_jacobians,
    identification_jacobian,
    local_twist_jacobian,
    simulate_measurement,
    stacked_jacobian,
    stacked_local_twist_jacobian,  # noqa: F401 (read here by calibration and the tests)
    twist_jacobian,
)
from ._subspace import (
    SECOND_ORDER_TOL,
    admissible_unit,
    bilinear_rows,
    null_basis,
    parametrized,
    verified,
    warn_gaps,
)

#: The ``admissible`` default of every function that builds the error model of a redundant closure
#: system (:func:`build_error_model`); a square closure system never reads it.
DEFAULT_ADMISSIBLE = "auto"


def build_error_model(
    clm: ClosedLoopModel,
    measure: str | MeasurementKind = "pose",
    *,
    reflector: ArrayLike | None = None,
    admissible: str = DEFAULT_ADMISSIBLE,
) -> ErrorModel:
    """The complete error model of a model: every joint placement, closure anchor, measured frame.

    Args:
        clm: the nominal model.
        measure: a measurement kind or its name (:func:`prru_pin.measures.measurement_kinds`).
        reflector: (3,) [m] nominal reflector point in the measured frame (kinds of a point);
            default the frame's origin.
        admissible: how a redundant closure system's errors are kept: ``"components"`` single
            components admissible alone (:func:`admissible_components`); ``"subspace"`` the
            exactly admissible subspace, coupled parameters included (:func:`admissible_unit`,
            module doc); ``"auto"`` the subspace only when the cheap test
            :func:`missed_directions` finds directions the components miss and the measurement
            sees, every subspace decision has a clear gap (else a warning, and the components),
            and the subspace then sees more than they (identification Jacobian with the device
            registration, :data:`RANK_RTOL`); else the components. ``"auto"`` is the default
            (:data:`DEFAULT_ADMISSIBLE`): its choice and counts do not depend on the solver
            (compiled or Python) or the BLAS threads on any mechanism measured. A square closure
            system ignores it. Each model is built once per nominal model and measured block
            (cached): the subspace costs seconds.

    Returns:
        The error model.

    Raises:
        UnknownNameError: unknown measurement kind.
        InvalidValueError: bad reflector, or ``admissible`` not one of the three.
    """
    if admissible not in ADMISSIBLE_MODES:
        raise InvalidValueError("admissible", admissible, f"one of {list(ADMISSIBLE_MODES)}")
    kind = measurement_kind(measure, reflector=reflector)
    kind.require_configured()
    em = ErrorModel(clm, kind, parameter_blocks(clm, kind, None))
    if clm.n_constraints <= len(clm.passive_idx):  # a square closure system: every error assembles
        return em
    layout = (kind.name, kind.block_components, kind.block_labels, kind.points_unknown)
    cached = _CHOSEN.setdefault(clm, {}).get((admissible, layout))
    if cached is None:
        cached = _redundant_model(em, admissible)
        _CHOSEN[clm][admissible, layout] = cached
        if admissible == "auto":  # what auto picked serves an explicit request for it too
            _CHOSEN[clm][cached.admissible, layout] = cached
    return dataclasses.replace(cached, kind=kind)


#: The ways of keeping a redundant closure system's errors (:func:`build_error_model`).
ADMISSIBLE_MODES = ("auto", "components", "subspace")
#: The error models of redundant closure systems built so far, per model and (mode, layout of
#: the measured block): the subspace costs 1 - 10 s, one model never builds it twice.
_CHOSEN: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _redundant_model(em: ErrorModel, admissible: str) -> ErrorModel:
    """The error model of a redundant closure system for one ``admissible`` mode (``em``: the
    unrestricted model)."""
    clm, kind = em.clm, em.kind
    qs, exact_qs = generic_poses(clm), generic_poses(clm, EXACT_POSES, seed=1)
    every = [*qs, *exact_qs[1:]]
    components = None
    gaps: list[str] = []  # the decisions without a clear gap (null_basis)
    if admissible != "subspace":
        components = ErrorModel(
            clm, kind, parameter_blocks(clm, kind, admissible_components(em, qs))
        )
        if admissible == "components" or (not _missed(components, every, gaps) and not gaps):
            return components
    if components is not None and gaps:  # auto: what rounding may decide is not a default
        warn_gaps(gaps, f"auto keeps the {components.n} components admissible alone")
        return components
    basis, single = admissible_unit(em, qs, exact_qs, gaps)
    if gaps:
        if components is not None:
            warn_gaps(gaps, f"auto keeps the {components.n} components admissible alone")
            return components
        warn_gaps(gaps, "the subspace is built anyway, as asked")
    subspace = dataclasses.replace(
        verified(parametrized(em, basis, single), qs), admissible="subspace"
    )
    # the cheap test is an upper bound: a subspace that sees no more keeps today's model
    if components is not None and _seen(subspace, every) <= _seen(components, every):
        return components
    return subspace


def _seen(em: ErrorModel, qs: Sequence[np.ndarray]) -> int:
    """The rank of the stacked identification Jacobian at ``qs`` with the device registration's
    columns (:func:`_device_columns`): what the measurement sees of the model."""
    return _unit_rank(np.hstack([stacked_jacobian(em, qs), _device_columns(em, qs)]))


def missed_directions(
    components: ErrorModel, configurations: Sequence[np.ndarray] | None = None
) -> int:
    """How many first-order admissible directions beyond the span of the components admissible
    alone the measurement sees: the cheap test of ``admissible="auto"``.

    An upper bound of the exactly admissible subspace T: the first-order admissible subspace A1
    (the null space of the out-of-range closure residuals at home and the generic poses of the
    subspace, :func:`admissible_unit`), restricted to the radical ``B(z, c) = 0`` of the
    second-order forms at home with every component c admissible alone (T is totally isotropic
    and holds them: out-of-plane tilts of a planar mechanism leave), plus every component in no
    loop. It and the components' span, each with
    the device registration's 6 directions (a rigid motion of the whole robot, which the device
    frame takes up), are mapped by the stacked identification Jacobian at the same poses; the
    difference of the ranks (unit columns, :data:`RANK_RTOL`) is what the components may miss.
    Zero: the subspace adds nothing the measurement sees. Positive: it may (an upper bound: the
    Delta's 3 and gepetto's robot_delta's 1, whose subspaces add no rank, measured).

    Args:
        components: an error model restricted to the components admissible alone
            (``build_error_model(..., admissible="components")``).
        configurations: assembled configurations (home first) to decide at; None: home and the
            seeded generic poses of the subspace (3 + 9).

    Returns:
        The number of missed directions (>= 0); a :class:`PrruWarning` when a decision of it has
        no clear gap in singular values (:data:`_MIN_GAP`).
    """
    gaps: list[str] = []
    missed = _missed(components, configurations, gaps)
    if gaps:
        warnings.warn(
            "missed_directions: no clear gap in singular values (" + "; ".join(gaps) + ")",
            PrruWarning,
            stacklevel=2,
        )
    return missed


def _missed(
    components: ErrorModel, configurations: Sequence[np.ndarray] | None, gaps: list[str]
) -> int:
    """:func:`missed_directions`, its decisions without a clear gap added to ``gaps``."""
    clm, kind = components.clm, components.kind
    em = ErrorModel(clm, kind, parameter_blocks(clm, kind, None))
    size = mechanism_size(clm)
    col = np.where([TWIST_UNITS[c] == "m" for b in em.blocks for c in b.components], size, 1.0)
    rows = row_scale(clm, size)
    if configurations is None:
        configurations = [*generic_poses(clm), *generic_poses(clm, EXACT_POSES, seed=1)[1:]]
    every = list(configurations)
    first, moved = [], np.zeros(em.n)
    for q in every:
        G_q, G_local = closure_jacobians(em, clm, q)
        G_p = G_local[:, em.local_index] * col
        moved = np.maximum(moved, np.abs(G_p).max(axis=0))
        first.append(projected(G_q, G_p, clm.passive_idx, rows))
    kept = np.zeros(em.n, dtype=bool)
    for b in components.blocks:
        full = em.block(b.name)
        kept[[full.start + full.components.index(c) for c in b.components]] = True
    loop = np.flatnonzero(moved > 0.0)
    Z = null_basis(np.vstack(first)[:, loop], ADMISSIBLE_TOL, gaps, "first-order admissible errors")
    seeds = Z.T[:, kept[loop]]
    if seeds.shape[1] and Z.shape[1] > seeds.shape[1]:
        # an exact line z and a component c admissible alone have B(z, c) = 0 (module doc); at
        # home alone: the generic poses removed no more on the mechanisms measured (README zoo)
        forms = bilinear_rows(em, every[:1], (loop, col, rows, Z), seeds)
        Z = Z @ null_basis(
            forms.reshape(-1, Z.shape[1]), SECOND_ORDER_TOL, gaps, "second-order restriction"
        )
    A1 = np.zeros((em.n, Z.shape[1]))
    A1[loop] = Z
    A1 = np.hstack([A1, np.eye(em.n)[:, moved == 0.0]]) * col[:, None]  # unit scale to m, rad
    J, device = stacked_jacobian(em, every), _device_columns(em, every)
    seen = _unit_rank(np.hstack([J @ A1, device])) - _unit_rank(np.hstack([J[:, kept], device]))
    return max(seen, 0)


def _device_columns(em: ErrorModel, qs: Sequence[np.ndarray]) -> np.ndarray:
    """(len(qs) kind.dim, 6) the readings' derivatives with respect to the device registration (a
    left twist of the base [m, rad]): a rigid motion of the whole robot, which the calibration's
    device frame takes up, is never a direction the error model must add."""
    clm, data, out = em.clm, em.clm.model.createData(), []
    for q in qs:
        pin.framesForwardKinematics(clm.model, data, q)
        oMm = data.oMf[clm.measured_frame_id]
        out.append(em.kind.reading_jacobian(oMm) @ oMm.inverse().action)
    return np.vstack(out)


def _unit_rank(J: np.ndarray) -> int:
    """Numerical rank of a Jacobian with unit columns (:func:`unit_columns`, :data:`RANK_RTOL`)."""
    sv = np.linalg.svd(unit_columns(J), compute_uv=False)
    return int(np.sum(sv > RANK_RTOL * sv[0])) if sv.size and sv[0] > 0 else 0


#: A singular value below this fraction of the largest counts as zero in rank decisions. The
#: analytic Jacobian's null singular values sit near 1e-15 relative; identifiable ones above 1e-6.
RANK_RTOL = 1e-9


def unit_columns(jacobian: np.ndarray) -> np.ndarray:
    """The Jacobian with every column scaled to unit norm, rounding-level columns set to zero.

    A column whose norm is below :data:`RANK_RTOL` times the largest (e.g. a passive revolute's
    rotation about its own axis, ~1e-15) is noise: scaling it to unit norm would turn rounding
    into a fake identifiable direction. Every rank and condition figure of the package scales
    columns with this one rule.
    """
    norms = np.linalg.norm(jacobian, axis=0)
    zero = norms <= RANK_RTOL * norms.max(initial=0.0)  # all columns when the matrix is zero
    return jacobian / np.where(zero, np.inf, norms)


__all__ = [
    "ADMISSIBLE_MODES",
    "RANK_RTOL",
    "ErrorModel",
    "ParameterBlock",
    "Placement",
    "admissible_components",
    "build_error_model",
    "chain_exp",
    "identification_jacobian",
    "local_twist_jacobian",
    "missed_directions",
    "simulate_measurement",
    "stacked_jacobian",
    "twist_jacobian",
    "unit_columns",
]
