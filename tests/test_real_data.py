"""End-to-end tests of what real measurements bring, through ``prru_pin.calibration.calibrate``:
data that identify only part of the set (the prior and its MAP fit), an unknown reflector,
outliers and robust losses, a wrong noise, a fit that does not converge, files in millimetres or
with scalar-first quaternions, and joint columns named by URDF name with held joints; and, last,
published data of real robots (tests/data/figaroh) through the CLI's defaults.

Simulations are seeded and shared through module-scoped fixtures. Figures quoted in comments
were measured on these fixtures (default errors 1 mm / 1 mrad on every placement, noise 10 um per
axis unless stated). Held-out errors are mean 3-D distances against the noise-free truth.
"""

from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from _figures import GENERATED, body, same_lines, script

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.exceptions import IdentifiabilityError, InvalidValueError, MeasurementError
from prru_pin.formats.reduction import REASON_PRUNED
from prru_pin.measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import real_robots

REFLECTOR = (0.12, 0.05, 0.03)
N_TRAIN = 100
TRAIN, TEST = np.arange(N_TRAIN), np.arange(N_TRAIN, 2 * N_TRAIN)
DATA = Path(__file__).parent / "data"


def _held_out(result: cal.CalibrationResult, test: Measurements) -> float:
    """Mean 3-D error [m] of the calibrated model and device frame on held-out readings."""
    return cal.pose_errors(result.model, test, result.device_M_base).summary().mean_position


def _write_csv(path, header, rows) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(header)
        writer.writerows([[repr(float(v)) for v in row] for row in rows])


def _position_sim(clm, half_range, **kwargs) -> cal.Simulation:
    ws = pp.kinematics.sample_workspace(clm, 2 * N_TRAIN, seed=5, half_range=half_range)
    return cal.simulate(
        clm, seed=5, measure="position", reflector=REFLECTOR, actuators=ws.actuators, **kwargs
    )


# --------------------------------------------------------------------------- shared data


@pytest.fixture(scope="module")
def full_range(clm):
    """Position-only data of the 3-PRRU over the whole actuator range: (simulation, result of
    the clean calibration on the training rows, held-out error)."""
    sim = _position_sim(clm, None)
    result = cal.calibrate(clm, sim.measurements.subset(TRAIN))
    return sim, result, _held_out(result, sim.truth_measurements.subset(TEST))


@pytest.fixture(scope="module")
def small_box(clm):
    """The same over +-40 mm of actuator travel: (simulation, default calibration)."""
    sim = _position_sim(clm, 0.04)
    return sim, cal.calibrate(clm, sim.measurements.subset(TRAIN))


# --------------------------------------------------------------------------- partial data


def test_small_box_without_prior_is_refused(clm, small_box):
    sim, _ = small_box
    with pytest.raises(IdentifiabilityError, match="identify only 56 of 57"):
        cal.calibrate(clm, sim.measurements.subset(TRAIN), prior=None)


def test_small_box_calibrates_with_the_prior(small_box, full_range):
    sim, result = small_box
    assert result.fit.converged
    assert result.map_fit
    assert result.prior == cal.DEFAULT_PRIOR
    # 46 of the 51 placement directions are weak over +-40 mm (42 over the full range)
    assert len(result.weak) > 0
    assert all(0 < w.relative_std <= 1.0 for w in result.weak)
    assert result.warnings == ()
    # at the noise floor: measured 2.86 um held-out against 3.93 um for the full-range
    # calibration (both 100 training points); 1.5x is the acceptance (the prior holds the weak
    # directions near nominal, and the small box's held-out poses lie in the same small box)
    small = _held_out(result, sim.truth_measurements.subset(TEST))
    _, _, full = full_range
    assert small < 1.5 * full
    assert full < 2 * NOISE_POSITION  # the reference itself is at the noise floor


# --------------------------------------------------------------------------- unknown reflector

UR5_REFLECTOR = np.array([0.03, -0.02, 0.05])
UR5_GUESS = np.array([0.0, 0.0, 0.02])


@pytest.fixture(scope="module")
def ur5():
    return pp.load_model(
        pp.locate_example_robot("ur_description/urdf/ur5_joint_limited_robot.urdf"),
        measured_frame="tool0",
    )


@pytest.fixture(scope="module")
def ur5_data(ur5):
    """UR5 position readings of an off-axis reflector, read with the default reflector (the
    tool0 origin, on the last joint's axis): (simulation, training readings)."""
    ws = pp.kinematics.sample_workspace(ur5, 2 * N_TRAIN, seed=3)
    sim = cal.simulate(
        ur5, seed=3, measure="position", reflector=UR5_REFLECTOR, actuators=ws.actuators
    )
    kind = sim.measurements.kind.with_reflector(None)
    np.testing.assert_array_equal(kind.reflector, np.zeros(3))
    train = Measurements(sim.measurements.actuators[TRAIN], sim.measurements.values[TRAIN], kind)
    return sim, train


@pytest.fixture(scope="module")
def ur5_results(ur5, ur5_data):
    """Calibrations from the default reflector and from a guess given with ``reflector=``."""
    _, train = ur5_data
    return {
        "default": cal.calibrate(ur5, train),
        "guess": cal.calibrate(ur5, train, reflector=UR5_GUESS),
    }


def _identified_point(result: cal.CalibrationResult, nominal) -> np.ndarray:
    """The reflector point the fit found: the nominal one plus the measured block's values."""
    return np.asarray(nominal) + result.params[result.unknowns.em.measured_block.slice]


def test_ur5_wrong_reflector_without_prior_is_refused(ur5, ur5_data):
    _, train = ur5_data
    with pytest.raises(IdentifiabilityError, match="identify only 25 of 27"):
        cal.calibrate(ur5, train, prior=None)


def test_ur5_unknown_reflector_is_found(ur5_data, ur5_results):
    sim, train = ur5_data
    result = ur5_results["default"]
    assert result.fit.converged
    # every direction identified at the solution: the prior was dropped (maximum likelihood)
    assert not result.map_fit
    assert result.weak == ()
    assert result.warnings == ()
    point = _identified_point(result, np.zeros(3))
    # measured 3.3 mm from the nominal truth: the truth also has ~1 mm errors on its own
    # measured block and on the wrist, which the block absorbs
    assert np.linalg.norm(point - UR5_REFLECTOR) < 5e-3
    # against the truth's effective point (nominal + its measured-block error): measured 0.29 mm
    # (the remainder is what the wrist-3 placement errors equivalently move)
    effective = UR5_REFLECTOR + sim.params_true[result.unknowns.em.measured_block.slice]
    assert np.linalg.norm(point - effective) < 1e-3
    # validate with the calibrated kind: the calibrated model moved its measured frame onto the
    # reflector, so its point is the frame's origin (measured 6.4 um; 10 um acceptance)
    truth = sim.truth_measurements.subset(TEST)
    test = Measurements(truth.actuators, truth.values, train.kind)
    assert _held_out(result, test) < 10e-6


def test_ur5_guess_converges_to_the_same_point(ur5_data, ur5_results):
    sim, train = ur5_data
    default, guess = ur5_results["default"], ur5_results["guess"]
    assert guess.fit.converged
    assert not guess.map_fit
    # both are the same maximum-likelihood point: measured 1.4e-13 m apart; 1e-9 m is far below
    # the point's std (~1 um) and far above the solvers' termination
    np.testing.assert_allclose(
        _identified_point(guess, UR5_GUESS), _identified_point(default, np.zeros(3)), atol=1e-9
    )
    truth = sim.truth_measurements.subset(TEST)
    test = Measurements(truth.actuators, truth.values, train.kind.with_reflector(UR5_GUESS))
    assert _held_out(guess, test) < 10e-6


# --------------------------------------------------------------------------- outliers

LOSS_IDS = ["soft_l1", "huber", "cauchy"]


@pytest.fixture(scope="module")
def outlier_data(full_range):
    """The full-range training rows with 5 % of them moved by 1 mm in a random direction:
    (readings, 1-based rows moved)."""
    sim, _, _ = full_range
    train = sim.measurements.subset(TRAIN)
    rng = np.random.default_rng(11)
    rows = np.sort(rng.choice(N_TRAIN, 5, replace=False))
    step = rng.normal(size=(5, 3))
    values = train.values.copy()
    values[rows] += 1e-3 * step / np.linalg.norm(step, axis=1, keepdims=True)
    return Measurements(train.actuators, values, train.kind), list(rows + 1)


@pytest.fixture(scope="module")
def outlier_results(clm, outlier_data):
    meas, _ = outlier_data
    return {loss: cal.calibrate(clm, meas, loss=loss) for loss in ["linear", *LOSS_IDS]}


def test_outliers_listed_and_warned(outlier_data, outlier_results):
    _, rows = outlier_data
    result = outlier_results["linear"]
    assert result.solver == "lm"
    assert [o.row for o in result.outliers] == rows
    (line,) = [w for w in result.warnings if "outlier" in w]
    assert line.startswith("5 outlier row(s)")
    for row in rows:
        assert f" {row} (" in line
    assert "--loss soft_l1" in line


@pytest.mark.parametrize("loss", LOSS_IDS, ids=LOSS_IDS)
def test_robust_loss_resists_outliers(loss, full_range, outlier_data, outlier_results):
    sim, _, clean = full_range
    _, rows = outlier_data
    result = outlier_results[loss]
    assert result.solver == "trf"
    assert result.loss == loss
    assert result.fit.converged
    # still listed: the diagnostics read the residuals, whatever the loss
    assert [o.row for o in result.outliers] == rows
    # measured 4.17 (soft_l1), 4.04 (huber), 4.09 (cauchy) um against 3.93 um for the clean
    # fit; the linear loss reaches 56.5 um
    assert _held_out(result, sim.truth_measurements.subset(TEST)) < 2 * clean


def test_linear_loss_is_pulled_by_outliers(full_range, outlier_results):
    sim, _, clean = full_range
    # the contrast that makes the robust test meaningful: measured 56.5 um, 14x the clean fit
    assert _held_out(outlier_results["linear"], sim.truth_measurements.subset(TEST)) > 5 * clean


@pytest.mark.parametrize("loss", LOSS_IDS, ids=LOSS_IDS)
def test_lm_with_a_robust_loss_is_refused(clm, full_range, loss):
    sim, _, _ = full_range
    with pytest.raises(InvalidValueError, match=r"solver = 'lm' is invalid; expected trf"):
        cal.calibrate(clm, sim.measurements.subset(TRAIN), solver="lm", loss=loss)


# --------------------------------------------------------------------------- noise, convergence


def test_right_noise_no_warning(full_range):
    _, result, _ = full_range
    assert result.fit.converged
    assert result.outliers == ()
    assert result.noise_check.plausible
    # measured 1.13 (243 dof: a relative std of 9 %)
    assert result.noise_check.reduced_chi_square == pytest.approx(1.0, abs=0.3)
    assert result.warnings == ()


def test_wrong_noise_is_detected(clm, full_range):
    sim, _, _ = full_range
    true_noise = 10 * NOISE_POSITION
    noisy = cal.simulate(
        clm,
        seed=6,
        measure="position",
        reflector=REFLECTOR,
        actuators=sim.measurements.actuators[TRAIN],
        noise_position=true_noise,
    )
    # the tracker's noise given (10x too small), not estimated
    result = cal.calibrate(
        clm, noisy.measurements, noise_position=NOISE_POSITION, noise_orientation=NOISE_ORIENTATION
    )
    check = result.noise_check
    assert not check.plausible
    # measured 9.98e-5 m (chi-square 123); the rms of 300 residuals has a relative std of ~4 %
    assert check.estimated["m"] == pytest.approx(true_noise, rel=0.2)
    (line,) = result.warnings
    assert line.startswith("reduced chi-square")
    assert f"the residuals suggest {check.estimated['m']:.3g} m" in line
    assert "--noise-position" in line


def test_non_convergence_is_warned(clm, full_range):
    sim, _, _ = full_range
    result = cal.calibrate(clm, sim.measurements.subset(TRAIN), max_nfev=2)
    assert not result.fit.converged
    assert result.fit.nfev <= 2
    line = result.warnings[0]
    assert "did not converge" in line
    assert result.fit.message in line


# --------------------------------------------------------------------------- units and order

POSE_COLUMNS = ["q1", "q2", "q3", "x", "y", "z", "qx", "qy", "qz", "qw"]
#: Readings and actuators are rounded to multiples of 2**-30 m (0.93 nm, 1e-4 of the noise):
#: such numbers survive x1000, their repr and x1e-3 exactly (1e-3's own rounding is 2e-17
#: relative, below half an ulp of a number with <= 31 significant bits), so the metre and the
#: millimetre file hold the same SI values bit for bit.
_GRID = 2.0**-30


@pytest.fixture(scope="module")
def pose_files(clm, tmp_path_factory):
    """Pose readings of the 3-PRRU as a metre file and a millimetre file (every length x1000:
    the kind's x, y, z and the prismatic actuators): (in-memory readings, metre path, mm path)."""
    sim = cal.simulate(clm, 60, seed=8)
    acts = np.round(sim.measurements.actuators / _GRID) * _GRID
    values = sim.measurements.values.copy()
    values[:, :3] = np.round(values[:, :3] / _GRID) * _GRID
    meas = Measurements(acts, values, sim.measurements.kind)
    folder = tmp_path_factory.mktemp("pose_files")
    metre, milli = folder / "poses_m.csv", folder / "poses_mm.csv"
    pp.write_measurements(metre, meas)
    scaled = np.hstack([1000 * acts, 1000 * values[:, :3], values[:, 3:]])
    _write_csv(milli, POSE_COLUMNS, scaled)
    return meas, metre, milli


def test_millimetres_in_memory_are_refused(clm, pose_files):
    meas, _, _ = pose_files
    values = meas.values.copy()
    values[:, :3] *= 1000
    with pytest.raises(MeasurementError, match='look like millimetres; pass units="mm"'):
        cal.calibrate(clm, Measurements(meas.actuators, values, meas.kind))


def test_millimetre_file_is_refused(clm, pose_files):
    _, _, milli = pose_files
    # the reader's own hint (the first actuator, 74 mm read as 74 m, is beyond its limits)
    with pytest.raises(MeasurementError, match='looks like millimetres: pass units="mm"'):
        pp.read_measurements(milli, clm)


def test_millimetre_positions_in_a_metre_file_are_refused(clm, pose_files, tmp_path):
    meas, _, _ = pose_files
    path = tmp_path / "positions_mm.csv"
    rows = np.hstack([meas.actuators, 1000 * meas.values[:, :3], meas.values[:, 3:]])
    _write_csv(path, POSE_COLUMNS, rows)
    # the 100 m plausibility hint (the tracker stands 1-3 m away: 1000-3000 "m")
    hint = r'not a plausible measured length .*looks like millimetres: pass units="mm"'
    with pytest.raises(MeasurementError, match=hint):
        pp.read_measurements(path, clm)


def test_millimetre_file_with_units_mm_is_the_metre_file(clm, pose_files):
    _, metre, milli = pose_files
    in_m = pp.read_measurements(metre, clm)
    in_mm = pp.read_measurements(milli, clm, units="mm")
    np.testing.assert_array_equal(in_mm.actuators, in_m.actuators)
    np.testing.assert_array_equal(in_mm.values, in_m.values)
    r_m, r_mm = cal.calibrate(clm, in_m), cal.calibrate(clm, in_mm)
    assert r_m.fit.converged
    # the same data: the same fit, to 1e-9 relative (deterministic; any change is the reader's)
    assert np.linalg.norm(r_mm.x - r_m.x) <= 1e-9 * np.linalg.norm(r_m.x)


def test_scalar_first_quaternions_are_refused(clm, pose_files, tmp_path):
    meas, _, _ = pose_files
    swapped = np.hstack([meas.values[:, :3], np.roll(meas.values[:, 3:], 1, axis=1)])
    path = tmp_path / "scalar_first.csv"
    pp.write_measurements(path, Measurements(meas.actuators, swapped, meas.kind))
    read = pp.read_measurements(path, clm)  # unit quaternions: the reader cannot tell
    with pytest.raises(MeasurementError, match=r"scalar-first \(w, x, y, z\) than as declared"):
        cal.calibrate(clm, read)


# --------------------------------------------------------------------------- named, held joints

HOLD = {"torso_lift": 0.2, "head_pan": 0.4, "head_tilt": -0.3}


@pytest.fixture(scope="module")
def mobile():
    """A mobile-manipulator-like robot (tests/data/mobile_manipulator.urdf): a prismatic torso
    lift, a pan-tilt head and a 6-revolute arm whose last link ``tool`` is measured."""
    return pp.load_model(DATA / "mobile_manipulator.urdf")


@pytest.fixture(scope="module")
def mobile_data(mobile, tmp_path_factory):
    """Position readings of the tool with only the arm moving (torso and head held at HOLD),
    written with the arm joints as columns (shuffled) and an ignored ``stamp`` column:
    (simulation, actuators of every row, path)."""
    rng = np.random.default_rng(21)
    limits = mobile.actuator_limits
    acts = np.empty((2 * N_TRAIN, len(mobile.actuated_joints)))
    for k, joint in enumerate(mobile.actuated_joints):
        acts[:, k] = HOLD[joint] if joint in HOLD else rng.uniform(*(0.8 * limits[k]), 2 * N_TRAIN)
    sim = cal.simulate(mobile, seed=21, measure="position", actuators=acts)
    arm = [j for j in mobile.actuated_joints if j not in HOLD]
    columns = list(rng.permutation(arm))
    index = [mobile.actuated_joints.index(c) for c in columns]
    stamp = 0.01 * np.arange(N_TRAIN)[:, None]
    rows = np.hstack([acts[TRAIN][:, index], stamp, sim.measurements.values[TRAIN]])
    path = tmp_path_factory.mktemp("mobile") / "arm.csv"
    _write_csv(path, [*columns, "stamp", "x", "y", "z"], rows)
    return sim, acts, path


def test_mobile_robot_model(mobile):
    # the head cannot move the tool: the loader holds it (at 0, inside its limits)
    assert mobile.actuated_joints[0] == "torso_lift"
    assert len(mobile.actuated_joints) == 7
    assert mobile.held_joints == (
        ("head_pan", 0.0, REASON_PRUNED),
        ("head_tilt", 0.0, REASON_PRUNED),
    )
    assert mobile.measured_frame == "tool"


def test_named_columns_and_held_joints(mobile, mobile_data):
    sim, acts, path = mobile_data
    header = path.read_text().splitlines()[0].split(",")
    assert header[:6] != [j for j in mobile.actuated_joints if j not in HOLD]  # shuffled
    meas = pp.read_measurements(path, mobile, hold=HOLD)
    assert meas.held == (("torso_lift", HOLD["torso_lift"]),)  # the head: held by the loader
    assert any("head_pan" in note and "not applied" in note for note in meas.notes), meas.notes
    # every column read by its name (a repr round trip is exact)
    np.testing.assert_array_equal(meas.actuators, acts[TRAIN])
    result = cal.calibrate(mobile, meas)
    assert result.fit.converged
    assert result.warnings == ()
    # at the noise floor: < 3x the noise per axis (measured 3.83 um)
    assert _held_out(result, sim.truth_measurements.subset(TEST)) < 3 * NOISE_POSITION


def test_metres_read_as_millimetres_name_the_units(clm, tmp_path):
    """A metre file read with units="mm": the actuators shrink 1000 times and the poses barely
    move; the fit (its noise estimated from the data) says why and names the option."""
    sim = cal.simulate(clm, 100, seed=0)
    path = tmp_path / "metres.csv"
    pp.write_measurements(path, sim.measurements)
    meas = pp.read_measurements(path, clm, units="mm")
    result = cal.calibrate(clm, meas)
    travel = r"the actuators barely move \(at most 0\.\d+% of their range\).*--units mm reads "
    assert any(re.search(travel + "prismatic actuators in millimetres", w) for w in result.warnings)


def test_one_pose_repeated_is_calibrated_with_a_travel_warning(clm):
    row = cal.simulate(clm, 1, seed=5).measurements.actuators
    sim = cal.simulate(clm, seed=5, actuators=np.repeat(row, 30, axis=0))
    res = cal.calibrate(clm, sim.measurements)
    assert any(w.startswith("the actuators barely move") for w in res.warnings), res.warnings


# --------------------------------------------------------------------------- a real data set


#: Per set of real_robots.SETS: its index and name in the tests.
REAL_SETS = {"tiago_mocap": 0, "ur10_pose": 1, "talos_point": 2}
#: Per (set, split of real_robots.SPLITS): training and held-out poses and the baselines'
#: held-out means [m] as measured, (a) registration and (b) joint offsets
#: (``scripts/real_robots.py --split all``). TIAGo's even split is the issue's own case (its 4.9
#: and 4.5 mm).
BASELINES = {
    ("tiago_mocap", "even"): ((17, 17), 4.859e-3, 4.456e-3),
    ("ur10_pose", "even"): ((12, 11), 11.670e-3, 11.740e-3),
    ("talos_point", "even"): ((31, 30), 5.259e-3, 1.673e-3),
    ("tiago_mocap", "odd"): ((17, 17), 3.803e-3, 3.573e-3),
    ("ur10_pose", "odd"): ((11, 12), 12.550e-3, 12.604e-3),
    ("talos_point", "odd"): ((30, 31), 4.584e-3, 1.648e-3),
    ("tiago_mocap", "blocks"): ((18, 16), 3.888e-3, 4.347e-3),
    ("ur10_pose", "blocks"): ((12, 11), 11.050e-3, 10.981e-3),
    ("talos_point", "blocks"): ((31, 30), 4.640e-3, 1.436e-3),
    ("tiago_mocap", "random"): ((17, 17), 4.098e-3, 4.034e-3),
    ("ur10_pose", "random"): ((12, 11), 12.701e-3, 12.676e-3),
    ("talos_point", "random"): ((31, 30), 5.973e-3, 1.592e-3),
}
CASES = list(BASELINES)
CASE_IDS = [f"{name}-{split}" for name, split in CASES]


@pytest.fixture(scope="module")
def real_row(tmp_path_factory):
    """``real_row(name, split)``: the CLI's, the full level's and the baselines' held-out scores
    of one set on one split (scripts/real_robots.py), each computed once."""
    rows: dict[tuple[str, str], real_robots.Row] = {}

    def get(name: str, split: str) -> real_robots.Row:
        if (name, split) not in rows:
            data = real_robots.SETS[REAL_SETS[name]]
            folder = tmp_path_factory.mktemp(f"{name}-{split}")
            rows[name, split] = real_robots.evaluate(data, folder, split)
        return rows[name, split]

    return get


@pytest.fixture(scope="module")
def real_rows(real_row, tmp_path_factory):
    """Per set on the even split: (its row, the Python API's default fit's predicted and
    measured held-out accuracy)."""
    out = {}
    for name, index in REAL_SETS.items():
        row = real_row(name, "even")
        folder = tmp_path_factory.mktemp(f"{name}-accuracy")
        real_robots.split_file(real_robots.SETS[index].csv, folder)
        out[name] = (row, real_robots.evaluate_accuracy(row.data, folder, row.selection))
    return out


@pytest.mark.parametrize(("name", "split"), CASES, ids=CASE_IDS)
def test_defaults_no_worse_than_registration_and_offsets(name, split, real_row):
    """A published data set (tests/data/figaroh) as it is: the plain ``prru-pin calibrate TRAIN
    --urdf URDF --measured-frame LINK`` on one half, held out on the other, against the nominal
    model with a fitted registration and against joint offsets (scripts/real_robots.py), on
    each of the script's splits."""
    poses, registration, offsets = BASELINES[name, split]
    row = real_row(name, split)
    assert (row.n_train, row.n_test) == poses
    # the baselines are deterministic least-squares minima (10 restarts find no lower cost);
    # 1 % catches a change of either fit or of the split
    assert row.registration.mean == pytest.approx(registration, rel=0.01)
    assert row.offsets.mean == pytest.approx(offsets, rel=0.01)
    assert row.default.error is None, row.default.error  # calibrate and validate exit 0
    # the rule: no worse than either baseline. The held-out half resolves a difference
    # only to the standard error of the per-pose difference (the same poses): TIAGo's 17 poses
    # give 0.01-0.5 mm, the size of the differences between its three fits (measured: the
    # default loses to offsets by 0.237 mm = 0.8 of them on the odd split, where it keeps the
    # registration, 0.008 mm = 1.0 of them above the baseline's registration, the same model
    # weighted per marker); LOSS_STANDARD_ERRORS (2) is the one-sided 2 % level. UR10 and TALOS
    # resolve theirs: the default wins there by 4-10 standard errors (but TALOS-even's 0.9)
    for baseline in (row.registration, row.offsets):
        gap, se = row.loss(baseline)
        assert gap <= real_robots.LOSS_STANDARD_ERRORS * se, (row.kept, gap, se)
    assert row.passed


@pytest.mark.parametrize("split", list(real_robots.SPLITS), ids=list(real_robots.SPLITS))
@pytest.mark.parametrize("name", ["ur10_pose", "talos_point"], ids=["ur10_pose", "talos_point"])
def test_a_wider_prior_than_the_given_one_is_kept_on_ur10_and_talos(name, split, real_row):
    """Where the data resolve it, the prior strength chosen by cross-validation beats the full
    level with the given prior (1 mm, 1 mrad): measured 4.0-4.3 mm against 7.3-9.1 mm (UR10), and
    0.8-1.4 mm against 1.9-2.1 mm (TALOS), each by more than 2 standard errors of the paired
    difference."""
    row = real_row(name, split)
    assert row.selection is not None and row.selection.prior_scale > 1, row.kept
    gap, se = row.loss(row.full)
    assert gap < 0 and -gap > 2 * se, (gap, se)


#: Measured over predicted held-out RMS per axis must lie in this band. The ratio's standard
#: error (scripts/real_robots.py: the measured RMS's over 11-30 held-out poses, the fit's own
#: error shared by all of them, the noise estimate's) is 0.16-0.32 (measured). The defect it
#: guards against is an order of magnitude: the issue's 59 and 32 mm predicted at the default
#: noise where 4.3 and 1.4 mm were held out. The upper end is 2.5, not 2: the covariance counts
#: the noise only, and TALOS's 10 times wider prior (30 poses, a fit that follows more of the
#: arm's unmodelled error) under-predicts by 2.16 +- 0.32 (measured; its cross-validated RMS,
#: which counts model errors, is as low: the held-out half is the harder one).
ACCURACY_BAND = (0.5, 2.5)
#: The robust std (1.4826 MAD of the held-out components) over the predicted RMS: the core of
#: the held-out distribution, which a few poses far out do not move. The MAD of N Gaussian
#: components has a relative standard error of about 1.17 / sqrt(N), 0.20 for the 33 of UR10's
#: orientation; a factor 1.6 either side is 3 of them.
ROBUST_BAND = (1 / 1.6, 1.6)


@pytest.mark.parametrize("name", list(REAL_SETS), ids=list(REAL_SETS))
def test_predicted_accuracy_matches_held_out_error(name, real_rows):
    """The default fit's covariance, at the noise its residuals estimate, predicts the held-out
    RMS per axis of each residual unit: sqrt(model variance + noise estimate^2) at the held-out
    poses' actuators, against the RMS of the held-out residuals."""
    row, accuracy = real_rows[name]
    # the API's default fit is the CLI's: the same held-out mean (one deterministic code path in
    # two processes; 1e-6 relative is far above a BLAS thread count's last digits)
    assert accuracy.mean == pytest.approx(row.default.mean, rel=1e-6)
    # measured ratios (even split): TIAGo 1.61 (mm), UR10 1.15 (mm) and 1.20 (mrad), TALOS 2.16
    # (mm); robust 1.10, 1.15, 0.81, 1.51: the excess of TIAGo's and TALOS's RMS is carried by a
    # few held-out poses far out (the other splits, `real_robots.py --split all`: 0.86-1.55)
    for fig in accuracy.figures:
        assert fig.with_noise
        # 11-31 poses: the fit's own error is of the noise's order (measured, even split:
        # 0.48-0.83 of it, 1.22 for TALOS's 10 times wider prior, whose 28 effective unknowns use
        # 30 % of its rows)
        assert 0 < fig.model_std < 2 * fig.noise
        assert ACCURACY_BAND[0] <= fig.ratio <= ACCURACY_BAND[1], (fig.unit, fig.ratio)
        assert ROBUST_BAND[0] <= fig.robust / fig.predicted <= ROBUST_BAND[1], fig


def test_predicted_accuracy_on_the_simulated_3prru(full_range):
    """The sanity check of the same comparison where the model is right: the 3-PRRU's position
    readings (100 training poses, ``cal.calibrate``'s defaults), held out against the noise-free
    truth (the model std alone) and against the noisy readings."""
    sim, result, _ = full_range
    (truth,) = real_robots.compare_accuracy(result, sim.truth_measurements.subset(TEST), False)
    (noisy,) = real_robots.compare_accuracy(result, sim.measurements.subset(TEST))
    assert truth.predicted == truth.model_std
    # measured 0.90 +- 0.17 (the fit's own error is one draw shared by every held-out point;
    # seeds 6 and 7 give 0.90 and 0.89); 0.5 .. 2 is 3 standard errors below
    assert ACCURACY_BAND[0] <= truth.ratio <= ACCURACY_BAND[1], truth.ratio
    # measured 1.03 +- 0.06 (300 held-out components; seeds 6 and 7: 0.87, 0.99): 0.8 .. 1.25
    # is 3.5 standard errors either side
    assert 0.8 <= noisy.ratio <= 1.25, noisy.ratio


@pytest.mark.parametrize("name", ["ur10_pose", "talos_point"], ids=["ur10_pose", "talos_point"])
def test_reading_variance_is_predict_accuracy(name, tmp_path):
    """For one point or a pose per reading, the script's per-component variance of the predicted
    reading sums to ``predict_accuracy``'s point (and orientation) variance."""
    index = REAL_SETS[name]
    data = real_robots.SETS[index]
    train_csv, test_csv = real_robots.split_file(data.csv, tmp_path)
    clm, selection = real_robots.default_fit(data, train_csv)
    actuators = pp.read_measurements(test_csv, clm).actuators
    variance = real_robots.reading_variance(selection.result, actuators)
    predicted = cal.predict_accuracy(selection.result, actuators)
    # the same products of the same Jacobians, summed in another order: rounding only
    np.testing.assert_allclose(variance[:, :3].sum(axis=1), predicted.point**2, rtol=1e-9)
    if variance.shape[1] == 6:
        np.testing.assert_allclose(variance[:, 3:].sum(axis=1), predicted.orientation**2, rtol=1e-9)


@pytest.fixture(scope="module")
def real_accuracy(real_row, real_rows, tmp_path_factory):
    """``real_accuracy(name, split)``: the predicted and measured held-out accuracy of
    ``real_row``'s default fit (``real_robots.evaluate_accuracy``): ``real_rows``' on the even
    split; on the others from the same fit (no fit again: 0.1 s each, measured)."""
    out: dict[tuple[str, str], real_robots.AccuracyRow] = {}
    evaluate_accuracy = real_robots.evaluate_accuracy  # the script's own, whatever a test patches

    def get(name: str, split: str) -> real_robots.AccuracyRow:
        if split == "even":
            return real_rows[name][1]
        if (name, split) not in out:
            row = real_row(name, split)
            folder = tmp_path_factory.mktemp(f"{name}-{split}-accuracy")
            real_robots.split_file(row.data.csv, folder, split)
            out[name, split] = evaluate_accuracy(row.data, folder, row.selection)
        return out[name, split]

    return get


def test_the_docs_real_data_printout_is_this_module_s_rows(
    real_row, real_accuracy, monkeypatch, capsys
):
    """docs/_generated/real_robots.md (``scripts/docs_figures.py real-robots``:
    ``scripts/real_robots.py --split all --markdown``) is the script's printout of this module's
    rows: its ``main`` run with ``evaluate`` and ``evaluate_accuracy`` answered by the fixtures
    (each set and split calibrated once, for the tests above), so that every line is checked
    (the table, the notes, the predicted accuracy) with the words equal and the figures within
    tests/_figures.py's tolerance. The simulated 3-PRRU's accuracy rows are computed here, as the
    script computes them (nothing else in the suite does; the test takes 5.7 s, measured)."""
    name_of = {real_robots.SETS[index].name: name for name, index in REAL_SETS.items()}

    def accuracy(data, folder, selection):
        name = name_of[data.name]
        (split,) = [s for s in real_robots.SPLITS if real_row(name, s).selection is selection]
        return real_accuracy(name, split)

    monkeypatch.setattr(
        real_robots, "evaluate", lambda data, folder, split: real_row(name_of[data.name], split)
    )
    monkeypatch.setattr(real_robots, "evaluate_accuracy", accuracy)
    figures = script("docs_figures")
    (run,) = figures.figure_sets()["real-robots"].runs
    capsys.readouterr()
    real_robots.main(list(run.args[1:]))
    fresh = figures.markdown_with_text(capsys.readouterr().out)
    same_lines(body(GENERATED / "real_robots.md"), fresh)
