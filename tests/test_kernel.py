"""The compiled closure solver (prru_pin._kernel) against Pinocchio and the Python solver.

Its pieces (rotation logarithms, the LU, Cholesky and least-squares steps) against Pinocchio,
numpy and exact series; on every mechanism of the library that has closures: residuals against
Pinocchio, Jacobians against Pinocchio's joint Jacobians and against finite differences, and
solutions, iterations and assembly modes against the Python solver. Then what it leaves to Python:
models it does not cover, a disagreement at its build check, rotations near pi, the switch.
"""

from __future__ import annotations

import math

import conftest
import numpy as np
import pinocchio as pin
import pytest

import prru_pin as pp
from prru_pin import kinematics as kin
from prru_pin.kinematics import _batch, _closure, _kernel
from prru_pin.library import load_mechanism, mechanism_names

#: Two double-precision evaluations of the same closed-form quantity of order 1.
TIGHT = 1e-12
#: Two solvers' solutions of the same closure system, both closed to 1e-12 (condition numbers
#: of the library's systems at these configurations <= 1e3).
SAME_SOLUTION = 1e-9
#: Central finite differences with h = 1e-6 of residuals with second derivatives of order 1:
#: truncation h^2 ~ 1e-12, rounding eps / h ~ 1e-10.
FD_TOL = 1e-7


def _closed_mechanisms() -> list[str]:
    return [n for n in mechanism_names() if conftest.LIBRARY_MODELS[n].closures]


CLOSED = _closed_mechanisms()


@pytest.fixture(scope="module", params=CLOSED, ids=CLOSED)
def mechanism(request, library) -> pp.ClosedLoopModel:
    return library[request.param]


def _jlog3_matrix(w: np.ndarray, theta: float) -> np.ndarray:
    out = np.empty((3, 3))
    for i in range(3):
        col = np.empty(3)
        _kernel._jlog3_apply(w, theta, np.eye(3)[i], col)
        out[:, i] = col
    return out


def _skew(w) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


# --------------------------------------------------------------------------------------------
# Pieces
# --------------------------------------------------------------------------------------------
ANGLES = [0.0, 1e-9, 5e-5, 2e-4, 1e-3, 0.3, 2.0, math.pi - 2e-3]


@pytest.mark.parametrize("theta", ANGLES, ids=[f"{a:.0e}" for a in ANGLES])
def test_log3_and_log6_match_pinocchio(theta):
    rng = np.random.default_rng(1)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    M = pin.SE3(pin.exp3(theta * axis), rng.normal(size=3))
    w = np.empty(3)
    angle = _kernel._log3(M.rotation, w)
    assert angle == pytest.approx(theta, abs=1e-12)
    # near pi both lose accuracy as 1 / sin(theta): 2e-3 from it, rounding ~1e-13
    np.testing.assert_allclose(w, pin.log3(M.rotation), rtol=0, atol=1e-11)
    linear = np.empty(3)
    _kernel._log6_linear(w, angle, M.translation, linear)
    if theta < 1e-2:
        # the series of V^-1 = alpha I - [w]x / 2 + beta w w^T (truncation theta^6 < 1e-12 of
        # it): Pinocchio 4.1's closed form cancels near 2e-4 rad (measured 4e-9 off)
        alpha = 1 - theta**2 / 12 - theta**4 / 720
        beta = 1 / 12 + theta**2 / 720 + theta**4 / 30240
        want = (alpha * np.eye(3) - 0.5 * _skew(w) + beta * np.outer(w, w)) @ M.translation
    else:
        want = pin.log6(M).linear
    np.testing.assert_allclose(linear, want, rtol=0, atol=1e-12)


def test_log3_leaves_rotations_near_pi_to_pinocchio():
    w = np.empty(3)
    assert _kernel._log3(pin.exp3(np.array([0.0, 0.0, math.pi - 1e-4])), w) == -1.0


@pytest.mark.parametrize("theta", [1e-7, 5e-5, 2e-4, 1e-3, 1e-2], ids=str)
def test_jlog3_is_exact_where_pinocchio_cancels(theta):
    """Jlog3 = I + [w]x / 2 + k [w]x^2 with k's series 1/12 + t^2/720 + t^4/30240 (exact to
    1e-20 here): the compiled Jlog3 is exact to rounding at every angle, Pinocchio 4.1's loses
    up to ~3e-9 near 2e-4 rad (why the build check allows 1e-7)."""
    w = np.array([0.0, 0.0, theta])
    k = 1 / 12 + theta**2 / 720 + theta**4 / 30240
    exact = np.eye(3) + 0.5 * _skew(w) + k * _skew(w) @ _skew(w)
    np.testing.assert_allclose(_jlog3_matrix(w, theta), exact, rtol=0, atol=1e-15)
    assert np.abs(pin.Jlog3(pin.exp3(w)) - exact).max() < 1e-8


@pytest.mark.parametrize("theta", [0.1, 1.0, 2.5], ids=str)
def test_jlog3_matches_pinocchio_at_large_angles(theta):
    w = theta * np.array([0.6, -0.48, 0.64])
    np.testing.assert_allclose(_jlog3_matrix(w, theta), pin.Jlog3(pin.exp3(w)), rtol=0, atol=TIGHT)


def test_lu_solves_and_signs_like_numpy():
    rng = np.random.default_rng(2)
    for n in (1, 3, 12, 30):
        A, b = rng.normal(size=(n, n)), rng.normal(size=n)
        lu, piv, x = np.empty((n, n)), np.empty(n, np.int64), np.empty(n)
        sign = _kernel._lu_factor(A, lu, piv)
        _kernel._lu_solve(lu, piv, b, x)
        assert sign == np.sign(np.linalg.det(A))
        # rounding times the condition number (< 1e4 for these draws)
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=0, atol=1e-10)
    singular = np.ones((3, 3))
    assert _kernel._lu_factor(singular, np.empty((3, 3)), np.empty(3, np.int64)) == 0.0


def test_cholesky_matches_numpy_and_refuses_poor_conditioning():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(30, 18))
    L = np.empty((18, 18))
    assert _kernel._cholesky(J.T @ J, L, _kernel._NORMAL_RTOL)
    np.testing.assert_allclose(np.tril(L), np.linalg.cholesky(J.T @ J), rtol=0, atol=1e-12)
    J[:, 0] = J[:, 1] * (1 + 1e-6)  # cond(J) ~ 1e6: its normal equations are refused
    assert not _kernel._cholesky(J.T @ J, L, _kernel._NORMAL_RTOL)


@pytest.mark.parametrize(
    "shape,rank,mode",
    [
        ((12, 12), 12, _kernel.MODE_LU),
        ((30, 18), 18, _kernel.MODE_NORMAL),
        ((6, 3), 2, _kernel.MODE_PINV),
        ((12, 12), 11, _kernel.MODE_PINV),
    ],
    ids=["square", "tall", "tall-deficient", "square-singular"],
)
def test_newton_steps_are_the_minimum_norm_least_squares_steps(shape, rank, mode):
    """Each factorisation's step is numpy's pinv applied (the Python solver's rule: rank cut
    at 1e-9 of the largest singular value)."""
    rng = np.random.default_rng(4)
    m, n = shape
    J = rng.normal(size=(m, rank)) @ rng.normal(size=(rank, n))
    if rank == n == m:
        J = rng.normal(size=shape)
    elif rank < n == m:  # exactly singular: a zero pivot (a column of zeros)
        J[:, 0] = 0.0
    r = rng.normal(size=m)
    pas = np.arange(n, dtype=np.int64)
    overconstrained = m > n
    Wt = np.linalg.svd(J)[0][:, :rank].T.copy() if overconstrained else np.zeros((0, m))
    V = np.linalg.svd(J)[2][:rank].T.copy() if overconstrained else np.zeros((n, 0))
    lu, piv, pinv, Jp = np.empty((n, n)), np.empty(n, np.int64), np.empty((n, m)), np.empty((m, n))
    sign, got = _kernel._factorize(J, pas, Wt, V, 1e-9, Jp, lu, piv, pinv)
    assert got == mode
    step = np.empty(n)
    _kernel._apply(got, Jp, lu, piv, pinv, r, step)
    np.testing.assert_allclose(step, np.linalg.pinv(J, rcond=1e-9) @ r, rtol=0, atol=1e-9)
    if mode == _kernel.MODE_LU:
        assert sign == np.sign(np.linalg.det(J))
    elif overconstrained:
        assert sign == 1.0  # W and V are J's own bases: W^T J V = diag(s) > 0
    else:
        assert sign == 0.0  # a singular square system has no assembly mode


# --------------------------------------------------------------------------------------------
# Every closed mechanism of the library
# --------------------------------------------------------------------------------------------
def _configurations(clm, n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [clm.q_home + rng.normal(0.0, 0.1, clm.nq) for _ in range(n)]


def test_every_closed_mechanism_gets_the_compiled_solver(mechanism):
    assert kin.workspace(mechanism).kernel is not None


def test_residual_matches_pinocchio(mechanism):
    kernel = kin.workspace(mechanism).kernel
    for q in _configurations(mechanism, 5, seed=10):
        res, _, _ = kernel.linearize(q)
        np.testing.assert_allclose(res, pp.closure_residual(mechanism, q), rtol=0, atol=TIGHT)


def test_jacobian_matches_pinocchio_joint_jacobians(mechanism):
    """The Jacobian of the Newton steps' residual equals the one built from Pinocchio's joint
    Jacobians with the Newton residual's factor (newton_jacobian_factor), off the solution; at
    an assembled configuration it is Pinocchio's closure Jacobian itself."""
    ws = kin.workspace(mechanism)
    nv = mechanism.model.nv
    for q in _configurations(mechanism, 3, seed=11):
        _, _, jac = ws.kernel.linearize(q)
        pp.closure_jacobian(mechanism, q)  # ws.data's joint Jacobians and frames at q
        dJ = ws.data.J @ ws.gather
        for k, (rows, closure, oMa, oMb) in enumerate(ws.closures):
            D = _kernel.newton_jacobian_factor(closure, oMa.actInv(oMb))
            want = D @ oMb.actionInverse @ dJ[:, k * nv : (k + 1) * nv]
            np.testing.assert_allclose(jac[rows], want, rtol=0, atol=TIGHT)
    _, _, jac = ws.kernel.linearize(mechanism.q_home)
    np.testing.assert_allclose(
        jac, pp.closure_jacobian(mechanism, mechanism.q_home), rtol=0, atol=TIGHT
    )


def test_jacobian_matches_finite_differences(mechanism):
    kernel = kin.workspace(mechanism).kernel
    h = 1e-6
    for q in _configurations(mechanism, 2, seed=12):
        _, _, jac = kernel.linearize(q)
        fd = np.empty_like(jac)
        for i in range(mechanism.nq):
            dq = np.zeros(mechanism.nq)
            dq[i] = h
            fd[:, i] = (kernel.linearize(q + dq)[1] - kernel.linearize(q - dq)[1]) / (2 * h)
        np.testing.assert_allclose(jac, fd, rtol=0, atol=FD_TOL)


def _python_solve(ws, guess, target, max_iter=30):
    kernel, ws.kernel = ws.kernel, None
    try:
        return _closure.newton_closure(ws, guess, target, kin.CLOSURE_TOL, max_iter)
    finally:
        ws.kernel = kernel


def test_solutions_and_modes_match_the_python_solver(mechanism):
    """From home to workspace targets, and 1 mm on from each: the same solution as the Python
    solver, closed to the tolerance, with the same assembly-mode signs."""
    ws = kin.workspace(mechanism)
    samples = pp.sample_workspace(mechanism, 4, seed=13, half_range=0.05)
    rng = np.random.default_rng(14)
    for q_sample in samples.q:
        target = q_sample[mechanism.actuated_idx]
        for guess in (mechanism.q_home, q_sample):
            moved = (
                target
                if guess is mechanism.q_home
                else target + 1e-3 * rng.normal(size=target.size) / math.sqrt(target.size)
            )
            ours = ws.kernel.newton(guess, moved, kin.CLOSURE_TOL, 30)
            theirs = _python_solve(ws, guess, moved)
            assert ours is not None and ours[1] <= kin.CLOSURE_TOL
            assert np.abs(pp.closure_residual(mechanism, ours[0])).max() <= kin.CLOSURE_TOL
            np.testing.assert_allclose(ours[0], theirs[0], rtol=0, atol=SAME_SOLUTION)
            assert (ours[3], ours[4]) == (theirs[3], theirs[4])
            assert ours[2] <= theirs[2] + 1  # fresh factors: never many more steps than chords


def test_forward_kinematics_leaves_pinocchio_data_at_the_solution(mechanism):
    """Code that reads ws.data after a solve (the error model's regressors) sees the solution."""
    ws = kin.workspace(mechanism)
    sample = pp.sample_workspace(mechanism, 1, seed=15, half_range=0.05).q[0]
    fk = pp.solve_forward_kinematics(mechanism, sample[mechanism.actuated_idx])
    expected = mechanism.model.createData()
    pin.framesForwardKinematics(mechanism.model, expected, fk.q)
    for f in range(mechanism.model.nframes):
        np.testing.assert_array_equal(ws.data.oMf[f].homogeneous, expected.oMf[f].homogeneous)
    assert fk.oMplatform.isApprox(expected.oMf[mechanism.measured_frame_id], 0.0)


# --------------------------------------------------------------------------------------------
# What the compiled solver leaves to Python
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["UR5", "Panda"], ids=str)
def test_no_compiled_solver_without_closures(name):
    clm = load_mechanism(name)
    assert kin.workspace(clm).kernel is None
    assert pp.solve_forward_kinematics(clm, clm.q_home[clm.actuated_idx]).closure_residual == 0


def test_a_closure_type_it_does_not_implement_is_solved_in_python(clm):
    """A subclass of a shipped closure may change the residual: exact classes only."""
    from dataclasses import replace

    from prru_pin.closures import Closure6D

    class Shifted(Closure6D):  # the same residual, but the compiled solver cannot know that
        pass

    closures = tuple(
        Shifted(c.name, c.frame_a, c.frame_b, c.frame_a_id, c.frame_b_id) for c in clm.closures
    )
    custom = replace(clm, closures=closures)
    assert kin.workspace(custom).kernel is None
    a = clm.q_home[clm.actuated_idx] + 0.01
    np.testing.assert_allclose(
        pp.solve_forward_kinematics(custom, a).q,
        pp.solve_forward_kinematics(clm, a).q,
        rtol=0,
        atol=SAME_SOLUTION,
    )


def test_a_disagreement_with_pinocchio_warns_and_solves_in_python(clm, monkeypatch):
    """A compiled model built wrong (an axis flipped) fails the build check: a warning that
    shows the deviation, no compiled solver, correct solutions."""
    from dataclasses import replace

    real = _kernel.compile_closures

    def flipped(*args):
        kernel = real(*args)
        kernel._arrays[3][4] *= -1.0  # joint 5's axis
        return kernel

    monkeypatch.setattr(_kernel, "compile_closures", flipped)
    twin = replace(clm)  # a new model object: a new workspace, built now
    with pytest.warns(pp.CompiledSolverWarning, match=r"disagrees with Pinocchio by \d") as rec:
        ws = kin.workspace(twin)
    assert ws.kernel is None
    assert rec[0].message.deviation > 1e-3 and rec[0].message.tolerance == 1e-7
    a = clm.q_home[clm.actuated_idx] - 0.02
    np.testing.assert_allclose(
        pp.solve_forward_kinematics(twin, a).q,
        pp.solve_forward_kinematics(clm, a).q,
        rtol=0,
        atol=SAME_SOLUTION,
    )


def test_a_rotation_near_pi_is_left_to_python():
    """A five-bar guess with a passive joint turned by pi: the loop's rotation error is pi, where
    the compiled log3 stops; the Python solver takes the solve."""
    clm = load_mechanism("5-bar")
    ws = kin.workspace(clm)
    guess = clm.q_home.copy()
    guess[clm.passive_idx[0]] += math.pi
    assert ws.kernel.linearize(guess) is None
    assert ws.kernel.newton(guess, guess[clm.actuated_idx], kin.CLOSURE_TOL, 30) is None
    theirs = _python_solve(ws, guess, guess[clm.actuated_idx], max_iter=50)
    ours = _closure.newton_closure(ws, guess, guess[clm.actuated_idx], kin.CLOSURE_TOL, 50)
    np.testing.assert_array_equal(ours[0], theirs[0])


def test_the_switch_turns_it_off(clm, monkeypatch):
    from dataclasses import replace

    monkeypatch.setenv(kin.COMPILED_ENV, "0")
    assert kin.workspace(replace(clm)).kernel is None
    monkeypatch.setenv(kin.COMPILED_ENV, "1")
    assert kin.workspace(replace(clm)).kernel is not None


# --------------------------------------------------------------------------------------------
# Many rows in one call
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("warm", [False, True], ids=["trajectory", "warm-starts"])
def test_compiled_batch_is_the_single_solves(mechanism, warm):
    """solve_forward_kinematics_batch in one compiled call: each row what its own solve gives
    (along a trajectory, steps of 1 % of the ranges, from the previous row; with WarmStarts
    from home, then from its own previous solution), the measured pose what Pinocchio computes
    at the row's q."""
    span = np.diff(mechanism.actuator_limits, axis=1)[:, 0]
    if warm:
        rows = pp.sample_workspace(mechanism, 6, seed=16, half_range=0.05).actuators
    else:  # away from home: the previous row is always nearer than home
        rows = mechanism.q_home[mechanism.actuated_idx] + np.outer(np.arange(1, 7), 0.01 * span)
    starts = kin.WarmStarts() if warm else None
    out = pp.solve_forward_kinematics_batch(mechanism, rows, warm=starts)
    if warm:
        again = pp.solve_forward_kinematics_batch(mechanism, rows, warm=starts)
        for fk, a, previous in zip(again, rows, out, strict=True):
            single = pp.solve_forward_kinematics(mechanism, a, previous.q)
            np.testing.assert_array_equal(fk.q, single.q)
    guess = mechanism.q_home
    data = mechanism.model.createData()
    for fk, a in zip(out, rows, strict=True):
        single = pp.solve_forward_kinematics(mechanism, a, guess)
        np.testing.assert_array_equal(fk.q, single.q)
        assert fk.closure_residual <= kin.CLOSURE_TOL and fk.iterations == single.iterations
        pin.framesForwardKinematics(mechanism.model, data, fk.q)
        # the compiled placement and Pinocchio's: the same products in another order
        assert fk.oMplatform.isApprox(data.oMf[mechanism.measured_frame_id], 1e-14)
        guess = fk.q if not warm else mechanism.q_home


def test_a_row_the_compiled_batch_does_not_close_is_solved_alone(clm, monkeypatch):
    """Along a trajectory, the rows the compiled pass leaves (here rows 2 to 4 are made to
    fail) go through solve_forward_kinematics from the nearest solved row: the previous one."""
    real = _kernel._newton_rows

    def failing(targets, guesses, chain, *args):
        Q, errs, its, solved, R, p = real(targets, guesses, chain, *args)
        solved[2:] = 0
        return Q, errs, its, solved, R, p

    rows = clm.q_home[clm.actuated_idx] + np.outer(np.arange(5), [1e-3, -2e-3, 5e-4])
    monkeypatch.setattr(_kernel, "_newton_rows", failing)
    out = pp.solve_forward_kinematics_batch(clm, rows)
    q = clm.q_home
    for fk, a in zip(out, rows, strict=True):
        np.testing.assert_array_equal(fk.q, pp.solve_forward_kinematics(clm, a, q).q)
        q = fk.q


def test_batch_shapes_are_checked_before_the_compiled_loop(clm):
    kernel = kin.workspace(clm).kernel
    rows = np.zeros((4, 3))
    home, reach = clm.q_home, np.full(3, 0.01)
    with pytest.raises(pp.InvalidValueError, match=r"batch shapes .* guesses \(m or 0, 15\)"):
        kernel.solve_rows(rows, np.zeros((1, 15)), home, reach, kin.CLOSURE_TOL, 30)
    with pytest.raises(pp.InvalidValueError, match=r"targets \(m, 3\)"):
        kernel.solve_rows(np.zeros((4, 2)), np.zeros((0, 15)), home, reach, kin.CLOSURE_TOL, 30)
    with pytest.raises(pp.InvalidValueError, match=r"reach \(3,\)"):
        kernel.solve_rows(rows, np.zeros((0, 15)), home, reach[:2], kin.CLOSURE_TOL, 30)


# --------------------------------------------------------------------------------------------
# The identification Jacobian
# --------------------------------------------------------------------------------------------
def test_local_twist_jacobian_matches_pinocchio_regressors(mechanism):
    """At assembled configurations the compiled Jacobian (one call for all rows) is the one
    built from Pinocchio's kinematic regressors (error_model's Python path): they differentiate
    two residuals with the same zeros, equal to the closure tolerance at a solution. Where the
    closure system is overconstrained the compiled one declines (None) and Python computes."""
    from prru_pin import error_model
    from prru_pin.error_model import _jacobian

    em = pp.build_error_model(mechanism)
    Q = pp.sample_workspace(mechanism, 4, seed=17, half_range=0.05).q
    ours = kin.workspace(mechanism).kernel.local_twist_jacobians(Q, em.n_local, em.closure_columns)
    theirs = np.vstack([_jacobian._local_twist_jacobian(em, mechanism, q) for q in Q])
    if mechanism.n_constraints != len(mechanism.passive_idx):
        assert ours is None
        np.testing.assert_array_equal(
            error_model.stacked_local_twist_jacobian(em, mechanism, Q), theirs
        )
        return
    # entries up to ~4 (lever arms of 0.1-0.5 m over condition numbers ~20); rounding ~1e-14
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-11)
    np.testing.assert_allclose(
        error_model.stacked_local_twist_jacobian(em, mechanism, Q), theirs, rtol=0, atol=1e-11
    )


@pytest.mark.parametrize("name", ["3-PRRU", "3-PRS-ball", "Delta"], ids=str)
def test_perturbed_models_solve_as_in_python(library, name):
    """The models a calibration builds (every placement off by ~1 mm / 1 mrad, a new compiled
    model each, its home re-assembled): the compiled solutions from home are the Python
    solver's, on the same assembly mode."""
    nominal = library[name]
    em = pp.build_error_model(nominal)
    rng = np.random.default_rng(18)
    targets = pp.sample_workspace(nominal, 3, seed=19, half_range=0.05).actuators
    for _ in range(2):
        model = em.apply(rng.normal(0.0, 1e-3, em.n))
        ws = kin.workspace(model)
        assert ws.kernel is not None
        for a in targets:
            ours = ws.kernel.newton(model.q_home, a, kin.CLOSURE_TOL, 30)
            theirs = _python_solve(ws, model.q_home, a)
            assert ours is not None and ours[1] <= kin.CLOSURE_TOL
            np.testing.assert_allclose(ours[0], theirs[0], rtol=0, atol=SAME_SOLUTION)
            assert (ours[3], ours[4]) == (theirs[3], theirs[4])


# --------------------------------------------------------------------------------------------
# Branches relative to a solve's own start, and the reach of a warm start
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "rank,mode", [(18, _kernel.MODE_NORMAL), (12, _kernel.MODE_PINV)], ids=["full", "deficient"]
)
def test_own_basis_orients_a_tall_jacobian_by_itself(rank, mode):
    """det(W^T J V) with J's own bases: positive at J, positive for a small change of J,
    negative with one direction of its range reversed (a branch change), 0 with a rank lost."""
    rng = np.random.default_rng(21)
    U = np.linalg.qr(rng.normal(size=(30, rank)))[0]
    Vt = np.linalg.qr(rng.normal(size=(18, rank)))[0].T
    s = np.linspace(1.0, 2.0, rank)
    J = (U * s) @ Vt
    Wt, V = _kernel._own_basis(J, mode, 1e-9)
    assert Wt.shape == (rank, 30) and V.shape == (18, rank)

    def sign(M):  # the compiled solver's factorisation with these bases
        pas, buffers = np.arange(18), (np.empty((30, 18)), np.empty((18, 18)))
        pinv = np.empty((18, 30))
        return _kernel._factorize(M, pas, Wt, V, 1e-9, buffers[0], buffers[1], pas.copy(), pinv)[0]

    assert sign(J) == 1.0
    assert sign(J + 1e-3 * rng.normal(size=J.shape) @ (Vt.T @ Vt)) == 1.0
    s[0] = -s[0]
    assert sign((U * s) @ Vt) == -1.0
    s[0] = 0.0
    assert sign((U * s) @ Vt) == 0.0


def test_compiled_rows_leave_a_far_warm_start_to_the_path_following(clm):
    """Along a chain, a row nearer the last solved row than home but beyond the reach of one
    Newton solve is left (solved 0); the next row near the last solved one is solved from it,
    and the batch then solves the left row by continuation: its own solution from home."""
    kernel = kin.workspace(clm).kernel
    home = clm.q_home
    reach = _batch._reach(clm)  # 10 % of the 0.2 m ranges: 20 mm
    np.testing.assert_allclose(reach, 0.02, rtol=1e-12)
    rows = home[clm.actuated_idx] + np.array(
        [[0.005, 0.0, 0.0], [0.035, 0.0, 0.0], [0.006, 0.001, 0.0]]
    )
    solved = kernel.solve_rows(rows, np.zeros((0, clm.nq)), home, reach, kin.CLOSURE_TOL, 30)[3]
    np.testing.assert_array_equal(solved, [1, 0, 1])
    out = pp.solve_forward_kinematics_batch(clm, rows)
    for fk, a in zip(out, rows, strict=True):
        np.testing.assert_allclose(
            fk.q, pp.solve_forward_kinematics(clm, a).q, rtol=0, atol=SAME_SOLUTION
        )
