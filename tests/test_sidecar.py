"""Tests of :mod:`prru_pin.formats.sidecar`: Gepetto's loop sidecar YAML declared on URDF text.

The expected declarations are read from the published files by hand (the YAML's pairs, the URDF's
joints); the end-to-end test closes the five-bar's loop and compares its home with an independent
computation (the planar five-bar's circle intersection, numpy only).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from prru_pin.exceptions import InvalidValueError, UrdfError
from prru_pin.formats.sidecar import declare_sidecar_closures, read_sidecar, sidecar_beside
from prru_pin.kinematics import closure_residual
from prru_pin.loading import load_model
from prru_pin.zoo import thirdparty

FIVEBAR = thirdparty("thirdparty:gepetto/5bar_linkage").path
ISO3D = thirdparty("thirdparty:gepetto/5bar_linkage_iso3d").path

# a two-link chain with a third joint to rewrite; every joint's frame is off the parent's
SMALL = """<robot name="small">
  <link name="base"/><link name="a"/><link name="b"/><link name="c"/>
  <joint name="j1" type="revolute"><origin xyz="0.1 0 0" rpy="0 0 0.3"/>
    <parent link="base"/><child link="a"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><origin xyz="0 0.2 0" rpy="0.2 0.1 0"/>
    <parent link="a"/><child link="b"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><origin xyz="0 0 0.3" rpy="0 0.4 0.5"/>
    <parent link="b"/><child link="c"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <transmission name="old"><joint name="j3"/></transmission>
</robot>
"""
SIDECAR = "closed_loop: [['a', 'j3']]\ntype: ['3D']\nname_mot: ['j1', 'j2']\n"


def _root(xml: str) -> ET.Element:
    return ET.fromstring(xml)


def test_gepetto_five_bar_declared_as_published():
    """5bar_linkage's YAML names joints (closedloop1_A on rod_2 -> sphere); their child links."""
    xml = declare_sidecar_closures(FIVEBAR.read_text(), FIVEBAR.with_name("robot.yaml"))
    (closure,) = _root(xml).iter("loop_closure")
    assert closure.attrib == {
        "name": "closedloop1_ACclosedloop1_B",
        "type": "6d",
        "frame_a": "sphere",
        "frame_b": "sphere_2",
    }
    motors = [j.get("name") for t in _root(xml).iter("transmission") for j in t.iter("joint")]
    assert motors == ["mot1", "mot2"]


def test_links_are_taken_as_named_and_3d_loops_typed():
    xml = declare_sidecar_closures(ISO3D.read_text(), ISO3D.with_name("robot.yaml"))
    (closure,) = _root(xml).iter("loop_closure")
    assert (closure.get("type"), closure.get("frame_a"), closure.get("frame_b")) == (
        "3d",
        "closedloop3D_1B",
        "closedloop3D_1A",
    )


def test_transmissions_are_replaced_in_name_mot_order():
    """The toolbox reads actuation from name_mot alone: the file's transmissions go."""
    xml = declare_sidecar_closures(SMALL, "closed_loop: []\ntype: []\nname_mot: ['j2', 'j1']")
    motors = [j.get("name") for t in _root(xml).iter("transmission") for j in t.iter("joint")]
    assert motors == ["j2", "j1"]
    assert "<!--" in xml and 'name="old"' not in xml  # commented as generated, old one removed


def test_five_bar_home_closes_like_the_circle_intersection(tmp_path):
    """End to end: the declared text loads (one coaxial spin locked) and its home is the planar
    five-bar's assembly: the distal joints' centres from the proximal ones, numpy only."""
    path = tmp_path / "robot.urdf"
    path.write_text(declare_sidecar_closures(FIVEBAR.read_text(), FIVEBAR.with_name("robot.yaml")))
    clm = load_model(path, measured_frame="effector", locked=["closedloop1_B"])
    # 1e-12: the closure solver's tolerance; the loop starts 1.57 rad open at q = 0 (the export)
    assert np.abs(closure_residual(clm, clm.q_home)).max() < 1e-12
    data = clm.model.createData()
    pin.forwardKinematics(clm.model, data, clm.q_home)
    at = {n: data.oMi[clm.model.getJointId(n)] for n in ("free1", "free2", "closedloop1_A")}
    normal = at["free1"].rotation[:, 2]  # every axis of the planar five-bar is parallel to it
    plane = np.linalg.svd(np.eye(3) - np.outer(normal, normal))[0][:, :2]
    p1, p2, hinge = (plane.T @ at[n].translation for n in ("free1", "free2", "closedloop1_A"))
    # the distal links are 0.46 m in the plane (the published origins: (0, -0.46, 0) of
    # closedloop1_A in rod_2, (0, -0.46, 0.05) of closedloop1_B in end_rod, z the axis)
    d = np.linalg.norm(p2 - p1)
    mid, half = (p1 + p2) / 2, np.sqrt(0.46**2 - (d / 2) ** 2)
    perp = np.array([-(p2 - p1)[1], (p2 - p1)[0]]) / d
    candidates = [mid + half * perp, mid - half * perp]
    # 1e-9 m: the origins' numbers differ from 0.46 m at 1e-16, the assembly is closed to 1e-12
    assert min(np.linalg.norm(hinge - c) for c in candidates) < 1e-9


@pytest.mark.parametrize(
    ("jtype", "names"),
    [
        ("SPHERICAL", ["j3_X", "j3_Y", "j3_Z"]),
        ("UJOINT_ZY", ["j3_Z", "j3_Y"]),
        ("FIXED", []),
    ],
    ids=["spherical", "ujoint", "fixed"],
)
def test_joint_rewrites_keep_the_placement(jtype, names):
    """A rewritten joint keeps its placement at 0, and each new revolute turns about the named
    axis of the joint frame (the toolbox's JointModelSpherical / RX, RY, RZ at the placement)."""
    car = f"closed_loop: []\ntype: []\nname_mot: ['j1']\njoint_name: ['j3']\njoint_type: [{jtype}]"
    xml = declare_sidecar_closures(SMALL, car)
    before, after = pin.buildModelFromXML(SMALL), pin.buildModelFromXML(xml)
    assert list(after.names)[1:] == ["j1", "j2", *names]
    q0 = pin.neutral(after)
    d_before, d_after = before.createData(), after.createData()
    pin.framesForwardKinematics(before, d_before, pin.neutral(before))
    pin.framesForwardKinematics(after, d_after, q0)
    c_before = d_before.oMf[before.getFrameId("c")]
    c_after = d_after.oMf[after.getFrameId("c")]
    assert np.allclose(c_before.homogeneous, c_after.homogeneous, atol=1e-14)  # rounding only
    axes = {"X": np.array([1.0, 0, 0]), "Y": np.array([0, 1.0, 0]), "Z": np.array([0, 0, 1.0])}
    for k, name in enumerate(names):
        q = q0.copy()
        q[after.idx_qs[after.getJointId(name)]] = 0.7
        pin.framesForwardKinematics(after, d_after, q)
        # earlier revolutes at 0: the joint frame's own axis, at the joint frame's origin
        expected = c_before * pin.SE3(pin.exp3(0.7 * axes[name[-1]]), np.zeros(3))
        assert np.allclose(
            d_after.oMf[after.getFrameId("c")].homogeneous, expected.homogeneous, atol=1e-14
        ), (k, name)


@pytest.mark.parametrize(
    ("sidecar", "error", "match"),
    [
        ("closed_loop: [['a', 'bb']]\ntype: ['6d']\nname_mot: ['j1']", UrdfError,
         r"closed_loop frame 'bb' is no link or joint of the URDF; closest: b"),
        ("closed_loop: []\ntype: []\nname_mot: ['j7']", UrdfError,
         r"name_mot 'j7' is not a joint of the URDF; movable joints: j1, j2, j3"),
        ("closed_loop: [['a', 'b']]\ntype: ['6d', '3d']\nname_mot: ['j1']", UrdfError,
         r"closed_loop has 1 entries and type 2; they pair one to one"),
        ("closed_loop: [['a', 'b']]\ntype: ['revolute']\nname_mot: ['j1']", InvalidValueError,
         r"type of loop \[a, b\] = 'revolute' is invalid; expected 6d or 3d"),
        ("closed_loop: []\ntype: []\nname_mot: ['j1']\njoint_name: [j3]\njoint_type: [BALL]",
         InvalidValueError, r"joint_type of j3 = 'BALL' is invalid; expected SPHERICAL, FIXED"),
        ("closed_loop: []\ntype: []\nname_mot: ['j1']\njoint_name: [j3]", UrdfError,
         r"joint_name has 1 entries and joint_type 0"),
        ("closed_loop: []\ntype: []", UrdfError,
         r"missing keys \['name_mot'\]; valid: closed_loop, type, name_mot, joint_name"),
        ("closed_loop: []\ntype: []\nname_mot: []\nmotors: [j1]", UrdfError,
         r"unknown keys \['motors'\]"),
        ("closed_loop: [['a']]\ntype: ['6d']\nname_mot: ['j1']", UrdfError,
         r"closed_loop entry \['a'\]; expected a list of \[frame, frame\] pairs"),
        ("closed_loop: a\ntype: ['6d']\nname_mot: ['j1']", UrdfError,
         r"closed_loop is 'a'; expected a list of \[frame, frame\] pairs"),
        ("- closed_loop\n- type", UrdfError, r"a sidecar is a mapping with keys"),
        ("closed_loop: [a, b", UrdfError, r"not YAML"),
        ("closed_loop: []\ntype: []\nname_mot: ['j1']\njoint_name: [j1]\njoint_type: [FIXED]",
         UrdfError, r"joints \['j1'\] are both in joint_name and name_mot"),
    ],
    ids=["frame", "motor", "lengths", "loop-type", "joint-type", "joint-lengths", "missing",
         "unknown-key", "pair", "not-a-list", "not-a-mapping", "not-yaml", "motor-rewritten"],
)  # fmt: skip
def test_bad_sidecars_are_refused_in_one_line(sidecar, error, match):
    with pytest.raises(error, match=match) as info:
        declare_sidecar_closures(SMALL, sidecar, source="small.urdf")
    assert "\n" not in str(info.value)


def test_a_fixed_joint_is_no_motor():
    with pytest.raises(UrdfError, match=r"name_mot 'j3' is a fixed joint; movable joints: j1, j2"):
        declare_sidecar_closures(
            SMALL.replace('name="j3" type="revolute"', 'name="j3" type="fixed"'),
            "closed_loop: []\ntype: []\nname_mot: ['j3']",
        )


def test_a_file_with_loop_closures_and_a_sidecar_is_refused():
    declared = SMALL.replace("</robot>", '<loop_closure name="x" frame_a="a" frame_b="c"/></robot>')
    with pytest.raises(UrdfError, match=r"declares <loop_closure> elements and has a sidecar"):
        declare_sidecar_closures(declared, SIDECAR, source="small.urdf")


def test_a_missing_sidecar_file_is_named(tmp_path):
    with pytest.raises(UrdfError, match=r"robot\.yaml: no such sidecar file"):
        read_sidecar(str(tmp_path / "robot.yaml"))


def test_read_sidecar_from_path_and_text_agree(tmp_path):
    path = tmp_path / "robot.yaml"
    path.write_text(SIDECAR)
    from_path, from_text = read_sidecar(path), read_sidecar(SIDECAR)
    assert from_path.loops == from_text.loops == (("a", "j3", "3d"),)
    assert from_path.actuated == ("j1", "j2")
    assert (from_path.source, from_text.source) == (str(path), "<sidecar text>")


@pytest.mark.parametrize(
    ("urdf", "yaml_name", "found"),
    [
        ("robot.urdf", "robot.yaml", True),
        ("leg.urdf.xacro", "leg.yaml", True),
        ("leg.xacro", "leg.yml", True),
        ("robot.urdf", "other.yaml", False),
        ("robot.urdf", None, False),
    ],
    ids=["gepetto", "xacro", "yml", "other-name", "none"],
)
def test_sidecar_beside_by_name(tmp_path, urdf, yaml_name, found):
    (tmp_path / urdf).write_text(SMALL)
    if yaml_name is not None:
        (tmp_path / yaml_name).write_text(SIDECAR)
    expected = tmp_path / yaml_name if found else None
    assert sidecar_beside(tmp_path / urdf) == expected


def test_a_yaml_of_the_name_that_is_no_sidecar_is_not_taken(tmp_path):
    """A xacro's parameters beside it (no closed_loop key) are not a sidecar."""
    (tmp_path / "leg.urdf.xacro").write_text(SMALL)
    (tmp_path / "leg.yaml").write_text("link_length: 0.3\n")
    assert sidecar_beside(tmp_path / "leg.urdf.xacro") is None


def test_the_shipped_gepetto_files_have_their_sidecar_beside():
    assert sidecar_beside(FIVEBAR) == FIVEBAR.with_name("robot.yaml")
