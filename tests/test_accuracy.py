"""Predicted accuracy of a calibrated model (prru_pin.calibration.accuracy).

One simulated 3-PRRU experiment per case (160 poses, seeded): calibrate on the first 100 rows,
predict the accuracy on the other 60 from the calibration's covariance, and compare with the
held-out errors of the calibrated model against the noise-free truth.
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from prru_pin import calibration as cal
from prru_pin.calibration import AccuracyPrediction, pose_jacobian, predict_accuracy
from prru_pin.kinematics import solve_forward_kinematics_batch

SEED = 3
TRAIN, TEST = np.arange(100), np.arange(100, 160)
REFLECTOR = (0.12, 0.05, 0.03)
# "same order of magnitude": a Gaussian error of covariance cov has a mean norm of about
# 0.92 sqrt(trace(cov)) (isotropic 3-D; less when anisotropic), and 60 held-out poses of a
# calibration whose errors are correlated over the workspace scatter that mean by tens of %
RATIO_RANGE = (0.3, 3.0)


def _experiment(clm, **kwargs):
    sim = cal.simulate(clm, 160, seed=SEED, **kwargs)
    result = cal.calibrate(clm, sim.measurements.subset(TRAIN))
    truth_test = sim.truth_measurements.subset(TEST)
    # sim.q_true are the true robot's configurations: predict from the actuators, whose FK
    # predict_accuracy solves on the calibrated model
    pred = predict_accuracy(result, truth_test.actuators)
    errors = cal.pose_errors(result.model, truth_test, result.device_M_base)
    return sim, result, pred, errors


@pytest.fixture(scope="module")
def pose_case(clm):
    return _experiment(clm)


@pytest.fixture(scope="module")
def point_case(clm):
    return _experiment(clm, measure="position", reflector=REFLECTOR)


def test_pose_prediction_matches_held_out_errors(pose_case):
    _, _, pred, errors = pose_case
    s = pred.summary()
    ratio_position = np.mean(errors.position) / s.mean_position
    ratio_orientation = np.mean(errors.orientation) / s.mean_orientation
    print(
        f"pose: held-out / predicted position {ratio_position:.3f}, orientation "
        f"{ratio_orientation:.3f}"
    )
    # measured (seed 3): position 0.80, orientation 1.01 (seeds 0-2: 0.84-1.16, 0.84-1.10)
    assert RATIO_RANGE[0] < ratio_position < RATIO_RANGE[1]
    assert RATIO_RANGE[0] < ratio_orientation < RATIO_RANGE[1]
    assert pred.n == len(TEST)
    assert np.isfinite(pred.orientation).all() and np.isfinite(pred.position).all()
    # a pose reads the measured frame's origin: its point is the origin
    np.testing.assert_allclose(pred.point, pred.position, rtol=1e-12)
    assert s.max_position >= s.median_position > 0 and s.max_orientation >= s.mean_orientation


def test_position_only_prediction(point_case):
    _, _, pred, errors = point_case
    s = pred.summary()
    ratio_point = np.mean(errors.position) / s.mean_point
    print(f"position only: held-out / predicted point {ratio_point:.3f}")
    # measured (seed 3): 0.99 (seeds 0-2: 0.78-1.23)
    assert RATIO_RANGE[0] < ratio_point < RATIO_RANGE[1]
    np.testing.assert_array_equal(pred.reflector, REFLECTOR)
    # the orientation is still predicted (the model is complete), finite and positive; the
    # origin (0.13 m from the reflector) inherits the orientation's weakness: far worse than the
    # point itself
    assert np.isfinite(pred.orientation).all() and (pred.orientation > 0).all()
    assert s.mean_position > 10 * s.mean_point
    assert np.isnan(errors.orientation).all()  # a point reading has no orientation to compare


def test_prediction_scales_with_noise(clm, pose_case):
    _, _, pred, _ = pose_case
    # same seed: the same robot, device and poses; the noise draws scaled by 1/10
    sim = cal.simulate(clm, 160, seed=SEED, noise_position=1e-6, noise_orientation=2e-6)
    result = cal.calibrate(
        clm, sim.measurements.subset(TRAIN), noise_position=1e-6, noise_orientation=2e-6
    )
    small = predict_accuracy(result, sim.measurements.actuators[TEST]).summary()
    s = pred.summary()
    # the covariance is linear in the noise variance; the reduced chi-square of each fit
    # fluctuates by sqrt(2 / 540) ~ 6 % in variance: 30 % is a wide margin
    assert s.mean_position / small.mean_position == pytest.approx(10, rel=0.3)
    assert s.mean_orientation / small.mean_orientation == pytest.approx(10, rel=0.3)


def test_prediction_at_a_wrong_given_noise_is_at_the_residuals_noise(clm):
    # 1 mm of noise, given as the tracker's 10 um, 20 poses (a MAP fit: weak directions held
    # by the prior): the prediction follows the residuals (the data rows scaled by the reduced
    # chi-square, the prior at its own std), not the given noise, nor the prior inflated by
    # the chi-square (that doubled it here: 1.15 mm against 0.60 mm)
    sim = cal.simulate(clm, 160, seed=SEED, noise_position=1e-3, noise_orientation=2e-3)
    train, truth_test = sim.measurements.subset(np.arange(20)), sim.truth_measurements.subset(TEST)
    predicted = {}
    for name, noise in (("given", {"noise_position": 1e-5, "noise_orientation": 2e-5}), ("", {})):
        result = cal.calibrate(clm, train, **noise)
        assert result.map_fit
        predicted[name] = predict_accuracy(result, truth_test.actuators).summary().mean_position
        errors = cal.pose_errors(result.model, truth_test, result.device_M_base)
        ratio = np.mean(errors.position) / predicted[name]
        assert RATIO_RANGE[0] < ratio < RATIO_RANGE[1], (name, ratio)
    # measured 0.565 mm given, 0.598 mm estimated: the same noise, the same prediction; the
    # two fits differ (different weights on the prior), 25 % allows it
    assert predicted["given"] == pytest.approx(predicted[""], rel=0.25)


def _predicted_poses(problem, x):
    ev = problem.evaluate(x)
    return [ev.device_M_base * fk.oMplatform for fk in ev.solutions]


def test_pose_jacobian_matches_finite_differences(pose_case):
    sim, result, _, _ = pose_case
    rows = sim.truth_measurements.subset(TEST[:3])
    problem = cal.CalibrationProblem(result.unknowns, rows, result.device_M_base_initial)
    base = _predicted_poses(problem, result.x)
    fks = solve_forward_kinematics_batch(result.model, rows.actuators)
    # central differences, step 1e-5 (m or rad): truncation ~h^2 ~ 1e-10 relative; the FK is
    # closed to 1e-12, which adds ~1e-12 / h ~ 1e-7 (measured: 5e-9 relative at 1e-5, 3e-7 at
    # 1e-6, where the closure tolerance dominates): 1e-6 keeps a 200x margin
    h = 1e-5
    fd = np.zeros((len(base), 6, result.unknowns.n))
    for i in range(result.unknowns.n):
        step = np.zeros(result.unknowns.n)
        step[i] = h
        plus, minus = (
            _predicted_poses(problem, result.x + step),
            _predicted_poses(problem, result.x - step),
        )
        for k, P in enumerate(base):
            fd[k, :, i] = (
                pin.log6(P.actInv(plus[k])).vector - pin.log6(P.actInv(minus[k])).vector
            ) / (2 * h)
    for k, fk in enumerate(fks):
        J = pose_jacobian(result, fk.q, fk.oMplatform)
        assert np.linalg.norm(J - fd[k]) <= 1e-6 * np.linalg.norm(J)


def test_summary_json_and_plot(pose_case, point_case, tmp_path):
    for _, _, pred, _ in (pose_case, point_case):
        assert isinstance(pred, AccuracyPrediction)
        data = json.loads(pred.to_json())
        assert data["configurations"] == len(TEST)
        assert len(data["position"]) == len(data["orientation"]) == len(TEST)
        assert data["summary"]["mean_position"] == pytest.approx(pred.summary().mean_position)
        path = pred.plot(tmp_path / f"accuracy_{pred.measure}.png")
        assert path.stat().st_size > 1000
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_single_row_and_covariance_shapes(pose_case):
    sim, result, _, _ = pose_case
    pred = predict_accuracy(result, sim.measurements.actuators[0])
    assert pred.covariance.shape == (1, 6, 6) and pred.q.shape == (1, result.model.model.nq)
    cov = pred.covariance[0]
    np.testing.assert_allclose(cov, cov.T, atol=1e-30)
    assert np.linalg.eigvalsh(cov).min() > -1e-12 * np.trace(cov)
