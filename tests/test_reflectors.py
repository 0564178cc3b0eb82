"""Tests of :mod:`prru_pin.reflectors`: a nest of k reflectors per pose, and poses from it."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.exceptions import InvalidValueError, MeasurementError
from prru_pin.io import read_measurements, write_measurements
from prru_pin.measures import Measurements, detect_kind
from prru_pin.reflectors import ReflectorsMeasurement, pose_noise, poses_from_reflectors

#: A nest of three reflectors about 10 cm apart on the platform [m].
NEST = np.array([[0.12, 0.05, 0.03], [-0.10, 0.08, 0.02], [0.0, -0.12, 0.04]])
#: Central differences: step and tolerance as in tests/test_measures.py (truncation ~1e-12,
#: rounding ~1e-10; a wrong Jacobian is off by O(0.1)).
FD_STEP, FD_TOL = 1e-6, 1e-7


@pytest.fixture(scope="module")
def sim(clm) -> cal.Simulation:
    return cal.simulate(clm, 200, seed=4, measure=ReflectorsMeasurement(NEST))


def test_columns_and_rows_follow_the_nest():
    kind = ReflectorsMeasurement(NEST)
    assert kind.columns == ("x1", "y1", "z1", "x2", "y2", "z2", "x3", "y3", "z3")
    assert (kind.width, kind.dim, kind.count) == (9, 9, 3)
    assert kind.residual_units == ("m",) * 9 and kind.column_units == ("m",) * 9


@pytest.mark.parametrize(
    ("columns", "count"),
    [(["q1", "x1", "y1", "z1", "x2", "y2", "z2"], 2), (["x1", "y1", "z1", "x2", "y2"], 1)],
    ids=["two", "second-incomplete"],
)
def test_detected_from_the_columns(columns, count):
    kind = detect_kind(columns, "f")
    assert isinstance(kind, ReflectorsMeasurement) and kind.count == count
    with pytest.raises(MeasurementError, match=rf"come from {count} reflectors whose points"):
        kind.require_configured()


def test_twist_jacobian_matches_finite_differences(rng):
    kind = ReflectorsMeasurement(NEST)
    dMm = pin.exp6(rng.uniform(-1, 1, 6))
    measured = kind.predict(dMm) + rng.normal(0, 0.05, kind.dim)
    fd = np.column_stack(
        [
            (
                kind.residual(dMm * pin.exp6(FD_STEP * e), measured)
                - kind.residual(dMm * pin.exp6(-FD_STEP * e), measured)
            )
            / (2 * FD_STEP)
            for e in np.eye(6)
        ]
    )
    np.testing.assert_allclose(kind.twist_jacobian(dMm, measured), fd, rtol=0, atol=FD_TOL)


def test_measured_frame_is_the_pose_of_the_nest(rng):
    kind = ReflectorsMeasurement(NEST)
    dMm = pin.exp6(rng.uniform(-1, 1, 6))
    frame = kind.measured_frame(kind.predict(dMm))
    assert frame is not None and frame.isApprox(dMm, 1e-12)
    assert ReflectorsMeasurement(NEST[:2]).measured_frame(np.zeros(6)) is None  # two points


@pytest.mark.parametrize(
    ("points", "match"),
    [
        (np.zeros((3, 2)), r"\(k, 3\) finite points"),
        ([[0, 0, np.nan]], r"\(k, 3\) finite points"),
    ],
    ids=["two-columns", "nan"],
)
def test_bad_points_are_refused(points, match):
    with pytest.raises(InvalidValueError, match=match):
        ReflectorsMeasurement(points)


def test_the_points_must_match_the_data():
    with pytest.raises(InvalidValueError, match=r"3 points, one per reflector of the data"):
        ReflectorsMeasurement(count=3).with_reflector(NEST[:2])


def test_calibration_reaches_the_noise_floor(clm, sim):
    """Three reflectors of 10 um noise per axis: the held-out mean error of the nest's points is
    at the noise floor (measured 4.0 um; the single-reflector calibration gives about 3.4 um)."""
    res = cal.calibrate(clm, sim.measurements.subset(slice(0, 100)))
    held = cal.pose_errors(
        res.model, sim.truth_measurements.subset(slice(100, 200)), res.device_M_base
    )
    assert res.fit.converged and not res.warnings
    assert held.summary().mean_position < 8e-6, held.summary()


def test_csv_round_trip_needs_the_points(clm, sim, tmp_path):
    path = write_measurements(tmp_path / "nest.csv", sim.measurements.subset(slice(0, 60)))
    back = read_measurements(path, clm)
    assert isinstance(back.kind, ReflectorsMeasurement) and back.kind.count == 3
    np.testing.assert_array_equal(back.values, sim.measurements.values[:60])
    with pytest.raises(MeasurementError, match=r"points in the measured frame are not given"):
        cal.calibrate(clm, back)
    res = cal.calibrate(clm, back, reflector=NEST)
    assert res.fit.converged


def test_poses_from_reflectors_with_their_noise(clm, sim):
    """Poses fitted to the nest, weighted with :func:`pose_noise`, calibrate with a reduced
    chi-square near 1 (measured 0.97): the first-order noise of the fitted pose is right."""
    poses = poses_from_reflectors(sim.measurements.subset(slice(0, 100)))
    assert isinstance(poses.kind, pp.PoseMeasurement) and poses.values.shape == (100, 7)
    sigma_p, sigma_o = pose_noise(NEST, pp.measures.NOISE_POSITION)  # the simulation's noise
    res = cal.calibrate(clm, poses, noise_position=sigma_p, noise_orientation=sigma_o)
    # the worst-axis orientation noise is used for all three axes: the chi-square is a little
    # below 1 (the other axes are better fixed); 0.5 .. 1.5 is 5 sigma of its scatter (dof 540)
    assert 0.5 <= res.noise_check.reduced_chi_square <= 1.5


def test_poses_need_three_points(clm):
    sim2 = cal.simulate(clm, 5, seed=1, measure=ReflectorsMeasurement(NEST[:2]))
    with pytest.raises(MeasurementError, match=r"needs 3 or more reflectors off one line"):
        poses_from_reflectors(sim2.measurements)
    with pytest.raises(MeasurementError, match=r"no reflector nest"):
        poses_from_reflectors(Measurements(np.zeros((1, 3)), np.zeros((1, 7))))
