"""Measurement CSV files and URDF export (nominal and calibrated)."""

from __future__ import annotations

import dataclasses
import os
import time
import tracemalloc
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

import prru_pin as pp
from prru_pin.exceptions import OutputExistsError, UnknownNameError
from prru_pin.io import (
    DEFAULT_MAX_BYTES,
    read_measurements,
    urdf_string,
    write_measurements,
    write_urdf,
)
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
        r"\(pose: x, y, z, qx, qy, qz, qw; position: x, y, z; height: z; "
        r"reflectors: x1, y1, z1, x2, \.\.\., zk \(k reflectors\)\)",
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
# The longest line read_measurements accepts [characters, terminator not counted] (io._MAX_LINE).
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


MM_HINT = r'the file looks like millimetres: pass units="mm" \(--units mm\)'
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
        r"hold gives limb3_p, which the file lists \(column 2, 1-based\): a joint is either "
        r"read from the file or held; hold only the actuated joints the file does not list "
        r"\(limb2_p\)",
    ),
    "hold-with-all-listed": (
        NAMED_HEAD + "0,0,0,0.1,0.2,0.3\n",
        {"hold": {"limb1_p": 0.01}},
        r"hold gives limb1_p, which the file lists \(column 1, 1-based\).*does not list "
        r"\(none: it lists them all\)",
    ),
    "hold-with-numbered": (
        HEAD + ROW,
        {"hold": {"limb2_p": 0.0}},
        r"hold gives limb2_p, but the file numbers its actuators q1..q3, which must all be "
        r"present; hold applies to files that name the actuated joints by their URDF names",
    ),
    "numbered-missing-one": (
        "q1,q3,x,y,z\n0,0,0.1,0.2,0.3\n",
        {"hold": {"limb2_p": 0.0}},
        r"hold gives limb2_p, but the file numbers its actuators",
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
        r"limb1_p\): 20.0 is outside its limits \[-0.1, 0.1\]; " + MM_HINT + "$",
    ),
    "numbered-actuator-in-mm": (
        HEAD + ROW + "0,50,0,0.1,0.2,0.3,0,0,0,1\n",
        {},
        r"data row 2 .*column 'q2' \(actuator limb2_p\): 50.0 is outside its limits "
        r"\[-0.1, 0.1\]; " + MM_HINT,
    ),
    "length-beyond-100-m": (
        "q1,q2,q3,x,y,z\n0,0,0,0.1,0.2,0.3\n0.01,0,0,150.0,-250.0,393.0\n",
        {},
        r"data row 2 \(1-based, header not counted; file line 3\), column 'x': 150.0 m is not a "
        r"plausible measured length \(more than 100.0 m from the device\); " + MM_HINT + "$",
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
        r"hold\['limb2_p'\] = nan is invalid; expected a finite value within the limits of "
        r"actuated joint limb2_p, \[-0.1, 0.1\] \[m\]",
    ),
    "hold-inf": ({"hold": {"limb2_p": float("inf")}}, pp.InvalidValueError, r"= inf is invalid"),
    "hold-outside-limits": (
        {"hold": {"limb3_p": 0.15}},
        pp.InvalidValueError,
        r"hold\['limb3_p'\] = 0.15 is invalid; expected a finite value within the limits of "
        r"actuated joint limb3_p, \[-0.1, 0.1\] \[m\]",
    ),
    "hold-text": ({"hold": {"limb3_p": "0.01"}}, pp.InvalidValueError, r"= '0.01' is invalid"),
    "hold-unknown-name": (
        {"hold": {"limb4_p": 0.0}},
        UnknownNameError,
        r"unknown actuated joint 'limb4_p'; valid: limb1_p, limb2_p, limb3_p",
    ),
    "hold-passive-joint": (
        {"hold": {"limb1_r1": 0.0}},
        UnknownNameError,
        r"unknown actuated joint 'limb1_r1'; valid: limb1_p, limb2_p, limb3_p",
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
    # a revolute actuator gets no millimetre hint: units="mm" would not scale it
    path.write_text("j1,j2,x,y,z\n5.0,0.07,0.1,0.2,0.3\n")
    with pytest.raises(
        pp.MeasurementError,
        match=r"column 'j1' \(actuator j1\): 5.0 is outside its limits "
        r"\[-1.0, 1.0\]$",
    ):
        read_measurements(path, arm)


def test_csv_held_by_default_outside_limits(tmp_path):
    arm = pp.load_model_from_string(ARM_LIMITED)
    path = tmp_path / "arm.csv"
    path.write_text("j1,x,y,z\n0.5,0.1,0.2,0.3\n")
    with pytest.raises(
        pp.MeasurementError,
        match=r"actuated joint j2 is not in the file, so it is held, at 0.0 by default, which is "
        r"outside its limits \[0.05, 0.1\]; give its value with hold=\{'j2': value\}",
    ):
        read_measurements(path, arm)
    got = read_measurements(path, arm, hold={"j2": 0.06})
    assert got.held == (("j2", 0.06),)
    np.testing.assert_array_equal(got.actuators, [[0.5, 0.06]])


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
