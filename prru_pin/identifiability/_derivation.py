"""The derivation's steps put together: steps 1 and 2 per joint, step 3's rounds, admissible
directions, the elimination into a minimal parameter set, and the base frame (step 4)."""

from __future__ import annotations

import weakref
from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..conventions import TWIST_LABELS
from ..error_model import ErrorModel, Placement
from ..exceptions import IdentifiabilityError, InvalidValueError
from ._algebra import ALGEBRA_TOL, null, orth
from ._clusters import cluster_candidates, joint_links, link_candidates, passive_clusters
from ._loops import (
    Motions,
    assembly_candidates,
    generic_poses,
    locked_candidates,
    subtree_candidates,
)
from ._space import (
    STEP_CLUSTER,
    STEP_COMMUTING,
    STEP_DEVICE,
    STEP_OFFSET,
    Candidate,
    Space,
    home_geometry,
    screw,
)

#: A direction whose reduced pivot is below this fraction of its size depends on earlier ones
#: (:func:`remove_directions`); a preferred block takes a pivot only with an entry above it.
_DEPENDENT_TOL = 1e-9
#: Spans of derived directions: a direction is independent of others when its part (unit
#: scale, normalised) outside their span is larger than this. The directions are exact to
#: ~1e-12 (products of home placements, orthonormal bases of subspaces), admissible combinations
#: of them to ~3e-8; independent ones stand out by more than 1e-4 in every shipped mechanism.
_SPAN_TOL = 1e-6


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


def _commuting_basis(kind: str, axis: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """Twists (linear, angular) that commute with a joint twist of this kind and axis."""
    z = np.zeros(3)
    out = [("translation along axis", np.r_[axis, z]), ("rotation about axis", np.r_[z, axis])]
    if kind == "prismatic":
        # all translations commute with a pure translation: add two perpendicular to the axis
        u = np.linalg.svd(axis[None, :])[2][1:]
        out += [(f"translation perpendicular to axis ({i + 1})", np.r_[u[i], z]) for i in range(2)]
    return out


def _joint_candidates(space: Space) -> list[Candidate]:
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
            out.append(Candidate(b.name, STEP_COMMUTING, label, v, (i,)))
        if b.name in passive:
            v = space.matrix(i) @ screw(em, b.index)
            out.append(Candidate(b.name, STEP_OFFSET, "zero offset of a passive joint", v, (i,)))
    return out


#: Rounds of absorbed clusters and sweeps: each round can only add directions, and a mechanism
#: needs a few (an absorbed U needs its S, a sweep needs both); the bound only guards the loop.
_MAX_ROUNDS = 8


def _unit_span(space: Space, cands: list[Candidate]) -> np.ndarray:
    """Orthonormal basis (unit scale) of the span of candidates' natural vectors."""
    if not cands:
        return np.zeros((space.n_natural, 0))
    V = np.column_stack([c.natural for c in cands]) * space.row_scale[:, None]
    return orth(V / np.linalg.norm(V, axis=0).clip(1e-300), _SPAN_TOL)


def _all_candidates(space: Space) -> list[Candidate]:
    """Step 3 on top of steps 1 and 2: the subgroup clusters' directions and, when generic poses
    can be found, those of the subgroups the loops leave sub-assemblies and subtrees; then
    absorbed clusters and sweeps until a round adds nothing independent."""
    cands = _joint_candidates(space)
    poses = generic_poses(space.em)
    links = joint_links(space, np.vstack([space.em.clm.q_home, poses]))
    if len(poses):  # without them no subgroup motion is decided (home's velocities are not enough)
        motions = Motions(space, poses)
        loop_cands, loop_links = assembly_candidates(space, motions)
        cands += loop_cands + subtree_candidates(space, motions) + locked_candidates(space, motions)
        links += loop_links
    pending = []
    for cl in passive_clusters(space):
        found = cluster_candidates(space, cl, None)
        cands += found
        if not found:
            pending.append(cl)
    Q = _unit_span(space, cands)
    for _ in range(_MAX_ROUNDS):
        new: list[Candidate] = []
        for cl in list(pending):
            found = cluster_candidates(space, cl, Q)
            if found:
                pending.remove(cl)
                new += found
        new += link_candidates(space, Q, links)
        grown = _unit_span(space, cands + new)
        if grown.shape[1] == Q.shape[1]:
            break
        cands, Q = cands + new, grown
    return cands


def _admissible(space: Space, cands: list[Candidate]) -> list[tuple[Candidate, np.ndarray]]:
    """The candidates as parameter vectors: those with nothing on inadmissible components as they
    are, then admissible combinations of the others (a redundant closure system)."""
    if not space.dropped.size:
        return [(c, space.parameters(c.natural)) for c in cands]
    V = np.column_stack([c.natural for c in cands]) * space.row_scale[:, None]
    V = V / np.linalg.norm(V, axis=0).clip(1e-300)
    off = np.abs(space.outside(V)).max(axis=0)
    ok = off <= ALGEBRA_TOL
    out = [(c, space.parameters(c.natural)) for c, k in zip(cands, ok, strict=True) if k]
    bad = np.flatnonzero(~ok)
    if not bad.size:
        return out
    # the admissible part of their span: combinations with nothing on inadmissible components
    # (taken in an orthonormal basis of the span: dependent candidates add nothing)
    B = orth(V[:, bad], _SPAN_TOL)
    for c in null(space.outside(B), _SPAN_TOL).T:
        natural = (B @ c) / space.row_scale
        a = np.linalg.lstsq(V[:, bad], B @ c, rcond=None)[0]
        weights = np.abs(a) / np.abs(a).max()
        order = [i for i in np.argsort(-weights) if weights[i] > 0.05]
        label = "admissible combination: " + "; ".join(cands[bad[i]].component for i in order[:3])
        step = max(cands[bad[i]].step for i in order)
        cand = Candidate(cands[bad[order[0]]].joint, step, label, natural)
        out.append((cand, space.parameters(natural)))
    return out


def _eliminate(
    em: ErrorModel, space: Space, directions: list[tuple[Candidate, np.ndarray]]
) -> list[tuple[Candidate, np.ndarray, int]]:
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


def _reason(cand: Candidate) -> str:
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
        self.space = Space(em, home_geometry(em))
        self._candidates: dict[bool, list[Candidate]] = {}
        self._found: dict[tuple[int, ...], list[tuple[Candidate, np.ndarray, int]]] = {}

    def candidates(self, clusters: bool) -> list[Candidate]:
        """Every direction of steps 1 and 2 (and 3 when ``clusters``), dependent ones too, step by
        step (stable: every joint's step 1 picks its own components first)."""
        if clusters not in self._candidates:
            found = _all_candidates(self.space) if clusters else _joint_candidates(self.space)
            self._candidates[clusters] = sorted(found, key=lambda c: c.step)
        return self._candidates[clusters]

    def found(self, steps: tuple[int, ...]) -> list[tuple[Candidate, np.ndarray, int]]:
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
    """The independent unidentifiable directions of the derivation's steps (the package doc), in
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
        Candidate("base", STEP_DEVICE, f"base-frame {label}", -body[:, k])
        for k, label in enumerate(TWIST_LABELS)
    ]
    if not space.dropped.size:
        return tuple(
            NullDirection(c.joint, c.step, c.component, v) for c, v in _admissible(space, base)
        )
    # the admissible span of base changes and unidentifiable directions, beyond the latter's
    scale = space.row_scale[space.kept]
    found = derivation.found(steps)
    known = orth(np.column_stack([scale * v for _, v, _ in found] or [np.zeros(em.n)]))
    cands = [c for c in derivation.candidates(STEP_CLUSTER in steps) if c.step in steps]
    out = []
    for c, v in _admissible(space, cands + base):
        w = scale * v / max(np.linalg.norm(scale * v), 1e-300)
        w = w - known @ (known.T @ w)
        if c.step == STEP_DEVICE and np.linalg.norm(w) > _SPAN_TOL:
            known = np.column_stack([known, w / np.linalg.norm(w)])
            out.append(NullDirection(c.joint, c.step, c.component, v))
    return tuple(out)
