"""Rounded geometry: a redundant mechanism exported with 6 significant digits loads with a warning,
the solvers refuse it, and :func:`prru_pin.repair.repair_geometry` closes it.

The files are the library's redundant mechanisms (planar 5-bar and 3-RRR closed by 6-D closures,
the Delta's parallelograms) with their base placements tilted out of the plane (so that rounding
breaks the planarity the redundancy rests on), and the spherical 3-RRR of ``tests/data/spherical``,
every joint origin written with 6 significant digits, as an exporter writes them.
"""

from __future__ import annotations

import re
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import xacro

from prru_pin.exceptions import ConvergenceError, InvalidValueError, PrruWarning
from prru_pin.kinematics import closure_residual, solve_forward_kinematics
from prru_pin.library import load_mechanism, mechanism_path
from prru_pin.loading import load_model_from_string
from prru_pin.model import CAUTION_INCONSISTENT
from prru_pin.repair import repair_geometry

DIGITS = 6
# Rounding a number below 1 (coordinates [m]) to 6 significant digits moves it by <= 5e-7; an
# angle below 10 rad (rpy) by <= 5e-6. The repaired geometry is compared with the exact one
# within twice that: the repair's change is itself of the size of the rounding.
ROUNDED_LENGTH = 1e-6
ROUNDED_ANGLE = 1e-5
# Residual of rounded loops: 6 digits leave 1e-8 .. 1e-5 (measured 3.6e-8 .. 1.7e-6), far above
# the solver's tolerance and below the rounding level the loader accepts (1e-4).
MIN_ROUNDED_RESIDUAL = 1e-9
# The repair closes every pose to a tenth of the solver's tolerance (CLOSURE_TOL = 1e-12).
REPAIRED_RESIDUAL = 1e-13
CLOSURE_TOL = 1e-12
SPHERICAL = Path(__file__).parent / "data" / "spherical"
TILT = (0.3, -0.2, 0.1)  # rad: a generic orientation of the mechanism's plane


def _tilted(name: str, digits: int | None) -> str:
    """The mechanism's expanded xacro, its base placements tilted by :data:`TILT`, every joint
    origin written with ``digits`` significant digits (None: repr, exact)."""
    root = ET.fromstring(xacro.process_file(str(mechanism_path(name))).toprettyxml(indent="  "))
    children = {j.find("child").get("link") for j in root.findall("joint")}  # type: ignore[union-attr]
    (base,) = {str(link.get("name")) for link in root.findall("link")} - children
    oMtilt = pin.SE3(pin.rpy.rpyToMatrix(*TILT), np.array([0.01, 0.02, 0.03]))

    def text(values) -> str:
        return " ".join(repr(float(v)) if digits is None else f"{v:.{digits}g}" for v in values)

    for joint in root.findall("joint"):
        origin = joint.find("origin")
        assert origin is not None  # the library writes every origin
        rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
        xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()]
        placement = pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz))
        if joint.find("parent").get("link") == base:  # type: ignore[union-attr]
            placement = oMtilt * placement
        origin.set("xyz", text(placement.translation))
        origin.set("rpy", text(pin.rpy.matrixToRpy(placement.rotation)))
    return ET.tostring(root, encoding="unicode")


def _rounded_file(name: str, digits: int | None) -> str:
    """A test mechanism of ``tests/data/spherical`` (written at repr precision) with every
    ``xyz`` / ``rpy`` number written with ``digits`` significant digits (None: as it is)."""
    xml = (SPHERICAL / f"{name}.urdf").read_text()
    if digits is None:
        return xml

    def rounded(m: re.Match) -> str:
        return (
            f'{m.group(1)}="' + " ".join(f"{float(v):.{digits}g}" for v in m.group(2).split()) + '"'
        )

    return re.sub(r'\b(xyz|rpy)="([^"]*)"', rounded, xml)


def _text(name: str, digits: int | None) -> str:
    """The library's redundant mechanisms tilted (:func:`_tilted`), the spherical test
    mechanisms as written (:func:`_rounded_file`)."""
    return (
        _tilted(name, digits)
        if name in ("5-bar", "3-RRR", "Delta")
        else _rounded_file(name, digits)
    )


def _rounded(name: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PrruWarning)
        return load_model_from_string(_text(name, DIGITS))


# the spherical 3-RRR (agile-eye-like, all nine axes through one point, 6-D closures) stands for
# the onshape export of an overconstrained spherical mechanism
MECHANISMS = pytest.mark.parametrize("name", ["5-bar", "3-RRR", "Delta", "spherical_3rrr"])


@MECHANISMS
def test_rounded_loops_load_with_a_warning_naming_residual_and_closure(name):
    with pytest.warns(
        PrruWarning,
        match=rf"{CAUTION_INCONSISTENT}: .*least-squares residual \d\.\de-\d\d \(worst: \w+, "
        r".*repair_geometry",
    ):
        clm = load_model_from_string(_text(name, DIGITS))
    (caution,) = clm.cautions
    assert any(c.name in caution for c in clm.closures)
    left = np.max(np.abs(closure_residual(clm, clm.q_home)))
    assert MIN_ROUNDED_RESIDUAL < left <= 1e-4  # rounding level: loaded, not assembled
    exact = load_model_from_string(_text(name, None))  # the same file unrounded assembles
    assert exact.cautions == ()


def test_the_solvers_refuse_a_rounded_model_until_repaired():
    clm = _rounded("3-RRR")
    a = clm.q_home[clm.actuated_idx]
    with pytest.raises(ConvergenceError, match="forward kinematics"):
        solve_forward_kinematics(clm, a)
    fixed = repair_geometry(clm).model
    assert np.max(np.abs(solve_forward_kinematics(fixed, a).q - fixed.q_home)) < 1e-9  # rad


@MECHANISMS
def test_repair_closes_the_loops_within_the_rounding(name):
    clm = _rounded(name)
    fix = repair_geometry(clm)
    assert fix.residual_before > MIN_ROUNDED_RESIDUAL
    assert fix.residual_after <= REPAIRED_RESIDUAL
    repaired = fix.model
    assert repaired.cautions == ()
    assert np.max(np.abs(closure_residual(repaired, repaired.q_home))) <= CLOSURE_TOL
    # consistent everywhere, not only at the repair's poses: fresh seeded actuators that the
    # exact geometry reaches close on the repaired one too (to 1e-12, or FK raises)
    exact = load_model_from_string(_text(name, None))
    rng = np.random.default_rng(11)
    lim = repaired.actuator_limits
    home = repaired.q_home[repaired.actuated_idx]
    reached = 0
    for _ in range(6):
        a = np.clip(home + rng.uniform(-0.1, 0.1, len(home)) * (lim[:, 1] - lim[:, 0]), *lim.T)
        try:
            solve_forward_kinematics(exact, a)
        except ConvergenceError:
            continue  # out of reach of the mechanism itself
        solve_forward_kinematics(repaired, a)
        reached += 1
    assert reached >= 3
    for jid in range(1, exact.model.njoints):
        dM = exact.model.jointPlacements[jid].actInv(repaired.model.jointPlacements[jid])
        assert np.max(np.abs(dM.translation)) <= ROUNDED_LENGTH
        assert np.max(np.abs(pin.log3(dM.rotation))) <= ROUNDED_ANGLE


def test_repair_reports_parameter_by_parameter():
    fix = repair_geometry(_rounded("3-RRR"))
    changes = fix.changes()
    assert changes, "a rounded geometry needs a change"
    names = set(fix.error_model.names)
    assert all(n in names and u in ("m", "rad") for n, _, u in changes)
    sizes = [abs(c) for _, c, _ in changes]
    assert sizes == sorted(sizes, reverse=True)
    assert max(sizes) <= ROUNDED_ANGLE
    for name, change, _ in changes:  # the vector holds what the table says
        assert fix.parameters[fix.error_model.index(name)] == change
    notes = fix.notes()
    assert notes[0].startswith("geometry repaired: closure residual ")
    assert len(notes) == 1 + len(changes)
    assert changes[0][0] in fix.table()


@pytest.mark.parametrize("name", ["5-bar", "UR5"], ids=["closed-loops", "serial"])
def test_a_consistent_model_needs_no_repair(name):
    fix = repair_geometry(load_mechanism(name))
    assert fix.changes() == []
    assert fix.residual_before <= CLOSURE_TOL


def test_bad_pose_count_is_refused():
    with pytest.raises(InvalidValueError, match=r"poses = -1 is invalid"):
        repair_geometry(load_mechanism("5-bar"), poses=-1)


def test_inconsistency_beyond_rounding_is_refused_at_load():
    # 2 digits leave 4e-4, above the rounding level: the closures contradict each other
    with pytest.raises(ConvergenceError, match="loop closure did not converge"):
        load_model_from_string(_tilted("5-bar", 2))
