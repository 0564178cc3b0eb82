"""Forward kinematics of many actuator rows: warm starts along a trajectory or from each row's
previous solution (:class:`WarmStarts`), blocks of rows, and the recovery of the rows a warm
start does not close, so that every row is on home's assembly mode whatever the order.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..exceptions import AssemblyModeError, ConvergenceError
from ..model import ClosedLoopModel
from ._closure import evaluate, newton_closure
from ._forward import continuation, home_linearization, solve_forward_kinematics
from ._policy import CLOSURE_TOL, NEWTON_POLICY
from ._results import ForwardKinematics
from ._state import Linearization, Workspace, checked_actuators, workspace

if TYPE_CHECKING:
    from . import _kernel


class _Previous(NamedTuple):
    """What :class:`WarmStarts` keeps of a batch.

    Attributes:
        q: (m, nq) [m or rad] the rows' previous solutions.
        factors: per row the factors found at its solution (or None), or None when no row kept
            any (the compiled solver's).
    """

    q: np.ndarray
    factors: list[Linearization | None] | None


class _Rows(NamedTuple):
    """A batch's rows as its first pass leaves them.

    Attributes:
        out: per row its solution, or None where the row's warm start did not close the loops
            on its start's branch.
        factors: per row the factors kept for :class:`WarmStarts` (or None).
    """

    out: list[ForwardKinematics | None]
    factors: list[Linearization | None]


class WarmStarts:
    """Where each row of repeated batch solves starts: the row's previous solution and the
    factors found there, for the same actuator rows solved again on a model that changed a
    little (every step of a calibration).

    Pass one object to successive :func:`solve_forward_kinematics_batch` calls. The first call
    solves each row from home; a later call with as many rows (and a model of the same
    mechanism) starts row k from its previous solution, taking the first Newton steps with the
    factors of the closure Jacobian found there (on the previous model: a chord Jacobian one
    step away). The residual is always evaluated on the current model, and a row whose chord
    steps do not close the loops, or that would change assembly mode, is solved again from its
    previous solution with fresh factors, then (if that fails too) as the batch solves any row
    its start does not close: every result is a solution of the current model on home's
    branch, closed to :data:`CLOSURE_TOL`.
    """

    __slots__ = ("_blocks", "_rows")

    def __init__(self) -> None:
        self._rows = _Previous(np.zeros((0, 0)), None)
        self._blocks: dict[int, WarmStarts] = {}

    def __len__(self) -> int:
        """Number of rows held (0 before the first solve), those of its blocks included."""
        return len(self._rows.q) + sum(len(b) for b in self._blocks.values())

    def block(self, start: int) -> WarmStarts:
        """The starts of the block of rows that begins at row ``start``
        (:func:`solve_forward_kinematics_blocks`)."""
        return self._blocks.setdefault(start, WarmStarts())


#: Rows per block of :func:`solve_forward_kinematics_blocks` and of the calibration's blockwise
#: sums: a block's solution objects (0.75 kB a row) and local-twist Jacobian (6 x 108 columns a
#: 3-PRRU pose: 21 MB) with its copies stay near 60 MB, whatever the rows; each block costs one
#: compiled call and one QR update, a few per cent of its rows' work at this size.
BLOCK_ROWS = 4096


def row_blocks(n_rows: int) -> list[slice]:
    """The blocks of :data:`BLOCK_ROWS` rows of a batch of ``n_rows`` (one block when it holds
    them all, none for no rows)."""
    size = BLOCK_ROWS
    return [slice(start, min(start + size, n_rows)) for start in range(0, n_rows, size)]


def solve_forward_kinematics_blocks(
    clm: ClosedLoopModel, actuators: ArrayLike, *, warm: WarmStarts | None = None
) -> Iterator[tuple[slice, list[ForwardKinematics]]]:
    """:func:`solve_forward_kinematics_batch` of the rows one block (:func:`row_blocks`) at a
    time, for batches whose solution objects would not fit in memory at once.

    A batch of one block is solved as :func:`solve_forward_kinematics_batch` solves it (with
    ``warm`` itself); otherwise each block is its own batch (with ``warm.block(start)``). The
    solutions are the same to the closure tolerance: every row is on home's branch whatever
    its start (see :func:`solve_forward_kinematics_batch`).

    Args:
        clm: the model.
        actuators: (m, n_act) [m or rad].
        warm: per-row starts kept between calls, or None.

    Yields:
        (the block's rows, their solutions in row order).

    Raises:
        ActuatorLimitError, ConvergenceError, AssemblyModeError: as
            :func:`solve_forward_kinematics_batch`, for the first block that has one (a row
            index names the row within its block).
    """
    rows = np.atleast_2d(np.asarray(actuators, dtype=float))
    blocks = row_blocks(len(rows))
    if len(blocks) <= 1:
        yield slice(0, len(rows)), solve_forward_kinematics_batch(clm, rows, warm=warm)
        return
    for b in blocks:
        starts = None if warm is None else warm.block(b.start)
        yield b, solve_forward_kinematics_batch(clm, rows[b], warm=starts)


def solve_forward_kinematics_batch(
    clm: ClosedLoopModel, actuators: ArrayLike, *, warm: WarmStarts | None = None
) -> list[ForwardKinematics]:
    """Forward kinematics of every actuator row, each on the assembly mode of the model's home.

    Without ``warm``: each row warm-started from the last solved row's solution, as along a
    trajectory (from home when that is nearer and the solution out of reach). With ``warm``:
    each row from its own previous solution (see :class:`WarmStarts`); ``warm`` then holds
    this call's solutions.

    A warm start from another row is one Newton solve only within 10 % of the actuator ranges
    (:func:`_reach`; from farther, Newton may land on another solution with the same
    assembly-mode sign). A row that its start does not close on the start's assembly mode, or
    that lies farther (rows in the order a user measured them), is solved by continuation in
    actuator space from the nearest solved row (actuator moves scaled by their ranges) when
    that is nearer than home, else (or when that fails) from home as its own
    :func:`solve_forward_kinematics` would: every row is reached by a path from home that
    keeps its branch, so the solutions do not depend on the order of the rows (to the closure
    tolerance); the warm starts only make them cheap.

    Args:
        clm: the model.
        actuators: (m, n_act) [m or rad].
        warm: per-row starts kept between calls, or None.

    Returns:
        m solutions, in row order.

    Raises:
        ActuatorLimitError: a row outside the limits (the first).
        ConvergenceError, AssemblyModeError: a row that no path from a solved row or from home
            closes on home's assembly mode (the first such row, named by its index).
    """
    rows = np.ascontiguousarray(np.atleast_2d(np.asarray(actuators, dtype=float)))
    ws = workspace(clm)
    if not ws.closures:  # nothing to close: each row is the actuators and one FK pass
        return _serial_batch(clm, ws, rows, warm)
    for a in rows:  # the limits first: the same error as the row's own solve would raise
        checked_actuators(clm, ws, a)
    previous = warm._rows if warm is not None and _warm_rows_fit(clm, warm, len(rows)) else None
    if ws.kernel is not None and len(rows):
        out, factors = _compiled_rows(clm, ws.kernel, rows, warm is None, previous)
    else:
        out, factors = _python_rows(clm, ws, rows, warm is None, previous)
    recovered = _recover_rows(clm, ws, rows, out, factors)
    solved = [fk for fk in out if fk is not None]  # all of them (else _recover_rows raised)
    if solved and (recovered or ws.kernel is not None):  # ws.data as after the last row's solve
        pin.framesForwardKinematics(ws.model, ws.data, solved[-1].q)
    if warm is not None:
        warm._rows = _previous(clm, solved, factors)
    return solved


def _previous(
    clm: ClosedLoopModel, solved: list[ForwardKinematics], factors: list[Linearization | None]
) -> _Previous:
    """What :class:`WarmStarts` keeps of a batch: its solutions as one (m, nq) array and the
    factors (None when no row kept any: the compiled solver's; a million rows' per-row objects
    would take 0.2 GB)."""
    q = np.array([fk.q for fk in solved]).reshape(len(solved), clm.nq)
    return _Previous(q, factors if any(f is not None for f in factors) else None)


def _warm_rows_fit(clm: ClosedLoopModel, warm: WarmStarts, n_rows: int) -> bool:
    """Whether ``warm`` holds a previous solution of this mechanism for each of ``n_rows`` rows
    (else every row starts from home)."""
    return warm._rows.q.shape == (n_rows, clm.nq)


def _serial_batch(
    clm: ClosedLoopModel, ws: Workspace, rows: np.ndarray, warm: WarmStarts | None
) -> list[ForwardKinematics]:
    """:func:`solve_forward_kinematics_batch` of a robot without closures: every coordinate is
    actuated, so each row's solution is its actuators, whatever the start (what its own solve
    returns, without the per-call overhead)."""
    out = []
    model, data, act = ws.model, ws.data, ws.act
    for a in rows:
        q = clm.q_home.copy()
        q[act] = checked_actuators(clm, ws, a)
        pin.framesForwardKinematics(model, data, q)
        out.append(ForwardKinematics(q, ws.measured.copy(), 0.0, 0))
    if warm is not None:
        warm._rows = _previous(clm, out, [None] * len(out))
    return out


#: Largest actuator move [fraction of each actuator's range] that a batch row takes in one
#: Newton solve from another row's solution (at most :data:`_DIRECT_REACH_MAX`); farther rows
#: are path-followed. Newton from one solved row to another, rows drawn in 2.5 times the
#: library's ranges (seeded; every closed mechanism of the library, 80 rows each), lands on
#: another solution of the same sign (another elbow pair, a passive joint a turn away) in none
#: of the pairs within 0.2 of the range, and between 0.2 and 0.4 in 35 of 2540 pairs on the
#: 3-RUU and the Delta (moves of 0.4 rad and more), none on the others.
_DIRECT_REACH = 0.1


#: Cap of that move [m or rad]: half the 0.4 rad where the Delta's and the 3-RUU's began.
_DIRECT_REACH_MAX = 0.2


def _reach(clm: ClosedLoopModel) -> np.ndarray:
    """(n_act,) [m or rad] the move of one Newton solve between batch rows: :data:`_DIRECT_REACH`
    of each actuator's range (of 1 m or rad for a range empty or unbounded), at most
    :data:`_DIRECT_REACH_MAX`."""
    lower, upper = clm.actuator_limits.T
    span = upper - lower
    span = np.where(np.isfinite(span) & (span > 0.0), span, 1.0)
    return np.minimum(_DIRECT_REACH * span, _DIRECT_REACH_MAX)


def _compiled_rows(
    clm: ClosedLoopModel,
    kernel: _kernel.CompiledClosure,
    rows: np.ndarray,
    chain: bool,
    previous: _Previous | None,
) -> _Rows:
    """The batch's first pass in the compiled solver, in one call: along a trajectory (chain)
    each row from the last solved row's solution within :func:`_reach`, else from it or home,
    whichever is nearer; without chain each row from its previous solution (or from home); a
    start other than home only within the reach (see ``_kernel._newton_rows``). It keeps no
    factors."""
    if previous is not None:
        guesses = np.array(previous.q)
    else:
        guesses = np.repeat(clm.q_home[None, :], 0 if chain else len(rows), axis=0)
    sol = kernel.solve_rows(
        rows, guesses, clm.q_home, _reach(clm), CLOSURE_TOL, NEWTON_POLICY.max_iter
    )
    out: list[ForwardKinematics | None] = [
        ForwardKinematics(
            sol.q[k], pin.SE3(sol.oR[k], sol.op[k]), float(sol.err[k]), int(sol.iterations[k])
        )
        if sol.solved[k]
        else None
        for k in range(len(rows))
    ]
    return _Rows(out, [None] * len(rows))


def _python_rows(
    clm: ClosedLoopModel,
    ws: Workspace,
    rows: np.ndarray,
    chain: bool,
    previous: _Previous | None,
) -> _Rows:
    """The batch's first pass in Python: the starts of :func:`_compiled_rows`; a row with the
    previous model's factors first tries chord steps with them (:func:`_chord_from`)."""
    home = clm.q_home
    reach_array = _reach(clm)
    # lists of floats: a few operations per row cost less than numpy calls on 3 numbers
    reach = reach_array.tolist()
    # each row's move from its start (home, or its previous solution), for all rows at once
    starts = home[ws.act] if previous is None else previous.q[:, ws.act]
    moves_all = np.max(np.abs(rows - starts) / reach_array, axis=1, initial=0.0).tolist()
    home_linearization(ws, home)  # once, in ws.home, for every row that starts there
    out: list[ForwardKinematics | None] = []
    factors: list[Linearization | None] = []
    last, last_a = home, home[ws.act].tolist()  # a solution's actuators are its row's, exactly
    for k, a in enumerate(rows):
        a_k = a.tolist()
        if previous is None:
            start, kept = home, None
        else:
            start = previous.q[k]
            kept = None if previous.factors is None else previous.factors[k]
        moves = moves_all[k]
        if chain and last is not home:
            moves_last = _moves(a_k, last_a, reach)
            if moves_last <= 1.0 or moves_last < moves:
                start, moves = last, moves_last
        fk = None
        if start is home or moves <= 1.0:
            fk = None if kept is None else _chord_from(ws, a, start, kept)
            if fk is None:
                q, err, it, sign0, sign = newton_closure(
                    ws, start, a, CLOSURE_TOL, NEWTON_POLICY.max_iter
                )
                if err <= CLOSURE_TOL and sign0 == sign:
                    fk = ForwardKinematics(q, ws.measured.copy(), err, it)
        out.append(fk)
        factors.append(None if fk is None else _solution_factors(ws, fk))
        if fk is not None:
            last, last_a = fk.q, a_k
    return _Rows(out, factors)


def _moves(a: list[float], b: list[float], reach: list[float]) -> float:
    """Largest actuator difference between a and b (n_act floats) in units of ``reach``."""
    return max([abs(x - y) / r for x, y, r in zip(a, b, reach, strict=True)], default=0.0)


def _solution_factors(ws: Workspace, fk: ForwardKinematics) -> Linearization | None:
    """The factors the last solve left at its solution (for a warm start from it), or None."""
    last = ws.last
    return last if last is not None and last.key == fk.q.tobytes() else None


def _recover_rows(
    clm: ClosedLoopModel,
    ws: Workspace,
    rows: np.ndarray,
    out: list[ForwardKinematics | None],
    factors: list[Linearization | None],
) -> bool:
    """Solve in place the rows the first pass left (None in ``out``): repeatedly the one nearest
    to home or to a solved row (largest actuator move in units of :func:`_reach`; ties: the
    lowest index), from there (see :func:`_path_from`), or from home when that fails; each
    solved row becomes a start for the rest. The order depends on the rows, not on their order
    in the batch. Returns whether any row was left."""
    missing = [k for k, fk in enumerate(out) if fk is None]
    if not missing:
        return False
    reach = _reach(clm)
    scaled = rows[missing] / reach
    # per missing row: distance to its nearest start and that start (-1: home)
    best = np.max(np.abs(scaled - clm.q_home[ws.act] / reach), axis=1, initial=0.0)
    source = np.full(len(missing), -1)
    for j, fk in enumerate(out):
        if fk is not None:
            _nearer(best, source, scaled, rows[j] / reach, j)
    left = np.ones(len(missing), dtype=bool)
    for _ in missing:
        i = int(np.flatnonzero(left)[best[left].argmin()])
        k, left[i] = missing[i], False
        j = int(source[i])
        start = None if j < 0 else out[j]
        fk = out[k] = _path_from(clm, ws, rows[k], k, start, float(best[i]))
        factors[k] = _solution_factors(ws, fk)
        _nearer(best, source, scaled, rows[k] / reach, k)
    return True


def _nearer(best: np.ndarray, source: np.ndarray, scaled: np.ndarray, point, j: int) -> None:
    """Make the solved row j (its scaled actuators ``point``) the start of the rows it is
    strictly nearer to than their current start."""
    d = np.max(np.abs(scaled - point), axis=1, initial=0.0)
    closer = d < best
    best[closer], source[closer] = d[closer], j


def _path_from(
    clm: ClosedLoopModel,
    ws: Workspace,
    a: np.ndarray,
    k: int,
    start: ForwardKinematics | None,
    distance: float,
) -> ForwardKinematics:
    """Batch row k from a solved row ``start`` (None: home) ``distance`` reaches away: within
    one reach as its own solve from there would (a Newton solve, then the continuation), beyond
    by the continuation only (a long Newton solve may land on another solution of the same
    sign); from home, as the row's own :func:`solve_forward_kinematics`, when that fails. The
    error from home names the row when no path closes it on its branch."""
    if start is not None:
        try:
            if distance <= 1.0:
                return solve_forward_kinematics(clm, a, start.q)
            return continuation(ws, start.q, a, CLOSURE_TOL, 0.01, 0, True)
        except (ConvergenceError, AssemblyModeError):
            pass
    try:
        return solve_forward_kinematics(clm, a)
    except AssemblyModeError as exc:
        raise AssemblyModeError(exc.det_guess, exc.det_solution, row=k) from exc
    except ConvergenceError as exc:
        raise ConvergenceError(
            exc.what,
            exc.residual,
            exc.iterations,
            exc.tolerance,
            hint=f"batch row {k} (actuators {a.tolist()}): neither the nearest solved row nor "
            "home reaches it on home's assembly mode",
        ) from exc


def _chord_from(ws: Workspace, target, guess, factors) -> ForwardKinematics | None:
    """One Newton solve from ``guess`` that starts with factors of another model of the same
    mechanism (their residual is re-evaluated on this one); None unless it closes the loops on
    the factors' assembly mode."""
    res, err = evaluate(ws, guess)
    start = factors.at(guess, res, err)
    q, err, it, sign0, sign = newton_closure(
        ws, guess, target, CLOSURE_TOL, NEWTON_POLICY.max_iter, start
    )
    if err > CLOSURE_TOL or sign0 != sign:
        return None
    return ForwardKinematics(q, ws.measured.copy(), err, it)
