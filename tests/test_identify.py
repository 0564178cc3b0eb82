"""Tests of the blockwise identification (memory bounded by the unknowns, not the rows).

A calibration of more than one block of rows (:func:`prru_pin.kinematics.row_blocks`) never
holds its (rows, unknowns) Jacobian: it is reduced to a triangular factor one block at a time
and the solver sees the same least-squares problem in ``n + 1`` rows; a robust loss is then
fitted by IRLS. The blocks are made small here (``kinematics._batch.BLOCK_ROWS`` patched) so
that a few hundred seeded poses take that path, and the fit is compared with the one-block
(dense) fit of the same data.
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from prru_pin import calibration as cal
from prru_pin import kinematics as kin
from prru_pin.calibration import _blockwise, identify

#: Poses of the comparison and the patched block size: 5 blocks.
POSES, BLOCK = 300, 64


@pytest.fixture(scope="module")
def sim(clm):
    return cal.simulate(clm, POSES, seed=3)


@pytest.fixture()
def small_blocks(monkeypatch):
    monkeypatch.setattr(kin._batch, "BLOCK_ROWS", BLOCK)


def _problem(clm, meas) -> cal.CalibrationProblem:
    """The full-level problem of ``meas`` at the nominal model and its rigid registration."""
    model = (identify.STEP_COMMUTING, identify.STEP_OFFSET), "full", "components"
    return identify._problem(clm, meas, None, None, 1e-5, 2e-5, model, None)


def test_row_blocks_cover_the_rows_once(monkeypatch):
    monkeypatch.setattr(kin._batch, "BLOCK_ROWS", 4)
    assert kin.row_blocks(10) == [slice(0, 4), slice(4, 8), slice(8, 10)]
    assert kin.row_blocks(4) == [slice(0, 4)]
    assert kin.row_blocks(0) == []


def test_blocks_solve_as_the_batch(clm, sim, small_blocks):
    """Each block its own batch: the same solutions (to the closure tolerance's effect on q)."""
    acts = sim.measurements.actuators
    whole = np.array([fk.q for fk in kin.solve_forward_kinematics_batch(clm, acts)])
    warm = kin.WarmStarts()
    parts = [
        fk.q for b, fks in kin.solve_forward_kinematics_blocks(clm, acts, warm=warm) for fk in fks
    ]
    # both closed to 1e-12 on home's branch from other starts: q agrees far below 1e-9
    np.testing.assert_allclose(np.array(parts), whole, atol=1e-9)
    assert len(warm) == POSES


@pytest.mark.parametrize("weighted", [False, True], ids=["plain", "row-weights"])
def test_factor_has_the_normal_equations(clm, sim, small_blocks, weighted):
    """R of [J | r] from blocks: R^T R = [J | r]^T [J | r] (the QR of the whole, to rounding)."""
    problem = _problem(clm, sim.measurements)
    assert problem.blockwise
    x = np.random.default_rng(0).normal(0.0, 1e-4, problem.unknowns.n)
    w = np.random.default_rng(1).uniform(0.2, 1.0, problem.n_rows) if weighted else None
    A = np.column_stack([problem.jacobian(x), problem.residual(x)])
    if w is not None:
        A = A * w[:, None]
    R = problem.factor(x, w)
    assert np.allclose(np.tril(R, -1), 0.0)
    # rounding of a 1800-row QR relative to the largest entry of the Gram matrix
    gram = A.T @ A
    np.testing.assert_allclose(R.T @ R, gram, atol=1e-10 * np.abs(gram).max())


@pytest.mark.parametrize(
    "c",
    [[3.0, 4.0, 0.0], [-3.0, 4.0, 12.0], [2.0, 0.0, 0.0], [-2.0, 0.0, 0.0], [1e-20, 1.0, 0.0]],
    ids=["positive", "negative", "already-e1", "minus-e1", "tiny-first"],
)
def test_reflection_takes_a_column_to_its_norm(c):
    c = np.array(c)
    H = _blockwise.reflect_to_first(c)
    expected = np.zeros(len(c))
    expected[0] = np.linalg.norm(c)
    np.testing.assert_allclose(H @ c, expected, atol=1e-14 * np.linalg.norm(c))
    np.testing.assert_allclose(H @ H.T, np.eye(len(c)), atol=1e-14)


@pytest.mark.parametrize(
    ("loss", "x_tol", "std_rtol"),
    [
        # the same solver steps to rounding: 1e-9 std measured
        ("linear", 1e-6, 1e-6),
        # IRLS stops when no weight moves by 1e-4: 1e-3 std measured (soft_l1, huber)
        ("soft_l1", 1e-2, 1e-4),
    ],
    ids=["linear", "soft_l1-irls"],
)
def test_blockwise_fit_agrees_with_the_dense_fit(clm, sim, monkeypatch, loss, x_tol, std_rtol):
    dense = cal.calibrate(clm, sim.measurements, loss=loss)
    monkeypatch.setattr(kin._batch, "BLOCK_ROWS", BLOCK)
    blockwise = cal.calibrate(clm, sim.measurements, loss=loss)
    # the rigid registration's Gauss-Newton steps from blockwise QR factors: the same frame to
    # rounding (1e-10 of its 2 m offset and of a radian)
    np.testing.assert_allclose(
        blockwise.device_M_base_initial.homogeneous,
        dense.device_M_base_initial.homogeneous,
        atol=1e-10,
    )
    assert np.max(np.abs(blockwise.x - dense.x) / dense.std) < x_tol
    np.testing.assert_allclose(blockwise.std, dense.std, rtol=std_rtol)
    assert len(blockwise.weak) == len(dense.weak)
    assert blockwise.map_fit == dense.map_fit
    for unit in dense.noise:
        assert blockwise.noise[unit] == pytest.approx(dense.noise[unit], rel=std_rtol)
    assert blockwise.effective_unknowns == pytest.approx(dense.effective_unknowns, rel=std_rtol)
    assert blockwise.condition_number == pytest.approx(dense.condition_number, rel=std_rtol)


def test_factor_memory_does_not_grow_with_the_rows(clm, small_blocks):
    """tracemalloc peak of one factor (the evaluation cached): about one block's Jacobian rows,
    at 4 and at 16 blocks; the dense Jacobian of the same rows grows with them."""
    peaks = {}
    for poses in (4 * BLOCK, 16 * BLOCK):
        problem = _problem(clm, cal.simulate(clm, poses, seed=5).measurements)
        x = np.zeros(problem.unknowns.n)
        problem.evaluate(x)
        tracemalloc.start()
        problem.factor(x)
        peaks[poses] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    # 4 times the rows: the per-block work is the same, only O(n^2) and bookkeeping differ
    assert peaks[16 * BLOCK] < 1.5 * peaks[4 * BLOCK]
    # and it is below the dense Jacobian of the larger problem (rows x 60 unknowns, 8 B each)
    assert peaks[16 * BLOCK] < 16 * BLOCK * 6 * problem.unknowns.n * 8
