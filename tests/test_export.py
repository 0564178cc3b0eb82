"""Tests of :mod:`prru_pin.formats.export`: every kind reloads within 1e-12 of the calibrated model,
a tampered file fails and leaves nothing, the xacro overlay through the real ``xacro`` package, the
model record through JSON, and overwriting."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import xacro
import yaml

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.exceptions import (
    ExportCheckError,
    InvalidValueError,
    OutputExistsError,
    OutputPathError,
    UrdfError,
)
from prru_pin.formats import export
from prru_pin.formats.measurements import write_json
from prru_pin.kinematics import measured_pose

#: The issue's figure: a reloaded export reproduces the calibrated model to 1e-12 m and rad
#: (17-digit numbers leave ~1e-15; measured 2e-16 .. 1.2e-15 on these models).
TOL = 1e-12

HAS_MJCF_EXPORT = importlib.util.find_spec("prru_pin.formats.mjcf_export") is not None
MJCF = pytest.param(
    "mjcf",
    marks=pytest.mark.skipif(
        not HAS_MJCF_EXPORT, reason="prru_pin.formats.mjcf_export not written yet"
    ),
    id="mjcf",
)
#: Per kind, a number of the written file that the tamper test changes (at its 1e-3 digit, so
#: the change is 1e-3 .. 9e-3 m or rad): a joint origin, a correction, a body position.
TAMPER = {
    "urdf": r'(<origin rpy="[^"]*" xyz="-?\d+\.\d\d)(\d)',
    "xacro-yaml": r"(xyz: \[-?\d+\.\d\d)(\d)",
    "mjcf": r'(<body name="[^"]*" pos="-?\d+\.\d\d)(\d)',
}


def _tamper(text: str, kind: str) -> str:
    """The text with one digit of its first :data:`TAMPER` number changed (d -> d + 1 mod 10)."""
    new, n = re.subn(
        TAMPER[kind], lambda m: m.group(1) + str((int(m.group(2)) + 1) % 10), text, count=1
    )
    assert n == 1, f"no {kind} number to tamper with"  # the test's own premise
    return new


@pytest.fixture(scope="module")
def nominal() -> pp.ClosedLoopModel:
    """The 3-PRRU loaded from its xacro (the overlay needs the xacro as its source)."""
    return pp.load_model(pp.locate_urdf("prru.urdf.xacro"))


@pytest.fixture(scope="module")
def calibrated(nominal) -> pp.ClosedLoopModel:
    """The 3-PRRU with every placement moved (1 mm, 1 mrad std, seeded): what a calibration
    returns, with no placement left at nominal."""
    em = pp.build_error_model(nominal)
    params = cal.random_errors(em, np.random.default_rng(17), 1e-3, 1e-3)
    return em.apply(params)


def _fk_difference(a: pp.ClosedLoopModel, b: pp.ClosedLoopModel, n: int, seed: int) -> float:
    """Largest |difference| of the measured frame's homogeneous matrix between two models with
    the same joints at the same actuators (b solved from a's configurations)."""
    samples = pp.sample_workspace(a, n, seed=seed)
    worst = 0.0
    for act, q in zip(samples.actuators, samples.q, strict=True):
        fk = pp.solve_forward_kinematics(b, act, q)
        worst = max(
            worst,
            float(np.max(np.abs(fk.oMplatform.homogeneous - measured_pose(a, q).homogeneous))),
        )
    return worst


# ------------------------------------------------------------------------------ every kind


@pytest.mark.parametrize("kind", ["urdf", "xacro-yaml", MJCF])
def test_every_kind_reloads_within_1e_12(tmp_path, nominal, calibrated, kind):
    out = tmp_path / f"robot.{kind}"
    check = export.export_model(calibrated, kind, out, nominal=nominal)
    assert (check.kind, check.path, check.poses, check.tolerance) == (kind, str(out), 20, TOL)
    assert check.max_position <= TOL and check.max_orientation <= TOL, check.summary()
    assert out.is_file() and sorted(os.listdir(tmp_path)) == [out.name]  # no staging left
    d = json.loads(json.dumps(check.to_dict()))
    assert d["max_position_m"] == check.max_position and d["measured_frame"] == "platform"
    assert f"{check.max_position:.1e} m" in check.summary()


def test_the_urdf_export_loads_as_the_calibrated_model(tmp_path, calibrated):
    out = tmp_path / "robot.urdf"
    export.export_model(calibrated, "urdf", out)
    reloaded = pp.load_model(out)
    # the reload is solved from the calibrated configurations: rounding of 17 digits only
    assert _fk_difference(calibrated, reloaded, 5, seed=3) <= TOL


# ---------------------------------------------------------------------- tampered, no file


@pytest.mark.parametrize("kind", ["urdf", "xacro-yaml", MJCF])
def test_a_tampered_file_fails_and_leaves_no_file(tmp_path, monkeypatch, nominal, calibrated, kind):
    real = export.write_outputs
    tampered = []

    def write_then_tamper(outputs, *, force):
        written = real(outputs, force=force)
        for path in written:
            path.write_text(_tamper(path.read_text(), kind))
            tampered.append(path)
        return written

    monkeypatch.setattr(export, "write_outputs", write_then_tamper)
    out = tmp_path / f"robot.{kind}"
    with pytest.raises(ExportCheckError, match=r"differs .* by up to .*tolerance 1e-12"):
        export.export_model(calibrated, kind, out, nominal=nominal)
    assert tampered and not out.exists()
    assert os.listdir(tmp_path) == []  # the staging folder is gone too


def test_a_tampered_file_does_not_replace_an_existing_one(tmp_path, monkeypatch, calibrated):
    out = tmp_path / "robot.urdf"
    out.write_text("the previous export")
    real = export.write_outputs

    def write_then_tamper(outputs, *, force):
        written = real(outputs, force=force)
        for path in written:
            path.write_text(_tamper(path.read_text(), "urdf"))
        return written

    monkeypatch.setattr(export, "write_outputs", write_then_tamper)
    with pytest.raises(ExportCheckError, match="nothing was written"):
        export.export_model(calibrated, "urdf", out, force=True)
    assert out.read_text() == "the previous export"


# ------------------------------------------------------------------------- xacro overlay


def test_the_overlay_through_the_xacro_package_gives_the_calibrated_model(
    tmp_path, nominal, calibrated
):
    out = tmp_path / "prru_calibrated.yaml"
    export.export_model(calibrated, "xacro-yaml", out, nominal=nominal)
    xml = xacro.process_file(
        str(pp.locate_urdf("prru.urdf.xacro")), mappings={"calibration": str(out)}
    ).toprettyxml(indent="  ")
    reloaded = pp.load_model_from_string(xml)
    worst = max(
        float(
            np.max(
                np.abs(
                    calibrated.model.jointPlacements[j].homogeneous
                    - reloaded.model.jointPlacements[j].homogeneous
                )
            )
        )
        for j in range(1, calibrated.model.njoints)
    )
    assert worst <= TOL  # each placement to rounding (measured ~4e-16)
    assert _fk_difference(calibrated, reloaded, 5, seed=4) <= TOL


def test_the_overlay_of_the_nominal_robot_changes_nothing(tmp_path, nominal):
    out = tmp_path / "nominal.yaml"
    export.export_model(nominal, "xacro-yaml", out)
    assert "joint_corrections: {}" in out.read_text()
    path = str(pp.locate_urdf("prru.urdf.xacro"))
    overlaid = xacro.process_file(path, mappings={"calibration": str(out)}).toprettyxml()
    assert overlaid == xacro.process_file(path, mappings={}).toprettyxml()


def test_the_overlay_lists_the_joints_it_corrects(nominal, calibrated):
    corrected = yaml.safe_load(export.overlay_text(calibrated))["joint_corrections"]
    # every movable joint is moved; a fixed joint is corrected when its child link's frame moved
    # (the measured frame, a closure frame the error model perturbs), and only then
    moved_links = {
        f.name
        for f, g in zip(nominal.model.frames, calibrated.model.frames, strict=True)
        if not np.array_equal(f.placement.homogeneous, g.placement.homogeneous)
    }
    expected = set(calibrated.model.names[1:]) | {
        str(j.get("name"))
        for j in ET.fromstring(nominal.urdf_xml).findall("joint")
        if j.get("type") == "fixed" and j.find("child").get("link") in moved_links
    }
    assert set(corrected) == expected and "platform_joint" in expected
    assert all(len(c["xyz"]) == len(c["rpy"]) == 3 for c in corrected.values())
    assert all(isinstance(v, float) for c in corrected.values() for v in c["xyz"] + c["rpy"])


@pytest.mark.parametrize(
    "urdf",
    [
        pytest.param(None, id="shipped-urdf"),
        pytest.param("ur_description/urdf/ur5_robot.urdf", id="ur5"),
    ],
)
def test_the_overlay_is_refused_for_a_model_not_from_an_overlay_xacro(tmp_path, urdf):
    if urdf is None:
        clm = pp.load_model()
    else:
        clm = pp.load_model(pp.locate_example_robot(urdf), measured_frame="tool0")
    out = tmp_path / "overlay.yaml"
    with pytest.raises(
        ExportCheckError,
        match=r"is not a xacro that reads a calibration overlay; the shipped .*prru\.urdf\.xacro "
        r"does; to give your own xacro one, add <xacro:include filename=\".*calibration\.xacro\"/> "
        r"and write each joint's <origin .*> as <xacro:calibrated_origin joint=\"NAME\"",
    ):
        export.export_model(clm, "xacro-yaml", out)
    assert os.listdir(tmp_path) == []


def test_a_calibration_of_the_urdf_carries_over_to_the_xacro_overlay(tmp_path, nominal):
    from_urdf = pp.load_model()  # the committed prru.urdf: no overlay
    em = pp.build_error_model(from_urdf)
    moved = em.apply(cal.random_errors(em, np.random.default_rng(8), 1e-3, 1e-3))
    carried = export.apply_record(nominal, export.model_record(moved))
    check = export.export_model(carried, "xacro-yaml", tmp_path / "overlay.yaml")
    assert check.max_position <= TOL and check.max_orientation <= TOL
    assert _fk_difference(moved, carried, 3, seed=9) <= TOL


def test_the_overlay_of_a_robot_with_its_own_params_needs_its_xacro_args(tmp_path):
    params = tmp_path / "params.yaml"
    shipped = pp.locate_urdf("prru_params.yaml").read_text()
    params.write_text(shipped.replace("rail_radius: 0.30", "rail_radius: 0.32"))
    args = {"params": str(params)}
    nominal = pp.load_model(pp.locate_urdf("prru.urdf.xacro"), xacro_args=args)
    em = pp.build_error_model(nominal)
    moved = em.apply(cal.random_errors(em, np.random.default_rng(5), 1e-3, 1e-3))
    out = tmp_path / "overlay.yaml"
    check = export.export_model(moved, "xacro-yaml", out, xacro_args=args)
    assert check.max_position <= TOL and check.max_orientation <= TOL
    assert f"params:={params} calibration:={out}" in check.notes[0]
    out.unlink()
    # expanded with the default params, the corrections land on another robot: refused
    with pytest.raises(
        ExportCheckError,
        match=r"differs .* by up to .* the largest placement difference: link 'platform_anchor3' "
        r"frame by 0\.02.* \(was the robot loaded with other xacro arguments than \{\}\? "
        r"pass them as xacro_args",
    ):
        export.export_model(moved, "xacro-yaml", out)
    assert not out.exists()


def test_the_overlay_refuses_a_measured_frame_moved_off_a_moving_link(tmp_path):
    nominal = pp.load_model(pp.locate_urdf("prru.urdf.xacro"), measured_frame="limb1_link4")
    em = pp.build_error_model(nominal)
    moved = em.apply(cal.random_errors(em, np.random.default_rng(6), 1e-3, 1e-3))
    with pytest.raises(
        ExportCheckError,
        match=r"moved the measured frame off link 'limb1_link4', which is a movable joint's child "
        r"\(the URDF adds joint 'limb1_link4_calibrated_joint' for it\); .*export --as urdf",
    ):
        export.export_model(moved, "xacro-yaml", tmp_path / "overlay.yaml")
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------- paths and options


def test_an_existing_file_needs_force(tmp_path, calibrated):
    out = tmp_path / "robot.urdf"
    out.write_text("keep me")
    with pytest.raises(OutputExistsError, match=r"robot\.urdf exists; pass force=True"):
        export.export_model(calibrated, "urdf", out)
    assert out.read_text() == "keep me"
    check = export.export_model(calibrated, "urdf", out, force=True)
    assert check.max_position <= TOL and "calibrated model" in out.read_text()


def test_the_models_own_source_is_never_an_output(tmp_path):
    source = tmp_path / "robot.urdf"
    source.write_text(pp.locate_urdf("prru.urdf").read_text())
    clm = pp.load_model(source)
    with pytest.raises(OutputPathError, match=r"it is the input .*robot\.urdf"):
        export.export_model(clm, "urdf", source, force=True)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        pytest.param(
            {"kind": "sdf"},
            r"export kind = 'sdf' is invalid; expected one of urdf, xacro-yaml, ur-kinematics, "
            r"mjcf",
            id="kind",
        ),
        pytest.param({"poses": 0}, r"poses = 0 is invalid; expected an integer >= 1", id="poses"),
        pytest.param({"poses": 2.5}, r"poses = 2\.5 is invalid", id="poses-float"),
    ],
)
def test_bad_options_are_refused(tmp_path, calibrated, kwargs, match):
    args = {"kind": "urdf", **kwargs}
    with pytest.raises(InvalidValueError, match=match):
        export.export_model(calibrated, args.pop("kind"), tmp_path / "x.urdf", **args)
    assert os.listdir(tmp_path) == []


def test_export_kinds_are_the_cli_choices():
    assert export.EXPORT_KINDS == ("urdf", "xacro-yaml", "ur-kinematics", "mjcf")


# ---------------------------------------------------------------------------- model record


def test_the_record_through_json_reproduces_the_calibrated_model(nominal, calibrated):
    record = json.loads(json.dumps(export.model_record(calibrated)))
    rebuilt = export.apply_record(nominal, record)
    # the record's numbers read back exactly (JSON writes 17 digits): the same placements
    for j in range(1, calibrated.model.njoints):
        assert np.array_equal(
            calibrated.model.jointPlacements[j].homogeneous,
            rebuilt.model.jointPlacements[j].homogeneous,
        )
    assert _fk_difference(calibrated, rebuilt, 5, seed=5) <= TOL
    assert set(record["frames"]) >= {"platform", "limb2_end", "platform_anchor2"}
    assert record["measured_frame"] == "platform" and len(record["q_home"]) == nominal.nq


def test_a_record_of_another_robot_is_refused_naming_the_joints(calibrated):
    ur5 = pp.load_model(
        pp.locate_example_robot("ur_description/urdf/ur5_robot.urdf"), measured_frame="tool0"
    )
    with pytest.raises(
        UrdfError,
        match=r"the record's joints are not this model's: missing \['shoulder_pan_joint', .*not "
        r"in the model \['limb1_p', ",
    ):
        export.apply_record(ur5, export.model_record(calibrated))


def _bent(record: dict) -> dict:
    bad = json.loads(json.dumps(record))
    bad["joints"]["limb1_p"]["rotation"][0][0] = 2.0
    return bad


def _short_home(record: dict) -> dict:
    bad = json.loads(json.dumps(record))
    bad["q_home"] = bad["q_home"][:-1]
    return bad


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        pytest.param(
            lambda r: {**r, "format": "other"},
            r"model record format = \"'other' version 1\" is invalid",
            id="format",
        ),
        pytest.param(
            _bent,
            r"record joint 'limb1_p' = .* is invalid; expected a rotation matrix",
            id="rotation",
        ),
        pytest.param(
            _short_home, r"record q_home = .* is invalid; expected 15 finite", id="q_home"
        ),
        pytest.param(
            lambda r: {**r, "frames": {**r["frames"], "nowhere": r["frames"]["platform"]}},
            r"the record's frame 'nowhere' is not a link of this model",
            id="frame",
        ),
    ],
)
def test_a_bad_record_is_refused(nominal, calibrated, edit, match):
    with pytest.raises(pp.PrruError, match=match):
        export.apply_record(nominal, edit(export.model_record(calibrated)))


def test_the_record_survives_write_json(tmp_path, calibrated):
    path = tmp_path / "report.json"
    write_json(path, {"calibrated_model": export.model_record(calibrated)})
    back = json.loads(path.read_text())["calibrated_model"]
    assert back == json.loads(json.dumps(export.model_record(calibrated)))
