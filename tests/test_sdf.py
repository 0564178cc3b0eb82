"""Tests of :mod:`prru_pin.formats.sdf`: SDF robot descriptions written as prru_pin URDFs.

Small SDFs written for these tests (``tests/data/sdf``) whose forward kinematics is known in
closed form: a planar four-bar closed by a revolute, the same with its coupler welded (a 6d
closure), and a spatial RSSR whose rod between two balls becomes a U. Then Cassie
(example-robot-data's ``cassie.sdf``): it loads, its achilles and plantar loops close, the forward
kinematics of the left leg agrees with an independent computation from the SDF's own poses
(numpy and SciPy, neither Pinocchio nor prru_pin.formats.sdf), and its identifiability study runs.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import scipy.optimize

import prru_pin as pp
from prru_pin.formats.sdf import UNLIMITED, sdf_to_urdf
from prru_pin.identifiability import rank_study
from prru_pin.model import locate_example_robot

DATA = Path(__file__).parent / "data" / "sdf"
#: Forward kinematics closes the loops to 1e-12 (CLOSURE_TOL); with closure Jacobians whose
#: smallest singular value is >= 1e-2 here, joint angles are then exact to ~1e-10: 1e-9 leaves a
#: margin of 10 and is still 1e6 below any error of a wrong axis, sign or branch (>= 1e-3).
ANGLE_TOL = 1e-9
#: Positions [m] follow the angles through lever arms <= 1 m.
POSITION_TOL = 1e-9
#: Rounding level of composed placements of O(1) size.
TIGHT = 1e-12


def joint_q(clm: pp.ClosedLoopModel, q: np.ndarray, name: str) -> float:
    return float(q[clm.model.idx_qs[clm.model.getJointId(name)]])


def frame_pose(clm: pp.ClosedLoopModel, q: np.ndarray, frame: str) -> pin.SE3:
    data = clm.model.createData()
    pin.framesForwardKinematics(clm.model, data, q)
    return data.oMf[clm.model.getFrameId(frame)]


# ----------------------------------------------------------------------------------------------
# Four-bar linkages in closed form


A0, B0, O4 = np.array([0.0, 0.1]), np.array([0.35, 0.25]), np.array([0.4, 0.0])


def cross2(u: np.ndarray, v: np.ndarray) -> float:
    return float(u[0] * v[1] - u[1] * v[0])


def fourbar_closed_form(crank: float) -> tuple[np.ndarray, float]:
    """(B, rocker turn) of the four-bar of fourbar.sdf with the crank turned by ``crank`` [rad]:
    B is the intersection of the circles about A (radius |B0 - A0|) and O4 (|B0 - O4|) on the
    side of the line A -> O4 that B0 is on at home (the assembly mode is kept)."""
    rot = np.array([[math.cos(crank), -math.sin(crank)], [math.sin(crank), math.cos(crank)]])
    A = rot @ A0
    b, c, d = np.linalg.norm(B0 - A0), np.linalg.norm(B0 - O4), np.linalg.norm(O4 - A)
    along = (O4 - A) / d
    normal = np.array([-along[1], along[0]])  # cross2(along, normal) = 1
    x = (b**2 - c**2 + d**2) / (2 * d)
    side = math.copysign(1.0, cross2(O4 - A0, B0 - A0))
    B = A + x * along + side * math.sqrt(b**2 - x**2) * normal
    turn = math.atan2(*(B - O4)[::-1]) - math.atan2(*(B0 - O4)[::-1])
    return B, turn


@pytest.fixture(scope="module")
def fourbar() -> pp.ClosedLoopModel:
    urdf = sdf_to_urdf(DATA / "fourbar.sdf", actuated=["crank_joint"], measured_frame="rocker")
    return pp.load_model_from_string(urdf, source="fourbar.sdf")


@pytest.fixture(scope="module")
def welded() -> pp.ClosedLoopModel:
    urdf = sdf_to_urdf(
        DATA / "welded_fourbar.sdf", actuated=["crank_joint"], measured_frame="coupler_end"
    )
    return pp.load_model_from_string(urdf, source="welded_fourbar.sdf")


CRANKS = (-1.2, -0.4, 0.3, 0.9, 2.0)


@pytest.mark.parametrize("crank", CRANKS, ids=[f"crank{c:+.1f}" for c in CRANKS])
def test_fourbar_revolute_closure_matches_closed_form(fourbar, crank):
    """The revolute loop joint closes (5 equations for 2 passive joints, in least squares) and the
    rocker turns as the closed form says. rocker_joint is written against the tree (parent
    rocker, child ground): its coordinate keeps the SDF's meaning, the ground's turn relative to
    the rocker, so it reads minus the rocker's turn."""
    fk = pp.solve_forward_kinematics(fourbar, [crank])
    _, turn = fourbar_closed_form(crank)
    assert fk.closure_residual < 1e-12
    assert joint_q(fourbar, fk.q, "rocker_joint") == pytest.approx(-turn, abs=ANGLE_TOL)
    # the rocker frame in the world: the model is placed by its <pose> (1, 2, 0.5, yaw 0.2)
    world_M_model = pin.SE3(pin.rpy.rpyToMatrix(0, 0, 0.2), np.array([1.0, 2.0, 0.5]))
    home = pin.SE3(pin.rpy.rpyToMatrix(0, 0, 1.0), np.array([0.375, 0.125, 0.0]))
    pivot = pin.SE3(np.eye(3), np.r_[O4, 0.0])
    turned = pivot * pin.SE3(pin.rpy.rpyToMatrix(0, 0, turn), np.zeros(3)) * pivot.inverse()
    expected = world_M_model * turned * home
    assert np.abs(pin.log6(expected.actInv(fk.oMplatform)).vector).max() < POSITION_TOL


@pytest.mark.parametrize("crank", CRANKS, ids=[f"crank{c:+.1f}" for c in CRANKS])
def test_welded_fourbar_six_d_closure_matches_closed_form(welded, crank):
    """The fixed loop joint (weld) is a 6d closure; coupler_end follows the closed form's B."""
    assert [(c.name, c.type) for c in welded.closures] == [("weld", "6d")]
    fk = pp.solve_forward_kinematics(welded, [crank])
    B, turn = fourbar_closed_form(crank)
    assert fk.closure_residual < 1e-12
    assert joint_q(welded, fk.q, "rocker_joint") == pytest.approx(turn, abs=ANGLE_TOL)
    np.testing.assert_allclose(fk.oMplatform.translation, np.r_[B, 0.0], atol=POSITION_TOL)


def test_fourbar_tree_and_declarations():
    """What the URDF declares: the cut, its frames (z along the hinge), the transmission, the
    measured frame, the world root and the notes."""
    urdf = sdf_to_urdf(
        DATA / "fourbar.sdf",
        actuated=["crank_joint"],
        measured_frame="rocker",
        ik_task=["rz"],
    )
    root = ET.fromstring(urdf)
    (closure,) = root.findall("loop_closure")
    assert closure.attrib == {
        "name": "coupler_rocker",
        "type": "revolute",
        "frame_a": "coupler_rocker_a",
        "frame_b": "coupler_rocker_b",
    }
    assert [j.get("name") for j in root.iter("transmission")] == ["crank_joint_transmission"]
    assert root.find("measured_frame").get("link") == "rocker"
    assert root.find("ik_task").get("components") == "rz"
    assert "tree joints against their SDF direction (axes negated): ['rocker_joint']" in urdf
    clm = pp.load_model_from_string(urdf)
    assert clm.task == ("rz",)
    # both closure frames at B with z along the model's z (the model is yawed by 0.2 in world)
    for frame in ("coupler_rocker_a", "coupler_rocker_b"):
        oMk = frame_pose(clm, clm.q_home, frame)
        world_B = pin.rpy.rpyToMatrix(0, 0, 0.2) @ np.array([0.35, 0.25, 0]) + [1, 2, 0.5]
        np.testing.assert_allclose(oMk.translation, world_B, atol=TIGHT)
        np.testing.assert_allclose(oMk.rotation[:, 2], [0, 0, 1], atol=TIGHT)
    crank = root.find("joint[@name='crank_joint']/limit")
    assert crank.attrib == {"lower": "-3.0", "upper": "3.0", "effort": "10.0", "velocity": "2.0"}
    unlimited = root.find("joint[@name='coupler_joint']/limit")
    assert float(unlimited.get("upper")) == UNLIMITED
    assert float(unlimited.get("effort")) == UNLIMITED


def test_inertial_is_carried_over(fourbar):
    """The coupler's inertial (rotated pose in its link frame) is its Pinocchio body's inertia."""
    model = fourbar.model
    frame = model.frames[model.getFrameId("coupler")]
    lMi = pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.2, 0.3), np.array([0.1, 0.05, 0.0]))
    inertia = np.array([[0.01, 0.001, 0], [0.001, 0.02, 0], [0, 0, 0.03]])
    expected = pin.Inertia(0.7, np.zeros(3), inertia).se3Action(frame.placement * lMi)
    body = model.inertias[frame.parentJoint]
    np.testing.assert_allclose(body.matrix(), expected.matrix(), atol=TIGHT)


def test_link_without_inertial_has_the_sdf_default():
    """SDF's default inertial: 1 kg at the link origin with unit inertia."""
    urdf = sdf_to_urdf(DATA / "fourbar.sdf", actuated=["crank_joint"])
    inertial = ET.fromstring(urdf).find("link[@name='crank']/inertial")
    assert inertial.find("mass").get("value") == "1.0"
    assert inertial.find("inertia").get("ixx") == "1.0"
    assert ET.fromstring(urdf).find("link[@name='world']/inertial") is None


# ----------------------------------------------------------------------------------------------
# RSSR: a rod between two balls


@pytest.fixture(scope="module")
def rssr_urdf() -> str:
    return sdf_to_urdf(DATA / "rssr.sdf", actuated=["crank_joint"], measured_frame="rocker")


def rssr_closed_form(crank: float) -> float:
    """Rocker angle of rssr.sdf: |B(phi) - A(theta)| = |B0 - A0| with A = Rz(theta) (0.1, 0, 0),
    B = (0.3 + 0.2 sin phi, 0, 0.2 cos phi), reduced to sin phi = (0.04 - u^2 - 0.01 sin^2
    theta) / (0.4 u), u = 0.3 - 0.1 cos theta (the branch through phi = 0)."""
    u = 0.3 - 0.1 * math.cos(crank)
    return math.asin((0.04 - u**2 - 0.01 * math.sin(crank) ** 2) / (0.4 * u))


@pytest.mark.parametrize("crank", (-0.8, -0.2, 0.5, 0.95), ids=["m0.8", "m0.2", "p0.5", "p0.95"])
def test_rssr_matches_closed_form(rssr_urdf, crank):
    clm = pp.load_model_from_string(rssr_urdf)
    fk = pp.solve_forward_kinematics(clm, [crank])
    assert joint_q(clm, fk.q, "rocker_joint") == pytest.approx(rssr_closed_form(crank), abs=1e-9)


def test_rssr_rod_is_a_universal_joint(rssr_urdf):
    """The rod's tree ball is two revolutes perpendicular to the rod (the line of the two balls'
    centres): 3 passive joints for the 3 equations of the point closure, the passive closure
    Jacobian of full rank (as three revolutes it would have 4 columns of rank 3)."""
    clm = pp.load_model_from_string(rssr_urdf)
    assert clm.passive_joints == ("rod_ball_1", "rod_ball_2", "rocker_joint")
    assert [(c.name, c.type) for c in clm.closures] == [("rod_tip", "3d")]
    rod = np.array([0.2, 0.0, 0.2]) / math.hypot(0.2, 0.2)  # B0 - A0
    data = clm.model.createData()
    pin.forwardKinematics(clm.model, data, clm.q_home)
    for name in ("rod_ball_1", "rod_ball_2"):
        oMi = data.oMi[clm.model.getJointId(name)]
        np.testing.assert_allclose(oMi.translation, [0.1, 0, 0], atol=TIGHT)
        assert abs(oMi.rotation[:, 2] @ rod) < TIGHT  # the axis (local z) is perpendicular
    jac = pp.closure_jacobian(clm, clm.q_home)[:, clm.passive_idx]
    assert np.linalg.svd(jac, compute_uv=False).min() > 1e-2
    assert "rod 'rod' between 'rod_ball' and 'rod_tip'" in rssr_urdf


def test_tree_ball_is_three_intersecting_revolutes():
    """A ball in the tree: revolutes about the joint frame's x, y then z, through its origin."""
    sdf = """<sdf version="1.6"><model name="pendulum">
      <link name="base"/>
      <link name="bob"><pose>0.1 0.2 0.3 0.4 -0.2 0.9</pose></link>
      <joint name="ball" type="ball"><parent>base</parent><child>bob</child>
        <pose>0 0 0.5 0.3 0.2 0.1</pose></joint>
    </model></sdf>"""
    model = pin.buildModelFromXML(sdf_to_urdf(sdf))
    assert list(model.names)[1:] == ["ball_1", "ball_2", "ball_3"]
    oMc = pin.SE3(pin.rpy.rpyToMatrix(0.4, -0.2, 0.9), np.array([0.1, 0.2, 0.3]))
    cMj = pin.SE3(pin.rpy.rpyToMatrix(0.3, 0.2, 0.1), np.array([0.0, 0.0, 0.5]))
    oMj = oMc * cMj
    q = np.array([0.3, -0.5, 0.7])
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    turn = pin.SE3(
        pin.exp3(np.array([q[0], 0, 0]))
        @ pin.exp3(np.array([0, q[1], 0]))
        @ pin.exp3(np.array([0, 0, q[2]])),
        np.zeros(3),
    )
    expected = oMj * turn * oMj.inverse() * oMc
    got = data.oMf[model.getFrameId("bob")]
    assert np.abs(pin.log6(expected.actInv(got)).vector).max() < TIGHT


# ----------------------------------------------------------------------------------------------
# Frames, versions, gearboxes


def serial(version: str, axis: str) -> str:
    return f"""<sdf version="{version}"><model name="m">
      <link name="base"/><link name="arm"><pose>0 0 0 0 0 1.5707963267948966</pose></link>
      <joint name="j" type="revolute"><parent>base</parent><child>arm</child>
        <axis>{axis}<limit><lower>-1</lower><upper>1</upper></limit></axis></joint>
    </model></sdf>"""


AXIS_CASES = {
    "1.6-joint-frame": ("1.6", "<xyz>1 0 0</xyz>", [0, 1, 0]),
    "1.6-use_parent_model_frame": (
        "1.6",
        "<xyz>1 0 0</xyz><use_parent_model_frame>1</use_parent_model_frame>",
        [1, 0, 0],
    ),
    "1.4-model-frame": ("1.4", "<xyz>1 0 0</xyz>", [1, 0, 0]),
    "1.7-expressed_in-model": ("1.7", '<xyz expressed_in="__model__">1 0 0</xyz>', [1, 0, 0]),
    "1.7-expressed_in-link": ("1.7", '<xyz expressed_in="arm">1 0 0</xyz>', [0, 1, 0]),
}


@pytest.mark.parametrize("case", AXIS_CASES.values(), ids=AXIS_CASES.keys())
def test_axis_frame_follows_the_sdf_version(case):
    """The arm's frame is turned by 90 deg about z: x in it is y in the model. SDF 1.4 reads the
    axis in the model frame, 1.5-1.6 in the joint frame unless use_parent_model_frame, 1.7 in
    the joint frame unless expressed_in."""
    version, axis, expected = case
    model = pin.buildModelFromXML(sdf_to_urdf(serial(version, axis), actuated=["j"]))
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    np.testing.assert_allclose(data.oMi[1].rotation[:, 2], expected, atol=TIGHT)


GEARED = """<sdf version="1.6"><model name="geared">
  <link name="base"/><link name="rotor"/><link name="output"><pose>0 0 0.1 0 0 0</pose></link>
  <joint name="rotor_joint" type="revolute"><parent>base</parent><child>rotor</child>
    <axis><xyz>0 0 1</xyz></axis></joint>
  <joint name="output_joint" type="revolute"><parent>base</parent><child>output</child>
    <axis><xyz>0 0 1</xyz><limit><lower>-1</lower><upper>1</upper></limit></axis></joint>
  <joint name="gear" type="gearbox"><parent>rotor</parent><child>output</child>
    <gearbox_reference_body>base</gearbox_reference_body><gearbox_ratio>0.04</gearbox_ratio>
    <axis><xyz>0 0 1</xyz></axis><axis2><xyz>0 0 1</xyz></axis2></joint>
</model></sdf>"""


def test_gearbox_keeps_the_output_and_fixes_the_rotor():
    urdf = sdf_to_urdf(GEARED, actuated=["output_joint"])
    joints = {j.get("name"): j.get("type") for j in ET.fromstring(urdf).findall("joint")}
    assert joints == {"rotor_joint": "fixed", "output_joint": "revolute"}
    assert "gearbox 'gear' dropped; rotor 'rotor' fixed to 'base'" in urdf


def test_locked_patterns_make_joints_fixed():
    urdf = sdf_to_urdf(DATA / "welded_fourbar.sdf", locked=["rocker_*"], actuated=["crank_joint"])
    joints = {j.get("name"): j.get("type") for j in ET.fromstring(urdf).findall("joint")}
    assert joints["rocker_joint"] == joints["rocker_pin"] == "fixed"
    assert "locked (fixed): rocker_joint, rocker_pin" in urdf


# ----------------------------------------------------------------------------------------------
# Refusals


def minimal(body: str, version: str = "1.6") -> str:
    links = '<link name="a"/><link name="b"/>'
    return f'<sdf version="{version}"><model name="m">{links}{body}</model></sdf>'


REVOLUTE_AB = "<joint name='j' type='revolute'><parent>a</parent><child>b</child></joint>"
PRISMATIC_LOOP = (
    "<joint name='j' type='revolute'><parent>a</parent><child>b</child></joint>"
    "<joint name='k' type='prismatic'><parent>a</parent><child>b</child></joint>"
)
REFUSALS = {
    "urdf": ("<robot name='r'/>", {}, pp.UrdfError, "this is a URDF"),
    "no-file": ("missing.sdf", {}, pp.UrdfError, "no such file"),
    "malformed": ("<sdf version='1.6'><model>", {}, pp.UrdfError, "malformed XML"),
    "old-version": (minimal("", "1.3"), {}, pp.UrdfError, "reads SDF 1.4 and newer"),
    "screw": (
        minimal("<joint name='s' type='screw'><parent>a</parent><child>b</child></joint>"),
        {},
        pp.UrdfError,
        "joint 's' has type 'screw'; supported: ",
    ),
    "nested-model": (minimal("<model name='inner'/>"), {}, pp.UrdfError, "has a <model>"),
    "frame-attribute": (
        minimal(REVOLUTE_AB.replace("</child>", "</child><pose frame='a'>0 0 0 0 0 0</pose>")),
        {},
        pp.UrdfError,
        "frame attribute has no defined meaning",
    ),
    "disconnected": (minimal(""), {}, pp.UrdfError, "links not connected to the root 'a': b"),
    "unknown-parent": (
        minimal("<joint name='j' type='fixed'><parent>c</parent><child>b</child></joint>"),
        {},
        pp.UrdfError,
        "parent 'c' is not a link",
    ),
    "prismatic-loop": (
        minimal(PRISMATIC_LOOP),
        {},
        pp.UrdfError,
        r"joint 'k' \(prismatic\) closes a loop, and no closure type is that joint",
    ),
    "movable-in-a-rigid-body": (
        minimal(PRISMATIC_LOOP),
        {"locked": ["j"]},
        pp.UrdfError,
        "which fixed or locked joints already hold together: it can never move; lock it too",
    ),
    "stronger-closure": (
        minimal(REVOLUTE_AB),
        {"closure_types": {"j": "6d"}},
        pp.InvalidValueError,
        "one of revolute, 3d",
    ),
    "unknown-closure-type": (
        minimal(REVOLUTE_AB),
        {"closure_types": {"j": "weld"}},
        pp.UnknownNameError,
        "unknown closure type 'weld'",
    ),
    "locked-pattern": (minimal(REVOLUTE_AB), {"locked": ["x*"]}, pp.UnknownNameError, "'x\\*'"),
    "actuated-unknown": (minimal(REVOLUTE_AB), {"actuated": ["q"]}, pp.UnknownNameError, "'q'"),
    "actuated-unlimited": (
        minimal(REVOLUTE_AB),
        {"actuated": ["j"]},
        pp.UrdfError,
        "actuated joint 'j' has no finite <limit>",
    ),
    "actuated-loop": (
        minimal(PRISMATIC_LOOP.replace("prismatic", "revolute")),
        {"actuated": ["k"]},
        pp.UrdfError,
        "actuated joint 'k' closes a loop",
    ),
    "measured-frame": (
        minimal(REVOLUTE_AB),
        {"measured_frame": "c"},
        pp.UnknownNameError,
        "unknown link \\(measured frame\\) 'c'",
    ),
    "names-as-a-string": (
        minimal(REVOLUTE_AB),
        {"actuated": "j"},
        pp.InvalidValueError,
        "actuated = 'j' is invalid; expected a sequence of names",
    ),
    "two-models": (
        "<sdf version='1.6'><model name='x'><link name='a'/></model>"
        "<model name='y'><link name='a'/></model></sdf>",
        {},
        pp.UrdfError,
        r"2 models \(x, y\); give model_name",
    ),
}


@pytest.mark.parametrize("case", REFUSALS.values(), ids=REFUSALS.keys())
def test_refusals(case):
    sdf, kwargs, error, message = case
    with pytest.raises(error, match=message):
        sdf_to_urdf(sdf, **kwargs)


def test_weaker_closure_type_is_honoured():
    """A revolute loop joint given as a point closure."""
    sdf = minimal(PRISMATIC_LOOP.replace("prismatic", "revolute"))
    urdf = sdf_to_urdf(sdf, closure_types={"k": "3d"})
    assert ET.fromstring(urdf).find("loop_closure").get("type") == "3d"


# ----------------------------------------------------------------------------------------------
# Cassie

CASSIE = locate_example_robot("cassie_description/robots/cassie.sdf")
#: The five motors of a leg, as the SDF's gearbox outputs (the joints its gearboxes drive): the
#: motor encoders of the real robot read them (through the gear ratio).
MOTORS = ("roll-op", "yaw-op", "pitch-op", "knee-op", "foot-op")
#: The springs, rigid here: the knee spring (knee-shin-joint, with the leaf's own joints) and the
#: heel spring (tarsus-spring-joint). The real robot measures their deflections with encoders.
SPRINGS = ("knee-shin-joint", "knee-spring-joint", "shin-spring-joint", "tarsus-spring-joint")
LEFT_FOOT_LOOP = ("foot-op", "tarsus-crank-joint", "crank-rod-joint", "plantar-foot-joint")


def cassie_urdf(legs=("left",), lock_foot: bool = False) -> str:
    """The rigid-spring Cassie: the achilles rod's heel end as a ball (its closure ``3d``: the
    SDF's hinge there, 4.3 deg out of the leg's plane, locks the knee), the other legs locked."""
    locked = [f"{leg}-{j}" for leg in legs for j in SPRINGS]
    locked += [f"{other}-*" for other in ("left", "right") if other not in legs]
    motors = MOTORS[:4] if lock_foot else MOTORS
    locked += [f"left-{j}" for j in LEFT_FOOT_LOOP] if lock_foot else []
    return sdf_to_urdf(
        CASSIE,
        actuated=[f"{leg}-{m}" for leg in legs for m in motors],
        locked=locked,
        measured_frame="left-foot",
        closure_types={f"{leg}-achilles-spring-joint": "3d" for leg in legs},
    )


def test_cassie_loads_and_both_legs_move():
    """Both legs: 4 point closures (achilles, plantar), 10 passive joints, every motor free (the
    closure Jacobian has full row rank on the passive joints). ``prune=False``: the right leg
    cannot move the measured left foot, and would be held by default."""
    clm = pp.load_model_from_string(cassie_urdf(("left", "right")), prune=False)
    assert sorted((c.name, c.type) for c in clm.closures) == [
        (f"{leg}-{j}", "3d")
        for leg in ("left", "right")
        for j in ("achilles-spring-joint", "plantar-foot-joint")
    ]
    assert len(clm.actuated_joints) == 10 and len(clm.passive_joints) == 10
    assert np.abs(pp.closure_residual(clm, clm.q_home)).max() < TIGHT
    jac = pp.closure_jacobian(clm, clm.q_home)
    # the passive columns span what the closure can be moved by: any motor motion is absorbed
    assert np.linalg.matrix_rank(jac[:, clm.passive_idx]) == np.linalg.matrix_rank(jac) == 10


def test_cassie_sdf_heel_hinge_locks_the_knee():
    """As written (the achilles rod's heel end a hinge whose axis leaves the leg's plane by 4.3
    deg), the rigid-spring leg cannot bend its knee: the knee motor is no direction of the
    closure's null space. The real rod ends are ball joints (and the MuJoCo model of
    osudrl/cassie-mujoco-sim closes this loop with a point ``connect``)."""
    urdf = sdf_to_urdf(
        CASSIE,
        actuated=[f"left-{m}" for m in MOTORS],
        locked=[f"left-{j}" for j in SPRINGS] + ["right-*"],
        measured_frame="left-foot",
        closure_types={"left-achilles-spring-joint": "revolute"},  # the SDF's own: a hinge
    )
    clm = pp.load_model_from_string(urdf)
    types = {c.name: c.type for c in clm.closures}
    assert types == {"left-achilles-spring-joint": "revolute", "left-plantar-foot-joint": "3d"}
    jac = pp.closure_jacobian(clm, clm.q_home)
    _, sv, Vt = np.linalg.svd(jac)
    null = Vt[int(np.sum(sv > 1e-9 * sv[0])) :]
    knee = clm.model.idx_vs[clm.model.getJointId("left-knee-op")]
    assert np.linalg.norm(null[:, knee]) < 1e-12


def _rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    def rot(axis: int, a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        i, j = (axis + 1) % 3, (axis + 2) % 3  # cyclic: the plane the turn acts in
        m = np.eye(3)
        m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
        return m

    return rot(2, yaw) @ rot(1, pitch) @ rot(0, roll)


def _homogeneous(pose_text: str) -> np.ndarray:
    x = [float(v) for v in pose_text.split()]
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = _rpy(*x[3:]), x[:3]
    return out


def _screw(axis: np.ndarray, point: np.ndarray, angle: float) -> np.ndarray:
    """4x4 turn by ``angle`` about the line through ``point`` along unit ``axis`` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, (np.eye(3) - rot) @ point
    return out


class IndependentLeg:
    """Cassie's left leg from the SDF text alone: every pose composed here with numpy.

    Every joint used has no <pose> (its frame is its child link's) and its axis in the parent
    model frame (use_parent_model_frame), as checked on reading; a joint turn is then a screw
    about that axis through the child link's origin at home. The loops close on distances: the
    achilles rod between its balls, and the plantar rod (a hinge on the crank, a ball on the foot,
    every axis parallel) between its hinge and its ball.
    """

    def __init__(self, path: Path):
        model = ET.parse(path).getroot().find("model")
        self.links = {
            el.get("name"): _homogeneous(el.findtext("pose")) for el in model.iter("link")
        }
        self.joints = {el.get("name"): el for el in model.iter("joint")}

    def screw(self, joint: str, angle: float) -> np.ndarray:
        el = self.joints[f"left-{joint}"]
        assert el.find("pose") is None and el.findtext("axis/use_parent_model_frame") == "1"
        axis = np.array([float(v) for v in el.findtext("axis/xyz").split()])
        origin = self.links[el.findtext("child")][:3, 3]
        return _screw(axis / np.linalg.norm(axis), origin, angle)

    def point(self, joint: str) -> np.ndarray:
        """Home position of a loop joint (its pose is in its child link's frame)."""
        el = self.joints[f"left-{joint}"]
        return (self.links[el.findtext("child")] @ _homogeneous(el.findtext("pose")))[:, 3]

    def poses(self, motors, tarsus: float, crank: float) -> dict[str, np.ndarray]:
        roll, yaw, pitch, knee, foot = motors
        g = {"hip-pitch": self.screw("roll-op", roll) @ self.screw("yaw-op", yaw)}
        g["hip-pitch"] = g["hip-pitch"] @ self.screw("pitch-op", pitch)
        g["knee"] = g["hip-pitch"] @ self.screw("knee-op", knee)  # the shin is rigid with it
        g["tarsus"] = g["knee"] @ self.screw("shin-tarsus-joint", tarsus)
        g["foot"] = g["tarsus"] @ self.screw("foot-op", foot)
        g["crank"] = g["tarsus"] @ self.screw("tarsus-crank-joint", crank)
        return g

    def achilles_gap(self, motors, tarsus: float) -> float:
        """Rod length at these joints minus its length at home [m]: hip ball to heel ball."""
        ball = self.links["left-achilles-rod"][:, 3]  # pitch-rod-joint: at the rod's origin
        heel = self.point("achilles-spring-joint")  # on the heel spring, rigid with the tarsus
        g = self.poses(motors, tarsus, 0.0)
        length = np.linalg.norm(g["tarsus"] @ heel - g["hip-pitch"] @ ball)
        return float(length - np.linalg.norm(heel - ball))

    def plantar_gap(self, motors, tarsus: float, crank: float) -> float:
        hinge = self.links["left-plantar-rod"][:, 3]  # crank-rod-joint: at the rod's origin
        ball = self.point("plantar-foot-joint")  # on the foot
        g = self.poses(motors, tarsus, crank)
        return float(
            np.linalg.norm(g["foot"] @ ball - g["crank"] @ hinge) - np.linalg.norm(ball - hinge)
        )


def roots(f, lower: float, upper: float, n: int = 400) -> list[float]:
    """Every root of a scalar function on [lower, upper] that a grid of n points brackets."""
    grid = np.linspace(lower, upper, n)
    values = [f(x) for x in grid]
    return [
        scipy.optimize.brentq(f, a, b, xtol=1e-15)
        for a, b, fa, fb in zip(grid[:-1], grid[1:], values[:-1], values[1:], strict=True)
        if fa * fb < 0
    ]


@pytest.fixture(scope="module")
def cassie_leg():
    """The left leg and an assembled start with the foot at -0.7 rad, inside its limits
    [-2.44, -0.61]: the file's pose (the home) puts the foot at 0, outside them and 1 deg from
    the flat pose of the foot's parallelogram (crank 55 mm, rod 350 mm), where its two assembly
    modes meet. The walk there closes the loops every 0.01 rad (pp.solve_closure: forward
    kinematics refuses actuators outside their limits) and stays on the parallelogram branch:
    each guess turns the crank with the foot, as the parallelogram does. (Without that, a guess
    between the branches where they meet, past the flat pose, may close on either: measured at
    foot -0.03, the Python solver's chord steps kept the parallelogram, whose reduced determinant
    changes sign through the flat pose, and the compiled solver's fresh factors the crossed
    branch, with the guess's sign.)"""
    clm = pp.load_model_from_string(cassie_urdf())
    q = clm.q_home.copy()
    foot = clm.model.idx_qs[clm.model.getJointId("left-foot-op")]
    crank = clm.model.idx_qs[clm.model.getJointId("left-tarsus-crank-joint")]
    for value in np.linspace(0.0, -0.7, 71)[1:]:
        q[crank] += value - q[foot]
        q[foot] = value
        q = pp.solve_closure(clm, q).q
    return clm, q


def walk(clm: pp.ClosedLoopModel, start: np.ndarray, motors) -> pp.ForwardKinematics:
    """Forward kinematics along the straight path from ``start``'s motors, 10 warm-started steps
    as along a trajectory: one direct Newton from the start may land on the foot's crossed
    branch (it then raises AssemblyModeError, as documented)."""
    fk = pp.solve_forward_kinematics(clm, start[clm.actuated_idx], start)
    for s in np.linspace(0.0, 1.0, 11)[1:]:
        target = (1 - s) * start[clm.actuated_idx] + s * np.asarray(motors)
        fk = pp.solve_forward_kinematics(clm, target, fk.q)
    return fk


def random_motors(clm: pp.ClosedLoopModel, n: int, seed: int) -> np.ndarray:
    """(n, n_act) motors drawn uniformly in the middle 80 % of their ranges (seeded)."""
    lim = clm.actuator_limits
    return lim[:, 0] + (lim[:, 1] - lim[:, 0]) * np.random.default_rng(seed).uniform(
        0.1, 0.9, (n, len(lim))
    )


MOTOR_TARGETS = {
    "knee-bent": (0.1, -0.1, 0.3, -0.8, -1.0),
    "deep": (-0.15, 0.2, 0.9, -1.4, -1.6),
    "extended": (0.25, 0.05, -0.5, -0.3, -2.2),
}


@pytest.mark.parametrize("motors", MOTOR_TARGETS.values(), ids=MOTOR_TARGETS.keys())
def test_cassie_leg_forward_kinematics_is_independently_confirmed(cassie_leg, motors):
    """The five motors -> the tarsus (the real robot's tarsus encoder reads it), the foot crank
    and the foot's pose. Independent: the one tarsus root of the achilles rod's length over the
    tarsus's SDF limits, the one crank root of the plantar rod's length within the crank's SDF
    limits (the parallelogram; the other root, the crossed one, is outside them), the foot by
    composing the SDF's poses."""
    clm, start = cassie_leg
    fk = walk(clm, start, motors)
    leg = IndependentLeg(CASSIE)
    (tarsus,) = roots(lambda t: leg.achilles_gap(motors, t), -0.13963, 1.95477)
    cranks = roots(lambda c: leg.plantar_gap(motors, tarsus, c), -math.pi, math.pi)
    (crank,) = [c for c in cranks if -2.4435 <= c <= -0.6109]
    assert len(cranks) == 2
    assert joint_q(clm, fk.q, "left-shin-tarsus-joint") == pytest.approx(tarsus, abs=ANGLE_TOL)
    assert joint_q(clm, fk.q, "left-tarsus-crank-joint") == pytest.approx(crank, abs=ANGLE_TOL)
    foot = leg.poses(motors, tarsus, crank)["foot"] @ leg.links["left-foot"]
    pelvis_M_foot = np.linalg.solve(leg.links["pelvis"], foot)  # prru_pin's base is the pelvis
    np.testing.assert_allclose(fk.oMplatform.homogeneous, pelvis_M_foot, atol=POSITION_TOL)


def test_cassie_achilles_identifiability_study_runs():
    """The left leg's achilles loop (the foot's parallelogram locked: a square closure system):
    the complete error model (54), the analytic minimal set and the numerical rank over 40 poses
    (30), which the analytic set must not undercount."""
    clm = pp.load_model_from_string(cassie_urdf(lock_foot=True))
    em = pp.build_error_model(clm)
    qs = np.array([walk(clm, clm.q_home, motors).q for motors in random_motors(clm, 40, 0)])
    study = rank_study(em, qs, pp.minimal_parameters(em))
    assert em.n == 54  # 7 joints x 6, 3 + 3 for the ball's centre in each body, 6 for the foot
    # 30: sigma_30 / sigma_1 = 3e-7, sigma_31 / sigma_1 = 1.5e-12 (also with the loops closed to
    # 1e-14: a real, nearly null direction, not solver noise), sigma_32 at rounding (4e-16)
    assert study.numeric_rank == 30
    assert study.gap_decades > 4
    assert study.n_analytic >= study.numeric_rank


def test_cassie_leg_identifiability_study_runs(cassie_leg):
    """The whole left leg: the foot's parallelogram makes the closure system redundant (6
    equations, 5 passive joints; its out-of-plane row), so the error model keeps the components
    that leave the loops assemblable; the study runs over 40 poses on the parallelogram branch and
    its rank decision is clear-cut."""
    clm, start = cassie_leg
    em = pp.build_error_model(clm)
    qs = np.array([walk(clm, start, motors).q for motors in random_motors(clm, 40, 1)])
    study = rank_study(em, qs, pp.minimal_parameters(em))
    assert study.gap_decades > 4
    assert study.n_analytic >= study.numeric_rank


def test_cassie_notes_say_what_was_done():
    urdf = cassie_urdf()
    assert re.search(r"gearbox 'left-knee-joint' dropped; rotor 'left-knee-reference' fixed", urdf)
    assert "rod 'left-achilles-rod' between 'left-pitch-rod-joint' and" in urdf
    assert "loop joint 'left-plantar-foot-joint' -> <loop_closure type='3d'>" in urdf


def test_load_model_reads_an_sdf_file():
    """``pp.load_model`` on an ``.sdf`` path is sdf_to_urdf then load_model_from_string."""
    locked = [f"left-{j}" for j in SPRINGS] + ["right-*"]
    clm = pp.load_model(
        CASSIE,
        actuated=[f"left-{m}" for m in MOTORS],
        locked=locked,
        measured_frame="left-foot",
        closures={"left-achilles-spring-joint": "3d"},
    )
    reference = pp.load_model_from_string(cassie_urdf())
    assert clm.actuated_joints == reference.actuated_joints
    assert [(c.name, c.type) for c in clm.closures] == [
        (c.name, c.type) for c in reference.closures
    ]
    np.testing.assert_array_equal(clm.q_home, reference.q_home)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"actuated": ["limb1_p"]}, r"^actuated = 'given for a URDF' is invalid"),
        ({"ik_task": ["z"], "root_link": "base"}, r"^ik_task, root_link = "),
    ],
    ids=["actuated", "ik-task-root"],
)
def test_load_model_refuses_sdf_options_for_a_urdf(kwargs, match):
    with pytest.raises(pp.InvalidValueError, match=match):
        pp.load_model(pp.locate_urdf(), **kwargs)
