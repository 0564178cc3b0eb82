"""Tests of :mod:`prru_pin.model`: the shipped 3-PRRU description, xacro regeneration, bad input.

The shipped model is checked against what the URDF declares (transmissions, loop closures,
limits), the committed ``prru.urdf`` against a fresh xacro expansion of ``prru.urdf.xacro``
(parsed XML, not text), and every malformed description against the package's own
:class:`~prru_pin.UrdfError` with a message that names the offending value.
"""

from __future__ import annotations

import dataclasses
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import xacro
import yaml

import prru_pin as pp
from prru_pin.kinematics import workspace
from prru_pin.model import build_model, nominal_measured_link

#: Rounding level of a few composed double-precision transforms [m, rad].
TIGHT = 1e-12

LIMBS = (1, 2, 3)
ACTUATED = tuple(f"limb{i}_p" for i in LIMBS)
PASSIVE = tuple(f"limb{i}_r{k}" for i in LIMBS for k in (1, 2, 3, 4))


@pytest.fixture(scope="module")
def urdf_text() -> str:
    """Text of the committed URDF, the starting point of every hand-broken description."""
    return pp.locate_urdf("prru.urdf").read_text()


# --------------------------------------------------------------------------------------------
# The shipped model
# --------------------------------------------------------------------------------------------
def test_shipped_model_declarations(clm):
    """Actuated joints come from <transmission>, the rest of the movable joints are passive."""
    assert clm.actuated_joints == ACTUATED
    assert clm.passive_joints == PASSIVE
    assert clm.nq == 15
    assert clm.model.nv == 15
    assert clm.measured_frame == "platform"
    assert clm.n_constraints == 12
    # one coordinate per joint: the actuated and passive indices partition q
    assert sorted([*clm.actuated_idx, *clm.passive_idx]) == list(range(15))
    for name in ACTUATED:
        assert clm.joint_kind(name) == "prismatic"
        np.testing.assert_array_equal(clm.joint_axis(name), [0.0, 0.0, 1.0])
    for name in PASSIVE:
        assert clm.joint_kind(name) == "revolute"


def test_shipped_model_closures(clm):
    """The two 6-D closures are read from the file, with their Pinocchio frame indices."""
    got = [(c.name, c.type, c.frame_a, c.frame_b) for c in clm.closures]
    assert got == [
        ("limb2_closure", "6d", "limb2_end", "platform_anchor2"),
        ("limb3_closure", "6d", "limb3_end", "platform_anchor3"),
    ]
    for c in clm.closures:
        assert clm.model.frames[c.frame_a_id].name == c.frame_a
        assert clm.model.frames[c.frame_b_id].name == c.frame_b


def test_shipped_model_home_is_assembled_and_horizontal(clm):
    """Home is q = 0 (the URDF convention), assembled, with the platform level."""
    np.testing.assert_array_equal(clm.q_home, np.zeros(15))
    residual = pp.closure_residual(clm, clm.q_home)
    # the home geometry is built exactly by xacro: only rounding of the origins remains
    assert np.abs(residual).max() <= TIGHT
    # closure_residual ran the frame kinematics at home in the model's workspace data
    oMp = workspace(clm).data.oMf[clm.measured_frame_id]
    # platform horizontal at home: orientation = identity up to rounding of the rpy angles
    np.testing.assert_allclose(oMp.rotation, np.eye(3), rtol=0, atol=TIGHT)
    # platform centred on the rail circle's axis
    np.testing.assert_allclose(oMp.translation[:2], 0.0, rtol=0, atol=TIGHT)


def test_shipped_model_actuator_limits(clm):
    """Actuator limits are the URDF <limit> of the prismatic joints, in actuator order."""
    np.testing.assert_array_equal(clm.actuator_limits, [[-0.1, 0.1]] * 3)
    # read-only: callers cannot corrupt the model's limits
    lim = clm.actuator_limits
    with pytest.raises(ValueError, match=r"assignment destination is read-only"):
        lim[:] = 0.0
    np.testing.assert_array_equal(clm.actuator_limits, [[-0.1, 0.1]] * 3)


# --------------------------------------------------------------------------------------------
# The model is immutable
# --------------------------------------------------------------------------------------------
@pytest.fixture()
def own_model() -> pp.ClosedLoopModel:
    """A model of the test's own: a broken immutability must not corrupt the session model."""
    return pp.load_model()


FIELDS = [
    ("model", lambda clm: pin.Model(clm.model)),
    ("source", lambda clm: "elsewhere.urdf"),
    ("urdf_xml", lambda clm: "<robot/>"),
    ("actuated_joints", lambda clm: clm.actuated_joints[::-1]),
    ("passive_joints", lambda clm: ()),
    ("closures", lambda clm: ()),
    ("measured_frame", lambda clm: "platform_anchor2"),
    ("q_home", lambda clm: np.ones(clm.nq)),
    ("actuated_idx", lambda clm: np.arange(3)),
    ("passive_idx", lambda clm: np.arange(12)),
    ("measured_frame_id", lambda clm: 0),
    ("actuator_limits", lambda clm: np.zeros((3, 2))),
    ("held_joints", lambda clm: (("limb1_p", 0.0, "locked"),)),
    ("notes", lambda clm: ("a note",)),
]


@pytest.mark.parametrize(("name", "value"), FIELDS, ids=[f[0] for f in FIELDS])
def test_model_attributes_cannot_be_assigned(own_model, name, value):
    """A frozen dataclass: a changed robot is a new model (``dataclasses.replace``)."""
    before = getattr(own_model, name)
    with pytest.raises(dataclasses.FrozenInstanceError, match=rf"cannot assign to field '{name}'"):
        setattr(own_model, name, value(own_model))
    assert getattr(own_model, name) is before


def test_model_attributes_cannot_be_deleted(own_model):
    with pytest.raises(dataclasses.FrozenInstanceError, match=r"cannot delete field 'q_home'"):
        del own_model.q_home
    np.testing.assert_array_equal(own_model.q_home, np.zeros(15))


def test_model_new_attributes_cannot_be_added(own_model):
    with pytest.raises(dataclasses.FrozenInstanceError, match=r"cannot assign to field 'data'"):
        own_model.data = own_model.model.createData()
    assert not hasattr(own_model, "data")


ARRAYS = [
    ("q_home", lambda a: a.__setitem__(0, 1.0)),
    ("q_home", lambda a: a.fill(1.0)),
    ("actuated_idx", lambda a: a.__setitem__(0, 5)),
    ("passive_idx", lambda a: a.__setitem__(slice(None), 0)),
    ("actuator_limits", lambda a: a.__setitem__((0, 1), 1.0)),
]


@pytest.mark.parametrize(
    ("name", "write"),
    ARRAYS,
    ids=["q_home-item", "q_home-fill", "actuated_idx", "passive_idx", "actuator_limits"],
)
def test_model_arrays_are_read_only(own_model, name, write):
    """The arrays of the model are read-only views of its own data: writes raise, nothing moves."""
    arr = getattr(own_model, name)
    before = arr.copy()
    assert not arr.flags.writeable
    with pytest.raises(ValueError, match=r"read-only"):
        write(arr)
    np.testing.assert_array_equal(getattr(own_model, name), before)


def test_q_home_item_assignment_raises(own_model):
    """The brief's own example: ``clm.q_home[0] = 1`` is refused."""
    with pytest.raises(ValueError, match=r"assignment destination is read-only"):
        own_model.q_home[0] = 1
    assert own_model.q_home[0] == 0.0


def test_model_arrays_are_copies_of_the_inputs():
    """The model copies q_home: the caller's array stays writable and is not aliased."""
    base = build_model(pp.locate_urdf().read_text())
    mine = np.zeros(base.nq)
    clm = dataclasses.replace(base, q_home=mine)
    assert mine.flags.writeable
    mine[0] = 1.0
    assert clm.q_home[0] == 0.0
    assert not clm.q_home.flags.writeable


def test_replace_builds_a_new_model_and_keeps_the_old(own_model):
    """``dataclasses.replace`` is the way to change a model: the original is untouched."""
    q = np.full(own_model.nq, 0.01)
    moved = dataclasses.replace(own_model, q_home=q)
    assert moved is not own_model
    np.testing.assert_array_equal(moved.q_home, q)
    np.testing.assert_array_equal(own_model.q_home, np.zeros(15))
    # the derived fields are rebuilt for the copy (same values here: same tree and declarations)
    np.testing.assert_array_equal(moved.actuated_idx, own_model.actuated_idx)
    np.testing.assert_array_equal(moved.actuator_limits, own_model.actuator_limits)
    assert not moved.q_home.flags.writeable
    # models compare by identity (eq=False)
    assert moved != own_model
    assert own_model == own_model


def test_unknown_joint_name_lists_valid_joints(clm):
    with pytest.raises(pp.UnknownNameError, match=r"unknown joint 'limb9_r1'; valid: limb1_p"):
        clm.joint_kind("limb9_r1")


# --------------------------------------------------------------------------------------------
# locate_urdf
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "name",
    ["prru.urdf", "prru.urdf.xacro", "prru_params.yaml"],
    ids=["urdf", "xacro", "params"],
)
def test_locate_urdf_finds_shipped_files(name):
    path = pp.locate_urdf(name)
    assert path.is_absolute()
    assert path.is_file()
    assert path.name == name


def test_locate_urdf_default_is_the_urdf():
    assert pp.locate_urdf() == pp.locate_urdf("prru.urdf")


def test_locate_urdf_unknown_name_lists_valid_names():
    with pytest.raises(
        pp.UnknownNameError, match=r"'prru\.sdf'; valid: .*prru\.urdf\.xacro"
    ) as exc:
        pp.locate_urdf("prru.sdf")
    assert set(exc.value.valid) >= {"prru.urdf", "prru.urdf.xacro", "prru_params.yaml"}
    # package internals are not offered as robot descriptions
    assert not any(v.startswith("_") for v in exc.value.valid)


# --------------------------------------------------------------------------------------------
# Regeneration: the committed URDF is the xacro's expansion
# --------------------------------------------------------------------------------------------
def _floats(text: str | None) -> np.ndarray:
    return np.array([float(t) for t in (text or "").split()])


def _joints(root: ET.Element) -> dict[str, dict]:
    """Joint table of a URDF: the robot's own <joint> children (not the transmissions')."""
    table = {}
    for j in root.findall("joint"):
        origin = j.find("origin")
        axis = j.find("axis")
        limit = j.find("limit")
        table[j.get("name")] = {
            "type": j.get("type"),
            "parent": j.find("parent").get("link"),
            "child": j.find("child").get("link"),
            "xyz": _floats(origin.get("xyz", "0 0 0") if origin is not None else "0 0 0"),
            "rpy": _floats(origin.get("rpy", "0 0 0") if origin is not None else "0 0 0"),
            "axis": None if axis is None else _floats(axis.get("xyz")),
            "limit": None if limit is None else {k: float(v) for k, v in limit.attrib.items()},
        }
    return table


def _transmissions(root: ET.Element) -> dict[str, tuple]:
    table = {}
    for t in root.findall("transmission"):
        joints = tuple(
            (j.get("name"), tuple(h.text.strip() for h in j.findall("hardwareInterface")))
            for j in t.findall("joint")
        )
        actuators = tuple(
            (a.get("name"), float(a.find("mechanicalReduction").text))
            for a in t.findall("actuator")
        )
        table[t.get("name")] = (t.find("type").text.strip(), joints, actuators)
    return table


def _xacro_direct() -> str:
    path = pp.locate_urdf("prru.urdf.xacro")
    return xacro.process_file(str(path), mappings={}).toprettyxml(indent="  ")


def _xacro_default_params_explicit() -> str:
    path = pp.locate_urdf("prru.urdf.xacro")
    params = str(pp.locate_urdf("prru_params.yaml"))
    return xacro.process_file(str(path), mappings={"params": params}).toprettyxml(indent="  ")


def _xacro_through_load_model() -> str:
    return pp.load_model(pp.locate_urdf("prru.urdf.xacro")).urdf_xml


@pytest.fixture(
    scope="module",
    params=[_xacro_direct, _xacro_default_params_explicit, _xacro_through_load_model],
    ids=["xacro-api", "xacro-api-explicit-params", "load_model"],
)
def regenerated(request) -> ET.Element:
    """A fresh expansion of the shipped xacro (three routes), parsed."""
    return ET.fromstring(request.param())


@pytest.fixture(scope="module")
def committed(urdf_text) -> ET.Element:
    return ET.fromstring(urdf_text)


def test_regenerated_links_match(regenerated, committed):
    links = sorted(link.get("name") for link in committed.findall("link"))
    assert sorted(link.get("name") for link in regenerated.findall("link")) == links
    assert regenerated.get("name") == committed.get("name")


def test_regenerated_joints_match(regenerated, committed):
    new, old = _joints(regenerated), _joints(committed)
    assert list(new) == list(old)  # same names, same order (Pinocchio's joint order follows it)
    for name, want in old.items():
        got = new[name]
        for key in ("type", "parent", "child", "limit"):
            assert got[key] == want[key], f"joint {name}: {key} {got[key]} != {want[key]}"
        if want["axis"] is None:
            assert got["axis"] is None, f"joint {name}: unexpected axis"
        else:
            np.testing.assert_array_equal(got["axis"], want["axis"], err_msg=f"joint {name} axis")
        # both come from the same float expressions; only print/parse rounding may differ
        for key in ("xyz", "rpy"):
            np.testing.assert_allclose(
                got[key], want[key], rtol=0, atol=TIGHT, err_msg=f"joint {name} origin {key}"
            )


def test_regenerated_transmissions_and_closures_match(regenerated, committed):
    assert _transmissions(regenerated) == _transmissions(committed)
    assert [c.attrib for c in regenerated.findall("loop_closure")] == [
        c.attrib for c in committed.findall("loop_closure")
    ]
    assert [m.attrib for m in regenerated.findall("measured_frame")] == [
        m.attrib for m in committed.findall("measured_frame")
    ]


def test_xacro_and_urdf_build_the_same_model(clm):
    """The two shipped sources give the same Pinocchio model (placements to rounding level)."""
    from_xacro = pp.load_model(pp.locate_urdf("prru.urdf.xacro"))
    assert list(from_xacro.model.names) == list(clm.model.names)
    assert [f.name for f in from_xacro.model.frames] == [f.name for f in clm.model.frames]
    for k, (a, b) in enumerate(
        zip(from_xacro.model.jointPlacements, clm.model.jointPlacements, strict=True)
    ):
        # xacro writes floats with repr(): the round trip through text is exact or 1 ulp off
        assert np.abs(a.homogeneous - b.homogeneous).max() <= TIGHT, clm.model.names[k]
    # closures compare by identity (eq=False): compare their type and every field
    assert [(type(c), c.type, c.dim, *dataclasses.astuple(c)) for c in from_xacro.closures] == [
        (type(c), c.type, c.dim, *dataclasses.astuple(c)) for c in clm.closures
    ]
    assert from_xacro.actuated_joints == clm.actuated_joints


# --------------------------------------------------------------------------------------------
# xacro parameters
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def params() -> dict:
    return yaml.safe_load(pp.locate_urdf("prru_params.yaml").read_text())


def _home_geometry(p: dict) -> tuple[float, float]:
    """(platform radius, platform height) of the home pose, from the xacro's own formulas."""
    a1, a2 = math.radians(p["link1_angle_deg"]), math.radians(p["link2_angle_deg"])
    u_radial = p["link1_length"] * math.cos(a1) + p["link2_length"] * math.cos(a2)
    u_height = p["link1_length"] * math.sin(a1) + p["link2_length"] * math.sin(a2)
    return p["rail_radius"] + u_radial, p["rail_height"] + u_height


@pytest.mark.parametrize(
    ("key", "value"),
    [("rail_radius", 0.35), ("link2_length", 0.30), ("rail_height", 0.05)],
    ids=["rail_radius", "link2_length", "rail_height"],
)
def test_xacro_params_change_the_model(tmp_path, params, clm, key, value):
    """A YAML copy with one changed dimension moves exactly what that dimension drives."""
    changed = dict(params, **{key: value})
    yaml_path = tmp_path / "params.yaml"
    yaml_path.write_text(yaml.safe_dump(changed))
    new = pp.load_model(pp.locate_urdf("prru.urdf.xacro"), xacro_args={"params": str(yaml_path)})

    # still assembled at q = 0: the xacro derives the platform from the limb dimensions
    np.testing.assert_array_equal(new.q_home, np.zeros(15))
    assert np.abs(pp.closure_residual(new, new.q_home)).max() <= TIGHT
    radius, height = _home_geometry(changed)

    oMp = workspace(new).data.oMf[new.measured_frame_id]
    # closed-form home pose of the platform versus the model built from the file
    np.testing.assert_allclose(oMp.translation, [0.0, 0.0, height], rtol=0, atol=TIGHT)
    for i, azimuth in zip(LIMBS, changed["rail_azimuths_deg"], strict=True):
        phi = math.radians(azimuth)
        rail = new.model.jointPlacements[new.model.getJointId(f"limb{i}_p")].translation
        want = [changed["rail_radius"] * math.cos(phi), changed["rail_radius"] * math.sin(phi)]
        np.testing.assert_allclose(rail, [*want, changed["rail_height"]], rtol=0, atol=TIGHT)
        anchor_id = new.model.getFrameId(f"platform_anchor{i}", pin.FrameType.BODY)
        anchor = workspace(new).data.oMf[anchor_id]
        assert math.hypot(*anchor.translation[:2]) == pytest.approx(radius, abs=TIGHT)

    # and the default model really differs (the YAML copy was read, not the default one): every
    # change above is 50 mm, which moves some joint origin by >= 50 mm * cos(45 deg) = 35 mm
    shift = max(
        np.abs(a.translation - b.translation).max()
        for a, b in zip(new.model.jointPlacements, clm.model.jointPlacements, strict=True)
    )
    assert shift >= 0.03, f"changing {key} to {value} moved no joint origin (max shift {shift})"


def test_xacro_missing_params_file_is_a_urdf_error(tmp_path):
    missing = tmp_path / "nope.yaml"
    with pytest.raises(pp.UrdfError, match=r"prru\.urdf\.xacro: xacro failed: .*nope\.yaml"):
        pp.load_model(pp.locate_urdf("prru.urdf.xacro"), xacro_args={"params": str(missing)})


# --------------------------------------------------------------------------------------------
# Bad input: each one raises UrdfError (never a Pinocchio error) naming the bad value
# --------------------------------------------------------------------------------------------
def test_missing_file(tmp_path):
    missing = tmp_path / "missing.urdf"
    with pytest.raises(pp.UrdfError, match=r"missing\.urdf: no such file") as exc:
        pp.load_model(missing)
    assert exc.value.source == str(missing)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            '<robot xmlns:xacro="http://www.ros.org/wiki/xacro">'
            '<link name="${undefined_thing}"/></robot>',
            r"xacro failed: .*undefined_thing",
        ),
        (
            '<robot xmlns:xacro="http://www.ros.org/wiki/xacro"><link name="a"></robot>',
            r"xacro failed: mismatched tag",
        ),
        (
            '<robot xmlns:xacro="http://www.ros.org/wiki/xacro">'
            '<xacro:include filename="does_not_exist.xacro"/></robot>',
            r"xacro failed: .*does_not_exist\.xacro",
        ),
    ],
    ids=["undefined-property", "mismatched-tag", "missing-include"],
)
def test_malformed_xacro(tmp_path, text, match):
    path = tmp_path / "bad.urdf.xacro"
    path.write_text(text)
    with pytest.raises(pp.UrdfError, match=r"bad\.urdf\.xacro: " + match):
        pp.load_model(path)


def _drop_closure(text: str, name: str) -> str:
    out, n = re.subn(rf'\s*<loop_closure [^>]*name="{name}"[^>]*/>', "", text)
    assert n == 1
    return out


def _replace_once(text: str, old: str, new: str) -> str:
    assert text.count(old) >= 1, old
    return text.replace(old, new, 1)


BAD_URDFS = [
    (
        "malformed-xml",
        lambda t: t[: len(t) // 2],
        r"malformed XML",
    ),
    (
        "root-not-robot",
        lambda t: '<?xml version="1.0"?><sdf version="1.9"/>',
        r"root element is <sdf>, expected <robot>",
    ),
    (
        "closure-missing-frame",
        lambda t: _replace_once(t, 'frame_b="platform_anchor2"', 'frame_b="platform_anchor9"'),
        r"loop_closure 'limb2_closure': frame_b='platform_anchor9' is not a link of the model; "
        r"links: .*platform_anchor2",
    ),
    (
        "closure-unsupported-type",
        lambda t: _replace_once(
            t, 'name="limb2_closure" type="6d"', 'name="limb2_closure" type="4d"'
        ),
        r"loop_closure 'limb2_closure' has type '4d'; valid: 6d, 3d, revolute",
    ),
    (
        "transmission-unknown-joint",
        lambda t: _replace_once(
            t,
            '<joint name="limb2_p">\n      <hardwareInterface>',
            '<joint name="limb9_p">\n      <hardwareInterface>',
        ),
        r"transmission 'limb2_p_transmission' names joint 'limb9_p', which is not a movable joint; "
        r"movable joints: limb1_p, limb1_r1",
    ),
    (
        "transmission-on-fixed-joint",
        lambda t: _replace_once(
            t,
            '<joint name="limb2_p">\n      <hardwareInterface>',
            '<joint name="limb2_end_joint">\n      <hardwareInterface>',
        ),
        r"names joint 'limb2_end_joint', which is not a movable joint",
    ),
    (
        "no-transmission",
        lambda t: re.sub(r"\s*<transmission.*?</transmission>", "", t, flags=re.DOTALL),
        r"no <transmission> declares an actuated joint",
    ),
    (
        # continuous and floating joints load (tests/test_reduction.py); a coupled one does not
        "mimic-joint-on-the-measured-path",
        lambda t: _replace_once(
            t,
            '<joint name="limb1_r1" type="revolute">',
            '<joint name="limb1_r1" type="revolute"><mimic joint="limb1_p"/>',
        ),
        r"joint 'limb1_r1' mimics joint 'limb1_p' and moves the measured frame; .*lock it",
    ),
    (
        "one-closure-too-few",
        lambda t: _drop_closure(t, "limb3_closure"),
        # limb 3, no longer closed, cannot move the platform: held, so limbs 1 and 2 remain
        r"1 closures give 6 equations for 8 passive joints",
    ),
    # refused at load, naming the element (they used to load and fail later, or print urdfdom
    # errors on stderr)
    (
        "zero-length-axis",
        lambda t: _replace_once(t, '<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'),
        r"joint 'limb1_r1' <axis> xyz='0 0 0' has zero length",
    ),
    (
        "tiny-axis-underflows",
        lambda t: _replace_once(t, '<axis xyz="0 1 0"/>', '<axis xyz="0 1e-200 0"/>'),
        r"joint 'limb1_r1' <axis> xyz='0 1e-200 0' has zero length",
    ),
    (
        "axis-without-xyz",
        lambda t: _replace_once(t, '<axis xyz="0 1 0"/>', "<axis/>"),
        r"joint 'limb1_r1' <axis> has no xyz attribute",
    ),
    (
        "nan-axis",
        lambda t: _replace_once(t, '<axis xyz="0 1 0"/>', '<axis xyz="nan 1 0"/>'),
        r"joint 'limb1_r1' <axis>: xyz='nan 1 0' is not finite",
    ),
    (
        "two-number-axis",
        lambda t: _replace_once(t, '<axis xyz="0 1 0"/>', '<axis xyz="0 1"/>'),
        r"joint 'limb1_r1' <axis>: xyz='0 1' is not 3 numbers",
    ),
    (
        "inf-origin",
        lambda t: _replace_once(t, '<origin rpy="0 0 0" xyz="0 0 0"/>', '<origin rpy="inf 0 0"/>'),
        r"joint 'limb1_r1' <origin>: rpy='inf 0 0' is not finite",
    ),
    (
        "nan-link-origin",
        lambda t: _replace_once(
            t,
            '<link name="platform"/>',
            '<link name="platform"><visual><origin xyz="nan 0 0"/>'
            '<geometry><box size="1 1 1"/></geometry></visual></link>',
        ),
        r"link 'platform' <visual> <origin>: xyz='nan 0 0' is not finite",
    ),
    (
        "actuator-limits-inverted",
        lambda t: _replace_once(t, 'lower="-0.1" upper="0.1"', 'lower="0.1" upper="-0.1"'),
        r"actuated joint 'limb1_p' <limit>: lower='0.1' is above upper='-0.1'",
    ),
    (
        "nan-limit",
        lambda t: _replace_once(t, 'lower="-0.1" upper="0.1"', 'lower="nan" upper="0.1"'),
        r"joint 'limb1_p' <limit>: lower='nan' is not finite",
    ),
    (
        "closure-of-a-frame-to-itself",
        lambda t: _replace_once(t, 'frame_b="platform_anchor2"', 'frame_b="limb2_end"'),
        r"loop_closure 'limb2_closure': frame_a and frame_b are both 'limb2_end'",
    ),
    (
        "closure-on-one-rigid-body",
        lambda t: _replace_once(t, 'frame_b="platform_anchor2"', 'frame_b="limb2_link4"'),
        r"loop_closure 'limb2_closure': frame_a 'limb2_end' and frame_b 'limb2_link4' are on the "
        r"same rigid body \(both move with Pinocchio joint 'limb2_r4'\)",
    ),
    (
        "measured-frame-without-link",
        lambda t: _replace_once(t, "</robot>", '<measured_frame name="platform"/></robot>'),
        r"<measured_frame> has no link attribute",
    ),
    (
        "two-measured-frames",
        lambda t: _replace_once(
            t, "</robot>", '<measured_frame link="platform"/><measured_frame link="base"/></robot>'
        ),
        r"2 <measured_frame> elements; at most one",
    ),
    (
        "unknown-measured-frame",
        lambda t: _replace_once(t, "</robot>", '<measured_frame link="tool"/></robot>'),
        r"measured frame 'tool' is not a link \(the file's <measured_frame>\); links: .*platform",
    ),
    (
        "joint-with-missing-parent-link",
        lambda t: _replace_once(t, '<parent link="limb1_carriage"/>', '<parent link="nowhere"/>'),
        r"joint 'limb1_r1': parent link 'nowhere' does not exist; links: base, ",
    ),
    (
        "joint-from-a-link-to-itself",
        lambda t: _replace_once(t, '<child link="limb1_link1"/>', '<child link="limb1_carriage"/>'),
        r"joint 'limb1_r1': parent and child are both link 'limb1_carriage'; a joint joins two",
    ),
    (
        "fixed-joint-welding-a-leaf-to-itself",
        lambda t: _replace_once(
            t,
            "</robot>",
            '<joint name="weld" type="fixed"><parent link="platform"/>'
            '<child link="platform"/></joint></robot>',
        ),
        r"joint 'weld': parent and child are both link 'platform'",
    ),
    (
        "duplicate-link",
        lambda t: _replace_once(t, '<link name="base"/>', '<link name="base"/><link name="base"/>'),
        r"link name 'base' is used by 2 <link> elements; each <link> needs its own name",
    ),
    (
        "duplicate-joint",
        lambda t: _replace_once(t, '<joint name="limb2_r1"', '<joint name="limb1_r1"'),
        r"joint name 'limb1_r1' is used by 2 <joint> elements",
    ),
    (
        "link-with-two-parents",
        lambda t: _replace_once(t, '<child link="limb1_link1"/>', '<child link="limb1_link2"/>'),
        r"link 'limb1_link2' is the child of joints 'limb1_r1' and 'limb1_r2'; in a URDF each "
        r"link has one parent joint",
    ),
    (
        "two-roots",
        lambda t: _replace_once(t, '<link name="base"/>', '<link name="base"/><link name="lost"/>'),
        r"the joints leave 2 root links \(base, lost\); a URDF is one tree",
    ),
    (
        # the case: 1e300 overflowed while the loops were closed at home
        "origin-1e300",
        lambda t: _replace_once(
            t, 'xyz="0.12500000000000003 0 0.21650635094610965"', 'xyz="1e300 0 0.2"'
        ),
        r"joint 'limb1_r2' <origin>: xyz='1e300 0 0.2' is 1e\+300 m along an axis of its parent "
        r"frame, beyond 100 m",
    ),
    (
        # just beyond the bound: the message's digits show why it is outside
        "origin-just-beyond-100m",
        lambda t: _replace_once(
            t, 'xyz="0.12500000000000003 0 0.21650635094610965"', 'xyz="0 -100.000001 0"'
        ),
        r"xyz='0 -100\.000001 0' is 100\.000001 m along an axis .* beyond 100 m \(each of",
    ),
    (
        "link-origin-in-millimetres",
        lambda t: _replace_once(
            t,
            '<link name="platform"/>',
            '<link name="platform"><inertial><origin xyz="0 0 250"/><mass value="1"/>'
            '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>',
        ),
        r"link 'platform' <inertial> <origin>: xyz='0 0 250' is 250\.0 m .* \(lengths in "
        r"millimetres\? URDF lengths are metres\)",
    ),
]


@pytest.mark.parametrize(
    ("edit", "match"), [b[1:] for b in BAD_URDFS], ids=[b[0] for b in BAD_URDFS]
)
def test_bad_urdf(tmp_path, urdf_text, edit, match):
    """A hand-broken copy of the shipped URDF is refused with a UrdfError naming the problem."""
    path = tmp_path / "broken.urdf"
    path.write_text(edit(urdf_text))
    with pytest.raises(pp.UrdfError, match=match) as exc:
        pp.load_model(path)
    # the file is named, so the user knows which description to fix
    assert str(exc.value).startswith(f"{path}: ")
    assert exc.value.source == str(path)


def test_an_origin_at_the_bound_is_accepted(urdf_text):
    """100 m itself is no error (the bound is |x| <= 100 m): the check refuses only beyond it."""
    edited = _replace_once(
        urdf_text,
        '<link name="platform"/>',
        '<link name="platform"><visual><origin xyz="100 0 -100"/>'
        '<geometry><box size="1 1 1"/></geometry></visual></link>',
    )
    assert build_model(edited).measured_frame == "platform"


def test_the_origin_bound_is_the_measurement_bound():
    """One rule for what cannot be a robot: the CSV reader's plausible range."""
    from prru_pin.formats.measurements import PLAUSIBLE_RANGE
    from prru_pin.model import MAX_ORIGIN

    assert MAX_ORIGIN == PLAUSIBLE_RANGE


def test_inconsistent_redundant_closures_are_refused_at_assembly(urdf_text):
    """A third closure (18 equations for 12 passive joints) loads as an overconstrained system,
    but limb 2's end is not at anchor 3: no configuration near home closes it."""
    extra = '<loop_closure name="extra" type="6d" frame_a="limb2_end" frame_b="platform_anchor3"/>'
    with pytest.raises(
        pp.ConvergenceError,
        match=r"^loop closure did not converge: residual .*overconstrained loops are "
        r"inconsistent: .*stops at 1\.0e\+00 .*the closures contradict each other",
    ):
        pp.load_model_from_string(urdf_text.replace("</robot>", extra + "</robot>"))


def test_rounded_overconstrained_loops_are_named_as_such():
    """A planar 3-RRR whose anchor sits 5e-7 m off its plane (an exporter's rounding): the loops
    close only in least squares, to 5e-7, at a stationary point; it loads with a warning that
    names the residual and the closure and offers the repair, and keeps it as a caution."""
    xml = pp.load_mechanism("3-RRR").urdf_xml
    anchor = 'xyz="-0.12990381056766578 -0.07500000000000001 0"'
    assert xml.count(anchor) == 1
    with pytest.warns(
        pp.PrruWarning,
        match=r"inconsistent loops: .*least-squares residual 5\.0e-07 \(worst: limb2_closure.*"
        r"rounded.*repair_geometry",
    ):
        clm = pp.load_model_from_string(xml.replace(anchor, anchor[:-2] + ' 5e-7"'))
    assert len(clm.cautions) == 1
    assert clm.caution_hint().startswith("; the model was loaded with a warning: inconsistent")


def test_loops_far_from_home_name_the_worst_closure(urdf_text):
    """A square system whose home is far from assembled (anchor 2 moved 2 m out, beyond the
    limb's reach): no least-squares story, the closure is named."""
    anchor = 'xyz="-0.2149676876844378 -0.1241116523516816 0"'
    moved = urdf_text.replace(anchor, 'xyz="-2.2149676876844378 -0.1241116523516816 0"')
    assert moved != urdf_text
    with pytest.raises(
        pp.ConvergenceError, match=r"do not close near the file's home \(worst: limb2_closure"
    ):
        pp.load_model_from_string(moved)


def test_bad_urdf_from_string_names_string_source(urdf_text):
    with pytest.raises(pp.UrdfError, match=r"^<string>: no <transmission>"):
        pp.load_model_from_string(
            re.sub(r"<transmission.*?</transmission>", "", urdf_text, flags=re.S)
        )


def test_measured_frame_override(urdf_text):
    """The measured_frame argument overrides the default 'platform' and is validated."""
    clm = pp.load_model_from_string(urdf_text, measured_frame="platform_anchor2")
    assert clm.measured_frame == "platform_anchor2"
    with pytest.raises(pp.UrdfError, match=r"measured frame 'tool' is not a link; links: base"):
        pp.load_model_from_string(urdf_text, measured_frame="tool")


def test_measured_frame_typo_names_the_closest_links(urdf_text):
    """A typo in a long list of links: the likely meanings come first."""
    with pytest.raises(
        pp.UrdfError, match=r"measured frame 'platfrom' is not a link \(closest: platform[,)]"
    ):
        pp.load_model_from_string(urdf_text, measured_frame="platfrom")


def test_default_measured_frame_of_another_robot_says_to_pass_one(urdf_text):
    """A robot whose file declares no measured frame and has no 'platform' link: the message
    says the name was the default and how to give one."""
    text = urdf_text.replace('"platform"', '"plate"')
    with pytest.raises(
        pp.UrdfError,
        match=r"measured frame 'platform' is not a link \(the default: the file declares no "
        r"<measured_frame>; pass --measured-frame\)",
    ):
        pp.load_model_from_string(text)


def _calibrated_text(urdf_text: str) -> str:
    """The shipped URDF as a calibration writes it when the measured frame moved off its link."""
    added = (
        '<link name="platform_calibrated"/><joint name="platform_calibrated_joint" type="fixed">'
        '<parent link="platform"/><child link="platform_calibrated"/>'
        '<origin xyz="0.01 0 0" rpy="0 0 0"/></joint>'
        '<measured_frame link="platform_calibrated"/></robot>'
    )
    return urdf_text.replace("</robot>", added)


def test_calibrated_file_keeps_its_measured_frame_when_its_link_is_given(urdf_text):
    """``measured_frame="platform"`` on a file declaring ``platform_calibrated`` (what
    ``validate --measured-frame platform`` gives a calibrated URDF): the calibrated frame is
    used, with a note, not the uncalibrated link frame."""
    clm = pp.load_model_from_string(_calibrated_text(urdf_text), measured_frame="platform")
    assert clm.measured_frame == "platform_calibrated"
    assert any("the file declares 'platform_calibrated'" in n for n in clm.notes), clm.notes
    assert nominal_measured_link(clm) == "platform"
    assert nominal_measured_link(pp.load_model_from_string(urdf_text)) == "platform"


def test_given_measured_frame_overriding_the_declared_one_is_noted(urdf_text):
    clm = pp.load_model_from_string(_calibrated_text(urdf_text), measured_frame="platform_anchor2")
    assert clm.measured_frame == "platform_anchor2"
    assert (
        "measured frame 'platform_anchor2' (given) overrides the file's "
        '<measured_frame link="platform_calibrated"/>'
    ) in clm.notes
    # the file's own frame, or the same name given: nothing to note
    for given in (None, "platform_calibrated"):
        clm = pp.load_model_from_string(_calibrated_text(urdf_text), measured_frame=given)
        assert clm.measured_frame == "platform_calibrated"
        assert not any("measured frame" in n for n in clm.notes), clm.notes


def test_ik_task_of_the_published_robot_is_dropped_when_an_actuator_is_locked(urdf_text):
    """``<ik_task components="z rx ry">`` names three components for three actuators; with one
    locked two are left: no task (ik then needs --task), and a note says why."""
    clm = pp.load_model_from_string(urdf_text, locked=["limb1_p"])
    assert clm.actuated_joints == ("limb2_p", "limb3_p") and clm.task == ()
    assert (
        "<ik_task components='z rx ry'> not used: it names one component per actuator of the "
        "published file, and the joints held leave 2 actuated; give ik --task"
    ) in clm.notes
    # a task that does not fit the file as published is still an error
    bad = urdf_text.replace('components="z rx ry"', 'components="z rx"')
    with pytest.raises(pp.UrdfError, match=r"<ik_task components='z rx'>: expected 3 distinct"):
        pp.load_model_from_string(bad)


def test_urdf_path_may_be_str(urdf_text):
    path = pp.locate_urdf("prru.urdf")
    clm = pp.load_model(str(path))
    assert clm.source == str(Path(path))
    assert clm.urdf_xml == urdf_text


def test_build_model_alone_names_the_unsupported_joint_and_the_loader(urdf_text):
    """``build_model`` does not reduce: a continuous joint there is refused, naming the joint,
    its type and the loader that makes it revolute."""
    text = _replace_once(
        urdf_text,
        '<joint name="limb1_r1" type="revolute">',
        '<joint name="limb1_r1" type="continuous">',
    )
    with pytest.raises(
        pp.UrdfError,
        match=r"joint 'limb1_r1' has URDF type 'continuous': .*expected revolute or prismatic "
        r"joints .*load it with prru_pin.load_model",
    ):
        build_model(text)
    assert pp.load_model_from_string(text).joint_kind("limb1_r1") == "revolute"


def test_locked_joint_on_the_shipped_urdf_is_held_and_listed(urdf_text):
    """``locked`` works on a URDF (not only an SDF): limb 3's carriage is held at 0, its
    transmission ignored, and the 3-PRRU keeps two actuators (its three-component <ik_task>
    removed: it needs three)."""
    text, n = re.subn(r"<ik_task [^>]*/>", "", urdf_text)
    assert n == 1
    clm = pp.load_model_from_string(text, locked=["limb3_p"])
    assert clm.actuated_joints == ("limb1_p", "limb2_p")
    assert clm.held_joints == (("limb3_p", 0.0, "locked"),)
    assert any("limb3_p_transmission (limb3_p)" in n for n in clm.notes)
