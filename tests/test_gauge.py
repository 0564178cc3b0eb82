"""The height gauge (:mod:`prru_pin.gauge`, the "Extending" example) end to end.

A gauge reads one height per pose, so it neither fixes the device frame (only ``device.vz``,
``device.wx``, ``device.wy``) nor sees all of the analytic minimal set, which assumes a 3-D point:
the default ``unknowns="minimal"`` is refused, ``unknowns="identifiable"`` calibrates the part the
data see. A simulated experiment (150 training poses, 50 held out) checks the calibrated model's
height predictions, then the CSV path and what the CLI does with a height file.
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.cli import main
from prru_pin.error_model import build_error_model
from prru_pin.formats.measurements import read_measurements, write_measurements
from prru_pin.gauge import HeightMeasurement

REFLECTOR = (0.12, 0.05, 0.03)
N_POSES, N_TRAIN = 200, 150
#: The gauge stands 0.8 m below the base, tilted by 10 and 20 mrad (its axes are base's up to a
#: height offset and small tilts, as the gauge's registration from the identity requires).
DEVICE_M_BASE = pin.SE3(pin.rpy.rpyToMatrix(0.01, -0.02, 0.0), np.array([0.0, 0.0, -0.8]))
DEVICE_UNKNOWNS = ("device.vz", "device.wx", "device.wy")
#: Held-out mean height error after calibration [m]: the readings have 10 um noise each; the fit
#: predicts the noise-free heights to about 3.3 um (measured), so 10 um leaves a 3x margin and
#: still fails for a calibration that stopped early (the nominal model is at about 3.4 mm).
MAX_MEAN_HEIGHT_ERROR = 10e-6
#: Improvement of the held-out mean height error over the nominal model (measured: about 1000).
MIN_IMPROVEMENT = 100.0


@pytest.fixture(scope="module")
def sim(clm) -> cal.Simulation:
    return cal.simulate(
        clm, N_POSES, seed=3, measure="height", reflector=REFLECTOR, device_M_base=DEVICE_M_BASE
    )


@pytest.fixture(scope="module")
def train(sim) -> pp.Measurements:
    return sim.measurements.subset(slice(0, N_TRAIN))


@pytest.fixture(scope="module")
def held_out(sim) -> pp.Measurements:
    """The noise-free heights of the 50 poses the calibration does not see."""
    return sim.truth_measurements.subset(slice(N_TRAIN, N_POSES))


@pytest.fixture(scope="module")
def result(clm, train) -> cal.CalibrationResult:
    return cal.calibrate(clm, train, unknowns="identifiable")


def test_simulated_readings_are_heights(sim):
    kind = sim.measurements.kind
    assert type(kind) is HeightMeasurement
    np.testing.assert_array_equal(kind.reflector, REFLECTOR)
    assert sim.measurements.values.shape == (N_POSES, 1)
    truth_kind = sim.truth_measurements.kind
    assert type(truth_kind) is HeightMeasurement
    np.testing.assert_array_equal(truth_kind.reflector, REFLECTOR)
    # the noise is 10 um per reading: the noisy and noise-free heights differ at that level
    noise = sim.measurements.values - sim.truth_measurements.values
    assert 5e-6 < float(np.std(noise)) < 20e-6


def test_minimal_unknowns_are_refused_without_a_prior(clm, train):
    """The analytic minimal set assumes a 3-D point: one height per pose cannot identify it."""
    n_minimal = cal.calibration_parameters(build_error_model(clm, train.kind)).n
    with pytest.raises(
        pp.IdentifiabilityError,
        match=rf"^the poses identify only \d+ of {n_minimal} parameter directions; unseen",
    ) as exc:
        cal.calibrate(clm, train, prior=None)
    assert exc.value.rank < exc.value.required == n_minimal
    assert len(exc.value.directions) == n_minimal - exc.value.rank


def test_identifiable_calibration_converges(result):
    assert result.fit.converged, result.fit.message
    assert result.fit.cost_final < result.fit.cost_initial


def test_held_parameters_are_minimal_parameters(result):
    held = result.unknowns.held
    assert len(held) > 0
    minimal_names = set(result.unknowns.minimal.names)
    assert set(held) <= minimal_names, set(held) - minimal_names
    assert not set(held) & set(result.unknown_names)  # held ones are not identified too
    # they stay at nominal
    em = result.unknowns.em
    held_idx = [em.names.index(name) for name in held]
    np.testing.assert_array_equal(result.params[held_idx], 0.0)


def test_device_unknowns_are_height_and_tilts(result):
    device = tuple(n for n in result.unknown_names if n.startswith("device."))
    assert device == DEVICE_UNKNOWNS
    assert result.unknown_names[-3:] == DEVICE_UNKNOWNS


def test_held_out_height_error(clm, sim, held_out, result):
    calibrated = cal.pose_errors(result.model, held_out, result.device_M_base).summary()
    # the nominal model even with the true gauge frame: about 3.4 mm
    nominal = cal.pose_errors(clm, held_out, sim.device_M_base).summary()
    assert calibrated.mean_position < MAX_MEAN_HEIGHT_ERROR
    assert nominal.mean_position > MIN_IMPROVEMENT * calibrated.mean_position
    # a height has no orientation
    assert np.isnan(calibrated.mean_orientation) and np.isnan(nominal.mean_orientation)


# ------------------------------------------------------------------------------------ files, CLI
@pytest.fixture(scope="module")
def height_csv(tmp_path_factory, train):
    return write_measurements(tmp_path_factory.mktemp("gauge") / "heights.csv", train)


def test_csv_round_trip(clm, train, height_csv):
    header = height_csv.read_text().splitlines()[0]
    assert header == "q1,q2,q3,z"
    back = read_measurements(height_csv, clm)
    assert type(back.kind) is HeightMeasurement
    np.testing.assert_array_equal(back.values, train.values)
    np.testing.assert_array_equal(back.actuators, train.actuators)
    # the file has no reflector column: the reader's kind measures the frame's origin
    np.testing.assert_array_equal(back.kind.reflector, np.zeros(3))


def test_cli_calibrates_a_height_file(clm, height_csv, tmp_path, capsys):
    """The CLI calibrates the minimal set with the default prior; the file has no reflector, so
    the probed point (13 cm from the frame origin) is found from the data."""
    out, report = tmp_path / "X.urdf", tmp_path / "R.json"
    code = main(["calibrate", str(height_csv), "--out", str(out), "--report", str(report)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert out.is_file() and report.is_file()
    payload = json.loads(report.read_text())
    assert payload["measure"] == "height" and payload["training_errors"]["mean_position"] < 2e-5


def test_minimal_set_with_the_prior_calibrates_heights(clm, train, held_out):
    """The default calibration (minimal set, MAP with the 1 mm / 1 mrad prior) reaches the
    gauge's noise on held-out poses as the column selection does (measured 2.9 um)."""
    res = cal.calibrate(clm, train)
    assert res.map_fit and len(res.weak) > 0
    err = cal.pose_errors(res.model, held_out, res.device_M_base).summary()
    assert err.mean_position < 1e-5, err
