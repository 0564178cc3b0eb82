"""Tests of :mod:`prru_pin.formats.onshape`: onshape-to-robot's ``closing_`` frames as loop
closures.

The data (``tests/data/onshape/``, written by its ``make_data.py`` in onshape-to-robot 1.x's
layout) are one spatial RUSR four-bar cut three ways (at its ball: a ``3d`` closure; at the
rocker's hinge: ``revolute``, the ball then three intersecting revolutes; inside the coupler:
``6d``) and the shipped 3-PRRU with limbs 2 and 3 cut at their last revolute. The text-level rules
are checked on a tiny two-body tree written here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import brentq

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.exceptions import UnknownNameError, UrdfError
from prru_pin.formats.onshape import declare_onshape_closures, onshape_closures

DATA = Path(__file__).parent / "data" / "onshape"
RUSR = ("rusr_ball", "rusr_hinge", "rusr_weld")
CRANK = (-0.28, -0.1, 0.0, 0.15, 0.28)  # [rad] within the crank's limits of +-0.3
#: The exporter prints 6 significant digits: the three RUSR files place the same CAD pose to that
#: rounding, so their FK agree to it (seen: 4.9e-7 m, 2.9e-6 rad); 1e-5 is 3x that, and a loop
#: closed at other frames (or of a wrong type) would differ by 1e-3 or more.
ROUNDING = 1e-5
#: [rad] the rocker angle of the ball-cut file against the design's (seen: 8.0e-7 rad).
ROCKER_TOL = 1e-5
#: FK closes the loops to 1e-12 (kinematics.CLOSURE_TOL); 1e-10 leaves room for rounding.
CLOSED = 1e-10


def text(name: str) -> str:
    return (DATA / f"{name}.urdf").read_text(encoding="utf-8")


def load(name: str, **kwargs) -> pp.ClosedLoopModel:
    declared = declare_onshape_closures(text(name), source=name, **kwargs)
    return pp.load_model_from_string(declared, source=name)


@pytest.fixture(scope="module")
def rusr() -> dict[str, pp.ClosedLoopModel]:
    return {name: load(name, mjcf=DATA / f"{name}.xml") for name in RUSR}


# ----------------------------------------------------------------------------------------------
# The types: inferred from the _z frames or the MJCF, else given


@pytest.mark.parametrize(
    ("name", "mjcf", "expected", "evidence"),
    [
        ("rusr_ball", True, [("s", "3d")], "the MJCF's <connect> of closing_s_1 / _2 (a ball"),
        ("rusr_weld", True, [("c", "6d")], "the MJCF's <weld> of closing_c_1 / _2 (a fixed"),
        ("rusr_hinge", False, [("d", "revolute")], "the closing_d_1_z / _2_z frames (a revolute"),
        ("rusr_hinge", True, [("d", "revolute")], "the closing_d_1_z / _2_z frames (a revolute"),
        (
            "prru_hinge",
            False,
            [("limb2_r4", "revolute"), ("limb3_r4", "revolute")],
            "the closing_limb2_r4_1_z / _2_z frames",
        ),
    ],
    ids=["ball-mjcf", "weld-mjcf", "hinge-z-frames", "hinge-both", "prru-z-frames"],
)
def test_types_inferred(name, mjcf, expected, evidence):
    closures = onshape_closures(text(name), mjcf=DATA / f"{name}.xml" if mjcf else None)
    assert [(c.name, c.type) for c in closures] == expected
    assert closures[0].evidence.startswith(evidence)
    assert [(c.frame_a, c.frame_b) for c in closures] == [
        (f"closing_{n}_1", f"closing_{n}_2") for n, _ in expected
    ]


@pytest.mark.parametrize("name", ["rusr_ball", "rusr_weld"], ids=["ball", "weld"])
def test_type_needed_without_mjcf(name):
    closure = {"rusr_ball": "s", "rusr_weld": "c"}[name]
    with pytest.raises(UrdfError, match=rf"the mate type of closure\(s\) {closure} is not in") as e:
        onshape_closures(text(name), source=name)
    assert f"--closure {closure}=3d" in e.value.reason
    assert e.value.reason.endswith("types: 6d, 3d, revolute, fixed, ball")


@pytest.mark.parametrize(
    ("given", "expected"),
    [("3d", "3d"), ("ball", "3d"), ("6d", "6d"), ("fixed", "6d"), ("revolute", "revolute")],
    ids=["3d", "ball", "6d", "fixed", "revolute"],
)
def test_type_given(given, expected):
    [closure] = onshape_closures(text("rusr_weld"), types={"c": given})  # its frames coincide
    assert (closure.type, closure.evidence) == (expected, "the type given")


def test_given_type_overrides_the_files():
    [closure] = onshape_closures(
        text("rusr_hinge"), types={"d": "3d"}, mjcf=DATA / "rusr_hinge.xml"
    )
    assert closure.type == "3d"


@pytest.mark.parametrize(
    ("types", "match"),
    [
        ({"S": "3d"}, r"unknown closing_ closure to declare 'S'; valid: s$"),
        (
            {"s": "spherical"},
            r"unknown closure type for 's' 'spherical'; valid: 6d, 3d, revolute, ",
        ),
        ({"s": "slider"}, r"'slider'; valid: 6d, 3d, revolute, fixed, ball$"),
    ],
    ids=["closure", "type", "slider"],
)
def test_bad_types(types, match):
    with pytest.raises(UnknownNameError, match=match):
        onshape_closures(text("rusr_ball"), types=types)


# ----------------------------------------------------------------------------------------------
# The text: a two-body tree, a on base at the origin, b on base at x = 1 (both about z)


def tiny(frames: dict[str, tuple[str, str, str]], extra: str = "") -> str:
    """The tree with dummy links ``{name: (parent, xyz, rpy)}`` attached by fixed joints."""
    joints = "".join(
        f'<joint name="{j}" type="revolute"><parent link="base"/><child link="{c}"/>'
        f'<origin xyz="{x} 0 0"/><axis xyz="0 0 1"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        for j, c, x in (("j1", "a", 0), ("j2", "b", 1))
    )
    dummies = "".join(
        f'<link name="{n}"/><joint name="{n}_frame" type="fixed"><parent link="{p}"/>'
        f'<child link="{n}"/><origin xyz="{xyz}" rpy="{rpy}"/></joint>'
        for n, (p, xyz, rpy) in frames.items()
    )
    return (
        '<?xml version="1.0" ?>\n<!-- kept -->\n<robot name="t">\n  <link name="base"/>'
        f'<link name="a"/><link name="b"/>{joints}{dummies}{extra}\n</robot>\n'
    )


PAIR = {"closing_x_1": ("a", "0.5 0 0", "0 0 0"), "closing_x_2": ("b", "-0.5 0 0", "0 0 0")}
Z = {"closing_x_1_z": ("a", "0.5 0 0.1", "0 0 0"), "closing_x_2_z": ("b", "-0.5 0 0.1", "0 0 0")}


def test_declaration_appended_before_the_end():
    source = tiny(PAIR)
    out = declare_onshape_closures(source, types={"x": "3d"})
    end = source.rindex("</robot>")
    assert out.startswith(source[:end]) and out.endswith(source[end:])  # the text is kept
    added = out[end : -len(source) + end]
    assert '<loop_closure name="x" type="3d" frame_a="closing_x_1" frame_b="closing_x_2"/>' in added
    assert "<!-- x: 3d, from the type given -->" in added


def test_declared_pairs_are_left_alone():
    once = declare_onshape_closures(tiny({**PAIR, **Z}))
    assert declare_onshape_closures(once) == once  # idempotent: the pair is declared
    assert onshape_closures(once) == ()
    with pytest.raises(
        UnknownNameError, match=r"unknown closing_ closure to declare 'x'; valid: $"
    ):
        onshape_closures(once, types={"x": "3d"})


def test_a_body_named_closing_is_no_frame():
    body = '<link name="closing_lid_1"/><joint name="lid" type="revolute"><parent link="a"/>'
    body += '<child link="closing_lid_1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" '
    body += 'effort="1" velocity="1"/></joint>'
    assert [c.name for c in onshape_closures(tiny(PAIR, body), types={"x": "3d"})] == ["x"]


def test_urdf_without_closing_frames_is_unchanged():
    shipped = Path(pp.locate_urdf()).read_text(encoding="utf-8")
    assert declare_onshape_closures(shipped) == shipped


def test_name_taken_by_another_closure():
    other = '<loop_closure name="x" type="6d" frame_a="a" frame_b="b"/>'
    with pytest.raises(UrdfError, match=r"a <loop_closure name='x'> exists already but closes"):
        onshape_closures(tiny(PAIR, other), types={"x": "3d"})


@pytest.mark.parametrize(
    ("rpy_b", "valid", "invalid"),
    [
        ("0 0 0.5", {"3d", "revolute"}, {"6d"}),  # turned about the shared z: a hinge
        ("0.5 0 0", {"3d"}, {"6d", "revolute"}),  # turned about x: a ball only
        ("0 0 0", {"3d", "revolute", "6d"}, set()),
    ],
    ids=["about-z", "about-x", "coincide"],
)
def test_home_check(rpy_b, valid, invalid):
    urdf = tiny({**PAIR, "closing_x_2": ("b", "-0.5 0 0", rpy_b)})
    for ctype in valid:
        assert onshape_closures(urdf, types={"x": ctype})[0].type == ctype
    for ctype in invalid:
        with pytest.raises(UrdfError, match=rf"closure 'x' \({ctype}, the type given\) does not"):
            onshape_closures(urdf, types={"x": ctype})


def test_home_check_names_the_residual():
    urdf = tiny({**PAIR, "closing_x_2": ("b", "-0.49 0 0", "0 0 0")})  # 1 cm apart
    with pytest.raises(UrdfError, match=r"residual \[0\.01 +0\. +0\. *\] \[m, rad\], over 0\.001"):
        onshape_closures(urdf, types={"x": "3d"})


def test_axis_frames_when_z_is_not_the_axis():
    # closing_x_1's z is world x, closing_x_2's is world -y; both _z frames lie along world +y
    frames = {
        "closing_x_1": ("a", "0.5 0 0", "0 1.5707963267948966 0"),
        "closing_x_2": ("b", "-0.5 0 0", "1.5707963267948966 0 0"),
        "closing_x_1_z": ("a", "0.5 0.1 0", "0 0 0"),
        "closing_x_2_z": ("b", "-0.5 0.1 0", "0 0 0"),
    }
    [closure] = onshape_closures(tiny(frames))
    assert (closure.type, closure.frame_a, closure.frame_b) == (
        "revolute",
        "closing_x_1_axis",
        "closing_x_2_axis",
    )
    model = pin.buildModelFromXML(declare_onshape_closures(tiny(frames)))
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    oMa, oMb = (
        data.oMf[model.getFrameId(f, pin.FrameType.BODY)]
        for f in (closure.frame_a, closure.frame_b)
    )
    np.testing.assert_allclose(oMa.rotation[:, 2], [0, 1, 0], atol=1e-12)  # rounding only
    np.testing.assert_allclose(oMb.rotation[:, 2], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(oMa.translation, oMb.translation, atol=1e-12)


def test_z_along_z_adds_no_axis_frame():
    [closure] = onshape_closures(tiny({**PAIR, **Z}))
    assert (closure.type, closure.axis_frames) == ("revolute", ())


@pytest.mark.parametrize(
    ("frames", "match"),
    [
        ({"closing_x_1": PAIR["closing_x_1"]}, r"link 'closing_x_1' has no partner closing_x_2"),
        (
            {**PAIR, "closing_x_2_z": Z["closing_x_2_z"]},
            "'closing_x_2_z' has no partner closing_x_1_z",
        ),
        (Z, r"links closing_x_1_z / _2_z without closing_x_1 / _2"),
        (
            {**PAIR, **Z, "closing_x_2_z": ("b", "-0.5 0 0", "0 0 0")},
            r"the _z frame of closing_x_2 is at its origin",
        ),
    ],
    ids=["partner", "z-partner", "z-alone", "z-at-origin"],
)
def test_malformed_pairs(frames, match):
    with pytest.raises(UrdfError, match=match):
        onshape_closures(tiny(frames), types={"x": "3d"})


@pytest.mark.parametrize(
    ("urdf", "match"),
    [("<robot>", "not well-formed XML"), ("<sdf/>", r"root element is <sdf>; a URDF's is <robot>")],
    ids=["malformed", "sdf"],
)
def test_not_a_urdf(urdf, match):
    with pytest.raises(UrdfError, match=match):
        onshape_closures(urdf)


# ----------------------------------------------------------------------------------------------
# The MJCF beside the URDF


def mjcf(tmp_path: Path, equalities: str) -> Path:
    path = tmp_path / "robot.xml"
    path.write_text(f"<mujoco><equality>{equalities}</equality></mujoco>", encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("equalities", "expected"),
    [
        ('<weld site1="closing_x_1" site2="closing_x_2"/>', "6d"),
        ('<connect site1="closing_x_2" site2="closing_x_1"/>', "3d"),
        (
            '<connect site1="closing_x_1" site2="closing_x_2"/>'
            '<connect site1="closing_x_1_z" site2="closing_x_2_z"/>',
            "revolute",
        ),
    ],
    ids=["weld", "connect", "connect-twice"],
)
def test_mjcf_types(tmp_path, equalities, expected):
    [closure] = onshape_closures(tiny(PAIR), mjcf=mjcf(tmp_path, equalities))
    assert closure.type == expected


@pytest.mark.parametrize(
    ("urdf_frames", "equalities", "match"),
    [
        (
            PAIR,
            '<connect site1="closing_y_1" site2="closing_y_2"/>',
            r"the URDF has no closing_y_1 link \(its closures: x\); are the URDF and the MJCF",
        ),
        (
            PAIR,
            '<connect site1="closing_x_1" site2="closing_x_1_z"/>',
            "does not join the two frames of one closing_ mate",
        ),
        (
            PAIR,
            '<connect site1="closing_x_1" site2="other"/>',
            "does not join the two frames of one closing_ mate",
        ),
        (
            PAIR,
            '<weld site1="closing_x_1" site2="closing_x_2"/>'
            '<connect site1="closing_x_1_z" site2="closing_x_2_z"/>',
            r"closing_x: frames held by <weld>, _z frames by <connect>",
        ),
        (
            {**PAIR, **Z},
            '<connect site1="closing_x_1" site2="closing_x_2"/>',
            r"closing_x_1_z frame marks a revolute mate, the MJCF's <equality> a ball one",
        ),
    ],
    ids=["unknown-closure", "z-with-frame", "other-site", "weld-and-z", "disagree"],
)
def test_mjcf_refused(tmp_path, urdf_frames, equalities, match):
    with pytest.raises(UrdfError, match=match):
        onshape_closures(tiny(urdf_frames), mjcf=mjcf(tmp_path, equalities))


def test_mjcf_missing(tmp_path):
    with pytest.raises(UrdfError, match=r"robot\.xml: no such file \(the MJCF exported with"):
        onshape_closures(tiny(PAIR), mjcf=tmp_path / "robot.xml")


# ----------------------------------------------------------------------------------------------
# The exported mechanisms load, close and agree with independent kinematics


def test_rusr_variants_close_and_agree(rusr):
    for crank in CRANK:
        fks = {name: pp.solve_forward_kinematics(clm, [crank]) for name, clm in rusr.items()}
        assert max(fk.closure_residual for fk in fks.values()) < CLOSED
        ball = fks["rusr_ball"].oMplatform
        for fk in fks.values():
            assert np.abs(pin.log6(ball.actInv(fk.oMplatform)).vector).max() < ROUNDING


def rocker_angle(crank: float) -> float:
    """[rad] the rocker's angle from the design geometry alone (make_data.py's A, B, C, D).

    The crank turns B about z through A, the rocker turns C about y through D, and the U and the
    ball keep |BC| fixed: one scalar equation, solved by bracketing around home's root.
    """
    B, C, D = np.array([0.1, 0, 0]), np.array([0.2, 0.15, 0.25]), np.array([0.25, 0.15, 0.05])
    B_crank = pin.utils.rotate("z", crank) @ B
    length = np.linalg.norm(C - B)

    def gap(phi: float) -> float:
        return float(np.linalg.norm(D + pin.utils.rotate("y", phi) @ (C - D) - B_crank) - length)

    return brentq(gap, -0.5, 0.5, xtol=1e-14)


def test_rusr_ball_matches_the_design(rusr):
    clm = rusr["rusr_ball"]
    index = clm.model.joints[clm.model.getJointId("rocker")].idx_q
    for crank in CRANK:
        q = pp.solve_forward_kinematics(clm, [crank]).q
        assert abs(q[index] - rocker_angle(crank)) < ROCKER_TOL


def test_prru_hinge_matches_the_shipped_model(clm):
    hinge = load("prru_hinge")  # written at full precision: the same mechanism to rounding
    actuators = np.random.default_rng(3).uniform(-0.09, 0.09, (6, 3))
    for act in actuators:
        shipped, cut = (pp.solve_forward_kinematics(m, act) for m in (clm, hinge))
        assert cut.closure_residual < CLOSED
        assert np.abs(pin.log6(shipped.oMplatform.actInv(cut.oMplatform)).vector).max() < 1e-9


@pytest.mark.parametrize(
    "name", ["rusr_ball", "rusr_weld", "rusr_hinge"], ids=["ball", "weld", "hinge"]
)
def test_rusr_calibrates_to_the_noise_floor(rusr, clm, name):
    def held_out(model: pp.ClosedLoopModel) -> float:
        sim = pp.simulate(model, 100, seed=11)
        result = pp.calibrate(model, sim.measurements.subset(slice(0, 75)), unknowns="identifiable")
        truth = sim.truth_measurements.subset(slice(75, 100))
        return cal.pose_errors(result.model, truth, result.device_M_base).summary().mean_position

    reference = held_out(clm)  # the 3-PRRU at the same noise
    assert held_out(rusr[name]) < 1.5 * reference  # the criterion


@pytest.mark.parametrize(
    ("name", "kwargs"),
    [
        ("rusr_ball", {"mjcf": DATA / "rusr_ball.xml"}),
        ("rusr_ball", {"closures": {"s": "ball"}}),
        ("rusr_hinge", {}),
    ],
    ids=["mjcf", "closures-argument", "z-frames"],
)
def test_load_model_declares_the_closing_frames(name, kwargs):
    """``pp.load_model`` reads the convention itself, typed by the MJCF, the caller, or the
    ``_z`` frames; without any, an untyped pair is refused."""
    clm = pp.load_model(DATA / f"{name}.urdf", **kwargs)
    assert len(clm.closures) == 1
    assert pp.solve_forward_kinematics(clm, [0.1]).closure_residual < CLOSED


def test_load_model_refuses_an_untyped_closing_pair():
    with pytest.raises(pp.UrdfError, match=r"closing_"):
        pp.load_model(DATA / "rusr_ball.urdf")
