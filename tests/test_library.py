"""Tests of :mod:`prru_pin.library`: every mechanism loads, is assembled at home, closes its loops
over its workspace, round-trips FK and IK, and has the closure rank its architecture says.

Expected figures are the mechanisms' own (counted by hand from the joints and loops in the xacro
files, not read from the code under test): the closure Jacobian of a non-redundant mechanism has
full row rank; a planar loop closed by a 6-D closure has rank 3 of 6 (the out-of-plane rows hold
at every configuration), a hinge (5-row) closure of a planar loop rank 2 of 5; the Delta's rank is
its 18 passive joints (3 DOF from 21 joints) of 30 rows.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

import prru_pin as pp
from prru_pin.library import (
    MECHANISMS,
    mechanism,
    mechanism_names,
    mechanism_path,
)

#: Closure residual of an assembled home and of every solve (the library's CLOSURE_TOL).
CLOSURE_TOL = 1e-12
#: FK/IK round trips: both solves stop at 1e-12 residual; 1e-8 leaves room for closure
#: condition numbers up to ~1e3 and task condition numbers up to ~1e2.
ROUND_TRIP = 1e-8

#: name -> (actuated, passive, closure rows, closure rank at a generic pose), counted from the
#: files.
EXPECTED = {
    "3-PRRU": (3, 12, 12, 12),
    "3-PRS": (3, 12, 12, 12),  # S = 3R per limb: 4 passive per limb
    "3-PRS-ball": (3, 6, 6, 6),  # limb 1: R + S, limbs 2, 3: R; two 3-row ball closures
    "6-UPS": (6, 30, 30, 30),  # U (2) + S (3) passive per leg
    "6-UPS-ball": (6, 15, 15, 15),  # leg 1: U + S, legs 2..6: U; five ball closures
    "3-RUU": (3, 12, 12, 12),
    "Delta": (3, 18, 30, 18),  # 6 passive per limb; 3 parallelograms + 2 platform closures
    "3-RRR": (3, 6, 12, 6),  # two planar 6-D closures: rank 3 each
    "5-bar": (2, 3, 6, 3),  # one planar 6-D closure
    "5-bar-hinge": (2, 2, 5, 2),  # one planar hinge closure
    "UR5": (6, 0, 0, 0),
    "UR10": (6, 0, 0, 0),
    "Panda": (7, 0, 0, 0),
}
SERIAL = {m.name for m in MECHANISMS if m.serial}


@pytest.fixture(scope="module")
def models(library) -> dict[str, pp.ClosedLoopModel]:
    return {name: library[name] for name in mechanism_names()}


def _samples(clm: pp.ClosedLoopModel, n: int, seed: int) -> np.ndarray:
    """(n, n_act) actuators within half of each actuator's range around home, seeded."""
    rng = np.random.default_rng(seed)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    half = 0.1 * (lim[:, 1] - lim[:, 0])
    lo, hi = np.maximum(home - half, lim[:, 0]), np.minimum(home + half, lim[:, 1])
    return rng.uniform(lo, hi, (n, len(home)))


def test_the_library_lists_every_expected_mechanism():
    assert set(mechanism_names()) == set(EXPECTED)
    assert mechanism_names()[0] == "3-PRRU"


def test_names_ignore_case():
    assert mechanism("6-ups").name == "6-UPS"


def test_unknown_name_lists_the_library():
    with pytest.raises(pp.UnknownNameError, match=r"unknown mechanism 'stewart'; valid: 3-PRRU"):
        mechanism_path("stewart")


@pytest.mark.parametrize("name", sorted(EXPECTED), ids=sorted(EXPECTED))
def test_path_is_a_file(name):
    path = mechanism_path(name)
    assert path.is_file()
    assert path.name.endswith(".urdf") if name in SERIAL else path.name.endswith(".urdf.xacro")


def test_the_3prru_is_the_shipped_xacro():
    assert mechanism_path("3-PRRU") == pp.locate_urdf("prru.urdf.xacro")


def test_variants_share_their_file():
    assert mechanism_path("3-PRS-ball") == mechanism_path("3-PRS")
    assert mechanism_path("6-UPS-ball") == mechanism_path("6-UPS")
    assert mechanism_path("5-bar-hinge") == mechanism_path("5-bar")


@pytest.mark.parametrize("name", sorted(EXPECTED), ids=sorted(EXPECTED))
def test_loads_with_its_declarations(models, name):
    clm = models[name]
    n_act, n_pas, rows, _ = EXPECTED[name]
    assert (len(clm.actuated_joints), len(clm.passive_joints), clm.n_constraints) == (
        n_act,
        n_pas,
        rows,
    )
    if name not in SERIAL:
        assert clm.measured_frame == "platform"
        assert len(clm.task) == n_act  # a declared <ik_task>, one component per actuator


@pytest.mark.parametrize("name", sorted(EXPECTED), ids=sorted(EXPECTED))
def test_home_is_assembled(models, name):
    clm = models[name]
    if name not in SERIAL:  # every joint 0 at home, assembled on the nominal placements
        np.testing.assert_array_equal(clm.q_home, np.zeros(clm.nq))
    residual = pp.closure_residual(clm, clm.q_home)
    assert np.max(np.abs(residual), initial=0.0) <= CLOSURE_TOL


@pytest.mark.parametrize("name", sorted(EXPECTED), ids=sorted(EXPECTED))
def test_closure_rank_at_a_generic_pose(models, name):
    clm = models[name]
    _, n_pas, rows, rank = EXPECTED[name]
    if not rows:
        return
    fk = pp.solve_forward_kinematics(clm, _samples(clm, 1, seed=7)[0])
    J = pp.closure_jacobian(clm, fk.q)
    sv = np.linalg.svd(J, compute_uv=False)
    # rank decision at 1e-9 of the largest (the package's rule): dependent rows sit at ~1e-16
    assert int(np.sum(sv > 1e-9 * sv[0])) == rank
    # the passive joints alone have that rank too: FK is determined (no passive mobility)
    sv_p = np.linalg.svd(J[:, clm.passive_idx], compute_uv=False)
    assert int(np.sum(sv_p > 1e-9 * sv_p[0])) == min(rank, n_pas) == n_pas


@pytest.mark.parametrize("name", sorted(EXPECTED), ids=sorted(EXPECTED))
def test_fk_closes_the_loops_over_the_workspace(models, name):
    clm = models[name]
    for a in _samples(clm, 5, seed=1):
        fk = pp.solve_forward_kinematics(clm, a)
        assert fk.closure_residual <= CLOSURE_TOL
        np.testing.assert_allclose(fk.q[clm.actuated_idx], a, rtol=0, atol=0)


@pytest.mark.parametrize(
    "name", sorted(set(EXPECTED) - {"Panda"}), ids=sorted(set(EXPECTED) - {"Panda"})
)
def test_fk_ik_round_trip(models, name):
    """FK of actuators, then IK of the task components of that pose, gives the actuators back."""
    clm = models[name]
    task = pp.kinematics.default_task(clm)
    idx = [("x", "y", "z", "rx", "ry", "rz").index(c) for c in task]
    for a in _samples(clm, 3, seed=2):
        fk = pp.solve_forward_kinematics(clm, a)
        target = pp.pose_components(fk.oMplatform)[idx]
        ik = pp.solve_inverse_kinematics(clm, target)
        np.testing.assert_allclose(ik.actuators, a, rtol=0, atol=ROUND_TRIP)
        np.testing.assert_allclose(
            pp.pose_components(ik.oMplatform), pp.pose_components(fk.oMplatform), atol=ROUND_TRIP
        )


def test_seven_actuators_have_no_default_task(models):
    """The Panda has 7 actuators for 6 pose components: IK without a task is refused."""
    with pytest.raises(pp.InvalidValueError, match=r"expected 7 names among x, y, z"):
        pp.solve_inverse_kinematics(models["Panda"], np.zeros(7))


def test_panda_fingers_are_frozen_and_the_arm_actuated(models):
    clm = models["Panda"]
    assert clm.actuated_joints == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert clm.nq == 7  # the two finger joints are fixed: their links are frames
    assert clm.model.existFrame("panda_leftfinger")
    # the declared home is within the joint limits (joint 4 has no 0 there)
    lim = clm.actuator_limits
    assert np.all((lim[:, 0] <= clm.q_home) & (clm.q_home <= lim[:, 1]))


def test_serial_arm_is_the_file_as_loaded_by_the_package(models):
    """The library's UR5 is the example-robot-data file loaded by load_model, at another home."""
    ur5 = models["UR5"]
    direct = pp.load_model(mechanism_path("UR5"), measured_frame="tool0")
    q = ur5.q_home
    a = pp.solve_forward_kinematics(ur5, q).oMplatform
    b = pp.solve_forward_kinematics(direct, q).oMplatform
    np.testing.assert_allclose(a.homogeneous, b.homogeneous, rtol=0, atol=1e-15)
    assert ur5.actuated_joints == direct.actuated_joints


def test_a_user_mechanism_from_the_macros(tmp_path):
    """The macros, included from a user's own xacro (absolute path), give the joints they name:
    here a serial chain P, U, S, every joint actuated, with a frame as the measured one."""
    macros = mechanism_path("3-PRS").parent / "macros.xacro"
    text = f"""<?xml version="1.0"?>
<robot name="user" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:include filename="{macros}"/>
  <link name="base"/>
  <xacro:prismatic name="slide" parent="base" child="carriage" lower="-0.1" upper="0.1"/>
  <xacro:universal name="u" parent="carriage" child="arm" xyz="0 0 0.2"/>
  <xacro:spherical name="s" parent="arm" child="hand" xyz="0.3 0 0"/>
  <xacro:frame name="tool" parent="hand" xyz="0 0 0.05"/>
  <xacro:actuated joint="slide"/> <xacro:actuated joint="u_1"/> <xacro:actuated joint="u_2"/>
  <xacro:actuated joint="s_1"/> <xacro:actuated joint="s_2"/> <xacro:actuated joint="s_3"/>
  <measured_frame link="tool"/>
  <xacro:closure name="unused" frame_a="carriage" frame_b="hand" type="3d"/>
</robot>
"""
    path = tmp_path / "user.urdf.xacro"
    path.write_text(text)
    # the closure macro writes the declaration; drop it to load the chain as a serial arm
    import xacro

    xml = xacro.process_file(str(path)).toprettyxml()
    root = ET.fromstring(xml)
    (closure,) = root.findall("loop_closure")
    assert closure.attrib == {
        "name": "unused",
        "type": "3d",
        "frame_a": "carriage",
        "frame_b": "hand",
    }
    root.remove(closure)
    clm = pp.load_model_from_string(ET.tostring(root, encoding="unicode"))
    assert clm.actuated_joints == ("slide", "u_1", "u_2", "s_1", "s_2", "s_3")
    assert [clm.joint_kind(j) for j in clm.actuated_joints] == ["prismatic"] + ["revolute"] * 5
    axes = [clm.joint_axis(j) for j in ("s_1", "s_2", "s_3")]
    np.testing.assert_array_equal(axes, np.eye(3))  # the S: x, y, z of its frame
    fk = pp.solve_forward_kinematics(clm, np.zeros(6))
    np.testing.assert_allclose(fk.oMplatform.translation, [0.3, 0.0, 0.25], atol=1e-15)


def test_every_shipped_file_is_package_data():
    """The wheel ships what the library names: each shipped file (and the macros) matches a glob
    of pyproject's package-data for its package (``prru_pin.urdf``, or for the mechanisms folder
    ``prru_pin.urdf.mechanisms``, which is listed among the packages; read from the text:
    tomllib is Python 3.11+)."""
    import fnmatch
    import re
    from pathlib import Path

    text = (Path(__file__).parents[1] / "pyproject.toml").read_text()

    def globs(package: str) -> list[str]:
        (line,) = [ln for ln in text.splitlines() if ln.startswith(f'"{package}" = [')]
        return re.findall(r'"([^"]+)"', line.split("=", 1)[1])

    packages = re.search(r"^packages = \[(.*?)\]", text, flags=re.M | re.S)
    assert packages and '"prru_pin.urdf.mechanisms"' in packages.group(1)
    files = {m.file for m in MECHANISMS if not m.serial} | {"mechanisms/macros.xacro"}
    for f in sorted(files):
        folder, name = f.rsplit("/", 1) if "/" in f else ("", f)
        package = "prru_pin.urdf" + (f".{folder}" if folder else "")
        # setuptools' globs: "*" never crosses a "/", and the names here have none
        assert any(fnmatch.fnmatch(name, g) for g in globs(package)), (f, package)
    assert not any(fnmatch.fnmatch("prs.urdf.xacro", g) for g in globs("prru_pin"))  # can fail
