"""Tests of :mod:`prru_pin.formats.mjcf_export`: the MJCF of a nominal or calibrated closed-loop
model.

Each written file is reloaded through the package's MJCF loader (its forward kinematics must be
the model's) and, where the ``mujoco`` package is installed, compiled by MuJoCo itself: at the
model's assembled configurations every ``connect``/``weld`` row of ``efc_pos`` vanishes and the
measured site sits where the model's measured frame is.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import pinocchio as pin
import pytest
from conftest import Lazy

import prru_pin as pp
from prru_pin.closures import LoopClosure
from prru_pin.error_model import build_error_model
from prru_pin.exceptions import InvalidValueError, UrdfError
from prru_pin.formats.mjcf_export import (
    HINGE_LEVER,
    mjcf_fk_difference,
    mjcf_measured_site,
    mjcf_string,
)
from prru_pin.kinematics import measured_pose, sample_workspace
from prru_pin.library import load_mechanism
from prru_pin.loading import load_model, load_model_from_string

#: Reload and MuJoCo agreement [m, rad]: the file's numbers are exact (repr), so what is left is
#: the rotation -> quaternion -> rotation round trip, poses composed in another order, and the two
#: FK solves closed to 1e-14 (sample_workspace's polish; 4e-15 measured over the library); 1e-12 is
#: the export check's bound (issue 17), three orders of magnitude above what is measured.
SAME = 1e-12
#: Perturbation of every placement component of a calibrated-like model: 1 mm / 1 mrad.
CALIBRATION_ERROR = 1e-3
#: Equations MuJoCo writes per closure type (a hinge: two 3-row connects; a weld: 3 + 3).
MUJOCO_ROWS = {"3d": 3, "6d": 6, "revolute": 6}


#: A four-bar closed to the ground: a hinge closure whose frame_b is a link fixed to the base
#: (sites in MJCF's worldbody), the measured frame turned off its body.
FOURBAR = """<robot name="fourbar">
  <link name="base"/><link name="crank"/><link name="coupler"/><link name="rocker"/>
  <link name="rocker_end"/><link name="ground_pivot"/><link name="tool"/>
  <joint name="crank_joint" type="revolute"><parent link="base"/><child link="crank"/>
    <axis xyz="0 0 1"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="coupler_joint" type="revolute"><parent link="crank"/><child link="coupler"/>
    <origin xyz="0.1 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="rocker_joint" type="revolute"><parent link="coupler"/><child link="rocker"/>
    <origin xyz="0 0.3 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="rocker_end_joint" type="fixed"><parent link="rocker"/><child link="rocker_end"/>
    <origin xyz="0.35 0 0"/></joint>
  <joint name="ground_joint" type="fixed"><parent link="base"/><child link="ground_pivot"/>
    <origin xyz="0.45 0.3 0" rpy="0 0 0.4"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="coupler"/><child link="tool"/>
    <origin xyz="0.05 0.15 0.02" rpy="0.1 0 0"/></joint>
  <transmission name="t"><joint name="crank_joint"/></transmission>
  <loop_closure name="pivot" type="revolute" frame_a="rocker_end" frame_b="ground_pivot"/>
  <measured_frame link="tool"/>
</robot>
"""


def _calibrated(nominal: pp.ClosedLoopModel, seed: int) -> pp.ClosedLoopModel:
    """The model with every error parameter drawn at CALIBRATION_ERROR (seeded), assembled."""
    em = build_error_model(nominal)
    params = np.random.default_rng(seed).normal(0.0, CALIBRATION_ERROR, em.n)
    return em.apply(params)


@pytest.fixture(scope="module")
def models(clm, library) -> dict[str, pp.ClosedLoopModel]:
    """The shipped 3-PRRU (6-D closures), calibrated-like copies of it, of a ball-closure 3-PRS
    and of a hinge-closure five-bar, the Delta (unaligned axes), a four-bar closed to the
    ground, and the UR5 (inertias, no closure). Each built on first use: the Delta's error model
    costs seconds, and `make test-fast` runs none of its tests."""
    builders = {
        "3-PRRU": lambda: clm,
        "3-PRRU-calibrated": lambda: _calibrated(clm, 1),
        "3-PRS-ball-calibrated": lambda: _calibrated(library["3-PRS-ball"], 2),
        "5-bar-hinge-calibrated": lambda: _calibrated(library["5-bar-hinge"], 3),
        "Delta-calibrated": lambda: _calibrated(library["Delta"], 4),
        "fourbar-ground-calibrated": lambda: _calibrated(load_model_from_string(FOURBAR), 5),
        "UR5": lambda: library["UR5"],
    }
    return Lazy(lambda name: builders[name]())


NAMES = [
    "3-PRRU",
    "3-PRRU-calibrated",
    "3-PRS-ball-calibrated",
    "5-bar-hinge-calibrated",
    "Delta-calibrated",
    "fourbar-ground-calibrated",
    "UR5",
]


def _samples(clm: pp.ClosedLoopModel, n: int = 6) -> pp.WorkspaceSamples:
    """n assembled poses over half of each actuator range about home (seeded)."""
    lim = clm.actuator_limits
    return sample_workspace(clm, n, seed=11, half_range=0.25 * (lim[:, 1] - lim[:, 0]))


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_reload_reproduces_the_forward_kinematics(models, name):
    clm = models[name]
    position, orientation = mjcf_fk_difference(clm, mjcf_string(clm), _samples(clm).actuators)
    assert position < SAME
    assert orientation < SAME


def test_calibrated_model_differs_from_the_nominal_one(models):
    """The calibrated-like model is a real change: the nominal 3-PRRU's FK is 1e-4 m or more
    away from the calibrated file's (1 mm errors), so the reload check above can fail."""
    nominal, calibrated = models["3-PRRU"], models["3-PRRU-calibrated"]
    rows = _samples(calibrated).actuators
    position, orientation = mjcf_fk_difference(nominal, mjcf_string(calibrated), rows)
    assert position > 1e-4
    assert orientation > 1e-4


def test_a_changed_number_is_seen(models):
    clm = models["5-bar-hinge-calibrated"]
    root = ET.fromstring(mjcf_string(clm))
    body = root.find(".//body")
    assert body is not None
    x, y, z = (float(v) for v in body.get("pos", "").split())
    body.set("pos", f"{x + 1e-4!r} {y!r} {z!r}")  # one limb's base 0.1 mm off
    position, _ = mjcf_fk_difference(clm, ET.tostring(root, encoding="unicode"), [[0.1, -0.1]])
    assert position > 1e-5


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_mujoco_equalities_hold_at_the_models_configurations(models, name):
    mujoco = pytest.importorskip(
        "mujoco", reason="MuJoCo checks the equalities (pip install mujoco)"
    )
    clm = models[name]
    mj_model = mujoco.MjModel.from_xml_string(mjcf_string(clm))
    mj_data = mujoco.MjData(mj_model)
    site = mjcf_measured_site(clm)
    address = {mj_model.joint(j).name: int(mj_model.jnt_qposadr[j]) for j in range(mj_model.njnt)}
    assert sorted(address) == sorted(list(clm.model.names)[1:])
    equality = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)

    def forward(q: np.ndarray) -> np.ndarray:
        """MuJoCo's equality rows of efc_pos at the model's configuration q (nq,) [m or rad]."""
        for joint, adr in address.items():
            mj_data.qpos[adr] = q[clm.model.idx_qs[clm.model.getJointId(joint)]]
        mujoco.mj_forward(mj_model, mj_data)
        rows = [r for r in range(mj_data.nefc) if mj_data.efc_type[r] == equality]
        return mj_data.efc_pos[rows]

    samples = _samples(clm)
    for q in samples.q:
        violation = forward(q)
        assert len(violation) == sum(MUJOCO_ROWS[c.type] for c in clm.closures)
        if len(violation):
            assert np.abs(violation).max() < SAME
        oMplatform = measured_pose(clm, q)
        assert np.abs(mj_data.site(site).xpos - oMplatform.translation).max() < SAME
        rotation = mj_data.site(site).xmat.reshape(3, 3)
        assert np.abs(rotation - oMplatform.rotation).max() < SAME
    if clm.closures:  # off the loops (passive joints moved by 1 mrad or 1 mm) MuJoCo sees it
        q = samples.q[0].copy()
        q[clm.passive_idx] += 1e-3
        assert np.abs(forward(q)).max() > 1e-5


@pytest.mark.parametrize("actuator", ["position", "motor"], ids=["position", "motor"])
def test_actuators(models, actuator):
    mujoco = pytest.importorskip("mujoco", reason="MuJoCo reads the actuators (pip install mujoco)")
    clm = models["3-PRRU-calibrated"]
    text = mjcf_string(clm, actuator=actuator, kp=250.0)
    mj_model = mujoco.MjModel.from_xml_string(text)
    driven = [mj_model.joint(mj_model.actuator_trnid[k, 0]).name for k in range(mj_model.nu)]
    assert driven == list(clm.actuated_joints)
    affine = int(mujoco.mjtBias.mjBIAS_AFFINE)  # a position servo's bias: -kp q
    for k in range(mj_model.nu):
        if actuator == "position":
            assert mj_model.actuator_biastype[k] == affine
            assert mj_model.actuator_gainprm[k, 0] == 250.0  # the written number, read back
            assert np.array_equal(mj_model.actuator_ctrlrange[k], clm.actuator_limits[k])
        else:
            assert mj_model.actuator_biastype[k] != affine
    # the package's reader takes the same actuated joints back, in order
    assert mjcf_fk_difference(clm, text, _samples(clm, 2).actuators)[0] < SAME


def test_inertias_and_limits_are_the_models(models, tmp_path):
    """The UR5's inertias (Pinocchio's merge of its links) and joint limits [rad] are written
    and read back exactly."""
    clm = models["UR5"]
    text = mjcf_string(clm)
    assert "No inertia in the model" not in text
    path = tmp_path / "ur5.xml"
    path.write_text(text, encoding="utf-8")
    reloaded = load_model(path, measured_frame=mjcf_measured_site(clm), prune=False)
    # the same doubles: repr written, radians (<compiler angle="radian">) read
    assert np.array_equal(reloaded.actuator_limits, clm.actuator_limits)
    for joint in clm.actuated_joints:
        ours = clm.model.inertias[clm.model.getJointId(joint)]
        theirs = reloaded.model.inertias[reloaded.model.getJointId(joint)]
        # the same doubles through repr and two parsers; 1e-12 for the re-expression Pinocchio
        # does on parsing (about the centre of mass, kg m^2 of order 1e-2)
        assert ours.mass == pytest.approx(theirs.mass, rel=0, abs=1e-12)
        assert np.allclose(ours.lever, theirs.lever, rtol=0, atol=1e-12)
        assert np.allclose(ours.inertia, theirs.inertia, rtol=0, atol=1e-12)


def test_default_inertia_is_stated(models):
    text = mjcf_string(models["3-PRRU"])
    assert "No inertia in the model for bodies" in text
    assert 'mass="0.001"' in text


def test_closures_become_equalities(models):
    """A 6-D closure is a weld of two sites, a ball one connect, a hinge two connects whose
    second sites are HINGE_LEVER along each frame's z axis."""
    cases = [
        ("3-PRRU", "weld", 1),
        ("3-PRS-ball-calibrated", "connect", 1),
        ("5-bar-hinge-calibrated", "connect", 2),
    ]
    for name, tag, per_closure in cases:
        clm = models[name]
        root = ET.fromstring(mjcf_string(clm))
        elements = list(root.iterfind("equality/*"))
        assert [el.tag for el in elements] == [tag] * per_closure * len(clm.closures)
        assert all(el.get("body1") is None and el.get("site1") for el in elements)
    hinge = models["5-bar-hinge-calibrated"]
    sites = {el.get("name"): el for el in ET.fromstring(mjcf_string(hinge)).iter("site")}
    closure = hinge.closures[0]
    origin = np.array([float(v) for v in sites[closure.frame_a].get("pos", "").split()])
    lever = np.array([float(v) for v in sites[f"{closure.frame_a}_z"].get("pos", "").split()])
    z_axis = hinge.model.frames[closure.frame_a_id].placement.rotation[:, 2]
    assert np.allclose(lever - origin, HINGE_LEVER * z_axis, rtol=0, atol=1e-15)


CLASH = """<robot name="clash">
  <link name="base"/>
  <link name="arm"><inertial><mass value="2.0"/><origin xyz="0.1 0 0"/>
    <inertia ixx="0.01" ixy="0.001" ixz="0" iyy="0.02" iyz="0" izz="0.025"/></inertial></link>
  <link name="tip"/>
  <joint name="arm" type="revolute">
    <parent link="base"/><child link="arm"/><origin xyz="0 0 0.1" rpy="0.1 0.2 0.3"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <joint name="tip_joint" type="prismatic">
    <parent link="arm"/><child link="tip"/><origin xyz="0.3 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-0.1" upper="0.1" effort="1" velocity="1"/>
  </joint>
  <transmission name="t1"><joint name="arm"/></transmission>
  <transmission name="t2"><joint name="tip_joint"/></transmission>
  <measured_frame link="tip"/>
</robot>
"""


def test_names_shared_by_a_link_and_a_joint():
    """Link ``arm`` and joint ``arm``: the body is ``arm_body``; the measured frame ``tip`` is a
    body's own frame: its site is ``tip_site``; the file reloads to the same robot."""
    clm = load_model_from_string(CLASH)
    text = mjcf_string(clm)
    bodies = [el.get("name") for el in ET.fromstring(text).iter("body")]
    assert bodies == ["arm_body", "tip"]
    assert mjcf_measured_site(clm) == "tip_site"
    rows = np.array([[0.5, 0.05], [-0.7, -0.08]])
    position, orientation = mjcf_fk_difference(clm, text, rows)
    assert position < SAME
    assert orientation < SAME


@dataclass(frozen=True, eq=False)
class _PlanarClosure(LoopClosure):
    """A closure type MJCF has no equality for (never registered: only written)."""

    type: ClassVar[str] = "planar"
    dim: ClassVar[int] = 3
    anchor_components: ClassVar[tuple[int, ...]] = (0, 1, 5)

    def residual(self, aMb: pin.SE3) -> np.ndarray:
        return np.zeros(3)

    def jacobian(self, aMb: pin.SE3) -> np.ndarray:
        return np.zeros((3, 6))


def test_refuses_a_closure_mjcf_cannot_express(clm):
    c = clm.closures[0]
    odd = _PlanarClosure("slot", c.frame_a, c.frame_b, c.frame_a_id, c.frame_b_id)
    with pytest.raises(InvalidValueError, match=r"loop closure 'slot'.*'planar'.*3d \(connect\)"):
        mjcf_string(replace(clm, closures=(odd, *clm.closures[1:])))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"actuator": "torque"}, r"actuator = 'torque' is invalid; expected one of position"),
        ({"kp": 0.0}, r"kp = 0.0 is invalid"),
        ({"kp": float("nan")}, r"kp = nan is invalid"),
    ],
    ids=["actuator", "kp-zero", "kp-nan"],
)
def test_refuses_bad_options(clm, kwargs, match):
    with pytest.raises(InvalidValueError, match=match):
        mjcf_string(clm, **kwargs)


@pytest.mark.parametrize(
    "rows",
    [np.zeros(3), np.zeros((2, 2)), np.full((1, 3), np.nan)],
    ids=["one-row-1d", "two-columns", "nan"],
)
def test_difference_refuses_bad_actuator_rows(clm, rows):
    with pytest.raises(InvalidValueError, match=r"actuators = .* an \(N, 3\) array"):
        mjcf_fk_difference(clm, mjcf_string(clm), rows)


def test_difference_refuses_other_actuators(models):
    clm = models["5-bar-hinge-calibrated"]
    root = ET.fromstring(mjcf_string(clm))
    block = root.find("actuator")
    assert block is not None
    block[:] = list(reversed(block))  # the same joints, driven in the other order
    with pytest.raises(UrdfError, match=r"<MJCF export>: actuated joints \['limb2_a', 'limb1_a'\]"):
        mjcf_fk_difference(clm, ET.tostring(root, encoding="unicode"), [[0.0, 0.0]])


def test_difference_refuses_a_file_without_the_models_joints(models):
    other = mjcf_string(load_mechanism("3-PRS-ball"))  # a site 'platform' too
    with pytest.raises(UrdfError, match=r"<MJCF export>: does not reload as the model: unknown"):
        mjcf_fk_difference(models["5-bar-hinge-calibrated"], other, [[0.0, 0.0]])
