"""Tests of :mod:`prru_pin.reflectors`: a nest of k reflectors per pose, and poses from it."""

from __future__ import annotations

import re

import numpy as np
import pinocchio as pin
import pytest

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.cli import _noise_text
from prru_pin.exceptions import InvalidValueError, MeasurementError
from prru_pin.formats.measurements import read_measurements, write_measurements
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
    """A file tells how many markers there are, not where: their points are unknowns."""
    kind = detect_kind(columns, "f")
    assert isinstance(kind, ReflectorsMeasurement) and kind.count == count
    assert kind.points_unknown and not len(kind.reflectors)
    kind.require_configured()  # nothing missing: the calibration identifies the points
    assert kind.block_labels == tuple(f"marker{i}.{c}" for i in range(1, count + 1) for c in "xyz")
    np.testing.assert_array_equal(kind.points, np.zeros((count, 3)))  # the frame's origin


def test_points_are_known_when_given():
    assert not ReflectorsMeasurement(NEST).points_unknown
    assert ReflectorsMeasurement(NEST).block_labels == pp.conventions.TWIST_LABELS
    guessed = ReflectorsMeasurement(count=3).with_points_guess(NEST)
    assert guessed.points_unknown and guessed == ReflectorsMeasurement(NEST, points_known=False)
    assert guessed != ReflectorsMeasurement(NEST)  # the same points, other unknowns


@pytest.mark.parametrize(
    ("kind", "error", "match"),
    [
        (
            lambda: ReflectorsMeasurement(count=3, points_known=True),
            InvalidValueError,
            r"the 3 points \[m\] in the measured frame when points_known=True",
        ),
        (
            lambda: ReflectorsMeasurement().require_configured(),
            MeasurementError,
            r"no reflector: give their points .* or their count",
        ),
    ],
    ids=["known-without-points", "no-marker"],
)
def test_a_nest_needs_points_or_a_count(kind, error, match):
    with pytest.raises(error, match=match):
        kind()


def test_points_jacobian_matches_finite_differences(rng):
    kind = ReflectorsMeasurement(NEST, points_known=False)
    dMm = pin.exp6(rng.uniform(-1, 1, 6))
    measured = kind.predict(dMm) + rng.normal(0, 0.05, kind.dim)
    fd = np.column_stack(
        [
            (
                kind.with_points_moved(FD_STEP * e).residual(dMm, measured)
                - kind.with_points_moved(-FD_STEP * e).residual(dMm, measured)
            )
            / (2 * FD_STEP)
            for e in np.eye(9)
        ]
    )
    np.testing.assert_allclose(kind.points_jacobian(dMm, measured), fd, rtol=0, atol=FD_TOL)
    assert np.abs(fd).max() > 0.5  # a rotation's entries: the check has something to check


def test_block_map_moves_the_points_as_the_frame_twist(rng):
    """A twist of the measured frame equals moving each point by the block map's share of it."""
    kind = ReflectorsMeasurement(NEST, points_known=False)
    dMm, nu = pin.exp6(rng.uniform(-1, 1, 6)), rng.normal(0, 1e-6, 6)
    moved = kind.with_points_moved(kind.block_map() @ nu)
    # first order: the gap is O(|nu|^2 |p|) ~ 1e-13, a wrong map is off by O(|nu|) ~ 1e-6
    np.testing.assert_allclose(
        moved.predict(dMm), kind.predict(dMm * pin.exp6(nu)), rtol=0, atol=1e-11
    )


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


def test_csv_round_trip_calibrates_with_or_without_the_points(clm, sim, tmp_path):
    path = write_measurements(tmp_path / "nest.csv", sim.measurements.subset(slice(0, 60)))
    back = read_measurements(path, clm)
    assert isinstance(back.kind, ReflectorsMeasurement) and back.kind.count == 3
    assert back.kind.points_unknown
    np.testing.assert_array_equal(back.values, sim.measurements.values[:60])
    known = cal.calibrate(clm, back, reflector=NEST)
    unknown = cal.calibrate(clm, back)
    assert known.fit.converged and unknown.fit.converged
    # 3 points replace the 6 twist components of the measured frame: 3 more unknowns
    assert unknown.unknowns.n == known.unknowns.n + 3
    assert "marker3.z" in unknown.unknown_names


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


# ------------------------------------------------ a marker cluster as it comes: points unknown
#: Four markers of a wrist cluster, 5-11 cm from the UR5's tool0 [m], off one plane.
CLUSTER = np.array([[0.05, 0.0, 0.02], [-0.03, 0.06, 0.04], [0.0, -0.05, 0.07], [0.04, 0.04, 0.10]])
#: Motion-capture-like noise per axis [m] and the simulated placement errors (1 mm, 1 mrad).
MOCAP_NOISE = 50e-6


@pytest.fixture(scope="module")
def ur5() -> pp.ClosedLoopModel:
    urdf = pp.locate_example_robot("ur_description/urdf/ur5_joint_limited_robot.urdf")
    return pp.load_model(str(urdf), measured_frame="tool0")


def _as_read(meas: Measurements) -> Measurements:
    """The readings as a file gives them: the number of markers, not their points."""
    kind = ReflectorsMeasurement(count=meas.kind.count)
    return Measurements(meas.actuators, meas.values, kind, meas.source)


def _with_points(meas: Measurements, points: np.ndarray) -> Measurements:
    return Measurements(meas.actuators, meas.values, ReflectorsMeasurement(points), meas.source)


def _shape_error(points: np.ndarray, truth: np.ndarray) -> float:
    """Largest gap [m] between two point sets once rigidly aligned (what a rigid motion of the
    set, a change of the measured frame, leaves)."""
    M = cal.register_points(points, truth)
    return float(np.abs(points @ M.rotation.T + M.translation - truth).max())


@pytest.fixture(scope="module", params=[0, 5], ids=["seed0", "seed5"])
def cluster(request, ur5) -> cal.Simulation:
    return cal.simulate(
        ur5,
        60,
        seed=request.param,
        measure=ReflectorsMeasurement(CLUSTER),
        noise_position=MOCAP_NOISE,
    )


@pytest.mark.parametrize("count", [1, 2, 3, 4], ids=["k1", "k2", "k3", "k4"])
def test_unknown_points_count_as_three_each(ur5, count):
    """Formula, analytic minimal set and numeric rank agree: 4r + 2p + 3k (the UR5: 24 + 3k)."""
    em = pp.build_error_model(ur5, ReflectorsMeasurement(CLUSTER[:count], points_known=False))
    study = pp.identifiability.rank_study(em, pp.sample_workspace(ur5, 30, seed=2).q)
    assert study.formula == study.n_analytic == study.numeric_rank == 24 + 3 * count
    assert study.agree


def test_the_points_are_guessed_from_the_data(ur5, cluster):
    """From the frame's origin (5-11 cm off), every marker's point and the device frame fitted
    with the nominal model: the set's shape to the noise (measured 9 and 22 um), its placement
    within the model's errors (measured 2.1 and 1.0 mm: a change of the measured frame)."""
    meas = _as_read(cluster.measurements.subset(slice(0, 30)))
    guess = cal.guess_marker_points(ur5, meas)
    assert isinstance(guess, ReflectorsMeasurement) and guess.points_unknown
    assert _shape_error(guess.reflectors, CLUSTER) < 60e-6  # 3x the worst measured
    assert np.linalg.norm(guess.reflectors - CLUSTER, axis=1).max() < 10e-3
    # a guess given 30 mm off (a rough sketch of the cluster) reaches the same points
    rough = ReflectorsMeasurement(CLUSTER + 0.03, points_known=False)
    again = cal.guess_marker_points(ur5, meas, rough)
    np.testing.assert_allclose(again.reflectors, guess.reflectors, rtol=0, atol=1e-9)


def test_unknown_points_calibrate_as_well_as_known_ones(ur5, cluster):
    """UR5, 4 markers, 1 mm / 1 mrad placement errors, 50 um noise, 30 training and 30 held-out
    poses: the held-out error with the points identified is within 1.5x of the one with them
    given (measured 1.07x and 1.16x, 25-28 um), and the identified set's shape is the truth's to
    the noise (measured 9 and 22 um); its placement in the measured frame is not identified (a
    rigid motion of the set is a change of the measured frame the chain absorbs: 1-2 mm)."""
    train, held = cluster.measurements.subset(slice(0, 30)), slice(30, 60)
    truth = cluster.truth_measurements.subset(held)
    known = cal.calibrate(ur5, train, noise_position=MOCAP_NOISE)
    unknown = cal.calibrate(ur5, _as_read(train), noise_position=MOCAP_NOISE)
    assert unknown.fit.converged and not unknown.warnings
    # the fit started from the data's guess (guess_marker_points), not the frame's origin
    assert np.linalg.norm(unknown.unknowns.em.kind.reflectors - CLUSTER, axis=1).max() < 10e-3
    points = unknown.unknowns.em.measure(unknown.params).reflectors
    err_known = cal.pose_errors(known.model, truth, known.device_M_base).summary()
    err_unknown = cal.pose_errors(
        unknown.model, _with_points(truth, points), unknown.device_M_base
    ).summary()
    assert err_unknown.mean_position < 1.5 * err_known.mean_position, (err_unknown, err_known)
    assert _shape_error(points, CLUSTER) < 60e-6  # 3x the worst measured
    # the report gives the identified points, and validates with them
    report = cal.cmc_report(unknown, train)
    np.testing.assert_allclose(report.reflector, points, rtol=0, atol=0)


def test_simulated_unknown_points_are_drawn_and_read(ur5):
    """A simulation with the points unknown draws their errors (1 mm) and reads them there."""
    kind = ReflectorsMeasurement(CLUSTER, points_known=False)
    sim = cal.simulate(ur5, 5, seed=3, measure=kind, noise_position=0.0)
    true_points = sim.em.measure(sim.params_true).reflectors
    assert 1e-4 < np.abs(true_points - CLUSTER).max() < 5e-3  # drawn at 1 mm
    assert sim.measurements.kind == kind  # the readings carry the guess, not the truth
    errors = cal.pose_errors(
        sim.truth, _with_points(sim.measurements, true_points), sim.device_M_base
    )
    assert errors.summary().max_position < 1e-12  # noise-free readings of the true points
    np.testing.assert_array_equal(cal.TruthReport.of(sim).reflector, true_points)


def test_predicted_accuracy_of_unknown_points_is_the_markers(clm, sim):
    """3-PRRU, 60 poses, 10 um noise: a MAP fit (38 weak directions held by the prior), in which
    the measured frame's own pose is a gauge (a rigid motion of the points is one): its predicted
    std is the prior's (measured 629 um), while the markers' centroid, moved by the points' own
    columns too, is predicted at the held-out error (measured 3.97 against 4.62 um rms)."""
    train = _as_read(sim.measurements.subset(slice(0, 60)))
    held = sim.truth_measurements.subset(slice(100, 200))
    res = cal.calibrate(clm, train)
    assert res.map_fit and res.weak
    centroid = res.unknowns.em.measure(res.params)
    fks = pp.solve_forward_kinematics_batch(res.model, held.actuators)
    gaps = [
        centroid.point(res.device_M_base * fk.oMplatform) - v.reshape(-1, 3).mean(axis=0)
        for fk, v in zip(fks, held.values, strict=True)
    ]
    held_rms = float(np.sqrt(np.mean(np.sum(np.square(gaps), axis=1))))
    pred = cal.predict_accuracy(res, held.actuators)
    ratio = float(np.sqrt(np.mean(pred.point**2))) / held_rms
    assert 0.5 < ratio < 2.0, ratio  # first order at the estimated noise: 0.86 measured
    assert np.sqrt(np.mean(pred.position**2)) > 20 * held_rms  # the gauge: 136x measured


def test_poses_need_known_points(clm, sim):
    with pytest.raises(MeasurementError, match=r"3 reflectors' points in the measured frame are"):
        poses_from_reflectors(_as_read(sim.measurements.subset(slice(0, 5))))


def test_validation_fits_unknown_points_with_the_frame(clm, sim):
    """The nominal model validated on readings without their points: the points and the frame
    fitted to the file (the nominal model's error: measured 0.18 mm mean, 0.35 mm with the
    points given), not the markers' distance to the frame's origin (0.13 m) that points left at
    the origin would give."""
    truth = sim.truth_measurements.subset(slice(0, 60))
    errors, _ = cal.validate(clm, _as_read(truth))
    with_points, _ = cal.validate(clm, truth)
    mean, given = errors.summary().mean_position, with_points.summary().mean_position
    assert mean < 1e-3
    assert mean < given  # 9 more unknowns fitted to the file


def test_calibration_jacobian_of_unknown_points_matches_finite_differences(ur5, cluster):
    """The calibration's analytic Jacobian (placements, marker points, device) against central
    differences of its weighted residual, away from the start (every unknown ~1e-3)."""
    meas = _as_read(cluster.measurements.subset(slice(0, 8)))
    kind = cal.guess_marker_points(ur5, meas)
    cp = cal.calibration_parameters(pp.build_error_model(ur5, kind))
    problem = cal.CalibrationProblem(cp, meas, cluster.device_M_base, noise_position=MOCAP_NOISE)
    x = np.random.default_rng(8).normal(0, 1e-3, cp.n)
    J = problem.jacobian(x)
    fd = np.column_stack(
        [
            (problem.residual(x + FD_STEP * e) - problem.residual(x - FD_STEP * e)) / (2 * FD_STEP)
            for e in np.eye(cp.n)
        ]
    )
    points = [i for i, n in enumerate(cp.names) if n.startswith("marker")]
    assert len(points) == 12 and np.abs(J[:, points]).max() > 1e3  # R / noise: present
    # residuals of O(1e2) noise units, central differences of 1e-6: measured 1.5e-10 relative;
    # a wrong column is O(1) off (the point columns left out: 0.43)
    assert np.linalg.norm(J - fd) / np.linalg.norm(J) < 1e-6


# ----------------------------------------------- markers of different quality: noise per marker
#: Per-marker noise per axis [m] of a 3-marker cluster: the third read 5x worse than the others
#: (half occluded, or far from the cameras), or all alike.
UNEQUAL, EQUAL = np.array([50e-6, 50e-6, 250e-6]), np.full(3, 50e-6)


def _cluster_with_noise(ur5, stds: np.ndarray, seed: int) -> tuple[Measurements, Measurements]:
    """60 training readings of CLUSTER[:3] as a file gives them (points unknown), each marker
    with its own noise ``stds`` (3,) [m], and 30 noise-free held-out readings of the truth."""
    sim = cal.simulate(
        ur5, 90, seed=seed, measure=ReflectorsMeasurement(CLUSTER[:3]), noise_position=0.0
    )
    m = sim.measurements
    noisy = m.values + np.random.default_rng(seed).normal(size=m.values.shape) * np.repeat(stds, 3)
    train = Measurements(m.actuators[:60], noisy[:60], ReflectorsMeasurement(count=3), m.source)
    return train, sim.truth_measurements.subset(slice(60, 90))


def _held_out_error(result: cal.CalibrationResult, truth: Measurements) -> float:
    """Mean distance [m] of the fitted markers' predictions to the truth's, on held-out poses."""
    points = result.unknowns.em.measure(result.params).reflectors
    return (
        cal.pose_errors(result.model, _with_points(truth, points), result.device_M_base)
        .summary()
        .mean_position
    )


@pytest.mark.parametrize("seed", [0, 1], ids=["seed0", "seed1"])
def test_a_noisier_marker_gets_its_own_noise(ur5, seed):
    """UR5, 3 markers at unknown points, the third with 5x the others' noise (50 / 250 um), 60
    training poses: each marker's estimate within 25 % of its truth (measured within 10 %;
    180 rows each resolve a std to about 6 %) and weighted with it; the held-out error no worse
    than the pooled fit's (measured 0.71x and 0.36x)."""
    train, truth = _cluster_with_noise(ur5, UNEQUAL, seed)
    own = cal.calibrate(ur5, train)
    pooled = cal.calibrate(ur5, train, marker_noise="pooled")
    assert own.marker_noise is not None and own.marker_noise.differ
    names = ("marker1", "marker2", "marker3")
    np.testing.assert_allclose([own.noise_markers[n] for n in names], UNEQUAL, rtol=0.25)
    np.testing.assert_allclose([own.marker_noise.estimate[n] for n in names], UNEQUAL, rtol=0.25)
    assert not own.warnings, own.warnings
    # "m" keeps its meaning, the pooled std: the rms of the markers' own (as the estimate's)
    assert own.noise["m"] == pytest.approx(np.sqrt(np.mean(UNEQUAL**2)), rel=0.25)
    assert pooled.noise_markers == {} and pooled.marker_noise is not None
    assert _held_out_error(own, truth) <= _held_out_error(pooled, truth)
    # the report carries them, the pooled value under "m" as before
    details = cal.cmc_report(own, train).details
    assert details["noise_estimate"]["m"] == own.noise_estimate["m"]
    assert details["noise_estimate"]["markers"] == own.marker_noise.estimate
    assert details["noise_used"]["markers"] == own.noise_markers
    assert (
        details["marker_noise_test"]["differ"] and details["marker_noise_test"]["per_marker_used"]
    )
    text = _noise_text(details)  # the CLI's noise line names each marker's std
    line = (
        r"[\d.]+ um estimated \(pooled\), markers differ \(Bartlett p [\de.-]+\): "
        r"marker1 [\d.]+ um, marker2 [\d.]+ um, marker3 [\d.]+ um used \(\d fits\)"
    )
    assert re.fullmatch(line, text), text


@pytest.mark.parametrize("seed", [0, 1], ids=["seed0", "seed1"])
def test_equal_markers_keep_the_pooled_noise(ur5, seed):
    """The same cluster with equal noise (50 um each): the rule keeps the pooled std (the fit is
    the pooled one, bit for bit in one process), the per-marker estimates within 25 % of each
    other and of the truth (measured within 10 %)."""
    train, _ = _cluster_with_noise(ur5, EQUAL, seed)
    auto = cal.calibrate(ur5, train)
    pooled = cal.calibrate(ur5, train, marker_noise="pooled")
    assert auto.noise_markers == {} and auto.marker_noise is not None
    assert not auto.marker_noise.differ
    np.testing.assert_array_equal(auto.x, pooled.x)
    estimates = np.array(list(auto.marker_noise.estimate.values()))
    assert estimates.max() / estimates.min() < 1.25
    np.testing.assert_allclose(estimates, EQUAL, rtol=0.25)
    assert auto.noise["m"] == pytest.approx(50e-6, rel=0.25)
    text = _noise_text(cal.cmc_report(auto, train).details)
    assert "markers alike (Bartlett p " in text and "pooled std used" in text, text


def test_given_marker_noise_weighs_each_marker(ur5):
    """Per-marker stds given: no estimation of the position noise (one fit), each marker weighted
    with its own, the pooled "m" their rms; what the cross-validation folds are given."""
    train, _ = _cluster_with_noise(ur5, UNEQUAL, 0)
    given = {"marker1": 50e-6, "marker2": 50e-6, "marker3": 250e-6}
    result = cal.calibrate(ur5, train, marker_noise=given)
    assert result.noise_rounds == 1 and result.noise_given["m"] is not None
    assert result.noise["m"] == pytest.approx(np.sqrt(np.mean(UNEQUAL**2)), rel=1e-12)
    assert result.noise_markers == pytest.approx(given, rel=1e-12)
    np.testing.assert_allclose(result.noise_scales, np.repeat(UNEQUAL, 3) / result.noise["m"])


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("median", r'"auto", "pooled" or a std \[m\] per marker'),
        ({"marker1": 1e-4}, r"a positive std \[m\] for each of marker1, marker2, marker3"),
        (
            {"marker1": 1e-4, "marker2": -1e-4, "marker3": 1e-4},
            r"a positive std \[m\] for each of marker1",
        ),
    ],
    ids=["unknown-name", "missing-marker", "negative"],
)
def test_bad_marker_noise_is_refused(ur5, value, match):
    train, _ = _cluster_with_noise(ur5, EQUAL, 0)
    with pytest.raises(InvalidValueError, match=match):
        cal.calibrate(ur5, train, marker_noise=value)


def test_model_selection_weighs_each_marker_with_its_noise(ur5):
    """select_model on the unequal cluster: the kept fit and its folds (given the all-data fit's
    per-marker stds) weigh each marker with its own std, and the scores are in those units: it
    keeps the full level, whose held-out error (against the truth) is no worse than the pooled
    selection's (measured 44 against 62 um). The raw CV position RMS is not the measure: the
    noisy marker's held-out residuals, fitted less, dominate it (measured 151 against 131 um)."""
    train, truth = _cluster_with_noise(ur5, UNEQUAL, 0)
    own = cal.select_model(ur5, train)
    pooled = cal.select_model(ur5, train, marker_noise="pooled")
    assert own.level == pooled.level == "full"
    assert own.result.noise_markers and not pooled.result.noise_markers
    assert _held_out_error(own.result, truth) <= _held_out_error(pooled.result, truth)


def test_a_marker_noise_mapping_needs_a_marker_set(ur5):
    """An empty mapping on data without markers is refused (it would give a NaN noise)."""
    sim = cal.simulate(ur5, 12, seed=0, measure="position", reflector=(0.0, 0.0, 0.05))
    with pytest.raises(InvalidValueError, match=r"the markers of a set of 2 or more"):
        cal.calibrate(ur5, sim.measurements, marker_noise={})
