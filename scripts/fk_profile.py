"""Where a forward-kinematics solve of the shipped 3-PRRU spends its time (README, "Where the FK
time goes").

Run from the repository root:

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/fk_profile.py

Each line is the median over 7 repeats of the mean of N calls (``time.perf_counter``), after
warm-up; the Python rows through a lambda (~0.1 us of each). The compiled pieces are timed
inside one compiled loop (no Python call per evaluation). The solve: a 1 mm warm start, the same
target and start every call (the start's linearisation is then the one cached as the last
start, as along a trajectory the last solution's is).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numba
import numpy as np
import pinocchio as pin

import prru_pin as pp
from prru_pin import kinematics as kin
from prru_pin.kinematics import _kernel, _state

N = 20_000
REPEATS = 7


def _raw_fk(model, data, q) -> float:
    """Median over REPEATS of the mean seconds of n pin.forwardKinematics calls (a bare loop, as
    the benchmark's raw_fk: no wrapper call per evaluation)."""
    forward, n = pin.forwardKinematics, 10 * N
    means = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(n):
            forward(model, data, q)
        means.append((time.perf_counter() - t0) / n)
    return statistics.median(means)


def _per_call(f) -> float:
    """Median over REPEATS of the mean seconds of N calls of f()."""
    n = N
    f()
    means = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        means.append((time.perf_counter() - t0) / n)
    return statistics.median(means)


@numba.njit
def _loop_linearize(n, q, want_jac, arrays, res, sres, jac):
    model = _kernel.KernelModel(*arrays)  # named inside, as the kernel's entry points do
    scratch = _kernel._scratch(model)
    for _ in range(n):
        _kernel._linearize(q, want_jac, model, scratch, res, sres, jac)


@numba.njit
def _loop_factorize(n, jac, pas, Wt, V):
    n_eq, n_pas = jac.shape[0], pas.shape[0]
    Jp, pinv = np.empty((n_eq, n_pas)), np.empty((n_pas, n_eq))
    lu, piv = np.empty((n_pas, n_pas)), np.empty(n_pas, np.int64)
    for _ in range(n):
        _kernel._factorize(jac, pas, Wt, V, 1e-9, Jp, lu, piv, pinv)


@numba.njit
def _loop_newton(n, guess, target, arrays, act, pas, Wt, V, n_eq, limits, cached):
    model, cache = _kernel.KernelModel(*arrays), _kernel._Cache(*cached)
    for _ in range(n):
        _kernel._newton(guess, target, 1e-12, 30, model, act, pas, Wt, V, n_eq, limits, cache)


def _compiled(n_calls: int, loop, *args) -> float:
    """Seconds per evaluation of a compiled loop of n_calls evaluations (median of REPEATS)."""
    loop(10, *args)
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        loop(n_calls, *args)
        times.append((time.perf_counter() - t0) / n_calls)
    return statistics.median(times)


def main(argv: list[str] | None = None) -> None:
    global N
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--calls", type=int, default=N, help=f"calls per repeat (default {N})")
    N = parser.parse_args(argv).calls
    clm = pp.load_model()
    ws = kin.workspace(clm)
    kernel = ws.kernel
    if kernel is None:
        raise SystemExit("the compiled solver is off (PRRU_PIN_COMPILED=0?): nothing to profile")
    rng = np.random.default_rng(1)
    a0 = clm.q_home[clm.actuated_idx]
    start = pp.solve_forward_kinematics(clm, a0 + 0.01 * rng.uniform(-1, 1, a0.size)).q
    target = start[clm.actuated_idx] + 1e-3 * rng.normal(size=a0.size) / np.sqrt(a0.size)
    model, data = clm.model, ws.data
    arrays, act, pas, Wt, V, n_eq, limits, cache = kernel._solver
    res, sres, jac = np.empty(kernel.n_eq), np.empty(kernel.n_eq), np.empty((kernel.n_eq, clm.nq))
    named = _kernel.KernelModel(*arrays)
    _kernel._linearize(start, True, named, _kernel._scratch(named), res, sres, jac)
    fk = pp.solve_forward_kinematics(clm, target, start)
    newton_args = (act, pas, Wt, V, n_eq, limits, cache)
    lin_args = (start, True, arrays, res, sres, jac)
    eval_args = (start, False, arrays, res, sres, jac)
    rows = [
        ("raw FK (pin.forwardKinematics)", _raw_fk(model, data, start)),
        (
            "solve_forward_kinematics, warm 1 mm",
            _per_call(lambda: pp.solve_forward_kinematics(clm, target, start)),
        ),
        (
            "  compiled solve, called from Python",
            _per_call(lambda: kernel.newton(start, target, 1e-12, 30)),
        ),
        (
            "  compiled solve, in a compiled loop",
            _compiled(N, _loop_newton, start, target, arrays, *newton_args),
        ),
        (
            "    linearisation (FK, frames, residual, Jacobian)",
            _compiled(10 * N, _loop_linearize, *lin_args),
        ),
        ("    evaluation (FK, frames, residual)", _compiled(10 * N, _loop_linearize, *eval_args)),
        (
            "    factorisation (12 x 12 LU and sign)",
            _compiled(10 * N, _loop_factorize, jac, pas, Wt, V),
        ),
        (
            "  argument checks",
            _per_call(
                lambda: (
                    _state.checked_configuration(clm, start),
                    _state.checked_actuators(clm, ws, target),
                )
            ),
        ),
        (
            "  pin.framesForwardKinematics (ws.data)",
            _per_call(lambda: pin.framesForwardKinematics(model, data, fk.q)),
        ),
    ]
    raw = rows[0][1]
    width = max(len(name) for name, _ in rows)
    print(f"{'3-PRRU, one BLAS thread':<{width}}  {'us':>7}  x raw FK")
    for name, seconds in rows:
        print(f"{name:<{width}}  {seconds * 1e6:7.2f}  {seconds / raw:7.1f}")
    print(f"iterations of the solve: {fk.iterations}; numba {numba.__version__}")


if __name__ == "__main__":
    main()
