"""Tests of :mod:`prru_pin.formats.mocap`: a C3D file written with ezc3d from a simulated run of the
shipped 3-PRRU (three markers on the platform) and a joint CSV import to the marker readings they
recorded, and calibrate as well as the simulated CSV."""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ezc3d", reason="the recorders extra (ezc3d) is not installed")

import ezc3d

from prru_pin import calibration as cal
from prru_pin.exceptions import InvalidValueError, RecordingError
from prru_pin.formats.bags import write_recording_csv
from prru_pin.formats.measurements import read_measurements, write_measurements
from prru_pin.formats.mocap import import_c3d, read_joint_csv
from prru_pin.kinematics import solve_forward_kinematics_batch
from prru_pin.measures import Measurements
from prru_pin.reflectors import ReflectorsMeasurement

#: Three markers about 10 cm apart on the platform [m] (as tests/test_reflectors.py).
NEST = np.array([[0.12, 0.05, 0.03], [-0.10, 0.08, 0.02], [0.0, -0.12, 0.04]])
LABELS = ["PLAT_A", "PLAT_B", "PLAT_C"]
RATE_C3D, RATE_JOINTS = 150.0, 100.0  # [Hz]
NOISE_MARKERS = 50e-6  # a camera system's marker noise per axis and sample [m]
NOISE_JOINTS = 5e-6  # encoder noise per sample [m]
#: The pose whose dwell has a 0.25 s gap of marker 2 (kept, shortened) and the pose whose dwell
#: has marker 1 missing throughout (dropped).
GAP_POSE, LOST_POSE = 3, 5


def _timeline(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(n,) start and (n,) end [s] of each still dwell; moves between them."""
    dwell = rng.uniform(1.1, 1.4, n)
    move = rng.uniform(0.6, 1.0, n)
    start = np.concatenate([[0.0], np.cumsum(dwell + move)[:-1]])
    return start, start + dwell


def _joint_path(t: np.ndarray, acts: np.ndarray, start: np.ndarray, end: np.ndarray):
    """(N, n_act) actuators at times t: still at pose k, a cosine-profile joint move to k + 1."""
    k = np.clip(np.searchsorted(start, t, side="right") - 1, 0, len(acts) - 1)
    nxt = np.minimum(k + 1, len(acts) - 1)
    span = np.where(nxt > k, start[nxt] - end[k], 1.0)
    s = 0.5 * (1.0 - np.cos(np.pi * np.clip((t - end[k]) / span, 0.0, 1.0)))
    return acts[k] + s[:, None] * (acts[nxt] - acts[k])


def _write_c3d(path: Path, times: np.ndarray, xyz: np.ndarray, residuals: np.ndarray) -> Path:
    """A C3D of (N, 3 k) marker coordinates [m], written in mm, with a static floor marker."""
    c3d = ezc3d.c3d()
    points = c3d["parameters"]["POINT"]
    points["RATE"]["value"] = [RATE_C3D]
    points["UNITS"]["value"] = ["mm"]
    points["LABELS"]["value"] = ["FLOOR", *LABELS]
    k = xyz.shape[1] // 3
    data = np.ones((4, k + 1, len(times)))
    data[:3, 0, :] = np.array([[500.0], [0.0], [0.0]])
    data[:3, 1:, :] = xyz.reshape(len(times), k, 3).transpose(2, 1, 0) * 1e3
    c3d["data"]["points"] = data
    c3d["data"]["meta_points"]["residuals"] = np.concatenate(
        [np.zeros((1, 1, len(times))), residuals[None]], axis=1
    )
    c3d.write(str(path))
    return path


def _write_joints(path: Path, clm, times: np.ndarray, q: np.ndarray) -> Path:
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time", *reversed(clm.actuated_joints), "status"])  # any order
        for t, row in zip(times, q, strict=True):
            writer.writerow([repr(float(t)), *(repr(float(v)) for v in row[::-1]), "ok"])
    return path


@pytest.fixture(scope="module")
def sim(clm) -> cal.Simulation:
    """30 poses of a true 3-PRRU (1 mm / 1 mrad placement errors) seen by three markers."""
    return cal.simulate(clm, 30, seed=21, measure=ReflectorsMeasurement(NEST),
                        noise_position=NOISE_MARKERS)  # fmt: skip


@pytest.fixture(scope="module")
def recording(clm, sim, tmp_path_factory) -> tuple[Path, Path]:
    """The C3D (150 Hz, mm, gaps) and the joint CSV (100 Hz, its samples 3 ms off the frames)."""
    rng = np.random.default_rng(22)
    acts = sim.measurements.actuators
    start, end = _timeline(len(acts), rng)
    tm = np.arange(0.0, end[-1], 1 / RATE_C3D)
    fks = solve_forward_kinematics_batch(sim.truth, _joint_path(tm, acts, start, end))
    kind = sim.measurements.kind
    xyz = np.array([kind.predict(sim.device_M_base * fk.oMplatform) for fk in fks])
    xyz += rng.normal(0, NOISE_MARKERS, xyz.shape)
    residuals = np.zeros((3, len(tm)))
    mid = 0.5 * (start[GAP_POSE] + end[GAP_POSE])
    residuals[1, (tm > mid - 0.125) & (tm < mid + 0.125)] = -1.0  # marker 2 occluded
    xyz[(tm >= start[LOST_POSE] - 0.1) & (tm <= end[LOST_POSE] + 0.1), :3] = np.nan  # marker 1
    folder = tmp_path_factory.mktemp("mocap")
    tj = np.arange(0.003, end[-1], 1 / RATE_JOINTS)
    q = _joint_path(tj, acts, start, end) + rng.normal(0, NOISE_JOINTS, (len(tj), acts.shape[1]))
    return (
        _write_c3d(folder / "run.c3d", tm, xyz, residuals),
        _write_joints(folder / "joints.csv", clm, tj, q),
    )


def test_c3d_rows_are_the_simulated_readings(clm, sim, recording):
    imported = import_c3d(*recording, clm, markers=",".join(LABELS))
    meas = imported.measurements
    assert isinstance(meas.kind, ReflectorsMeasurement) and meas.kind.count == 3
    kept = [k for k in range(sim.measurements.n) if k != LOST_POSE]
    truth = sim.truth_measurements.subset(kept)
    assert meas.n == truth.n  # the pose without marker 1 is dropped, the one with a gap kept
    # 5 sigma of a mean of the fewest samples averaged (the importer's error is that noise)
    n_joints, n_markers = imported.samples.min(axis=0)
    np.testing.assert_allclose(
        meas.actuators, truth.actuators, rtol=0, atol=5 * NOISE_JOINTS / math.sqrt(n_joints)
    )
    np.testing.assert_allclose(
        meas.values, truth.values, rtol=0, atol=5 * NOISE_MARKERS / math.sqrt(n_markers)
    )
    # the gap shortened its window to the longer part: about half of the 1.1-1.4 s dwell
    gap_row = kept.index(GAP_POSE)
    assert 0.5 <= np.diff(imported.intervals[gap_row])[0] < 0.7
    assert re.search(r"marker 'PLAT_B' \(marker 2\) missing in 3[78] frame", imported.summary)
    assert "columns not used: status" in imported.summary
    # one clock: the motion-matched lag is near 0, to the estimate's ~2 ms (measured -1.8 ms)
    assert abs(imported.lag) < 3e-3, imported.lag


def test_imported_c3d_calibrates_as_well_as_the_simulated_csv(clm, sim, recording, tmp_path):
    """Both files calibrate (level full, the markers' points given); held-out mean position
    error over 30 other poses of the true robot: the import's (29 rows, means of >= 80 frames)
    at most half the simulated CSV's (30 rows, one reading each; measured 2.43 um against
    25.9 um)."""
    imported = import_c3d(*recording, clm, markers=LABELS)
    from_c3d = read_measurements(write_recording_csv(imported, tmp_path / "c3d.csv"), clm)
    from_sim = read_measurements(write_measurements(tmp_path / "sim.csv", sim.measurements), clm)
    held = cal.simulate(
        clm, 30, seed=23, truth=sim.truth, device_M_base=sim.device_M_base,
        params_true=sim.params_true, measure=ReflectorsMeasurement(NEST),
    )  # fmt: skip
    errors = {}
    for name, meas in (("c3d", from_c3d), ("sim", from_sim)):
        res = cal.calibrate(clm, meas, reflector=NEST, level="full")
        assert res.fit.converged
        errors[name] = (
            cal.pose_errors(res.model, held.truth_measurements, res.device_M_base)
            .summary()
            .mean_position
        )
    assert errors["c3d"] <= 0.5 * errors["sim"], errors


def _joints_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "joints.csv"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("time,limb1_p,limb2_p,limb3\n0,0,0,0\n", r"no column 'limb3_p' \(closest: 'limb3'\)"),
        ("t,limb1_p,limb2_p,limb3_p\n0,0,0,0\n", r"no column 'time'; expected time, limb1_p"),
        ("time,limb1_p,limb2_p,limb3_p\n0,0,x,0\n", r"row 1 .*'limb2_p': 'x' is not a finite"),
        ("time,limb1_p,limb2_p,limb3_p\n1,0,0,0\n0,0,0,0\n", r"row 2: time 0.0 is before"),
        ("time,limb1_p,limb2_p,limb3_p\n", r"no data rows after the header"),
    ],
    ids=["misspelt-joint", "no-time", "not-a-number", "time-goes-back", "no-rows"],
)
def test_joint_csv_refusals(clm, tmp_path, text, match):
    with pytest.raises(RecordingError, match=match):
        read_joint_csv(_joints_file(tmp_path, text), clm)


def test_joint_csv_reads_any_order(clm, tmp_path):
    path = _joints_file(tmp_path, "limb3_p,time,limb1_p,limb2_p,note\n0.3,0.5,0.1,0.2,a\n")
    times, q, notes = read_joint_csv(path, clm)
    np.testing.assert_array_equal(times, [0.5])
    np.testing.assert_array_equal(q, [[0.1, 0.2, 0.3]])
    assert notes == [f"{path}: columns not used: note"]


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        (
            {"markers": "PLAT_A,PLAT_B,PLAT_D"},
            RecordingError,
            r"no marker labelled 'PLAT_D'; the file's labels: PLAT_A, PLAT_B, PLAT_C, FLOOR",
        ),
        ({"markers": "PLAT_A,PLAT_A"}, InvalidValueError, r"one or more distinct marker labels"),
        (
            {"markers": LABELS, "marker_threshold": 1e-6},
            RecordingError,
            r"no still window: .*markers 1e-06 m.*longest still stretch: joints \d\.\d+ s",
        ),
        (
            {"markers": LABELS, "max_offset": 0.0},
            InvalidValueError,
            r"max_offset = 0.0 is invalid; expected a finite value > 0",
        ),
    ],
    ids=["unknown-label", "repeated-label", "no-still-window", "bad-offset"],
)
def test_c3d_refusals(clm, recording, options, error, match):
    with pytest.raises(error, match=match):
        import_c3d(*recording, clm, **options)


def test_not_a_c3d(clm, recording, tmp_path):
    fake = tmp_path / "run.c3d"
    fake.write_text("hello")
    with pytest.raises(RecordingError, match=r"run.c3d: not a C3D file ezc3d can read"):
        import_c3d(fake, recording[1], clm, markers=LABELS)
    with pytest.raises(RecordingError, match=r"absent.c3d: no such file"):
        import_c3d(tmp_path / "absent.c3d", recording[1], clm, markers=LABELS)


def test_units_are_read_from_the_file(clm, sim, recording, tmp_path):
    """The same trajectories written in metres import to the same rows; unknown units refused."""
    c3d = ezc3d.c3d(str(recording[0]))
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    c3d["data"]["points"][:3] *= 1e-3
    c3d.write(str(tmp_path / "metres.c3d"))
    in_mm = import_c3d(*recording, clm, markers=LABELS).measurements
    in_m = import_c3d(tmp_path / "metres.c3d", recording[1], clm, markers=LABELS).measurements
    # float32 storage of the coordinates: 6e-8 relative, 0.1 um at 2 m
    np.testing.assert_allclose(in_m.values, in_mm.values, rtol=0, atol=1e-6)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["in"]
    c3d.write(str(tmp_path / "inches.c3d"))
    with pytest.raises(RecordingError, match=r"POINT:UNITS = 'in': expected one of mm, cm, m"):
        import_c3d(tmp_path / "inches.c3d", recording[1], clm, markers=LABELS)
    assert isinstance(in_m, Measurements)
