"""Tests of :mod:`prru_pin.formats.mjcf`: MJCF equalities between sites, and MJCF models as URDF.

The converted models are checked against MuJoCo's own kinematics: stored in
``tests/data/mjcf/mujoco_reference.json`` (its README gives the script), and live where the
``mujoco`` package is installed.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from prru_pin.calibration import calibrate, simulate
from prru_pin.cli import main
from prru_pin.exceptions import UrdfError
from prru_pin.formats.mjcf import SiteEquality, is_mjcf, mjcf_to_urdf, site_equalities
from prru_pin.formats.urdf import write_urdf
from prru_pin.kinematics import solve_forward_kinematics
from prru_pin.loading import load_model
from prru_pin.measures import NOISE_POSITION

DATA = Path(__file__).parent / "data" / "onshape"
MJCF = Path(__file__).parent / "data" / "mjcf"
REFERENCE = json.loads((MJCF / "mujoco_reference.json").read_text(encoding="utf-8"))
#: MuJoCo and Pinocchio compose the same poses in another order: 6e-16 measured; the smallest
#: offset in the two files is 1e-3 m, so a misplaced frame or joint is far above this.
SAME_POSE = 1e-12

MODEL = """<mujoco model="t">
  <worldbody><body name="a"><site name="s1"/><site name="s2"/></body></worldbody>
  <equality>
    <connect site1="s1" site2="s2" name="ball"/>
    <connect body1="a" anchor="0 0 0"/>
    <joint joint1="j1" joint2="j2" polycoef="0 1 0 0 0"/>
  </equality>
  <equality>
    <weld site1="s2" site2="s1" solref="0.002 1"/>
  </equality>
</mujoco>
"""


def test_site_equalities_in_file_order():
    assert site_equalities(MODEL) == (
        SiteEquality("connect", "s1", "s2", "ball"),
        SiteEquality("weld", "s2", "s1", None),
    )  # the body-based connect and the joint coupling name no site pair


def test_sites_are_unordered():
    connect, weld = site_equalities(MODEL)
    assert connect.sites == weld.sites == frozenset({"s1", "s2"})


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("rusr_ball.xml", [("connect", "closing_s_1", "closing_s_2")]),
        (
            "rusr_hinge.xml",
            [
                ("connect", "closing_d_1", "closing_d_2"),
                ("connect", "closing_d_1_z", "closing_d_2_z"),
            ],
        ),
        ("rusr_weld.xml", [("weld", "closing_c_1", "closing_c_2")]),
    ],
    ids=["ball", "hinge", "weld"],
)
def test_exported_files(name, expected):
    text = (DATA / name).read_text(encoding="utf-8")
    assert [(e.kind, e.site1, e.site2) for e in site_equalities(text)] == expected


@pytest.mark.parametrize(
    ("xml", "match"),
    [
        ("<mujoco><equality>", "MJCF is not well-formed XML"),
        ("<robot/>", r"root element is <robot>; an MJCF model's is <mujoco>"),
        (
            '<mujoco><equality><weld site1="a" body2="b"/></equality></mujoco>',
            r'<weld site1="a" body2="b"> names one site; MuJoCo needs site1 and site2',
        ),
    ],
    ids=["malformed", "not-mujoco", "one-site"],
)
def test_refused(xml, match):
    with pytest.raises(UrdfError, match=match) as info:
        site_equalities(xml, source="model.xml")
    assert info.value.source == "model.xml"


# ----------------------------------------------------------------------------------------------
# Whole MJCF models


def _tree(path: Path) -> pin.Model:
    """Pinocchio's model of the converted URDF (the tree only, nothing held)."""
    return pin.buildModelFromXML(mjcf_to_urdf(path))


def _same(aMb: pin.SE3, cMd: pin.SE3) -> bool:
    return bool(np.abs(aMb.homogeneous - cMd.homogeneous).max() < SAME_POSE)


def _configuration(model: pin.Model, values: dict[str, float]) -> np.ndarray:
    """(nq,) the configuration with the named joints at ``values`` [rad or m], the rest at 0;
    a URDF continuous joint holds (cos, sin)."""
    q = pin.neutral(model)
    for name, value in values.items():
        j = model.getJointId(name)
        i = model.idx_qs[j]
        if model.nqs[j] == 2:
            q[i : i + 2] = math.cos(value), math.sin(value)
        else:
            q[i] = value
    return q


@pytest.mark.parametrize("name", ["robotiq_2f85", "sixbar"], ids=["2f85", "sixbar"])
def test_tree_matches_mujoco(name):
    reference = REFERENCE[name]
    model = _tree(MJCF / f"{name}.xml")
    data = model.createData()
    for sample in reference["samples"]:
        values = dict(zip(reference["joints"], sample["qpos"], strict=True))
        pin.framesForwardKinematics(model, data, _configuration(model, values))
        for frame, pose in sample["frames"].items():
            oMf = data.oMf[model.getFrameId(frame)]
            assert np.allclose(oMf.translation, pose[:3], rtol=0, atol=SAME_POSE), frame
            assert np.allclose(oMf.rotation.ravel(), pose[3:], rtol=0, atol=SAME_POSE), frame


@pytest.mark.parametrize("name", ["robotiq_2f85", "sixbar"], ids=["2f85", "sixbar"])
def test_connect_anchors_match_mujoco(name):
    """Each body-based connect's frames sit at MuJoCo's anchors (Pinocchio 4.1's own connect
    constraint puts the 2F-85's in the follower's joint frame, 19 mm off)."""
    model = _tree(MJCF / f"{name}.xml")
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    connects = REFERENCE[name]["connects"]
    assert connects  # both files have body-based connects
    for connect in connects:
        for side, body, anchor in (("a", "body1", "anchor1"), ("b", "body2", "anchor2")):
            oMbody = data.oMf[model.getFrameId(connect[body])]
            oMframe = data.oMf[model.getFrameId(f"connect{connect['index']}_{side}")]
            point = (oMbody.inverse() * oMframe).translation
            assert np.allclose(point, connect[anchor], rtol=0, atol=SAME_POSE)


def _rotate_y(angle: float, x: float, z: float) -> np.ndarray:
    """(2,) the x-z point (x, z) turned by ``angle`` [rad] about +y."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * x + s * z, -s * x + c * z])


def test_sixbar_fk_closes_its_loops():
    """The six-bar's FK against its plane geometry (the file's first comment), written
    independently of MJCF, URDF and Pinocchio: the welded points and angles, and the pin."""
    clm = load_model(MJCF / "sixbar.xml", measured_frame="tool")
    assert clm.actuated_joints == ("crank_joint",)
    assert sorted(c.name for c in clm.closures) == ["connect2", "pin_b"]
    for crank in (-0.6, -0.2, 0.3, 0.7):
        fk = solve_forward_kinematics(clm, [crank])
        a = {n: fk.q[clm.model.idx_qs[clm.model.getJointId(n)]] for n in clm.model.names[1:]}
        corner_a = _rotate_y(a["crank_joint"], 0.1, 0.0)
        coupler = a["crank_joint"] + a["coupler_joint"]
        b_coupler = corner_a + _rotate_y(coupler, 0.0, 0.3)
        b_rocker = np.array([0.4, 0.0]) + _rotate_y(a["rocker_joint"], -0.3, 0.3)
        hinge_f = np.array([-0.2, 0.45]) + _rotate_y(a["rocker2_joint"], 0.0, -0.2)
        q_link = hinge_f + _rotate_y(a["rocker2_joint"] + a["link2_joint"], 0.2, 0.0)
        q_coupler = corner_a + _rotate_y(coupler, -0.1, 0.25)
        # 1e-9 [m, rad]: FK closes the loops to 1e-10 (its default tolerance) in a 0.5 m mechanism
        assert np.abs(b_coupler - b_rocker).max() < 1e-9
        assert abs(coupler - a["rocker_joint"] - a["tip_joint"]) < 1e-9  # the weld's angle
        assert np.abs(q_link - q_coupler).max() < 1e-9
        assert abs(crank - a["crank_joint"]) < 1e-12


def test_gripper_loads_with_its_declarations():
    urdf = mjcf_to_urdf(MJCF / "robotiq_2f85.xml")
    # the tendon actuator drives both drivers; the joint coupling is listed, not modelled
    assert "actuated joints (<actuator>): ['right_driver_joint', 'left_driver_joint']" in urdf
    assert "equalities that close no loop, not modelled: ['<joint joint1=" in urdf
    assert urdf.count("<loop_closure") == 2
    clm = load_model(
        MJCF / "robotiq_2f85.xml", measured_frame="right_pad", locked=["right_follower_joint"]
    )
    assert clm.actuated_joints == ("right_driver_joint",)
    assert clm.passive_joints == ("right_coupler_joint", "right_spring_link_joint")
    assert [c.name for c in clm.closures] == ["connect1"]  # the left finger does not move it
    fk = solve_forward_kinematics(clm, [0.4])
    assert fk.closure_residual < 1e-10  # FK's default tolerance


def test_sixbar_calibrates_and_exports(tmp_path):
    """The converted model goes through the whole pipeline: a simulated calibration fits to the
    noise, and the calibrated URDF reloads with its closures and actuator."""
    clm = load_model(MJCF / "sixbar.xml", measured_frame="tool")
    result = calibrate(clm, simulate(clm, 60, seed=0).measurements)
    assert result.fit.converged
    # a fit at the noise leaves about the noise per axis (0.95x measured); the simulated
    # placement errors it must remove are 1 mm, 100x the noise
    assert result.rms_position < 1.5 * NOISE_POSITION
    back = load_model(write_urdf(result.model, tmp_path / "calibrated.urdf"), measured_frame="tool")
    assert [c.name for c in back.closures] == [c.name for c in clm.closures]
    assert back.actuated_joints == ("crank_joint",)


SLIDER_CRANK = """<mujoco model="slider_crank">
  <compiler angle="radian"/>
  <worldbody>
    <body name="crank">
      <joint name="crank_joint" axis="0 1 0" range="-1 1"/>
      <body name="rod" pos="0.1 0 0">
        <joint name="rod_joint" axis="0 1 0"/>
      </body>
    </body>
    <body name="slider" pos="0.1 0 0.3">
      <joint name="slide_joint" type="slide" axis="0 0 1"/>
      <site name="tool" pos="0 0 0.05"/>
    </body>
  </worldbody>
  <equality><connect body1="rod" body2="slider" anchor="0 0 0.3"/></equality>
  <actuator><motor joint="crank_joint"/></actuator>
</mujoco>
"""


def test_slider_crank_with_an_unlimited_slide(tmp_path):
    """A slide without range in a loop: the tool's height against the slider-crank's closed
    form (crank 0.1 m, rod 0.3 m, the slide's line through the crank's tip at home)."""
    path = tmp_path / "slider.xml"
    path.write_text(SLIDER_CRANK, encoding="utf-8")
    clm = load_model(path, measured_frame="tool")
    for crank in (-0.5, 0.2, 0.5):
        tip_x, tip_z = 0.1 * math.cos(crank), -0.1 * math.sin(crank)
        slider_z = tip_z + math.sqrt(0.3**2 - (0.1 - tip_x) ** 2)
        position = solve_forward_kinematics(clm, [crank]).oMplatform.translation
        # 1e-9 m: FK closes the loop to 1e-10 (its default tolerance)
        assert np.allclose(position, [0.1, 0.0, slider_z + 0.05], rtol=0, atol=1e-9)


WELDS = """<mujoco model="welds">
  <compiler angle="radian"/>
  <worldbody>
    <body name="a" pos="0.1 0.2 0.3">
      <joint name="ja" axis="0 1 0"/>
      <inertial mass="1" pos="0 0 0" diaginertia="1 1 1"/>
      <body name="b" pos="0.3 0 0.1" euler="0.2 0.1 0">
        <joint name="jb" axis="1 0 0"/>
        <inertial mass="1" pos="0 0 0" diaginertia="1 1 1"/>
      </body>
    </body>
    <body name="c" pos="-0.2 0.1 0.4">
      <joint name="jc" axis="0 0 1"/>
      <inertial mass="1" pos="0 0 0" diaginertia="1 1 1"/>
    </body>
  </worldbody>
  <equality>
    <weld name="w1" body1="b" body2="c" relpose="0.05 0.1 -0.2 0.9 0.1 0.3 0.2"
        anchor="0.02 -0.03 0.04"/>
    <weld name="w2" body1="b" anchor="0.01 0.02 0.03"/>
    <weld name="w3" body1="c" body2="b" relpose="0.1 0 0 0 0 0 0" anchor="0.1 0.2 0"/>
  </equality>
</mujoco>
"""


def test_weld_frames(tmp_path):
    """relpose places body1's frame (position: the point it holds; rotation: body2's
    orientation), a zero quaternion or none means the file's pose; one body: to the world."""
    path = tmp_path / "welds.xml"
    path.write_text(WELDS, encoding="utf-8")
    model = _tree(path)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))

    def relative(a: str, b: str) -> pin.SE3:
        return data.oMf[model.getFrameId(a)].inverse() * data.oMf[model.getFrameId(b)]

    relpose = pin.SE3(
        pin.Quaternion(0.9, 0.1, 0.3, 0.2).normalized().matrix(), np.array([0.05, 0.1, -0.2])
    )
    assert _same(relative("b", "w1_a"), relpose)
    assert np.allclose(relative("c", "w1_b").translation, [0.02, -0.03, 0.04], atol=SAME_POSE)
    assert np.allclose(relative("world", "w2_b").translation, [0.01, 0.02, 0.03], atol=SAME_POSE)
    for weld in ("w2", "w3"):  # the file's pose: the two frames coincide at home
        assert _same(relative(f"{weld}_a", f"{weld}_b"), pin.SE3.Identity())


SPLIT = """<mujoco model="split">
  <compiler angle="radian"/>
  <worldbody>
    <body name="b" pos="0.1 0 0.2" euler="0 0.3 0">
      <joint name="h" type="hinge" axis="0 0 1" pos="0.05 0 0"/>
      <joint name="s" type="slide" axis="1 0 0"/>
      <site name="tip" pos="0.2 0 0"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_body_with_two_joints(tmp_path):
    """MuJoCo's motion of a body with a hinge off its origin then a slide: the body's pose, then
    each joint in the body's frame, in file order (checked with MuJoCo 4.2)."""
    path = tmp_path / "split.xml"
    path.write_text(SPLIT, encoding="utf-8")
    urdf = mjcf_to_urdf(path)
    assert "body 'b' has 2 joints: nested bodies ['b_h'] added" in urdf
    model = pin.buildModelFromXML(urdf)
    data = model.createData()
    pin.framesForwardKinematics(model, data, _configuration(model, {"h": 0.4, "s": 0.07}))

    def shift(*p: float) -> pin.SE3:
        return pin.SE3(np.eye(3), np.array(p))

    oMbody = pin.SE3(pin.utils.rotate("y", 0.3), np.array([0.1, 0.0, 0.2]))
    hinge = (
        shift(0.05, 0, 0) * pin.SE3(pin.utils.rotate("z", 0.4), np.zeros(3)) * shift(-0.05, 0, 0)
    )
    expected = oMbody * hinge * shift(0.07, 0, 0) * shift(0.2, 0, 0)
    assert _same(data.oMf[model.getFrameId("tip")], expected)


@pytest.mark.parametrize(
    "argv",
    [
        ["--mjcf", MJCF / "sixbar.xml"],
        ["--urdf", MJCF / "sixbar.xml"],
    ],
    ids=["mjcf-alone", "urdf"],
)
def test_cli_loads_the_mjcf(argv, capsys):
    assert main(["fk", "0.3", *map(str, argv), "--measured-frame", "tool"]) == 0
    out = capsys.readouterr().out
    assert "crank_joint" in out and "rocker2_joint" in out  # the six-bar, not the 3-PRRU
    assert "limb1_p" not in out


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('<?xml version="1.0"?>\n<!-- a\nmodel -->\n<mujoco model="m"/>', True),
        ("<mujoco>", True),
        ('<robot name="r"/>', False),
        ("<mujocoX/>", False),
    ],
    ids=["declaration-comment", "bare", "urdf", "other-tag"],
)
def test_is_mjcf(tmp_path, text, expected):
    path = tmp_path / "model.xml"
    path.write_text(text, encoding="utf-8")
    assert is_mjcf(path) is expected


def test_is_mjcf_missing_file(tmp_path):
    assert is_mjcf(tmp_path / "none.xml") is False


def _mjcf(body: str, extra: str = "") -> str:
    return f'<mujoco model="m"><worldbody>{body}</worldbody>{extra}</mujoco>'


HINGE = '<body name="a"><joint name="j"/></body>'


@pytest.mark.parametrize(
    ("xml", "match"),
    [
        (
            _mjcf('<body name="a"><joint name="ball1" type="ball"/></body>'),
            r"joint 'ball1' is a ball joint; prru_pin reads hinge and slide joints only",
        ),
        (
            _mjcf('<body name="a"><joint name="f" type="free"/></body>'),
            r"joint 'f' is a free joint",
        ),
        (_mjcf('<body name="a"><freejoint name="root"/></body>'), r"joint 'root' is a free"),
        (_mjcf(HINGE, '<include file="x.xml"/>'), r"<include> is not read"),
        (_mjcf(""), r"no <worldbody> with a <body>"),
        (
            _mjcf(HINGE, '<equality><weld site1="s" body2="a"/></equality>'),
            r"names one site or no body1",
        ),
        (
            _mjcf(HINGE, '<equality><connect body1="a" anchor="0 0"/></equality>'),
            r"<connect name=None anchor='0 0'>: expected 3 numbers",
        ),
        (
            _mjcf(HINGE, '<equality><connect body1="nobody"/></equality>'),
            r"<connect> 'connect1': no body 'nobody'",
        ),
        (
            _mjcf(HINGE, '<equality><weld site1="s1" site2="s2"/></equality>'),
            r"<weld> 'weld1': no site 's1'",
        ),
        (_mjcf('<body name="a"><joint name="j" class="c"/></body>'), r"class 'c' is not defined"),
        (_mjcf('<body name="a"><joint name="j" ref="0.1"/></body>'), r"ref='0.1'; 0 only"),
        (_mjcf('<body name="a"><joint name="j" axis="0 0 0"/></body>'), r"'j' has a zero axis"),
        (
            _mjcf('<body name="a"><joint name="j" range="0.5"/></body>'),
            r"<joint name='j' range='0.5'>: expected 2 numbers",
        ),
        (
            _mjcf(HINGE, '<actuator><motor joint="k"/></actuator>'),
            r"an actuator drives 'k', which is no joint; joints: \['j'\]",
        ),
        (
            '<mujoco model="m"><compiler eulerseq="xyq"/><worldbody>'
            '<body name="a" euler="1 2 3"><joint name="j"/></body></worldbody></mujoco>',
            r"Pinocchio's MJCF parser failed: .*euler sequence is wrong",
        ),
    ],
    ids=[
        "ball",
        "free",
        "freejoint",
        "include",
        "no-body",
        "one-site",
        "anchor",
        "unknown-body",
        "unknown-site",
        "unknown-class",
        "ref",
        "zero-axis",
        "short-range",
        "actuator",
        "pinocchio",
    ],
)
def test_mjcf_refused(tmp_path, xml, match):
    path = tmp_path / "model.xml"
    path.write_text(xml, encoding="utf-8")
    with pytest.raises(UrdfError, match=match) as info:
        mjcf_to_urdf(path)
    assert info.value.source == str(path)


# ----------------------------------------------------------------------------------------------
# Against MuJoCo itself (where the mujoco package installs)


@pytest.mark.parametrize(
    ("name", "measured", "locked", "actuators"),
    [
        ("sixbar", "tool", [], [-0.6, -0.2, 0.3, 0.7]),
        ("robotiq_2f85", "right_pad", ["right_follower_joint"], [0.1, 0.4, 0.75]),
    ],
    ids=["sixbar", "2f85"],
)
def test_fk_satisfies_mujoco_equalities(name, measured, locked, actuators):
    """At our FK solutions, MuJoCo's own constraint violations (``efc_pos`` of the connect and
    weld rows) vanish and MuJoCo puts the measured frame where our FK does."""
    mujoco = pytest.importorskip("mujoco", reason="MuJoCo checks the FK (pip install mujoco)")
    path = str(MJCF / f"{name}.xml")
    clm = load_model(path, measured_frame=measured, locked=locked)
    mj_model = mujoco.MjModel.from_xml_path(path)
    mj_data = mujoco.MjData(mj_model)
    loops = (int(mujoco.mjtEq.mjEQ_CONNECT), int(mujoco.mjtEq.mjEQ_WELD))
    for actuator in actuators:
        fk = solve_forward_kinematics(clm, [actuator])
        mj_data.qpos[:] = 0.0  # joints the model holds are at 0
        for j in range(mj_model.njnt):
            joint = mj_model.joint(j).name
            if clm.model.existJointName(joint):
                index = clm.model.idx_qs[clm.model.getJointId(joint)]
                mj_data.qpos[mj_model.jnt_qposadr[j]] = fk.q[index]
        mujoco.mj_forward(mj_model, mj_data)
        rows = [
            r
            for r in range(mj_data.nefc)
            if mj_data.efc_type[r] == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
            and int(mj_model.eq_type[mj_data.efc_id[r]]) in loops
        ]
        assert rows
        # 1e-10 [m, rad]: FK's closure tolerance (8e-14 measured)
        assert np.abs(mj_data.efc_pos[rows]).max() < 1e-10
        target = mj_data.body(measured) if name == "robotiq_2f85" else mj_data.site(measured)
        assert np.allclose(fk.oMplatform.translation, target.xpos, rtol=0, atol=SAME_POSE)
        rotation = fk.oMplatform.rotation.ravel()
        assert np.allclose(rotation, target.xmat.ravel(), rtol=0, atol=SAME_POSE)


def test_weld_residual_matches_mujoco(tmp_path):
    """At a configuration that breaks the welds, our frames' offset is MuJoCo's weld residual:
    position rows (world), rotation rows (the imaginary part of q_b^-1 q_a, torquescale 1)."""
    mujoco = pytest.importorskip("mujoco", reason="MuJoCo's weld residual (pip install mujoco)")
    path = tmp_path / "welds.xml"
    path.write_text(WELDS, encoding="utf-8")
    model = _tree(path)
    data = model.createData()
    values = {"ja": 0.3, "jb": -0.4, "jc": 0.7}
    pin.framesForwardKinematics(model, data, _configuration(model, values))
    mj_model = mujoco.MjModel.from_xml_path(str(path))
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:] = [values[mj_model.joint(j).name] for j in range(mj_model.njnt)]
    mujoco.mj_forward(mj_model, mj_data)
    for e in range(mj_model.neq):
        rows = [r for r in range(mj_data.nefc) if mj_data.efc_id[r] == e]
        oMa = data.oMf[model.getFrameId(f"w{e + 1}_a")]
        oMb = data.oMf[model.getFrameId(f"w{e + 1}_b")]
        turn = pin.Quaternion(oMb.rotation).conjugate() * pin.Quaternion(oMa.rotation)
        turn = turn if turn.w >= 0 else pin.Quaternion(-turn.coeffs())
        residual = np.concatenate([oMa.translation - oMb.translation, turn.coeffs()[:3]])
        assert np.allclose(mj_data.efc_pos[rows], residual, rtol=0, atol=SAME_POSE)
