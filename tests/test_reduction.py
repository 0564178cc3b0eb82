"""Published robot descriptions reduced to what moves the measured frame
(:mod:`prru_pin.formats.reduction`)."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest
from test_sdf import cassie_urdf  # the rigid-spring Cassie of the SDF tests

import prru_pin as pp
from prru_pin.cli import main
from prru_pin.formats.reduction import (
    CONTINUOUS_RANGE,
    REASON_BASE,
    REASON_LOCKED,
    REASON_PRUNED,
    reduce_description,
)
from prru_pin.formats.urdf import urdf_string

TIAGO = "tiago_description/robots/tiago.urdf"
TALOS = "talos_data/robots/talos_full_v2.urdf"
UR5 = "ur_description/urdf/ur5_joint_limited_robot.urdf"
TIAGO_ARM = ("torso_lift_joint", *(f"arm_{k}_joint" for k in range(1, 8)))
# placements rebuilt from 17-digit origins (repr) agree to rounding; rpy near pitch +-pi/2
# loses a few digits: the export's own tolerance
EXPORT_TOL = 1e-9


def _fk(clm: pp.ClosedLoopModel, q: np.ndarray, frame: str | None = None) -> pin.SE3:
    """``oMframe`` at ``q`` (default frame: the measured one)."""
    data = clm.model.createData()
    pin.framesForwardKinematics(clm.model, data, q)
    fid = clm.model.getFrameId(frame or clm.measured_frame, pin.FrameType.BODY)
    return data.oMf[fid]


def _joints(text: str) -> dict[str, ET.Element]:
    root = ET.fromstring(text.split("?>", 1)[-1])
    return {str(j.get("name")): j for j in root.findall("joint")}


@pytest.fixture(scope="module")
def tiago() -> pp.ClosedLoopModel:
    return pp.load_model(pp.locate_example_robot(TIAGO), measured_frame="arm_7_link")


@pytest.fixture(scope="module")
def ur5_path() -> str:
    return str(pp.locate_example_robot(UR5))


# ------------------------------------------------------------------------------ real robots


@pytest.mark.parametrize("frame", ["arm_7_link", "arm_tool_link"])
def test_tiago_loads_as_published_with_the_arm_only(frame):
    """The mobile manipulator's own URDF: the torso and the arm stay; the wheels (continuous),
    the head and the hand's 36 joints are held, their transmissions ignored."""
    clm = pp.load_model(pp.locate_example_robot(TIAGO), measured_frame=frame)
    assert clm.nq == 8
    assert sorted(clm.actuated_joints) == sorted(TIAGO_ARM)
    assert (clm.passive_joints, clm.closures) == ((), ())
    held = {n: (v, r) for n, v, r in clm.held_joints}
    for name in ("wheel_left_joint", "wheel_right_joint", "head_1_joint", "head_2_joint"):
        assert held[name] == (0.0, REASON_PRUNED)
    assert sum(n.startswith("hand_") for n in held) == 36
    assert len(held) == 40  # every movable joint of the file is kept or held
    assert any(
        n.startswith("40 transmission(s) of held joints ignored: wheel_right_trans")
        for n in clm.notes
    )


def test_talos_arm_holds_the_rest_at_values_inside_their_limits():
    """The humanoid: one arm's end link keeps the torso and that arm (9 joints); the grippers'
    mimic joints, the legs, the head and the other arm are held, a joint whose limits exclude 0
    at the midpoint of its limits."""
    path = pp.locate_example_robot(TALOS)
    clm = pp.load_model(path, measured_frame="arm_left_7_link")
    kept = ("torso_1_joint", "torso_2_joint", *(f"arm_left_{k}_joint" for k in range(1, 8)))
    assert sorted(clm.actuated_joints) == sorted(kept) and clm.nq == 9
    held = {n: v for n, v, _ in clm.held_joints}
    assert "gripper_left_fingertip_1_joint" in held  # a mimic joint, off the measured path
    limit = _joints(path.read_text())["arm_right_2_joint"].find("limit")
    assert limit is not None
    lower, upper = float(limit.get("lower", "nan")), float(limit.get("upper", "nan"))
    assert lower > 0.0 or upper < 0.0  # this file's right shoulder cannot be at 0
    assert held["arm_right_2_joint"] == pytest.approx(0.5 * (lower + upper), abs=1e-15)


def test_ur5_is_unchanged(ur5_path):
    """A plain arm: nothing held, no notes, the text as read."""
    clm = pp.load_model(ur5_path, measured_frame="tool0")
    assert (clm.held_joints, clm.notes, clm.nq) == ((), (), 6)
    with open(ur5_path, encoding="utf-8") as f:
        assert clm.urdf_xml == f.read()


@pytest.mark.parametrize("name", pp.mechanism_names())
def test_library_mechanisms_are_unchanged(name):
    """Every mechanism of the library: nothing is held, and reducing its text again changes
    nothing (same joints, same closures)."""
    clm = pp.load_mechanism(name)
    assert (clm.held_joints, clm.notes) == ((), ())
    assert reduce_description(clm.urdf_xml, measured_frame=clm.measured_frame) == clm.urdf_xml


def test_shipped_prru_is_unchanged(clm):
    assert (clm.nq, len(clm.closures), clm.held_joints, clm.notes) == (15, 2, (), ())


def test_a_reduced_text_reloads_to_the_same_model(tiago):
    """The reduced text records what it holds (worker processes reload a model from it)."""
    again = pp.load_model_from_string(tiago.urdf_xml, measured_frame=tiago.measured_frame)
    assert (again.held_joints, again.notes) == (tiago.held_joints, tiago.notes)
    assert list(again.model.names) == list(tiago.model.names)


# ----------------------------------------------------------------------------------- export


def test_tiago_export_is_the_published_file(tiago, tmp_path):
    """The export restores every held joint's type, the continuous wheels, the transmissions;
    yourdfpy reads it, and prru_pin reloads the same model."""
    yourdfpy = pytest.importorskip("yourdfpy", reason="yourdfpy reads the exported URDF")
    text = urdf_string(tiago)
    assert "prru_" not in text.split("-->")[-1]  # no annotation left past the header
    published = pp.locate_example_robot(TIAGO).read_text()
    before, after = _joints(published), _joints(text)
    assert {n: j.get("type") for n, j in before.items()} == {
        n: j.get("type") for n, j in after.items()
    }
    assert after["wheel_left_joint"].get("type") == "continuous"
    assert text.count("<transmission") == published.count("<transmission")
    path = tmp_path / "tiago.urdf"
    path.write_text(text)
    robot = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False)
    assert robot.joint_map["wheel_right_joint"].type == "continuous"
    again = pp.load_model(path)
    assert again.measured_frame == "arm_7_link"
    assert again.held_joints == tiago.held_joints


def test_perturbed_measured_frame_of_a_movable_joints_child_exports(ur5_path, tmp_path):
    """The measured link is wrist_3_joint's child; a fit moves the measured frame off it (and a
    joint placement): the export carries the offset on a new fixed joint and link, declared as
    the measured frame, and the reload reproduces the measured frame at random configurations."""
    clm = pp.load_model(ur5_path, measured_frame="wrist_3_link")
    rng = np.random.default_rng(3)
    model = clm.model.copy()
    fid = clm.measured_frame_id
    model.frames[fid].placement = model.frames[fid].placement * pin.exp6(rng.normal(0, 1e-2, 6))
    model.jointPlacements[4] = model.jointPlacements[4] * pin.exp6(rng.normal(0, 1e-3, 6))
    calibrated = dataclasses.replace(clm, model=model)
    text = urdf_string(calibrated)
    assert '<measured_frame link="wrist_3_link_calibrated"' in text
    assert "the measured frame, moved off link 'wrist_3_link', is the added link" in text
    path = tmp_path / "ur5_cal.urdf"
    path.write_text(text)
    again = pp.load_model(path)
    assert again.measured_frame == "wrist_3_link_calibrated"
    for q in rng.uniform(-3.0, 3.0, (5, clm.nq)):
        diff = _fk(again, q).homogeneous - _fk(calibrated, q).homogeneous
        assert np.abs(diff).max() < EXPORT_TOL


# ----------------------------------------------------------------------------- lock and hold


def test_lock_with_hold_fixes_a_joint_at_its_value(ur5_path):
    """A locked joint is fixed at its hold value: the measured frame is where the full arm puts
    it with that joint there; its transmission is ignored; the export restores the joint."""
    full = pp.load_model(ur5_path, measured_frame="tool0")
    locked = pp.load_model(
        ur5_path, measured_frame="tool0", locked=["wrist_3*"], hold={"wrist_3_joint": 0.3}
    )
    assert locked.nq == 5 and "wrist_3_joint" not in locked.actuated_joints
    assert locked.held_joints == (("wrist_3_joint", 0.3, REASON_LOCKED),)
    assert any("wrist_3_joint" in n and "transmission" in n for n in locked.notes)
    rng = np.random.default_rng(5)
    q5 = rng.uniform(-2.0, 2.0, 5)
    diff = _fk(locked, q5).homogeneous - _fk(full, np.append(q5, 0.3)).homogeneous
    assert np.abs(diff).max() < 1e-12  # one composition of exact rotations: rounding only
    exported = _joints(urdf_string(locked))["wrist_3_joint"]
    published = _joints(open(ur5_path, encoding="utf-8").read())["wrist_3_joint"]
    assert exported.get("type") == "revolute"
    origin, nominal = exported.find("origin"), published.find("origin")
    assert origin is not None and nominal is not None
    for attr in ("xyz", "rpy"):
        got = [float(v) for v in origin.get(attr, "").split()]
        want = [float(v) for v in nominal.get(attr, "").split()]
        np.testing.assert_allclose(got, want, atol=1e-12)  # exp(0.3 axis) undone: rounding


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"locked": ["nothing*"]}, pp.UnknownNameError, r"joint \(--lock pattern\) 'nothing\*'"),
        (
            {"locked": ["elbow_joint"], "hold": {"elbow_joint": 9.0}},
            pp.InvalidValueError,
            r"--hold elbow_joint = 9\.0 is invalid; expected within its limits \[-3\.14.*\] "
            r"\[rad\]",
        ),
        ({"locked": "elbow_joint"}, pp.InvalidValueError, r"a sequence of names"),
    ],
    ids=["unknown-pattern", "hold-outside-limits", "str-for-locked"],
)
def test_bad_lock_and_hold_are_refused(ur5_path, kwargs, error, match):
    with pytest.raises(error, match=match):
        pp.load_model(ur5_path, measured_frame="tool0", **kwargs)


# ---------------------------------------------------------------------- joint kinds, loops


def _link(name: str) -> str:
    return f'<link name="{name}"/>'


def _joint(name: str, jtype: str, parent: str, child: str, extra: str = "") -> str:
    return (
        f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="0.1 0 0.2" rpy="0 0.3 0"/>{extra}</joint>'
    )


AXIS_Z = '<axis xyz="0 0 1"/>'
LIMITS = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'


def mobile_arm() -> str:
    """A floating base, a 2-joint arm (the second continuous, without a transmission: none in
    the file), a gripper with a mimic finger, and a four-bar on the base that moves nothing."""
    links = "world base l1 l2 tool finger_a finger_b bar1 bar2 bar3".split()
    joints = [
        _joint("base_joint", "floating", "world", "base"),
        _joint("j1", "revolute", "base", "l1", AXIS_Z + LIMITS),
        _joint("j2", "continuous", "l1", "l2", AXIS_Z + '<limit effort="3" velocity="4"/>'),
        _joint("tool_joint", "fixed", "l2", "tool"),
        _joint("finger_a_joint", "prismatic", "l2", "finger_a", AXIS_Z + LIMITS),
        _joint(
            "finger_b_joint",
            "prismatic",
            "l2",
            "finger_b",
            AXIS_Z + LIMITS + '<mimic joint="finger_a_joint"/>',
        ),
        _joint("bar1_joint", "revolute", "base", "bar1", AXIS_Z + LIMITS),
        _joint("bar2_joint", "revolute", "bar1", "bar2", AXIS_Z + LIMITS),
        _joint("bar3_joint", "revolute", "base", "bar3", AXIS_Z + LIMITS),
    ]
    closure = '<loop_closure name="bar" type="3d" frame_a="bar2" frame_b="bar3"/>'
    body = "".join(map(_link, links)) + "".join(joints) + closure
    return f'<robot name="mobile">{body}<measured_frame link="tool"/></robot>'


def test_every_kind_of_joint_is_reduced():
    """The floating base is held at its file pose, the gripper (mimic included) and the four-bar
    are held and the bar's closure dropped; the continuous joint is a revolute within
    [-2 pi, 2 pi]; with no transmission in a serial chain, both kept joints are actuated."""
    clm = pp.load_model_from_string(mobile_arm())
    assert clm.actuated_joints == ("j1", "j2") and clm.closures == ()
    reasons = {n: r for n, _, r in clm.held_joints}
    assert reasons == {
        "base_joint": REASON_BASE,
        "finger_a_joint": REASON_PRUNED,
        "finger_b_joint": REASON_PRUNED,
        "bar1_joint": REASON_PRUNED,
        "bar2_joint": REASON_PRUNED,
        "bar3_joint": REASON_PRUNED,
    }
    np.testing.assert_array_equal(clm.actuator_limits[1], CONTINUOUS_RANGE)
    assert any(
        "loop closures that do not act on the measured frame dropped: bar" in n for n in clm.notes
    )
    assert any("continuous joints made revolute" in n and "j2" in n for n in clm.notes)
    exported = _joints(urdf_string(clm))
    assert exported["j2"].get("type") == "continuous"
    limit = exported["j2"].find("limit")
    assert limit is not None and limit.attrib == {"effort": "3", "velocity": "4"}
    assert exported["finger_b_joint"].find("mimic") is not None
    assert exported["base_joint"].get("type") == "floating"
    text = urdf_string(clm)
    assert "<loop_closure" in text and "<transmission" not in text


def test_prune_false_keeps_the_mimic_joint_and_refuses_it():
    """Without pruning, the gripper's mimic joint is kept, and refused: one coordinate per
    joint, no coupling."""
    with pytest.raises(pp.UrdfError, match=r"joint 'finger_b_joint' mimics joint 'finger_a_j"):
        pp.load_model_from_string(mobile_arm(), prune=False)


def test_a_loop_acting_on_the_measured_frame_is_kept(clm):
    """On the 3-PRRU, limb 1's carriage is moved by limb 1 only, but the platform's closures
    tie every limb to it: the fixpoint keeps them all."""
    again = pp.load_model(measured_frame="limb1_carriage")
    names = [c.name for c in again.closures]
    assert (again.nq, names, again.held_joints) == (clm.nq, [c.name for c in clm.closures], ())


def test_hold_on_a_mobile_base_is_refused():
    with pytest.raises(pp.InvalidValueError, match=r"--hold base_joint = 0\.5 .*floating joint"):
        pp.load_model_from_string(mobile_arm(), hold={"base_joint": 0.5})


# ----------------------------------------------------------------------------------------- CLI


def test_cli_notes_and_lock_on_a_urdf(capsys, ur5_path):
    """``--lock`` works on a URDF; what the model holds is noted on stderr."""
    assert (
        main(["info", "--urdf", ur5_path, "--measured-frame", "tool0", "--lock", "wrist_3*"]) == 0
    )
    captured = capsys.readouterr()
    assert "nq: 5" in captured.out
    assert "prru-pin: note: 1 joint held (locked): wrist_3_joint=0" in captured.err


def test_cli_info_on_tiago(capsys):
    path = str(pp.locate_example_robot(TIAGO))
    assert main(["info", "--urdf", path, "--measured-frame", "arm_7_link"]) == 0
    captured = capsys.readouterr()
    assert "nq: 8" in captured.out
    assert "prru-pin: note: 40 joints held (does not move the measured frame)" in captured.err


def test_cassie_other_leg_is_held_and_its_loops_dropped():
    """An SDF with both legs free and the measured frame on the left foot: the right leg's
    loops cannot act on it, so they are dropped and its joints held; the model is the left
    leg's alone (the one the SDF's own lock of ``right-*`` gives)."""
    both = pp.load_model_from_string(cassie_urdf(("left", "right")))
    left = pp.load_model_from_string(cassie_urdf(("left",)))
    assert [c.name for c in both.closures] == [c.name for c in left.closures]
    assert list(both.model.names) == list(left.model.names)
    assert {n for n, _, _ in both.held_joints} and all(
        n.startswith("right-") for n, _, _ in both.held_joints
    )
    dropped = [n for n in both.notes if n.startswith("loop closures that do not act")]
    assert len(dropped) == 1 and "right-achilles-spring-joint" in dropped[0]


@pytest.mark.parametrize(
    "axis",
    ['<axis xyz="a b c"/>', '<axis xyz="0 1"/>', '<axis xyz="0 0 0"/>'],
    ids=["not-numbers", "two-numbers", "zero-length"],
)
def test_a_held_joints_bad_axis_is_refused(axis):
    """A joint held away from 0 moves its child along its axis: a bad one names the joint."""
    joints = [
        _joint("j1", "revolute", "base", "l1", AXIS_Z + LIMITS),
        _joint("j2", "revolute", "base", "l2", axis + LIMITS),
    ]
    body = "".join(map(_link, ["base", "l1", "l2"])) + "".join(joints)
    xml = f'<robot name="bad">{body}<measured_frame link="l1"/></robot>'
    with pytest.raises(
        pp.UrdfError, match=r"joint 'j2' <axis> xyz=.*: a held joint needs 3 finite"
    ):
        pp.load_model_from_string(xml, hold={"j2": 0.5})
