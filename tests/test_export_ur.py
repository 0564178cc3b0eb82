"""Tests of :mod:`prru_pin.formats.export`'s UR kinematics YAML: a UR5 / UR10 of example-robot-data
calibrated from simulated data, exported, and checked by a forward kinematics written here from
the YAML's definition alone (ur_description: every joint turns about its local z)."""

from __future__ import annotations

import math
import os
import re

import numpy as np
import pinocchio as pin
import pytest
import yaml

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.exceptions import ExportCheckError
from prru_pin.formats import export

#: The issue's figure; 17-digit numbers leave ~1e-15 (measured 5e-16 m, 1.2e-15 rad on the UR5).
TOL = 1e-12
SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
KEYS = ("x", "y", "z", "roll", "pitch", "yaw")


def _rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _origin(xyz, rpy) -> np.ndarray:
    """(4, 4) URDF origin: translation xyz, rotation Rz(yaw) Ry(pitch) Rx(roll)."""
    m = np.eye(4)
    m[:3, :3] = _rot_z(rpy[2]) @ _rot_y(rpy[1]) @ _rot_x(rpy[0])
    m[:3, 3] = xyz
    return m


def _spin(q: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = _rot_z(q)
    return m


def _yaml_fk(text: str, q: np.ndarray) -> np.ndarray:
    """(4, 4) the measured frame in base_link at joint angles q (6,) [rad], from the YAML alone:
    base_link -> base_link_inertia (yaw pi, ur_description), each segment's origin then Rz(q_i),
    then the fixed wrist_3 -> measured frame the file's comment states."""
    kin = yaml.safe_load(text)["kinematics"]
    pose = _origin([0, 0, 0], [0, 0, math.pi])
    for segment, angle in zip(SEGMENTS, q, strict=True):
        v = [float(kin[segment][k]) for k in KEYS]
        pose = pose @ _origin(v[:3], v[3:]) @ _spin(angle)
    stated = re.search(r'wrist_3_link itself\): xyz="([^"]+)" rpy="([^"]+)"', text)
    assert stated, "the YAML states the wrist_3 -> measured frame transform"
    xyz, rpy = ([float(v) for v in g.split()] for g in stated.groups())
    return pose @ _origin(xyz, rpy)


@pytest.fixture(scope="module", params=["ur5", "ur10"])
def calibrated_arm(request) -> tuple[pp.ClosedLoopModel, pp.ClosedLoopModel]:
    """(nominal, calibrated) UR arm of example-robot-data, calibrated from 30 simulated pose
    readings (seeded; the default 10 um / 0.1 mrad noise)."""
    path = pp.locate_example_robot(f"ur_description/urdf/{request.param}_robot.urdf")
    nominal = pp.load_model(path, measured_frame="tool0")
    sim = cal.simulate(nominal, 30, seed=2)
    return nominal, cal.calibrate(nominal, sim.measurements).model


def test_the_yaml_fk_reproduces_the_calibrated_arm(tmp_path, calibrated_arm):
    nominal, calibrated = calibrated_arm
    out = tmp_path / "my_robot_calibration.yaml"
    check = export.export_model(calibrated, "ur-kinematics", out)
    assert check.max_position <= TOL and check.max_orientation <= TOL, check.summary()
    assert any("wrist_3_link -> measured frame 'tool0'" in n for n in check.notes)
    text = out.read_text()
    rng = np.random.default_rng(11)
    lim = calibrated.actuator_limits
    data = calibrated.model.createData()
    worst = 0.0
    for q in rng.uniform(np.maximum(lim[:, 0], -math.pi), np.minimum(lim[:, 1], math.pi), (25, 6)):
        pin.framesForwardKinematics(calibrated.model, data, q)
        expected = data.oMf[calibrated.measured_frame_id].homogeneous
        worst = max(worst, float(np.max(np.abs(_yaml_fk(text, q) - expected))))
    assert worst <= TOL  # rounding of 17-digit numbers only
    # the calibration moved the geometry: the nominal arm's YAML FK misses it by far more
    nominal_text, _ = export.ur_kinematics_text(nominal)
    assert float(np.max(np.abs(_yaml_fk(nominal_text, q) - expected))) > 1e-5


def test_the_yaml_has_ur_descriptions_keys(tmp_path, calibrated_arm):
    _, calibrated = calibrated_arm
    out = tmp_path / "kinematics.yaml"
    export.export_model(calibrated, "ur-kinematics", out)
    kin = yaml.safe_load(out.read_text())["kinematics"]
    assert list(kin) == [*SEGMENTS, "hash"]
    assert all(list(kin[s]) == list(KEYS) for s in SEGMENTS)
    # PyYAML (what xacro.load_yaml uses) reads every value as a number, not as text
    assert all(isinstance(kin[s][k], float) for s in SEGMENTS for k in KEYS)
    assert re.fullmatch(r"calib_\d+", kin["hash"])


def test_the_nominal_ur5_shoulder_is_ur_descriptions(calibrated_arm):
    nominal, _ = calibrated_arm
    kin = yaml.safe_load(export.ur_kinematics_text(nominal)[0])["kinematics"]
    # joint 1's frame is turned by pi to undo base_link_inertia's flip: the shoulder entry is the
    # height alone, as ur_description's default_kinematics.yaml has it (0.089159 m on a UR5)
    height = nominal.model.jointPlacements[1].translation[2]
    assert [kin["shoulder"][k] for k in KEYS] == pytest.approx([0, 0, height, 0, 0, 0], abs=1e-15)


def test_a_tampered_yaml_fails_and_leaves_no_file(tmp_path, monkeypatch, calibrated_arm):
    _, calibrated = calibrated_arm
    real = export.write_outputs

    def write_then_tamper(outputs, *, force):
        written = real(outputs, force=force)
        for path in written:
            text, n = re.subn(
                r"(  forearm:\n    x: [^\n]+\n    y: -?\d\.\d\d)(\d)",
                lambda m: m.group(1) + str((int(m.group(2)) + 1) % 10),
                path.read_text(),
                count=1,
            )
            assert n == 1  # the test's own premise: a digit of the forearm's y was changed
            path.write_text(text)
        return written

    monkeypatch.setattr(export, "write_outputs", write_then_tamper)
    with pytest.raises(
        ExportCheckError, match=r"the YAML.s forward kinematics differs .* \(tolerance 1e-12\)"
    ):
        export.export_model(calibrated, "ur-kinematics", tmp_path / "k.yaml")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    ("load", "why"),
    [
        pytest.param(lambda: pp.load_model(), r"it has 2 loop closures", id="prru"),
        pytest.param(
            lambda: pp.load_model(
                pp.locate_example_robot("ur_description/urdf/ur5_robot.urdf"),
                measured_frame="wrist_2_link",
            ),
            r"it has 5 movable joints, a UR arm 6",
            id="ur5-to-wrist-2",
        ),
    ],
)
def test_a_model_that_is_no_ur_arm_is_refused(tmp_path, load, why):
    with pytest.raises(ExportCheckError, match=r"a 6-revolute serial UR-like arm: " + why):
        export.export_model(load(), "ur-kinematics", tmp_path / "k.yaml")
    assert os.listdir(tmp_path) == []
