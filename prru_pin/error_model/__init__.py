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

import contextlib
import dataclasses
import enum
import functools
import warnings
import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import scipy.linalg
from numpy.typing import ArrayLike
from scipy.linalg.lapack import dgesv

# the package's own measurement kinds registered wherever kinds are resolved by name (the package
# __init__ imports nothing eagerly)
from . import gauge, reflectors  # noqa: F401
from .conventions import TWIST_LABELS, TWIST_UNITS
from .exceptions import InvalidValueError, PrruError, PrruWarning, UnknownNameError
from .kinematics import (
    CLOSURE_TOL,
    LOCAL,
    ForwardKinematics,
    assemble_home,
    linearize_closure,
    solve_closure,
    solve_forward_kinematics,
    workspace,
)
from .measures import MeasurementKind, measurement_kind
from .model import ClosedLoopModel

_ALL = (0, 1, 2, 3, 4, 5)
#: Closure residual [m and rad] the generic poses of the admissibility tests are polished to.
_POLISH_TOL = 1e-14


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
        coupling: None when every parameter is one component of its block (the blocks' local
            twists are the parameters in :attr:`local_index`'s columns); else ``L``,
            (n_local, n) [m or rad per m or rad]: the blocks' local twists are ``L @ params``,
            each parameter driving its own (pivot) component with coefficient 1 and, for a
            coupled parameter, dependent components of its own or other blocks (module doc).
        admissible: how the closure system's errors were kept, ``"components"`` or
            ``"subspace"`` (:func:`build_error_model`; a square closure system: ``"components"``,
            every component).
    """

    clm: ClosedLoopModel
    kind: MeasurementKind
    blocks: tuple[ParameterBlock, ...]
    coupling: np.ndarray | None = None
    admissible: str = "components"

    @functools.cached_property
    def n(self) -> int:
        """Number of (full) error parameters."""
        return self.blocks[-1].start + self.blocks[-1].size

    @functools.cached_property
    def n_coupled(self) -> int:
        """Number of coupled parameters: those driving more than their own component."""
        if self.coupling is None:
            return 0
        return int(np.sum(np.count_nonzero(self.coupling, axis=0) > 1))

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

    def local_twists(self, params: np.ndarray) -> np.ndarray:
        """(n_local,) [m, rad] every block's local twist of a full parameter vector (6 per block,
        in block order); unknown marker points move no frame: their block's twist is zero."""
        p = np.asarray(params, dtype=float)
        if self.coupling is not None:
            out = self.coupling @ p
        else:
            out = np.zeros(self.n_local)
            out[self.local_index] = p
        if self.kind.points_unknown:
            out[self.n_local - 6 :] = 0.0
        return out

    def perturbed_model(self, params: np.ndarray) -> pin.Model:
        """A copy of the Pinocchio model with the placements moved by ``params`` (n,) [m, rad]
        (not assembled: see :meth:`apply`)."""
        model = pin.Model(self.clm.model)
        points = self.measured_block if self.kind.points_unknown else None
        twists = self.local_twists(params) if self.coupling is not None else None
        for k, b in enumerate(self.blocks):
            if b is points:
                continue
            if twists is None:
                error = b.error(params[b.slice])
            elif np.any(twists[6 * k : 6 * k + 6]):
                error = pin.exp6(twists[6 * k : 6 * k + 6])
            else:
                continue
            if b.placement is Placement.JOINT:
                model.jointPlacements[b.index] = model.jointPlacements[b.index] * error
            else:
                frame = model.frames[b.index]
                frame.placement = frame.placement * error
                model.frames[b.index] = frame
        return model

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
        model = self.perturbed_model(p)
        return assemble_home(dataclasses.replace(self.clm, model=model), self.clm.q_home)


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
            exactly admissible subspace, coupled parameters included (:func:`_admissible_unit`,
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
    em = ErrorModel(clm, kind, _blocks(clm, kind, None))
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
    qs, exact_qs = _generic_poses(clm), _generic_poses(clm, _EXACT_POSES, seed=1)
    every = [*qs, *exact_qs[1:]]
    components = None
    gaps: list[str] = []  # the decisions without a clear gap (_null_basis)
    if admissible != "subspace":
        components = ErrorModel(clm, kind, _blocks(clm, kind, admissible_components(em, qs)))
        if admissible == "components" or (not _missed(components, every, gaps) and not gaps):
            return components
    if components is not None and gaps:  # auto: what rounding may decide is not a default
        _warn_gaps(gaps, f"auto keeps the {components.n} components admissible alone")
        return components
    basis, single = _admissible_unit(em, qs, exact_qs, gaps)
    if gaps:
        if components is not None:
            _warn_gaps(gaps, f"auto keeps the {components.n} components admissible alone")
            return components
        _warn_gaps(gaps, "the subspace is built anyway, as asked")
    subspace = dataclasses.replace(
        _verified(_parametrized(em, basis, single), qs), admissible="subspace"
    )
    # the cheap test is an upper bound: a subspace that sees no more keeps today's model
    if components is not None and _seen(subspace, every) <= _seen(components, every):
        return components
    return subspace


def _warn_gaps(gaps: list[str], outcome: str) -> None:
    """The loud warning of a subspace decision without a clear gap (:data:`_MIN_GAP`)."""
    warnings.warn(
        "error model: the admissible subspace is not decided with a clear gap in singular "
        f"values (a ratio below {_MIN_GAP:.0e}: " + "; ".join(dict.fromkeys(gaps)) + "), so its "
        f"count may change with the solver or the BLAS build; {outcome}. "
        "admissible='subspace' forces the subspace, admissible='components' asks for the "
        "components",
        PrruWarning,
        stacklevel=4,  # the caller of build_error_model
    )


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
    subspace, :func:`_admissible_unit`), restricted to the radical ``B(z, c) = 0`` of the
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
    em = ErrorModel(clm, kind, _blocks(clm, kind, None))
    size = _size(clm)
    col = np.where([TWIST_UNITS[c] == "m" for b in em.blocks for c in b.components], size, 1.0)
    rows = _row_scale(clm, size)
    if configurations is None:
        configurations = [*_generic_poses(clm), *_generic_poses(clm, _EXACT_POSES, seed=1)[1:]]
    every = list(configurations)
    first, moved = [], np.zeros(em.n)
    for q in every:
        G_q, G_local = _closure_jacobians(em, clm, q)
        G_p = G_local[:, em.local_index] * col
        moved = np.maximum(moved, np.abs(G_p).max(axis=0))
        first.append(_projected(G_q, G_p, clm.passive_idx, rows))
    kept = np.zeros(em.n, dtype=bool)
    for b in components.blocks:
        full = em.block(b.name)
        kept[[full.start + full.components.index(c) for c in b.components]] = True
    loop = np.flatnonzero(moved > 0.0)
    Z = _null_basis(
        np.vstack(first)[:, loop], _ADMISSIBLE_TOL, gaps, "first-order admissible errors"
    )
    seeds = Z.T[:, kept[loop]]
    if seeds.shape[1] and Z.shape[1] > seeds.shape[1]:
        # an exact line z and a component c admissible alone have B(z, c) = 0 (module doc); at
        # home alone: the generic poses removed no more on the mechanisms measured (README zoo)
        forms = _bilinear_rows(em, every[:1], (loop, col, rows, Z), seeds)
        Z = Z @ _null_basis(
            forms.reshape(-1, Z.shape[1]), _SECOND_ORDER_TOL, gaps, "second-order restriction"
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
#: Poses (besides home) the exactly admissible lines are decided at: a few poses admit
#: combinations that others break (a spherical 3-RRR: with 3 poses, lines exact at all three
#: that a fourth breaks), 9 leave none (measured: 7 already none).
_EXACT_POSES = 9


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


def _generic_poses(
    clm: ClosedLoopModel, count: int = _ADMISSIBILITY_POSES, seed: int = 0
) -> list[np.ndarray]:
    """Home and up to ``count`` seeded generic assembled configurations."""
    rng = np.random.default_rng(seed)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    half = 0.25 * (lim[:, 1] - lim[:, 0])
    qs = [clm.q_home]
    for _ in range(count):
        a = np.clip(home + rng.uniform(-half, half), lim[:, 0], lim[:, 1])
        try:
            q = solve_forward_kinematics(clm, a).q
        except PrruError:  # out of reach or another assembly mode: home and the others decide
            continue
        # polished to rounding level: the second-order tests read residuals of 1e-12 (a pose
        # closed only to the solver's 1e-12, as the Python solver leaves it, halves the exact
        # subspace of the coaxial rings)
        with contextlib.suppress(PrruError):
            q = solve_closure(clm, q, tol=_POLISH_TOL, max_iter=5).q
        qs.append(q)
    return qs


def _size(clm: ClosedLoopModel) -> float:
    """[m] the mechanism's size at home: the largest distance between two joint origins (>= 1 mm),
    the length scale of unit-scale twists (as :mod:`prru_pin.identifiability`'s)."""
    data = clm.model.createData()
    pin.forwardKinematics(clm.model, data, clm.q_home)
    origins = np.array([M.translation for M in data.oMi])
    return max(float(np.linalg.norm(origins[:, None] - origins[None], axis=-1).max()), 1e-3)


def _row_scale(clm: ClosedLoopModel, size: float) -> np.ndarray:
    """(n_eq,) unit-scale factors of the closure rows: every type's first three rows are lengths."""
    return np.concatenate(
        [[1 / size if k < 3 else 1.0 for k in range(c.dim)] for c in clm.closures]
    )


def _projected(G_q: np.ndarray, G_p: np.ndarray, pas: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The part of the (row-scaled) parameter Jacobian outside the range of the passive closure
    Jacobian: the first-order closure residual the passive joints cannot absorb."""
    G_p = rows[:, None] * G_p
    U, sv, _ = np.linalg.svd(rows[:, None] * G_q[:, pas], full_matrices=False)
    U = U[:, sv > sv[0] * 1e-10]  # the range: rank-revealing, rounding-level values dropped
    return G_p - U @ (U.T @ G_p)


def _null_basis(
    A: np.ndarray, tol: float, gaps: list[str] | None = None, decision: str = ""
) -> np.ndarray:
    """Orthonormal basis (columns) of the null space of A (singular values <= tol max(1, s0)).

    ``gaps`` collects, for a cut that decides a count of the admissible subspace (``decision``
    names it), a line when the singular values on either side of the cut are closer than
    :data:`_MIN_GAP`: rounding may then move one across, so the caller says so, never silently.
    """
    if A.shape[0] == 0:
        return np.eye(A.shape[1])
    # Vt is square either way; the full U of a tall stack (thousands of rows) is never needed
    _, sv, Vt = np.linalg.svd(A, full_matrices=A.shape[0] < A.shape[1])
    cut = tol * max(1.0, sv[0] if sv.size else 0.0)
    rank = int(np.sum(sv > cut))
    if gaps is not None and 0 < rank < sv.size and sv[rank - 1] < _MIN_GAP * sv[rank]:
        gaps.append(
            f"{decision}: last kept {sv[rank - 1]:.2e}, first dropped {sv[rank]:.2e}, cut {cut:.1e}"
        )
    return Vt[rank:].T


#: The smallest ratio of the singular values on either side of a cut of the admissible
#: subspace's decisions that counts as a clear gap: measured gaps are 1e5 - 1e12 (first order:
#: 5e-2 against 1e-14; second order: 9e-4 against 6e-9, spherical 3-RRR).
_MIN_GAP = 1e3


#: The step [unit scale] of the symmetric differences that estimate the second-order closure
#: residual: its error is O(step^2) = 1e-8 relative, the solver's rounding 1e-15 / step 1e-11.
_SECOND_ORDER_STEP = 1e-4
#: A bilinear form of the second-order residual below this [unit scale] is zero: an
#: inadmissible pair of errors leaves O(1) (a Delta bar made longer alone: 1), the estimate's
#: own error is ~1e-8; at 1e-4 pairs coupled by 1e-5 passed, and their combinations left
#: 1e-11 of closure residual at 1 mrad (measured, spherical 3-RRR): more than the solver's.
_SECOND_ORDER_TOL = 1e-6


def _admissible_unit(
    em: ErrorModel, qs: Sequence[np.ndarray], exact_qs: Sequence[np.ndarray], gaps: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """The exactly admissible subspace of a redundant closure system, unit scale.

    First order: the null space A1 of the stacked out-of-range residuals (:func:`_projected`)
    at every pose. Second order, on A1's directions that move a loop: the least-squares closure
    residual of ``t z`` is ``t^2 Q(z)``; the common radical of Q's bilinear forms (every
    residual row, every pose) is kept, with the single components that close alone at the
    prior's scale (:func:`_closes_when_applied`, today's rule, so a component-admissible
    mechanism keeps its parameters).

    Returns:
        (em.n, d) orthonormal basis [unit scale: lengths / the size] and (em.n,) bool: the
        components admissible alone; ``gaps`` gets the decisions without a clear gap.
    """
    clm = em.clm
    size = _size(clm)
    col = np.where([TWIST_UNITS[c] == "m" for b in em.blocks for c in b.components], size, 1.0)
    rows = _row_scale(clm, size)
    pas = clm.passive_idx
    first, moved = [], np.zeros(em.n)
    for q in [*qs, *exact_qs[1:]]:
        G_q, G_local = _closure_jacobians(em, clm, q)
        G_p = G_local[:, em.local_index] * col
        moved = np.maximum(moved, np.abs(G_p).max(axis=0))
        first.append(_projected(G_q, G_p, pas, rows))
    loop = np.flatnonzero(moved > 0.0)
    Z = _null_basis(
        np.vstack(first)[:, loop], _ADMISSIBLE_TOL, gaps, "first-order admissible errors"
    )
    single = moved == 0.0  # in no loop: always free
    inside = np.linalg.norm(Z @ Z.T - np.eye(len(loop)), axis=0) <= _ADMISSIBLE_TOL
    for k in np.flatnonzero(inside):
        single[loop[k]] = _closes_when_applied(em, int(loop[k]))
    exact = np.zeros((len(loop), 0))
    if Z.shape[1]:
        # a parameter moves its placements along straight lines exp(L p): the second-order
        # residual itself must vanish there (not only modulo first-order corrections)
        forms = _second_order_forms(em, qs, loop, col, rows, Z)
        seeds = Z.T[:, single[loop]]
        every = [*qs, *exact_qs[1:]]
        exact = Z @ _isotropic(
            forms, _Exact(em, every, loop, col, rows, Z, len(every)), seeds, gaps
        )
    kept = np.zeros((em.n, exact.shape[1]))
    kept[loop] = exact
    eye = np.eye(em.n)
    basis = np.linalg.svd(np.hstack([kept, eye[:, single]]), full_matrices=False)[0]
    rank = np.linalg.matrix_rank(np.hstack([kept, eye[:, single]]), 1e-9)
    return basis[:, :rank], single


def _second_order_forms(
    em: ErrorModel,
    qs: Sequence[np.ndarray],
    loop: np.ndarray,
    col: np.ndarray,
    rows: np.ndarray,
    Z: np.ndarray,
) -> np.ndarray:
    """(poses n_eq, d, d) the bilinear forms of the second-order closure residual on A1's basis Z
    (columns, unit scale, over the ``loop`` components), symmetrised (:func:`_bilinear_rows` of
    every basis direction)."""
    forms = _bilinear_rows(em, qs, (loop, col, rows, Z), np.eye(Z.shape[1]))
    stacked = forms.reshape(-1, Z.shape[1], Z.shape[1])
    return 0.5 * (stacked + stacked.transpose(0, 2, 1))


def _bilinear_rows(
    em: ErrorModel, qs: Sequence[np.ndarray], scaled: tuple, directions: np.ndarray
) -> np.ndarray:
    """(poses, n_eq, k, d) ``B(z, .)`` on A1's basis Z for each of the ``directions`` (d, k) z
    (A1 coordinates); ``scaled`` = (loop, col, rows, Z) as in :func:`_admissible_unit`.

    ``B(z, .) = (dF(t z) - dF(-t z)) / (2 t)``, ``dF`` the derivative of the least-squares
    residual with the actuators held, ``(I - U U^T) G_p`` at the solved configuration of the
    perturbed model (``U`` the range of its passive closure Jacobian).
    """
    loop, col, rows, Z = scaled
    clm, pas = em.clm, em.clm.passive_idx
    forms = np.zeros((len(qs), clm.n_constraints, directions.shape[1], Z.shape[1]))

    def difference(z: np.ndarray, t: float) -> np.ndarray:
        sides = []
        for sign in (1.0, -1.0):
            params = np.zeros(em.n)
            params[loop] = sign * t * col[loop] * (Z @ z)
            perturbed = dataclasses.replace(clm, model=em.perturbed_model(params))
            side = []
            for q in qs:
                q_ls = _least_squares_closure(perturbed, q)
                G_q, G_local = _closure_jacobians(em, perturbed, q_ls)
                G_p = chain_exp(em, params, G_local)[:, loop] * col[loop]
                side.append(_projected(G_q, G_p, pas, rows) @ Z)
            sides.append(np.array(side))
        return (sides[0] - sides[1]) / (2 * t)

    t = _SECOND_ORDER_STEP
    for i, z in enumerate(directions.T):
        # Richardson: the symmetric difference's O(t^2) error (~1e-8, the level of the forms'
        # small true values on some mechanisms: a gap of 2e2 only) cancels, leaving O(t^4) and
        # rounding / t (~1e-11)
        forms[:, :, i, :] = (4.0 * difference(z, 0.5 * t) - difference(z, t)) / 3.0
    return forms


#: A point of a quadric's zero set is found when its residual is below this times its squared
#: norm [unit scale]: the forms are estimated to ~1e-8, an isolated non-zero is O(1).
_ZERO_TOL = 1e-7


def _isotropic(forms: np.ndarray, exact: _Exact, seeds: np.ndarray, gaps: list[str]) -> np.ndarray:
    """(d, r) orthonormal basis of the largest subspace of exactly admissible straight lines,
    found on the vector quadratic form ``Q(z) = forms[:, i, j] z_i z_j`` of their second-order
    residual.

    That subspace T is totally isotropic for Q: every exactly admissible z found (a zero of Q by
    Gauss-Newton on the plane ``c . z = 1``, c drawn off the ones found so far (seeded), then
    made exact on the closures themselves by :class:`_Exact`) restricts the search to
    ``{w : B(z, w) = 0}``, which still holds T; when Q vanishes on the whole remaining
    subspace, it is T; the exact lines found span it (each one checked, none assumed). Exact
    lines off T exist (a spherical 3-RRR: a first line restricting 35 directions to 30 or to 33,
    depending on the start): of up to :data:`_ZERO_ATTEMPTS` lines, each step takes the one
    that keeps the most directions, so that rounding, which decides where a start lands, does
    not decide the count (before: 35 or 39 parameters by solver and BLAS threads). The
    ``seeds`` (d, k), the single components admissible alone, are the first lines: what is found
    then combines with them.
    """
    found = seeds
    if seeds.shape[1]:  # the restrictions of every seed at once
        S = _null_basis(
            np.vstack([np.einsum("rab,a->rb", forms, z) for z in seeds.T]),
            _SECOND_ORDER_TOL,
            gaps,
            "second-order restriction",
        )
    else:
        S = np.eye(forms.shape[1])
    rng = np.random.default_rng(0)
    while found.shape[1] < S.shape[1]:
        B = S.T[None] @ forms @ S[None]
        known = np.linalg.qr(S.T @ found)[0] if found.shape[1] else np.zeros((S.shape[1], 0))
        best: tuple[np.ndarray, np.ndarray] | None = None
        for _ in range(_ZERO_ATTEMPTS):
            c = rng.standard_normal(S.shape[1])
            c -= known @ (known.T @ c)
            z = _quadric_zero(B, c / np.linalg.norm(c))
            z = None if z is None else exact(S, z)
            if z is None:
                continue
            # the exact lines need not form one subspace (a line off T restricts the search
            # below T): of the lines found, the one that keeps the most directions is taken, so
            # that which line a start reaches (rounding decides it) does not decide the count
            restricted = _null_basis(
                np.einsum("rab,a->rb", B, z), _SECOND_ORDER_TOL, gaps, "second-order restriction"
            )
            if best is None or restricted.shape[1] > best[1].shape[1]:
                best = (z, restricted)
            if restricted.shape[1] == S.shape[1]:  # keeps every direction: none does better
                break
        if best is None:  # no further exact line: the ones found span T
            break
        found = np.column_stack([found, S @ best[0]])
        S = S @ best[1]
    return np.linalg.qr(found)[0] if found.shape[1] else found


#: Random planes tried for each further exactly admissible line (the one keeping the most
#: directions is taken; a line keeping all ends the attempts) before the search stops.
_ZERO_ATTEMPTS = 5
#: Gauss-Newton steps that make a line exact (measured: 7 from a second-order zero).
_EXACT_ITERATIONS = 20
#: Steps before the Gauss-Newton's progress is judged.
_EXACT_SETTLE = 4
#: The step [unit scale] at which a line is made and checked exact: large enough that a
#: higher-order residual stands out of rounding (O(s^3) = 1e-6), small enough for the
#: Gauss-Newton from a second-order zero to converge (at 5e-2 it finds fewer lines: 19 of the
#: spherical 3-RRR's 24, measured).
_EXACT_STEP = 1e-2
#: An exactly admissible line closes the loops to rounding (~1e-15 in unit scale); a
#: second-order zero that a higher order breaks leaves O(s^3) (measured: 5e-11 at s = 1e-3 on
#: the spherical 3-RRR, so ~5e-8 at 1e-2).
_EXACT_TOL = 1e-13
#: Residual [unit scale] at which the Gauss-Newton stops improving a line: rounding.
_EXACT_POLISH = 1e-15


class _Exact:
    """Makes a direction of A1 an exactly admissible straight line: Gauss-Newton on the
    least-squares closure residuals of ``+-s z`` (s = :data:`_EXACT_STEP`, every pose, actuators
    held) over the directions of a subspace, on the plane of the start; None when it does not
    reach :data:`_EXACT_TOL`, or the line is not exact at ``s / 2`` too."""

    def __init__(self, em, qs, loop, col, rows, Z, solve_poses: int):
        self.em, self.qs, self.loop, self.col, self.rows, self.Z = em, qs, loop, col, rows, Z
        self.solve_poses = solve_poses

    def _residual(self, u: np.ndarray, qs: Sequence[np.ndarray], jacobian: bool = True):
        """The unit-scale least-squares closure residuals of the errors ``u`` (loop components,
        unit scale) at ``qs``, stacked, and their derivative along A1's basis."""
        em, clm, loop = self.em, self.em.clm, self.loop
        params = np.zeros(em.n)
        params[loop] = self.col[loop] * u
        perturbed = dataclasses.replace(clm, model=em.perturbed_model(params))
        res, jac = [], []
        for q in qs:
            q_ls = _least_squares_closure(perturbed, q)
            G_q, G_local = _closure_jacobians(em, perturbed, q_ls)
            res.append(self.rows * linearize_closure(perturbed, q_ls)[0])
            if jacobian:
                G_p = chain_exp(em, params, G_local)[:, loop] * self.col[loop]
                jac.append(_projected(G_q, G_p, clm.passive_idx, self.rows) @ self.Z)
        return np.concatenate(res), (np.vstack(jac) if jacobian else None)

    def __call__(self, S: np.ndarray, z: np.ndarray) -> np.ndarray | None:
        plane = _null_basis(z[None, :], 1e-12)
        y, s, previous = z / (z @ z), _EXACT_STEP, np.inf
        for it in range(_EXACT_ITERATIONS):
            r_p, J_p = self._residual(s * (self.Z @ (S @ y)), self.qs)
            r_m, J_m = self._residual(-s * (self.Z @ (S @ y)), self.qs)
            r = np.abs(np.concatenate([r_p, r_m])).max()
            # down to rounding: the line's coefficients are then as exact as the closures (a
            # line stopped at the tolerance is off by ~1e-7, which the rank then sees)
            # Gauss-Newton towards an exact line gains at least a factor 2 per step once it has
            # left the second-order zero (its first steps may grow the residual)
            if r <= _EXACT_POLISH or (it >= _EXACT_SETTLE and r > 0.5 * previous):
                break
            previous = r
            J = np.vstack([s * J_p @ S, -s * J_m @ S]) @ plane
            # J is O(s^2) and rank deficient (T itself): a truncated, bounded step
            step = plane @ np.linalg.lstsq(J, np.concatenate([r_p, r_m]), rcond=1e-8)[0]
            y = y - step * min(1.0, 0.5 / max(float(np.linalg.norm(step)), 1e-300))
        line = self.Z @ (S @ y)
        for t in (s, -s, 0.5 * s):  # every pose, and a third point of the line
            if np.abs(self._residual(t * line, self.qs, False)[0]).max() > _EXACT_TOL:
                return None
        return y / np.linalg.norm(y)


def _quadric_zero(B: np.ndarray, c: np.ndarray) -> np.ndarray | None:
    """A unit zero of ``Q(z) = B[:, a, b] z_a z_b`` on the plane ``c . z = 1`` by Gauss-Newton
    from ``c``, or None when it does not converge there."""
    plane = _null_basis(c[None, :], 1e-12)
    z = c.copy()
    for _ in range(60):
        value = np.einsum("rab,a,b->r", B, z, z)
        if np.linalg.norm(value) <= 1e-12 * (z @ z):
            break
        J = 2.0 * np.einsum("rab,a->rb", B, z) @ plane
        z = z - plane @ np.linalg.lstsq(J, value, rcond=None)[0]
    value = np.einsum("rab,a,b->r", B, z, z)
    if not np.isfinite(z).all() or np.linalg.norm(value) > _ZERO_TOL * (z @ z):
        return None
    return z / np.linalg.norm(z)


def _least_squares_closure(clm: ClosedLoopModel, q: np.ndarray, iterations: int = 30) -> np.ndarray:
    """The configuration nearest ``q`` that minimises the closure residual with the actuators
    held (Gauss-Newton on the passive coordinates; the residual need not vanish)."""
    pas = clm.passive_idx
    q = np.array(q, dtype=float)
    for _ in range(iterations):
        r, G_q = linearize_closure(clm, q)
        step = np.zeros(clm.model.nv)
        step[pas] = -np.linalg.lstsq(G_q[:, pas], r, rcond=None)[0]
        q = pin.integrate(clm.model, q, step)
        if np.abs(step).max() <= 1e-15:
            break
    return q


def _parametrized(em: ErrorModel, basis: np.ndarray, single: np.ndarray) -> ErrorModel:
    """The error model of an admissible subspace (``basis``: unit scale, over ``em``'s
    parameters), in reduced echelon form.

    The components admissible alone first (each one parameter, uncoupled); the rest of the
    subspace then pivots on the components a column-pivoted QR picks; each pivot is a parameter
    whose dependent components follow by the fixed coefficients of the echelon form. No pivot
    but single components: no coupling (the model of :func:`admissible_components`).
    """
    n = em.n
    size = _size(em.clm)
    col = np.where([TWIST_UNITS[c] == "m" for b in em.blocks for c in b.components], size, 1.0)
    alone = single | (np.linalg.norm(basis @ basis.T - np.eye(n), axis=0) <= _ADMISSIBLE_TOL)
    rest = np.where(alone[:, None], 0.0, basis)
    U, sv, _ = np.linalg.svd(rest, full_matrices=False)
    rest = U[:, sv > 1e-9 * max(1.0, sv[0] if sv.size else 0.0)]
    columns = {int(i): np.eye(n)[:, i] for i in np.flatnonzero(alone)}
    if rest.shape[1]:
        piv = scipy.linalg.qr(rest.T, pivoting=True)[2][: rest.shape[1]]
        echelon = rest @ np.linalg.inv(rest[piv])
        echelon[np.abs(echelon) < 1e-12] = 0.0  # rounding, not a coupling
        for k, i in enumerate(piv):
            columns[int(i)] = echelon[:, k]
    params = sorted(columns)
    keep: dict[tuple[Placement, int], set[int]] = {(b.placement, b.index): set() for b in em.blocks}
    for i in params:
        b = _block_of(em, i)
        keep[b.placement, b.index].add(b.components[i - b.start])
    blocks = _blocks(em.clm, em.kind, keep)
    if not rest.shape[1]:
        return ErrorModel(em.clm, em.kind, blocks)
    L = np.zeros((em.n_local, len(params)))
    for j, i in enumerate(params):
        L[em.local_index, j] = col * columns[i] / col[i]
    return ErrorModel(em.clm, em.kind, blocks, L)


def _block_of(em: ErrorModel, index: int) -> ParameterBlock:
    return next(b for b in em.blocks if b.start <= index < b.start + b.size)


def _verified(em: ErrorModel, qs: Sequence[np.ndarray]) -> ErrorModel:
    """The coupled parameters of ``em`` that close the loops exactly: each applied alone at the
    prior's scale (1 mm or 1 mrad on its pivot), closed at home and at the generic poses to the
    solver's tolerance; one that does not is left out, with a :class:`PrruWarning` naming it."""
    if em.coupling is None:
        return em
    coupled = np.flatnonzero(np.count_nonzero(em.coupling, axis=0) > 1).tolist()
    failed: list[int] = []
    for j in coupled:
        params = np.zeros(em.n)
        params[j] = _ADMISSIBILITY_STEP
        if not _closes_everywhere(em, params, qs):
            failed.append(j)
    if not failed:
        return em
    warnings.warn(
        "error model: the admissible combinations of "
        + ", ".join(em.names[j] for j in failed)
        + " do not close the loops at 1 mm / 1 mrad (second order missed a higher one): "
        "left out of the model",
        PrruWarning,
        stacklevel=4,  # the caller of build_error_model
    )
    keep_cols = [j for j in range(em.n) if j not in failed]
    keep: dict[tuple[Placement, int], set[int]] = {(b.placement, b.index): set() for b in em.blocks}
    for j in keep_cols:
        b = _block_of(em, j)
        keep[b.placement, b.index].add(b.components[j - b.start])
    return ErrorModel(em.clm, em.kind, _blocks(em.clm, em.kind, keep), em.coupling[:, keep_cols])


def _closes_everywhere(em: ErrorModel, params: np.ndarray, qs: Sequence[np.ndarray]) -> bool:
    """Whether the loops of ``nominal + params`` close at home and at the actuators of ``qs``."""
    try:
        clm = em.apply(params)
        for q in qs[1:]:
            solve_forward_kinematics(clm, q[clm.actuated_idx], q, tol=CLOSURE_TOL)
    except PrruError:
        return False
    return True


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
    if em.coupling is not None:
        return _coupled_chain_exp(em, em.coupling, params, jac)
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


def _coupled_chain_exp(
    em: ErrorModel, L: np.ndarray, params: np.ndarray | None, jac: np.ndarray
) -> np.ndarray:
    """:func:`chain_exp` of a coupled error model (``L = em.coupling``): each block's six local
    columns times ``Jexp6`` of its twist (``L @ params``), then times ``L``."""
    if params is not None:
        twists = em.local_twists(params)
        jac = jac.copy()
        for k in range(len(em.blocks)):
            tw = twists[6 * k : 6 * k + 6]
            if np.any(tw[3:]):  # translations commute: Jexp6 of a pure translation is I
                jac[:, 6 * k : 6 * k + 6] = jac[:, 6 * k : 6 * k + 6] @ pin.Jexp6(tw)
    out = jac @ L
    if em.kind.points_unknown:
        out[:, em.measured_block.slice] = 0.0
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
