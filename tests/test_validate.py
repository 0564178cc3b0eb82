"""Validation statistics (``prru_pin.calibration.validate``) and ``prru-pin validate``: per point
(each marker of a set) RMS, mean, median, 95th percentile and max, and a baseline beside."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.cli import _error_table, main
from prru_pin.formats.measurements import write_measurements
from prru_pin.formats.urdf import urdf_string
from prru_pin.reflectors import ReflectorsMeasurement

# Three markers on the 3-PRRU platform [m] (off one line: they fix the whole frame).
NEST = np.array([[0.12, 0.05, 0.03], [-0.10, 0.08, 0.02], [0.0, -0.12, 0.04]])
NEST_ARGS = tuple(a for point in NEST.tolist() for a in ("--reflector", *map(str, point)))
POSES = 30
# Numbers computed by hand or by numpy once [m]: exact to rounding.
EXACT = 1e-15
# The true robot against its own noisy readings: 10 um noise per axis gives ~16 um distances;
# 50 um leaves room. The nominal robot (placement errors of ~1 mm) registered to the readings
# (device frame and marker points fitted) is still off by ~0.2 mm: 0.1 mm is the bound.
TRUE_MODEL_MAX_MEAN = 5e-5
NOMINAL_MIN_MEAN = 1e-4


def run(capsys, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


# ------------------------------------------------------------------------------ statistics
@pytest.mark.parametrize(
    ("errors", "expected"),
    [
        ([1.0, 2.0, 3.0, 4.0], (4, math.sqrt(7.5), 2.5, 2.5, 3.85, 4.0)),
        ([2.0], (1, 2.0, 2.0, 2.0, 2.0, 2.0)),
        (np.arange(1.0, 101.0), (100, math.sqrt(338350 / 100), 50.5, 50.5, 95.05, 100.0)),
    ],
    ids=["four", "one", "hundred"],
)
def test_error_statistics(errors, expected):
    s = cal.ErrorStatistics.of(errors)
    got = (s.count, s.rms, s.mean, s.median, s.p95, s.max)
    np.testing.assert_allclose(got, expected, rtol=EXACT, atol=0)
    assert cal.PERCENTILE == 95.0


@pytest.mark.parametrize("errors", [[], [1.0, float("nan")]], ids=["none", "nan"])
def test_error_statistics_of_nothing_are_nan(errors):
    s = cal.ErrorStatistics.of(errors)
    assert s.count == 0 and all(math.isnan(v) for v in (s.rms, s.mean, s.p95, s.max))


def test_marker_set_max_is_the_worst_marker_not_the_worst_pose_mean():
    """Two poses, two markers: per-pose means 2 and 2, but one marker is 3 off."""
    points = np.array([[1.0, 3.0], [2.0, 2.0]])
    errors = cal.PoseErrors(points.mean(axis=1), np.full(2, np.nan), points, ("marker1", "marker2"))
    s = errors.summary()
    assert s.max_position == 3.0 and s.mean_position == 2.0
    assert math.isnan(s.mean_orientation) and s.orientation is not None
    names = [name for name, _ in s.points]
    assert names == ["marker1", "marker2"]
    assert [stats.max for _, stats in s.points] == [2.0, 3.0]
    d = s.to_dict()
    assert d["position"]["max"] == 3.0 and d["points"]["marker2"]["median"] == 2.5
    assert d["orientation"] is None  # no orientation: null in the JSON


def test_one_point_summary_keeps_the_old_fields():
    """Poses without a marker set: one point per pose, the summary's four fields as before."""
    pos, ori = np.array([1e-5, 3e-5, 2e-5]), np.array([1e-4, 2e-4, 6e-4])
    s = cal.PoseErrors(pos, ori).summary()
    np.testing.assert_allclose(
        [s.mean_position, s.max_position, s.mean_orientation, s.max_orientation],
        [2e-5, 3e-5, 3e-4, 6e-4],
        rtol=EXACT,
    )
    assert [name for name, _ in s.points] == ["point"]
    assert s.orientation is not None and s.orientation.median == 2e-4


# ------------------------------------------------------------------------------ marker sets
@pytest.fixture(scope="module")
def marker_files(clm, tmp_path_factory) -> dict[str, Path]:
    """A 3-marker set read on a true robot: its readings, and the true robot's URDF."""
    folder = tmp_path_factory.mktemp("markers")
    sim = cal.simulate(clm, POSES, seed=4, measure=ReflectorsMeasurement(NEST))
    paths = {"csv": folder / "markers.csv", "truth": folder / "truth.urdf"}
    write_measurements(paths["csv"], sim.measurements)
    paths["truth"].write_text(urdf_string(sim.truth), encoding="utf-8")
    return paths


def test_pose_errors_of_a_marker_set_per_marker(clm):
    sim = cal.simulate(clm, 10, seed=5, measure=ReflectorsMeasurement(NEST))
    meas = sim.measurements
    errors = cal.pose_errors(sim.truth, meas, sim.device_M_base)
    assert errors.point_names == ("marker1", "marker2", "marker3")
    fk = pp.solve_forward_kinematics_batch(sim.truth, meas.actuators)
    expected = np.array(
        [
            np.linalg.norm(
                (value - meas.kind.predict(sim.device_M_base * f.oMplatform)).reshape(3, 3), axis=1
            )
            for f, value in zip(fk, meas.values, strict=True)
        ]
    )
    # the same computation in the same order
    np.testing.assert_allclose(errors.points, expected, rtol=EXACT, atol=0)
    # the per-pose position is still the mean over the markers (callers read it)
    np.testing.assert_allclose(errors.position, expected.mean(axis=1), rtol=1e-12, atol=0)
    assert errors.summary().max_position == expected.max()


def test_validate_prints_every_statistic_per_marker(capsys, marker_files):
    rc, out, err = run(
        capsys, "validate", marker_files["csv"], "--urdf", marker_files["truth"], *NEST_ARGS
    )
    assert rc == 0, err
    header = out.splitlines()[1]
    assert header.split() == ["RMS", "mean", "median", "95%", "max"]
    for name in ("marker1 [um]", "marker2 [um]", "marker3 [um]", "all markers [um]"):
        assert re.search(rf"^  {re.escape(name)}\s+model(\s+\d+\.\d\d){{5}}$", out, re.M), out
    assert "orientation [urad]" in out  # three markers fix the frame: an orientation error


def test_validate_json_has_the_statistics(capsys, marker_files):
    rc, out, err = run(
        capsys,
        "validate",
        marker_files["csv"],
        "--urdf",
        marker_files["truth"],
        *NEST_ARGS,
        "--json",
    )
    assert rc == 0, err
    d = json.loads(out)
    assert sorted(d["points"]) == ["marker1", "marker2", "marker3"]
    for stats in [*d["points"].values(), d["position"], d["orientation"]]:
        assert set(stats) == {"count", "rms", "mean", "median", "p95", "max"}
        assert stats["mean"] <= stats["rms"] <= stats["max"] and stats["p95"] <= stats["max"]
    assert d["position"]["count"] == 3 * POSES and d["points"]["marker1"]["count"] == POSES
    assert d["max_position"] == max(p["max"] for p in d["points"].values())
    assert d["mean_position"] < TRUE_MODEL_MAX_MEAN
    assert "baseline" not in d


# ------------------------------------------------------------------------------ baseline
def test_validate_with_a_baseline_side_by_side(capsys, marker_files):
    """The true robot beside the nominal one, each in its own fitted device frame."""
    nominal = pp.locate_urdf("prru.urdf")
    argv = ["validate", marker_files["csv"], "--urdf", marker_files["truth"], *NEST_ARGS]
    rc, out, err = run(capsys, *argv, "--baseline", nominal, "--json")
    assert rc == 0, err
    d = json.loads(out)
    base = d["baseline"]
    assert base["urdf"] == str(nominal) and base["measured_frame"] == "platform"
    assert base["device_frame_source"].startswith("device frame and measured frame's placement")
    assert base["position"]["count"] == d["position"]["count"]
    assert d["mean_position"] < TRUE_MODEL_MAX_MEAN < NOMINAL_MIN_MEAN < base["mean_position"]
    # its own registration: not the model's frame
    assert base["device_M_base"] != d["device_M_base"]
    rc, out, err = run(capsys, *argv, "--baseline", nominal)
    assert rc == 0, err
    lines = out.splitlines()
    row = next(k for k, line in enumerate(lines) if line.startswith("  marker1 ["))
    assert lines[row].split()[2] == "model" and lines[row + 1].split()[0] == "baseline"
    assert f"baseline {nominal} (platform): device frame and measured frame's placement" in out


def test_baseline_the_same_model_registered_is_no_worse(capsys, marker_files):
    """The model as its own baseline: the baseline's registration fits the marker points with
    the device frame (least squares on the file), so its errors are at most the model's with the
    given points, and of the same size (the true robot: both at the noise)."""
    truth = marker_files["truth"]
    argv = ["validate", marker_files["csv"], "--urdf", truth, *NEST_ARGS, "--json"]
    rc, out, err = run(capsys, *argv, "--baseline", truth)
    assert rc == 0, err
    d = json.loads(out)
    # 1e-9 m: the two fits stop at the solver's tolerance, not at one exact minimum
    assert d["baseline"]["position"]["rms"] <= d["position"]["rms"] + 1e-9
    assert d["baseline"]["position"]["rms"] > 0.5 * d["position"]["rms"]


def test_baseline_registers_the_measured_frame_a_calibration_moved(capsys, tmp_path):
    """A UR5 read at a tool frame 20 mm and 0.1 rad off ``wrist_3_link`` (6-D poses): its
    calibrated URDF declares ``wrist_3_link_calibrated``; the nominal baseline, which has no such
    link and declares no measured frame, is validated at ``wrist_3_link`` with that frame's
    placement fitted: near the noise, not the 20 mm a device frame alone would leave."""
    nominal = pp.locate_example_robot("ur_description/urdf/ur5_robot.urdf")
    ur5 = pp.load_model(nominal, measured_frame="wrist_3_link")
    tool = pin.SE3(pin.exp3(np.array([0.1, 0.0, 0.05])), np.array([0.02, 0.0, 0.01]))
    sim = cal.simulate(ur5, 20, seed=7, measure="pose", error_position=0.0, error_orientation=0.0)
    meas = sim.measurements
    moved = [pin.SE3ToXYZQUAT(pin.XYZQUATToSE3(v) * tool) for v in meas.values]
    csv = tmp_path / "poses.csv"
    write_measurements(csv, pp.Measurements(meas.actuators, np.array(moved), meas.kind))
    frame = ["--urdf", nominal, "--measured-frame", "wrist_3_link"]
    out_urdf = tmp_path / "c.urdf"
    rc, out, err = run(capsys, "calibrate", csv, *frame, "--out", out_urdf, "--level", "offsets")
    assert rc == 0, err
    assert '<measured_frame link="wrist_3_link_calibrated"' in out_urdf.read_text()
    rc, out, err = run(capsys, "validate", csv, "--urdf", out_urdf, "--baseline", nominal, "--json")
    assert rc == 0, err
    d = json.loads(out)
    assert d["baseline"]["measured_frame"] == "wrist_3_link"
    # the calibrate command's --measured-frame passed again: the calibrated frame, with a note
    again = ["validate", csv, "--urdf", out_urdf, "--measured-frame", "wrist_3_link", "--json"]
    rc, out, err = run(capsys, *again)
    assert rc == 0, err
    assert (
        "prru-pin: note: measured frame 'wrist_3_link': the file declares "
        "'wrist_3_link_calibrated', the calibrated placement of the frame measured on that link"
    ) in err
    assert json.loads(out)["position"] == d["position"]
    # 10 um simulated noise per axis: both models at ~17 um position error; 1e-4 m leaves room
    # and is 200 times below the tool offset a device-frame-only registration would leave
    assert d["mean_position"] < 1e-4 and d["baseline"]["mean_position"] < 1e-4


def test_registering_the_measured_frame_needs_a_fitted_device_frame(clm):
    sim = cal.simulate(clm, 12, seed=3)
    with pytest.raises(pp.InvalidValueError, match=r"register_measured_frame = 'with a device"):
        cal.validate(
            clm, sim.measurements, device_M_base=sim.device_M_base, register_measured_frame=True
        )


def test_baseline_with_other_actuators_is_refused(capsys, marker_files, tmp_path):
    """A baseline whose actuated joints differ cannot read the file's joint columns."""
    other = tmp_path / "renamed.urdf"
    text = pp.locate_urdf("prru.urdf").read_text(encoding="utf-8")
    other.write_text(text.replace('"limb1_p"', '"slider1"'), encoding="utf-8")
    argv = ["validate", marker_files["csv"], "--urdf", marker_files["truth"], *NEST_ARGS]
    rc, _, err = run(capsys, *argv, "--baseline", other)
    assert rc == 2
    assert err.count("\n") == 1, err
    assert re.search(r"--baseline = .* expected a model with the actuated joints .*limb1_p", err)
    assert "it has slider1" in err


@pytest.mark.parametrize(
    ("position", "label", "cell"),
    [(2e-3, "position [mm]", "2.000"), (2e-4, "position [um]", "200.00")],
    ids=["millimetres", "micrometres"],
)
def test_the_table_reads_millimetres_where_the_errors_are(position, label, cell):
    """A real robot's errors (mm) in mm, a calibrated one's in um: no 4900.00 um to count."""
    summary = cal.PoseErrors(np.full(4, position), np.full(4, 2e-4)).summary()
    lines = _error_table([("model", summary)]).splitlines()
    assert lines[2].split()[:4] == [*label.split(), "model", cell]
    assert lines[3].split()[:4] == ["orientation", "[urad]", "model", "200.00"]
