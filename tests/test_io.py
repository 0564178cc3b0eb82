"""Measurement CSV files and URDF export (nominal and calibrated)."""

from __future__ import annotations

import dataclasses
import json
import os
import time
import tracemalloc
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

import prru_pin as pp
from prru_pin import cli
from prru_pin.exceptions import OutputExistsError, UnknownNameError
from prru_pin.formats.measurements import DEFAULT_MAX_BYTES, read_measurements, write_measurements
from prru_pin.formats.urdf import urdf_string, write_urdf
from prru_pin.measures import Measurements, PointMeasurement, PoseMeasurement

# Placements rebuilt from a written URDF: 17-digit text and rpy -> matrix lose ~1e-16.
PLACEMENT_TOL = 1e-12
# Forward kinematics of two models: closure solves stop at 1e-12, amplified by the conditioning.
FK_TOL = 1e-9
# yourdfpy and Pinocchio compose the same origins in different float order.
TREE_FK_TOL = 1e-9
MEASURES = ("pose", "position")


def _max_diff(a_M_b: pin.SE3, c_M_d: pin.SE3) -> float:
    return float(np.max(np.abs(a_M_b.homogeneous - c_M_d.homogeneous)))


def _assert_same_placements(model: pin.Model, other: pin.Model, tol: float) -> None:
    assert list(model.names) == list(other.names)
    for jid in range(1, model.njoints):
        assert model.parents[jid] == other.parents[jid]
        assert _max_diff(model.jointPlacements[jid], other.jointPlacements[jid]) <= tol
    for frame in model.frames:
        if frame.type != pin.FrameType.BODY:
            continue
        twin = other.frames[other.getFrameId(frame.name, pin.FrameType.BODY)]
        assert frame.parentJoint == twin.parentJoint, frame.name
        assert _max_diff(frame.placement, twin.placement) <= tol, frame.name


def _actuator_samples(clm: pp.ClosedLoopModel, rng: np.random.Generator, m: int) -> np.ndarray:
    """(m, n_act) [m] actuators well inside the limits (80 % of the range)."""
    lim = clm.actuator_limits
    mid, half = lim.mean(axis=1), 0.4 * (lim[:, 1] - lim[:, 0])
    return mid + rng.uniform(-1.0, 1.0, (m, len(clm.actuated_joints))) * half


@pytest.fixture(scope="module")
def calibrated(clm) -> dict[str, pp.ClosedLoopModel]:
    """Calibrated models, one per measure kind (params ~ N(0, 1e-3), seeded)."""
    rng = np.random.default_rng(2024)
    out = {}
    for measure in MEASURES:
        em = pp.build_error_model(clm, measure)
        out[measure] = em.apply(rng.normal(0.0, 1e-3, em.n))
    return out


# ---------------------------------------------------------------------------------------------
# URDF export
# ---------------------------------------------------------------------------------------------


def test_urdf_round_trip_nominal(clm, tmp_path):
    path = write_urdf(clm, tmp_path / "nominal.urdf")
    loaded = pp.load_model(path)
    _assert_same_placements(clm.model, loaded.model, PLACEMENT_TOL)
    assert loaded.actuated_joints == clm.actuated_joints
    assert loaded.passive_joints == clm.passive_joints
    assert loaded.measured_frame == clm.measured_frame
    strip = [(c.name, c.type, c.frame_a, c.frame_b) for c in clm.closures]
    assert [(c.name, c.type, c.frame_a, c.frame_b) for c in loaded.closures] == strip
    text = path.read_text()
    assert "Written by prru_pin" in text and "nominal model" in text
    root = ET.fromstring(text)
    assert len(root.findall("transmission")) == len(clm.actuated_joints)
    assert [e.get("name") for e in root.findall("loop_closure")] == [c.name for c in clm.closures]
    # limits and axes are the template's
    template = ET.fromstring(clm.urdf_xml)
    for joint in template.findall("joint"):
        twin = root.find(f"joint[@name='{joint.get('name')}']")
        for tag in ("axis", "limit"):
            old, new = joint.find(tag), twin.find(tag)
            assert (old is None and new is None) or old.attrib == new.attrib


@pytest.mark.parametrize("measure", MEASURES, ids=[f"{m}-error-model" for m in MEASURES])
def test_urdf_calibrated_forward_kinematics(clm, calibrated, measure, tmp_path, rng):
    cal = calibrated[measure]
    path = write_urdf(cal, tmp_path / "calibrated.urdf")
    assert "calibrated model" in path.read_text()
    loaded = pp.load_model(path)
    _assert_same_placements(cal.model, loaded.model, PLACEMENT_TOL)
    for actuators in _actuator_samples(clm, rng, 5):
        expected = pp.solve_forward_kinematics(cal, actuators).oMplatform
        got = pp.solve_forward_kinematics(loaded, actuators).oMplatform
        assert _max_diff(expected, got) <= FK_TOL
    # the calibration is visible: the nominal model's FK differs by far more than FK_TOL
    nominal = pp.solve_forward_kinematics(clm, actuators).oMplatform
    assert _max_diff(expected, nominal) > 1e3 * FK_TOL


@pytest.mark.parametrize("measure", MEASURES, ids=[f"{m}-error-model" for m in MEASURES])
def test_urdf_calibrated_yourdfpy_matches_pinocchio(calibrated, measure, tmp_path, rng):
    cal = calibrated[measure]
    path = write_urdf(cal, tmp_path / "calibrated.urdf")
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    model, data = cal.model, cal.model.createData()
    for _ in range(3):
        # random tree configuration (loops open): checks every origin, not only assembled ones
        q = rng.uniform(-0.5, 0.5, model.nq)
        pin.framesForwardKinematics(model, data, q)
        robot.update_cfg(
            {model.names[j]: q[model.joints[j].idx_q] for j in range(1, model.njoints)}
        )
        for link in ("limb1_end", "limb2_end", "limb3_end", "platform"):
            oMf = data.oMf[model.getFrameId(link, pin.FrameType.BODY)]
            base_M_link = robot.get_transform(frame_to=link, frame_from="base")
            assert np.max(np.abs(base_M_link - oMf.homogeneous)) <= TREE_FK_TOL, link


def test_urdf_declares_overridden_measured_frame(tmp_path):
    clm = pp.load_model(measured_frame="platform_anchor1")
    loaded = pp.load_model(write_urdf(clm, tmp_path / "m.urdf"))
    assert loaded.measured_frame == "platform_anchor1"


def test_urdf_rejects_link_offset_from_its_joint(clm):
    model = pin.Model(clm.model)
    fid = model.getFrameId("limb1_link1", pin.FrameType.BODY)
    frame = model.frames[fid]
    frame.placement = pin.SE3(np.eye(3), np.array([1e-3, 0.0, 0.0]))
    model.frames[fid] = frame
    broken = dataclasses.replace(clm, model=model)
    with pytest.raises(pp.UrdfError, match=r"link 'limb1_link1' is offset from its parent joint"):
        urdf_string(broken)


# ---------------------------------------------------------------------------------------------
# Writers: overwrite protection, atomicity
# ---------------------------------------------------------------------------------------------


def _write_urdf(clm, path, force):
    return write_urdf(clm, path, force=force)


def _write_csv(clm, path, force):
    meas = Measurements(np.zeros((1, 3)), np.zeros((1, 3)), PointMeasurement())
    return write_measurements(path, meas, force=force)


@pytest.mark.parametrize("writer", [_write_urdf, _write_csv], ids=["urdf", "csv"])
def test_overwrite_needs_force(clm, tmp_path, writer):
    path = tmp_path / "out.txt"
    path.write_text("old")
    with pytest.raises(OutputExistsError, match=r"out\.txt exists; pass force=True") as err:
        writer(clm, path, False)
    assert err.value.path == str(path)
    assert path.read_text() == "old"
    assert writer(clm, path, True) == path
    assert path.read_text() != "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]  # no temp file left


@pytest.mark.parametrize("writer", [_write_urdf, _write_csv], ids=["urdf", "csv"])
def test_write_into_missing_folder(clm, tmp_path, writer):
    with pytest.raises(
        pp.OutputPathError, match=r"does not exist \(outputs go into an existing folder\)"
    ):
        writer(clm, tmp_path / "nowhere" / "out.txt", False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("writer", [_write_urdf, _write_csv], ids=["urdf", "csv"])
def test_writers_never_replace_a_device(clm, writer):
    """The Python writers share the CLI's output rules: a device is never replaced, force or not."""
    with pytest.raises(pp.OutputPathError, match=r"/dev/null: it is a character device"):
        writer(clm, Path("/dev/null"), True)


# ---------------------------------------------------------------------------------------------
# Measurement CSV
# ---------------------------------------------------------------------------------------------


def _random_measurements(clm, rng, m: int, measure: str) -> Measurements:
    actuators, positions = _actuator_samples(clm, rng, m), rng.normal(0.0, 0.3, (m, 3))
    if measure == "position":
        return Measurements(actuators, positions, PointMeasurement())
    quat = rng.normal(size=(m, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return Measurements(actuators, np.hstack([positions, quat]), PoseMeasurement())


@pytest.mark.parametrize("measure", MEASURES, ids=MEASURES)
def test_csv_round_trip_is_exact(clm, tmp_path, rng, measure):
    meas = _random_measurements(clm, rng, 20, measure)
    extra = {
        "temperature": rng.normal(20.0, 1.0, meas.n),
        "label": np.array([f"p{k}" for k in range(20)]),
    }
    path = write_measurements(tmp_path / "m.csv", meas, extra_columns=extra)
    header = path.read_text().splitlines()[0].split(",")
    assert header == ["q1", "q2", "q3", *meas.kind.columns, "temperature", "label"]
    back = read_measurements(path, clm)
    assert back.kind.name == measure and back.n == 20 and back.source == str(path)
    assert np.array_equal(back.actuators, meas.actuators)
    # the kind's columns only: (20, 7) x, y, z, qx, qy, qz, qw for poses, (20, 3) for points
    assert back.values.shape == (20, meas.kind.width)
    assert np.array_equal(back.values, meas.values)


def test_csv_columns_in_any_order_and_extra_columns_ignored(clm, tmp_path):
    path = tmp_path / "m.csv"
    path.write_text(
        "note,qw,z,q3,qy,x,q1,qz,y,qx,q2,stamp\n"
        "first,1,0.3,0.03,0,0.1,0.01,0,0.2,0,0.02,12:00\n"
        "\n"  # blank lines are skipped
        "second,0,0.6,-0.03,0,0.4,-0.01,0,0.5,1,-0.02,12:01\n"
    )
    meas = read_measurements(path, clm)
    assert meas.kind.name == "pose" and meas.n == 2
    np.testing.assert_array_equal(meas.actuators, [[0.01, 0.02, 0.03], [-0.01, -0.02, -0.03]])
    np.testing.assert_array_equal(meas.values[:, :3], [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    np.testing.assert_array_equal(meas.values[:, 3:], [[0, 0, 0, 1], [1, 0, 0, 0]])
    poses = [pin.XYZQUATToSE3(v) for v in meas.values]
    assert np.allclose(poses[1].rotation, np.diag([1.0, -1.0, -1.0]), atol=1e-15)


def test_position_only_file(clm, tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("q1,q2,q3,x,y,z\n0,0,0,0.1,0.2,0.3\n")
    meas = read_measurements(path, clm)
    assert meas.kind.name == "position" and isinstance(meas.kind, PointMeasurement)
    np.testing.assert_array_equal(meas.values, [[0.1, 0.2, 0.3]])  # no orientation columns
    # a point reading fixes no orientation: no measured frame can be made of it
    assert meas.kind.measured_frame(meas.values[0]) is None


def test_quaternion_within_tolerance_is_normalised(clm, tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("q1,q2,q3,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0.6,0,0,0.80000008\n")
    quat = read_measurements(path, clm, quaternion_tol=1e-6).values[0, 3:]
    # normalised to rounding (one division): a few eps
    assert abs(np.linalg.norm(quat) - 1.0) <= 4 * np.finfo(float).eps
    np.testing.assert_allclose(
        quat, np.array([0.6, 0, 0, 0.80000008]) / np.hypot(0.6, 0.80000008), rtol=1e-15
    )


def test_read_leaves_file_unchanged_and_opens_read_only(clm, tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("q1,q2,q3,x,y,z\n0,0,0,0.1,0.2,0.3\n")
    before = (path.read_bytes(), path.stat().st_mtime_ns)
    path.chmod(0o444)
    try:
        read_measurements(path, clm)
    finally:
        path.chmod(0o644)
    assert (path.read_bytes(), path.stat().st_mtime_ns) == before


HEAD = "q1,q2,q3,x,y,z,qx,qy,qz,qw\n"
ROW = "0,0,0,0.1,0.2,0.3,0,0,0,1\n"
ROW2 = "0.01,0,0,0.1,0.2,0.3,0,0,0,1\n"
BAD_FILES = {
    "empty-file": ("", {}, r"the file is empty \(no header row\)"),
    "header-only": (HEAD, {}, r"no data rows after the header"),
    "missing-columns": (
        "q1,q2,x,y,w\n0,0,0,0,0\n",
        {},
        r"missing column\(s\) q3, z; the header has \['q1', 'q2', 'x', 'y', 'w'\]; "
        r"required: q1, q2, q3 \(actuators .*\) and the columns of one measurement kind "
        # the kinds in their registration order (the package's imports): either of the two last
        r"\(pose: x, y, z, qx, qy, qz, qw; position: x, y, z; "
        r"(height: z; )?reflectors: x1, y1, z1, x2, \.\.\., zk \(k reflectors\)(; height: z)?\)",
    ),
    "some-quaternion-columns": (
        "q1,q2,q3,x,y,z,qx,qy\n0,0,0,0,0,0,0,0\n",
        {},
        r"only some pose columns: has qx, qy, missing qz, qw; give all of x, y, z, qx, qy, qz, "
        r"qw \(pose measurements\) or none \(position\)",
    ),
    "non-numeric": (
        HEAD + ROW + "0,abc,0,0.1,0.2,0.3,0,0,0,1\n",
        {},
        r"data row 2 \(1-based, header not counted; file line 3\), "
        r"column 'q2': 'abc' is not a number",
    ),
    "empty-value": (
        HEAD + "0,0,0,0.1,,0.3,0,0,0,1\n",
        {},
        r"data row 1 .*column 'y': the value is empty",
    ),
    "nan": (
        HEAD + "0,0,0,0.1,nan,0.3,0,0,0,1\n",
        {},
        r"data row 1 .*column 'y': 'nan' is not finite",
    ),
    "inf": (
        HEAD + ROW + "0,0,0,0.1,0.2,-inf,0,0,0,1\n",
        {},
        r"data row 2 .*column 'z': '-inf' is not finite",
    ),
    "non-unit-quaternion": (
        HEAD + "0,0,0,0.1,0.2,0.3,0,0,0,1.1\n",
        {},
        r"data row 1 .*quaternion \(qx, qy, qz, qw\) = \(0.0, 0.0, 0.0, 1.1\) has norm 1.1",
    ),
    "duplicate-rows": (
        HEAD + ROW + ROW2 + ROW,
        {},
        r"data rows 1 and 3 \(1-based, header not counted; file lines 2 and 4\) are identical",
    ),
    "too-few-rows": (
        HEAD + ROW + ROW2,
        {"min_poses": 5},
        r"2 data row\(s\); at least 5 poses are required",
    ),
    "too-few-rows-for-parameters": (
        HEAD + ROW + ROW2,
        {"n_parameters": 40},
        r"40 parameters need at least 7 poses \(6 equations per pose measurement\)",
    ),
    "actuator-outside-limits": (
        HEAD + ROW + "0,0.2,0,0.1,0.2,0.3,0,0,0,1\n",
        {},
        r"data row 2 .*column 'q2' \(actuator limb2_p\): 0.2 is outside its limits \[-0.1, 0.1\]",
    ),
    "wrong-field-count": (
        HEAD + "0,0,0,0.1,0.2,0.3,0,0,0\n",
        {},
        r"data row 1 .*has 9 fields; the header has 10",
    ),
    "unknown-actuator-column": (
        "q1,q2,q3,q4,x,y,z\n0,0,0,0,0,0,0\n",
        {},
        r"column 'q4' has no actuator: the model has 3 actuated joints",
    ),
    "duplicate-column": ("q1,q2,q3,x,y,z,x\n0,0,0,0,0,0,0\n", {}, r"column 'x' appears twice"),
    "semicolons": ("q1;q2;q3;x;y;z\n0;0;0;0;0;0\n", {}, r"must be comma-separated"),
}


@pytest.mark.parametrize(("text", "kwargs", "match"), BAD_FILES.values(), ids=BAD_FILES.keys())
def test_bad_measurement_file(clm, tmp_path, text, kwargs, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    before = (path.read_bytes(), path.stat().st_mtime_ns)
    with pytest.raises(pp.MeasurementError, match=match) as err:
        read_measurements(path, clm, **kwargs)
    assert err.value.source == str(path)
    assert str(path) in str(err.value)
    assert (path.read_bytes(), path.stat().st_mtime_ns) == before


def test_missing_file(clm, tmp_path):
    with pytest.raises(pp.MeasurementError, match=r"nothere\.csv: no such file"):
        read_measurements(tmp_path / "nothere.csv", clm)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"min_poses": 0}, r"min_poses = 0"), ({"quaternion_tol": -1.0}, r"quaternion_tol = -1.0")],
    ids=["min-poses", "quaternion-tol"],
)
def test_bad_read_options(clm, tmp_path, kwargs, match):
    path = tmp_path / "m.csv"
    path.write_text(HEAD + ROW)
    with pytest.raises(pp.InvalidValueError, match=match):
        read_measurements(path, clm, **kwargs)


# ---------------------------------------------------------------------------------------------
# Measurements dataclass
# ---------------------------------------------------------------------------------------------


def test_measurements_subset_and_poses(clm, rng):
    meas = _random_measurements(clm, rng, 6, "pose")
    sub = meas.subset([4, 1])
    assert sub.kind is meas.kind and sub.source == meas.source
    np.testing.assert_array_equal(sub.actuators, meas.actuators[[4, 1]])
    np.testing.assert_array_equal(sub.values[:, :3], meas.values[[4, 1], :3])
    np.testing.assert_array_equal(sub.values[:, 3:], meas.values[[4, 1], 3:])
    assert meas.subset(2).n == 1 and meas.subset(np.arange(6) % 2 == 0).n == 3
    pose = [pin.XYZQUATToSE3(v) for v in meas.values][3]
    quat = meas.values[3, 3:]
    np.testing.assert_array_equal(pose.translation, meas.values[3, :3])
    # quaternion -> rotation matrix: rounding only
    np.testing.assert_allclose(
        pin.SE3ToXYZQUAT(pose)[3:] * np.sign(quat[3]),
        quat * np.sign(quat[3]),
        atol=1e-15,
    )
    assert not meas.values.flags.writeable
    assert not meas.actuators.flags.writeable
    with pytest.raises(pp.InvalidValueError, match=r"idx = \[7\] is invalid"):
        meas.subset([7])
    with pytest.raises(pp.InvalidValueError, match=r"selecting >= 1 row"):
        meas.subset([])


@pytest.mark.parametrize(
    ("actuators", "values", "kind", "match"),
    [
        (
            np.zeros((2, 3)),
            np.zeros((3, 3)),
            PointMeasurement(),
            r"values has shape \(3, 3\); expected \(2, 3\)",
        ),
        (
            np.zeros((2, 3)),
            np.zeros((2, 6)),  # x, y, z and only three quaternion columns
            PoseMeasurement(),
            r"values has shape \(2, 6\); expected \(2, 7\)",
        ),
        (np.zeros((0, 3)), np.zeros((0, 3)), PointMeasurement(), r"actuators has shape \(0, 3\)"),
        (
            np.zeros((1, 3)),
            [[0.0, np.nan, 0.0]],
            PointMeasurement(),
            r"values\[0, 1\] = nan is not finite",
        ),
    ],
    ids=["positions-rows", "quaternion-cols", "no-rows", "nan"],
)
def test_measurements_validation(actuators, values, kind, match):
    with pytest.raises(pp.MeasurementError, match=match):
        Measurements(actuators, values, kind)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"x": np.zeros(2)}, r"extra column name = 'x'"),
        ({"q4": np.zeros(2)}, r"extra column name = 'q4'"),
        ({"t": np.zeros(3)}, r"extra column 't' = 'shape \(3,\)'"),
    ],
    ids=["reserved", "actuator-like", "wrong-length"],
)
def test_write_measurements_bad_extra_columns(tmp_path, extra, match):
    meas = Measurements(np.zeros((2, 3)), np.ones((2, 3)), PointMeasurement())
    with pytest.raises(pp.InvalidValueError, match=match):
        write_measurements(tmp_path / "m.csv", meas, extra_columns=extra)
    assert list(tmp_path.iterdir()) == []


def test_written_file_permissions_follow_umask(tmp_path):
    meas = Measurements(np.zeros((1, 3)), np.ones((1, 3)), PointMeasurement())
    path = write_measurements(tmp_path / "m.csv", meas)
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    assert isinstance(path, Path)


# A serial arm whose movable joint hangs from a link offset by a fixed joint, and a fixed joint
# without <origin>: exercises the parts of the export the 3-PRRU does not.
ARM_URDF = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/>
  <link name="mount"/>
  <link name="arm"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0"
    izz="1"/></inertial></link>
  <link name="slider"/>
  <link name="tip"/>
  <joint name="mount_joint" type="fixed">
    <parent link="base"/><child link="mount"/><origin xyz="0.1 0.2 0.3" rpy="0.1 0.2 0.3"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="mount"/><child link="arm"/><origin xyz="0 0 0.1" rpy="0 0.3 0"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="prismatic">
    <parent link="arm"/><child link="slider"/><origin xyz="0.2 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-0.1" upper="0.1" effort="1" velocity="1"/>
  </joint>
  <joint name="tip_joint" type="fixed"><parent link="slider"/><child link="tip"/></joint>
  <transmission name="t1"><joint name="j1"/></transmission>
  <transmission name="t2"><joint name="j2"/></transmission>
  <measured_frame link="tip"/>
</robot>
"""


def test_urdf_export_of_offset_parents_and_missing_origins(tmp_path, rng):
    arm = pp.load_model_from_string(ARM_URDF)
    model = pin.Model(arm.model)
    for jid in range(1, model.njoints):
        model.jointPlacements[jid] = model.jointPlacements[jid] * pin.exp6(rng.normal(0, 1e-2, 6))
    for link in ("mount", "tip"):  # mount: the parent link of j1, offset from the universe
        fid = model.getFrameId(link, pin.FrameType.BODY)
        frame = model.frames[fid]
        frame.placement = frame.placement * pin.exp6(rng.normal(0, 1e-2, 6))
        model.frames[fid] = frame
    moved = dataclasses.replace(arm, model=model)
    path = write_urdf(moved, tmp_path / "arm.urdf")
    loaded = pp.load_model(path)
    _assert_same_placements(moved.model, loaded.model, PLACEMENT_TOL)
    assert loaded.measured_frame == "tip"
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    data = model.createData()
    q = np.array([0.7, -0.05])
    pin.framesForwardKinematics(model, data, q)
    robot.update_cfg({"j1": q[0], "j2": q[1]})
    oMtip = data.oMf[model.getFrameId("tip", pin.FrameType.BODY)]
    assert np.max(np.abs(robot.get_transform("tip", "base") - oMtip.homogeneous)) <= TREE_FK_TOL


# ---------------------------------------------------------------------------------------------
# Measurement CSV: actuators by URDF name, held joints, units, size limits
# ---------------------------------------------------------------------------------------------

JOINTS = ("limb1_p", "limb2_p", "limb3_p")  # the shipped 3-PRRU's actuated joints, in order
# The longest line read_measurements accepts [characters, terminator not counted]
# (prru_pin.formats._csv_stream.MAX_LINE).
MAX_LINE = 1 << 20


def _csv_text(header: list[str], rows: np.ndarray | list[list[object]]) -> str:
    cells = [[repr(float(v)) if not isinstance(v, str) else v for v in row] for row in rows]
    return "\n".join(",".join(r) for r in [header, *cells]) + "\n"


def test_default_max_bytes_is_512_mib():
    assert DEFAULT_MAX_BYTES == 512 * 2**20


@pytest.mark.parametrize(
    "order", [(0, 1, 2), (2, 0, 1), (1, 2, 0)], ids=["in-order", "shuffled", "shuffled-2"]
)
@pytest.mark.parametrize("measure", MEASURES, ids=MEASURES)
def test_csv_actuators_by_joint_name_match_numbered(clm, tmp_path, rng, measure, order):
    assert clm.actuated_joints == JOINTS
    meas = _random_measurements(clm, rng, 8, measure)
    numbered = read_measurements(write_measurements(tmp_path / "q.csv", meas), clm)
    # URDF names in another order, a passive joint's column, a timestamp and a label: ignored
    header = ["stamp", *(JOINTS[j] for j in order), "limb1_r1", *meas.kind.columns, "label"]
    rows = [
        [str(k), *(a[j] for j in order), 0.7, *v, f"p{k}"]
        for k, (a, v) in enumerate(zip(meas.actuators, meas.values, strict=True))
    ]
    path = tmp_path / "named.csv"
    path.write_text(_csv_text(header, rows))
    named = read_measurements(path, clm)
    assert named.kind.name == measure and named.held == () and numbered.held == ()
    np.testing.assert_array_equal(named.actuators, numbered.actuators)
    np.testing.assert_array_equal(named.actuators, meas.actuators)
    np.testing.assert_array_equal(named.values, numbered.values)


@pytest.mark.parametrize(
    ("hold", "value"), [({"limb2_p": 0.042}, 0.042), (None, 0.0)], ids=["given", "default-0"]
)
def test_csv_unlisted_joint_is_held(clm, tmp_path, rng, hold, value):
    meas = _random_measurements(clm, rng, 5, "pose")
    header = ["limb3_p", "limb1_p", "limb2_r1", *meas.kind.columns]  # limb2_p not listed
    rows = [[a[2], a[0], 0.1, *v] for a, v in zip(meas.actuators, meas.values, strict=True)]
    path = tmp_path / "held.csv"
    path.write_text(_csv_text(header, rows))
    got = read_measurements(path, clm, hold=hold)
    assert got.held == (("limb2_p", value),)
    np.testing.assert_array_equal(got.actuators[:, 1], np.full(5, value))
    np.testing.assert_array_equal(got.actuators[:, [0, 2]], meas.actuators[:, [0, 2]])
    np.testing.assert_array_equal(got.values, meas.values)
    assert got.subset([3, 1]).held == got.held


def test_csv_two_joints_held_in_actuated_order(clm, tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("x,y,z,limb2_p\n0.1,0.2,0.3,0.01\n0.1,0.2,0.4,0.02\n")
    got = read_measurements(path, clm, hold={"limb3_p": -0.05, "limb1_p": 0.03})
    assert got.held == (("limb1_p", 0.03), ("limb3_p", -0.05))
    np.testing.assert_array_equal(got.actuators, [[0.03, 0.01, -0.05], [0.03, 0.02, -0.05]])


@pytest.mark.parametrize(
    ("column", "joint", "position"),
    [("limb2", "limb2_p", 2), ("limb_2p", "limb2_p", 2), ("lmb2_p", "limb2_p", 2)],
    ids=["suffix-dropped", "underscore-moved", "letter-dropped"],
)
def test_csv_misspelt_actuator_column_is_refused(clm, tmp_path, rng, column, joint, position):
    # a column that names no joint, closest to an actuated joint the file does not list: a typo
    meas = _random_measurements(clm, rng, 5, "pose")
    header = ["limb1_p", column, "limb3_p", *meas.kind.columns]
    path = tmp_path / "typo.csv"
    path.write_text(
        _csv_text(header, [[*a, *v] for a, v in zip(meas.actuators, meas.values, strict=True)])
    )
    with pytest.raises(
        pp.MeasurementError,
        match=rf"column '{column}' \(column {position}, 1-based\) names no joint of the model, "
        rf"and its closest actuated joint '{joint}' is not in the file: a misspelt actuator "
        rf"column\? Rename it '{joint}', or hold the joint deliberately \(--hold {joint}=VALUE",
    ):
        read_measurements(path, clm)
    # a hold makes the absence deliberate: the column is then only not used
    got = read_measurements(path, clm, hold={joint: 0.01})
    assert got.held == ((joint, 0.01),)
    assert f"columns not used: {column}" in got.notes


@pytest.mark.parametrize(
    "extra",
    ["label", "limb3_pp", "limb2_r1"],
    ids=["like-no-joint", "like-a-listed-joint", "a-passive-joint"],
)
def test_csv_unknown_column_not_like_an_absent_joint_leaves_it_held(clm, tmp_path, rng, extra):
    # limb2_p is absent and held at home; the extra column is no typo of it (closest to none, to
    # a listed joint, or a joint of the model)
    meas = _random_measurements(clm, rng, 5, "pose")
    header = ["limb1_p", "limb3_p", extra, *meas.kind.columns]
    rows = [[a[0], a[2], 0.0, *v] for a, v in zip(meas.actuators, meas.values, strict=True)]
    path = tmp_path / "extra.csv"
    path.write_text(_csv_text(header, rows))
    got = read_measurements(path, clm)
    assert got.held == (("limb2_p", 0.0),)
    assert f"columns not used: {extra}" in got.notes


MM_HINT = r'the file looks like millimetres: pass units="mm" \(--units mm\)'
DEG_HINT = r'the joints look like degrees: pass angles="deg" \(--angles deg\)'
NAMED_HEAD = "limb1_p,limb2_p,limb3_p,x,y,z\n"
BAD_NAMED_FILES = {
    "mixed-styles": (
        "q1,limb2_p,q3,x,y,z\n0,0,0,0.1,0.2,0.3\n",
        {},
        r"the header mixes numbered actuator columns \(q1, q3\) and URDF names of actuated "
        r"joints \(limb2_p\); name every actuator one way: q1..q3 \(in the order limb1_p, "
        r"limb2_p, limb3_p\) or the joint names",
    ),
    "no-actuator-column": (
        "limb1_r1,x,y,z\n0,0.1,0.2,0.3\n",
        {},
        r"missing column\(s\) q1, q2, q3; the header has \['limb1_r1', 'x', 'y', 'z'\]; "
        r"required: q1, q2, q3 \(actuators limb1_p, limb2_p, limb3_p \[m or rad\]; the "
        r"actuated joints may also be named by their URDF names limb1_p, limb2_p, limb3_p, in "
        r"any order, the unlisted ones then held\) and the columns of one measurement kind",
    ),
    "named-missing-kind": (
        "limb1_p,limb2_p,x,y\n0,0,0.1,0.2\n",
        {},
        r"missing column\(s\) z; the header has \['limb1_p', 'limb2_p', 'x', 'y'\]",
    ),
    "hold-listed-joint": (
        "limb1_p,limb3_p,x,y,z\n0,0,0.1,0.2,0.3\n",
        {"hold": {"limb3_p": 0.01}},
        r"--hold gives limb3_p, which the file lists \(column 2, 1-based\): a joint is either "
        r"read from the file or held; hold only the actuated joints the file does not list "
        r"\(limb2_p\)",
    ),
    "hold-with-all-listed": (
        NAMED_HEAD + "0,0,0,0.1,0.2,0.3\n",
        {"hold": {"limb1_p": 0.01}},
        r"--hold gives limb1_p, which the file lists \(column 1, 1-based\).*does not list "
        r"\(none: it lists them all\)",
    ),
    "hold-with-numbered": (
        HEAD + ROW,
        {"hold": {"limb2_p": 0.0}},
        r"--hold gives limb2_p, but the file numbers its actuators q1..q3, which must all be "
        r"present; hold applies to files that name the actuated joints by their URDF names",
    ),
    "numbered-missing-one": (
        "q1,q3,x,y,z\n0,0,0.1,0.2,0.3\n",
        {"hold": {"limb2_p": 0.0}},
        r"--hold gives limb2_p, but the file numbers its actuators",
    ),
    "named-outside-limits": (
        NAMED_HEAD + "0,250.0,0,0.1,0.2,0.3\n",
        {},
        # 250 mm is outside the limits too: no millimetre hint
        r"data row 1 \(1-based, header not counted; file line 2\), column 'limb2_p' \(actuator "
        r"limb2_p\): 250.0 is outside its limits \[-0.1, 0.1\]$",
    ),
    "actuator-in-mm": (
        NAMED_HEAD + "0,0,0,0.1,0.2,0.3\n20.0,-35.5,12.0,100.0,200.0,300.0\n",
        {},
        r"data row 2 \(1-based, header not counted; file line 3\), column 'limb1_p' \(actuator "
        r"limb1_p\): 20.0 is outside its limits \[-0.1, 0.1\]; read as m, column 'limb1_p' spans "
        r"0 .. 20 m; read as mm, 0 .. 0.02 m, within its limits: " + MM_HINT + "$",
    ),
    "numbered-actuator-in-mm": (
        HEAD + ROW + "0,50,0,0.1,0.2,0.3,0,0,0,1\n",
        {},
        r"data row 2 .*column 'q2' \(actuator limb2_p\): 50.0 is outside its limits "
        r"\[-0.1, 0.1\]; read as m, .* " + MM_HINT,
    ),
    "length-beyond-100-m": (
        "q1,q2,q3,x,y,z\n0,0,0,0.1,0.2,0.3\n0.01,0,0,150.0,-250.0,393.0\n",
        {},
        r"data row 2 \(1-based, header not counted; file line 3\), column 'x': 150.0 m is not a "
        r"plausible measured length \(more than 100.0 m from the device\); read as m, the "
        r"coordinates reach 393 m from the device; read as mm, 0.393 m: " + MM_HINT + "$",
    ),
    "negative-length-beyond-100-m": (
        HEAD + "0,0,0,0.1,-100.5,0.3,0,0,0,1\n",
        {},
        r"data row 1 .*column 'y': -100.5 m is not a plausible measured length",
    ),
    "length-beyond-100-m-even-in-mm": (
        "q1,q2,q3,x,y,z\n0,0,0,0.1,0.2,2.5e6\n",
        {},
        r"column 'z': 2500000.0 m is not a plausible measured length \(more than 100.0 m from the "
        r"device\); check the file's units$",
    ),
    "height-beyond-100-m": (
        "q1,q2,q3,z\n0,0,0,393.0\n",
        {},
        r"column 'z': 393.0 m is not a plausible measured length .*" + MM_HINT,
    ),
    "mm-actuator-outside-limits": (
        NAMED_HEAD + "0,150.0,0,100.0,200.0,300.0\n",
        {"units": "mm"},
        r"column 'limb2_p' \(actuator limb2_p\): 0.15 \(the file's 150.0 mm\) is outside its "
        r"limits \[-0.1, 0.1\]$",
    ),
    "mm-length-beyond-100-m": (
        NAMED_HEAD + "0,0,0,100.0,200.0,300000.0\n",
        {"units": "mm"},
        r"column 'z': 300.0 m is not a plausible measured length \(more than 100.0 m from the "
        r"device\) even read as millimetres \(the file's 300000.0\); check its units$",
    ),
    "mm-duplicate-rows": (
        NAMED_HEAD + "1,2,3,100,200,300\n1.0,2.0,3.0,100.0,200.0,300.0\n",
        {"units": "mm"},
        r"data rows 1 and 2 .*identical in every used column \(limb1_p, limb2_p, limb3_p, x, y, "
        r"z\)",
    ),
    "too-large-by-size": (
        HEAD + ROW,
        {"max_bytes": len(HEAD + ROW) - 1},
        rf"the file has {len(HEAD + ROW)} bytes, more than the limit max_bytes="
        rf"{len(HEAD + ROW) - 1} bytes; pass a larger max_bytes to read it",
    ),
    "long-header-line": (
        "q1,q2,q3,x,y,z" + "," * (MAX_LINE - 13) + "\n0,0,0,0.1,0.2,0.3\n",
        {},
        r"file line 1 is longer than 1048576 characters \(the longest line accepted; a "
        r"measurement row has a few hundred\): not a line-oriented CSV file, or its newlines "
        r"are lost",
    ),
    "long-data-line": (
        "q1,q2,q3,x,y,z\n0,0,0,0.1,0.2,0.3\n\n" + "1" * (MAX_LINE + 1) + "\r\n",
        {},
        r"file line 4 is longer than 1048576 characters",
    ),
}


@pytest.mark.parametrize(
    ("text", "kwargs", "match"), BAD_NAMED_FILES.values(), ids=BAD_NAMED_FILES.keys()
)
def test_bad_measurement_file_names_units_limits(clm, tmp_path, text, kwargs, match):
    path = tmp_path / "bad.csv"
    path.write_text(text, newline="")
    before = (path.read_bytes(), path.stat().st_mtime_ns)
    with pytest.raises(pp.MeasurementError, match=match) as err:
        read_measurements(path, clm, **kwargs)
    assert err.value.source == str(path)
    assert str(path) in str(err.value)
    assert (path.read_bytes(), path.stat().st_mtime_ns) == before


BAD_OPTIONS = {
    "units-cm": (
        {"units": "cm"},
        pp.InvalidValueError,
        r"units = 'cm' is invalid; expected one of 'm', 'mm' \(the unit of the lengths\)",
    ),
    "units-none": ({"units": None}, pp.InvalidValueError, r"units = None is invalid"),
    "max-bytes-0": (
        {"max_bytes": 0},
        pp.InvalidValueError,
        r"max_bytes = 0 is invalid; expected an integer >= 1 \[bytes\]",
    ),
    "max-bytes-float": ({"max_bytes": 1e6}, pp.InvalidValueError, r"max_bytes = 1000000.0"),
    "max-bytes-bool": ({"max_bytes": True}, pp.InvalidValueError, r"max_bytes = True"),
    "hold-not-a-mapping": (
        {"hold": [("limb2_p", 0.0)]},
        pp.InvalidValueError,
        r"hold = \[\('limb2_p', 0.0\)\] is invalid; expected a mapping actuated joint name -> "
        r"value \[m or rad\], or None",
    ),
    "hold-nan": (
        {"hold": {"limb2_p": float("nan")}},
        pp.InvalidValueError,
        r"--hold limb2_p = nan is invalid; expected a finite value within the limits of "
        r"actuated joint limb2_p, \[-0.1, 0.1\] \[m\]",
    ),
    "hold-inf": ({"hold": {"limb2_p": float("inf")}}, pp.InvalidValueError, r"= inf is invalid"),
    "hold-outside-limits": (
        {"hold": {"limb3_p": 0.15}},
        pp.InvalidValueError,
        r"--hold limb3_p = 0.15 is invalid; expected a finite value within the limits of "
        r"actuated joint limb3_p, \[-0.1, 0.1\] \[m\]",
    ),
    "hold-text": ({"hold": {"limb3_p": "0.01"}}, pp.InvalidValueError, r"= '0.01' is invalid"),
    "hold-unknown-name": (
        {"hold": {"limb4_p": 0.0}},
        UnknownNameError,
        r"unknown joint \(--hold\) 'limb4_p'; valid: limb1_p, limb2_p, limb3_p",
    ),
    "hold-passive-joint": (
        {"hold": {"limb1_r1": 0.0}},
        UnknownNameError,
        r"unknown joint \(--hold\) 'limb1_r1'; valid: limb1_p, limb2_p, limb3_p",
    ),
}


@pytest.mark.parametrize(("kwargs", "error", "match"), BAD_OPTIONS.values(), ids=BAD_OPTIONS.keys())
def test_bad_read_options_units_hold_max_bytes(clm, tmp_path, kwargs, error, match):
    path = tmp_path / "m.csv"
    path.write_text("limb1_p,limb3_p,x,y,z\n0,0,0.1,0.2,0.3\n")
    with pytest.raises(error, match=match):
        read_measurements(path, clm, **kwargs)


@pytest.mark.parametrize("measure", [*MEASURES, "height"], ids=[*MEASURES, "height"])
def test_csv_in_millimetres_reads_as_metres(clm, tmp_path, rng, measure):
    meas = _random_measurements(clm, rng, 12, "pose")
    kind = pp.measurement_kind(measure)
    values = meas.values[:, [PoseMeasurement.columns.index(c) for c in kind.columns]]
    lengths = np.array([u == "m" for u in kind.column_units])
    header = ["q1", "q2", "q3", *kind.columns]
    path_m, path_mm = tmp_path / "m.csv", tmp_path / "mm.csv"
    path_m.write_text(_csv_text(header, np.hstack([meas.actuators, values])))
    mm_values = np.where(lengths, values * 1e3, values)
    path_mm.write_text(_csv_text(header, np.hstack([meas.actuators * 1e3, mm_values])))
    in_m, in_mm = read_measurements(path_m, clm), read_measurements(path_mm, clm, units="mm")
    assert in_mm.kind == in_m.kind and in_m.kind.name == measure
    np.testing.assert_allclose(in_mm.actuators, in_m.actuators, rtol=1e-12, atol=0)
    np.testing.assert_allclose(in_mm.values, in_m.values, rtol=1e-12, atol=0)
    # unitless columns (the quaternion) are not scaled: bit for bit
    np.testing.assert_array_equal(in_mm.values[:, ~lengths], in_m.values[:, ~lengths])
    # the file in mm read as metres is refused with the hint, at its first row
    with pytest.raises(pp.MeasurementError, match=r"data row 1 .*" + MM_HINT):
        read_measurements(path_mm, clm)


ARM_LIMITED = ARM_URDF.replace('lower="-0.1" upper="0.1"', 'lower="0.05" upper="0.1"')


def test_csv_in_millimetres_keeps_revolute_actuators_in_rad(tmp_path):
    arm = pp.load_model_from_string(ARM_LIMITED)
    assert [arm.joint_kind(j) for j in arm.actuated_joints] == ["revolute", "prismatic"]
    path = tmp_path / "arm.csv"
    path.write_text("j2,j1,x,y,z\n75.0,0.5,100.0,-20.0,300.0\n")
    got = read_measurements(path, arm, units="mm")
    np.testing.assert_allclose(got.actuators, [[0.5, 0.075]], rtol=1e-15)
    np.testing.assert_allclose(got.values, [[0.1, -0.02, 0.3]], rtol=1e-15)
    # a revolute actuator gets no millimetre hint (units="mm" would not scale it), but 5 read as
    # degrees fits its limits: the degrees hint, with both readings
    path.write_text("j1,j2,x,y,z\n5.0,0.07,0.1,0.2,0.3\n")
    with pytest.raises(
        pp.MeasurementError,
        match=r"column 'j1' \(actuator j1\): 5.0 is outside its limits \[-1.0, 1.0\]; read as "
        r"rad, column 'j1' spans 5 .. 5 rad; read as degrees, 0.0872665 .. 0.0872665 rad, within "
        r"its limits: " + DEG_HINT + "$",
    ) as err:
        read_measurements(path, arm)
    assert "--units" not in str(err.value)


@pytest.mark.parametrize(
    ("urdf", "value", "why"),
    [
        (ARM_URDF, 0.0, "the model's home"),
        (ARM_LIMITED, 0.5 * (0.05 + 0.1), "the middle of its limits"),
    ],
    ids=["home-inside", "home-outside-midpoint"],
)
def test_csv_held_by_default_within_limits(tmp_path, urdf, value, why):
    arm = pp.load_model_from_string(urdf)
    path = tmp_path / "arm.csv"
    path.write_text("j1,x,y,z\n0.5,0.1,0.2,0.3\n")
    got = read_measurements(path, arm)
    assert got.held == (("j2", value),)
    np.testing.assert_array_equal(got.actuators, [[0.5, value]])
    assert got.notes == (
        f"actuated joint(s) not in the file, held: j2 at {value!r} m ({why}); give other values "
        "with hold={'j2': value} (--hold j2=VALUE, once per joint)",
    )
    got = read_measurements(path, arm, hold={"j2": 0.06})
    assert got.held == (("j2", 0.06),)
    np.testing.assert_array_equal(got.actuators, [[0.5, 0.06]])
    assert "j2 at 0.06 m (given)" in got.notes[0]


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"], ids=["lf", "crlf", "cr"])
def test_csv_byte_order_mark_and_line_endings(clm, tmp_path, newline):
    path = tmp_path / "m.csv"
    lines = ["limb2_p,limb1_p,limb3_p,x,y,z", "0.02,0.01,0.03,0.1,0.2,0.3", "", "0,0,0,0.1,0.2,0.3"]
    path.write_bytes(b"\xef\xbb\xbf" + newline.join(lines).encode() + newline.encode())
    got = read_measurements(path, clm)
    np.testing.assert_array_equal(got.actuators, [[0.01, 0.02, 0.03], [0.0, 0.0, 0.0]])
    # the blank line is skipped but counted in file lines
    path.write_bytes(path.read_bytes() + b"0,0,0,0.1,0.2,0.3" + newline.encode())
    with pytest.raises(pp.MeasurementError, match=r"data rows 2 and 3 .*file lines 4 and 5"):
        read_measurements(path, clm)


@pytest.mark.parametrize("newline", ["\n", "\r\n"], ids=["lf", "crlf"])
def test_csv_line_of_the_longest_length_is_read(clm, tmp_path, newline):
    # empty header names are ignored columns: pad the data row to exactly MAX_LINE characters
    head, row = "q1,q2,q3,x,y,z", "0.01,0,0,0.1,0.2,0.3"
    path = tmp_path / "wide.csv"
    pad = "," * (MAX_LINE - len(row))
    path.write_text(newline.join([head + pad, row + pad, ""]), newline="")
    got = read_measurements(path, clm)
    np.testing.assert_array_equal(got.actuators, [[0.01, 0.0, 0.0]])
    path.write_text(newline.join([head + pad + ",", row + pad + ",", ""]), newline="")
    with pytest.raises(pp.MeasurementError, match=r"file line 2 is longer than 1048576 characters"):
        read_measurements(path, clm)


def test_csv_max_bytes_at_the_size_is_read(clm, tmp_path):
    path = tmp_path / "m.csv"
    path.write_text(HEAD + ROW)
    size = path.stat().st_size
    assert read_measurements(path, clm, max_bytes=size).n == 1
    with pytest.raises(pp.MeasurementError, match=rf"has {size} bytes, more than the limit"):
        read_measurements(path, clm, max_bytes=size - 1)


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="needs Linux's /proc")
def test_csv_size_counted_while_reading(clm):
    # /proc files report st_size 0 and hold more: the size check alone would let them through
    status = Path("/proc/self/status")
    assert status.stat().st_size == 0
    with pytest.raises(
        pp.MeasurementError,
        match=r"/proc/self/status: the file is larger than the limit max_bytes=100 bytes: \d+ "
        r"bytes read by file line 1, although it reported 0 bytes \(it grows, or does not report "
        r"its size\); pass a larger max_bytes to read it",
    ):
        read_measurements(status, clm, max_bytes=100)


@pytest.mark.parametrize("where", ["header", "data"], ids=["header-line", "data-line"])
def test_csv_endless_line_refused_fast_in_bounded_memory(clm, tmp_path, where):
    # 3 MB without a newline (2 GB behaves the same: at most MAX_LINE + 2 characters are read)
    path = tmp_path / "oneline.csv"
    body = "0," * 1_500_000
    path.write_text(body if where == "header" else HEAD + body)
    line = 1 if where == "header" else 2
    tracemalloc.start()
    start = time.perf_counter()
    try:
        with pytest.raises(
            pp.MeasurementError, match=rf"file line {line} is longer than 1048576 characters"
        ):
            read_measurements(path, clm)
        seconds = time.perf_counter() - start
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert seconds < 2.0
    # one line of MAX_LINE characters (1 MiB as ASCII) plus the decoder's chunks: far below 3 MB
    assert peak < 2.5 * MAX_LINE, peak


# ---------------------------------------------------------------------------------------------
# Measurement CSV as recorders write them: orientation conventions, degrees, notes, end stops,
# marker sets (excerpts of FIGAROH's real files, Apache-2.0: tests/data holds them whole)
# ---------------------------------------------------------------------------------------------

# Conversions of an orientation to a quaternion and back: a few rounding errors of rpy/exp3.
ROTATION_TOL = 1e-12
# Degrees -> radians: one multiplication, a few ulps of the angle.
DEGREES_RTOL = 1e-14
# The first five rows of FIGAROH's examples/ur10 data: a wrist camera on a chessboard, the pose
# as x1, y1, z1 and roll-pitch-yaw phix1, phiy1, phiz1 (pinocchio.rpy), joints by URDF name.
UR10_CSV = (
    "x1,y1,z1,phix1,phiy1,phiz1,shoulder_pan_joint,shoulder_lift_joint,elbow_joint,wrist_1_joint,wrist_2_joint,wrist_3_joint\n"
    "0.9088284523365023,0.34156959335807885,1.2526995668918641,-1.1869330161318221,-0.5109858420062574,-2.3796294050596307,1.589200496673584,0.5775748926350097,-1.6754097938537598,0.3514515596577148,1.7841835021972656,2.2316081523895264\n"
    "0.8336461596485296,0.055304275170191736,1.2315894824158893,-1.0918541089119014,-0.6319663733515775,-1.8322620419643252,-1.5186460653888147,-2.500038286248678,-1.357466220855713,1.486621542567871,1.865706443786621,-0.615701977406637\n"
    "1.0544778848611158,-0.38596065533572615,1.3904879698575892,-1.509607449442753,0.19176980009114475,-0.47379457275101355,-1.842262093220846,-2.500002523461813,-0.901115894317627,-1.7826057873167933,-2.4999998251544397,-1.8787840048419397\n"
    "1.0088223442826263,0.11403354317143219,0.9909117297753285,0.2638163592961053,0.574907855610336,0.16385475115816384,-1.1719420591937464,-2.500014921227926,-1.3738675117492676,-1.23031838357959,-0.6652663389789026,-1.8458026091205042\n"
    "0.9960108122920874,0.246480859892738,1.0426227776916939,0.5756645669168771,-0.6034733513554363,1.7638750803830319,1.5472111701965332,-0.6509369176677247,1.4555519262896937,1.9685517984577636,-1.6296079794513147,-2.4915908018695276\n"
)
# The first five rows of FIGAROH's examples/tiago data: 4 mocap markers (the 4th repeats the 3rd,
# distances constant to 3e-8 m: a rigid body), row 3's torso 0.18 mm past its 0.35 m limit.
TIAGO_CSV = (
    "x1,y1,z1,x2,y2,z2,x3,y3,z3,x4,y4,z4,torso_lift_joint,arm_1_joint,arm_2_joint,arm_3_joint,arm_4_joint,arm_5_joint,arm_6_joint,arm_7_joint\n"
    "0.3802504553584805,0.4808042433875588,0.33573083726689873,0.22705099030701575,0.44798492722273475,0.31354159590444125,0.227100716517536,0.5437951195369471,0.33144339599041744,0.227100716517536,0.5437951195369471,0.33144339599041744,0.2373524122292595,1.2206949209222415,-0.44314653852643854,-0.6674132138857782,2.037083566245839,-0.4723698387479684,0.6191721908727333,-0.5069349330703629\n"
    "0.43535531831857593,0.5290988233840825,0.5001725952504219,0.32975125760139185,0.5337282117641229,0.3824190693451217,0.30151054297769114,0.606529776136532,0.4407496901335307,0.30151054297769114,0.606529776136532,0.4407496901335307,0.19379935882398935,1.348461875469788,-0.11634293669177315,-1.0788323183359156,2.039630008130206,-0.646834310341679,0.7791139356087583,-0.6637995580635146\n"
    "0.5000782165303774,-0.010653663487675352,0.10827256009661923,0.4875683766946705,0.1415847361140765,0.14958249580117977,0.5303930320986385,0.14552425526106258,0.06211474976943532,0.5303930320986385,0.14552425526106258,0.06211474976943532,0.35018375166158416,0.5782399055055301,-0.6454966282655048,-0.5596956541747841,1.1147040236849775,0.12676455011961504,0.06679267335049946,0.12794243868587812\n"
    "0.6393368360487843,-0.13747055690590526,0.253262772367095,0.615293765089074,-0.14977469013570627,0.09734585283905434,0.7033011495956267,-0.10830516550206072,0.1032660076157988,0.7033011495956267,-0.10830516550206072,0.1032660076157988,0.1448119477676128,0.3822405804660296,-0.15272944361778823,-0.742594609520011,1.2134476767552809,-0.47898975510874925,0.6550749648459614,-1.136913566719626\n"
    "0.6799470636585863,-0.11969095086597405,0.5657329437588743,0.6851343040551077,-0.21884932843593236,0.4425247772086026,0.7469763516296497,-0.14799909984033027,0.41691495542749646,0.7469763516296497,-0.14799909984033027,0.41691495542749646,0.05379623113613261,0.4120002024881497,0.649123629753486,-1.0042185031216924,1.120763328168863,-1.2677550722255702,0.9740590587848572,-0.3284300297667963\n"
)


@pytest.fixture(scope="module")
def ur10() -> pp.ClosedLoopModel:
    path = pp.locate_example_robot("ur_description/urdf/ur10_robot.urdf")
    return pp.load_model(path, measured_frame="tool0")


@pytest.fixture(scope="module")
def tiago() -> pp.ClosedLoopModel:
    path = pp.locate_example_robot("tiago_description/robots/tiago.urdf")
    return pp.load_model(path, measured_frame="arm_tool_link")


def _rotations(values: np.ndarray) -> np.ndarray:
    """(m, 3, 3) the rotations of pose readings (x, y, z, qx, qy, qz, qw)."""
    return np.array([pin.XYZQUATToSE3(v).rotation for v in values])


def _orientation_columns(rotations: np.ndarray, convention: str) -> np.ndarray:
    """(m, 3 or 4) the orientation of rotations written in a convention [rad]."""
    if convention == "rpy":
        return np.array([pin.rpy.matrixToRpy(R) for R in rotations])
    if convention == "rotvec":
        return np.array([pin.log3(R) for R in rotations])
    quats = np.array([pin.Quaternion(R).coeffs() for R in rotations])  # x, y, z, w
    return quats if convention == "xyzw" else np.roll(quats, 1, axis=1)  # w, x, y, z


# header of the orientation, the convention its values are written in, the option passed
ORIENTATION_FILES = {
    "figaroh-phi": (["phix", "phiy", "phiz"], "rpy", None),
    "roll-pitch-yaw": (["roll", "pitch", "yaw"], "rpy", None),
    "rx-as-rpy": (["rx", "ry", "rz"], "rpy", "rpy"),
    "rotation-vector": (["rvx", "rvy", "rvz"], "rotvec", None),
    "rx-as-rotation-vector": (["rx", "ry", "rz"], "rotvec", "rotvec"),
    # named scalar first: read by name, no option needed
    "quaternion-named-scalar-first": (["qw", "qx", "qy", "qz"], "wxyz", None),
    # a header that says x, y, z, w over scalar-first values: the option reads them by position
    "quaternion-mislabelled-scalar-first": (["qx", "qy", "qz", "qw"], "wxyz", "wxyz"),
    "quaternion-explicit-xyzw": (["qx", "qy", "qz", "qw"], "xyzw", "xyzw"),
}


@pytest.mark.parametrize("suffix", ["", "1"], ids=["plain", "numbered"])
@pytest.mark.parametrize(
    ("columns", "convention", "orientation"), ORIENTATION_FILES.values(), ids=ORIENTATION_FILES
)
def test_csv_orientation_conventions_read_as_the_pose(
    clm, tmp_path, rng, columns, convention, orientation, suffix
):
    meas = _random_measurements(clm, rng, 6, "pose")
    rotations = _rotations(meas.values)
    header = ["q1", "q2", "q3", *(c + suffix for c in ["x", "y", "z", *columns])]
    rows = np.hstack(
        [meas.actuators, meas.values[:, :3], _orientation_columns(rotations, convention)]
    )
    path = tmp_path / "m.csv"
    path.write_text(_csv_text(header, rows))
    got = read_measurements(path, clm, orientation=orientation)
    assert isinstance(got.kind, PoseMeasurement)
    np.testing.assert_array_equal(got.values[:, :3], meas.values[:, :3])
    np.testing.assert_allclose(_rotations(got.values), rotations, rtol=0, atol=ROTATION_TOL)
    # a note names the convention whenever the values are not a scalar-last quaternion by name
    noted = [n for n in got.notes if n.startswith("orientation read from")]
    assert bool(noted) == (orientation == "wxyz" or convention in ("rpy", "rotvec"))


def test_csv_roll_pitch_yaw_convention_is_pinocchio_rpy(clm, tmp_path):
    """R = Rz(yaw) Ry(pitch) Rx(roll): one angle at a time is the rotation about its own axis,
    and the three compose in that order (not x-y-z moving axes)."""
    roll, pitch, yaw = 0.3, -0.2, 0.5
    path = tmp_path / "m.csv"
    path.write_text(f"q1,q2,q3,x,y,z,phix,phiy,phiz\n0,0,0,0.1,0.2,0.3,{roll},{pitch},{yaw}\n")
    R = _rotations(read_measurements(path, clm).values)[0]
    axis = {k: np.eye(3)[k] for k in range(3)}
    expected = pin.exp3(yaw * axis[2]) @ pin.exp3(pitch * axis[1]) @ pin.exp3(roll * axis[0])
    np.testing.assert_allclose(R, expected, rtol=0, atol=ROTATION_TOL)


def test_csv_orientation_in_degrees(clm, tmp_path, rng):
    meas = _random_measurements(clm, rng, 5, "pose")
    rotations = _rotations(meas.values)
    rpy = _orientation_columns(rotations, "rpy")
    header = ["q1", "q2", "q3", "x", "y", "z", "roll", "pitch", "yaw"]
    path = tmp_path / "m.csv"
    path.write_text(
        _csv_text(header, np.hstack([meas.actuators, meas.values[:, :3], np.degrees(rpy)]))
    )
    # prismatic actuators stay in metres: angles="deg" scales angles only
    got = read_measurements(path, clm, angles="deg")
    np.testing.assert_array_equal(got.actuators, meas.actuators)
    np.testing.assert_allclose(_rotations(got.values), rotations, rtol=0, atol=ROTATION_TOL)
    assert got.notes[0].startswith("orientation read from roll, pitch, yaw as roll, pitch, yaw as ")
    assert got.notes[0].endswith("R = Rz(yaw) Ry(pitch) Rx(roll) [deg]")


def test_figaroh_ur10_file_reads_as_poses(ur10, tmp_path):
    path = tmp_path / "ur10.csv"
    path.write_text(UR10_CSV)
    got = read_measurements(path, ur10)
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    assert isinstance(got.kind, PoseMeasurement) and got.n == 5 and got.held == ()
    np.testing.assert_array_equal(got.actuators, raw[:, 6:])
    np.testing.assert_array_equal(got.values[:, :3], raw[:, :3])
    expected = np.array([pin.rpy.rpyToMatrix(*r) for r in raw[:, 3:6]])
    np.testing.assert_allclose(_rotations(got.values), expected, rtol=0, atol=ROTATION_TOL)
    assert got.notes == (
        "orientation read from phix1, phiy1, phiz1 as roll, pitch, yaw as pinocchio.rpy: "
        "R = Rz(yaw) Ry(pitch) Rx(roll) [rad]",
    )
    # the same file with its joints and angles in degrees: refused with the hint, read with it
    degrees = tmp_path / "ur10_deg.csv"
    degrees.write_text(
        _csv_text(
            UR10_CSV.splitlines()[0].split(","), np.hstack([raw[:, :3], np.degrees(raw[:, 3:])])
        )
    )
    with pytest.raises(pp.MeasurementError, match=r"read as degrees, .* " + DEG_HINT + "$"):
        read_measurements(degrees, ur10)
    in_deg = read_measurements(degrees, ur10, angles="deg")
    np.testing.assert_allclose(in_deg.actuators, got.actuators, rtol=DEGREES_RTOL, atol=0)
    np.testing.assert_allclose(in_deg.values, got.values, rtol=0, atol=ROTATION_TOL)


def test_revolute_actuators_in_degrees(tmp_path):
    arm = pp.load_model_from_string(ARM_URDF)
    path = tmp_path / "arm.csv"
    path.write_text("j1,j2,x,y,z\n45.0,0.05,0.1,0.2,0.3\n-30.0,-0.05,0.1,0.2,0.4\n")
    got = read_measurements(path, arm, angles="deg")
    np.testing.assert_allclose(got.actuators[:, 0], np.radians([45.0, -30.0]), rtol=DEGREES_RTOL)
    np.testing.assert_array_equal(got.actuators[:, 1], [0.05, -0.05])  # prismatic: metres
    path.write_text("j1,j2,x,y,z\n80.0,0.05,0.1,0.2,0.3\n")
    with pytest.raises(
        pp.MeasurementError,
        match=r"column 'j1' \(actuator j1\): 1.39626\d+ \(the file's 80.0 deg\) is outside "
        r"its limits \[-1.0, 1.0\]$",
    ):
        read_measurements(path, arm, angles="deg")


BAD_ORIENTATION_FILES = {
    "rx-ambiguous": (
        "q1,q2,q3,x,y,z,rx,ry,rz\n0,0,0,0.1,0.2,0.3,0,0,0\n",
        {},
        r"columns rx, ry, rz may hold roll-pitch-yaw angles or a rotation vector \(a UR "
        r"controller's pose\); say which: orientation='rpy' or 'rotvec' \(--orientation rpy, "
        r"--orientation rotvec\)$",
    ),
    "some-rpy-columns": (
        "q1,q2,q3,x,y,z,phix,phiy\n0,0,0,0.1,0.2,0.3,0,0\n",
        {},
        r"only some orientation columns: has phix, phiy, missing phiz; give all of phix, phiy, "
        r"phiz or none$",
    ),
    "rpy-without-position": (
        "q1,q2,q3,x,y,z,phix1,phiy1,phiz1\n0,0,0,0.1,0.2,0.3,0,0,0\n",
        {},
        r"orientation columns phix1, phiy1, phiz1 without their position: missing column\(s\) "
        r"x1, y1, z1; a pose is x1, y1, z1, phix1, phiy1, phiz1$",
    ),
    "two-conventions": (
        "q1,q2,q3,x,y,z,qx,qy,qz,qw,roll,pitch,yaw\n0,0,0,0.1,0.2,0.3,0,0,0,1,0,0,0\n",
        {},
        r"the header has 2 sets of orientation columns \(qx, qy, qz, qw; roll, pitch, yaw\); "
        r"one pose per row is read: choose the convention with orientation= \(--orientation, "
        r"one of xyzw, wxyz, rpy, rotvec\), or remove the other columns$",
    ),
    "rotation-vector-overflow": (
        "q1,q2,q3,x,y,z,rvx,rvy,rvz\n0,0,0,0.1,0.2,0.3,1e200,0,0\n",
        {},
        r"data row 1 \(1-based, header not counted; file line 2\): orientation \(rvx, rvy, rvz\) "
        r"= \(1e\+200, 0.0, 0.0\) \[rad\] converts to no rotation \(not finite\)$",
    ),
    "option-without-its-columns": (
        "q1,q2,q3,x,y,z,qx,qy,qz,qw\n0,0,0,0.1,0.2,0.3,0,0,0,1\n",
        {"orientation": "rotvec"},
        r"orientation='rotvec' reads a rotation vector \(axis times angle: R = exp3\(v\)\), from "
        r"columns rvx, rvy, rvz; rx, ry, rz \(with the same number suffix as x, y, z, if any\); "
        r"its orientation columns are qx, qy, qz, qw: pass --orientation wxyz or --orientation "
        r"xyzw, or leave --orientation out; the header has \['q1', ",
    ),
    "option-for-a-position-file": (
        "q1,q2,q3,x,y,z\n0,0,0,0.1,0.2,0.3\n",
        {"orientation": "rpy"},
        r"orientation='rpy' reads .* if any\); it has no orientation columns \(a position "
        r"reading: leave --orientation out\); the header has ",
    ),
    "rpy-option-for-rotvec-columns": (
        "q1,q2,q3,x1,y1,z1,rvx1,rvy1,rvz1\n0,0,0,0.1,0.2,0.3,0,0,0\n",
        {"orientation": "rpy"},
        r"its orientation columns are rvx1, rvy1, rvz1: pass --orientation rotvec, or leave "
        r"--orientation out;",
    ),
}


@pytest.mark.parametrize(
    ("text", "kwargs", "match"), BAD_ORIENTATION_FILES.values(), ids=BAD_ORIENTATION_FILES
)
def test_bad_orientation_columns(clm, tmp_path, text, kwargs, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(pp.MeasurementError, match=match):
        read_measurements(path, clm, **kwargs)


def test_two_conventions_chosen_by_the_option(clm, tmp_path):
    path = tmp_path / "m.csv"
    path.write_text(BAD_ORIENTATION_FILES["two-conventions"][0])
    got = read_measurements(path, clm, orientation="rpy")
    assert got.notes[-1] == "columns not used: qx, qy, qz, qw"
    np.testing.assert_array_equal(got.values, [[0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"orientation": "zyx"},
            r"orientation = 'zyx' is invalid; expected None \(from the header\) "
            r"or one of 'xyzw': ",
        ),
        ({"orientation": 1}, r"orientation = 1 is invalid"),
        (
            {"angles": "grad"},
            r"angles = 'grad' is invalid; expected one of 'rad', 'deg' \(the unit "
            r"of the revolute joints and of the roll-pitch-yaw and rotation-vector columns\)",
        ),
    ],
    ids=["orientation-unknown", "orientation-not-text", "angles-unknown"],
)
def test_bad_orientation_and_angle_options(clm, tmp_path, kwargs, match):
    path = tmp_path / "m.csv"
    path.write_text(HEAD + ROW)
    with pytest.raises(pp.InvalidValueError, match=match):
        read_measurements(path, clm, **kwargs)


def test_unused_columns_are_noted(clm, tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("stamp,q1,q2,q3,limb1_r1,x,y,z,,label\n0.1,0,0,0,0.5,0.1,0.2,0.3,,a\n")
    got = read_measurements(path, clm)
    assert got.notes == ("columns not used: stamp, limb1_r1, label, 1 unnamed column(s)",)
    # the standard columns alone: nothing to note
    path.write_text(HEAD + ROW)
    assert read_measurements(path, clm).notes == ()


def test_joints_the_loader_held_need_no_column(tmp_path):
    # a joint the loader held (as --lock or a joint off the measured frame's path): not actuated
    arm = dataclasses.replace(
        pp.load_model_from_string(ARM_URDF), held_joints=(("wheel", 0.25, "locked"),)
    )
    path = tmp_path / "arm.csv"
    path.write_text("j1,j2,wheel,x,y,z\n0.5,0.05,0.25,0.1,0.2,0.3\n")
    got = read_measurements(path, arm, hold={"wheel": 0.25})  # accepted: already applied
    assert got.held == ()
    assert got.notes == ("columns not used: wheel (a joint the model holds)",)
    # another value than the loader's: noted, not applied (the model is built with its value)
    got = read_measurements(path, arm, hold={"wheel": 0.3})
    assert got.notes[0] == (
        "--hold wheel=0.3 is not applied: the model holds wheel at 0.25 (locked); load the "
        "model with that value to change it"
    )
    with pytest.raises(pp.InvalidValueError, match=r"--hold wheel = nan is invalid"):
        read_measurements(path, arm, hold={"wheel": float("nan")})
    with pytest.raises(UnknownNameError, match=r"valid: j1, j2, wheel"):
        read_measurements(path, arm, hold={"nope": 0.0})


@pytest.mark.parametrize(
    ("reason", "cells", "warned"),
    [
        ("locked", ("0.25", "0.9"), True),
        ("locked", ("0.25", "0.25"), False),
        ("does not move the measured frame", ("0.25", "0.9"), False),
    ],
    ids=["locked-and-moving", "locked-and-still", "pruned-and-moving"],
)
def test_a_locked_joint_whose_column_moves_is_warned_about(tmp_path, reason, cells, warned):
    """A locked joint's readings that move: the model is not the robot the file measured (a
    joint that cannot move the measured frame may move as it likes)."""
    arm = dataclasses.replace(
        pp.load_model_from_string(ARM_URDF), held_joints=(("wheel", 0.25, reason),)
    )
    path = tmp_path / "arm.csv"
    path.write_text(
        f"j1,j2,wheel,x,y,z\n0.5,0.05,{cells[0]},0.1,0.2,0.3\n0.4,0.05,{cells[1]},0.1,0.2,0.3\n"
    )
    text = (
        "column 'wheel' varies over the rows (0.25 .. 0.9 in the file's unit) but the model "
        "holds joint wheel fixed at 0.25 (locked): its readings are ignored; unlock it (leave it "
        "out of --lock) to use them"
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", pp.PrruWarning)
        got = read_measurements(path, arm)
    assert (text in got.notes) is warned
    assert [str(w.message) for w in caught if "varies" in str(w.message)] == (
        [f"{path}: {text}"] if warned else []
    )


# The 3-PRRU's actuators are prismatic in [-0.1, 0.1] m: the end-stop slack is 1 mm.
END_STOPS = {
    "just-past-upper": ("0.1004", 0.1, "upper limit 0.1, excess 0.0004 m"),
    "just-past-lower": ("-0.1009", -0.1, "lower limit -0.1, excess 0.0009 m"),
}


@pytest.mark.parametrize(("text", "clipped", "worst"), END_STOPS.values(), ids=END_STOPS)
def test_readings_at_an_end_stop_are_set_to_the_limit(clm, tmp_path, text, clipped, worst):
    path = tmp_path / "m.csv"
    path.write_text(f"q1,q2,q3,x,y,z\n0,{text},0.1,0.1,0.2,0.3\n0,0,0,0.1,0.2,0.4\n")
    with pytest.warns(pp.PrruWarning, match=r"1 actuator reading\(s\) beyond") as caught:
        got = read_measurements(path, clm)
    assert len(caught) == 1
    np.testing.assert_array_equal(got.actuators, [[0.0, clipped, 0.1], [0.0, 0.0, 0.0]])
    warning = got.notes[0]
    assert str(caught[0].message) == f"{path}: {warning}"
    assert warning == (
        "1 actuator reading(s) beyond their joint's limit by no more than the end-stop slack (5% "
        "of the range, at most 0.001 m or 0.01 rad) set to the limit; the worst: data row 1 "
        "(1-based, header not counted; file line 2), column 'q2' (actuator limb2_p) "
        f"{float(text)!r} m, {worst}"
    )


def test_readings_beyond_the_slack_are_refused_without_a_unit_hint(clm, tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("q1,q2,q3,x,y,z\n0,0.1011,0,0.1,0.2,0.3\n")
    # 1.1 mm past: beyond the slack, far from an order of magnitude: no millimetre hint
    with pytest.raises(
        pp.MeasurementError,
        match=r"column 'q2' \(actuator limb2_p\): 0.1011 is outside its limits \[-0.1, 0.1\]$",
    ):
        read_measurements(path, clm)


def test_figaroh_tiago_file_marker_set(tiago, tmp_path):
    path = tmp_path / "tiago.csv"
    path.write_text(TIAGO_CSV)
    with pytest.warns(pp.PrruWarning) as caught:
        got = read_measurements(path, tiago)
    raw = np.loadtxt(path, delimiter=",", skiprows=1)
    # the 4th marker repeats the 3rd: dropped; the points are unknown (to be identified)
    assert got.kind.name == "reflectors" and got.kind.count == 3
    assert got.kind.reflectors.shape == (0, 3)
    np.testing.assert_array_equal(got.values, raw[:, :9])
    # row 3's torso is 0.18 mm past its 0.35 m limit: set to the limit with a warning
    torso = tiago.actuated_joints.index("torso_lift_joint")
    assert raw[2, 12] > 0.35 and got.actuators[2, torso] == 0.35
    warnings = [str(w.message) for w in caught]
    assert len(warnings) == 2
    assert warnings[0].endswith(
        "column 'torso_lift_joint' (actuator torso_lift_joint) 0.35018375166158416 m, upper "
        "limit 0.35, excess 0.000184 m"
    )
    assert warnings[1] == (
        f"{path}: marker 4 (x4, y4, z4) repeats marker 3 on every row (to 1e-09 m): dropped, 3 "
        "marker(s) kept"
    )
    assert [f"{path}: {n}" for n in got.notes[:2]] == warnings
    assert got.notes[2].startswith("the 3 markers keep their distances to 3.")
    assert got.notes[2].endswith(
        "e-08 m (the largest std over the 5 rows, below 1e-06 m): a rigid body exported by the "
        "motion-capture software, not raw markers; their errors are correlated (one error of the "
        "body's pose per row), not independent"
    )
    assert len(got.notes) == 3


def _marker_file(path: Path, points: np.ndarray) -> None:
    """(m, k, 3) marker readings with 3 actuator columns of the 3-PRRU."""
    m, k, _ = points.shape
    header = ["q1", "q2", "q3", *(f"{c}{i}" for i in range(1, k + 1) for c in "xyz")]
    acts = np.column_stack([np.linspace(-0.05, 0.05, m), np.zeros(m), np.zeros(m)])
    path.write_text(_csv_text(header, np.hstack([acts, points.reshape(m, -1)])))


def test_repeated_middle_marker_renumbers_the_rest(clm, tmp_path, rng):
    points = rng.normal(0.0, 0.3, (6, 4, 3))
    points[:, 1] = points[:, 0] + 1e-10  # marker 2 repeats marker 1 (to rounding)
    path = tmp_path / "m.csv"
    _marker_file(path, points)
    with pytest.warns(
        pp.PrruWarning,
        match=r"marker 2 \(x2, y2, z2\) repeats marker 1 on every row \(to 1e-09 m\): dropped, "
        r"3 marker\(s\) kept, read in order \(marker 3 as 2, 4 as 3\)$",
    ):
        got = read_measurements(path, clm)
    assert got.kind.count == 3
    np.testing.assert_array_equal(got.values, points[:, [0, 2, 3]].reshape(6, -1))
    # random markers move apart row to row: not a rigid body
    assert not any("rigid body" in n for n in got.notes)


@pytest.mark.parametrize(
    ("noise", "rigid"), [(0.0, True), (1e-7, True), (1e-5, False)], ids=["exact", "1e-7", "1e-5"]
)
def test_rigid_body_export_is_noted(clm, tmp_path, rng, noise, rigid):
    cluster = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.0, 0.07, 0.01]])
    rows = []
    for _ in range(8):
        frame = pin.SE3(pin.exp3(rng.normal(0, 1, 3)), rng.normal(0, 0.3, 3))
        rows.append([frame.act(p) for p in cluster])
    points = np.array(rows) + rng.normal(0.0, noise, (8, 3, 3))
    path = tmp_path / "m.csv"
    _marker_file(path, points)
    got = read_measurements(path, clm)
    assert got.kind.count == 3 and got.kind.reflectors.shape == (0, 3)
    assert (
        any("a rigid body exported by the motion-capture software" in n for n in got.notes) is rigid
    )


# Two validations of the same readings written in two conventions: the registration's least
# squares see inputs equal to ROTATION_TOL, far below this [m].
CLI_VALIDATE_TOL = 1e-9


def test_cli_reads_roll_pitch_yaw_in_degrees_and_prints_the_notes(clm, tmp_path, capsys):
    sim = pp.calibration.simulate(clm, 12, seed=5).measurements
    rpy = np.degrees(_orientation_columns(_rotations(sim.values), "rpy"))
    acts = sim.actuators.copy()
    acts[0, 0] = 0.1004  # 0.4 mm past an end stop: set to the limit, with a warning
    header = ["q1", "q2", "q3", "x", "y", "z", "rx", "ry", "rz", "stamp"]
    stamp = np.arange(sim.n, dtype=float)[:, None]
    path = tmp_path / "rpy.csv"
    path.write_text(_csv_text(header, np.hstack([acts, sim.values[:, :3], rpy, stamp])))
    argv = ["validate", str(path), "--json", "--orientation", "rpy", "--angles", "deg"]
    assert cli.main(argv) == 0
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert len(lines) == 3, err
    assert lines[0] == (
        f"prru-pin: note: {path}: orientation read from rx, ry, rz as roll, pitch, yaw as "
        "pinocchio.rpy: R = Rz(yaw) Ry(pitch) Rx(roll) [deg]"
    )
    assert lines[1] == f"prru-pin: note: {path}: columns not used: stamp"
    assert lines[2].startswith(f"prru-pin: warning: {path}: 1 actuator reading(s) beyond")
    # the same readings as the quaternion file, but for row 1's actuator set to its limit
    clipped = sim.actuators.copy()
    clipped[0, 0] = 0.1
    write_measurements(tmp_path / "clipped.csv", dataclasses.replace(sim, actuators=clipped))
    assert cli.main(["validate", str(tmp_path / "clipped.csv"), "--json"]) == 0
    reference, err = capsys.readouterr()
    assert err == ""
    got, want = json.loads(out), json.loads(reference)
    for key in ("mean_position", "max_position", "mean_orientation"):
        assert abs(got[key] - want[key]) <= CLI_VALIDATE_TOL, key
    # rx, ry, rz without --orientation: one line naming the option
    assert cli.main(["validate", str(path)]) == 2
    _, err = capsys.readouterr()
    assert len(err.splitlines()) == 1 and "(--orientation rpy, --orientation rotvec)" in err
