"""The numerical check of the derivation: ranks and singular values of stacked Jacobians, the
disagreements and their causes, and the largest identifiable column set."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .._linalg import numeric_rank
from ..error_model import RANK_RTOL, ErrorModel, Placement, stacked_jacobian, unit_columns
from ..exceptions import IdentifiabilityError
from ._algebra import orth
from ._derivation import MinimalParameters, minimal_parameters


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

    def to_dict(self) -> dict[str, object]:
        """Plain data (JSON-ready): the cause's value, :meth:`message`, the richer pose set's rank
        and size, and the lost directions."""
        return {
            "cause": self.cause.value,
            "message": self.message(),
            "richer_rank": self.richer_rank,
            "richer_poses": self.richer_poses,
            "lost_directions": list(self.lost_directions),
        }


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
    N = orth(minimal.null_space, RANK_RTOL) if minimal.null_space.size else np.zeros((em.n, 0))
    if not N.shape[1]:
        return ()
    J = stacked_jacobian(em, configurations)
    full = np.linalg.svd(J, compute_uv=False)
    _, sv, Vt = np.linalg.svd(J @ N, full_matrices=False)
    seen = sv > RANK_RTOL * full[0]
    return tuple(describe_direction(N @ v, em.names) for v in Vt[seen])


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
    rank = numeric_rank(sv_full, RANK_RTOL)
    gap = float(np.log10(sv_full[rank - 1] / max(sv_full[rank], 1e-300))) if rank < em.n else np.inf
    null_num = Vt[rank:].T
    N = minimal.null_space
    n_analytic = em.n - np.linalg.matrix_rank(N)
    if null_num.shape[1] == em.n - n_analytic:
        angle = float(np.max(scipy.linalg.subspace_angles(null_num, N))) if null_num.size else 0.0
    else:
        angle = np.inf
    svm_full, Vtm = _svd(unit_columns(J[:, minimal.indices]), minimal.n)
    minimal_rank = numeric_rank(svm_full, RANK_RTOL)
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
    rank = numeric_rank(sv_full, RANK_RTOL)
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
        if numeric_rank(sv, RANK_RTOL) == len(kept):
            return np.array(kept, dtype=int)
        k -= 1
    return np.array(sorted(req), dtype=int)


def describe_direction(v: np.ndarray, names: tuple[str, ...]) -> str:
    """A unit direction in parameter space by its (up to 3) dominant terms."""
    top = np.argsort(-np.abs(v))[:3]
    return " ".join(f"{v[i]:+.2f} {names[i]}" for i in top if abs(v[i]) > 0.05)
