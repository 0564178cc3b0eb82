"""The solvers' state of one model: the :class:`Workspace` (Pinocchio data, cached
linearisations, the compiled solver) and the checks and evaluations every solver shares.
"""

from __future__ import annotations

import math
import operator
import os
import warnings
import weakref
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .._linalg import numeric_rank
from ..closures import LoopClosure
from ..exceptions import CompiledSolverWarning
from ..model import ClosedLoopModel
from ._policy import NEWTON_POLICY

#: Pinocchio's LOCAL reference frame (twists and Jacobians in the moving frame).
LOCAL = pin.ReferenceFrame.LOCAL


# ------------------------------------------------------------------------------------------
# Solver internals. A warm-started forward kinematics is a few Pinocchio calls of ~1 us each;
# the rest of its ~40 us is Python overhead, so the inner loops avoid every call they can
# (numpy calls on a dozen numbers cost more than plain Python on their floats).
# ------------------------------------------------------------------------------------------
_F64 = np.dtype(np.float64)


def checked_configuration(clm: ClosedLoopModel, q) -> np.ndarray:
    """``clm.check_configuration``, with a fast path for a float64 (nq,) array (returned as is)."""
    # dtype ==, not is: arrays made by numba carry an equal dtype object of their own
    if type(q) is np.ndarray and q.dtype == _F64 and q.shape == (clm.model.nq,) and all_finite(q):
        return q
    return clm.check_configuration(q)


def checked_actuators(clm: ClosedLoopModel, ws: Workspace, actuators) -> np.ndarray:
    """``clm.check_actuators``, with a fast path for a float64 array of finite values within the
    limits (returned as is); anything else goes through the full check, which raises."""
    if (
        type(actuators) is np.ndarray
        and actuators.dtype == _F64
        and actuators.shape == ws.act.shape
    ):
        values = actuators.tolist()
        lower, upper = ws.bounds
        if (
            math.isfinite(sum(values))
            and all(map(operator.le, lower, values))
            and all(map(operator.le, values, upper))
        ):
            return actuators
    return clm.check_actuators(actuators)


def all_finite(v: np.ndarray) -> bool:
    """All entries of a float vector finite (a sum of squares of finite values is finite unless
    it overflows: only then the slower elementwise test)."""
    return math.isfinite(v.dot(v)) or bool(np.isfinite(v).all())


def inf_norm(v: np.ndarray) -> float:
    """max |v_i| of a non-empty vector (cheaper than numpy on a dozen elements)."""
    return max(map(abs, v.tolist()))


class Linearization:
    """The closure residual at a configuration and the Newton matrix of its passive closure
    Jacobian J_p.

    Attributes:
        key: ``q.tobytes()`` of the configuration that ``res`` was evaluated at.
        res: (n_eq,) the residual there; err: its inf-norm.
        jac_act: (n_eq, n_act) actuated columns of the Jacobian.
        inverse: (nq, n_eq) ``J_p^-1``, or for an overconstrained or singular J_p its
            truncated pseudo-inverse (:func:`factorize`), in the passive rows of q (zero rows
            for the actuated ones, which a step then leaves exactly as they are): the Newton step
            of a residual r is ``q - inverse r``, one product and one difference.
        sign: the assembly mode: sign of det(J_p), or of its restriction
            (``_closure._assembly_sign``); 0 when singular.
        exact: the factors were evaluated at ``key`` (else they are chord factors from nearby).
        jac_pas: for an overconstrained system, (n_eq, n_pas) J_p and its numerical rank
            ``rank`` (the assembly mode relative to these factors: :func:`relative_sign`);
            None and 0 for a square one.
    """

    __slots__ = ("err", "exact", "inverse", "jac_act", "jac_pas", "key", "rank", "res", "sign")

    def __init__(self, key, res, err, jac_act, inverse, sign, exact, jac_pas=None, rank=0):
        self.key, self.res, self.err, self.jac_act = key, res, err, jac_act
        self.inverse, self.sign, self.exact = inverse, sign, exact
        self.jac_pas, self.rank = jac_pas, rank

    def at(self, q: np.ndarray, res: np.ndarray, err: float) -> Linearization:
        """The same factors with the residual at another configuration (a chord linearisation)."""
        return Linearization(
            q.tobytes(),
            res,
            err,
            self.jac_act,
            self.inverse,
            self.sign,
            False,
            self.jac_pas,
            self.rank,
        )


class ClosureView(NamedTuple):
    """One closure as the solvers read it (``Workspace.closures``).

    Attributes:
        rows: its rows of the stacked residual (``clm.constraint_rows``).
        closure: the closure.
        oMa, oMb: the placements of frame_a and frame_b in ``base``: references into the
            workspace's ``data.oMf`` (not copies), which follow every forward-kinematics pass.
    """

    rows: slice
    closure: LoopClosure
    oMa: pin.SE3
    oMb: pin.SE3


class ResidualView(NamedTuple):
    """:class:`ClosureView` with the closure's bound ``residual`` method (``aMb`` -> (dim,)
    [m, rad]) in its place (``Workspace.residuals``: one attribute lookup less per closure and
    evaluation)."""

    rows: slice
    residual: Callable[[pin.SE3], np.ndarray]
    oMa: pin.SE3
    oMb: pin.SE3


class Workspace:
    """The solvers' state for one model: Pinocchio data and the caches that speed them up.

    One workspace per model (see :func:`workspace`); models are immutable, so nothing here can go
    stale. Not thread-safe: use one model object per thread.

    Attributes:
        data: Pinocchio data that every computation on the model writes into.
        closures: per closure its :class:`ClosureView`, the placements being references into
            ``data.oMf`` (not copies): they follow every forward-kinematics pass, which saves a
            vector indexing per frame.
        residuals: the same as :class:`ResidualView`.
        measured: reference to the measured frame's placement in ``data.oMf``.
        act, pas: (n_act,), (n_pas,) indices of the actuated and passive joints in ``q``;
            columns: both, passive first.
        gather: (nv, K nv) per closure a diagonal block, +1 on the velocity coordinates that
            move frame_b only, -1 on those that move frame_a only, else 0: ``data.J`` times it
            is every closure's difference of frame Jacobians; gather_permuted: the same with
            each block's columns in ``columns`` order.
        n_eq: number of closure equations; square: ``n_eq == n_pas`` (the LU path; otherwise the
            system is overconstrained and solved in least squares).
        bounds: the actuator limits as two lists of floats (lower, upper): a few float comparisons
            cost less than numpy calls on a dozen numbers.
        q_reference: (nq,) [m or rad] the home of the model that created the workspace: where the
            reference basis of an overconstrained system's assembly mode is taken.
        basis: for an overconstrained system, (W, V): orthonormal bases of the range and the row
            space of the passive closure Jacobian at ``q_reference`` (None until first needed).
        last: the linearisation at the configuration last returned by a closure solve, or None.
        home: the linearisation at the start of the last forward kinematics from home, or None.
        kernel: the compiled closure solver (``kinematics._kernel``), or None where it does not
            apply, is switched off (``PRRU_PIN_COMPILED=0``) or disagreed with Pinocchio when
            built (then a :class:`~prru_pin.exceptions.CompiledSolverWarning` said so): the
            closure solves then run in Python.
    """

    __slots__ = (
        "__weakref__",
        "act",
        "basis",
        "bounds",
        "closures",
        "columns",
        "data",
        "gather",
        "gather_permuted",
        "home",
        "kernel",
        "last",
        "measured",
        "model",
        "n_eq",
        "pas",
        "q_reference",
        "residuals",
        "square",
    )

    def __init__(self, clm: ClosedLoopModel):
        self.model = clm.model
        self.data = clm.model.createData()
        oMf = self.data.oMf
        self.closures = tuple(
            ClosureView(rows, c, oMf[c.frame_a_id], oMf[c.frame_b_id])
            for rows, c in zip(clm.constraint_rows, clm.closures, strict=True)
        )
        self.residuals = tuple(
            ResidualView(rows, c.residual, oMa, oMb) for rows, c, oMa, oMb in self.closures
        )
        self.measured = oMf[clm.measured_frame_id]
        self.act = np.array(clm.actuated_idx)
        self.pas = np.array(clm.passive_idx)
        self.columns = np.concatenate([self.pas, self.act]).astype(int)
        frames = [f for c in clm.closures for f in (c.frame_b_id, c.frame_a_id)]
        support = _support_masks(clm.model, frames)
        masks = [support[2 * k] - support[2 * k + 1] for k in range(len(clm.closures))]
        nv = clm.model.nv
        self.gather = np.zeros((nv, nv * len(masks)))
        for k, mask in enumerate(masks):
            self.gather[:, k * nv : (k + 1) * nv] = np.diag(mask)
        # the same with each block's columns in ``columns`` order (passive first)
        self.gather_permuted = self.gather.reshape(nv, -1, nv)[:, :, self.columns].reshape(nv, -1)
        self.n_eq = clm.n_constraints
        self.square = self.n_eq == len(self.pas)
        self.bounds = tuple(clm.actuator_limits.T.tolist())
        self.q_reference = clm.q_home
        self.basis: tuple[np.ndarray, np.ndarray] | None = None
        self.last: Linearization | None = None
        self.home: Linearization | None = None
        self.kernel = _compiled_solver(self, clm, np.array(masks)) if self.closures else None


_WORKSPACES: weakref.WeakKeyDictionary[ClosedLoopModel, Workspace] = weakref.WeakKeyDictionary()


def share_workspace(clm: ClosedLoopModel, source: ClosedLoopModel) -> None:
    """Give ``clm`` the workspace of ``source``, a model of the same Pinocchio model and
    declarations (the workspace's caches are keyed by configuration: they fit both)."""
    _WORKSPACES[clm] = workspace(source)


def workspace(clm: ClosedLoopModel) -> Workspace:
    """The solver workspace of a model (created on first use, dropped with the model).

    For the kinematics solvers only: each of their calls overwrites ``data``. The tiers above
    read a configuration's frames as values (:func:`kinematic_state`, :func:`closure_state`),
    never this state (tests/test_kinematics.py checks that no module outside
    ``prru_pin/kinematics/`` calls this function).
    """
    ws = _WORKSPACES.get(clm)
    if ws is None:
        ws = _WORKSPACES[clm] = Workspace(clm)
    return ws


#: Environment variable that switches the compiled closure solver off ("0"): every closure solve
#: then runs in Python (for comparison and debugging; read when a model's workspace is created).
COMPILED_ENV = "PRRU_PIN_COMPILED"


#: Largest difference [m, rad, and per m or rad] between the compiled solver's residual and
#: Jacobian and Pinocchio's at its build check. Values of order 1 agree to rounding (~1e-15),
#: except that Pinocchio 4.1's Jlog3, which the reference Jacobian uses, is itself off by up to
#: 3e-9 near 2e-4 rad (a cancellation in its closed form; measured against 40-digit arithmetic,
#: where the compiled series is exact to 2e-16); a wrong placement, axis or sign shows as 1e-3
#: or more.
_KERNEL_AGREEMENT = 1e-7


def _compiled_solver(ws: Workspace, clm: ClosedLoopModel, support: np.ndarray):
    """The model's compiled closure solver, checked against Pinocchio, or None (see
    ``Workspace.kernel``).

    The check, at a seeded configuration 0.05 rad or m (normal) from home, generic (every joint
    moved, no closure closed): the residual against Pinocchio's, and the Jacobian of the compiled
    Newton steps' residual against the same one built from Pinocchio's joint Jacobians
    (:func:`_kernel.newton_jacobian_factor`). A disagreement warns and leaves the solves to
    Python.
    """
    if os.environ.get(COMPILED_ENV, "1") == "0":
        return None
    # imported here: numba costs ~0.3 s and ~70 MB, which commands that close no loop never pay
    from . import _kernel

    basis = None if ws.square else reference_basis(ws)
    kernel = _kernel.compile_closures(clm, support, basis, NEWTON_POLICY)
    if kernel is None:
        return None
    q_far = clm.q_home + 0.05 * np.random.default_rng(0).standard_normal(clm.nq)
    ours = kernel.linearize(q_far)
    if ours is None:  # a closure rotation near pi at the check: no verdict, Python solves
        return None
    res, _ = residual_and_jacobian(ws, q_far)  # leaves ws.data's joint Jacobians there
    dJ = ws.data.J.dot(ws.gather)
    nv = clm.model.nv
    deviation = float(np.max(np.abs(ours.residual - res)))
    for k, (rows, closure, oMa, oMb) in enumerate(ws.closures):
        D = _kernel.newton_jacobian_factor(closure, oMa.actInv(oMb))
        jac = D.dot(oMb.actionInverse).dot(dJ[:, k * nv : (k + 1) * nv])
        deviation = max(deviation, float(np.max(np.abs(ours.jacobian[rows] - jac))))
    R, p = kernel.measured_pose(q_far)  # the batch's poses
    oMm = ws.data.oMf[clm.measured_frame_id]
    deviation = max(deviation, float(np.max(np.abs(R - oMm.rotation))))
    deviation = max(deviation, float(np.max(np.abs(p - oMm.translation))))
    if not deviation <= _KERNEL_AGREEMENT:
        warnings.warn(CompiledSolverWarning(deviation, _KERNEL_AGREEMENT), stacklevel=3)
        return None
    return kernel


def residual_from_frames(closures, extra: int = 0) -> np.ndarray:
    """Stacked closure residuals from the frame placements already in the workspace's data,
    followed by ``extra`` unset entries for the caller."""
    res = np.empty((closures[-1][0].stop if closures else 0) + extra)
    for rows, closure, oMa, oMb in closures:
        res[rows] = closure.residual(oMa.actInv(oMb))
    return res


def residual_and_jacobian(
    ws: Workspace, q: np.ndarray, permuted: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Residual and exact Jacobian at q; leaves ws.data with joint Jacobians and frames at q.

    The Jacobian's columns are in q's order, or with ``permuted`` the passive columns first and
    then the actuated ones (``ws.columns``: the factors then take a contiguous block).
    """
    model, data = ws.model, ws.data
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    nv = model.nv
    res, jac = np.empty(ws.n_eq), np.empty((ws.n_eq, nv))
    # right perturbation of aMb: xi = v_b - Ad(bMa) v_a = Ad(bMo) (Jw_b - Jw_a) dq, with v
    # local twists and Jw spatial (WORLD) frame Jacobians, which are the joint Jacobians data.J
    # on the frame's support: every closure's Jw_b - Jw_a at once, as one product
    dJ = data.J.dot(ws.gather_permuted if permuted else ws.gather)
    start = 0
    for rows, closure, oMa, oMb in ws.closures:
        res[rows], D = closure.linearize(oMa.actInv(oMb))
        jac[rows] = D.dot(oMb.actionInverse).dot(dJ[:, start : start + nv])
        start += nv
    return res, jac


def _support_masks(model: pin.Model, frame_ids) -> list[np.ndarray]:
    """Per frame, (nv,) 1 on the velocity coordinates of the joints that move it, else 0."""
    # the model's vectors read once: each attribute access copies the whole vector
    parents, idx_vs, nvs = list(model.parents), list(model.idx_vs), list(model.nvs)
    masks = []
    for frame_id in frame_ids:
        mask = np.zeros(model.nv)
        j = model.frames[frame_id].parentJoint
        while j > 0:  # up to the universe (joint 0)
            mask[idx_vs[j] : idx_vs[j] + nvs[j]] = 1.0
            j = parents[j]
        masks.append(mask)
    return masks


def reference_basis(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """(W, V) of an overconstrained system: orthonormal bases of the range (n_eq, r) and of the
    row space (n_pas, r) of the passive closure Jacobian at ``ws.q_reference`` (r its rank).
    Leaves ws.data at q_reference."""
    jac_p = residual_and_jacobian(ws, ws.q_reference, permuted=True)[1][:, : len(ws.pas)]
    U, s, Vt = np.linalg.svd(jac_p, full_matrices=False)
    rank = numeric_rank(s, NEWTON_POLICY.rank_rtol)
    return U[:, :rank].copy(), Vt[:rank].T.copy()
