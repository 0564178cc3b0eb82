"""Identifiable parameters of the error model: the POE derivation and its numerical check.

Step 1, within a joint: a component ``c`` of ``d_j`` that commutes with the joint's own twist
``S_j`` (``[S_j, c] = 0``) satisfies ``exp(c) exp(S_j q) = exp(S_j q) exp(c)``, so it can be moved
past the joint into every placement that the joint carries (child joints, frames): revolute joints
lose the rotation about and the translation along their axis (2), prismatic joints all translations
and the rotation about the axis (4).

Step 2, across the loops: a passive joint's coordinate is not measured but solved from the closure,
so its zero offset ``d_j = S_j delta`` is absorbed at every pose (one direction per passive joint).

Step 3, what passive joint clusters and the loops absorb beyond that:

- clusters (Herve's displacement subgroups): consecutive passive joints whose screws at home span
  a Lie subalgebra ``g`` of their own dimension (spherical: three revolutes through one point;
  planar: parallel revolutes and prismatics perpendicular to them; cylindrical: a revolute and a
  prismatic on one axis) generate a subgroup ``G``: an error in ``g`` at a placement inside the
  cluster, at the one before it (proximal) or at the one right after it (distal) is undone by the
  cluster's coordinates at every pose;
- absorbed clusters: joints whose screws generate a larger algebra (a U: two intersecting
  revolutes generate every rotation about their centre) act as the whole subgroup when the
  generated directions they lack are already unidentifiable at their distal (or proximal) end: on
  a U-P-S leg the spin about the leg's line moves through the actuated P into the S;
- sweeps: an error before a joint and one after it that add up, for every value of its
  coordinate, to unidentifiable ones: rotations about the U centre before a P and about the S
  centre after it give the translations perpendicular to the leg (a U-P-S leg is a line between
  two points with a length);
- subgroups left by the loops: a sub-assembly (the bodies between a start body and an end body,
  with the side branches that close on them: a parallelogram's second rod) whose end moves
  relative to its start in a subgroup ``H`` smaller than its joints generate passes the twists
  commuting with ``H``, as one joint does those commuting with its own twist, and is swept over
  ``H`` when ``H`` is a translation group; a whole limb moved by a twist commuting with the
  motions of the frames where it meets the rest likewise (a translational platform, 3-RUU or
  Delta: a limb moved by a translation with its anchor; two parallel revolutes turning by opposite
  angles, a parallelogram: a circular translation). ``H`` is read from the velocities at home and
  the displacements at a few generic assembled poses (seeded): what the loops keep is a property
  of the motion, not of one configuration.

Clusters, absorbed clusters and sweeps are repeated until a round adds nothing independent.

Step 4 (calibration): a device frame identified with the parameters takes up the base frame
(:func:`base_frame_directions`).

Every step is an exact symmetry of the measurement map, so the span of their directions lies in
the null space of the identification Jacobian at every pose (a test checks it at poses the
derivation never saw). A serial chain ends with ``4R + 2P + 6``; a non-overconstrained, fully
actuated parallel robot without clusters gives ``4r + 2p + 6`` over all its joints (60 for the
3-PRRU); a 3-PRS whose S is three revolutes 42, a 6-UPS 66, a Delta-like 3-RUU 48. Position
measurement of one point: the measured frame contributes 3, not 6. When the closures are
redundant, the error model keeps only the errors that let the loops assemble; the unidentifiable
directions are then the admissible combinations of the above. A mechanism whose symmetries these
rules miss (a Tsai 3-UPU) shows as a numerical rank below the analytic count; an analytic count
below the numerical rank is a defect of the error model or of the derivation (directions the data
identify that it calls unidentifiable, :func:`missing_directions`); both are told apart by
:func:`explain_disagreement`.
"""

from __future__ import annotations

import enum
import itertools
import weakref
from collections.abc import Collection, Iterable, Sequence, Set
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import scipy.linalg

from ._json import to_json
from .conventions import TWIST_LABELS
from .error_model import (
    RANK_RTOL,
    ErrorModel,
    ParameterBlock,
    Placement,
    stacked_jacobian,
    unit_columns,
)
from .exceptions import IdentifiabilityError, InvalidValueError, PrruError
from .kinematics import closure_jacobian, solve_forward_kinematics

#: A direction whose reduced pivot is below this fraction of its size depends on earlier ones
#: (:func:`remove_directions`); a preferred block takes a pivot only with an entry above it.
_DEPENDENT_TOL = 1e-9
#: Spans of derived directions: a direction is independent of others when its part (unit
#: scale, normalised) outside their span is larger than this. The directions are exact to
#: ~1e-12 (products of home placements, orthonormal bases of subspaces), admissible combinations
#: of them to ~3e-8; independent ones stand out by more than 1e-4 in every shipped mechanism.
_SPAN_TOL = 1e-6
#: Subalgebra, membership and admissibility tests on unit-scale twists (lengths divided by the
#: mechanism's size): a residual below this is zero. Geometry written to full precision is exact
#: to ~1e-15. Joints that miss a subgroup by more are no cluster: what it would absorb is then
#: identifiable, weakly (S axes 1 mm apart on the 3-PRS: a singular value 7.6e-8 of the largest,
#: counted; 1 um apart: below RANK_RTOL, and the rank study reports the disagreement).
_ALGEBRA_TOL = 1e-9
#: Joint values [rad or m] at which a sweep is decided. Its membership conditions are minors of
#: twist matrices, trigonometric polynomials of degree <= 6 in a revolute's angle (polynomials of
#: degree <= 6 in a prismatic's travel): zero at 13 distinct values, they are zero at every value.
#: Irregular values keep clear of the isolated ones where a sum of subspaces degenerates.
_SWEEP_VALUES = np.linspace(-2.9, 3.1, 13) + 0.0137
#: Largest cluster tried: a subgroup of SE(3) has at most 6 dimensions.
_MAX_CLUSTER = 6

#: The steps of the derivation, as recorded in :class:`NullDirection` and
#: :class:`RemovedParameter` (``step``).
STEP_COMMUTING, STEP_OFFSET, STEP_CLUSTER, STEP_DEVICE = 1, 2, 3, 4
#: What each step means, for reports.
STEP_DESCRIPTIONS = {
    STEP_COMMUTING: "commutes with the joint's twist",
    STEP_OFFSET: "absorbs the zero offset of a passive joint",
    STEP_CLUSTER: "absorbed by a passive joint cluster or by the loops",
    STEP_DEVICE: "base frame, taken up by the device registration",
}


@dataclass(frozen=True)
class NullDirection:
    """One analytic unidentifiable direction.

    Attributes:
        joint: the joint it comes from (for a cluster: its joints joined by ``+``; ``base``).
        step: :data:`STEP_COMMUTING`, :data:`STEP_OFFSET`, :data:`STEP_CLUSTER` or
            :data:`STEP_DEVICE`.
        component: readable description (``"translation along axis"``, ...).
        vector: (n,) the direction in parameter space (not normalised).
    """

    joint: str
    step: int
    component: str
    vector: np.ndarray


@dataclass(frozen=True)
class RemovedParameter:
    """A parameter left out of the minimal set, and why."""

    name: str
    joint: str
    step: int
    reason: str


@dataclass(frozen=True)
class MinimalParameters:
    """The minimal (identifiable) parameter set.

    Attributes:
        indices: (n_min,) indices of the kept parameters in the full vector.
        names, units: of the kept parameters.
        removed: the parameters left out, each with the derivation step and reason.
        null_space: (n, n - n_min) analytic unidentifiable directions (columns, independent).
        null_directions: their descriptions.
    """

    indices: np.ndarray
    names: tuple[str, ...]
    units: tuple[str, ...]
    removed: tuple[RemovedParameter, ...]
    null_space: np.ndarray
    null_directions: tuple[NullDirection, ...]

    @property
    def n(self) -> int:
        """Number of minimal parameters."""
        return len(self.indices)

    def expand(self, minimal: np.ndarray, n_full: int) -> np.ndarray:
        """Full parameter vector (n_full,) with the minimal values and zeros elsewhere."""
        full = np.zeros(n_full)
        full[self.indices] = minimal
        return full

    def project(self, full: np.ndarray) -> np.ndarray:
        """Minimal parameters equivalent to a full vector to first order: (n_min,).

        Solves ``full = E_S x + N a`` (kept coordinates plus null directions) for ``x``.
        """
        n_full = len(full)
        basis = np.hstack([np.eye(n_full)[:, self.indices], self.null_space])
        return np.linalg.solve(basis, full)[: self.n]


# --------------------------------------------------------------------------- the model at home
@dataclass(frozen=True)
class _Home:
    """The model's geometry at home, in ``base``.

    Attributes:
        oMi: each joint's frame (after its motion).
        oMpre: each joint's frame before its motion, where its placement error acts.
        oMf: each frame.
        children: child joints of each joint (0: the universe).
        size: [m] the mechanism's size (largest distance between two joint origins, >= 1 mm),
            the length scale of twists in the tolerance tests.
    """

    oMi: tuple[pin.SE3, ...]
    oMpre: tuple[pin.SE3, ...]
    oMf: tuple[pin.SE3, ...]
    children: tuple[tuple[int, ...], ...]
    size: float


def _home(em: ErrorModel) -> _Home:
    model = em.clm.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, em.clm.q_home)
    oMi = tuple(pin.SE3(M) for M in data.oMi)
    pre = [pin.SE3.Identity()] + [
        oMi[model.parents[j]] * model.jointPlacements[j] for j in range(1, model.njoints)
    ]
    children = tuple(
        tuple(k for k in range(1, model.njoints) if model.parents[k] == j)
        for j in range(model.njoints)
    )
    origins = np.array([M.translation for M in oMi])
    spread = np.linalg.norm(origins[:, None] - origins[None], axis=-1).max(initial=0.0)
    return _Home(oMi, tuple(pre), tuple(pin.SE3(M) for M in data.oMf), children, max(spread, 1e-3))


def _screw(em: ErrorModel, jid: int) -> np.ndarray:
    """(6,) joint jid's unit twist in its own frame (linear first)."""
    name = em.clm.model.names[jid]
    axis, z = em.clm.joint_axis(name), np.zeros(3)
    return np.r_[z, axis] if em.clm.joint_kind(name) == "revolute" else np.r_[axis, z]


# --------------------------------------------------------------------------- twists -> parameters
class _Space:
    """Twists of the blocks' frames -> parameter vectors.

    A twist of a block's frame is first seen through the block's natural components (all six for
    a joint placement; a closure frame's and the measured frame's what their closure or
    measurement sees, the rest being invisible): the *natural* vector. A redundant closure system
    keeps an admissible subspace of them (single components, and coupled parameters whose
    dependent components follow: :attr:`prru_pin.error_model.ErrorModel.coupling`); a natural
    vector is a parameter vector when it lies in that subspace (:meth:`outside` is zero), its
    parameters then its entries at the parameters' own components (:meth:`parameters`).
    """

    def __init__(self, em: ErrorModel, home: _Home):
        self.em, self.home = em, home
        self.block_of = {(b.placement, b.index): i for i, b in enumerate(em.blocks)}
        maps: list[np.ndarray] = []
        rows: list[slice] = []
        pivot_rows: dict[int, int] = {}  # parameter -> the natural entry of its own component
        lifts: list[np.ndarray] = []  # per natural entry: the parameters' share of it
        start = 0
        for k, b in enumerate(em.blocks):
            m = self._natural_map(b)
            maps.append(m)
            rows.append(slice(start, start + len(m)))
            comps = [int(np.argmax(np.abs(r))) for r in m]
            for r, c in enumerate(comps):
                lift = np.zeros(em.n)
                if b is em.measured_block:  # never restricted nor coupled: entry r is its r-th
                    lift[b.start + r] = 1.0
                elif em.coupling is not None:
                    lift = em.coupling[6 * k + c].copy()
                elif c in b.components:
                    lift[b.start + b.components.index(c)] = 1.0
                if b is em.measured_block or c in b.components:
                    pivot_rows[
                        b.start + (r if b is em.measured_block else b.components.index(c))
                    ] = start + r
                lifts.append(lift)
            start += len(m)
        self.maps, self.rows, self.n_natural = maps, rows, start
        self.kept = np.array([pivot_rows[i] for i in range(em.n)], dtype=np.int64)
        self.dropped = np.setdiff1d(np.arange(start), self.kept).astype(np.int64)
        # unit scale for tolerance tests: lengths divided by the mechanism's size
        self.twist_scale = np.r_[np.full(3, 1 / home.size), np.ones(3)]
        linear = [np.abs(m[:, :3]).sum(axis=1) > 0 for m in maps]
        self.row_scale = np.where(np.concatenate(linear), 1 / home.size, 1.0)
        # natural vector of the parameters (n_natural, n), unit scale: a natural vector v is one
        # of parameters when v = lift @ v[kept]
        lift_si = np.array(lifts).reshape(start, em.n)
        self.lift = self.row_scale[:, None] * lift_si / self.row_scale[self.kept][None, :]

    def outside(self, V: np.ndarray) -> np.ndarray:
        """The part of unit-scale natural vectors (rows: natural entries) that no parameter
        vector carries: zero for an admissible direction."""
        return V - self.lift @ V[self.kept]

    def _natural_map(self, b: ParameterBlock) -> np.ndarray:
        em = self.em
        if b is em.measured_block:
            return em.kind.block_map()
        if b.placement is Placement.JOINT:
            return np.eye(6)
        for c in em.clm.closures:
            if b.index == c.frame_b_id:
                return np.eye(6)[list(c.anchor_components)]
            if b.index == c.frame_a_id:
                return np.eye(6)[list(c.frame_a_components)]
        return np.eye(6)[list(b.components)]

    def vector(self, twists: Sequence[tuple[int, np.ndarray]]) -> np.ndarray:
        """(n_natural,) natural vector of (block index, twist of its frame) pairs (summed)."""
        out = np.zeros(self.n_natural)
        for i, tw in twists:
            out[self.rows[i]] += self.maps[i] @ tw
        return out

    def matrix(self, block: int) -> np.ndarray:
        """(n_natural, 6) the natural vector of a twist on one block."""
        out = np.zeros((self.n_natural, 6))
        out[self.rows[block]] = self.maps[block]
        return out

    def parameters(self, natural: np.ndarray) -> np.ndarray:
        """The parameter vector(s) of natural vector(s) (rows: natural entries)."""
        return natural[self.kept]

    def carried(self, jid: int) -> list[tuple[int, np.ndarray, int]]:
        """Blocks carried directly by joint jid, with the (6, 6) map of a left factor ``exp(c)``
        in joint jid's frame into the twist of the block's frame that cancels it, and the frame
        carried (-1 for a joint placement; a closure's frame_a for its frame_b's block)."""
        em, home = self.em, self.home
        model = em.clm.model
        out = []
        for k in home.children[jid]:
            # exp(c) M_k = M_k exp(Ad(M_k^-1) c): cancel with d_k = -Ad(M_k^-1) c
            out.append(
                (self.block_of[Placement.JOINT, k], -model.jointPlacements[k].inverse().action, -1)
            )
        for i, b in enumerate(em.blocks):
            if b.placement is Placement.FRAME and model.frames[b.index].parentJoint == jid:
                # exp(c) jMf = jMf exp(Ad(fMj) c)
                out.append((i, -model.frames[b.index].placement.inverse().action, b.index))
        for c in em.clm.closures:
            if model.frames[c.frame_a_id].parentJoint != jid:
                continue
            # frame_a moved by exp(x) equals frame_b moved by exp(-Ad(bMa) x) in every component
            # the closure gives frame_a no block for (common to both frames, or invisible):
            # cancelled on frame_b's block
            rest = np.diag([0.0 if k in c.frame_a_components else 1.0 for k in range(6)])
            bMa = home.oMf[c.frame_b_id].actInv(home.oMf[c.frame_a_id])
            aMj = model.frames[c.frame_a_id].placement.inverse()
            ib = self.block_of[Placement.FRAME, c.frame_b_id]
            out.append((ib, bMa.action @ rest @ aMj.action, c.frame_a_id))
        return out

    def frame_motion(self, fid: int) -> np.ndarray:
        """(n_natural, 6) the natural vector of frame fid moved by a right factor ``exp(y)``: its
        own block, and for a closure's frame_a the components it has no block for, as frame_b
        moved the other way."""
        em, home = self.em, self.home
        out = np.zeros((self.n_natural, 6))
        own = self.block_of.get((Placement.FRAME, fid))
        if own is not None:
            out[self.rows[own]] = self.maps[own]
        for c in em.clm.closures:
            if c.frame_a_id == fid:
                rest = np.diag([0.0 if k in c.frame_a_components else 1.0 for k in range(6)])
                bMa = home.oMf[c.frame_b_id].actInv(home.oMf[fid])
                b = self.block_of[Placement.FRAME, c.frame_b_id]
                out[self.rows[b]] -= self.maps[b] @ bMa.action @ rest
        return out

    def body(self, jid: int, exclude: Set[int] = frozenset()) -> np.ndarray:
        """(n_natural, 6) the natural vector of a right factor ``exp(y)`` on joint jid's frame
        (after its motion): every block it carries moved by ``y`` (not the frames ``exclude``)."""
        out = np.zeros((self.n_natural, 6))
        for i, m, frame in self.carried(jid):
            if frame not in exclude:
                out[self.rows[i]] -= self.maps[i] @ m
        return out


# --------------------------------------------------------------------------- steps 1 and 2
@dataclass(frozen=True)
class _Candidate:
    """A null direction as a natural vector, before admissibility and pivoting.

    Attributes:
        joint, step, component: as :class:`NullDirection`.
        natural: (n_natural,) the direction.
        prefer: blocks whose parameters it should remove first (its own joint's, for step 1).
    """

    joint: str
    step: int
    component: str
    natural: np.ndarray
    prefer: tuple[int, ...] = ()


def _commuting_basis(kind: str, axis: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """Twists (linear, angular) that commute with a joint twist of this kind and axis."""
    z = np.zeros(3)
    out = [("translation along axis", np.r_[axis, z]), ("rotation about axis", np.r_[z, axis])]
    if kind == "prismatic":
        # all translations commute with a pure translation: add two perpendicular to the axis
        u = np.linalg.svd(axis[None, :])[2][1:]
        out += [(f"translation perpendicular to axis ({i + 1})", np.r_[u[i], z]) for i in range(2)]
    return out


def _joint_candidates(space: _Space) -> list[_Candidate]:
    """Steps 1 and 2 of every joint."""
    em = space.em
    clm = em.clm
    passive = set(clm.passive_joints)
    out = []
    for i, b in enumerate(em.blocks):
        if b.placement is not Placement.JOINT:
            continue
        kind, axis = clm.joint_kind(b.name), clm.joint_axis(b.name)
        body = space.body(b.index)
        for label, c in _commuting_basis(kind, axis):
            # c before the joint equals c after it: c on the placement, -c on what it carries
            v = space.matrix(i) @ c - body @ c
            out.append(_Candidate(b.name, STEP_COMMUTING, label, v, (i,)))
        if b.name in passive:
            v = space.matrix(i) @ _screw(em, b.index)
            out.append(_Candidate(b.name, STEP_OFFSET, "zero offset of a passive joint", v, (i,)))
    return out


# --------------------------------------------------------------------------- step 3: clusters
def _orth(A: np.ndarray, tol: float = _ALGEBRA_TOL) -> np.ndarray:
    """Orthonormal basis (columns) of the column space of A (rank at an absolute tolerance)."""
    if A.size == 0:
        return np.zeros((A.shape[0], 0))
    U, sv, _ = np.linalg.svd(A, full_matrices=False)
    return U[:, sv > tol * max(1.0, sv[0] if sv.size else 0.0)]


def _null(A: np.ndarray, tol: float = _ALGEBRA_TOL) -> np.ndarray:
    """Orthonormal basis (columns) of the null space of A."""
    if A.shape[0] == 0:
        return np.eye(A.shape[1])
    # the thin SVD has the whole right basis when rows >= columns (no rows x rows U)
    _, sv, Vt = np.linalg.svd(A, full_matrices=A.shape[0] < A.shape[1])
    rank = int(np.sum(sv > tol * max(1.0, sv[0])))
    return Vt[rank:].T


def _bracket(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Lie bracket of two twists (linear, angular): ``ad(x) y``."""
    return pin.Motion(x).cross(pin.Motion(y)).vector


def _generated(screws: np.ndarray) -> np.ndarray:
    """Orthonormal basis of the Lie algebra generated by unit-scale twists (columns)."""
    basis = _orth(screws)
    while True:
        br = [_bracket(basis[:, a], basis[:, b]) for a in range(basis.shape[1]) for b in range(a)]
        grown = _orth(np.column_stack([basis, *br])) if br else basis
        if grown.shape[1] == basis.shape[1]:
            return basis
        basis = grown


def _subgroup_name(g: np.ndarray) -> str:
    """Herve's name of the subgroup of a unit-scale subalgebra basis (columns)."""
    rot = np.linalg.matrix_rank(g[3:], _ALGEBRA_TOL)
    trans = g.shape[1] - rot
    names = {
        (3, 0): "spherical",
        (1, 2): "planar",
        (1, 1): "cylindrical",
        (1, 3): "Schoenflies",
        (3, 3): "SE(3)",
        (0, 1): "prismatic",
        (0, 2): "planar translation",
        (0, 3): "translation",
    }
    return names.get((int(rot), int(trans)), f"{g.shape[1]}-dimensional")


@dataclass(frozen=True)
class _Cluster:
    """Consecutive passive joints and the subgroup they generate.

    Attributes:
        joints: joint ids, proximal first.
        algebra: (6, m) basis of the generated algebra in the proximal frame, SI units (unit-scale
            orthonormal: see :attr:`_Space.twist_scale`).
        screws: (m, k) the joints' screws at home in that basis.
        name: Herve's name of the subgroup.
    """

    joints: tuple[int, ...]
    algebra: np.ndarray
    screws: np.ndarray
    name: str

    def label(self, em: ErrorModel) -> str:
        return "+".join(em.clm.model.names[j] for j in self.joints)


def _runs(space: _Space) -> list[list[int]]:
    """Maximal chains of passive joints, each inner one carrying the next one and nothing else
    (no other joint, no frame with a block, no closure frame)."""
    em, home = space.em, space.home
    clm = em.clm
    model = clm.model
    passive = {model.getJointId(n) for n in clm.passive_joints}
    frames = {b.index for b in em.blocks if b.placement is Placement.FRAME}
    frames |= {c.frame_a_id for c in clm.closures} | {c.frame_b_id for c in clm.closures}
    bearing = {model.frames[f].parentJoint for f in frames}

    def single_next(j: int) -> int | None:
        kids = home.children[j]
        if j in bearing or len(kids) != 1 or kids[0] not in passive:
            return None
        return kids[0]

    inner = {k for j in passive if (k := single_next(j)) is not None}
    runs = []
    for j in sorted(passive - inner):
        run = [j]
        while (k := single_next(run[-1])) is not None:
            run.append(k)
        runs.append(run)
    return runs


def _clusters(space: _Space) -> list[_Cluster]:
    """Every sub-chain of 2 to 6 joints of a passive run whose screws are independent, with the
    algebra they generate (smallest first)."""
    em, home = space.em, space.home
    D = space.twist_scale
    out = []
    for run in _runs(space):
        for a in range(len(run)):
            for b in range(a + 2, min(len(run), a + _MAX_CLUSTER) + 1):
                joints = tuple(run[a:b])
                P = home.oMpre[joints[0]]
                unit = np.column_stack(
                    [D * (P.actInv(home.oMi[j]).action @ _screw(em, j)) for j in joints]
                )
                if _orth(unit).shape[1] < len(joints):
                    continue  # dependent screws (coaxial revolutes): no subgroup of their number
                g = _generated(unit)
                out.append(_Cluster(joints, g / D[:, None], g.T @ unit, _subgroup_name(g)))
    return sorted(out, key=lambda cl: (cl.algebra.shape[1], len(cl.joints)))


def _cluster_maps(space: _Space, cl: _Cluster) -> tuple[list[tuple[str, np.ndarray]], np.ndarray]:
    """The (n_natural, m) maps of the algebra's basis into the cluster's placements: (label, map)
    for the proximal and inner placements, and the map into the distal one (what the last joint
    carries)."""
    em, home = space.em, space.home
    names = em.clm.model.names
    P = home.oMpre[cl.joints[0]]
    placements = []
    for j in cl.joints:
        i = space.block_of[Placement.JOINT, j]
        where = "proximal placement" if j == cl.joints[0] else "inner placement"
        M = space.matrix(i) @ home.oMpre[j].actInv(P).action @ cl.algebra
        placements.append((f"{where} {names[j]}", M))
    last = cl.joints[-1]
    distal = space.body(last) @ home.oMi[last].actInv(P).action @ cl.algebra
    return placements, distal


def _absorbed(
    space: _Space, Q: np.ndarray, maps: np.ndarray, coefficients: np.ndarray
) -> np.ndarray:
    """(c, a) a basis of the combinations of ``coefficients`` (c columns) whose natural vectors
    ``maps @ coefficients`` lie in span(Q) (Q orthonormal, unit scale)."""
    M = space.row_scale[:, None] * (maps @ coefficients)
    residual = M - Q @ (Q.T @ M)
    return _null(residual / max(np.abs(M).max(), 1e-300))


def _cluster_candidates(space: _Space, cl: _Cluster, Q: np.ndarray | None) -> list[_Candidate]:
    """The directions of a cluster: every generated direction at each of its placements. For a
    cluster generating more than its joints, only when the directions it lacks are already
    unidentifiable (in span(Q), the directions known so far) at its distal or its proximal end;
    else none."""
    em = space.em
    m, k = cl.screws.shape
    placements, distal = _cluster_maps(space, cl)
    if m > k:
        if Q is None:
            return []
        eye = np.eye(m)
        ends = (distal, placements[0][1])
        if not any(
            _orth(np.hstack([_absorbed(space, Q, end, eye), cl.screws])).shape[1] == m
            for end in ends
        ):
            return []
    label = f"{cl.name} cluster {cl.label(em)}"
    own = tuple(space.block_of[Placement.JOINT, j] for j in cl.joints)
    return [
        _Candidate(cl.label(em), STEP_CLUSTER, f"{label}, {where} ({d + 1}/{m})", M[:, d], own)
        for where, M in [*placements, ("distal placement", distal)]
        for d in range(m)
    ]


@dataclass(frozen=True)
class _Link:
    """A joint, or a sub-assembly between two bodies, with the displacements it can take.

    Moving the sub-assembly rigidly by ``x`` (a twist of body A, the link's start) equals, at a
    displacement ``F`` of body B (the link's end) relative to A, moving what B carries out of it
    by ``Ad(F^-1) x``.

    Attributes:
        before: (n_natural, 6) natural vector of the sub-assembly moved by ``x`` (in A's frame).
        after: (n_natural, 6) natural vector of what B carries out of it moved by ``y``.
        displacements: sampled displacements of B relative to A (a joint: over its coordinate;
            a sub-assembly: over the subgroup its loops keep it in).
        label: for the directions' descriptions.
        own: the blocks its directions should remove first.
    """

    before: np.ndarray
    after: np.ndarray
    displacements: tuple[pin.SE3, ...]
    label: str
    own: tuple[int, ...]


def _link_pairs(space: _Space, link: _Link, Zb: np.ndarray, Za: np.ndarray) -> np.ndarray:
    """(12, r) unit-scale pairs (x, y): the error x before the link and -y after it add up to
    an unidentifiable one at every displacement ``F`` of the link, ``Ad(F^-1) x - y`` lying in
    ``Ad(F^-1) Zb + Za`` (Zb, Za: unit-scale bases of the unidentifiable errors before and
    after it)."""
    D = space.twist_scale
    rows = []
    for F in link.displacements:
        A = D[:, None] * F.inverse().action / D[None, :]
        span = _orth(np.hstack([A @ Zb, Za]))
        rows.append((np.eye(6) - span @ span.T) @ np.hstack([A, -np.eye(6)]))
    return _null(np.vstack(rows))


def _link_candidates(space: _Space, Q: np.ndarray, links: Sequence[_Link]) -> list[_Candidate]:
    """Errors before and after each link that its motion turns into unidentifiable ones (module
    doc: sweeps, and twists commuting with a sub-assembly's motion); those already in span(Q)
    are left out."""
    inv = np.diag(1 / space.twist_scale)
    out = []
    for link in links:
        Zb = _absorbed(space, Q, link.before, inv)
        Za = _absorbed(space, Q, link.after, inv)
        if not (Zb.shape[1] or Za.shape[1]):
            continue  # only the twists commuting with its motion: step 1, or the centralizer's
        pairs = _link_pairs(space, link, Zb, Za)
        V = link.before @ inv @ pairs[:6] - link.after @ inv @ pairs[6:]
        known = _absorbed(space, Q, V, np.eye(V.shape[1]))
        new = _null(known.T) if known.shape[1] else np.eye(V.shape[1])
        for d, a in enumerate(new.T):
            label = f"sweep across {link.label} ({d + 1})"
            out.append(_Candidate(link.label, STEP_CLUSTER, label, V @ a, link.own))
    return out


def _joint_links(space: _Space) -> list[_Link]:
    """Every joint over its coordinate (absolute values: any home), from its frame before its
    motion to its frame after it."""
    em = space.em
    model = em.clm.model
    out = []
    for j in range(1, model.njoints):
        i = space.block_of[Placement.JOINT, j]
        Fs = tuple(pin.exp6(t * _screw(em, j)) for t in _SWEEP_VALUES)
        out.append(_Link(space.matrix(i), space.body(j), Fs, model.names[j], (i,)))
    return out


# --------------------------------------------------------------------------- step 3: loops
#: Generic assembled poses at which a sub-assembly's motion is tested against a subgroup
#: (besides home's velocities): enough for the logarithms to span a subgroup of up to 4
#: dimensions with margin.
_LOOP_POSES = 6
#: A sub-assembly is swept when its loops leave it a translation group of at most this
#: dimension: its displacements ``Ad(exp(-t))`` are affine in each coordinate of ``t``, so the
#: sweep's membership conditions (minors of six columns) are polynomials of degree <= 6 in each
#: coordinate, zero everywhere when zero on a tensor grid of 7 values per coordinate.
_ASSEMBLY_SWEEP_DIM = 3
_ASSEMBLY_GRID = np.linspace(-1.0, 1.0, 7) + 0.0137


class _Motions:
    """The mechanism's motion, to find what its loops leave of a body's relative to another:
    velocities at home over the mobility (the closure Jacobian's null space) and displacements
    at generic assembled poses."""

    def __init__(self, space: _Space, poses: np.ndarray):
        clm = space.em.clm
        model = clm.model
        self.space = space
        self.mobility = (
            _null(closure_jacobian(clm, clm.q_home)) if clm.closures else np.eye(model.nv)
        )
        self.pose_data = []
        for q in poses:
            data = model.createData()
            pin.framesForwardKinematics(model, data, q)
            self.pose_data.append(data)

    def chain(self, start: int, joint: int) -> list[int]:
        """The joints after ``start`` down to ``joint`` (a descendant of ``start``)."""
        parents = self.space.em.clm.model.parents
        out = [joint]
        while parents[out[-1]] != start:
            out.append(parents[out[-1]])
        return out[::-1]

    def algebra(self, start: int, joint: int, jMf: pin.SE3) -> tuple[np.ndarray, pin.SE3, int]:
        """The motion of the frame ``jMf`` of ``joint`` relative to joint ``start``'s frame (after
        its motion): the (6, m) unit-scale basis of the smallest subalgebra holding it, its home
        displacement ``F0`` (the motion stays in the coset ``H F0``), and the dimension of the
        algebra the joints between generate."""
        space = self.space
        em, home = space.em, space.home
        model = em.clm.model
        D = space.twist_scale
        P = home.oMi[start]
        F0 = P.actInv(home.oMi[joint] * jMf)
        joints = self.chain(start, joint)
        screws = np.column_stack([P.actInv(home.oMi[j]).action @ _screw(em, j) for j in joints])
        moves = [screws @ self.mobility[[model.idx_vs[j] for j in joints]]]
        for data in self.pose_data:
            F = data.oMi[start].actInv(data.oMi[joint] * jMf)
            moves.append(pin.log6(F * F0.inverse()).vector[:, None])
        h = _generated(D[:, None] * np.hstack(moves))
        return h, F0, _generated(D[:, None] * screws).shape[1]


def _motion_name(h: np.ndarray) -> str:
    """How the loops keep a relative motion, for labels."""
    return "rigid" if not h.shape[1] else f"in a {_subgroup_name(h)} subgroup"


def _centralizer(h: np.ndarray) -> np.ndarray:
    """(6, z) unit-scale basis of the twists commuting with every column of h."""
    eye = np.eye(6)
    ad = [np.column_stack([_bracket(x, e) for e in eye.T]) for x in h.T]
    return _null(np.vstack(ad)) if ad else eye


def _subtree(space: _Space, j: int) -> set[int]:
    """Joint j and every joint it carries, directly or not."""
    out, todo = set(), [j]
    while todo:
        k = todo.pop()
        out.add(k)
        todo += space.home.children[k]
    return out


def _closes_on(space: _Space, joints: set[int], allowed: set[int]) -> bool:
    """Every closure touching the bodies of ``joints`` has its other frame on ``allowed``, and
    they carry no other frame with a block (no measured frame)."""
    em = space.em
    clm = em.clm
    parent = clm.model.frames
    closure_frames = set()
    for c in clm.closures:
        a, b = parent[c.frame_a_id].parentJoint, parent[c.frame_b_id].parentJoint
        closure_frames |= {c.frame_a_id, c.frame_b_id}
        if (a in joints and b not in allowed) or (b in joints and a not in allowed):
            return False
    return not any(
        b.placement is Placement.FRAME
        and parent[b.index].parentJoint in joints
        and b.index not in closure_frames
        for b in em.blocks
    )


def _assembly(
    space: _Space, way: list[int], start: int, end: int
) -> tuple[set[int], list[int]] | None:
    """The sub-assembly between joint ``start``'s body and joint ``end``'s (``way``: the joints
    between): the way and the side branches that close on it or on ``end``'s body only (a
    parallelogram's second rod). None when something on the way meets the rest otherwise.

    Returns:
        (its joints, its root joints: those ``start`` carries).
    """
    home = space.home
    inside, roots = set(way), [way[0]]
    for j in [start, *way]:
        for k in home.children[j]:
            if k in inside or k == end:
                continue
            branch = _subtree(space, k)
            if _closes_on(space, branch, set(way) | branch | {end}):
                inside |= branch
                if j == start:
                    roots.append(k)
            elif j != start:
                return None  # a branch of the way that leads elsewhere
    if not _closes_on(space, set(way), inside | {end}):
        return None
    return inside, roots


def _assembly_link(
    space: _Space, start: int, end: int, inside: set[int], roots: list[int], Fs, label
) -> _Link:
    """The link of a sub-assembly: moving its roots' placements by a twist of ``start``'s body,
    and moving what ``end`` carries out of it (not the frames closing it)."""
    em = space.em
    model = em.clm.model
    before = np.zeros((space.n_natural, 6))
    for r in roots:
        i = space.block_of[Placement.JOINT, r]
        before += space.matrix(i) @ model.jointPlacements[r].inverse().action
    internal = {
        f
        for c in em.clm.closures
        for f, other in ((c.frame_a_id, c.frame_b_id), (c.frame_b_id, c.frame_a_id))
        if model.frames[other].parentJoint in inside
    }
    after = space.body(end, exclude=internal)
    own = tuple(space.block_of[Placement.JOINT, j] for j in (*roots, end))
    return _Link(before, after, tuple(Fs), label, own)


def _assembly_candidates(space: _Space, motions: _Motions) -> tuple[list[_Candidate], list[_Link]]:
    """Closure-implied subgroups of sub-assemblies: a sub-assembly whose end body moves relative
    to its start body in a subgroup ``H`` smaller than what the joints between generate (the
    loops couple them: two parallel revolutes turning by opposite angles, a parallelogram,
    translate) passes every twist commuting with ``H`` from before it to after it, as one joint
    passes those commuting with its own twist.

    Returns:
        The directions, and the translational sub-assemblies as links (swept over ``H``).
    """
    em = space.em
    model = em.clm.model
    D = space.twist_scale
    cands, links = [], []
    for end in range(1, model.njoints):
        way: list[int] = []
        start = model.parents[end]
        while start != 0 and len(way) < _MAX_CLUSTER - 1:
            way.insert(0, start)
            start = model.parents[start]  # down to the base (0): a whole limb
            found = _assembly(space, way, start, end)
            if found is None:
                continue
            inside, roots = found
            h, F0, generated = motions.algebra(start, end, pin.SE3.Identity())
            if h.shape[1] >= generated:
                continue  # the loops imply nothing here
            label = f"{'base' if start == 0 else model.names[start]}..{model.names[end]}"
            what = f"moves through {label} (its loops keep it {_motion_name(h)})"
            grid: Iterable[tuple[float, ...]] = ()
            if (
                np.linalg.matrix_rank(h[3:], _ALGEBRA_TOL) == 0
                and h.shape[1] <= _ASSEMBLY_SWEEP_DIM
            ):
                # a translation group: displacements on a grid (translations up to ~the size)
                grid = itertools.product(_ASSEMBLY_GRID, repeat=h.shape[1])
            Fs = [pin.exp6((h / D[:, None]) @ np.array(c)) * F0 for c in grid]
            link = _assembly_link(space, start, end, inside, roots, Fs, label)
            for d, x in enumerate(_centralizer(h).T):
                x = x / D
                v = link.before @ x - link.after @ (F0.inverse().action @ x)
                cands.append(_Candidate(label, STEP_CLUSTER, f"{what} ({d + 1})", v, link.own))
            if Fs:
                links.append(link)
    return cands, links


def _boundary(space: _Space, subtree: set[int]) -> list[int]:
    """The frames through which a subtree of joints meets the rest: its closure frames whose
    partner is outside it, and the measured frame when it is in it (frame ids)."""
    em = space.em
    clm = em.clm
    parent = {f: clm.model.frames[f].parentJoint for f in range(clm.model.nframes)}
    out = []
    for c in clm.closures:
        a_in, b_in = parent[c.frame_a_id] in subtree, parent[c.frame_b_id] in subtree
        if a_in != b_in:
            out.append(c.frame_a_id if a_in else c.frame_b_id)
    if parent[clm.measured_frame_id] in subtree:
        out.append(clm.measured_frame_id)
    return out


def _subtree_candidates(space: _Space, motions: _Motions) -> list[_Candidate]:
    """Closure-implied subgroups of subtrees: moving everything a joint carries (its subtree) by
    a twist that commutes with the motion the loops leave each frame where the subtree meets the
    rest (a translational platform: every translation) equals moving those frames by constant
    twists: with them, an unidentifiable direction (a Delta's or a 3-RUU's limb moved whole)."""
    em = space.em
    model = em.clm.model
    D = space.twist_scale
    out = []
    for j1 in range(1, model.njoints):
        frames = _boundary(space, _subtree(space, j1))
        if not frames:
            continue
        start = model.parents[j1]
        moves = [
            motions.algebra(start, model.frames[f].parentJoint, model.frames[f].placement)[:2]
            for f in frames
        ]
        z = _centralizer(np.hstack([h for h, _ in moves]))
        i = space.block_of[Placement.JOINT, j1]
        label = f"the limb from {model.names[j1]} moved by a twist its loops let through"
        for d, x in enumerate(z.T):
            x = x / D  # a twist of the start body: j1's placement moved on its left
            v = space.matrix(i) @ model.jointPlacements[j1].inverse().action @ x
            for f, (_, F0) in zip(frames, moves, strict=True):
                v = v - space.frame_motion(f) @ (F0.inverse().action @ x)
            out.append(_Candidate(model.names[j1], STEP_CLUSTER, f"{label} ({d + 1})", v, (i,)))
    return out


#: Rounds of absorbed clusters and sweeps: each round can only add directions, and a mechanism
#: needs a few (an absorbed U needs its S, a sweep needs both); the bound only guards the loop.
_MAX_ROUNDS = 8


def _unit_span(space: _Space, cands: list[_Candidate]) -> np.ndarray:
    """Orthonormal basis (unit scale) of the span of candidates' natural vectors."""
    if not cands:
        return np.zeros((space.n_natural, 0))
    V = np.column_stack([c.natural for c in cands]) * space.row_scale[:, None]
    return _orth(V / np.linalg.norm(V, axis=0).clip(1e-300), _SPAN_TOL)


def _all_candidates(space: _Space) -> list[_Candidate]:
    """Step 3 on top of steps 1 and 2: the subgroup clusters' directions and, when generic poses
    can be found, those of the subgroups the loops leave sub-assemblies and subtrees; then
    absorbed clusters and sweeps until a round adds nothing independent."""
    cands = _joint_candidates(space)
    links = _joint_links(space)
    poses = _generic_poses(space.em)
    if len(poses):  # without them no subgroup motion is decided (home's velocities are not enough)
        motions = _Motions(space, poses)
        loop_cands, loop_links = _assembly_candidates(space, motions)
        cands += loop_cands + _subtree_candidates(space, motions)
        links += loop_links
    pending = []
    for cl in _clusters(space):
        found = _cluster_candidates(space, cl, None)
        cands += found
        if not found:
            pending.append(cl)
    Q = _unit_span(space, cands)
    for _ in range(_MAX_ROUNDS):
        new: list[_Candidate] = []
        for cl in list(pending):
            found = _cluster_candidates(space, cl, Q)
            if found:
                pending.remove(cl)
                new += found
        new += _link_candidates(space, Q, links)
        grown = _unit_span(space, cands + new)
        if grown.shape[1] == Q.shape[1]:
            break
        cands, Q = cands + new, grown
    return cands


#: Draws of actuator positions tried for the generic poses (a draw out of reach is skipped).
_POSE_DRAWS = 4 * _LOOP_POSES


def _generic_poses(em: ErrorModel) -> np.ndarray:
    """(m, nq) generic assembled configurations, m <= :data:`_LOOP_POSES` (empty when none can
    be found): actuators drawn uniformly in half of their range around home (seeded), closed by
    the forward kinematics from home on home's assembly mode."""
    clm = em.clm
    rng = np.random.default_rng(0)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    half = 0.25 * (lim[:, 1] - lim[:, 0])
    out: list[np.ndarray] = []
    for _ in range(_POSE_DRAWS):
        a = np.clip(home + rng.uniform(-half, half), lim[:, 0], lim[:, 1])
        try:
            out.append(solve_forward_kinematics(clm, a).q)
        except PrruError:  # out of reach, or another assembly mode: the others decide
            continue
        if len(out) == _LOOP_POSES:
            break
    return np.array(out).reshape(-1, clm.nq)


def _admissible(space: _Space, cands: list[_Candidate]) -> list[tuple[_Candidate, np.ndarray]]:
    """The candidates as parameter vectors: those with nothing on inadmissible components as they
    are, then admissible combinations of the others (a redundant closure system)."""
    if not space.dropped.size:
        return [(c, space.parameters(c.natural)) for c in cands]
    V = np.column_stack([c.natural for c in cands]) * space.row_scale[:, None]
    V = V / np.linalg.norm(V, axis=0).clip(1e-300)
    off = np.abs(space.outside(V)).max(axis=0)
    ok = off <= _ALGEBRA_TOL
    out = [(c, space.parameters(c.natural)) for c, k in zip(cands, ok, strict=True) if k]
    bad = np.flatnonzero(~ok)
    if not bad.size:
        return out
    # the admissible part of their span: combinations with nothing on inadmissible components
    # (taken in an orthonormal basis of the span: dependent candidates add nothing)
    B = _orth(V[:, bad], _SPAN_TOL)
    for c in _null(space.outside(B), _SPAN_TOL).T:
        natural = (B @ c) / space.row_scale
        a = np.linalg.lstsq(V[:, bad], B @ c, rcond=None)[0]
        weights = np.abs(a) / np.abs(a).max()
        order = [i for i in np.argsort(-weights) if weights[i] > 0.05]
        label = "admissible combination: " + "; ".join(cands[bad[i]].component for i in order[:3])
        step = max(cands[bad[i]].step for i in order)
        cand = _Candidate(cands[bad[order[0]]].joint, step, label, natural)
        out.append((cand, space.parameters(natural)))
    return out


def _eliminate(
    em: ErrorModel, space: _Space, directions: list[tuple[_Candidate, np.ndarray]]
) -> list[tuple[_Candidate, np.ndarray, int]]:
    """Gaussian elimination in order: each direction is cleared of the earlier ones' pivots, then
    pivoted on its largest entry among the still-kept parameters (in its preferred blocks when it
    has some there: a joint's own block for step 1). Dependent directions are dropped.

    Returns:
        (candidate, parameter vector, pivot index) of the independent directions.
    """
    kept = np.ones(em.n, dtype=bool)
    out = []
    scale = space.row_scale[space.kept]
    # the independent directions so far: orthonormal (unit scale) and reduced (SI) rows, with
    # their pivots; preallocated (the elimination runs at every calibration)
    basis = np.zeros((em.n, len(directions)))
    reduced = np.zeros((len(directions), em.n))
    pivots: list[int] = []
    for cand, v in directions:
        k = len(pivots)
        # independence decided orthogonally in unit scale (Gaussian elimination alone lets
        # rounding through as a direction), the pivot then by elimination in SI
        w = scale * v / max(np.linalg.norm(scale * v), 1e-300)
        for _ in range(2):  # twice: Gram-Schmidt keeps its accuracy
            w = w - basis[:, :k] @ (basis[:, :k].T @ w)
        if np.linalg.norm(w) <= _SPAN_TOL:
            continue
        basis[:, k] = w / np.linalg.norm(w)
        # clear the earlier pivots: each reduced row is zero at the pivots before its own, so
        # the coefficients solve a lower-triangular system (sequential elimination, at once)
        r = v.copy()
        if k:
            M = reduced[:k, pivots].T  # M[j, i] = row i at pivot j: zero above the diagonal
            coef = scipy.linalg.solve_triangular(M, r[pivots], lower=True)
            r -= coef @ reduced[:k]
        r = np.where(kept, r, 0.0)
        size = max(np.abs(v).max(), 1e-300)
        prefer = np.zeros(em.n, dtype=bool)
        for i in cand.prefer:
            prefer[em.blocks[i].slice] = True
        local = np.where(prefer, np.abs(r), 0.0)
        idx = (
            int(np.argmax(local))
            if local.max() > _DEPENDENT_TOL * size
            else int(np.argmax(np.abs(r)))
        )
        reduced[k] = r
        pivots.append(idx)
        kept[idx] = False
        out.append((cand, v, idx))
    return out


def _reason(cand: _Candidate) -> str:
    if cand.step == STEP_COMMUTING:
        return f"{cand.component}: commutes with the joint twist"
    if cand.step == STEP_OFFSET:
        return f"absorbs the zero offset of passive joint {cand.joint}"
    return cand.component


#: Every step of the derivation (the default of :func:`minimal_parameters`). Steps 1 and 2 hold
#: for any geometry; step 3 holds for the model's own (axes that meet, a platform that only
#: translates, a point on an axis), to first order: a true robot off that geometry sees its
#: directions, weakly.
ALL_STEPS = (STEP_COMMUTING, STEP_OFFSET, STEP_CLUSTER)


class _Derivation:
    """What the derivation finds for one error model, computed on demand and kept.

    Attributes:
        space: the model's twist-to-parameter maps.
    """

    def __init__(self, em: ErrorModel):
        self.em = em
        self.space = _Space(em, _home(em))
        self._candidates: dict[bool, list[_Candidate]] = {}
        self._found: dict[tuple[int, ...], list[tuple[_Candidate, np.ndarray, int]]] = {}

    def candidates(self, clusters: bool) -> list[_Candidate]:
        """Every direction of steps 1 and 2 (and 3 when ``clusters``), dependent ones too, step by
        step (stable: every joint's step 1 picks its own components first)."""
        if clusters not in self._candidates:
            found = _all_candidates(self.space) if clusters else _joint_candidates(self.space)
            self._candidates[clusters] = sorted(found, key=lambda c: c.step)
        return self._candidates[clusters]

    def found(self, steps: tuple[int, ...]) -> list[tuple[_Candidate, np.ndarray, int]]:
        """The independent directions of some steps: (candidate, parameter vector, pivot)."""
        if steps not in self._found:
            cands = [c for c in self.candidates(STEP_CLUSTER in steps) if c.step in steps]
            self._found[steps] = _eliminate(self.em, self.space, _admissible(self.space, cands))
        return self._found[steps]


#: The derivation of each error model (immutable), computed once: calibration and reports ask
#: for the minimal set many times.
_DERIVATIONS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _derivation(em: ErrorModel) -> _Derivation:
    if em not in _DERIVATIONS:
        _DERIVATIONS[em] = _Derivation(em)
    return _DERIVATIONS[em]


def _steps(steps: Collection[int]) -> tuple[int, ...]:
    """Validated, sorted steps of the derivation."""
    out = tuple(sorted(set(steps)))
    if not out or not set(out) <= set(ALL_STEPS):
        raise InvalidValueError("steps", list(steps), f"a non-empty subset of {list(ALL_STEPS)}")
    return out


def analytic_null_directions(
    em: ErrorModel, steps: Collection[int] = ALL_STEPS
) -> tuple[NullDirection, ...]:
    """The independent unidentifiable directions of the derivation's steps (see module doc), in
    the order the derivation finds them."""
    found = _derivation(em).found(_steps(steps))
    return tuple(NullDirection(c.joint, c.step, c.component, v) for c, v, _ in found)


def minimal_parameters(em: ErrorModel, steps: Collection[int] = ALL_STEPS) -> MinimalParameters:
    """Build the minimal parameter set from the derivation.

    Step 1 removes, per joint, the local components most aligned with its commuting directions
    (exactly the axis components when the axis is a coordinate axis of the joint frame). Steps 2
    and 3 reduce each further direction modulo the earlier ones and remove the kept component
    that carries most of it (Gaussian elimination with partial pivoting).

    Args:
        em: the error model.
        steps: the steps to apply (:data:`ALL_STEPS`: the parameters the model's geometry lets
            the data identify, its numerical rank; ``(1, 2)``: those of any geometry,
            ``4r + 2p + 6`` for a non-overconstrained parallel robot, which a calibration whose
            nominal geometry may be special, a reflector put on an axis, can keep with a prior).

    Returns:
        The kept parameters and, for each removed one, why.

    Raises:
        InvalidValueError: ``steps`` not a non-empty subset of :data:`ALL_STEPS`.
    """
    found = _derivation(em).found(_steps(steps))
    names = em.names
    removed = tuple(
        RemovedParameter(names[idx], c.joint, c.step, _reason(c)) for c, _, idx in found
    )
    gone = {idx for _, _, idx in found}
    kept = [i for i in range(em.n) if i not in gone]
    return MinimalParameters(
        indices=np.array(kept, dtype=int),
        names=tuple(names[i] for i in kept),
        units=tuple(em.units[i] for i in kept),
        removed=removed,
        null_space=np.column_stack([v for _, v, _ in found]) if found else np.zeros((em.n, 0)),
        null_directions=tuple(NullDirection(c.joint, c.step, c.component, v) for c, v, _ in found),
    )


def _pivot_out(
    vectors: list[np.ndarray], null_space: np.ndarray, removed_rows: list[int], kept: list[int]
) -> list[int | None]:
    """Gaussian elimination of further null directions against a parameter selection.

    Each vector is first represented modulo ``span(null_space)`` with zeros on ``removed_rows``
    (the pivots of ``null_space``), then cleared of the earlier vectors' pivots, then pivoted on
    its largest entry among the still-kept coordinates.

    Returns:
        The pivot index of each vector, or None when it depends on the directions before it.
    """
    removed_rows = list(removed_rows)
    kept_mask = np.zeros(null_space.shape[0], dtype=bool)
    kept_mask[kept] = True
    basis = null_space[removed_rows]
    reduced: list[tuple[int, np.ndarray]] = []
    out: list[int | None] = []
    for v in vectors:
        r = v - null_space @ np.linalg.lstsq(basis, v[removed_rows], rcond=None)[0]
        for idx_prev, prev in reduced:
            r -= prev * (r[idx_prev] / prev[idx_prev])
        r = np.where(kept_mask, r, 0.0)
        idx = int(np.argmax(np.abs(r)))
        if abs(r[idx]) <= _DEPENDENT_TOL * max(np.abs(v).max(), 1e-300):
            out.append(None)
            continue
        reduced.append((idx, r))
        kept_mask[idx] = False
        out.append(idx)
    return out


def remove_directions(
    minimal: MinimalParameters, directions: tuple[NullDirection, ...], reason: str
) -> tuple[np.ndarray, tuple[RemovedParameter, ...]]:
    """Pivot further unidentifiable directions out of a minimal set.

    Used for the base frame when a device frame is identified with the parameters
    (:func:`base_frame_directions`).

    Args:
        minimal: the minimal set.
        directions: the extra directions (full parameter vectors).
        reason: why they are unidentifiable, for the report (``{label}`` is replaced by each
            direction's component).

    Returns:
        (kept indices into the full vector, the parameters removed with why).

    Raises:
        IdentifiabilityError: a direction is already unidentifiable (nothing left to remove).
    """
    n = minimal.null_space.shape[0]
    removed_rows = sorted(set(range(n)) - set(minimal.indices.tolist()))
    kept = list(minimal.indices)
    pivots = _pivot_out([d.vector for d in directions], minimal.null_space, removed_rows, kept)
    removed = []
    names = dict(zip(minimal.indices.tolist(), minimal.names, strict=True))
    for d, idx in zip(directions, pivots, strict=True):
        if idx is None:
            raise IdentifiabilityError(len(kept), minimal.n, [d.component])
        kept.remove(idx)
        removed.append(
            RemovedParameter(names[idx], d.joint, d.step, reason.format(label=d.component))
        )
    return np.array(sorted(kept)), tuple(removed)


def base_frame_directions(
    em: ErrorModel, steps: Collection[int] = ALL_STEPS
) -> tuple[NullDirection, ...]:
    """The parameter directions of a base-frame change, to be taken up by a device frame.

    A left factor ``exp(c)`` (``c`` a twist in ``base``) of every root placement moves the whole
    robot rigidly; when the measurements come from a device whose frame is identified too, these
    directions duplicate the device's parameters. Each vector is the compensation of ``c`` in the
    placements carried by the root (step :data:`STEP_DEVICE`). On a redundant closure system the
    admissible combinations of them with unidentifiable directions (a planar mechanism: the
    in-plane changes, and the shift along the normal as the measured frame's); a tilt out of the
    plane has none and stays the device's own. ``steps``: those of the minimal set they are taken
    from (:func:`minimal_parameters`).
    """
    derivation = _derivation(em)
    steps = _steps(steps)
    space = derivation.space
    body = space.body(0)
    base = [
        _Candidate("base", STEP_DEVICE, f"base-frame {label}", -body[:, k])
        for k, label in enumerate(TWIST_LABELS)
    ]
    if not space.dropped.size:
        return tuple(
            NullDirection(c.joint, c.step, c.component, v) for c, v in _admissible(space, base)
        )
    # the admissible span of base changes and unidentifiable directions, beyond the latter's
    scale = space.row_scale[space.kept]
    found = derivation.found(steps)
    known = _orth(np.column_stack([scale * v for _, v, _ in found] or [np.zeros(em.n)]))
    cands = [c for c in derivation.candidates(STEP_CLUSTER in steps) if c.step in steps]
    out = []
    for c, v in _admissible(space, cands + base):
        w = scale * v / max(np.linalg.norm(scale * v), 1e-300)
        w = w - known @ (known.T @ w)
        if c.step == STEP_DEVICE and np.linalg.norm(w) > _SPAN_TOL:
            known = np.column_stack([known, w / np.linalg.norm(w)])
            out.append(NullDirection(c.joint, c.step, c.component, v))
    return tuple(out)


# --------------------------------------------------------------------------- the per-joint table
@dataclass(frozen=True)
class RemovedComponent:
    """One component of a block left out of the minimal set.

    Attributes:
        label: the component (``"vx"`` .. ``"wz"``, ``"x"`` .. for a reflector point).
        step: the derivation step that removed it (:data:`STEP_DESCRIPTIONS`).
        by: the joint (step 1, 2), the cluster's joints (step 3) or ``base`` (step 4).
        reason: the readable direction it was pivoted on.
    """

    label: str
    step: int
    by: str
    reason: str


@dataclass(frozen=True)
class BlockRow:
    """One parameter block of the per-joint table.

    Attributes:
        block: the joint or frame name.
        kind: ``"revolute"``, ``"prismatic"`` or ``"frame"``.
        kept: labels of the components kept in the minimal set (the calibration's unknowns).
        removed: the others, each with the step that removed it.
    """

    block: str
    kind: str
    kept: tuple[str, ...]
    removed: tuple[RemovedComponent, ...]

    def removed_by(self, step: int) -> tuple[RemovedComponent, ...]:
        """The components a given step removed."""
        return tuple(r for r in self.removed if r.step == step)

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        return {
            "block": self.block,
            "kind": self.kind,
            "kept": list(self.kept),
            "removed": [
                {"component": r.label, "step": r.step, "by": r.by, "reason": r.reason}
                for r in self.removed
            ],
        }


@dataclass(frozen=True)
class IdentifiabilityTable:
    """Which step of the derivation removed which component of every block, and what remains.

    Attributes:
        rows: one per parameter block, in parameter order.
    """

    rows: tuple[BlockRow, ...]

    #: Column headers of :meth:`columns`.
    HEADER = (
        "block",
        "kind",
        "kept",
        "step 1 (commutes with the joint's twist)",
        "step 2 (zero offset of passive joint)",
        "step 3 (passive joint clusters, loops)",
        "step 4 (base frame, to the device)",
    )

    def columns(self) -> list[tuple[str, ...]]:
        """Text cells per row, as :attr:`HEADER`: kept labels, then each step's removed labels
        (steps 2 to 4 with the joint or cluster that removed them), ``-`` when none."""
        out = []
        for row in self.rows:
            steps = []
            for step in (STEP_COMMUTING, STEP_OFFSET, STEP_CLUSTER, STEP_DEVICE):
                rs = row.removed_by(step)
                cells = [r.label if step == STEP_COMMUTING else f"{r.label} ({r.by})" for r in rs]
                steps.append(", ".join(cells) or "-")
            out.append((row.block, row.kind, ", ".join(row.kept) or "-", *steps))
        return out

    def counts(self) -> dict[int, int]:
        """Number of parameters each step removed."""
        out = dict.fromkeys(STEP_DESCRIPTIONS, 0)
        for row in self.rows:
            for r in row.removed:
                out[r.step] += 1
        return out

    def to_dict(self) -> list[dict]:
        """Plain data (JSON-ready): one dict per row."""
        return [row.to_dict() for row in self.rows]

    def to_json(self) -> str:
        """JSON text of :meth:`to_dict`."""
        return to_json(self.to_dict())


def identifiability_table(
    em: ErrorModel,
    minimal: MinimalParameters | None = None,
    device: Sequence[RemovedParameter] = (),
) -> IdentifiabilityTable:
    """The per-joint table of the derivation.

    Args:
        em: the error model.
        minimal: its minimal set (built when None).
        device: parameters further removed for a device frame (``removed_base`` of the
            calibration parameters, step :data:`STEP_DEVICE`).

    Returns:
        One row per parameter block: kept components, and the removed ones with their step.
    """
    minimal = minimal_parameters(em) if minimal is None else minimal
    removed: dict[str, RemovedParameter] = {r.name: r for r in (*minimal.removed, *device)}
    rows = []
    for b in em.blocks:
        kind = em.clm.joint_kind(b.name) if b.placement is Placement.JOINT else "frame"
        kept, gone = [], []
        for label in b.labels:
            r = removed.get(f"{b.name}.{label}")
            if r is None:
                kept.append(label)
            else:
                gone.append(RemovedComponent(label, r.step, r.joint, r.reason))
        rows.append(BlockRow(b.name, kind, tuple(kept), tuple(gone)))
    return IdentifiabilityTable(tuple(rows))


@dataclass(frozen=True)
class RankStudy:
    """Numerical check of the derivation over a set of configurations.

    Attributes:
        n_full: number of full parameters; n_analytic: identifiable count from the derivation;
        formula: ``4r + 2p + 6`` (pose) or ``4r + 2p + 3`` (position);
        numeric_rank: numerical rank of the stacked full Jacobian (threshold RANK_RTOL);
        singular_values: (n_full,) of the stacked full Jacobian (SI units, unscaled);
        gap_decades: log10(sigma_rank / sigma_rank+1), the drop at the numerical rank;
        null_space_angle: largest principal angle [rad] between the analytic and numerical null
            spaces (inf when their dimensions differ);
        minimal_rank: rank of the stacked minimal Jacobian (full when equal to n_min);
        minimal_condition: its condition number after scaling each column to unit norm.
        revolute, prismatic: joint counts of the formula.
        lost_directions: when the poses (or a special architecture) see fewer than the minimal
            set, the unseen combinations of minimal parameters, dominant terms first.
    """

    n_full: int
    n_analytic: int
    formula: int
    numeric_rank: int
    singular_values: np.ndarray
    gap_decades: float
    null_space_angle: float
    minimal_rank: int
    minimal_condition: float
    revolute: int
    prismatic: int
    lost_directions: tuple[str, ...] = ()

    @property
    def agree(self) -> bool:
        """The numerical rank equals the analytic count (the derivation explains the data)."""
        return self.numeric_rank == self.n_analytic


class Cause(enum.Enum):
    """Why the numerical rank and the analytic count differ."""

    POSES = "poses"  #: a richer pose set identifies the whole analytic set
    ARCHITECTURE = "architecture"  #: it does not: the derivation over-counts the mechanism
    #: the analytic count is the lower one: the error model or the derivation lost directions
    #: the data identify (a defect, never the poses: fewer poses only lower the numeric rank)
    UNDER_COUNT = "under-count"


@dataclass(frozen=True)
class Disagreement:
    """The analytic count and the numerical rank differ, and why.

    Attributes:
        cause: the poses, or the architecture (checked with a richer pose set), or an analytic
            count below the numeric rank (:attr:`Cause.UNDER_COUNT`).
        analytic, numeric: the two counts over the given poses.
        richer_rank: the numerical rank over the richer pose set.
        richer_poses: its size.
        lost_directions: the minimal-parameter combinations the richer set does not see either
            (architecture) or the given poses miss (poses), dominant terms first; for an
            under-count, the full-parameter combinations the data identify that the analytic
            set calls unidentifiable.
    """

    cause: Cause
    analytic: int
    numeric: int
    richer_rank: int
    richer_poses: int
    lost_directions: tuple[str, ...]

    def message(self) -> str:
        """One line for people."""
        if self.cause is Cause.UNDER_COUNT:
            return (
                f"the analytic count is the lower one: analytic {self.analytic}, numeric "
                f"{self.numeric} ({self.richer_rank} over {self.richer_poses} poses over the "
                "whole range); the data identify directions the derivation or the error model "
                "calls unidentifiable (a defect of the derivation, not of the mechanism): "
                + ("; ".join(self.lost_directions) or "see the rank study")
            )
        if self.cause is Cause.POSES:
            return (
                f"the poses identify {self.numeric} of the {self.analytic} analytic directions; "
                f"{self.richer_poses} poses over the whole range identify all {self.analytic}: "
                "the poses are the limit, not the mechanism"
            )
        return (
            f"the derivation over-counts this mechanism: analytic {self.analytic}, numeric "
            f"{self.numeric}, and still {self.richer_rank} over {self.richer_poses} poses over "
            "the whole range; the analytic set is wrong here (its steps do not see every "
            "symmetry of this mechanism: the lost directions below are the ones it misses); a "
            "calibration with the default prior holds the directions the data do not see near it"
        )


def explain_disagreement(
    em: ErrorModel,
    study: RankStudy,
    richer_configurations: np.ndarray,
    minimal: MinimalParameters | None = None,
) -> Disagreement | None:
    """Why a rank study disagrees with the derivation (None when it agrees).

    The poses are blamed only when a richer pose set (``richer_configurations``, e.g. several
    times as many poses over the whole actuator range) restores the analytic count.
    """
    if study.agree:
        return None
    minimal = minimal_parameters(em) if minimal is None else minimal
    richer = rank_study(em, richer_configurations, minimal)
    if study.numeric_rank > study.n_analytic:
        return Disagreement(
            cause=Cause.UNDER_COUNT,
            analytic=study.n_analytic,
            numeric=study.numeric_rank,
            richer_rank=richer.numeric_rank,
            richer_poses=len(richer_configurations),
            lost_directions=missing_directions(em, richer_configurations, minimal),
        )
    poses = richer.numeric_rank == study.n_analytic
    return Disagreement(
        cause=Cause.POSES if poses else Cause.ARCHITECTURE,
        analytic=study.n_analytic,
        numeric=study.numeric_rank,
        richer_rank=richer.numeric_rank,
        richer_poses=len(richer_configurations),
        lost_directions=study.lost_directions if poses else richer.lost_directions,
    )


def missing_directions(
    em: ErrorModel, configurations: np.ndarray, minimal: MinimalParameters | None = None
) -> tuple[str, ...]:
    """The combinations of full parameters the stacked Jacobian identifies although they lie in
    the analytic null space (an analytic count below the numeric rank), dominant terms first.

    Args:
        em: the error model.
        configurations: (m, nq) assembled configurations.
        minimal: the minimal set (built when None).

    Returns:
        One description per missing direction (:func:`describe_direction`), the best seen first.
    """
    minimal = minimal_parameters(em) if minimal is None else minimal
    N = _orth(minimal.null_space, RANK_RTOL) if minimal.null_space.size else np.zeros((em.n, 0))
    if not N.shape[1]:
        return ()
    J = stacked_jacobian(em, configurations)
    full = np.linalg.svd(J, compute_uv=False)
    _, sv, Vt = np.linalg.svd(J @ N, full_matrices=False)
    seen = sv > RANK_RTOL * full[0]
    return tuple(describe_direction(N @ v, em.names) for v in Vt[seen])


def _rank(sv: np.ndarray) -> int:
    return int(np.sum(sv > RANK_RTOL * sv[0])) if sv.size and sv[0] > 0 else 0


def _svd(jacobian: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(n,) singular values (zero-padded) and the (n, n) right singular vectors of a matrix.

    The thin SVD when rows >= n (memory O(rows n), never O(rows^2)); the full one otherwise, to
    get the whole null space.
    """
    _, sv, Vt = np.linalg.svd(jacobian, full_matrices=jacobian.shape[0] < n)
    sv_full = np.zeros(n)
    sv_full[: len(sv)] = sv
    return sv_full, Vt


def formula_count(em: ErrorModel) -> tuple[int, int, int]:
    """(4r + 2p + k, r, p) over all joints, k the measured frame's block size (6 pose, 3 point)."""
    kinds = [em.clm.joint_kind(b.name) for b in em.blocks if b.placement is Placement.JOINT]
    r, p = kinds.count("revolute"), kinds.count("prismatic")
    return 4 * r + 2 * p + em.measured_block.size, r, p


def rank_study(
    em: ErrorModel, configurations: np.ndarray, minimal: MinimalParameters | None = None
) -> RankStudy:
    """Compare the analytic identifiable set with the numerical rank over configurations.

    Args:
        em: the error model (nominal).
        configurations: (m, nq) assembled configurations.
        minimal: the minimal set (built when None).

    Returns:
        The study; see :class:`RankStudy`.
    """
    minimal = minimal_parameters(em) if minimal is None else minimal
    J = stacked_jacobian(em, configurations)
    sv_full, Vt = _svd(J, em.n)
    rank = _rank(sv_full)
    gap = float(np.log10(sv_full[rank - 1] / max(sv_full[rank], 1e-300))) if rank < em.n else np.inf
    null_num = Vt[rank:].T
    N = minimal.null_space
    n_analytic = em.n - np.linalg.matrix_rank(N)
    if null_num.shape[1] == em.n - n_analytic:
        angle = float(np.max(scipy.linalg.subspace_angles(null_num, N))) if null_num.size else 0.0
    else:
        angle = np.inf
    svm_full, Vtm = _svd(unit_columns(J[:, minimal.indices]), minimal.n)
    minimal_rank = _rank(svm_full)
    lost = tuple(describe_direction(v, minimal.names) for v in Vtm[minimal_rank:])
    formula, r, p = formula_count(em)
    return RankStudy(
        n_full=em.n,
        n_analytic=int(n_analytic),
        formula=formula,
        numeric_rank=rank,
        singular_values=sv_full,
        gap_decades=gap,
        null_space_angle=angle,
        minimal_rank=minimal_rank,
        # a rank-deficient minimal model has no finite condition number (rounding is no scale)
        minimal_condition=float(svm_full[0] / svm_full[-1])
        if minimal_rank == minimal.n
        else np.inf,
        lost_directions=lost,
        revolute=r,
        prismatic=p,
    )


def check_identifiable(jacobian: np.ndarray, names: tuple[str, ...]) -> None:
    """Raise when a stacked (minimal) Jacobian is rank deficient, naming the unseen directions.

    Args:
        jacobian: (rows, n) stacked Jacobian of the parameters to identify.
        names: (n,) their names.

    Raises:
        IdentifiabilityError: numerical rank below n; the message lists, for each null direction,
            its dominant parameters.
    """
    n = jacobian.shape[1]
    sv_full, Vt = _svd(unit_columns(jacobian), n)
    rank = _rank(sv_full)
    if rank == n:
        return
    raise IdentifiabilityError(rank, n, [describe_direction(v, names) for v in Vt[rank:]])


def identifiable_columns(
    jacobian: np.ndarray, names: tuple[str, ...], *, required: tuple[int, ...] = ()
) -> np.ndarray:
    """A largest set of columns the Jacobian identifies: column-pivoted QR of unit columns.

    The ``required`` columns come first; each other column is kept while its distance from the
    span of the kept ones, relative to its own norm, exceeds :data:`RANK_RTOL` (the pivoted QR's
    ``|R_kk|`` after projecting out the required columns). Rounding-level columns are never kept
    (:func:`unit_columns`).

    Args:
        jacobian: (rows, n) stacked Jacobian of the candidate parameters.
        names: (n,) their names, for the error message.
        required: indices of columns that must be identified (e.g. the device frame).

    Returns:
        Sorted indices of the kept columns (the required ones included).

    Raises:
        IdentifiabilityError: the required columns are not independent.
    """
    Js = unit_columns(jacobian)
    req = list(required)
    check_identifiable(jacobian[:, req], tuple(names[i] for i in req))
    Q = np.linalg.qr(Js[:, req])[0] if req else np.zeros((Js.shape[0], 0))
    others = [i for i in range(Js.shape[1]) if i not in set(req)]
    rest = Js[:, others] - Q @ (Q.T @ Js[:, others])
    if not others:
        return np.array(sorted(req), dtype=int)
    _, R, piv = scipy.linalg.qr(rest, mode="economic", pivoting=True)
    diag = np.zeros(len(others))
    diag[: min(R.shape)] = np.abs(np.diag(R))
    # pivoted-QR diagonals do not increase: keep the pivots before the first one at rounding level
    small = np.flatnonzero(diag <= RANK_RTOL)
    k = int(small[0]) if small.size else len(others)
    # |R_kk| bounds the smallest singular value only loosely: drop the last pivots until the
    # rank rule of every other figure (singular values, :func:`check_identifiable`) holds
    while k > 0:
        kept = sorted(req + [others[i] for i in piv[:k]])
        sv = np.linalg.svd(Js[:, kept], compute_uv=False)
        if _rank(sv) == len(kept):
            return np.array(kept, dtype=int)
        k -= 1
    return np.array(sorted(req), dtype=int)


def describe_direction(v: np.ndarray, names: tuple[str, ...]) -> str:
    """A unit direction in parameter space by its (up to 3) dominant terms."""
    top = np.argsort(-np.abs(v))[:3]
    return " ".join(f"{v[i]:+.2f} {names[i]}" for i in top if abs(v[i]) > 0.05)


__all__ = [
    "ALL_STEPS",
    "RANK_RTOL",
    "STEP_CLUSTER",
    "STEP_COMMUTING",
    "STEP_DESCRIPTIONS",
    "STEP_DEVICE",
    "STEP_OFFSET",
    "BlockRow",
    "Cause",
    "Disagreement",
    "IdentifiabilityTable",
    "MinimalParameters",
    "NullDirection",
    "RankStudy",
    "RemovedComponent",
    "RemovedParameter",
    "analytic_null_directions",
    "base_frame_directions",
    "check_identifiable",
    "describe_direction",
    "explain_disagreement",
    "formula_count",
    "identifiability_table",
    "identifiable_columns",
    "minimal_parameters",
    "missing_directions",
    "rank_study",
    "remove_directions",
    "unit_columns",
]
