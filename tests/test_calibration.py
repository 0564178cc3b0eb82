"""Tests of the CMC calibration pipeline: rigid registration, the unknowns (minimal set with the
base frame handed to the device registration), the analytic Jacobian of the fit, simulation,
identification from pose and position data anywhere in the device frame, validation,
compensation, D-optimal pose selection, and the comparison with the conventional model.

Measured figures quoted in comments come from these seeded fixtures (simulation seed 0: 150 poses
over the full actuator range, the first 100 for training, the last 50 held out; default noise
10 um per axis and 20 urad per axis; default errors 1 mm / 1 mrad on every placement).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.exceptions import IdentifiabilityError, InvalidValueError, MeasurementError
from prru_pin.identifiability import RANK_RTOL
from prru_pin.measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements

SEED = 0
N_TRAIN, N_TEST = 100, 50
TRAIN = np.arange(N_TRAIN)
TEST = np.arange(N_TRAIN, N_TRAIN + N_TEST)
#: Reflector point in the measured frame [m] for position measurements (non-zero on purpose).
REFLECTOR = np.array([0.12, 0.05, 0.03])
NOISE_P, NOISE_O = NOISE_POSITION, NOISE_ORIENTATION
#: Held-out acceptance "within 2x the noise": the mean 3-D error of a perfect model against the
#: noise-free truth is 0; against noisy data it would be ~1.6 sigma (mean norm of a 3-D Gaussian),
#: so 2 sqrt(3) sigma is a loose bound that a model off by a fraction of a millimetre fails by far
#: (uncalibrated: ~4 mm, i.e. 100x above it).
HELD_OUT_POSITION = 2 * NOISE_P * math.sqrt(3)
HELD_OUT_ORIENTATION = 2 * NOISE_O * math.sqrt(3)

_AXIS = np.array([1.0, 2.0, 3.0]) / math.sqrt(14.0)
#: Device (laser tracker) placements: base in the device frame.
PLACEMENTS = {
    "identity": pin.SE3.Identity(),
    "2m-90deg": pin.SE3(pin.exp3(np.array([0.0, 0.0, math.pi / 2])), np.array([2.0, 0.0, 0.0])),
    # 10 m away (|t| = 10 exactly), 170 deg about an oblique axis: far from the identity guess
    "10m-170deg-oblique": pin.SE3(
        pin.exp3(math.radians(170.0) * _AXIS), 10.0 * np.array([0.6, -0.7, math.sqrt(0.15)])
    ),
    # tracker hanging above the robot, upside down
    "upside-down": pin.SE3(pin.exp3(np.array([math.pi, 0.0, 0.0])), np.array([0.4, -0.3, 2.5])),
}
PLACEMENT_IDS = list(PLACEMENTS)
MEASURES = [("pose", None), ("position", REFLECTOR)]
MEASURE_IDS = ["pose", "position"]


# --------------------------------------------------------------------------- helpers


def _truth_test(sim, reflector=None) -> Measurements:
    """The noise-free truth of the held-out rows, read at ``reflector`` (kinds of a point)."""
    truth = sim.truth_measurements.subset(TEST)
    if reflector is None:
        return truth
    kind = truth.kind.with_reflector(reflector)
    return Measurements(truth.actuators, truth.values, kind, truth.source)


def _held_out(result, sim, reflector=None) -> cal.PoseErrors:
    """Errors of the calibrated model + identified device frame against the noise-free truth."""
    return cal.pose_errors(result.model, _truth_test(sim, reflector), result.device_M_base)


def _nominal_measurements(clm, measure, reflector, actuators) -> Measurements:
    """Noise-free measurements of the nominal robot with the device frame at the base."""
    em = pp.build_error_model(clm, measure, reflector=reflector)
    sim = cal.simulate(
        clm,
        seed=1,
        measure=measure,
        reflector=reflector,
        actuators=actuators,
        params_true=np.zeros(em.n),
        noise_position=0.0,
        noise_orientation=0.0,
        device_M_base=pin.SE3.Identity(),
    )
    return sim.measurements


def _problem(cp, meas, dMb0=None) -> cal.CalibrationProblem:
    return cal.CalibrationProblem(
        cp,
        meas,
        pin.SE3.Identity() if dMb0 is None else dMb0,
        noise_position=NOISE_P,
        noise_orientation=NOISE_O,
    )


def _scaled_sv(J: np.ndarray) -> np.ndarray:
    """Singular values of J with unit-norm columns, relative to the largest."""
    s = np.linalg.svd(J / np.linalg.norm(J, axis=0), compute_uv=False)
    return s / s[0]


# --------------------------------------------------------------------------- shared setups


@pytest.fixture(scope="module")
def pose_sim(clm) -> cal.Simulation:
    """Default simulation (random tracker placement), 150 poses."""
    return cal.simulate(clm, N_TRAIN + N_TEST, seed=SEED)


@pytest.fixture(scope="module")
def pose_cal(clm, pose_sim) -> cal.CalibrationResult:
    return cal.calibrate(clm, pose_sim.measurements.subset(TRAIN))


@pytest.fixture(scope="module")
def position_sim(clm) -> cal.Simulation:
    return cal.simulate(clm, N_TRAIN + N_TEST, seed=SEED, measure="position", reflector=REFLECTOR)


@pytest.fixture(scope="module")
def position_cal(clm, position_sim) -> cal.CalibrationResult:
    return cal.calibrate(clm, position_sim.measurements.subset(TRAIN), reflector=REFLECTOR)


@pytest.fixture(scope="module")
def placed(clm):
    """Simulation + calibration with the device at a named placement (computed once each)."""
    cache = {}

    def get(name):
        if name not in cache:
            sim = cal.simulate(clm, N_TRAIN + N_TEST, seed=SEED, device_M_base=PLACEMENTS[name])
            cache[name] = (sim, cal.calibrate(clm, sim.measurements.subset(TRAIN)))
        return cache[name]

    return get


# --------------------------------------------------------------------------- registration


def _point_set(kind: str, rng) -> np.ndarray:
    if kind == "20-random":
        return rng.uniform(-0.5, 0.5, (20, 3))
    if kind == "3-points":
        return rng.uniform(-0.5, 0.5, (3, 3))
    # coplanar: the third singular value of the cross-covariance is 0, so the proper-rotation
    # sign correction decides the answer
    pts = rng.uniform(-0.5, 0.5, (8, 3))
    pts[:, 2] = 0.1
    return pts


@pytest.mark.parametrize("kind", ["20-random", "3-points", "coplanar"], ids=str)
@pytest.mark.parametrize("name", PLACEMENT_IDS, ids=PLACEMENT_IDS)
def test_register_points_recovers_a_known_transform(name, kind, rng):
    M = PLACEMENTS[name]
    a = _point_set(kind, rng)
    b = a @ M.rotation.T + M.translation
    got = cal.register_points(a, b)
    # noise-free: SVD of a 3x3 matrix and 10 m coordinates, rounding ~1e-15 (measured <= 2e-15)
    assert np.abs(got.rotation - M.rotation).max() <= 1e-12
    assert np.abs(got.translation - M.translation).max() <= 1e-12
    assert np.linalg.det(got.rotation) == pytest.approx(1.0, abs=1e-12)  # proper rotation


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("2-points", r"needs >= 3 matching points, got \(2, 3\) and \(2, 3\)"),
        ("shape-mismatch", r"needs >= 3 matching points, got \(5, 3\) and \(4, 3\)"),
        ("not-3d", r"needs >= 3 matching points, got \(5, 2\)"),
        ("collinear", r"collinear: the frame is undetermined"),
        ("coincident", r"collinear: the frame is undetermined"),
    ],
    ids=["2-points", "shape-mismatch", "not-3d", "collinear", "coincident"],
)
def test_register_points_rejects_degenerate_point_sets(case, match, rng):
    M = PLACEMENTS["2m-90deg"]
    if case == "2-points":
        a = rng.uniform(-1, 1, (2, 3))
    elif case == "collinear":
        a = np.outer(rng.uniform(-1, 1, 6), [0.3, -0.5, 0.8]) + np.array([0.1, 0.2, 0.3])
    elif case == "coincident":
        a = np.tile([0.1, 0.2, 0.3], (6, 1))
    else:
        a = rng.uniform(-1, 1, (5, 3 if case != "not-3d" else 2))
    if case == "not-3d":
        b = a.copy()
    else:
        b = a @ M.rotation.T + M.translation
        b = b[:4] if case == "shape-mismatch" else b
    with pytest.raises(MeasurementError, match=match):
        cal.register_points(a, b)


# --------------------------------------------------------------------------- the unknowns


@pytest.fixture(scope="module", params=MEASURES, ids=MEASURE_IDS)
def unknowns(request, clm, workspace):
    """(calibration parameters, nominal noise-free measurements over the workspace)."""
    measure, reflector = request.param
    em = pp.build_error_model(clm, measure, reflector=reflector)
    return cal.calibration_parameters(em), _nominal_measurements(
        clm, measure, reflector, workspace.actuators
    )


def test_calibration_parameters_counts_and_removed_base(unknowns):
    cp, _ = unknowns
    em = cp.em
    # 60 (pose) / 57 (position) minimal = 54 / 51 placement parameters + 6 device unknowns
    n_min = 60 if em.kind.name == "pose" else 57
    assert cp.minimal.n == n_min
    assert len(cp.indices) == n_min - 6 and cp.n == n_min
    assert len(cp.removed_base) == 6
    removed = [r.name for r in cp.removed_base]
    assert len(set(removed)) == 6
    assert set(removed) <= set(cp.minimal.names), "the 6 come out of the minimal set"
    assert set(removed).isdisjoint(cp.names)
    assert set(cp.minimal.indices) == set(cp.indices) | {em.index(n) for n in removed}
    for r, c in zip(cp.removed_base, ("vx", "vy", "vz", "wx", "wy", "wz"), strict=True):
        assert r.reason == f"base-frame {c}: absorbed by the device registration"
    # names / units: placement parameters in full-vector order, then the device twist
    assert cp.names[:-6] == tuple(em.names[i] for i in cp.indices)
    assert cp.names[-6:] == tuple(f"device.{c}" for c in ("vx", "vy", "vz", "wx", "wy", "wz"))
    assert cp.units[-6:] == ("m",) * 3 + ("rad",) * 3
    assert cp.units[:-6] == tuple(em.units[i] for i in cp.indices)
    assert np.all(np.diff(cp.indices) > 0)
    full, xi = cp.split(np.arange(1.0, cp.n + 1))
    np.testing.assert_array_equal(full[cp.indices], np.arange(1.0, cp.n - 5))
    np.testing.assert_array_equal(np.delete(full, cp.indices), 0.0)
    np.testing.assert_array_equal(xi, np.arange(cp.n - 5.0, cp.n + 1))


def test_unknowns_are_identifiable_over_the_workspace(unknowns):
    cp, meas = unknowns
    J = _problem(cp, meas).jacobian(np.zeros(cp.n))
    assert J.shape == (meas.n * cp.em.kind.dim, cp.n)
    sv = _scaled_sv(J)
    # measured smallest relative singular value: 6.8e-6 pose, 4.6e-8 position (60 poses)
    assert sv[-1] > 10 * RANK_RTOL
    assert pp.check_identifiable(J, cp.names) is None


@pytest.mark.parametrize("k", range(6), ids=["vx", "vy", "vz", "wx", "wy", "wz"])
def test_adding_back_a_removed_base_parameter_is_redundant_with_the_device(unknowns, k):
    cp, meas = unknowns
    added = cp.em.index(cp.removed_base[k].name)
    aug = dataclasses.replace(
        cp,
        indices=np.array(sorted([*cp.indices, added])),
        names=(),  # names are not used by the Jacobian
    )
    J = _problem(aug, meas).jacobian(np.zeros(aug.n))
    sv = _scaled_sv(J)
    # exactly one direction lost: rounding (measured <= 7e-14), the rest as before (> 1e-8)
    assert sv[-1] <= 1e-12
    assert sv[-2] > 10 * RANK_RTOL
    # control: without the device columns the same placement parameters are identifiable
    # (measured >= 1e-7 relative). With the unknowns full rank without the added column, the
    # lost direction must use both the added base parameter and the device registration.
    assert _scaled_sv(J[:, :-6])[-1] > 10 * RANK_RTOL
    v = np.linalg.svd(J / np.linalg.norm(J, axis=0))[2][-1]
    pos = int(np.searchsorted(aug.indices, added))
    # spread over ~60 unit-scaled columns (measured |v| on the added one 0.02 .. 0.3)
    assert abs(v[pos]) > 1e-3 and np.linalg.norm(v[-6:]) > 1e-3


# --------------------------------------------------------------------------- Jacobian of the fit


@pytest.fixture(scope="module", params=MEASURES, ids=MEASURE_IDS)
def small_problem(request, clm):
    """A 12-pose noisy problem, registered like calibrate does."""
    measure, reflector = request.param
    sim = cal.simulate(clm, 12, seed=4, measure=measure, reflector=reflector)
    cp = cal.calibration_parameters(sim.em)
    kind = None if reflector is None else sim.measurements.kind.with_reflector(reflector)
    dMb0 = cal.initial_registration(clm, sim.measurements, kind=kind)
    return cp, _problem(cp, sim.measurements, dMb0)


@pytest.mark.parametrize("at", ["zero", "random"], ids=str)
def test_problem_jacobian_matches_central_differences(small_problem, at):
    cp, problem = small_problem
    x0 = np.zeros(cp.n) if at == "zero" else np.random.default_rng(3).normal(0.0, 1e-3, cp.n)
    J = problem.jacobian(x0)
    # step 1e-5 [m, rad]: truncation ~h^2 |r'''| ~1e-10 relative; the residual carries the FK's
    # closure tolerance (1e-12 / 1e-5 noise weight = 1e-7), i.e. ~5e-3 absolute per entry after
    # dividing by 2h, against entries ~1e5. Measured 1.4e-9 (x = 0), 3e-9 (x != 0); a wrong
    # device or Jexp6 term would give O(1e-3) or more.
    h = 1e-5
    Jfd = np.column_stack(
        [
            (problem.residual(x0 + h * e) - problem.residual(x0 - h * e)) / (2 * h)
            for e in np.eye(cp.n)
        ]
    )
    rel = np.linalg.norm(J - Jfd) / np.linalg.norm(J)
    assert rel <= 1e-6, rel
    # the device columns alone (the part calibrate adds to the identification Jacobian)
    rel_dev = np.linalg.norm(J[:, -6:] - Jfd[:, -6:]) / np.linalg.norm(J[:, -6:])
    assert rel_dev <= 1e-6, rel_dev


# --------------------------------------------------------------------------- simulation


def test_simulate_default_errors_are_a_few_millimetres(clm, pose_sim):
    sim = pose_sim
    assert sim.measurements.n == N_TRAIN + N_TEST and sim.measurements.kind.name == "pose"
    errors = cal.pose_errors(clm, sim.truth_measurements, sim.device_M_base).summary()
    mean = errors.mean_position
    # measured 3.9 mm (1 mm / 1 mrad on every placement, lever arms ~0.3 m)
    assert 1e-3 < mean < 10e-3, f"uncalibrated mean position error {mean * 1e3:.2f} mm"
    # the truth is nominal + params_true, measured noise-free in the device frame
    fk = pp.solve_forward_kinematics(sim.truth, sim.measurements.actuators[0], sim.q_true[0])
    np.testing.assert_allclose(
        pin.SE3ToXYZQUAT(sim.device_M_base * fk.oMplatform),
        sim.truth_measurements.values[0],
        atol=1e-12,
    )
    assert np.array_equal(
        sim.truth.model.jointPlacements[1].homogeneous,
        sim.em.apply(sim.params_true).model.jointPlacements[1].homogeneous,
    )


@pytest.mark.parametrize(
    ("measure", "noise_p", "noise_o"),
    [("pose", NOISE_P, NOISE_O), ("pose", 5e-5, 1e-4), ("position", 3e-5, NOISE_O)],
    ids=["pose-default", "pose-50um-100urad", "position-30um"],
)
def test_simulate_noise_has_the_requested_std(clm, measure, noise_p, noise_o):
    n = 200
    reflector = REFLECTOR if measure == "position" else None
    kwargs = {} if noise_p == NOISE_P else {"noise_position": noise_p, "noise_orientation": noise_o}
    sim = cal.simulate(clm, n, seed=11, measure=measure, reflector=reflector, **kwargs)
    clean = sim.truth_measurements.values
    dp = sim.measurements.values[:, :3] - clean[:, :3]
    # 600 samples: the std estimate scatters by 1/sqrt(2 * 600) = 3 %; 20 % is ~7 sigma
    assert np.std(dp) == pytest.approx(noise_p, rel=0.2)
    assert np.abs(dp.mean(axis=0)).max() <= 4 * noise_p / math.sqrt(n)  # unbiased (4 sigma)
    if measure == "pose":
        dw = np.array(
            [
                pin.log3(pin.XYZQUATToSE3(c).rotation.T @ pin.XYZQUATToSE3(m).rotation)
                for c, m in zip(clean, sim.measurements.values, strict=True)
            ]
        )
        assert np.std(dw) == pytest.approx(noise_o, rel=0.2)
        assert np.abs(dw.mean(axis=0)).max() <= 4 * noise_o / math.sqrt(n)
    else:
        # no orientation columns: the readings are points only
        assert sim.measurements.kind.columns == ("x", "y", "z")
        assert sim.measurements.values.shape == clean.shape == (n, 3)


# --------------------------------------------------------------------------- calibration (pose)


def test_calibrate_pose_held_out_within_the_noise(clm, pose_sim, pose_cal):
    res = pose_cal
    held = _held_out(res, pose_sim).summary()
    # measured 5.2 um / 11 urad mean (noise 10 um, 20 urad per axis)
    assert held.mean_position <= HELD_OUT_POSITION, held
    assert held.mean_orientation <= HELD_OUT_ORIENTATION, held
    uncal = cal.pose_errors(clm, _truth_test(pose_sim), pose_sim.device_M_base).summary()
    assert held.mean_position * 100 <= uncal.mean_position, (held, uncal)
    # why predictions are compared, not frames: the calibrated base stays where the 6 removed
    # minimal parameters leave it (nominal), so the true robot's base-frame error lives in the
    # identified device frame (measured 7.7 mm / 18.7 mrad away from the true one)
    gauge = pin.log6(res.device_M_base.actInv(pose_sim.device_M_base)).vector
    assert np.abs(gauge).max() > 1e-4, gauge


def test_calibrate_pose_result_fields(clm, pose_cal):
    res, cp = pose_cal, pose_cal.unknowns
    assert cp.n == 60 and res.x.shape == res.std.shape == (60,)
    # Levenberg-Marquardt ran and reported its work (measured 44 Jacobians, 50 residuals)
    assert 1 <= res.fit.iterations <= res.fit.nfev <= 50
    assert res.fit.cost_final < 1e-2 * res.fit.cost_initial
    # reduced chi-square at the solution: 1 for the right noise model; dof = 600 - 60 scatters it
    # by sqrt(2 / 540) = 6 %, so +-20 % is > 3 sigma (measured 0.998)
    chi2 = 2 * res.fit.cost_final / (N_TRAIN * 6 - cp.n)
    assert 0.8 <= chi2 <= 1.2, chi2
    # training rms per axis ~ the noise * sqrt(dof / rows) (measured 9.7 um, 18.5 urad)
    assert res.rms_position == pytest.approx(NOISE_P, rel=0.2)
    assert res.rms_orientation == pytest.approx(NOISE_O, rel=0.2)
    assert np.all(np.isfinite(res.std)) and np.all(res.std > 0)
    assert math.isfinite(res.condition_number) and res.condition_number > 1
    assert res.observability_index > 0 and res.fit.seconds > 0
    # the full vector: identified entries only; the 6 base parameters stay at nominal
    np.testing.assert_array_equal(res.params[cp.indices], res.x[:-6])
    np.testing.assert_array_equal(np.delete(res.params, cp.indices), 0.0)
    # the calibrated model is the nominal one with those errors applied, and it differs
    moved = max(
        np.abs(pin.log6(a.actInv(b)).vector).max()
        for a, b in zip(clm.model.jointPlacements, res.model.model.jointPlacements, strict=True)
    )
    assert moved > 1e-4, moved  # errors are ~1 mm / 1 mrad
    rebuilt = cp.em.apply(res.params).model
    for a, b in zip(rebuilt.jointPlacements, res.model.model.jointPlacements, strict=True):
        np.testing.assert_array_equal(a.homogeneous, b.homogeneous)  # the same computation
    assert res.q.shape == (N_TRAIN, clm.nq)
    # device frame: refined from the registration by exp6 of the last 6 unknowns
    np.testing.assert_allclose(
        (res.device_M_base_initial * pin.exp6(res.x[-6:])).homogeneous,
        res.device_M_base.homogeneous,
        atol=1e-15,
    )


def test_report_payload_lists_unknowns_and_removed(pose_cal, pose_sim):
    payload = cal.cmc_report(pose_cal, pose_sim.measurements.subset(TRAIN)).to_dict()
    details = payload["details"]
    assert (payload["n_unknowns"], details["n_minimal_with_base"]) == (60, 60)
    assert [p["name"] for p in payload["parameters"]] == list(pose_cal.unknowns.names)
    assert len(details["removed_for_device_frame"]) == 6
    # training errors against the noisy data: ~1.6 sigma mean norm (measured ~15 um)
    assert payload["training_errors"]["mean_position"] <= HELD_OUT_POSITION


@pytest.mark.parametrize("name", PLACEMENT_IDS, ids=PLACEMENT_IDS)
def test_calibrate_device_frame_anywhere(placed, name):
    sim, res = placed(name)
    held = _held_out(res, sim).summary()
    # measured 4.3-4.5 um / 10-12 urad for all four placements
    assert held.mean_position <= HELD_OUT_POSITION, held
    assert held.mean_orientation <= HELD_OUT_ORIENTATION, held
    # same accuracy as with the device at the base: the same noise numbers (drawn in device
    # axes) are rotated relative to the robot, statistically equal (measured within 6 %)
    ref_sim, ref_res = placed("identity")
    ref = _held_out(ref_res, ref_sim).summary()
    assert held.mean_position == pytest.approx(ref.mean_position, rel=0.3)
    assert held.mean_orientation == pytest.approx(ref.mean_orientation, rel=0.3)


@pytest.mark.parametrize("prior", [None, cal.DEFAULT_PRIOR], ids=["ml", "map"])
def test_calibrate_is_equivariant_under_a_change_of_device_frame(clm, placed, prior):
    """The same data expressed in a frame 10 m / 170 deg away gives the same calibration: the
    unknowns are right perturbations of the registration, so only the registration moves (the
    prior is on the placements, which no device frame changes)."""
    sim, _ = placed("identity")
    T = PLACEMENTS["10m-170deg-oblique"]
    m = sim.measurements.subset(TRAIN)
    moved = np.array([pin.SE3ToXYZQUAT(T * pin.XYZQUATToSE3(v)) for v in m.values])
    res = cal.calibrate(clm, m, prior=prior)
    res_T = cal.calibrate(clm, Measurements(m.actuators, moved), prior=prior)
    # rounding of 10 m coordinates (~2e-15 m in data of 1e-5 noise): the maximum-likelihood fit
    # takes the same LM path (measured 5e-13 on unknowns up to 0.05, the same evaluations); the
    # MAP fit stops by MINPACK's ftol, which the rounding can reach one iteration apart
    # (measured 6e-10 and 5.5e-9, 5 and 6 evaluations, at most 9e-6 of an unknown's std): the
    # same point to far below its own uncertainty, 1e-3 of each unknown's std
    np.testing.assert_array_less(np.abs(res_T.x - res.x), 1e-3 * res.std)
    if prior is None:
        np.testing.assert_allclose(res_T.x, res.x, rtol=0, atol=1e-9)
        assert res_T.fit.nfev == res.fit.nfev
    d = pin.log6(res_T.device_M_base.actInv(T * res.device_M_base)).vector
    # the registration of the MAP fit moves with its unknowns: measured 5.5e-9, 1e-7 is 20x that
    # and far below the 1e-5 noise
    assert np.abs(d).max() <= (1e-9 if prior is None else 1e-7), d


# --------------------------------------------------------------------------- calibration (position)


def test_calibrate_position_with_reflector(clm, position_sim, position_cal):
    res = position_cal
    assert res.unknowns.n == 57 and res.unknowns.em.kind.name == "position"
    np.testing.assert_array_equal(res.unknowns.em.kind.reflector, REFLECTOR)
    held = _held_out(res, position_sim, reflector=REFLECTOR)
    s = held.summary()
    # measured 6.4 um mean, 25 um max (noise 10 um per axis)
    assert s.mean_position <= HELD_OUT_POSITION, s
    assert np.isnan(s.mean_orientation) and np.all(np.isnan(held.orientation))
    assert math.isnan(res.rms_orientation)
    assert res.rms_position == pytest.approx(NOISE_P, rel=0.25)  # measured 9.2 um
    # reduced chi-square, dof 300 - 57: scatter 9 %, +-30 % is > 3 sigma (measured 1.06)
    chi2 = 2 * res.fit.cost_final / (N_TRAIN * 3 - 57)
    assert 0.7 <= chi2 <= 1.3, chi2
    uncal = cal.pose_errors(
        clm, _truth_test(position_sim, REFLECTOR), position_sim.device_M_base
    ).summary()
    assert s.mean_position * 100 <= uncal.mean_position, (s, uncal)


@pytest.mark.parametrize(("measure", "reflector"), MEASURES, ids=MEASURE_IDS)
def test_calibrate_noise_free_is_exact(clm, measure, reflector):
    """Completeness through the whole pipeline (registration included): noise-free data of a
    robot with every placement wrong are reproduced to the FK's closure tolerance."""
    sim = cal.simulate(
        clm,
        N_TRAIN + N_TEST,
        seed=SEED,
        measure=measure,
        reflector=reflector,
        noise_position=0.0,
        noise_orientation=0.0,
    )
    # prior=None: completeness is a property of the maximum-likelihood fit (a prior pulls the
    # weak directions towards nominal, by design)
    res = cal.calibrate(clm, sim.measurements.subset(TRAIN), reflector=reflector, prior=None)
    held = _held_out(res, sim, reflector=reflector)
    # measured max 4.6e-13 m, 2.0e-12 rad (pose), 8.2e-13 m (position); closure tolerance 1e-12
    assert held.position.max() <= 1e-8, held.summary()
    if measure == "pose":
        assert held.orientation.max() <= 1e-8, held.summary()


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("measure", "reflector", "n", "n_unknowns", "need"),
    [("pose", None, 9, 60, 10), ("position", REFLECTOR, 18, 57, 19)],
    ids=["pose-9-of-10", "position-18-of-19"],
)
def test_calibrate_too_few_poses(
    clm, pose_sim, position_sim, measure, reflector, n, n_unknowns, need
):
    sim = pose_sim if measure == "pose" else position_sim
    meas = sim.measurements.subset(np.arange(n))
    with pytest.raises(
        MeasurementError,
        match=rf"{n} poses for {n_unknowns} unknowns: at least {need} poses are needed",
    ):
        cal.calibrate(clm, meas, reflector=reflector)
    # the fewest poses whose rows reach the unknowns: ceil(n_unknowns / rows per pose)
    assert meas.kind.dim == (6 if measure == "pose" else 3)
    assert cal.min_poses(n_unknowns, meas.kind.dim) == need


@pytest.fixture(scope="module")
def one_pose_30_times(clm) -> cal.Simulation:
    row = cal.simulate(clm, 1, seed=5).measurements.actuators
    return cal.simulate(clm, seed=5, actuators=np.repeat(row, 30, axis=0))


@pytest.mark.parametrize("registration", ["registered", "given"], ids=str)
def test_calibrate_degenerate_pose_data(clm, one_pose_30_times, registration):
    """30 noisy copies of one pose: the device frame is fixed by one pose, the robot is not."""
    sim = one_pose_30_times
    dMb = None if registration == "registered" else sim.device_M_base
    # the unseen directions are a basis of a null space: any unknown may lead them, the device's too
    name = r"(limb[123]_(p|r[1-4])|platform\w*|device)\.[vw][xyz]"
    with pytest.raises(
        IdentifiabilityError,
        match=rf"identify only 6 of 60 parameter directions; unseen directions: "
        rf"[+-]\d\.\d\d {name}",
    ) as info:
        cal.calibrate(clm, sim.measurements, device_M_base=dMb, prior=None)
    # one pose has 6 rows: 6 directions seen, 54 named as unseen
    assert (info.value.rank, info.value.required) == (6, 60)
    assert len(info.value.directions) == 54


def test_degenerate_pose_data_with_a_prior_calibrate_what_they_see(clm, one_pose_30_times):
    """With the default prior the same data are not refused: the device frame is determined (one
    pose fixes it) and every placement direction is weak, held at the prior and reported."""
    res = cal.calibrate(clm, one_pose_30_times.measurements)
    assert res.map_fit and len(res.weak) == 54
    assert all(w.relative_std > 0.99 for w in res.weak)  # the data say nothing about them
    assert np.abs(res.params).max() <= 3e-3  # held near the 1 mm / 1 mrad prior


def test_degenerate_position_data_cannot_be_registered(clm):
    row = cal.simulate(clm, 1, seed=5).measurements.actuators
    sim = cal.simulate(
        clm, seed=5, measure="position", reflector=REFLECTOR, actuators=np.repeat(row, 30, axis=0)
    )
    # one point (measured 30 times) does not fix a frame
    with pytest.raises(MeasurementError, match=r"collinear: the frame is undetermined"):
        cal.calibrate(clm, sim.measurements, reflector=REFLECTOR)


# --------------------------------------------------------------------------- validation


def test_validate_and_pose_errors(clm, pose_sim, pose_cal):
    test = pose_sim.measurements.subset(TEST)
    errors, dMb = cal.validate(pose_cal.model, test, device_M_base=pose_cal.device_M_base)
    assert dMb is pose_cal.device_M_base
    s = errors.summary()
    flat = {
        "mean_position": s.mean_position,
        "max_position": s.max_position,
        "mean_orientation": s.mean_orientation,
        "max_orientation": s.max_orientation,
    }
    # the four flat figures, then the statistics of each quantity (tests/test_validate.py)
    assert set(s.to_dict()) == {*flat, "position", "orientation", "points"}
    assert {k: s.to_dict()[k] for k in flat} == flat
    assert s.mean_position == pytest.approx(np.mean(errors.position), rel=1e-15)
    assert s.max_position == np.max(errors.position)
    assert s.mean_orientation == pytest.approx(np.mean(errors.orientation), rel=1e-15)
    assert s.max_orientation == np.max(errors.orientation)
    assert s.mean_position <= s.max_position
    # one row by hand: distance between device_M_base * FK and the measured pose
    fk = pp.solve_forward_kinematics(pose_cal.model, test.actuators[3], pose_cal.q[-1])
    meas = pin.XYZQUATToSE3(test.values[3])
    pred = pose_cal.device_M_base * fk.oMplatform
    # the hand's FK and validate's are two solves, each closed to 1e-12 (inf-norm) from other
    # starts: their poses differ by up to the closure condition (~20) times that
    assert errors.position[3] == pytest.approx(
        np.linalg.norm(pred.translation - meas.translation), abs=1e-10
    )
    assert errors.orientation[3] == pytest.approx(
        np.linalg.norm(pin.log3(pred.rotation.T @ meas.rotation)), abs=1e-10
    )
    # against noisy data: the calibrated model's error is noise-dominated (mean norm of a 3-D
    # Gaussian is 1.6 sigma = 16 um; measured ~17 um) ...
    assert NOISE_P <= s.mean_position <= HELD_OUT_POSITION, s
    # ... the nominal one, even with its own best registration (6 parameters fitted to the file),
    # stays far off (measured ~0.3 mm)
    nominal, _ = cal.validate(clm, test)
    assert nominal.summary().mean_position >= 10 * s.mean_position


def test_pose_errors_of_position_data(position_sim, position_cal):
    errors, _ = cal.validate(
        position_cal.model,
        position_sim.measurements.subset(TEST),
        device_M_base=position_cal.device_M_base,
        reflector=REFLECTOR,
    )
    s = errors.summary()
    assert math.isnan(s.mean_orientation) and math.isnan(s.max_orientation)
    assert s.max_position == np.max(errors.position) > 0


# --------------------------------------------------------------------------- compensation


@pytest.fixture(scope="module")
def targets(clm) -> np.ndarray:
    """20 task targets (z, rx, ry) of the nominal robot in a +-80 mm actuator box."""
    ws = pp.sample_workspace(clm, 20, seed=99, half_range=0.08)
    data = clm.model.createData()
    out = []
    for q in ws.q:
        pin.framesForwardKinematics(clm.model, data, q)
        out.append(pp.pose_components(data.oMf[clm.measured_frame_id])[[2, 3, 4]])
    return np.array(out)


def test_compensation_with_the_calibrated_model(clm, pose_sim, pose_cal, targets):
    true_dMb = pose_sim.device_M_base
    nominal = cal.compensate(
        clm, pose_sim.truth, targets, device_M_model=true_dMb, device_M_truth=true_dMb
    )
    calibrated = cal.compensate(
        pose_cal.model,
        pose_sim.truth,
        targets,
        device_M_model=pose_cal.device_M_base,
        device_M_truth=true_dMb,
    )
    assert calibrated.task_errors.shape == (len(targets), 3)
    assert calibrated.commands.shape == (len(targets), 3)
    np.testing.assert_array_equal(calibrated.targets, targets)
    worst_nom = np.abs(nominal.task_errors).max(axis=0)
    worst_cal = np.abs(calibrated.task_errors).max(axis=0)
    # measured worst z, rx, ry: nominal 3.6 mm, 9.5 mrad, 6.2 mrad; calibrated 3.9 um, 7.3 urad,
    # 16 urad (ratios ~900, 1300, 390)
    ratio = worst_nom / worst_cal
    assert np.all(ratio >= 50), f"nominal {worst_nom}, calibrated {worst_cal}, ratio {ratio}"
    # the calibrated model also predicts where the platform goes (measured 4.1 um mean)
    assert calibrated.position_errors.mean() <= HELD_OUT_POSITION
    # a stronger baseline: the nominal model with its own best-fit device frame (6 parameters
    # fitted to the training data) still loses by >= 10x (measured ratios 29, 34, 41)
    _, dMb_nominal = cal.validate(clm, pose_sim.measurements.subset(TRAIN))
    registered = cal.compensate(
        clm, pose_sim.truth, targets, device_M_model=dMb_nominal, device_M_truth=true_dMb
    )
    worst_reg = np.abs(registered.task_errors).max(axis=0)
    assert np.all(worst_reg >= 10 * worst_cal), f"registered nominal {worst_reg}"


# --------------------------------------------------------------------------- pose selection

N_POOL, N_SELECT = 300, 40
RANDOM_SEEDS = [0, 1, 2, 3, 4]


@pytest.fixture(scope="module")
def pool(clm) -> pp.WorkspaceSamples:
    return pp.sample_workspace(clm, N_POOL, seed=11)


@pytest.fixture(scope="module")
def d_optimal(clm, pool) -> np.ndarray:
    return cal.select_poses(clm, pool.q, N_SELECT)


@pytest.fixture(scope="module")
def design(clm, pool):
    """log det of the noise-weighted information matrix of the unknowns and the mean predicted
    std of the unknowns [m and rad, both ~1e-2 here] for a set of pool indices."""
    cp = cal.calibration_parameters(pp.build_error_model(clm, "pose"))

    def metrics(idx):
        meas = _nominal_measurements(clm, "pose", None, pool.actuators[idx])
        J = _problem(cp, meas).jacobian(np.zeros(cp.n))
        info = J.T @ J
        sign, logdet = np.linalg.slogdet(info)
        assert sign > 0
        return logdet, float(np.mean(np.sqrt(np.diag(np.linalg.inv(info)))))

    return metrics


@pytest.fixture(scope="module")
def d_optimal_calibrated(clm, pool, d_optimal) -> cal.CalibrationResult:
    sim = cal.simulate(clm, seed=3, actuators=pool.actuators[d_optimal])
    return cal.calibrate(clm, sim.measurements)


def test_select_poses_returns_distinct_pool_indices(d_optimal):
    assert d_optimal.shape == (N_SELECT,)
    assert len(set(d_optimal.tolist())) == N_SELECT
    assert d_optimal.min() >= 0 and d_optimal.max() < N_POOL


@pytest.mark.parametrize("n", [0, N_POOL + 1], ids=["zero", "more-than-pool"])
def test_select_poses_rejects_bad_counts(clm, pool, n):
    with pytest.raises(InvalidValueError, match=rf"n = {n} is invalid; expected 1 \.\. {N_POOL}"):
        cal.select_poses(clm, pool.q, n)


@pytest.mark.parametrize("seed", RANDOM_SEEDS, ids=[f"random-seed{s}" for s in RANDOM_SEEDS])
def test_d_optimal_poses_beat_random_ones(clm, pool, d_optimal, design, d_optimal_calibrated, seed):
    random = np.random.default_rng(seed).choice(N_POOL, N_SELECT, replace=False)
    ld_d, std_d = design(d_optimal)
    ld_r, std_r = design(random)
    # measured log det: D-optimal 989, random 930-943 (a factor e^46 in the information volume);
    # predicted mean std: 0.017 vs 0.027-0.034
    assert ld_d > ld_r, f"log det D-optimal {ld_d:.1f}, random {ld_r:.1f}"
    assert std_d < std_r, f"mean std D-optimal {std_d:.4f}, random {std_r:.4f}"
    # the same on a calibration of simulated data (same true robot, noise): mean result.std
    # measured 0.019 (D-optimal) vs 0.031 (random, seed 0)
    sim = cal.simulate(clm, seed=3, actuators=pool.actuators[random])
    res = cal.calibrate(clm, sim.measurements)
    cal_d, cal_r = d_optimal_calibrated.std.mean(), res.std.mean()
    assert cal_d < cal_r, f"calibrated mean std D-optimal {cal_d:.4f}, random {cal_r:.4f}"


# --------------------------------------------------------------------------- conventional model


def test_cmc_beats_the_conventional_model(clm, pose_sim, pose_cal):
    conv = cal.calibrate_conventional(clm, pose_sim.measurements.subset(TRAIN))
    conv_err = cal.pose_errors(conv.model, _truth_test(pose_sim), conv.device_M_base).summary()
    cmc_err = _held_out(pose_cal, pose_sim).summary()
    # measured held-out mean: CMC 5.2 um, conventional 65 um (ratio 12.5; the conventional
    # model cannot represent axis tilts and U-joint offsets, and keeps the limb-plane offsets
    # at nominal, so its floor is set by the 1 mm / 1 mrad errors, not by the noise)
    assert cmc_err.mean_position < conv_err.mean_position / 10, (cmc_err, conv_err)


def test_calibrate_conventional_needs_orientations(clm, position_sim):
    with pytest.raises(
        MeasurementError,
        match=r"it needs pose readings, with the columns x, y, z, qx, qy, qz, qw \(this data "
        r"holds position readings: use --model cmc for them\)",
    ):
        cal.calibrate_conventional(clm, position_sim.measurements)


def test_calibrate_conventional_says_it_is_the_prru_limb_model_first():
    ur5 = pp.load_model(
        pp.locate_example_robot("ur_description/urdf/ur5_joint_limited_robot.urdf"),
        measured_frame="tool0",
    )
    # position readings: the robot is refused before the readings are (nothing to fix there)
    meas = cal.simulate(ur5, 3, seed=1, measure="position").measurements
    with pytest.raises(
        InvalidValueError,
        match=r"the conventional model is the 3-PRRU's inverse-kinematics limb model.*a robot "
        r"without such limbs \(a serial arm, another mechanism\) has no conventional model: use "
        r"--model cmc",
    ):
        cal.calibrate_conventional(ur5, meas)


# --------------------------------------------------------------------------- noise from the data


@pytest.fixture(scope="module")
def millimetre_sim(clm) -> cal.Simulation:
    """A mocap's noise: 1 mm, 2 mrad per axis, 60 training poses (seeded)."""
    return cal.simulate(clm, 90, seed=5, noise_position=1e-3, noise_orientation=2e-3)


def test_noise_is_estimated_from_the_residuals(clm, millimetre_sim):
    result = cal.calibrate(clm, millimetre_sim.measurements.subset(np.arange(60)))
    assert result.noise_given == {"m": None, "rad": None}
    # 60 poses x 3 rows per unit, the effective unknowns removed: the estimate's spread is
    # ~ 1 / sqrt(2 * 180) = 5 %; 20 % is 4 of those (the start was the nominal model's
    # residual rms, not the 10 um of the tracker default)
    assert result.noise_estimate["m"] == pytest.approx(1e-3, rel=0.2)
    assert result.noise_estimate["rad"] == pytest.approx(2e-3, rel=0.2)
    # settled: the fit weighs with its own estimate, within the stated tolerance
    for unit, used in result.noise.items():
        assert used == pytest.approx(result.noise_estimate[unit], rel=cal.identify.NOISE_RTOL)
    assert 1 < result.noise_rounds <= cal.NOISE_ROUNDS
    assert result.noise_check.plausible
    assert result.warnings == ()
    # a MAP fit pays for fewer unknowns than it has
    assert result.map_fit and result.effective_unknowns < result.unknowns.n


def test_a_given_noise_is_kept_and_judged(clm, millimetre_sim):
    train = millimetre_sim.measurements.subset(np.arange(60))
    result = cal.calibrate(clm, train, noise_position=1e-5, noise_orientation=2e-5)
    assert result.noise == {"m": 1e-5, "rad": 2e-5}
    assert result.noise_given == {"m": 1e-5, "rad": 2e-5}
    assert result.noise_rounds == 1
    # the estimate is still reported (measured 0.94 mm: 20 % as by default), and the warning
    # names it and how to get it by default
    assert result.noise_estimate["m"] == pytest.approx(1e-3, rel=0.2)
    (line,) = [w for w in result.warnings if "reduced chi-square" in w]
    assert "leave --noise-position and --noise-orientation out" in line


def test_robust_loss_with_outliers_at_an_unknown_noise(clm, millimetre_sim):
    train = millimetre_sim.measurements.subset(np.arange(60))
    truth = millimetre_sim.truth_measurements.subset(np.arange(60, 90))
    rows = [4, 19, 33, 47]
    values = train.values.copy()
    values[rows, 0] += 0.05  # 50 mm: 50 noise stds along x
    dirty = Measurements(train.actuators, values, train.kind, "outliers")
    clean = cal.calibrate(clm, train)
    robust = cal.calibrate(clm, dirty, loss="soft_l1")
    assert [o.row - 1 for o in robust.outliers] == rows
    (line,) = [w for w in robust.warnings if "outlier row(s)" in w]
    assert "the robust loss (soft_l1) down-weighted them" in line
    assert "--loss" not in line
    # the MAD ignores the 4 gross rows: the noise within 25 % (the MAD's spread at 180 rows is
    # ~ 1.65 / sqrt(180) = 12 %: 2 of those)
    assert robust.noise_estimate["m"] == pytest.approx(1e-3, rel=0.25)
    assert robust.loss_scale == 1.0  # every unit estimated: the weights carry the scale

    def held(result):
        return float(np.mean(cal.pose_errors(result.model, truth, result.device_M_base).position))

    # held out: measured robust 0.33 mm, clean linear 0.30 mm; 1.5 x allows the lost rows
    assert held(robust) < 1.5 * held(clean)
