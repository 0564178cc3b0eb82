"""Compiled loop-closure Newton solver (numba): the forward-kinematics hot path.

A warm closed-loop forward kinematics in Python costs about 70 raw forward-kinematics passes,
almost all of it call overhead on 3-vectors and small matrices (README, "Where the FK time
goes"). This module compiles the whole closure solve into one call: forward kinematics of the
tree from the model's placements, the closure residuals and their Jacobians, the Newton steps
(LU for a square system; for an overconstrained one, the normal equations while well conditioned,
else the truncated SVD), the first-order predictor, step clipping, backtracking and the
assembly-mode signs, with the rules of the Python solver (``kinematics._closure``) and its
:class:`~prru_pin.kinematics.NewtonPolicy`.

What it covers (else :func:`compile_closures` returns None and the Python solver runs): joints of
one coordinate (revolute or prismatic, any axis), the closure types ``6d``, ``3d`` and
``revolute`` of :mod:`prru_pin.closures` (exact classes: a subclass may change the residual). The
kinematics module checks every compiled model against Pinocchio when it builds it.

The 6-D closure's residual is ``log6(aMb)`` (the convergence test, as in Python); its Newton
steps solve ``r6 = [p_ab, log3(R_ab)]``, which vanishes exactly where log6 does and has the exact,
cheap Jacobian ``[[R_ab, 0], [0, Jlog3(R_ab)]]`` for a right perturbation of aMb (Jlog6 differs
from it by O(|log6|): Newton on r6 converges quadratically to the same solution); steps are
accepted on r6's inf-norm.

Frames: joint placements are Pinocchio's ``parent_M_joint``; a joint's world Jacobian column is
its motion subspace in WORLD (linear part at the world origin, as Pinocchio's ``data.J``); a
closure's relative twist is frame_b's local twist with respect to frame_a,
``xi_b = Ad(bMo) (J_b - J_a) dq``, linear then angular. Arrays: ``q`` (nv,) [m or rad], residuals
(n_eq,) [m and rad], Jacobians (n_eq, nv) [per m or rad].
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .._linalg import numeric_rank
from ..closures import Closure3D, Closure6D, ClosureRevolute, LoopClosure
from ..exceptions import InvalidValueError, PrruError
from ..model import ClosedLoopModel
from ._policy import NewtonPolicy
from ._results import ClosureSolve, new_result

try:  # numba is a dependency; without it (a broken install) the Python solver runs
    import numba

    _HAVE_NUMBA = True
    # cache: the machine code is kept beside the module (about 15 s to compile once)
    _jit = numba.njit(cache=True, nogil=True, error_model="numpy")
except ImportError:  # pragma: no cover - installations without numba only
    _HAVE_NUMBA = False

    def _jit(function):
        return function  # never called: compile_closures returns None without numba


#: Status codes returned by :func:`_newton`: the kernel solved (converged or not: the residual
#: says), or met a case it leaves to the Python solver (a closure rotation within 1e-3 rad of pi,
#: where its log3 is not implemented; a non-finite value).
OK, FALLBACK = 0, 1
#: Closure type codes, and the (exact) classes they stand for.
CODE_6D, CODE_3D, CODE_REVOLUTE = 0, 1, 2
_CLOSURE_CODES = {Closure6D: CODE_6D, Closure3D: CODE_3D, ClosureRevolute: CODE_REVOLUTE}
#: Factorisations of the passive closure Jacobian (see ``_factorize``).
MODE_PINV, MODE_LU, MODE_NORMAL = 0, 1, 2
#: Smallest Cholesky pivot of an overconstrained system's normal equations, relative to their
#: largest diagonal element, below which the SVD is used instead: about cond(J_p) <= 1e4, where
#: the normal equations lose at most 1e-8 of relative accuracy in a step (Newton's iterations
#: absorb it); the workspace's configurations have cond(J_p) ~ 20 to 1e3.
_NORMAL_RTOL = 1e-8
#: Joint type codes.
REVOLUTE, PRISMATIC = 0, 1
#: Angle [rad] below which the series of the log3 and log6 factors are used (their relative
#: truncation error is then below theta^4 / 100 ~ 1e-18 of the leading term).
_SMALL_ANGLE = 1e-4
#: Closure rotations closer than this to pi [rad] are left to the Python solver (Pinocchio's
#: log3): the compiled log3's axis from the antisymmetric part loses accuracy as 1 / sin there.
_NEAR_PI = 1e-3


#: :func:`prru_pin._linalg.numeric_rank` compiled: the Python solver's rank rule, not a copy.
_numeric_rank = _jit(numeric_rank)


class KernelModel(NamedTuple):
    """A model's tree and closures as the compiled solver's arrays (:func:`compile_closures`),
    the model argument of the compiled functions (the entry points from Python take it as a
    plain tuple and name it inside: :func:`_newton_entry`).

    Joints are numbered from 0 (Pinocchio's joint j + 1), -1 for the universe; frames are, per
    closure, frame_a then frame_b, then the measured frame (2K + 1 frames for K closures).

    Attributes:
        parents: (nj,) int64 each joint's parent joint.
        placements: (nj, 3, 4) each joint's ``parent_M_joint`` as [R | p] [m].
        kinds: (nj,) int64 :data:`REVOLUTE` or :data:`PRISMATIC`.
        axes: (nj, 3) unit axes in the joint frames.
        idx_q: (nj,) int64 each joint's coordinate in q.
        frame_joints: (2K + 1,) int64 each frame's parent joint.
        frame_placements: (2K + 1, 3, 4) each frame's ``parent_M_frame`` as [R | p] [m].
        codes: (K,) int64 closure type codes (:data:`CODE_6D`, :data:`CODE_3D`,
            :data:`CODE_REVOLUTE`).
        rows: (K,) int64 each closure's first row in the stacked residual.
        support: (K, nv) +1 on the coordinates that move frame_b only, -1 on those that move
            frame_a only, else 0.
    """

    parents: np.ndarray
    placements: np.ndarray
    kinds: np.ndarray
    axes: np.ndarray
    idx_q: np.ndarray
    frame_joints: np.ndarray
    frame_placements: np.ndarray
    codes: np.ndarray
    rows: np.ndarray
    support: np.ndarray


class _Cache(NamedTuple):
    """The linearisations a :class:`CompiledClosure` keeps between solves (:func:`_recall`):
    slot 0 the last solution's, slot 1 the last start linearised afresh (home, for solves from
    home).

    Attributes:
        q: (2, nv) [m or rad] where each slot was linearised.
        res, sres: (2, n_eq) [m and rad] the residual and the Newton steps' residual there.
        jac: (2, n_eq, nv) the Newton residual's Jacobian there.
        valid: (2,) int64 1 for a slot that holds one.
    """

    q: np.ndarray
    res: np.ndarray
    sres: np.ndarray
    jac: np.ndarray
    valid: np.ndarray


def available() -> bool:
    """Whether numba imported (else the Python solver is the only one)."""
    return _HAVE_NUMBA


@_jit
def _rodrigues(axis, angle, out):
    """out (3, 3) = exp(angle [axis]x), axis a unit vector."""
    x, y, z = axis[0], axis[1], axis[2]
    s, c = math.sin(angle), math.cos(angle)
    t = 1.0 - c
    out[0, 0] = c + t * x * x
    out[0, 1] = t * x * y - s * z
    out[0, 2] = t * x * z + s * y
    out[1, 0] = t * x * y + s * z
    out[1, 1] = c + t * y * y
    out[1, 2] = t * y * z - s * x
    out[2, 0] = t * x * z - s * y
    out[2, 1] = t * y * z + s * x
    out[2, 2] = c + t * z * z


@_jit
def _forward(q, parents, jM, kind, axis, iq, oR, op, motion, lR):
    """World placements (oR (nj, 3, 3), op (nj, 3)) of every joint of the tree at q; motion
    and lR are (3, 3) scratch."""
    for j in range(parents.shape[0]):
        # local placement parent_M_joint * joint motion: rotation lR, translation lt
        if kind[j] == REVOLUTE:
            _rodrigues(axis[j], q[iq[j]], motion)
            for r in range(3):
                for c in range(3):
                    lR[r, c] = (
                        jM[j, r, 0] * motion[0, c]
                        + jM[j, r, 1] * motion[1, c]
                        + jM[j, r, 2] * motion[2, c]
                    )
            lt0, lt1, lt2 = jM[j, 0, 3], jM[j, 1, 3], jM[j, 2, 3]
        else:
            x = q[iq[j]]
            for r in range(3):
                for c in range(3):
                    lR[r, c] = jM[j, r, c]
            a0, a1, a2 = x * axis[j, 0], x * axis[j, 1], x * axis[j, 2]
            lt0 = jM[j, 0, 3] + jM[j, 0, 0] * a0 + jM[j, 0, 1] * a1 + jM[j, 0, 2] * a2
            lt1 = jM[j, 1, 3] + jM[j, 1, 0] * a0 + jM[j, 1, 1] * a1 + jM[j, 1, 2] * a2
            lt2 = jM[j, 2, 3] + jM[j, 2, 0] * a0 + jM[j, 2, 1] * a1 + jM[j, 2, 2] * a2
        p = parents[j]
        if p < 0:
            for r in range(3):
                for c in range(3):
                    oR[j, r, c] = lR[r, c]
            op[j, 0], op[j, 1], op[j, 2] = lt0, lt1, lt2
        else:
            for r in range(3):
                for c in range(3):
                    oR[j, r, c] = (
                        oR[p, r, 0] * lR[0, c] + oR[p, r, 1] * lR[1, c] + oR[p, r, 2] * lR[2, c]
                    )
                op[j, r] = op[p, r] + oR[p, r, 0] * lt0 + oR[p, r, 1] * lt1 + oR[p, r, 2] * lt2


@_jit
def _frames(fjoint, fM, oR, op, fR, fp):
    """World placements of the listed frames: oMf = oMi[parent] * parent_M_frame."""
    for f in range(fjoint.shape[0]):
        j = fjoint[f]
        if j < 0:
            fR[f] = fM[f, :, :3]
            fp[f] = fM[f, :, 3]
            continue
        for r in range(3):
            for c in range(3):
                fR[f, r, c] = (
                    oR[j, r, 0] * fM[f, 0, c]
                    + oR[j, r, 1] * fM[f, 1, c]
                    + oR[j, r, 2] * fM[f, 2, c]
                )
            fp[f, r] = (
                op[j, r]
                + oR[j, r, 0] * fM[f, 0, 3]
                + oR[j, r, 1] * fM[f, 1, 3]
                + oR[j, r, 2] * fM[f, 2, 3]
            )


@_jit
def _log3(R, w):
    """Rotation vector of R into w; the angle, or -1 within _NEAR_PI of pi (not handled)."""
    a0, a1, a2 = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    s = 0.5 * math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    theta = math.atan2(s, c)
    if theta > math.pi - _NEAR_PI:
        return -1.0
    factor = 0.5 + theta * theta / 12.0 if theta < _SMALL_ANGLE else theta / (2.0 * s)
    w[0], w[1], w[2] = factor * a0, factor * a1, factor * a2
    return theta


@_jit
def _jlog3_apply(w, theta, x, out):
    """out = Jlog3(w) x: I + [w]x / 2 + (1/theta^2 - (1 + cos) / (2 theta sin)) [w]x^2."""
    if theta < _SMALL_ANGLE:
        k = 1.0 / 12.0 + theta * theta / 720.0
    else:
        k = 1.0 / (theta * theta) - (1.0 + math.cos(theta)) / (2.0 * theta * math.sin(theta))
    # [w]x x and [w]x^2 x = w (w.x) - theta^2 x
    c0 = w[1] * x[2] - w[2] * x[1]
    c1 = w[2] * x[0] - w[0] * x[2]
    c2 = w[0] * x[1] - w[1] * x[0]
    wx = w[0] * x[0] + w[1] * x[1] + w[2] * x[2]
    t2 = theta * theta
    out[0] = x[0] + 0.5 * c0 + k * (w[0] * wx - t2 * x[0])
    out[1] = x[1] + 0.5 * c1 + k * (w[1] * wx - t2 * x[1])
    out[2] = x[2] + 0.5 * c2 + k * (w[2] * wx - t2 * x[2])


@_jit
def _log6_linear(w, theta, p, out):
    """Linear part of log6: V(w)^-1 p = alpha p - [w]x p / 2 + beta w (w.p)."""
    if theta < _SMALL_ANGLE:
        t2 = theta * theta
        alpha = 1.0 - t2 / 12.0 - t2 * t2 / 720.0
        beta = 1.0 / 12.0 + t2 / 720.0
    else:
        # sin / (1 - cos) as cot(theta / 2): 1 - cos cancels (relative error eps / theta^2)
        cot = 1.0 / math.tan(0.5 * theta)
        alpha = 0.5 * theta * cot
        beta = 1.0 / (theta * theta) - cot / (2.0 * theta)
    wp = w[0] * p[0] + w[1] * p[1] + w[2] * p[2]
    out[0] = alpha * p[0] - 0.5 * (w[1] * p[2] - w[2] * p[1]) + beta * w[0] * wp
    out[1] = alpha * p[1] - 0.5 * (w[2] * p[0] - w[0] * p[2]) + beta * w[1] * wp
    out[2] = alpha * p[2] - 0.5 * (w[0] * p[1] - w[1] * p[0]) + beta * w[2] * wp


class _Scratch(NamedTuple):
    """Work arrays of :func:`_linearize` (:func:`_scratch`), joints and frames numbered as in
    :class:`KernelModel`.

    Attributes:
        oR, op: (nj, 3, 3), (nj, 3) [m] the joints' placements in the world.
        fR, fp: (nf, 3, 3), (nf, 3) [m] the frames' placements in the world.
        motion, lR, Rab: (3, 3) a joint's motion, a product, a closure's aRb.
        v3: (5, 3) five 3-vectors.
    """

    oR: np.ndarray
    op: np.ndarray
    fR: np.ndarray
    fp: np.ndarray
    motion: np.ndarray
    lR: np.ndarray
    Rab: np.ndarray
    v3: np.ndarray


@_jit
def _scratch(model):
    """Work arrays of :func:`_linearize` (allocated once per solve: a dozen small allocations
    cost as much as the forward kinematics)."""
    nj, nf = model.parents.shape[0], model.frame_joints.shape[0]
    return _Scratch(
        np.empty((nj, 3, 3)),
        np.empty((nj, 3)),
        np.empty((nf, 3, 3)),
        np.empty((nf, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((5, 3)),
    )


@_jit
def _linearize(q, want_jac, model, scratch, res, step_res, jac):
    """Closure residual at q into res (n_eq,), the residual the Newton steps use into
    step_res, and with want_jac its Jacobian (n_eq, nv) into jac; scratch from
    :func:`_scratch`. Returns the residual's inf-norm, or -1 when a closure rotation is too
    close to pi (FALLBACK)."""
    parents, jM, kind, axis, iq, fjoint, fM, ctype, crow, support = model
    oR, op, fR, fp, motion, lR, Rab, v3 = scratch
    pab, w, lin, ang, tmp = v3[0], v3[1], v3[2], v3[3], v3[4]
    nj = parents.shape[0]
    _forward(q, parents, jM, kind, axis, iq, oR, op, motion, lR)
    _frames(fjoint, fM, oR, op, fR, fp)
    err = 0.0
    for k in range(ctype.shape[0]):
        a, b, r0 = 2 * k, 2 * k + 1, crow[k]
        d0, d1, d2 = fp[b, 0] - fp[a, 0], fp[b, 1] - fp[a, 1], fp[b, 2] - fp[a, 2]
        for r in range(3):
            pab[r] = fR[a, 0, r] * d0 + fR[a, 1, r] * d1 + fR[a, 2, r] * d2
            for c in range(3):
                Rab[r, c] = (
                    fR[a, 0, r] * fR[b, 0, c]
                    + fR[a, 1, r] * fR[b, 1, c]
                    + (fR[a, 2, r] * fR[b, 2, c])
                )
        theta = 0.0
        if ctype[k] == CODE_6D:
            theta = _log3(Rab, w)
            if theta < 0.0:
                return -1.0
            _log6_linear(w, theta, pab, tmp)
            for r in range(3):
                res[r0 + r], res[r0 + 3 + r] = tmp[r], w[r]
                step_res[r0 + r], step_res[r0 + 3 + r] = pab[r], w[r]
            dim = 6
        elif ctype[k] == CODE_3D:
            for r in range(3):
                res[r0 + r] = step_res[r0 + r] = pab[r]
            dim = 3
        else:
            for r in range(3):
                res[r0 + r] = step_res[r0 + r] = pab[r]
            res[r0 + 3] = step_res[r0 + 3] = Rab[0, 2]
            res[r0 + 4] = step_res[r0 + 4] = Rab[1, 2]
            dim = 5
        for r in range(dim):
            err = max(err, abs(res[r0 + r]))
        if not want_jac:
            continue
        for j in range(nj):
            jac[r0 : r0 + dim, iq[j]] = 0.0
            sgn = support[k, j]
            if sgn == 0.0:
                continue
            # the joint's WORLD motion (v at the world origin, w), then Ad(bMo) of it
            for r in range(3):
                tmp[r] = sgn * (
                    oR[j, r, 0] * axis[j, 0] + oR[j, r, 1] * axis[j, 1] + oR[j, r, 2] * axis[j, 2]
                )
            if kind[j] == REVOLUTE:
                wv = tmp
                v0 = op[j, 1] * wv[2] - op[j, 2] * wv[1]
                v1 = op[j, 2] * wv[0] - op[j, 0] * wv[2]
                v2 = op[j, 0] * wv[1] - op[j, 1] * wv[0]
                w0, w1, w2 = wv[0], wv[1], wv[2]
            else:
                v0, v1, v2 = tmp[0], tmp[1], tmp[2]
                w0 = w1 = w2 = 0.0
            # v - p_b x w, then both rotated by R_b^T
            u0 = v0 - (fp[b, 1] * w2 - fp[b, 2] * w1)
            u1 = v1 - (fp[b, 2] * w0 - fp[b, 0] * w2)
            u2 = v2 - (fp[b, 0] * w1 - fp[b, 1] * w0)
            for r in range(3):
                lin[r] = fR[b, 0, r] * u0 + fR[b, 1, r] * u1 + fR[b, 2, r] * u2
                ang[r] = fR[b, 0, r] * w0 + fR[b, 1, r] * w1 + fR[b, 2, r] * w2
            # _closure_rows and the joint twist inline: measured on the 3-PRRU, calling them (or
            # _relative for aMb, or a per-closure D matrix from _closure_rows) takes a
            # linearisation from 1.4 to 2.6-2.9 us
            col = iq[j]
            for r in range(3):  # translation rows: R_ab v (every type)
                jac[r0 + r, col] = Rab[r, 0] * lin[0] + Rab[r, 1] * lin[1] + Rab[r, 2] * lin[2]
            if ctype[k] == CODE_6D:
                _jlog3_apply(w, theta, ang, tmp)
                jac[r0 + 3, col], jac[r0 + 4, col], jac[r0 + 5, col] = tmp[0], tmp[1], tmp[2]
            elif ctype[k] == CODE_REVOLUTE:
                jac[r0 + 3, col] = -Rab[0, 1] * ang[0] + Rab[0, 0] * ang[1]
                jac[r0 + 4, col] = -Rab[1, 1] * ang[0] + Rab[1, 0] * ang[1]
    return err


@_jit
def _closure_rows(code, Rab, w, theta, lin, ang, tmp, out, r0, col):
    """out[r0 : r0 + dim, col] = the Newton residual's derivative applied to a right
    perturbation (lin, ang) of aMb (frame_b's local twist): translation rows R_ab lin (every
    type), then Jlog3(R_ab) ang (6-D) or the two axis rows (revolute)."""
    for r in range(3):
        out[r0 + r, col] = Rab[r, 0] * lin[0] + Rab[r, 1] * lin[1] + Rab[r, 2] * lin[2]
    if code == CODE_6D:
        _jlog3_apply(w, theta, ang, tmp)
        out[r0 + 3, col], out[r0 + 4, col], out[r0 + 5, col] = tmp[0], tmp[1], tmp[2]
    elif code == CODE_REVOLUTE:
        out[r0 + 3, col] = -Rab[0, 1] * ang[0] + Rab[0, 0] * ang[1]
        out[r0 + 4, col] = -Rab[1, 1] * ang[0] + Rab[1, 0] * ang[1]


@_jit
def _lu_factor(A, lu, piv):
    """LU with partial pivoting (full row swaps, as LAPACK) of square A into lu and piv; the
    sign of det(A), 0 at a zero pivot (then lu is incomplete)."""
    n = A.shape[0]
    lu[:, :] = A
    sign = 1.0
    for k in range(n):
        p, big = k, abs(lu[k, k])
        for r in range(k + 1, n):
            if abs(lu[r, k]) > big:
                p, big = r, abs(lu[r, k])
        piv[k] = p
        if big == 0.0:
            return 0.0
        if p != k:
            for c in range(n):
                lu[k, c], lu[p, c] = lu[p, c], lu[k, c]
            sign = -sign
        if lu[k, k] < 0.0:
            sign = -sign
        inv = 1.0 / lu[k, k]
        for r in range(k + 1, n):
            f = lu[r, k] * inv
            lu[r, k] = f
            if f != 0.0:
                for c in range(k + 1, n):
                    lu[r, c] -= f * lu[k, c]
    return sign


@_jit
def _lu_solve(lu, piv, b, x):
    """x = A^-1 b from :func:`lu_factor`'s factors."""
    n = lu.shape[0]
    x[:] = b
    for k in range(n):  # the row swaps first: the factors' L is in the final row order
        p = piv[k]
        if p != k:
            x[k], x[p] = x[p], x[k]
    for k in range(n):
        for r in range(k + 1, n):
            x[r] -= lu[r, k] * x[k]
    for k in range(n - 1, -1, -1):
        acc = x[k]
        for c in range(k + 1, n):
            acc -= lu[k, c] * x[c]
        x[k] = acc / lu[k, k]


@_jit
def _cholesky(A, L, rtol):
    """Cholesky factor of symmetric A into L (lower); False when a pivot falls below rtol
    times A's largest diagonal element (the normal equations of a poorly conditioned J)."""
    n = A.shape[0]
    floor = rtol * np.max(np.diag(A))
    for k in range(n):
        d = A[k, k]
        for c in range(k):
            d -= L[k, c] * L[k, c]
        if not d > floor:
            return False
        L[k, k] = math.sqrt(d)
        for r in range(k + 1, n):
            acc = A[r, k]
            for c in range(k):
                acc -= L[r, c] * L[k, c]
            L[r, k] = acc / L[k, k]
    return True


@_jit
def _gram(A):
    """A^T A (loops: numba's product of a transposed view is a slow non-contiguous one)."""
    m, n = A.shape
    out = np.zeros((n, n))
    for r in range(n):
        for c in range(r + 1):
            acc = 0.0
            for k in range(m):
                acc += A[k, r] * A[k, c]
            out[r, c] = out[c, r] = acc
    return out


@_jit
def _factorize(jac, pas, Wt, V, rtol, Jp, lu, piv, pinv):
    """Factors of the passive closure Jacobian J_p = jac[:, pas].

    Square: LU (mode LU) unless a pivot is zero. Overconstrained (Wt = W^T and V with rows):
    the Cholesky factor of J_p^T J_p into lu (mode NORMAL) while J_p is well conditioned
    (:data:`_NORMAL_RTOL`): J_p then has full column rank and the least-squares step is
    unique, the minimum-norm one. Otherwise the truncated pseudo-inverse into pinv (mode
    PINV; rank cut at rtol of the largest singular value, as the Python solver). Returns
    (assembly-mode sign, mode): det(J_p)'s sign, or for an overconstrained system that of
    det(W^T J_p V); 0 when singular.
    """
    for c in range(pas.shape[0]):
        Jp[:, c] = jac[:, pas[c]]
    if Wt.shape[0] == 0:
        sign = _lu_factor(Jp, lu, piv)
        if sign != 0.0:
            return sign, MODE_LU
    elif _cholesky(_gram(Jp), lu, _NORMAL_RTOL):
        reduced = Wt @ Jp @ V
        sign = _lu_factor(reduced, np.empty_like(reduced), np.empty(reduced.shape[0], np.int64))
        return sign, MODE_NORMAL
    U, s, Vt = np.linalg.svd(Jp, full_matrices=False)
    rank = _numeric_rank(s, rtol)
    pinv[:, :] = np.ascontiguousarray(Vt[:rank].T / s[:rank]) @ np.ascontiguousarray(U[:, :rank].T)
    if Wt.shape[0] == 0 or rank < Wt.shape[0]:
        return 0.0, MODE_PINV
    reduced = Wt @ Jp @ V
    return _lu_factor(
        reduced, np.empty_like(reduced), np.empty(reduced.shape[0], np.int64)
    ), MODE_PINV


@_jit
def _own_basis(Jp, mode, rtol):
    """(W^T, V) of an overconstrained system's assembly mode relative to the configuration whose
    passive closure Jacobian is Jp: ``Jp^T`` and the identity when Jp has full column rank (the
    Cholesky factors exist: mode NORMAL), else the transposed range and the row space of its
    truncated SVD. ``det(W^T J V)`` is then positive at Jp itself and keeps its sign along a
    path while J_p keeps its rank and its range turns by less than 90 degrees from Jp's (home's
    bases do not: a Delta's range turns past 90 degrees from home's with +-2.4 rad actuators)."""
    if mode == MODE_NORMAL:
        return np.ascontiguousarray(Jp.T), np.eye(Jp.shape[1])
    U, s, Vt = np.linalg.svd(Jp, full_matrices=False)
    rank = _numeric_rank(s, rtol)
    return np.ascontiguousarray(U[:, :rank].T), np.ascontiguousarray(Vt[:rank].T)


@_jit
def _apply(mode, Jp, lu, piv, pinv, r, out):
    """The Newton step of residual r (the step is its negative) from :func:`factorize`."""
    if mode == MODE_LU:
        _lu_solve(lu, piv, r, out)
    elif mode == MODE_NORMAL:  # L L^T x = J_p^T r
        n = out.shape[0]
        for c in range(n):
            acc = 0.0
            for k in range(r.shape[0]):
                acc += Jp[k, c] * r[k]
            out[c] = acc
        for k in range(n):
            acc = out[k]
            for c in range(k):
                acc -= lu[k, c] * out[c]
            out[k] = acc / lu[k, k]
        for k in range(n - 1, -1, -1):
            acc = out[k]
            for c in range(k + 1, n):
                acc -= lu[c, k] * out[c]
            out[k] = acc / lu[k, k]
    else:
        out[:] = pinv @ r


@_jit
def _recall(cache, q, res, sres, jac):
    """Copy the linearisation cached at exactly q (bit for bit) into res, sres, jac; its
    residual inf-norm, or -2 when none is cached there (cache: a :class:`_Cache`)."""
    for slot in range(2):
        if cache.valid[slot] and np.array_equal(cache.q[slot], q):
            res[:] = cache.res[slot]
            sres[:] = cache.sres[slot]
            jac[:, :] = cache.jac[slot]
            return np.max(np.abs(res))
    return -2.0


@_jit
def _remember(cache, slot, q, res, sres, jac):
    cache.q[slot] = q
    cache.res[slot] = res
    cache.sres[slot] = sres
    cache.jac[slot] = jac
    cache.valid[slot] = 1


@_jit
def _newton(guess, target, tol, max_iter, model, act, pas, Wt, V, n_eq, limits, cache):
    """Close the loops from guess with its actuated coordinates moved to target.

    The rules of ``kinematics._closure.newton_closure``: a first-order predictor from the
    guess's linearisation (kept when it lowers the residual below the linear estimate's), then
    Newton with fresh factors at every point, steps clipped to limits[0] (inf-norm),
    backtracking by halving (limits[3] times at most). The sign returned is that of the last factors
    (those of the step that reached the solution, one short step away), as in Python; for an
    overconstrained system the guess's sign (with the bases Wt, V of home) times the sign of the
    last factors relative to the guess's own (:func:`_own_basis`): a branch change is decided
    between the two ends of the solve, never against home's range, which the pose may turn.
    limits = (largest Newton step, longest predictor step (2-norm), rank threshold, most
    halvings): the :class:`~prru_pin.kinematics.NewtonPolicy` (:func:`_limits`). Returns
    (q, log6 residual inf-norm, iterations, sign at the guess, sign at q, status). cache: see
    :func:`_recall`.
    """
    max_step, max_pred, rtol, max_halvings = limits[0], limits[1], limits[2], limits[3]
    nv, n_pas = guess.shape[0], pas.shape[0]
    res, sres, jac = np.empty(n_eq), np.empty(n_eq), np.empty((n_eq, nv))
    Jp, pinv = np.empty((n_eq, n_pas)), np.empty((n_pas, n_eq))
    lu, piv = np.empty((n_pas, n_pas)), np.empty(n_pas, np.int64)
    step = np.empty(n_pas)
    scratch = _scratch(model)
    q = guess.copy()
    # a warm start from the last solution, or a solve from home, finds its start linearised
    err = _recall(cache, q, res, sres, jac)
    if err == -2.0:
        err = _linearize(q, True, model, scratch, res, sres, jac)
        if not err >= 0.0:
            return q, err, 0, 0.0, 0.0, FALLBACK
        _remember(cache, 1, q, res, sres, jac)
    merit = np.max(np.abs(sres))  # steps are accepted on the residual they are Newton steps of
    sign0, mode = _factorize(jac, pas, Wt, V, rtol, Jp, lu, piv, pinv)
    sign, it, moved, scale = sign0, 0, False, 1.0
    if Wt.shape[0] > 0 and sign0 != 0.0:  # later signs relative to the guess's own J_p
        Wt, V = _own_basis(Jp, mode, rtol)
        sign, scale = 1.0, sign0
    for i in range(act.shape[0]):
        moved = moved or target[i] != q[act[i]]
        q[act[i]] = target[i]
    if moved:
        res_lin = sres.copy()
        for i in range(act.shape[0]):
            da = target[i] - guess[act[i]]
            for r in range(n_eq):
                res_lin[r] += jac[r, act[i]] * da
        _apply(mode, Jp, lu, piv, pinv, res_lin, step)
        accepted = False
        if step.dot(step) <= max_pred * max_pred:  # also refuses a nan step
            q_pred = q.copy()
            for c in range(n_pas):
                q_pred[pas[c]] -= step[c]
            err_pred = _linearize(q_pred, True, model, scratch, res, sres, jac)
            if not err_pred >= 0.0:
                return q, err_pred, it, sign0, 0.0, FALLBACK
            merit_pred = np.max(np.abs(sres))
            if merit_pred < np.max(np.abs(res_lin)):
                q, err, merit, it, accepted = q_pred, err_pred, merit_pred, 1, True
        if not accepted:
            err = _linearize(q, True, model, scratch, res, sres, jac)
            if not err >= 0.0:
                return q, err, it, sign0, 0.0, FALLBACK
            merit = np.max(np.abs(sres))
        if err > tol:  # else the guess's factors are the last ones (as the Python solver's)
            sign, mode = _factorize(jac, pas, Wt, V, rtol, Jp, lu, piv, pinv)
    while err > tol and it < max_iter:
        it += 1
        _apply(mode, Jp, lu, piv, pinv, sres, step)
        norm = np.max(np.abs(step))
        if not math.isfinite(norm):
            break
        if norm > max_step:
            step *= max_step / norm
        q_new = q.copy()
        for c in range(n_pas):
            q_new[pas[c]] -= step[c]
        err_new = _linearize(q_new, True, model, scratch, res, sres, jac)
        merit_new = np.max(np.abs(sres))
        halvings = 0
        while err_new >= 0.0 and not merit_new < merit and halvings < max_halvings:
            halvings += 1
            step *= 0.5
            for c in range(n_pas):
                q_new[pas[c]] = q[pas[c]] - step[c]
            err_new = _linearize(q_new, True, model, scratch, res, sres, jac)
            merit_new = np.max(np.abs(sres))
        if not err_new >= 0.0:
            return q, err, it, sign0, scale * sign, FALLBACK
        if not merit_new < merit:  # no decrease along the step: the solve failed at q
            break
        q, err, merit = q_new, err_new, merit_new
        if err > tol:  # at a solution, the sign is that of the factors of its last step
            sign, mode = _factorize(jac, pas, Wt, V, rtol, Jp, lu, piv, pinv)
    if err <= tol:  # res, sres and jac are q's: the start of a warm solve from it
        _remember(cache, 0, q, res, sres, jac)
    return q, err, it, sign0, scale * sign, OK


@_jit
def _dim(code):
    return 6 if code == CODE_6D else (3 if code == CODE_3D else 5)


@_jit
def _adjoint(R, p, out):
    """out (6, 6) = Ad(M) of M = (R, p), linear rows first: [[R, [p]x R], [0, R]]."""
    out[:, :] = 0.0
    for r in range(3):
        for c in range(3):
            out[r, c] = R[r, c]
            out[3 + r, 3 + c] = R[r, c]
    for c in range(3):
        out[0, 3 + c] = p[1] * R[2, c] - p[2] * R[1, c]
        out[1, 3 + c] = p[2] * R[0, c] - p[0] * R[2, c]
        out[2, 3 + c] = p[0] * R[1, c] - p[1] * R[0, c]


@_jit
def _relative(fR, fp, f, BR, Bp, R, p):
    """(R, p) of fMB = oMf^-1 oMB, for frame f (fR[f], fp[f]) and a world placement (BR, Bp)."""
    d0, d1, d2 = Bp[0] - fp[f, 0], Bp[1] - fp[f, 1], Bp[2] - fp[f, 2]
    for r in range(3):
        p[r] = fR[f, 0, r] * d0 + fR[f, 1, r] * d1 + fR[f, 2, r] * d2
        for c in range(3):
            R[r, c] = fR[f, 0, r] * BR[0, c] + fR[f, 1, r] * BR[1, c] + fR[f, 2, r] * BR[2, c]


@_jit
def _placements_before_motion(q, kind, axis, iq, oR, op, BR, Bp, motion):
    """oMB_j = oMi_j exp(-S_j q_j): each joint's placement in the world without its motion (the
    frame its placement error twist acts in)."""
    for j in range(kind.shape[0]):
        if kind[j] == REVOLUTE:
            _rodrigues(axis[j], -q[iq[j]], motion)
            for r in range(3):
                for c in range(3):
                    BR[j, r, c] = (
                        oR[j, r, 0] * motion[0, c]
                        + oR[j, r, 1] * motion[1, c]
                        + oR[j, r, 2] * motion[2, c]
                    )
                Bp[j, r] = op[j, r]
        else:
            x = q[iq[j]]
            for r in range(3):
                for c in range(3):
                    BR[j, r, c] = oR[j, r, c]
                s = oR[j, r, 0] * axis[j, 0] + oR[j, r, 1] * axis[j, 1] + oR[j, r, 2] * axis[j, 2]
                Bp[j, r] = op[j, r] - x * s


@_jit
def _product_into(D, Ad, scale, dim, out, r0, c0):
    """out[r0 : r0 + dim, c0 : c0 + 6] = scale D[:dim] Ad (D (6, 6), Ad (6, 6))."""
    for r in range(dim):
        for c in range(6):
            acc = 0.0
            for i in range(6):
                acc += D[r, i] * Ad[i, c]
            out[r0 + r, c0 + c] = scale * acc


@_jit
def _closure_parameter_jacobian(model, cols, scratch, BR, Bp, Gp):
    """G_p (n_eq, n_local): the Newton residual's derivative with respect to the blocks' local
    twists, from the frames in scratch: per closure D (s_b - s_a) Ad(bMB_j) on the joint blocks,
    D on frame_b's block, -D Ad(bMa) on frame_a's. False at a rotation near pi."""
    parents, ctype, crow, support = model.parents, model.codes, model.rows, model.support
    fR, fp = scratch.fR, scratch.fp
    K, nj = ctype.shape[0], parents.shape[0]
    R, p, Ad = np.empty((3, 3)), np.empty(3), np.empty((6, 6))
    Rab, pab, w = np.empty((3, 3)), np.empty(3), np.empty(3)
    lin, ang, tmp = np.empty(3), np.empty(3), np.empty(3)
    Gp[:, :] = 0.0
    D = np.empty((6, 6))
    for k in range(K):
        a, b, r0, dim = 2 * k, 2 * k + 1, crow[k], _dim(ctype[k])
        _relative(fR, fp, a, fR[b], fp[b], Rab, pab)
        theta = _log3(Rab, w) if ctype[k] == CODE_6D else 0.0
        if theta < 0.0:
            return False
        for c in range(6):  # D (dim, 6): the residual's derivative, column by column
            for r in range(3):
                lin[r] = 1.0 if r == c else 0.0
                ang[r] = 1.0 if r + 3 == c else 0.0
            _closure_rows(ctype[k], Rab, w, theta, lin, ang, tmp, D, 0, c)
        Gp[r0 : r0 + dim, cols[1 + k] : cols[1 + k] + 6] = D[:dim]
        for j in range(nj):
            sgn = support[k, j]
            if sgn == 0.0:
                continue
            _relative(fR, fp, b, BR[j], Bp[j], R, p)
            _adjoint(R, p, Ad)
            _product_into(D, Ad, sgn, dim, Gp, r0, 6 * j)
        a_start = cols[1 + K + k]
        if a_start >= 0:
            _relative(fR, fp, b, fR[a], fp[a], R, p)  # bMa
            _adjoint(R, p, Ad)
            _product_into(D, Ad, -1.0, dim, Gp, r0, a_start)
    return True


@_jit
def _local_twist_jacobian(q, model, cols, pas, scratch, out):
    """error_model.local_twist_jacobian for a square closure system at an assembled q: out
    (6, n_local) = d(local twist of the measured frame) / d(the blocks' local twists), joint
    blocks first, cols = (n_local, frame_b's first column per closure, frame_a's or -1).
    Returns OK, or FALLBACK (a rotation near pi, a singular closure Jacobian)."""
    parents, kind, axis, iq = model.parents, model.kinds, model.axes, model.idx_q
    fjoint, ctype, crow = model.frame_joints, model.codes, model.rows
    n_local, K, nv, nj = cols[0], ctype.shape[0], q.shape[0], parents.shape[0]
    n_eq, n_pas = crow[K - 1] + _dim(ctype[K - 1]), pas.shape[0]
    res, sres, jac = np.empty(n_eq), np.empty(n_eq), np.empty((n_eq, nv))
    if n_eq != n_pas or not _linearize(q, True, model, scratch, res, sres, jac) >= 0.0:
        return FALLBACK
    oR, op, fR, fp = scratch.oR, scratch.op, scratch.fR, scratch.fp
    BR, Bp = np.empty((nj, 3, 3)), np.empty((nj, 3))
    _placements_before_motion(q, kind, axis, iq, oR, op, BR, Bp, scratch.motion)
    Gp = np.empty((n_eq, n_local))
    if not _closure_parameter_jacobian(model, cols, scratch, BR, Bp, Gp):
        return FALLBACK
    # the measured frame: its regressor Ad(mMB_j) and its LOCAL Jacobian on the passive joints
    m = fjoint.shape[0] - 1
    R, p, Ad = np.empty((3, 3)), np.empty(3), np.empty((6, 6))
    moves = np.zeros(nj, np.bool_)
    out[:, :] = 0.0
    j = fjoint[m]
    while j >= 0:
        moves[j] = True
        _relative(fR, fp, m, BR[j], Bp[j], R, p)
        _adjoint(R, p, Ad)
        out[:, 6 * j : 6 * j + 6] = Ad
        j = parents[j]
    for r in range(6):
        out[r, n_local - 6 + r] = 1.0
    Jm = np.zeros((6, n_pas))
    for c in range(n_pas):
        j = pas[c]  # one coordinate per joint, in joint order
        if not moves[j]:
            continue
        w = oR[j] @ axis[j]
        v = np.cross(op[j], w) if kind[j] == REVOLUTE else w
        if kind[j] != REVOLUTE:
            w = np.zeros(3)
        u = v - np.cross(fp[m], w)
        for r in range(3):
            Jm[r, c] = fR[m, 0, r] * u[0] + fR[m, 1, r] * u[1] + fR[m, 2, r] * u[2]
            Jm[3 + r, c] = fR[m, 0, r] * w[0] + fR[m, 1, r] * w[1] + fR[m, 2, r] * w[2]
    # implicit function theorem: out -= Jm G_pas^-1 G_p, the 6 rows X = Jm G_pas^-1 solved
    # from G_pas^T X^T = Jm^T
    GT = np.empty((n_pas, n_eq))
    for r in range(n_eq):
        for c in range(n_pas):
            GT[c, r] = jac[r, pas[c]]
    lu, piv = np.empty((n_pas, n_pas)), np.empty(n_pas, np.int64)
    if _lu_factor(GT, lu, piv) == 0.0:
        return FALLBACK
    x = np.empty(n_eq)
    for r in range(6):
        _lu_solve(lu, piv, Jm[r], x)
        for c in range(n_local):
            acc = 0.0
            for i in range(n_eq):
                acc += x[i] * Gp[i, c]
            out[r, c] -= acc
    return OK


@_jit
def _local_twist_jacobians(Q, arrays, cols, pas, out):
    """:func:`_local_twist_jacobian` of each row of Q (m, nv) into out (6 m, n_local); the index
    of the first row left to Python, or -1. arrays: a :class:`KernelModel`'s as a plain tuple
    (see :func:`_newton_entry`)."""
    model = KernelModel(*arrays)
    scratch = _scratch(model)
    for k in range(Q.shape[0]):
        if _local_twist_jacobian(Q[k], model, cols, pas, scratch, out[6 * k : 6 * k + 6]) != OK:
            return k
    return -1


@_jit
def _measured_pose(q, model, scratch, R, p):
    """The measured frame's placement in the world at q (the last frame of the model's list)
    into R (3, 3) and p (3,)."""
    m, s = model, scratch
    _forward(q, m.parents, m.placements, m.kinds, m.axes, m.idx_q, s.oR, s.op, s.motion, s.lR)
    _frames(m.frame_joints, m.frame_placements, s.oR, s.op, s.fR, s.fp)
    last = m.frame_joints.shape[0] - 1
    R[:, :] = s.fR[last]
    p[:] = s.fp[last]


@_jit
def _moves(target, q, act, reach):
    """Largest actuator move from q to target in units of ``reach`` (n_act,) [m or rad]."""
    d = 0.0
    for i in range(act.shape[0]):
        d = max(d, abs(target[i] - q[act[i]]) / reach[i])
    return d


@_jit
def _newton_entry(guess, target, tol, max_iter, arrays, act, pas, Wt, V, n_eq, limits, cached):
    """:func:`_newton` called from Python: the model and the cache come as plain tuples of
    arrays and are named here (numba types a named tuple argument at every call in Python, a
    plain one in C: ~2 us a call, a tenth of a warm forward kinematics)."""
    model, cache = KernelModel(*arrays), _Cache(*cached)
    return _newton(guess, target, tol, max_iter, model, act, pas, Wt, V, n_eq, limits, cache)


@_jit
def _newton_rows(
    targets, guesses, chain, home, reach, tol, max_iter, arrays, act, pas, Wt, V, n_eq, lim, cached
):
    """:func:`_newton` for each row of targets (m, n_act): from guesses[k], or with chain from
    the last solved row's solution within ``reach``, else from it or home, whichever is nearer
    (:func:`_moves`).

    A start other than home is taken only within ``reach`` (n_act,) of the row's actuators
    (farther, Newton may land on another solution with the same sign: the row is left to the
    caller's path following, as a row that does not close to tol on its start's assembly mode).
    Returns the fields of :class:`RowSolutions`: the solutions and the measured frame's
    placements of the solved rows. arrays, cached: plain tuples (see :func:`_newton_entry`).
    """
    model, cache = KernelModel(*arrays), _Cache(*cached)
    m, nv = targets.shape[0], home.shape[0]
    Q, errs = np.empty((m, nv)), np.full(m, np.inf)
    its, solved = np.zeros(m, np.int64), np.zeros(m, np.int64)
    R, p = np.empty((m, 3, 3)), np.empty((m, 3))
    scratch = _scratch(model)
    last = -1
    for k in range(m):
        guess, from_home = home, True
        if not chain:
            guess = guesses[k]
            from_home = np.array_equal(guess, home)
        elif last >= 0:
            moves = _moves(targets[k], Q[last], act, reach)
            if moves <= 1.0 or moves < _moves(targets[k], home, act, reach):
                guess, from_home = Q[last], False
        if not from_home and _moves(targets[k], guess, act, reach) > 1.0:
            continue
        q, err, it, sign0, sign, status = _newton(
            guess, targets[k], tol, max_iter, model, act, pas, Wt, V, n_eq, lim, cache
        )
        if status != OK or not err <= tol or sign0 != sign:
            continue
        Q[k], errs[k], its[k], solved[k] = q, err, it, 1
        _measured_pose(q, model, scratch, R[k], p[k])
        last = k
    return Q, errs, its, solved, R, p


class RowSolutions(NamedTuple):
    """The compiled solves of many rows (:meth:`CompiledClosure.solve_rows`), m rows.

    Attributes:
        q: (m, nv) [m or rad] the solutions (unset where not solved).
        err: (m,) [m and rad] their closure residuals' inf-norms (inf where not solved).
        iterations: (m,) int64 Newton iterations of each solve.
        solved: (m,) int64 1 for a row closed to the tolerance on its start's assembly mode.
        oR, op: (m, 3, 3), (m, 3) [m] the measured frame's placement in the world at each
            solved row.
    """

    q: np.ndarray
    err: np.ndarray
    iterations: np.ndarray
    solved: np.ndarray
    oR: np.ndarray
    op: np.ndarray


class KernelLinearization(NamedTuple):
    """The closure system at a configuration as the compiled solver sees it
    (:meth:`CompiledClosure.linearize`).

    Attributes:
        residual: (n_eq,) [m and rad] the closure residual (``log6`` for a 6-D closure).
        step_residual: (n_eq,) [m and rad] the residual the Newton steps solve (module doc).
        jacobian: (n_eq, nv) [per m or rad] the Jacobian of ``step_residual``.
    """

    residual: np.ndarray
    step_residual: np.ndarray
    jacobian: np.ndarray


class CompiledClosure:
    """One model's closure system as the compiled solver's arrays (a :class:`KernelModel`,
    built by :func:`compile_closures`).

    Attributes:
        n_eq: closure equations; nv: velocity coordinates (= nq).
    """

    __slots__ = ("_act", "_arrays", "_pas", "_solver", "n_eq", "nv")

    def __init__(
        self,
        arrays: KernelModel,
        act: np.ndarray,
        pas: np.ndarray,
        basis: tuple[np.ndarray, np.ndarray],
        n_eq: int,
        limits: np.ndarray,
    ) -> None:
        self._arrays = arrays
        self._act = np.ascontiguousarray(act, dtype=np.int64)
        self._pas = np.ascontiguousarray(pas, dtype=np.int64)
        self.n_eq, self.nv = int(n_eq), int(arrays.idx_q.shape[0])
        # linearisations kept between solves (the model never changes: they cannot go stale)
        cache = _Cache(
            np.zeros((2, self.nv)),
            np.zeros((2, self.n_eq)),
            np.zeros((2, self.n_eq)),
            np.zeros((2, self.n_eq, self.nv)),
            np.zeros(2, dtype=np.int64),
        )
        # the compiled solves' arguments after (guess or targets, ..., tol, max_iter): (arrays,
        # act, pas, Wt, V, n_eq, limits, cache), the named tuples as plain ones (_newton_entry)
        self._solver = (
            tuple(arrays),
            self._act,
            self._pas,
            *basis,
            self.n_eq,
            limits,
            tuple(cache),
        )

    def newton(
        self, guess: np.ndarray, target: np.ndarray, tol: float, max_iter: int
    ) -> ClosureSolve | None:
        """The closure solve of ``kinematics._closure.newton_closure`` (same arguments and
        return), or None for a case left to the Python solver (:data:`FALLBACK`)."""
        q, err, it, sign0, sign, status = _newton_entry(guess, target, tol, max_iter, *self._solver)
        return None if status != OK else new_result(ClosureSolve, (q, err, it, sign0, sign))

    def solve_rows(
        self,
        targets: np.ndarray,
        guesses: np.ndarray,
        home: np.ndarray,
        reach: np.ndarray,
        tol: float,
        max_iter: int,
    ) -> RowSolutions:
        """:meth:`newton` for many rows in one call (see ``_newton_rows``): targets (m, n_act),
        guesses (m, nv), or (0, nv) for a chain (each row from home (nv,) or the last solved
        row); reach (n_act,) [m or rad]."""
        n_act = len(self._act)
        if (
            guesses.shape not in ((0, self.nv), (len(targets), self.nv))
            or targets.shape != (len(targets), n_act)
            or home.shape != (self.nv,)
            or reach.shape != (n_act,)
        ):
            # the compiled loop does not check its indices: a wrong shape must not reach it
            raise InvalidValueError(
                "batch shapes",
                (targets.shape, guesses.shape, home.shape, reach.shape),
                f"targets (m, {n_act}), guesses (m or 0, {self.nv}), home ({self.nv},) and "
                f"reach ({n_act},)",
            )
        chain = len(guesses) == 0 < len(targets)
        args = (np.ascontiguousarray(home, dtype=float), np.ascontiguousarray(reach, dtype=float))
        return RowSolutions(
            *_newton_rows(targets, guesses, chain, *args, tol, max_iter, *self._solver)
        )

    def local_twist_jacobians(
        self, Q: np.ndarray, n_local: int, closure_columns: tuple[tuple[int, int | None], ...]
    ) -> np.ndarray | None:
        """error_model.local_twist_jacobian of each assembled row of Q (m, nv) stacked:
        (6 m, n_local), or None where it leaves a row to Python (an overconstrained system, a
        singular closure Jacobian, a rotation near pi). closure_columns: the error model's
        (frame_b's first column, frame_a's or None) per closure."""
        if Q.ndim != 2 or Q.shape[1] != self.nv or len(closure_columns) != len(self._arrays.codes):
            raise InvalidValueError("configurations", Q.shape, f"(m, {self.nv})")
        cols = np.array(
            [n_local]
            + [b for b, _ in closure_columns]
            + [-1 if a is None else a for _, a in closure_columns],
            dtype=np.int64,
        )
        out = np.empty((6 * len(Q), n_local))
        Q = np.ascontiguousarray(Q, dtype=float)
        arrays = self._solver[0]  # plain: see _newton_entry
        return out if _local_twist_jacobians(Q, arrays, cols, self._pas, out) < 0 else None

    def measured_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(rotation (3, 3), translation (3,) [m]) of the measured frame in the world at q."""
        R, p = np.empty((3, 3)), np.empty(3)
        q = np.ascontiguousarray(q, dtype=float)
        _measured_pose(q, self._arrays, _scratch(self._arrays), R, p)
        return R, p

    def linearize(self, q: np.ndarray) -> KernelLinearization | None:
        """The closure system at q (nv,) [m or rad], or None when a closure rotation is near
        pi."""
        res, step_res, jac = (
            np.empty(self.n_eq),
            np.empty(self.n_eq),
            np.empty((self.n_eq, self.nv)),
        )
        q = np.ascontiguousarray(q, dtype=float)
        err = _linearize(q, True, self._arrays, _scratch(self._arrays), res, step_res, jac)
        return KernelLinearization(res, step_res, jac) if err >= 0.0 else None


def newton_jacobian_factor(closure: LoopClosure, aMb: pin.SE3) -> np.ndarray:
    """(dim, 6) derivative of the residual that the compiled Newton steps use, for a right
    perturbation (local twist of frame_b, linear first) of ``aMb`` (a pin.SE3): a 6-D closure's
    ``r6 = [p_ab, log3(R_ab)]`` has ``[[R_ab, 0], [0, Jlog3(R_ab)]]``; the other types use their
    own residual and ``closure.jacobian``. Computed with Pinocchio, as the reference of the
    compiled Jacobian (the build check in kinematics, and the tests)."""
    if type(closure) is Closure6D:
        D = np.zeros((6, 6))
        D[:3, :3] = aMb.rotation
        D[3:, 3:] = pin.Jlog3(aMb.rotation)
        return D
    return closure.jacobian(aMb)


def _placement(M: pin.SE3) -> np.ndarray:
    """(3, 4) [R | p] of a pin.SE3."""
    return np.hstack([M.rotation, M.translation[:, None]])


def compile_closures(
    clm: ClosedLoopModel,
    support: np.ndarray,
    basis: tuple[np.ndarray, np.ndarray] | None,
    policy: NewtonPolicy,
) -> CompiledClosure | None:
    """The compiled solver of a model's closures, or None where it does not apply (numba missing,
    no closures, a joint of more than one coordinate, a closure type it does not implement).

    Args:
        clm: the model.
        support: (n_closures, nv) +1 on the coordinates that move frame_b only, -1 on those that
            move frame_a only, else 0.
        basis: None for a square closure system, else (W (n_eq, r), V (n_pas, r)): the reference
            bases of the overconstrained system's assembly mode.
        policy: the Newton policy the compiled solves follow (its step limits, rank threshold
            and halvings; tolerance and iterations come with each solve).
    """
    model = clm.model
    if not available() or not clm.closures or model.nq != model.nv or model.nq != model.njoints - 1:
        return None
    if any(type(c) not in _CLOSURE_CODES for c in clm.closures):
        return None
    # the model's vectors read once: each attribute access copies the whole vector
    joint_models, names = list(model.joints)[1:], list(model.names)[1:]
    if any(jm.nq != 1 or jm.idx_q != j for j, jm in enumerate(joint_models)):
        return None
    try:
        kinds = [clm.joint_kind(name) for name in names]
    except PrruError:  # a joint type the model cannot name: the Python solver handles it
        return None
    frames = list(model.frames)
    # per closure frame_a then frame_b, then the measured frame (for the batch's poses)
    frame_ids = [f for c in clm.closures for f in (c.frame_a_id, c.frame_b_id)]
    frame_ids.append(clm.measured_frame_id)
    arrays = KernelModel(
        np.array(list(model.parents)[1:], dtype=np.int64) - 1,
        np.array([_placement(M) for M in list(model.jointPlacements)[1:]]),
        np.array([REVOLUTE if k == "revolute" else PRISMATIC for k in kinds], dtype=np.int64),
        np.array([clm.joint_axis(name) for name in names]),
        np.arange(model.nq, dtype=np.int64),
        np.array([frames[f].parentJoint - 1 for f in frame_ids], dtype=np.int64),
        np.array([_placement(frames[f].placement) for f in frame_ids]),
        np.array([_CLOSURE_CODES[type(c)] for c in clm.closures], dtype=np.int64),
        np.array([rows.start for rows in clm.constraint_rows], dtype=np.int64),
        np.ascontiguousarray(support, dtype=float),
    )
    n_pas = len(clm.passive_idx)
    W, V = (np.zeros((clm.n_constraints, 0)), np.zeros((n_pas, 0))) if basis is None else basis
    # W^T contiguous: the reduced determinant's product then runs on contiguous arrays
    return CompiledClosure(
        arrays,
        clm.actuated_idx,
        clm.passive_idx,
        (np.ascontiguousarray(W.T), np.ascontiguousarray(V)),
        clm.n_constraints,
        _limits(policy),
    )


def _limits(policy: NewtonPolicy) -> np.ndarray:
    """(4,) the policy as the compiled Newton reads it: largest Newton step (inf-norm) [m or
    rad], longest predictor step (2-norm) [m or rad], relative rank threshold, most halvings."""
    return np.array(
        [policy.max_step, policy.max_predictor_step, policy.rank_rtol, policy.max_halvings],
        dtype=float,
    )
