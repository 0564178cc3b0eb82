"""Tests of the calibration's one least-squares layer (prru_pin.calibration._lsq)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.optimize

import prru_pin as pp
from prru_pin.calibration import _lsq


def _linear(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A seeded overdetermined linear problem (A (20, 4), b (20,))."""
    rng = np.random.default_rng(seed)
    return rng.normal(size=(20, 4)), rng.normal(size=20)


def test_tolerances_table_has_both_models_and_is_frozen():
    assert set(_lsq.TOLERANCES) == {"cmc", "conventional"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        _lsq.TOLERANCES["cmc"].xtol = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        _lsq.TOLERANCES["cmc"] = _lsq.TOLERANCES["conventional"]  # type: ignore[index]


@pytest.mark.parametrize(
    ("model", "tol", "x_scale"),
    [
        pytest.param("cmc", 1e-10, 1e-3, id="cmc"),
        pytest.param("conventional", 1e-15, "jac", id="conventional"),
    ],
)
@pytest.mark.parametrize("solver", ["lm", "trf"])
def test_scipy_gets_the_model_tolerances_and_solver_options(
    monkeypatch, model, tol, x_scale, solver
):
    seen: dict = {}
    real = scipy.optimize.least_squares

    def spy(*args, **kwargs):
        seen.update(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(_lsq.scipy.optimize, "least_squares", spy)
    A, b = _linear(0)
    _lsq.least_squares(
        lambda x: A @ x - b,
        np.zeros(4),
        lambda x: A,
        tol=_lsq.TOLERANCES[model],
        solver=solver,
        max_nfev=50,
    )
    assert (seen["xtol"], seen["ftol"], seen["gtol"]) == (tol, tol, tol)
    if isinstance(x_scale, str):
        assert seen["x_scale"] == x_scale
    else:
        np.testing.assert_array_equal(seen["x_scale"], np.full(4, x_scale))
    assert seen["method"] == solver
    assert seen.get("tr_solver") == ("exact" if solver == "trf" else None)


@pytest.mark.parametrize("model", ["cmc", "conventional"])
@pytest.mark.parametrize("solver", ["lm", "trf"])
def test_linear_problem_reaches_the_normal_equations_solution(model, solver):
    A, b = _linear(1)
    sol = _lsq.least_squares(
        lambda x: A @ x - b,
        np.zeros(4),
        lambda x: A,
        tol=_lsq.TOLERANCES[model],
        solver=solver,
        max_nfev=100,
    )
    expected = np.linalg.lstsq(A, b, rcond=None)[0]
    assert sol.converged
    # a linear problem: the solvers' steps are exact to rounding of a 20 x 4 system (~1e-15)
    np.testing.assert_allclose(sol.x, expected, atol=1e-9)
    assert sol.nfev >= 1 and sol.njev >= 1


def test_args_reach_the_residual_and_the_jacobian():
    A, b = _linear(2)
    sol = _lsq.least_squares(
        lambda x, M, y: M @ x - y,
        np.zeros(4),
        lambda x, M, y: M,
        tol=_lsq.TOLERANCES["conventional"],
        solver="lm",
        max_nfev=100,
        args=(A, b),
    )
    # as above: exact to rounding
    np.testing.assert_allclose(sol.x, np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-9)


def _stalling(offset: float):
    """A residual whose cost stalls far above zero: a slow curved valley plus a constant row
    (0.5 * offset^2 of cost the unknowns cannot remove), and a counting Jacobian."""
    calls = {"jac": 0}

    def fun(x):
        return np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0], offset])

    def jac(x):
        calls["jac"] += 1
        return np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0], [0.0, 0.0]])

    return fun, jac, calls


def test_statistical_stop_ends_a_stalled_fit_at_its_best_point():
    fun, jac, calls = _stalling(100.0)
    x0 = np.array([-1.2, 1.0])
    sol = _lsq.least_squares(
        fun,
        x0,
        jac,
        tol=_lsq.TOLERANCES["cmc"],
        solver="lm",
        max_nfev=500,
        stop_floor=0.0,
        jacobian_count=lambda: calls["jac"],
    )
    assert sol.converged and "statistically insignificant" in sol.message
    assert sol.njev == calls["jac"]
    # the returned point is the best one seen: its cost is below the start's
    cost = 0.5 * float(fun(sol.x) @ fun(sol.x))
    assert cost < 0.5 * float(fun(x0) @ fun(x0))


def test_without_a_floor_the_solver_tests_end_the_same_fit():
    fun, jac, _ = _stalling(100.0)
    sol = _lsq.least_squares(
        fun, np.array([-1.2, 1.0]), jac, tol=_lsq.TOLERANCES["cmc"], solver="lm", max_nfev=500
    )
    assert "statistically insignificant" not in sol.message
    # Rosenbrock's minimum (1, 1): the constant row does not move it (tolerance 1e-10 relative)
    np.testing.assert_allclose(sol.x, [1.0, 1.0], atol=1e-6)


def test_floor_above_the_cost_lets_the_solver_finish():
    fun, jac, calls = _stalling(100.0)
    sol = _lsq.least_squares(
        fun,
        np.array([-1.2, 1.0]),
        jac,
        tol=_lsq.TOLERANCES["cmc"],
        solver="lm",
        max_nfev=500,
        stop_floor=1e9,
        jacobian_count=lambda: calls["jac"],
    )
    assert "statistically insignificant" not in sol.message
    np.testing.assert_allclose(sol.x, [1.0, 1.0], atol=1e-6)  # as above


def test_stop_floor_needs_a_jacobian_count():
    fun, jac, _ = _stalling(1.0)
    with pytest.raises(pp.InvalidValueError, match="jacobian_count"):
        _lsq.least_squares(
            fun,
            np.zeros(2),
            jac,
            tol=_lsq.TOLERANCES["cmc"],
            solver="lm",
            max_nfev=5,
            stop_floor=0.0,
        )


@pytest.mark.parametrize(
    ("solver", "loss", "expected"),
    [
        pytest.param(None, "linear", "lm", id="default-linear"),
        pytest.param(None, "huber", "trf", id="default-robust"),
        pytest.param("trf", "linear", "trf", id="given"),
    ],
)
def test_choose_solver(solver, loss, expected):
    assert _lsq.choose_solver(solver, loss) == expected


@pytest.mark.parametrize(
    ("solver", "loss", "match"),
    [
        pytest.param(None, "l3", "loss.*linear, soft_l1", id="unknown-loss"),
        pytest.param("dogbox", "linear", "solver.*lm, trf", id="unknown-solver"),
        pytest.param("lm", "cauchy", "MINPACK's LM has no loss", id="lm-robust"),
    ],
)
def test_choose_solver_refuses(solver, loss, match):
    with pytest.raises(pp.InvalidValueError, match=match):
        _lsq.choose_solver(solver, loss)
