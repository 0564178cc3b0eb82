"""Loading files as exporters write them: missing limits, a start configuration, singular closures.

The rounded-geometry acceptance and its repair are tested in ``test_repair.py``.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import time
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import xacro

from prru_pin import loading
from prru_pin.exceptions import InvalidValueError, PrruWarning, UnknownNameError, UrdfError
from prru_pin.kinematics import closure_residual, sample_workspace
from prru_pin.library import mechanism_path
from prru_pin.loading import (
    DEFAULT_PRISMATIC_HALF_RANGE,
    DEFAULT_REVOLUTE_HALF_RANGE,
    SINGULAR_RTOL,
    load_model_from_string,
)
from prru_pin.model import CAUTION_SINGULAR, locate_urdf

# An assembled home closes to the solver's tolerance (CLOSURE_TOL).
CLOSURE_TOL = 1e-12
# A joint's limits are written with repr() and read back by urdfdom: exact to rounding.
LIMIT_TOL = 1e-12
# The start's actuated values are held by the assembly: exact; its passive ones move by at most
# the Newton correction of a start that is an exact solution (rounding of the closure, ~1e-15).
START_TOL = 1e-9


def _expanded(name: str, **args: str) -> ET.Element:
    """The root element of a library mechanism's expanded xacro."""
    doc = xacro.process_file(str(mechanism_path(name)), mappings=args)
    return ET.fromstring(doc.toprettyxml(indent="  "))


def _joint(root: ET.Element, name: str) -> ET.Element:
    return next(j for j in root.findall("joint") if j.get("name") == name)


def _text(root: ET.Element) -> str:
    return ET.tostring(root, encoding="unicode")


def _load_quietly(xml: str, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PrruWarning)
        return load_model_from_string(xml, **kwargs)


def _limits_of(clm, joint: str) -> tuple[float, float]:
    idx = int(clm.model.idx_qs[clm.model.getJointId(joint)])
    return float(clm.model.lowerPositionLimit[idx]), float(clm.model.upperPositionLimit[idx])


# ---------------------------------------------------------------------------- missing limits
@pytest.mark.parametrize(
    ("mechanism", "joint", "how", "expected"),
    [
        (
            "5-bar",
            "limb1_a",
            "no <limit>",
            (-DEFAULT_REVOLUTE_HALF_RANGE, DEFAULT_REVOLUTE_HALF_RANGE),
        ),
        (
            "5-bar",
            "limb1_a",
            "no bounds",
            (-DEFAULT_REVOLUTE_HALF_RANGE, DEFAULT_REVOLUTE_HALF_RANGE),
        ),
        ("5-bar", "limb1_a", "lower only", (-0.2, -0.2 + 2 * DEFAULT_REVOLUTE_HALF_RANGE)),
        (
            "3-PRS",
            "limb1_p",
            "no bounds",
            (-DEFAULT_PRISMATIC_HALF_RANGE, DEFAULT_PRISMATIC_HALF_RANGE),
        ),
    ],
    ids=["revolute-no-limit", "revolute-no-bounds", "revolute-one-bound", "prismatic-no-bounds"],
)
def test_missing_limits_get_a_stated_default_with_a_warning(mechanism, joint, how, expected):
    root = _expanded(mechanism)
    j = _joint(root, joint)
    limit = j.find("limit")
    assert limit is not None
    if how == "no <limit>":
        j.remove(limit)
    else:
        del limit.attrib["upper"]
        if how == "lower only":
            limit.set("lower", "-0.2")
        else:
            del limit.attrib["lower"]
    with pytest.warns(PrruWarning, match=rf"without lower/upper limits.*{joint} \["):
        clm = load_model_from_string(_text(root))
    assert _limits_of(clm, joint) == pytest.approx(expected, abs=LIMIT_TOL)
    assert any("without lower/upper limits" in n and joint in n for n in clm.notes)


def test_a_passive_joint_without_limits_is_a_note_not_a_warning():
    """The solvers never read a passive joint's range: its default is noted, not warned about
    (the Gepetto descriptions give no passive limits at all)."""
    root = _expanded("5-bar")
    j = _joint(root, "limb1_b")
    j.remove(j.find("limit"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrruWarning)
        clm = load_model_from_string(_text(root))
    expected = (-DEFAULT_REVOLUTE_HALF_RANGE, DEFAULT_REVOLUTE_HALF_RANGE)
    assert _limits_of(clm, "limb1_b") == pytest.approx(expected, abs=LIMIT_TOL)
    assert any(n.startswith("passive joints without") and "limb1_b" in n for n in clm.notes)


def test_limits_argument_overrides_the_file_and_silences_the_default():
    root = _expanded("5-bar")
    limit = _joint(root, "limb1_a").find("limit")
    assert limit is not None
    del limit.attrib["lower"], limit.attrib["upper"]
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrruWarning)  # the given range leaves nothing to default
        clm = load_model_from_string(_text(root), limits={"limb1_a": (-0.25, 0.35)})
    assert _limits_of(clm, "limb1_a") == pytest.approx((-0.25, 0.35), abs=LIMIT_TOL)
    assert tuple(clm.actuator_limits[0]) == pytest.approx((-0.25, 0.35), abs=LIMIT_TOL)
    assert any("limits given" in n and "limb1_a" in n for n in clm.notes)


@pytest.mark.parametrize(
    ("limits", "error", "match"),
    [
        (
            {"limb1_aa": (-1.0, 1.0)},
            UnknownNameError,
            r"unknown joint \(limits\) 'limb1_aa'; valid: limb1_a,",
        ),
        ({"limb1_a": (1.0, -1.0)}, InvalidValueError, r"limits of limb1_a .*lower < upper"),
        ({"limb1_a": (-math.inf, 1.0)}, InvalidValueError, r"limits of limb1_a .*finite"),
        (
            {"limb1_a": (1.0,)},
            InvalidValueError,
            r"limits of limb1_a = \(1.0,\) .*\(lower, upper\)",
        ),
    ],
    ids=["unknown-joint", "lower-above-upper", "not-finite", "one-number"],
)
def test_bad_limits_are_refused(limits, error, match):
    with pytest.raises(error, match=match):
        load_model_from_string(_text(_expanded("5-bar")), limits=limits)


def test_a_complete_file_loads_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error", PrruWarning)
        clm = load_model_from_string(_text(_expanded("5-bar")))
    assert clm.cautions == ()


# -------------------------------------------------------------------------- start configuration
def _turned_five_bar(angle: float) -> str:
    """A five-bar whose distal joints' origins are turned by ``angle`` about their axes: its
    assembled home (every joint 0 in the library's file) is at ``-angle`` for those joints."""
    root = _expanded("5-bar")
    for name in ("limb1_b", "limb2_b"):
        origin = _joint(root, name).find("origin")
        assert origin is not None
        origin.set("rpy", f"0 0 {angle}")
    return _text(root)


def test_start_gives_the_home_the_loops_are_closed_from():
    xml = _turned_five_bar(2.5)
    clm = load_model_from_string(xml, start={"limb1_b": -2.5, "limb2_b": -2.5})
    names = list(clm.model.names)[1:]
    home = dict(zip(names, clm.q_home, strict=True))
    assert home["limb1_b"] == pytest.approx(-2.5, abs=START_TOL)
    assert home["limb2_b"] == pytest.approx(-2.5, abs=START_TOL)
    assert np.max(np.abs(closure_residual(clm, clm.q_home))) <= CLOSURE_TOL
    # from the file's zero the solver closes the loops elsewhere (another assembly)
    other = load_model_from_string(xml)
    assert np.max(np.abs(other.q_home - clm.q_home)) > 0.1  # rad: a different configuration


@pytest.mark.parametrize(
    ("start", "error", "match"),
    [
        (
            {"limb1_bb": 0.0},
            UnknownNameError,
            r"unknown joint \(start\) 'limb1_bb'; valid: limb1_b,",
        ),
        ({"limb1_b": 3.5}, InvalidValueError, r"start limb1_b = 3.5 .*within its limits \[-3, 3\]"),
        ({"limb1_b": math.nan}, InvalidValueError, r"start limb1_b"),
    ],
    ids=["unknown-joint", "outside-limits", "nan"],
)
def test_bad_start_is_refused(start, error, match):
    with pytest.raises(error, match=match):
        load_model_from_string(_text(_expanded("5-bar")), start=start)


# ---------------------------------------------------------------------------- singular closures
def _underactuated_five_bar() -> str:
    """The five-bar with limb 2's actuator removed: 4 passive joints, 3 in-plane equations."""
    root = _expanded("5-bar")
    for trans in root.findall("transmission"):
        if any(j.get("name") == "limb2_a" for j in trans.iter("joint")):
            root.remove(trans)
    for task in root.findall("ik_task"):  # it names one component per actuator of the file
        root.remove(task)
    return _text(root)


def _free_spin_five_bar() -> str:
    """The five-bar closed by a ball (3d) on the hinge link: the hinge joint limb1_c turns about
    an axis through the ball's centre, so it spins without moving the closure."""
    root = _expanded("5-bar")
    for closure in root.iter("loop_closure"):
        closure.set("type", "3d")
    return _text(root)


@pytest.mark.parametrize(
    ("build", "joints"),
    [
        (_underactuated_five_bar, {"limb1_b", "limb1_c", "limb2_a", "limb2_b"}),
        (_free_spin_five_bar, {"limb1_c"}),
    ],
    ids=["underactuated", "free-spin"],
)
def test_singular_closures_warn_naming_the_null_space_joints(build, joints):
    with pytest.warns(PrruWarning, match=rf"{CAUTION_SINGULAR}: at home .* < {SINGULAR_RTOL:g}"):
        clm = load_model_from_string(build())
    (caution,) = clm.cautions
    named = re.search(r"passive joints (.*) move without", caution)
    assert named is not None
    assert set(named.group(1).split(", ")) == joints
    assert caution in clm.caution_hint()


def test_the_pose_sampling_error_names_the_singularity():
    clm = _load_quietly(_underactuated_five_bar())
    with pytest.raises(InvalidValueError, match=rf"only 0 of 1 found .*{CAUTION_SINGULAR}"):
        sample_workspace(clm, 1, seed=0)


# --------------------------------------------------------------------------------------------
# xacro evaluation is bounded: memory, time, output size, recursion, $(find)
# --------------------------------------------------------------------------------------------
def _xacro(tmp_path, body: str) -> str:
    """A xacro file with ``body`` inside its <robot>."""
    path = tmp_path / "hostile.urdf.xacro"
    path.write_text(
        '<?xml version="1.0"?>\n<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r">\n'
        f"{body}\n</robot>\n"
    )
    return str(path)


def test_a_xacro_building_a_huge_value_is_stopped_by_the_memory_bound(tmp_path, monkeypatch):
    # a smaller bound than the shipped 1 GiB keeps the test light; 512 MiB is 4 times over it
    monkeypatch.setattr(loading, "XACRO_MEMORY", 128 * 2**20)
    path = _xacro(tmp_path, "<link name=\"${'x' * (512 * 1024**2)}\"/>")
    with pytest.raises(UrdfError, match=r"hostile\.urdf\.xacro: xacro evaluation needed more "):
        loading.load_model(path)


def test_a_xacro_that_does_not_end_is_stopped_by_the_time_bound(tmp_path, monkeypatch):
    monkeypatch.setattr(loading, "XACRO_SECONDS", 0.5)
    # ~8 s of big-integer arithmetic on this machine, 16 times the bound
    path = _xacro(tmp_path, '<link name="l${7 ** (10 ** 7) % 3}"/>')
    started = time.perf_counter()
    with pytest.raises(UrdfError, match=r"xacro evaluation ran longer than 0\.5 s .*; stopped"):
        loading.load_model(path)
    # the child is stopped at the bound, not left to finish (4 s: slack for a loaded machine)
    assert time.perf_counter() - started < 4.0


def test_a_xacro_longer_than_the_output_bound_is_refused(monkeypatch):
    monkeypatch.setattr(loading, "XACRO_MAX_CHARS", 1000)
    with pytest.raises(UrdfError, match=r"xacro output is \d+ characters, more than 1000"):
        loading.load_model(locate_urdf("prru.urdf.xacro"))


def test_a_macro_that_calls_itself_is_named_as_recursion(tmp_path):
    path = _xacro(tmp_path, '<xacro:macro name="m"><xacro:m/></xacro:macro><xacro:m/>')
    with pytest.raises(UrdfError, match=r"xacro evaluation recursed too deeply \(a macro that"):
        loading.load_model(path)


def test_find_of_a_missing_package_names_it_and_the_way_out(tmp_path):
    path = _xacro(tmp_path, '<xacro:include filename="$(find my_arm_description)/arm.xacro"/>')
    with pytest.raises(
        UrdfError,
        match=r"\$\(find my_arm_description\): package 'my_arm_description' not found; \$\(find\) "
        r"needs a ROS package path .* pass that URDF",
    ):
        loading.load_model(path)


def test_a_xacro_child_that_dies_is_one_error(tmp_path, monkeypatch):
    # the forked child runs the patched function: it ends without sending anything
    monkeypatch.setattr(loading, "_xacro_outcome", lambda path, mappings: os._exit(3))
    with pytest.raises(UrdfError, match=r"xacro evaluation ended without a result \(exit code 3\)"):
        loading.load_model(locate_urdf("prru.urdf.xacro"))


def test_the_bounded_xacro_gives_the_same_text_as_xacro_itself():
    path = locate_urdf("prru.urdf.xacro")
    expected = xacro.process_file(str(path), mappings={}).toprettyxml(indent="  ")
    assert loading._read_source(path, None, None) == (str(path), expected)


def _children(pid: int) -> list[int]:
    """The live (not zombie) processes whose parent is ``pid`` (Linux /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended while listed
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_killed_loader_leaves_no_xacro_evaluation_running(tmp_path):
    # minutes of big-integer arithmetic: only the parent's death can end it within the test
    path = _xacro(tmp_path, '<link name="l${7 ** (10 ** 8) % 3}"/>')
    code = "import sys; from prru_pin.loading import load_model; load_model(sys.argv[1])"
    loader = subprocess.Popen([sys.executable, "-c", code, path])
    try:
        deadline = time.monotonic() + 60  # the loader's imports, on a loaded machine
        kids: list[int] = []
        while not kids and time.monotonic() < deadline and loader.poll() is None:
            kids = _children(loader.pid)
            time.sleep(0.05)
    finally:
        loader.kill()  # SIGKILL: no handler, no finally of the loader runs
        loader.wait()
    assert kids, "the loader forked no xacro evaluation"
    deadline = time.monotonic() + 10  # the kernel's SIGKILL to the child: at once, slack added
    while any(map(_alive, kids)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(map(_alive, kids)), f"xacro evaluation {kids} outlived its killed loader"
