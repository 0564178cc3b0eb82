"""Identifiable parameters of the error model: the POE derivation and its numerical check.

Step 1, within a joint: a component ``c`` of ``d_j`` that commutes with the joint's own twist
``S_j`` (``[S_j, c] = 0``) satisfies ``exp(c) exp(S_j q) = exp(S_j q) exp(c)``, so it can be moved
past the joint into every placement that the joint carries (child joints, frames): revolute joints
lose the rotation about and the translation along their axis (2), prismatic joints all translations
and the rotation about the axis (4).

Step 2, across the loops: a passive joint's coordinate is not measured but solved from the closure,
so its zero offset ``d_j = S_j delta`` is absorbed at every pose (one direction per passive joint).

Both steps are exact symmetries of the measurement map, so the span of their directions (computed
here from the model, at no configuration) lies in the null space of the identification Jacobian
at every pose. A serial chain ends with ``4R + 2P + 6``; a non-overconstrained, fully actuated
parallel robot with ``6(limbs - 1)`` passive joints gives ``4r + 2p + 6`` over all its joints
(60 for the 3-PRRU). Position measurement of one point: the measured frame contributes 3, not 6.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .conventions import TWIST_LABELS
from .error_model import ErrorModel, ParameterBlock, Placement, stacked_jacobian
from .exceptions import IdentifiabilityError

#: A direction whose reduced pivot is below this fraction of its size depends on earlier ones.
_DEPENDENT_TOL = 1e-9
#: A singular value below this fraction of the largest counts as zero in rank decisions. The
#: analytic Jacobian's null singular values sit near 1e-15 relative; identifiable ones above 1e-6.
RANK_RTOL = 1e-9


@dataclass(frozen=True)
class NullDirection:
    """One analytic unidentifiable direction.

    Attributes:
        joint: the joint it comes from.
        step: 1 (commutes with the joint's twist) or 2 (zero offset of a passive joint).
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
        null_space: (n, n - n_min) analytic unidentifiable directions (columns).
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


def _commuting_basis(kind: str, axis: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """Twists (linear, angular) that commute with a joint twist of this kind and axis."""
    z = np.zeros(3)
    out = [("translation along axis", np.r_[axis, z]), ("rotation about axis", np.r_[z, axis])]
    if kind == "prismatic":
        # all translations commute with a pure translation: add two perpendicular to the axis
        u = np.linalg.svd(axis[None, :])[2][1:]
        out += [(f"translation perpendicular to axis ({i + 1})", np.r_[u[i], z]) for i in range(2)]
    return out


def _visible_map(em: ErrorModel, block: ParameterBlock) -> np.ndarray:
    """(size, 6) the block's entries equivalent to a local twist of its frame."""
    if block is em.measured_block:
        return em.kind.block_map()
    return np.eye(6)[list(block.components)]


def _carried_blocks(em: ErrorModel, jid: int):
    """Parametrised placements carried directly by joint jid, with how a left factor exp(c) in
    joint jid's frame maps into each one's parameters: list of (slice, (size, 6) matrix)."""
    model = em.clm.model
    out = []
    closure_a = {c.frame_a_id: em.block(c.frame_b) for c in em.clm.closures}
    for b in em.blocks:
        if b.placement is Placement.JOINT and model.parents[b.index] == jid:
            # exp(c) M_k = M_k exp(Ad(M_k^-1) c): cancel with d_k = -Ad(M_k^-1) c
            out.append((b.slice, -model.jointPlacements[b.index].inverse().action))
        elif b.placement is Placement.FRAME and model.frames[b.index].parentJoint == jid:
            # exp(c) jMf = jMf exp(Ad(fMj) c): cancel what the block sees of that twist
            jMf = model.frames[b.index].placement
            out.append((b.slice, -_visible_map(em, b) @ jMf.inverse().action))
    for fid, bblock in closure_a.items():
        if model.frames[fid].parentJoint == jid:
            # a moved by exp(-x) (x = Ad(jMa^-1) c) equals b moved by exp(+x) (6-D closures,
            # assembled: aMb = identity)
            rows = list(bblock.components)
            out.append((bblock.slice, model.frames[fid].placement.inverse().action[rows]))
    return out


def analytic_null_directions(em: ErrorModel) -> tuple[NullDirection, ...]:
    """The unidentifiable directions of steps 1 and 2 (see module doc), from the model alone."""
    clm = em.clm
    passive = set(clm.passive_joints)
    out = []
    for b in em.blocks:
        if b.placement is not Placement.JOINT:
            continue
        kind, axis = clm.joint_kind(b.name), clm.joint_axis(b.name)
        carried = _carried_blocks(em, b.index)
        for label, c in _commuting_basis(kind, axis):
            v = np.zeros(em.n)
            v[b.slice] = c
            for sl, mapping in carried:
                v[sl] += mapping @ c
            out.append(NullDirection(b.name, 1, label, v))
        if b.name in passive:
            v = np.zeros(em.n)
            S = np.r_[np.zeros(3), axis] if kind == "revolute" else np.r_[axis, np.zeros(3)]
            v[b.slice] = S
            out.append(NullDirection(b.name, 2, "zero offset of a passive joint", v))
    return tuple(out)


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


def base_frame_directions(em: ErrorModel) -> tuple[NullDirection, ...]:
    """The 6 parameter directions of a base-frame change, to be taken up by a device frame.

    A left factor ``exp(c)`` (``c`` a twist in ``base``) of every root placement moves the whole
    robot rigidly; when the measurements come from a device whose frame is identified too, these
    6 directions duplicate the device's 6 parameters. Each vector is the compensation of ``c`` in
    the placements carried by the root (``step`` 3).
    """
    out = []
    for k, label in enumerate(TWIST_LABELS):
        c = np.zeros(6)
        c[k] = 1.0
        v = np.zeros(em.n)
        for sl, mapping in _carried_blocks(em, 0):
            v[sl] += mapping @ c
        out.append(NullDirection("base", 3, f"base-frame {label}", v))
    return tuple(out)


def minimal_parameters(em: ErrorModel) -> MinimalParameters:
    """Build the minimal parameter set from the derivation.

    Step 1 removes, per joint, the local components most aligned with its commuting directions
    (exactly the axis components when the axis is a coordinate axis of the joint frame). Step 2
    reduces each passive joint's offset direction modulo the step-1 directions and removes the
    kept component that carries most of it (Gaussian elimination with partial pivoting).

    Returns:
        The kept parameters and, for each removed one, why.
    """
    dirs = analytic_null_directions(em)
    names = em.names
    removed: list[RemovedParameter] = []
    removed_idx: list[int] = []
    step1 = [d for d in dirs if d.step == 1]
    # step 1: pivot each commuting direction on its own joint's block
    for d in step1:
        sl = em.block(d.joint).slice
        local = d.vector[sl].copy()
        # pick the largest entry not yet removed (for an axis-aligned joint: the axis component)
        for i in np.argsort(-np.abs(local)):
            if sl.start + i not in removed_idx:
                break
        idx = sl.start + int(i)
        removed_idx.append(idx)
        removed.append(
            RemovedParameter(
                names[idx], d.joint, 1, f"{d.component}: commutes with the joint twist"
            )
        )
    # step 2: each passive offset modulo the step-1 directions, pivoted on a kept parameter
    step2 = [d for d in dirs if d.step == 2]
    kept = [i for i in range(em.n) if i not in removed_idx]
    pivots = _pivot_out(
        [d.vector for d in step2], np.column_stack([d.vector for d in step1]), removed_idx, kept
    )
    for d, idx in zip(step2, pivots, strict=True):
        if idx is not None:  # None: the offset is already a combination of step-1 directions
            kept.remove(idx)
            removed.append(
                RemovedParameter(
                    names[idx], d.joint, 2, f"absorbs the zero offset of passive joint {d.joint}"
                )
            )
    indices = np.array(kept)
    return MinimalParameters(
        indices=indices,
        names=tuple(names[i] for i in kept),
        units=tuple(em.units[i] for i in kept),
        removed=tuple(removed),
        null_space=np.column_stack([d.vector for d in dirs]),
        null_directions=dirs,
    )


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
    """Why the numerical rank falls short of the analytic count."""

    POSES = "poses"  #: a richer pose set identifies the whole analytic set
    ARCHITECTURE = "architecture"  #: it does not: the derivation over-counts the mechanism


@dataclass(frozen=True)
class Disagreement:
    """The analytic count and the numerical rank differ, and why.

    Attributes:
        cause: the poses, or the architecture (checked with a richer pose set).
        analytic, numeric: the two counts over the given poses.
        richer_rank: the numerical rank over the richer pose set.
        richer_poses: its size.
        lost_directions: the minimal-parameter combinations the richer set does not see either
            (architecture) or the given poses miss (poses), dominant terms first.
    """

    cause: Cause
    analytic: int
    numeric: int
    richer_rank: int
    richer_poses: int
    lost_directions: tuple[str, ...]

    def message(self) -> str:
        """One line for people."""
        if self.cause is Cause.POSES:
            return (
                f"the poses identify {self.numeric} of the {self.analytic} analytic directions; "
                f"{self.richer_poses} poses over the whole range identify all {self.analytic}: "
                "the poses are the limit, not the mechanism"
            )
        return (
            f"the derivation over-counts this mechanism: analytic {self.analytic}, numeric "
            f"{self.numeric}, and still {self.richer_rank} over {self.richer_poses} poses over "
            "the whole range; the analytic set is wrong here (steps 1 and 2 do not see every "
            "symmetry, e.g. a passive spherical cluster); a calibration with the default prior "
            "holds the directions the data do not see near it"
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
    richer = rank_study(em, richer_configurations, minimal)
    poses = richer.numeric_rank == study.n_analytic
    return Disagreement(
        cause=Cause.POSES if poses else Cause.ARCHITECTURE,
        analytic=study.n_analytic,
        numeric=study.numeric_rank,
        richer_rank=richer.numeric_rank,
        richer_poses=len(richer_configurations),
        lost_directions=study.lost_directions if poses else richer.lost_directions,
    )


def _rank(sv: np.ndarray) -> int:
    return int(np.sum(sv > RANK_RTOL * sv[0])) if sv.size and sv[0] > 0 else 0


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
    "RANK_RTOL",
    "Cause",
    "Disagreement",
    "MinimalParameters",
    "NullDirection",
    "RankStudy",
    "RemovedParameter",
    "analytic_null_directions",
    "base_frame_directions",
    "check_identifiable",
    "describe_direction",
    "explain_disagreement",
    "formula_count",
    "identifiable_columns",
    "minimal_parameters",
    "rank_study",
    "remove_directions",
    "unit_columns",
]
