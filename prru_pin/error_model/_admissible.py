"""The admissibility of single error components of a redundant closure system, and the generic
poses, scales and projections the admissible subspace shares."""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

import numpy as np

from ..exceptions import PrruError
from ..kinematics import (
    solve_closure,
    solve_forward_kinematics,
)
from ..model import ClosedLoopModel
from ._blocks import ErrorModel, Placement
from ._jacobian import closure_jacobians

#: Closure residual [m and rad] the generic poses of the admissibility tests are polished to.
_POLISH_TOL = 1e-14


#: A component is admissible when the closure residual it moves leaves the range of the passive
#: closure Jacobian by at most this much [m or rad per m or rad]: columns are O(0.1 - 1), rounding
#: leaves 1e-15, an inadmissible (out-of-plane) error leaves O(lever arm) >= 1e-3.
ADMISSIBLE_TOL = 1e-9
#: Generic assembled poses the admissibility is decided at (besides home), seeded.
_ADMISSIBILITY_POSES = 3
#: Poses (besides home) the exactly admissible lines are decided at: a few poses admit
#: combinations that others break (a spherical 3-RRR: with 3 poses, lines exact at all three
#: that a fourth breaks), 9 leave none (measured: 7 already none).
EXACT_POSES = 9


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
    qs = list(configurations) if configurations is not None else generic_poses(clm)
    outside, moved = np.zeros(em.n), np.zeros(em.n)
    pas = clm.passive_idx
    for q in qs:
        G_q, G_local = closure_jacobians(em, clm, q)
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
            if outside[i] <= ADMISSIBLE_TOL and (moved[i] == 0.0 or closes_when_applied(em, i)):
                kept.add(c)
        keep[b.placement, b.index] = kept
    return keep


#: The finite error each first-order admissible component is tried at [m or rad]: the prior's.
ADMISSIBILITY_STEP = 1e-3


def closes_when_applied(em: ErrorModel, index: int) -> bool:
    """Whether the loops still close at home with parameter ``index`` alone at 1 mm / 1 mrad."""
    params = np.zeros(em.n)
    params[index] = ADMISSIBILITY_STEP
    try:
        em.apply(params)  # assembles the home of the perturbed model, or raises
    except PrruError:
        return False
    return True


def generic_poses(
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


def row_scale(clm: ClosedLoopModel, size: float) -> np.ndarray:
    """(n_eq,) unit-scale factors of the closure rows: every type's first three rows are lengths."""
    return np.concatenate(
        [[1 / size if k < 3 else 1.0 for k in range(c.dim)] for c in clm.closures]
    )


def projected(G_q: np.ndarray, G_p: np.ndarray, pas: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The part of the (row-scaled) parameter Jacobian outside the range of the passive closure
    Jacobian: the first-order closure residual the passive joints cannot absorb."""
    G_p = rows[:, None] * G_p
    U, sv, _ = np.linalg.svd(rows[:, None] * G_q[:, pas], full_matrices=False)
    U = U[:, sv > sv[0] * 1e-10]  # the range: rank-revealing, rounding-level values dropped
    return G_p - U @ (U.T @ G_p)
