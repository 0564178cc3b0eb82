"""Tests of the residual diagnostics (``prru_pin.calibration.diagnostics``): outlying rows, the
noise check (reduced chi-square and the noise it suggests) and the warning lines of a fit.

Residuals here are synthetic normalised residuals (divided by the given noise): seeded standard
normal draws, scaled or shifted to plant a known noise or known outliers; the studentized test
also on seeded linear fits and on 17 simulated 3-PRRU poses.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from prru_pin import calibration as cal
from prru_pin.calibration.diagnostics import (
    CHI2_FACTOR,
    MARKER_ALPHA,
    OUTLIER_THRESHOLD,
    NoiseCheck,
    Outlier,
    check_noise,
    estimate_noise,
    leverage,
    marker_noise,
    outliers,
    robust_scale,
    studentized,
    warnings_of,
)
from prru_pin.exceptions import InvalidValueError
from prru_pin.measures import NOISE_POSITION, Measurements

POINT_UNITS = ("m", "m", "m")
POSE_UNITS = ("m", "m", "m", "rad", "rad", "rad")
NOISE = {"m": 1e-5, "rad": 2e-5}
#: Rows (0-based) of the planted outliers among 100.
PLANTED = np.array([3, 17, 42, 64, 99])
#: A plausible noise check (chi-square 1), for the warning tests.
FINE = NoiseCheck(1.0, 240, {"m": 1e-5}, True)


def _gaussian(rows: int, dim: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(rows, dim))


def _with_outliers(base: np.ndarray, shift: float, seed: int) -> np.ndarray:
    """A copy of (rows, dim) residuals with one component of each PLANTED row moved by
    ``shift`` (in stds of the base), with a random sign."""
    rng = np.random.default_rng(seed)
    out = base.copy()
    cols = rng.integers(0, base.shape[1], len(PLANTED))
    out[PLANTED, cols] += shift * rng.choice([-1.0, 1.0], len(PLANTED))
    return out


def test_constants():
    assert OUTLIER_THRESHOLD == 5.0
    assert CHI2_FACTOR == 4.0


# --------------------------------------------------------------------------- outliers


@pytest.mark.parametrize(
    ("dim", "units"), [(3, POINT_UNITS), (6, POSE_UNITS)], ids=["point", "pose"]
)
def test_outliers_finds_exactly_the_planted_rows(dim, units):
    r = _with_outliers(_gaussian(100, dim, seed=1), 20.0, seed=2)
    found = outliers(r.ravel(), dim, units)
    # 1-based rows, in row order
    assert [o.row for o in found] == list(PLANTED + 1)
    assert all(isinstance(o, Outlier) for o in found)
    # normalised: in stds of the given noise (a 20 sigma shift plus a standard normal draw;
    # 4 stds of slack on each side)
    for o in found:
        assert 16.0 < o.normalised < 24.0


def test_clean_gaussian_residuals_have_no_outlier():
    # 600 standard normal components: P(any > 5) ~ 3.4e-4; the draw is seeded anyway
    assert outliers(_gaussian(100, 6, seed=3).ravel(), 6, POSE_UNITS) == ()


@pytest.mark.parametrize("planted", [False, True], ids=["clean", "with-outliers"])
def test_a_uniformly_wrong_noise_is_no_outlier(planted):
    # every residual 10 times too large (a noise given 10 times too small): the robust scale
    # (1.4826 MAD ~ 10) absorbs it; only the planted rows stand out
    base = _gaussian(100, 3, seed=4)
    r = _with_outliers(base, 20.0, seed=5) if planted else base
    found = outliers(10.0 * r.ravel(), 3, POINT_UNITS)
    assert [o.row for o in found] == (list(PLANTED + 1) if planted else [])
    if planted:  # still in stds of the given noise: ~10 x 20
        assert all(o.normalised > 150.0 for o in found)


def test_robust_scale_is_per_unit():
    # positions at the given noise, orientations 10x it: each unit gets its own scale
    r = _gaussian(2000, 6, seed=6)
    r[:, 3:] *= 10.0
    scale = robust_scale(r.ravel(), 6, POSE_UNITS)
    # 1.4826 MAD of 6000 normal draws: relative std ~ 1.65 / sqrt(6000) = 2 %, so 10 % is > 4 stds
    np.testing.assert_allclose(scale, [1.0, 1.0, 1.0, 10.0, 10.0, 10.0], rtol=0.1)
    assert outliers(r.ravel(), 6, POSE_UNITS) == ()


def test_robust_scale_of_zero_residuals_is_one():
    np.testing.assert_array_equal(robust_scale(np.zeros(30), 3, POINT_UNITS), np.ones(3))


# --------------------------------------------------------------------------- studentized


def _linear_fit(seed: int, shift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The (60,) normalised residual and (60, 28) weighted Jacobian of a seeded linear least
    squares fit of 20 readings of 3 rows: readings 1-10 see 25 unknowns (leverage 0.83 on
    average: residuals far below the noise, as few poses with many unknowns give), readings
    11-20 another 3 (leverage 0.1). ``shift``: noise stds added to row 58's first component (a
    low-leverage row) before the fit."""
    rng = np.random.default_rng(seed)
    J = np.zeros((60, 28))
    J[:30, :25] = rng.normal(size=(30, 25))
    J[30:, 25:] = rng.normal(size=(30, 3))
    e = rng.normal(size=60)
    e[57] += shift
    x = np.linalg.lstsq(J, e, rcond=None)[0]
    return e - J @ x, J


#: Seeds of :func:`_linear_fit`'s draws.
LINEAR_SEEDS = range(11, 23)


def test_leverage_is_the_hat_matrix_diagonal():
    _, J = _linear_fit(seed=11)
    hat = J @ np.linalg.solve(J.T @ J, J.T)
    # blocks of whole readings (3 rows), as the fit hands them: the same diagonal
    h = leverage((J[i : i + 12] for i in range(0, 60, 12)), J.T @ J)
    np.testing.assert_allclose(h, np.diag(hat), atol=1e-12)  # rounding of two solves
    assert h.sum() == pytest.approx(28.0, rel=1e-9)  # the trace: the unknowns


def test_studentized_residuals_of_clean_fits_have_no_outlier():
    raw = studentized_found = 0
    for seed in LINEAR_SEEDS:
        r, J = _linear_fit(seed)
        raw += len(outliers(r, 3, POINT_UNITS)) > 0
        studentized_found += len(outliers(r, 3, POINT_UNITS, leverage([J], J.T @ J))) > 0
    # taken as they are, the high-leverage residuals pull the median down: ordinary rows at
    # 2.3-3.2 noise stds are flagged in 5 of the 12 draws (measured), the defect studentizing
    # fixes
    assert raw >= 3
    assert studentized_found == 0


@pytest.mark.parametrize("seed", list(LINEAR_SEEDS), ids=[f"seed{s}" for s in LINEAR_SEEDS])
def test_studentized_residuals_flag_a_ten_std_error(seed):
    r, J = _linear_fit(seed, shift=10.0)
    (found,) = outliers(r, 3, POINT_UNITS, leverage([J], J.T @ J))
    assert found.row == 20  # reading 20 (1-based) holds row 58
    # in noise stds: the 10-std error plus a standard normal draw (4 stds of slack each side)
    assert 6.0 < found.normalised < 14.0


@pytest.mark.parametrize("seed", [0, 1, 2], ids=["seed0", "seed1", "seed2"])
def test_a_clean_17_pose_calibration_flags_no_row_and_a_ten_std_error_is_flagged(clm, seed):
    """The 3-PRRU from 17 simulated pose readings (102 rows, about 33 effective unknowns: a
    leverage of 0.3 on average), the noise estimated from the data: no row of the clean set is
    an outlier, and a 10-std error on one coordinate of reading 9 is, and only it."""
    sim = cal.simulate(clm, 17, seed=seed)
    assert cal.calibrate(clm, sim.measurements).outliers == ()
    values = sim.measurements.values.copy()
    # 10 stds along the reading's own x axis: the residual's first component (a log6 in the
    # measured frame), whatever the pose's orientation
    reading = pin.XYZQUATToSE3(values[8]) * pin.exp6(np.r_[10 * NOISE_POSITION, np.zeros(5)])
    values[8] = pin.SE3ToXYZQUAT(reading)
    kind = sim.measurements.kind
    bad = cal.calibrate(clm, Measurements(sim.measurements.actuators, values, kind))
    assert [o.row for o in bad.outliers] == [9]
    # in stds of the fit's noise: the error less the part the fit absorbs, studentized, over a
    # noise the least-squares fit's pull by the error raises by a third (measured 6.0-6.9 on
    # these seeds, noise 1.32-1.36e-5 m for 1e-5 simulated)
    assert 5.0 < bad.outliers[0].normalised < 14.0


def test_studentized_divides_by_the_root_of_one_minus_the_leverage():
    r = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(studentized(r, np.array([0.0, 0.75, 1.0])), [1.0, 4.0, np.nan])
    np.testing.assert_array_equal(studentized(r, None), r)
    with pytest.raises(InvalidValueError, match=r"leverages = 'shape \(2,\)'.*\(3,\)"):
        studentized(r, np.zeros(2))


# --------------------------------------------------------------------------- noise check


@pytest.fixture(scope="module")
def unit_residual() -> np.ndarray:
    """(2000, 3) standard normal normalised residuals: 6000 samples at the given noise."""
    return _gaussian(2000, 3, seed=7)


N_UNKNOWNS = 57


def test_check_noise_at_the_given_noise(unit_residual):
    check = check_noise(unit_residual.ravel(), 3, POINT_UNITS, NOISE, N_UNKNOWNS)
    assert check.dof == 6000 - N_UNKNOWNS
    # chi-square / dof of 6000 samples: relative std sqrt(2 / 6000) = 1.8 %, so 10 % is > 5 stds
    assert check.reduced_chi_square == pytest.approx(1.0, rel=0.1)
    assert check.plausible
    # rms of 6000 normal draws: relative std ~ 1 / sqrt(12000) = 0.9 %, so 5 % is > 5 stds
    assert check.estimated == {"m": pytest.approx(NOISE["m"], rel=0.05)}


def test_check_noise_estimates_a_wrong_noise(unit_residual):
    # residuals of std 3 (the true noise is 3 times the given): chi-square ~ 9 > 4
    check = check_noise(3.0 * unit_residual.ravel(), 3, POINT_UNITS, NOISE, N_UNKNOWNS)
    assert not check.plausible
    assert check.reduced_chi_square == pytest.approx(9.0, rel=0.1)  # as above, > 5 stds
    assert check.estimated["m"] == pytest.approx(3.0 * NOISE["m"], rel=0.05)


def test_check_noise_per_unit():
    r = _gaussian(1000, 6, seed=8)
    r[:, 3:] *= 2.0  # orientations: twice the given noise
    check = check_noise(r.ravel(), 6, POSE_UNITS, NOISE, 60)
    # rms of 3000 draws per unit: relative std 1.3 %, 7 % is > 5 stds
    assert check.estimated["m"] == pytest.approx(NOISE["m"], rel=0.07)
    assert check.estimated["rad"] == pytest.approx(2.0 * NOISE["rad"], rel=0.07)
    # (3000 + 4 * 3000) / (6000 - 60) = 2.53: within [1/4, 4]
    assert check.reduced_chi_square == pytest.approx(15000 / 5940, rel=0.1)
    assert check.plausible


def test_check_noise_excludes_outlier_rows(unit_residual):
    r = _with_outliers(unit_residual[:100], 100.0, seed=9).ravel()
    found = outliers(r, 3, POINT_UNITS)
    assert [o.row for o in found] == list(PLANTED + 1)
    n_unknowns = 20
    # with the outliers: 5 x 100^2 over 280 dof, chi-square ~ 180: implausible
    assert not check_noise(r, 3, POINT_UNITS, NOISE, n_unknowns).plausible
    check = check_noise(r, 3, POINT_UNITS, NOISE, n_unknowns, found)
    assert check.dof == 95 * 3 - n_unknowns
    # the inlier rows are exactly the clean draws of the other 95 rows
    inliers = np.delete(unit_residual[:100], PLANTED, axis=0)
    assert check.reduced_chi_square == pytest.approx(np.sum(inliers**2) / check.dof, rel=1e-12)
    assert check.plausible


def test_check_noise_dof_at_least_one():
    check = check_noise(np.ones(6), 3, POINT_UNITS, NOISE, 10)
    assert check.dof == 1
    assert check.reduced_chi_square == 6.0


# --------------------------------------------------------------------------- warning lines


def test_no_warning_when_all_is_well():
    assert warnings_of((), FINE, NOISE, True, "`ftol` termination condition is satisfied.") == ()


def test_warning_non_convergence_names_the_solver_message():
    message = "The maximum number of function evaluations is exceeded."
    (line,) = warnings_of((), FINE, NOISE, False, message)
    assert "did not converge" in line
    assert message in line
    assert "last iterate" in line


def test_warning_outliers_names_the_rows_and_the_robust_loss():
    found = (Outlier(3, 25.04), Outlier(17, 61.5))
    (line,) = warnings_of(found, FINE, NOISE, True, "")
    assert line.startswith(
        "2 outlier row(s), a residual beyond 5 times the residuals' robust std (1.4826 MAD): "
        "rows 3 (25.0 noise stds), "
    )
    assert "17 (61.5 noise stds)" in line
    assert "--loss soft_l1" in line


def test_warning_outliers_shows_ten_rows():
    found = tuple(Outlier(k, 30.0) for k in range(1, 13))
    (line,) = warnings_of(found, FINE, NOISE, True, "")
    assert "rows 1 (30.0 noise stds)" in line
    assert "10 (30.0 noise stds) and 2 more" in line
    assert "11 (" not in line


def test_warning_chi_square_names_the_estimate_and_the_option():
    check = NoiseCheck(9.3, 243, {"m": 3.05e-5}, False)
    (line,) = warnings_of((), check, NOISE, True, "")
    assert line.startswith("reduced chi-square 9.3 (1 when the noise is right)")
    assert "1e-05 m given, the residuals suggest 3.05e-05 m" in line
    assert "--noise-position" in line


def test_warnings_in_order():
    check = NoiseCheck(0.1, 243, {"m": 3e-6, "rad": 5e-6}, False)
    lines = warnings_of((Outlier(1, 9.0),), check, NOISE, False, "stopped")
    assert len(lines) == 3
    assert "did not converge (stopped)" in lines[0]
    assert "rows 1 (9.0 noise stds)" in lines[1]
    assert "2e-05 rad given, the residuals suggest 5e-06 rad" in lines[2]


# --------------------------------------------------------------------------- noise estimate


def test_estimate_noise_makes_the_reduced_chi_square_one(unit_residual):
    # residuals of std 3 in units of the given noise: the estimate is 3 given noises, with the
    # degrees of freedom the unknowns use (a fraction 57 / 6000 of the rows)
    r = 3.0 * unit_residual.ravel()
    est = estimate_noise(r, 3, POINT_UNITS, NOISE, N_UNKNOWNS)
    expected = NOISE["m"] * np.sqrt(np.sum(r**2) / (r.size - N_UNKNOWNS))
    assert est == {"m": pytest.approx(expected, rel=1e-12)}
    # re-weighted with it, the reduced chi-square is 1
    check = check_noise(r * NOISE["m"] / est["m"], 3, POINT_UNITS, est, N_UNKNOWNS)
    assert check.reduced_chi_square == pytest.approx(1.0, rel=1e-12)


def test_estimate_noise_with_few_rows_counts_the_unknowns():
    # 30 rows, 20 unknowns: the rms underestimates the noise by sqrt(10 / 30)
    r = np.ones(30)
    est = estimate_noise(r, 3, POINT_UNITS, NOISE, 20)
    assert est["m"] == pytest.approx(NOISE["m"] * np.sqrt(3.0), rel=1e-12)


def test_estimate_noise_robust_ignores_outliers(unit_residual):
    r = _with_outliers(unit_residual[:100], 1000.0, seed=9).ravel()
    robust = estimate_noise(r, 3, POINT_UNITS, NOISE, 20, robust=True)
    plain = estimate_noise(r, 3, POINT_UNITS, NOISE, 20)
    # the MAD of 300 normal draws: relative spread ~ 1.65 / sqrt(300) = 10 %; 30 % is 3 of those
    assert robust["m"] == pytest.approx(NOISE["m"], rel=0.3)
    assert plain["m"] > 50 * NOISE["m"]  # 5 rows at 1000 sigma dominate the rms
    # excluding the outlier rows makes the rms right too
    found = outliers(r, 3, POINT_UNITS)
    clean = estimate_noise(r, 3, POINT_UNITS, NOISE, 20, excluded=found)
    assert clean["m"] == pytest.approx(NOISE["m"], rel=0.2)


def test_estimate_noise_keeps_rows_when_most_are_flagged():
    # a misfit flags most rows: they are the model's error, not outliers, and stay counted
    r = np.ones(30)
    flagged = tuple(Outlier(k, 1.0) for k in range(1, 9))  # 8 of 10 rows
    est = estimate_noise(r, 3, POINT_UNITS, NOISE, 0, excluded=flagged)
    assert est["m"] == pytest.approx(NOISE["m"], rel=1e-12)


def test_warning_outliers_under_a_robust_loss_advise_nothing():
    found = (Outlier(3, 25.04),)
    (line,) = warnings_of(found, FINE, NOISE, True, "", loss="huber")
    assert line.endswith("the robust loss (huber) down-weighted them")
    assert "--loss" not in line


def test_no_chi_square_warning_for_an_estimated_noise():
    check = NoiseCheck(9.3, 243, {"m": 3.05e-5}, False)
    assert warnings_of((), check, NOISE, True, "", estimated=("m",)) == ()


def test_chi_square_warning_without_an_estimate_says_so():
    # every row an outlier: no inlier is left to estimate the noise from
    check = NoiseCheck(0.0, 1, {}, False)
    (line,) = warnings_of((), check, NOISE, True, "")
    assert "(no inlier row is left to estimate it from)" in line
    assert "()" not in line


# ------------------------------------------------------------- per marker of a set
#: Three markers' residual rows (each marker 3 rows), as ``kind.noise_groups`` gives them.
MARKERS = tuple((f"marker{i + 1}", (3 * i, 3 * i + 1, 3 * i + 2)) for i in range(3))


def test_marker_noise_estimates_each_marker_in_metres():
    """Raw stds 50, 50 and 250 um weighted with one 100 um std (weights 1e4 /m): each estimate
    is its marker's rms over the kept fraction (exact), and the test says they differ."""
    stds = np.repeat([50e-6, 50e-6, 250e-6], 3)
    raw = _gaussian(200, 9, 3) * stds
    weights = np.full(9, 1e4)
    found = marker_noise((raw * weights).ravel(), weights, MARKERS, 18.0)
    assert found is not None and found.differ and found.p_value < MARKER_ALPHA
    kept = 1 - 18.0 / raw.size
    for name, rows in MARKERS:
        rms = np.sqrt(np.mean(raw[:, list(rows)] ** 2) / kept)
        assert found.estimate[name] == pytest.approx(rms, rel=1e-12)  # the same sums
        assert found.dof[name] == pytest.approx(600 * kept, rel=1e-12)
    # 600 rows per marker: each estimate to about 3 % (1 / sqrt(2 * 600)); 15 % is 5 sigma
    np.testing.assert_allclose(list(found.estimate.values()), stds[::3], rtol=0.15)


def test_marker_noise_of_equal_markers_keeps_the_pooled_one():
    """2,000 seeded sets of 3 equal markers (30 rows each): Bartlett's test splits about
    MARKER_ALPHA of them (2 expected; more than 10 has a chance below 1e-4 if the test is right),
    and its p values are uniform (median 0.5 within 0.05: the std of the median of 2,000
    uniform draws is 0.011)."""
    rng = np.random.default_rng(11)
    weights = np.ones(9)
    tests = [marker_noise(rng.normal(size=30 * 9), weights, MARKERS, 0.0) for _ in range(2000)]
    assert sum(t is not None and t.differ for t in tests) <= 10
    assert np.median([t.p_value for t in tests if t is not None]) == pytest.approx(0.5, abs=0.05)


def test_marker_noise_robust_ignores_an_outlier_row():
    """With the MAD a gross row (1,000 stds on marker 1) moves no estimate beyond 15 % of the
    truth (1,000 rows: the MAD's std error is about 4 %) and the markers stay alike."""
    res = _gaussian(1000, 9, 5)
    res[7, 0] = 1000.0
    found = marker_noise(res.ravel(), np.ones(9), MARKERS, 0.0, robust=True)
    assert found is not None and not found.differ
    np.testing.assert_allclose(list(found.estimate.values()), 1.0, rtol=0.15)
    assert found.dof["marker1"] == pytest.approx(0.37 * 3000, rel=1e-12)  # the MAD's efficiency


def test_marker_noise_needs_two_markers():
    assert marker_noise(np.ones(30), np.ones(3), MARKERS[:1], 0.0) is None


def test_estimate_noise_with_row_scales_is_the_pooled_std():
    """Residuals divided by per-row factors (a marker's own std) give back the pooled std."""
    raw = _gaussian(500, 6, 8) * np.repeat([1.0, 3.0], 3)
    scale = np.repeat([1.0, 3.0], 3) / np.sqrt(5.0)  # the rms of 1 and 3 is sqrt(5)
    pooled = estimate_noise((raw / scale).ravel(), 6, POINT_UNITS * 2, {"m": 1.0}, 0.0, scale=scale)
    assert pooled["m"] == pytest.approx(np.sqrt(np.mean(raw**2)), rel=1e-12)
