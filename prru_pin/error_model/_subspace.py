"""The exactly admissible subspace of a redundant closure system: first-order null space,
exact lines of the second-order residual, the reduced echelon parametrization and its check,
and the gap checks of its decisions."""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
import scipy.linalg

from ..conventions import TWIST_UNITS
from ..exceptions import PrruError, PrruWarning
from ..kinematics import (
    CLOSURE_TOL,
    linearize_closure,
    mechanism_size,
    solve_forward_kinematics,
)
from ..model import ClosedLoopModel
from ._admissible import (
    ADMISSIBILITY_STEP,
    ADMISSIBLE_TOL,
    closes_when_applied,
    projected,
    row_scale,
)
from ._blocks import ErrorModel, ParameterBlock, Placement, parameter_blocks
from ._jacobian import chain_exp, closure_jacobians


def null_basis(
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
SECOND_ORDER_TOL = 1e-6


def admissible_unit(
    em: ErrorModel, qs: Sequence[np.ndarray], exact_qs: Sequence[np.ndarray], gaps: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """The exactly admissible subspace of a redundant closure system, unit scale.

    First order: the null space A1 of the stacked out-of-range residuals (:func:`projected`)
    at every pose. Second order, on A1's directions that move a loop: the least-squares closure
    residual of ``t z`` is ``t^2 Q(z)``; the common radical of Q's bilinear forms (every
    residual row, every pose) is kept, with the single components that close alone at the
    prior's scale (:func:`closes_when_applied`, today's rule, so a component-admissible
    mechanism keeps its parameters).

    Returns:
        (em.n, d) orthonormal basis [unit scale: lengths / the size] and (em.n,) bool: the
        components admissible alone; ``gaps`` gets the decisions without a clear gap.
    """
    clm = em.clm
    size = mechanism_size(clm)
    col = np.where([TWIST_UNITS[c] == "m" for b in em.blocks for c in b.components], size, 1.0)
    rows = row_scale(clm, size)
    pas = clm.passive_idx
    first, moved = [], np.zeros(em.n)
    for q in [*qs, *exact_qs[1:]]:
        G_q, G_local = closure_jacobians(em, clm, q)
        G_p = G_local[:, em.local_index] * col
        moved = np.maximum(moved, np.abs(G_p).max(axis=0))
        first.append(projected(G_q, G_p, pas, rows))
    loop = np.flatnonzero(moved > 0.0)
    Z = null_basis(np.vstack(first)[:, loop], ADMISSIBLE_TOL, gaps, "first-order admissible errors")
    single = moved == 0.0  # in no loop: always free
    inside = np.linalg.norm(Z @ Z.T - np.eye(len(loop)), axis=0) <= ADMISSIBLE_TOL
    for k in np.flatnonzero(inside):
        single[loop[k]] = closes_when_applied(em, int(loop[k]))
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
    (columns, unit scale, over the ``loop`` components), symmetrised (:func:`bilinear_rows` of
    every basis direction)."""
    forms = bilinear_rows(em, qs, (loop, col, rows, Z), np.eye(Z.shape[1]))
    stacked = forms.reshape(-1, Z.shape[1], Z.shape[1])
    return 0.5 * (stacked + stacked.transpose(0, 2, 1))


def bilinear_rows(
    em: ErrorModel, qs: Sequence[np.ndarray], scaled: tuple, directions: np.ndarray
) -> np.ndarray:
    """(poses, n_eq, k, d) ``B(z, .)`` on A1's basis Z for each of the ``directions`` (d, k) z
    (A1 coordinates); ``scaled`` = (loop, col, rows, Z) as in :func:`admissible_unit`.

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
                G_q, G_local = closure_jacobians(em, perturbed, q_ls)
                G_p = chain_exp(em, params, G_local)[:, loop] * col[loop]
                side.append(projected(G_q, G_p, pas, rows) @ Z)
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
        S = null_basis(
            np.vstack([np.einsum("rab,a->rb", forms, z) for z in seeds.T]),
            SECOND_ORDER_TOL,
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
            restricted = null_basis(
                np.einsum("rab,a->rb", B, z), SECOND_ORDER_TOL, gaps, "second-order restriction"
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
            G_q, G_local = closure_jacobians(em, perturbed, q_ls)
            res.append(self.rows * linearize_closure(perturbed, q_ls)[0])
            if jacobian:
                G_p = chain_exp(em, params, G_local)[:, loop] * self.col[loop]
                jac.append(projected(G_q, G_p, clm.passive_idx, self.rows) @ self.Z)
        return np.concatenate(res), (np.vstack(jac) if jacobian else None)

    def __call__(self, S: np.ndarray, z: np.ndarray) -> np.ndarray | None:
        plane = null_basis(z[None, :], 1e-12)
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
    plane = null_basis(c[None, :], 1e-12)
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


def parametrized(em: ErrorModel, basis: np.ndarray, single: np.ndarray) -> ErrorModel:
    """The error model of an admissible subspace (``basis``: unit scale, over ``em``'s
    parameters), in reduced echelon form.

    The components admissible alone first (each one parameter, uncoupled); the rest of the
    subspace then pivots on the components a column-pivoted QR picks; each pivot is a parameter
    whose dependent components follow by the fixed coefficients of the echelon form. No pivot
    but single components: no coupling (the model of :func:`admissible_components`).
    """
    n = em.n
    size = mechanism_size(em.clm)
    col = np.where([TWIST_UNITS[c] == "m" for b in em.blocks for c in b.components], size, 1.0)
    alone = single | (np.linalg.norm(basis @ basis.T - np.eye(n), axis=0) <= ADMISSIBLE_TOL)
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
    blocks = parameter_blocks(em.clm, em.kind, keep)
    if not rest.shape[1]:
        return ErrorModel(em.clm, em.kind, blocks)
    L = np.zeros((em.n_local, len(params)))
    for j, i in enumerate(params):
        L[em.local_index, j] = col * columns[i] / col[i]
    return ErrorModel(em.clm, em.kind, blocks, L)


def _block_of(em: ErrorModel, index: int) -> ParameterBlock:
    return next(b for b in em.blocks if b.start <= index < b.start + b.size)


def verified(em: ErrorModel, qs: Sequence[np.ndarray]) -> ErrorModel:
    """The coupled parameters of ``em`` that close the loops exactly: each applied alone at the
    prior's scale (1 mm or 1 mrad on its pivot), closed at home and at the generic poses to the
    solver's tolerance; one that does not is left out, with a :class:`PrruWarning` naming it."""
    if em.coupling is None:
        return em
    coupled = np.flatnonzero(np.count_nonzero(em.coupling, axis=0) > 1).tolist()
    failed: list[int] = []
    for j in coupled:
        params = np.zeros(em.n)
        params[j] = ADMISSIBILITY_STEP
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
    return ErrorModel(
        em.clm, em.kind, parameter_blocks(em.clm, em.kind, keep), em.coupling[:, keep_cols]
    )


def _closes_everywhere(em: ErrorModel, params: np.ndarray, qs: Sequence[np.ndarray]) -> bool:
    """Whether the loops of ``nominal + params`` close at home and at the actuators of ``qs``."""
    try:
        clm = em.apply(params)
        for q in qs[1:]:
            solve_forward_kinematics(clm, q[clm.actuated_idx], q, tol=CLOSURE_TOL)
    except PrruError:
        return False
    return True


def warn_gaps(gaps: list[str], outcome: str) -> None:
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
