"""The ``prru-pin`` command line: outputs, the simulate -> calibrate -> validate workflow, errors.

Most tests call ``prru_pin.cli.main`` in-process (capsys); a few run ``python -m prru_pin.cli`` in
a subprocess to check the real exit code and that stderr holds one line and no traceback.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin.cli import EXIT_IMPLAUSIBLE_FIT, MAX_NOISE_ESTIMATE, main
from prru_pin.formats.measurements import read_measurements, write_measurements

# Closure residual of a converged forward kinematics (the solver's own tolerance, CLOSURE_TOL).
CLOSURE_TOL = 1e-12
# The CLI and the library run the same deterministic solve: only JSON's repr round trip differs
# (exact for floats), so 1e-12 leaves room for nothing but rounding.
SAME_SOLVE_TOL = 1e-12
# ik -> fk round trip: both solves stop at residuals <= 1e-12, amplified by the conditioning (~20).
ROUND_TRIP_TOL = 1e-9
# FK of a model rebuilt from its written URDF: repr-precision origins (~1e-16) and closure solves
# stopping at 1e-12, amplified by the conditioning.
EXPORT_FK_TOL = 1e-9
# Calibrated errors on the training file: noise is 10 um per axis, so the mean distance is
# ~16 um; 50 um leaves room for the fit and still fails for an uncalibrated model (~4 mm).
CALIBRATED_MEAN_POSITION = 5e-5
# Gap between the identifiable and the unidentifiable singular values [decades] (observed 7.6-10).
MIN_GAP_DECADES = 6.0
# Principal angle between the analytic and numerical null spaces [rad] (observed 1e-11..3e-9).
MAX_NULL_ANGLE = 1e-6
REFLECTOR = ("0.12", "0.05", "0.03")
SEED = "3"
POSES = "30"

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------- helpers
def run(capsys, *argv) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of the CLI run in-process."""
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def run_json(capsys, *argv) -> dict:
    rc, out, err = run(capsys, *argv, "--json")
    assert rc == 0, err
    return json.loads(out)


def run_quiet(*argv) -> int:
    """The CLI in-process without capsys (module fixtures); stdout discarded."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return main([str(a) for a in argv])


def run_subprocess(*argv, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "prru_pin.cli", *[str(a) for a in argv]],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=60,
    )


def assert_one_line_error(rc: int, out: str, err: str, match: str) -> None:
    """Exit code 2, nothing on stdout, one ``prru-pin: error:`` line naming the problem."""
    assert rc == 2, (out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("prru-pin: error: "), err
    assert match in lines[0], err
    assert out == ""


def _se3_diff(a: pin.SE3, b: pin.SE3) -> float:
    return float(np.max(np.abs(a.homogeneous - b.homogeneous)))


# ------------------------------------------------------------------------------------- info
def test_info_json(capsys, clm):
    d = run_json(capsys, "info")
    expected_keys = {
        "urdf",
        "nq",
        "actuated_joints",
        "passive_joints",
        "closures",
        "home",
        "actuator_limits",
    }
    assert expected_keys <= set(d)
    assert {"actuators", "q"} <= set(d["home"])
    assert d["urdf"] == str(pp.locate_urdf())
    assert d["nq"] == 15
    assert d["actuated_joints"] == [f"limb{i}_p" for i in (1, 2, 3)]
    assert len(d["passive_joints"]) == 12
    assert set(d["passive_joints"]).isdisjoint(d["actuated_joints"])
    assert d["passive_joints"] == list(clm.passive_joints)
    assert len(d["closures"]) == 2
    assert [c["name"] for c in d["closures"]] == [c.name for c in clm.closures]
    assert all(c["type"] == "6d" for c in d["closures"])
    assert d["home"]["actuators"] == clm.q_home[clm.actuated_idx].tolist()
    assert d["home"]["q"] == clm.q_home.tolist()
    assert len(d["home"]["q"]) == 15
    assert d["actuator_limits"] == {
        n: lim.tolist() for n, lim in zip(clm.actuated_joints, clm.actuator_limits, strict=True)
    }


def test_info_table(capsys, clm):
    rc, out, err = run(capsys, "info")
    assert rc == 0, err
    assert "nq: 15" in out
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith("limb")}
    assert set(rows) == set(clm.actuated_joints) | set(clm.passive_joints)
    assert sum(r[2] == "actuated" for r in rows.values()) == 3
    assert sum(r[2] == "passive" for r in rows.values()) == 12
    assert all(rows[n][1] == "prismatic" for n in clm.actuated_joints)
    for c in clm.closures:
        assert c.name in out
    assert "actuator limits (actuator order): limb1_p [-0.100, +0.100] m" in out
    assert not out.lstrip().startswith("{")


# ------------------------------------------------------------------------------------- fk / ik
FK_CASES = {
    "home": (0.0, 0.0, 0.0),
    "interior": (0.02, -0.01, 0.03),
    "near-limits": (0.095, -0.095, 0.05),
}


@pytest.mark.parametrize("actuators", list(FK_CASES.values()), ids=list(FK_CASES))
def test_fk_json_matches_library(capsys, clm, actuators):
    d = run_json(capsys, "fk", *actuators)
    assert {"actuators", "platform", "q", "closure_residual"} <= set(d)
    assert {"position", "quaternion_xyzw"} <= set(d["platform"])
    assert d["actuators"] == list(actuators)
    assert 0.0 <= d["closure_residual"] <= CLOSURE_TOL
    fk = pp.solve_forward_kinematics(clm, np.array(actuators))
    xyzq = pin.SE3ToXYZQUAT(fk.oMplatform)
    np.testing.assert_allclose(d["platform"]["position"], xyzq[:3], rtol=0, atol=SAME_SOLVE_TOL)
    np.testing.assert_allclose(
        d["platform"]["quaternion_xyzw"], xyzq[3:], rtol=0, atol=SAME_SOLVE_TOL
    )
    np.testing.assert_allclose(d["q"], fk.q, rtol=0, atol=SAME_SOLVE_TOL)
    np.testing.assert_allclose(np.array(d["q"])[clm.actuated_idx], actuators, rtol=0, atol=0)


def test_fk_table(capsys, clm):
    rc, out, err = run(capsys, "fk", "0.02", "-0.01", "0.03")
    assert rc == 0, err
    assert "platform pose in base:" in out
    assert "closure residual" in out
    for name in list(clm.model.names)[1:]:
        assert name in out
    z = pp.solve_forward_kinematics(clm, np.array([0.02, -0.01, 0.03])).oMplatform.translation[2]
    assert f"{z:+.9f}" in out


IK_CASES = {
    "home-height": (0.393283046, 0.0, 0.0),
    "tilted": (0.40, 0.05, -0.03),
    "low-tilted": (0.37, -0.08, 0.06),
    "high-pitched": (0.42, 0.0, 0.1),
}


@pytest.mark.parametrize("target", list(IK_CASES.values()), ids=list(IK_CASES))
def test_ik_fk_round_trip(capsys, target):
    ik = run_json(capsys, "ik", *target)
    assert ik["target"] == list(target)
    assert len(ik["actuators"]) == 3
    fk = run_json(capsys, "fk", *ik["actuators"])
    z = fk["platform"]["position"][2]
    rx, ry = fk["platform"]["rotation_vector"][:2]
    np.testing.assert_allclose([z, rx, ry], target, rtol=0, atol=ROUND_TRIP_TOL)
    # the platform ik reports is the one fk finds
    np.testing.assert_allclose(
        ik["platform"]["position"], fk["platform"]["position"], rtol=0, atol=ROUND_TRIP_TOL
    )


def test_ik_table(capsys):
    rc, out, err = run(capsys, "ik", "0.40", "0.05", "-0.03")
    assert rc == 0, err
    assert "free (parasitic) motion: x = " in out
    for name in ("limb1_p", "limb2_p", "limb3_p"):
        assert name in out


# ------------------------------------------------------------------------- identifiability
IDENT_CASES = {
    # measure: (parameters_full, identifiable): 4r + 2p + 6 (pose) or + 3 (position)
    "pose": (108, 60),
    "position": (105, 57),
}


@pytest.mark.parametrize(("measure", "expected"), list(IDENT_CASES.items()), ids=list(IDENT_CASES))
def test_identifiability_json(capsys, measure, expected):
    d = run_json(capsys, "identifiability", "--poses", "50", "--measure", measure)
    keys = {
        "parameters_full",
        "identifiable_formula",
        "identifiable_analytic",
        "identifiable_numeric",
        "singular_value_gap_decades",
        "null_space_angle_rad",
        "revolute",
        "prismatic",
    }
    assert keys <= set(d)
    n_full, n_id = expected
    assert d["parameters_full"] == n_full
    assert d["identifiable_formula"] == n_id
    assert d["identifiable_analytic"] == n_id
    assert d["identifiable_numeric"] == n_id
    assert d["singular_value_gap_decades"] >= MIN_GAP_DECADES
    assert 0.0 <= d["null_space_angle_rad"] <= MAX_NULL_ANGLE
    assert d["revolute"] == 12
    assert d["prismatic"] == 3
    assert len(d["minimal_parameters"]) == n_id
    assert d["poses"] == 50
    assert d["measure"] == measure


def test_identifiability_table(capsys, clm):
    rc, out, err = run(capsys, "identifiability", "--poses", "50")
    assert rc == 0, err
    lines = out.splitlines()
    assert lines[0].split()[:3] == ["block", "kind", "kept"]
    assert "step 1 (commutes with the joint's twist)" in lines[0]
    assert "step 2 (zero offset of passive joint)" in lines[0]
    assert "step 3 (passive joint clusters, loops)" in lines[0]
    rows = {line.split()[0]: line for line in lines[2:] if line.strip()}
    # every joint has a row; R1's axis is its local y: step 1 removes exactly vy and wy
    for joint in (*clm.actuated_joints, *clm.passive_joints):
        assert joint in rows
    assert re.search(r"limb1_r1\s+revolute\s+vx, vz, wx, wz\s+vy, wy\s+-", rows["limb1_r1"])
    assert re.search(r"limb2_p\s+prismatic\s+wx, wy\s+vx, vy, vz, wz\s+-", rows["limb2_p"])
    # step 2 attributes each removal to its passive joint: R2's offset goes to R2's placement vx
    assert re.search(r"vx \(limb1_r2\)\s+-\s+-$", rows["limb1_r2"].rstrip())
    assert "formula 4r+2p+6 = 60" in out
    assert "numeric rank 60" in out


# ------------------------------------------------------------------------------------- workflow
@pytest.fixture(scope="module")
def workflow(tmp_path_factory) -> dict[str, Path]:
    """simulate -> calibrate (pose data, seeded) once for the module."""
    d = tmp_path_factory.mktemp("workflow")
    paths = {
        "csv": d / "meas.csv",
        "truth": d / "truth.json",
        "urdf": d / "calibrated.urdf",
        "report": d / "report.json",
    }
    assert (
        run_quiet(
            "simulate",
            "--out",
            paths["csv"],
            "--truth",
            paths["truth"],
            "--poses",
            POSES,
            "--seed",
            SEED,
        )
        == 0
    )
    assert (
        run_quiet("calibrate", paths["csv"], "--out", paths["urdf"], "--report", paths["report"])
        == 0
    )
    return paths


def test_workflow_outputs(workflow, clm):
    for p in workflow.values():
        assert p.is_file() and p.stat().st_size > 0, p
    meas = read_measurements(workflow["csv"], clm)
    assert meas.n == int(POSES) and meas.kind.name == "pose"
    truth = json.loads(workflow["truth"].read_text())
    assert len(truth["parameters"]) == 108
    assert "base_in_device" in truth["device_frame"]
    report = json.loads(workflow["report"].read_text())
    assert report["model"] == "cmc"
    assert report["n_unknowns"] == 60
    assert len(report["parameters"]) == report["n_unknowns"]
    assert {"name", "value", "std", "unit"} <= set(report["parameters"][0])
    assert {"position", "quaternion_xyzw"} <= set(report["device_frame"]["base_in_device"])
    assert report["fit"]["iterations"] >= 1
    assert report["fit"]["cost_final"] < report["fit"]["cost_initial"]
    assert report["urdf_out"] == str(workflow["urdf"])


def test_calibrate_json_output(capsys, workflow, tmp_path):
    d = run_json(capsys, "calibrate", workflow["csv"], "--out", tmp_path / "c.urdf")
    assert d["model"] == "cmc"
    assert d["training_errors"]["mean_position"] < CALIBRATED_MEAN_POSITION
    assert not (tmp_path / "report.json").exists()


@pytest.mark.parametrize("device", [False, True], ids=["frame-fitted", "frame-from-report"])
def test_validate_calibrated(capsys, workflow, device):
    extra = ["--device", workflow["report"]] if device else []
    d = run_json(capsys, "validate", workflow["csv"], "--urdf", workflow["urdf"], *extra)
    assert d["poses"] == int(POSES)
    assert d["measure"] == "pose"
    assert d["mean_position"] < CALIBRATED_MEAN_POSITION
    assert d["max_position"] >= d["mean_position"]
    # 20 urad noise per axis: mean angle ~32 urad; 100 urad leaves room for the fit
    assert d["mean_orientation"] < 1e-4
    if device:
        report = json.loads(workflow["report"].read_text())
        dev = report["device_frame"]["base_in_device"]
        np.testing.assert_allclose(d["device_M_base"]["position"], dev["position"], atol=0)
        # same model (rebuilt from its URDF), same frame: the report's training errors again
        np.testing.assert_allclose(
            d["mean_position"],
            report["training_errors"]["mean_position"],
            rtol=0,
            atol=EXPORT_FK_TOL,
        )


def test_validate_nominal_with_truth_frame(capsys, workflow):
    """The nominal model in the true device frame: simulate's uncalibrated error (~4 mm)."""
    rc, out, err = run(
        capsys,
        "simulate",
        "--out",
        workflow["csv"].with_name("x.csv"),
        "--poses",
        POSES,
        "--seed",
        SEED,
        "--json",
    )
    assert rc == 0, err
    expected = json.loads(out)["uncalibrated_errors_true_device_frame"]["mean_position"]
    d = run_json(capsys, "validate", workflow["csv"], "--device", workflow["truth"])
    assert d["mean_position"] > 1e-3  # the uncalibrated robot is millimetres off
    # simulate compares with the noise-free truth, validate with the noisy file: the means of
    # the distances differ by at most the mean noise distance (~16 um); 50 um is generous
    assert abs(d["mean_position"] - expected) < 5e-5


def test_calibrated_urdf_loads_and_keeps_declarations(workflow, clm):
    loaded = pp.load_model(workflow["urdf"])
    assert loaded.actuated_joints == clm.actuated_joints
    assert [c.name for c in loaded.closures] == [c.name for c in clm.closures]
    robot = yourdfpy.URDF.load(str(workflow["urdf"]), build_scene_graph=True, load_meshes=False)
    assert set(robot.joint_map) >= {*clm.actuated_joints, *clm.passive_joints}
    original = ET.parse(pp.locate_urdf()).getroot()
    written = ET.parse(workflow["urdf"]).getroot()
    for tag in ("loop_closure", "transmission"):
        before = [e.attrib for e in original.findall(tag)]
        after = [e.attrib for e in written.findall(tag)]
        assert after == before and after, tag
    assert len(written.findall("loop_closure")) == 2
    assert len(written.findall("transmission")) == 3


def test_calibrated_urdf_equals_in_memory_calibration(workflow, clm):
    """The written URDF is the model calibrate computes (same file, same deterministic fit)."""
    meas = read_measurements(workflow["csv"], clm)
    result = cal.calibrate(clm, meas)
    loaded = pp.load_model(workflow["urdf"])
    rng = np.random.default_rng(11)
    actuators = np.vstack([meas.actuators[:3], rng.uniform(-0.08, 0.08, (3, 3))])
    for a in actuators:
        a_M = pp.solve_forward_kinematics(loaded, a).oMplatform
        b_M = pp.solve_forward_kinematics(result.model, a).oMplatform
        assert _se3_diff(a_M, b_M) <= EXPORT_FK_TOL
    report = json.loads(workflow["report"].read_text())
    np.testing.assert_allclose(
        [p["value"] for p in report["parameters"]], result.x, rtol=0, atol=SAME_SOLVE_TOL
    )
    dev = report["device_frame"]["base_in_device"]
    dMb = pin.XYZQUATToSE3(np.r_[dev["position"], dev["quaternion_xyzw"]])
    assert _se3_diff(dMb, result.device_M_base) <= SAME_SOLVE_TOL


def test_position_only_workflow(capsys, tmp_path, clm):
    csv, urdf, report = tmp_path / "p.csv", tmp_path / "p.urdf", tmp_path / "p.json"
    rc, out, err = run(
        capsys,
        "simulate",
        "--out",
        csv,
        "--poses",
        POSES,
        "--seed",
        SEED,
        "--position-only",
        "--reflector",
        *REFLECTOR,
    )
    assert rc == 0, err
    assert "position measurements" in out
    meas = read_measurements(csv, clm)
    assert meas.kind.name == "position" and meas.kind.columns == ("x", "y", "z")
    assert meas.values.shape == (int(POSES), 3)  # no quaternion columns
    d = run_json(
        capsys, "calibrate", csv, "--out", urdf, "--report", report, "--reflector", *REFLECTOR
    )
    assert d["measure"] == "position"
    assert d["n_unknowns"] == 57
    assert d["training_errors"]["mean_position"] < CALIBRATED_MEAN_POSITION
    assert d["reflector"] == [float(r) for r in REFLECTOR]
    pp.load_model(urdf)
    # the reflector comes back from the report: no --reflector needed with --device
    v = run_json(capsys, "validate", csv, "--urdf", urdf, "--device", report)
    assert v["mean_position"] < CALIBRATED_MEAN_POSITION
    assert v["mean_orientation"] is None  # position data: no orientation error (null)


def test_calibrate_conventional(capsys, workflow, tmp_path):
    urdf, report = tmp_path / "conv.urdf", tmp_path / "conv.json"
    rc, out, err = run(
        capsys,
        "calibrate",
        workflow["csv"],
        "--out",
        urdf,
        "--report",
        report,
        "--model",
        "conventional",
    )
    assert rc == 0, err
    assert out.startswith("conventional calibration from 30 poses (pose")
    r = json.loads(report.read_text())
    assert r["model"] == "conventional"
    assert r["n_unknowns"] == len(r["parameters"]) > 0
    assert {"name", "value", "std", "unit"} <= set(r["parameters"][0])
    assert {"position", "quaternion_xyzw"} <= set(r["device_frame"]["base_in_device"])
    conv = r["training_errors"]["mean_position"]
    pp.load_model(urdf)
    # the written URDF in the report's frame reproduces the report's training errors
    v = run_json(capsys, "validate", workflow["csv"], "--urdf", urdf, "--device", report)
    np.testing.assert_allclose(v["mean_position"], conv, rtol=0, atol=EXPORT_FK_TOL)
    # and the calibration improves on the nominal model, even with its frame fitted to the file
    nominal = run_json(capsys, "validate", workflow["csv"])
    assert conv < nominal["mean_position"]


def test_calibrate_conventional_rejects_position_data(capsys, tmp_path):
    csv = tmp_path / "p.csv"
    assert run(capsys, "simulate", "--out", csv, "--poses", "12", "--position-only")[0] == 0
    rc, out, err = run(
        capsys, "calibrate", csv, "--out", tmp_path / "c.urdf", "--model", "conventional"
    )
    assert_one_line_error(rc, out, err, "qx, qy, qz, qw")
    assert not (tmp_path / "c.urdf").exists()


def test_calibrate_conventional_on_a_serial_arm_says_why_before_reading(capsys, tmp_path):
    """A robot without the 3-PRRU's limbs is refused before the file is read (this one would be
    refused for its columns): the message says what the conventional model is."""
    ur5 = pp.locate_example_robot("ur_description/urdf/ur5_robot.urdf")
    csv = tmp_path / "p.csv"
    csv.write_text("a,b\n0,1\n", encoding="utf-8")
    argv = ["calibrate", csv, "--urdf", ur5, "--measured-frame", "tool0", "--out", tmp_path / "c"]
    rc, out, err = run(capsys, *argv, "--model", "conventional")
    assert_one_line_error(
        rc,
        out,
        err,
        f"--model = 'conventional' is invalid; expected a robot with the 3-PRRU's limbs; {ur5} "
        "has none (actuated joint 'shoulder_pan_joint' starts no P-R-R-R-R limb from the base): "
        "the conventional model is the 3-PRRU's inverse-kinematics limb model",
    )
    # options the conventional model has no use for: refused, not ignored
    rc, out, err = run(
        capsys, *argv, "--model", "conventional", "--level", "full", "--loss", "huber"
    )
    assert_one_line_error(
        rc,
        out,
        err,
        "--level, --loss = 'given with --model conventional' is invalid; expected options of "
        "--model cmc only",
    )


def test_calibrate_help_states_the_defaults(capsys):
    assert main(["calibrate", "--help"]) == 0
    # argparse wraps at the terminal width, also after a hyphen
    text = re.sub(r"-\s+", "-", " ".join(capsys.readouterr().out.split()))
    assert "the measurement noise is estimated from the residuals" in text
    assert "the model size is chosen by 10-fold cross-validation by pose" in text
    assert "--model {cmc,conventional} cmc (default)" in text
    assert "(default: estimated from the residuals)" in text  # --noise-position
    assert "default: chosen by cross-validation" in text  # --level


def test_info_of_a_serial_arm_has_no_closure_lines(capsys):
    ur5 = pp.locate_example_robot("ur_description/urdf/ur5_robot.urdf")
    rc, out, err = run(capsys, "info", "--urdf", ur5, "--measured-frame", "tool0")
    assert rc == 0, err
    assert "closures: none (a serial chain)" in out.splitlines()
    assert "closure condition number" not in out
    assert "actuator limits (actuator order): shoulder_pan_joint [-6.283, +6.283] rad" in out


# ------------------------------------------------------------------------------------- overwrite
OVERWRITE_CASES = {
    # id: (index of the pre-existing output in the command's outputs, command)
    "simulate-out": (0, "simulate"),
    "simulate-truth": (1, "simulate"),
    "calibrate-out": (0, "calibrate"),
    "calibrate-report": (1, "calibrate"),
}


@pytest.mark.parametrize(
    ("which", "command"), list(OVERWRITE_CASES.values()), ids=list(OVERWRITE_CASES)
)
def test_overwrite_protection(capsys, workflow, tmp_path, which, command):
    outputs = [tmp_path / "a.out", tmp_path / "b.out"]
    if command == "simulate":
        argv = ["simulate", "--out", outputs[0], "--truth", outputs[1], "--poses", "12"]
    else:
        argv = ["calibrate", workflow["csv"], "--out", outputs[0], "--report", outputs[1]]
    outputs[which].write_text("sentinel\n")
    rc, out, err = run(capsys, *argv)
    assert_one_line_error(rc, out, err, "exists")
    assert "--force" in err
    assert outputs[which].read_text() == "sentinel\n"
    assert not outputs[1 - which].exists()  # checked before anything is written
    rc, out, err = run(capsys, *argv, "--force")
    assert rc == 0, err
    assert outputs[which].read_text() != "sentinel\n"
    assert outputs[1 - which].is_file()


# ------------------------------------------------------------------------------------- bad input
_GOOD_ROW = "0.01,0.02,-0.01,1.5,-1.2,0.4"


def _csv(tmp_path: Path, header: str, *rows: str) -> Path:
    path = tmp_path / "m.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def _malformed_urdf(tmp_path: Path) -> Path:
    path = tmp_path / "bad.urdf"
    path.write_text("<robot name='x'><link name='a'>\n")
    return path


BAD_INPUT = {
    "missing-urdf": (lambda t: ["info", "--urdf", t / "nope.urdf"], "no such file"),
    "malformed-urdf": (
        lambda t: ["fk", "0", "0", "0", "--urdf", _malformed_urdf(t)],
        "malformed XML",
    ),
    "fk-outside-limits": (lambda t: ["fk", "0.5", "0", "0"], "outside its limits"),
    "fk-too-few-actuators": (lambda t: ["fk", "0", "0"], "expected 3 finite values"),
    "fk-too-many-actuators": (lambda t: ["fk", "0", "0", "0", "0"], "expected 3 finite values"),
    "fk-nan": (lambda t: ["fk", "nan", "0", "0"], "'nan' is invalid; expected a finite number"),
    "ik-unreachable": (lambda t: ["ik", "0.4", "2.0", "0"], "unreachable"),
    "csv-missing-column": (
        lambda t: ["validate", _csv(t, "q1,q2,q3,x,y", "0.01,0.02,-0.01,1.5,-1.2")],
        "missing column(s) z",
    ),
    "csv-non-numeric": (
        lambda t: ["validate", _csv(t, "q1,q2,q3,x,y,z", _GOOD_ROW, "0.01,abc,0,1.5,-1.2,0.4")],
        "'abc' is not a number",
    ),
    "csv-actuator-outside-limits": (
        lambda t: ["validate", _csv(t, "q1,q2,q3,x,y,z", "0.3,0.02,-0.01,1.5,-1.2,0.4")],
        "outside its limits",
    ),
    "csv-nonexistent": (lambda t: ["validate", t / "none.csv"], "no such file"),
    "calibrate-nonexistent-csv": (
        lambda t: ["calibrate", t / "none.csv", "--out", t / "c.urdf"],
        "no such file",
    ),
    "calibrate-too-few-poses": (
        lambda t: ["calibrate", _csv(t, "q1,q2,q3,x,y,z", _GOOD_ROW), "--out", t / "c.urdf"],
        "at least",
    ),
    "device-not-json": (
        lambda t: [
            "validate",
            _csv(t, "q1,q2,q3,x,y,z", _GOOD_ROW),
            "--device",
            _malformed_urdf(t),
        ],
        "--device",
    ),
    "simulate-zero-poses": (
        lambda t: ["simulate", "--out", t / "s.csv", "--poses", "0"],
        "invalid",
    ),
    "simulate-missing-folder": (
        lambda t: ["simulate", "--out", t / "no" / "s.csv"],
        "existing folder",
    ),
}


@pytest.mark.parametrize(("build", "match"), list(BAD_INPUT.values()), ids=list(BAD_INPUT))
def test_bad_input_is_one_line_exit_2(capsys, tmp_path, build, match):
    rc, out, err = run(capsys, *build(tmp_path))
    assert_one_line_error(rc, out, err, match)
    assert not (tmp_path / "c.urdf").exists()


def test_argparse_rejects_non_number(capsys):
    rc, out, err = run(capsys, "fk", "0", "abc", "0")
    assert_one_line_error(rc, out, err, "argument Q: invalid float value: 'abc'")


SUBPROCESS_BAD = {
    "fk-outside-limits": (lambda t: ["fk", "0.5", "0", "0"], "outside its limits"),
    "malformed-urdf": (lambda t: ["info", "--urdf", _malformed_urdf(t)], "malformed XML"),
    "csv-non-numeric": (
        lambda t: ["validate", _csv(t, "q1,q2,q3,x,y,z", _GOOD_ROW, "0.01,abc,0,1.5,-1.2,0.4")],
        "is not a number",
    ),
}


@pytest.mark.parametrize(
    ("build", "match"), list(SUBPROCESS_BAD.values()), ids=list(SUBPROCESS_BAD)
)
def test_subprocess_error_exit_code(tmp_path, build, match):
    proc = run_subprocess(*build(tmp_path), cwd=tmp_path)
    assert_one_line_error(proc.returncode, proc.stdout, proc.stderr, match)


def test_subprocess_success(tmp_path):
    proc = run_subprocess("info", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert json.loads(proc.stdout)["nq"] == 15


@pytest.mark.parametrize(
    "value",
    ["-1e-05", "-2.5E-3", "-.001", "-0.002"],
    ids=["exponent", "upper-exponent", "leading-dot", "plain"],
)
def test_negative_numbers_are_values_not_options(capsys, value):
    """The JSON output writes values such as -2.4e-10 (repr); they must read back as numbers."""
    d = run_json(capsys, "fk", value, "0", "0")
    assert d["actuators"] == [float(value), 0.0, 0.0]


def test_params_option_changes_the_geometry_without_python(capsys, tmp_path):
    """--params feeds a YAML to the shipped xacro: a wider rail circle moves the rails."""
    yaml_text = pp.locate_urdf("prru_params.yaml").read_text()
    mine = tmp_path / "wide.yaml"
    mine.write_text(yaml_text.replace("rail_radius: 0.30", "rail_radius: 0.35"))
    wide = run_json(capsys, "info", "--params", mine)
    assert wide["nq"] == 15
    clm_wide = pp.load_model(pp.locate_urdf("prru.urdf.xacro"), xacro_args={"params": str(mine)})
    rail = clm_wide.model.jointPlacements[clm_wide.model.getJointId("limb1_p")].translation
    assert abs(np.hypot(rail[0], rail[1]) - 0.35) <= 1e-12  # the YAML value, exactly


def test_params_with_a_plain_urdf_is_refused(capsys, tmp_path):
    rc, _, err = run(
        capsys, "info", "--urdf", pp.locate_urdf("prru.urdf"), "--params", tmp_path / "x.yaml"
    )
    assert rc == 2 and "--params" in err and len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------------------------- fit options
# The CMC fit's diagnostics end to end: prior, predicted accuracy, outliers, noise check, units,
# held joints and reflector nests. The simulated files are built once per module.
FIT_POSES = "100"
NEST = (("0.12", "0.05", "0.03"), ("-0.10", "0.08", "0.02"), ("0.0", "-0.12", "0.04"))
NEST_ARGS = tuple(a for point in NEST for a in ("--reflector", *point))
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# Predicted position std of a 100-pose calibration at 10 um noise (observed mean 4.5 um): far
# below 1e-4 m, and not zero (a degenerate covariance) either.
PREDICTED_ACCURACY_RANGE = (1e-7, 1e-4)
# 1-based data rows moved by 1 mm in x (of 100), and the move [m]: ~100 noise stds.
OUTLIER_ROWS = (10, 30, 50, 70, 90)
OUTLIER_SHIFT = 1e-3
# Data simulated with 10x the default noise: the residuals suggest 1e-4 m; a factor 1.5 each way
# leaves room for the estimate's own scatter (observed 9.6e-5 m).
TRUE_NOISE_POSITION = 1e-4
NOISE_ESTIMATE_FACTOR = 1.5
#: The level forced where the model size is not the subject of a test.
FULL = ("--level", "full")
# The same data in metres and in millimetres: x1000 then x1e-3 moves about one value in ten by one
# ulp (~1e-16 relative), so the two fits differ by rounding only (observed 6e-12).
UNITS_TOL = 1e-9
HELD_LIMB3 = 0.01


def _rewrite_csv(src: Path, dst: Path, change) -> None:
    """Copy a CSV, ``change(header, k, row)`` applied in place to each data row (k 1-based)."""
    with src.open(newline="") as f:
        rows = list(csv.reader(f))
    for k, row in enumerate(rows[1:], start=1):
        change(rows[0], k, row)
    with dst.open("w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)


def _warnings(err: str) -> list[str]:
    lines = err.strip().splitlines()
    assert all(line.startswith("prru-pin: warning: ") for line in lines), err
    return lines


@pytest.fixture(scope="module")
def pose_file(tmp_path_factory) -> Path:
    """100 simulated pose measurements (default noise), seeded."""
    path = tmp_path_factory.mktemp("fit") / "poses.csv"
    assert run_quiet("simulate", "--out", path, "--poses", FIT_POSES, "--seed", SEED) == 0
    return path


@pytest.fixture(scope="module")
def small_range_file(tmp_path_factory, clm) -> Path:
    """100 position measurements with every actuator within +-4 cm: too small a range to see
    every parameter direction."""
    path = tmp_path_factory.mktemp("small") / "small.csv"
    ws = pp.sample_workspace(clm, 100, seed=5, half_range=0.04)
    sim = cal.simulate(
        clm,
        seed=5,
        measure="position",
        reflector=tuple(float(r) for r in REFLECTOR),
        actuators=ws.actuators,
    )
    write_measurements(path, sim.measurements)
    return path


@pytest.fixture(scope="module")
def noisy_file(tmp_path_factory) -> Path:
    """100 pose measurements with 10x the default noise."""
    path = tmp_path_factory.mktemp("noisy") / "noisy.csv"
    argv = ["simulate", "--out", path, "--poses", FIT_POSES, "--seed", SEED]
    argv += ["--noise-position", TRUE_NOISE_POSITION, "--noise-orientation", "2e-4"]
    assert run_quiet(*argv) == 0
    return path


@pytest.fixture(scope="module")
def named_file(tmp_path_factory, clm) -> Path:
    """Pose measurements whose actuators are named (limb2_p, limb1_p; limb3_p not listed: it was
    at HELD_LIMB3 on every row), with a timestamp column the reader ignores."""
    path = tmp_path_factory.mktemp("named") / "named.csv"
    actuators = pp.sample_workspace(clm, int(FIT_POSES), seed=int(SEED)).actuators.copy()
    actuators[:, 2] = HELD_LIMB3
    meas = cal.simulate(clm, seed=int(SEED), actuators=actuators).measurements
    assert clm.actuated_joints == ("limb1_p", "limb2_p", "limb3_p")
    with path.open("w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(["limb2_p", "limb1_p", "x", "y", "z", "qx", "qy", "qz", "qw", "stamp"])
        for k, (a, v) in enumerate(zip(meas.actuators, meas.values, strict=True)):
            writer.writerow(
                [repr(float(a[1])), repr(float(a[0]))] + [repr(float(x)) for x in v] + [k]
            )
    return path


@pytest.fixture(scope="module")
def nest(tmp_path_factory) -> dict[str, Path]:
    """A 3-reflector nest: simulate, then calibrate with the three points (report written)."""
    d = tmp_path_factory.mktemp("nest")
    paths = {"csv": d / "nest.csv", "urdf": d / "nest.urdf", "report": d / "nest.json"}
    argv = ["simulate", "--measure", "reflectors", *NEST_ARGS, "--out", paths["csv"]]
    assert run_quiet(*argv, "--poses", "60", "--seed", SEED) == 0
    argv = ["calibrate", paths["csv"], "--out", paths["urdf"], "--report", paths["report"]]
    assert run_quiet(*argv, *NEST_ARGS) == 0
    return paths


def test_calibrate_report_details_and_accuracy_plot(capsys, pose_file, tmp_path):
    report, png = tmp_path / "R.json", tmp_path / "A.png"
    argv = ["calibrate", pose_file, "--out", tmp_path / "c.urdf", "--report", report]
    rc, out, err = run(capsys, *argv, "--accuracy-plot", png)
    assert rc == 0, err
    assert err == ""
    assert "predicted accuracy" in out
    assert "identified:" in out
    details = json.loads(report.read_text())["details"]
    assert details["map_fit"] is True  # the default prior: a MAP fit
    assert isinstance(details["weak_directions"], list)
    assert details["noise_check"]["plausible"] is True
    assert details["warnings"] == []
    assert details["outliers"] == []
    assert details["held_joints"] == {}
    mean_point = details["predicted_accuracy"]["mean_point"]
    low, high = PREDICTED_ACCURACY_RANGE
    assert math.isfinite(mean_point) and low <= mean_point <= high
    assert png.read_bytes().startswith(PNG_SIGNATURE)


def test_no_prior_refuses_data_that_do_not_identify_everything(capsys, small_range_file, tmp_path):
    urdf = tmp_path / "c.urdf"
    argv = ["calibrate", small_range_file, "--out", urdf, "--reflector", *REFLECTOR]
    rc, out, err = run(capsys, *argv, "--no-prior")
    assert_one_line_error(rc, out, err, "prru-pin: error: the poses identify only ")
    assert not urdf.exists()
    # with the prior (the default), the weak directions are held near it: the fit goes through
    rc, out, err = run(capsys, *argv)
    assert rc == 0, err
    assert urdf.is_file()


def test_outlier_rows_are_reported_and_a_robust_loss_helps(capsys, pose_file, tmp_path):
    csv_path = tmp_path / "outliers.csv"

    def shift(header, k, row):
        if k in OUTLIER_ROWS:
            x = header.index("x")
            row[x] = repr(float(row[x]) + OUTLIER_SHIFT)

    _rewrite_csv(pose_file, csv_path, shift)
    means = {}
    for loss in ("linear", "soft_l1"):
        report = tmp_path / f"{loss}.json"
        argv = ["calibrate", csv_path, "--out", tmp_path / f"{loss}.urdf", "--report", report]
        rc, _, err = run(capsys, *argv, "--loss", loss, "--accuracy-poses", "0")
        assert rc == 0, err
        lines = [w for w in _warnings(err) if "outlier row(s)" in w]
        assert len(lines) == 1, err
        line = lines[0]
        assert line.startswith(f"prru-pin: warning: {len(OUTLIER_ROWS)} outlier row(s), "), line
        named = tuple(int(r) for r in re.findall(r"(\d+) \([0-9.]+ noise stds\)", line))
        assert named == OUTLIER_ROWS, line
        if loss == "linear":
            assert "--loss soft_l1" in line
        else:  # no advice to use the option already in use
            assert "--loss" not in line
            assert "the robust loss (soft_l1) down-weighted them" in line
        r = json.loads(report.read_text())
        assert [o["row"] for o in r["details"]["outliers"]] == list(OUTLIER_ROWS)
        assert r["details"]["loss"] == loss
        means[loss] = r["training_errors"]["mean_position"]
    assert means["soft_l1"] < means["linear"]


def test_wrong_noise_is_warned_with_its_estimate(capsys, noisy_file, tmp_path):
    report = tmp_path / "n.json"
    argv = ["calibrate", noisy_file, "--out", tmp_path / "n.urdf", "--report", report]
    # a given noise (the laser tracker's) 10 times too small: kept, and warned about
    given = ["--noise-position", "1e-5", "--noise-orientation", "2e-5", "--level", "full"]
    rc, _, err = run(capsys, *argv, "--accuracy-poses", "0", *given)
    assert rc == 0, err
    lines = [w for w in _warnings(err) if "reduced chi-square" in w]
    assert len(lines) == 1, err
    details = json.loads(report.read_text())["details"]
    check = details["noise_check"]
    assert check["plausible"] is False
    estimate = check["estimated_noise"]["m"]
    factor = NOISE_ESTIMATE_FACTOR
    assert TRUE_NOISE_POSITION / factor < estimate < TRUE_NOISE_POSITION * factor
    assert f"the residuals suggest {estimate:.3g} m" in lines[0]
    assert "leave --noise-position and --noise-orientation out" in lines[0]
    assert details["noise_given"] == {"m": 1e-5, "rad": 2e-5}
    assert details["noise_used"] == {"m": 1e-5, "rad": 2e-5}


def test_default_noise_is_estimated_and_the_model_size_chosen(capsys, noisy_file, tmp_path):
    report = tmp_path / "e.json"
    argv = ["calibrate", noisy_file, "--out", tmp_path / "e.urdf", "--report", report]
    rc, out, err = run(capsys, *argv, "--accuracy-poses", "0")
    assert rc == 0, err
    assert not [w for w in _warnings(err) if "reduced chi-square" in w], err
    details = json.loads(report.read_text())["details"]
    assert details["noise_given"] == {"m": None, "rad": None}
    # 100 poses x 3 position rows, the reduced chi-square 1 by construction: the estimate's
    # spread is ~ 1 / sqrt(2 * 300) = 4 %; 20 % is 5 of those
    estimate = details["noise_estimate"]["m"]
    assert estimate == pytest.approx(float(TRUE_NOISE_POSITION), rel=0.2)
    assert details["noise_check"]["plausible"] is True
    assert 1 <= details["noise_rounds"] <= cal.NOISE_ROUNDS
    selection = details["model_selection"]
    assert list(dict.fromkeys(r["level"] for r in selection["table"])) == list(cal.LEVELS)
    assert sum(r["chosen"] for r in selection["table"]) == 1
    assert details["level"] == selection["level"]
    assert "model size (10-fold cross-validation by pose" in out
    assert "noise: " in out and "estimated" in out


@pytest.mark.parametrize("level", ["registration", "offsets"], ids=["registration", "offsets"])
def test_level_forces_the_unknowns(capsys, noisy_file, tmp_path, level):
    report = tmp_path / "l.json"
    argv = ["calibrate", noisy_file, "--out", tmp_path / "l.urdf", "--report", report]
    rc, _, err = run(capsys, *argv, "--accuracy-poses", "0", "--level", level)
    assert rc == 0, err
    r = json.loads(report.read_text())
    assert r["details"]["level"] == level
    assert r["details"]["model_selection"] is None  # forced: no cross-validation
    # 6 device directions + the measured frame's 6 (+ 2 rail offsets: one of the three is a
    # change of the device frame, dropped)
    assert r["n_unknowns"] == {"registration": 12, "offsets": 14}[level]


def test_unknown_level_is_refused(capsys, noisy_file, tmp_path):
    argv = ["calibrate", noisy_file, "--out", tmp_path / "u.urdf", "--level", "most"]
    rc, _, err = run(capsys, *argv)
    assert rc == 2
    assert "invalid choice: 'most'" in err


def test_lm_with_a_robust_loss_is_refused(capsys, noisy_file, tmp_path):
    urdf = tmp_path / "n.urdf"
    rc, out, err = run(
        capsys, "calibrate", noisy_file, "--out", urdf, "--solver", "lm", "--loss", "soft_l1"
    )
    assert_one_line_error(rc, out, err, "trf")
    assert not urdf.exists()


def test_units_mm(capsys, pose_file, clm, tmp_path):
    mm = tmp_path / "mm.csv"
    lengths = [f"q{k}" for k in range(1, 4)] + ["x", "y", "z"]
    assert all(clm.joint_kind(j) == "prismatic" for j in clm.actuated_joints)

    def to_mm(header, _k, row):
        for name in lengths:
            col = header.index(name)
            row[col] = repr(float(row[col]) * 1000.0)

    _rewrite_csv(pose_file, mm, to_mm)
    urdf = tmp_path / "mm.urdf"
    rc, out, err = run(capsys, "calibrate", mm, "--out", urdf)
    assert_one_line_error(rc, out, err, "looks like millimetres")
    assert "--units mm" in err
    reports = {}
    for name, path, units in (("mm", mm, "mm"), ("m", pose_file, "m")):
        reports[name] = tmp_path / f"{name}.json"
        argv = ["calibrate", path, "--out", tmp_path / f"{name}.urdf", "--report", reports[name]]
        # the level forced: the units are the subject, not the model size (and it is faster)
        rc, out, err = run(capsys, *argv, "--units", units, "--accuracy-poses", "0", *FULL)
        assert rc == 0, err
    a, b = (json.loads(reports[k].read_text()) for k in ("mm", "m"))
    assert [p["name"] for p in a["parameters"]] == [p["name"] for p in b["parameters"]]
    np.testing.assert_allclose(
        [p["value"] for p in a["parameters"]],
        [p["value"] for p in b["parameters"]],
        rtol=0,
        atol=UNITS_TOL,
    )


def test_named_actuators_and_hold(capsys, named_file, tmp_path):
    urdf, report = tmp_path / "h.urdf", tmp_path / "h.json"
    argv = ["calibrate", named_file, "--out", urdf]
    rc, out, err = run(capsys, *argv, "--report", report, "--hold", f"limb3_p={HELD_LIMB3}")
    assert rc == 0, err
    r = json.loads(report.read_text())
    assert r["poses"] == int(FIT_POSES)
    assert r["details"]["held_joints"] == {"limb3_p": HELD_LIMB3}
    assert r["training_errors"]["mean_position"] < CALIBRATED_MEAN_POSITION
    urdf.unlink()
    rc, out, err = run(capsys, *argv, "--hold", "limb3_p=0.01", "--hold", "limb3_p=0.02")
    assert_one_line_error(rc, out, err, "--hold")
    assert "limb3_p" in err and "each joint held once" in err
    rc, out, err = run(capsys, *argv, "--hold", "nope=1")
    assert_one_line_error(rc, out, err, "unknown joint (--hold) 'nope'")
    assert not urdf.exists()


def test_reflector_nest_calibrates_without_its_points(capsys, nest, tmp_path):
    """Without --reflector the nest's points are identified (3 unknowns each) and reported."""
    with nest["csv"].open(newline="") as f:
        header = next(csv.reader(f))
    assert header == ["q1", "q2", "q3"] + [f"{c}{k}" for k in (1, 2, 3) for c in "xyz"]
    urdf, report = tmp_path / "c.urdf", tmp_path / "c.json"
    rc, _, err = run(capsys, "calibrate", nest["csv"], "--out", urdf, "--report", report)
    assert rc == 0, err
    r = json.loads(report.read_text())
    names = {p["name"] for p in r["parameters"]}
    assert {f"marker{k}.{c}" for k in (1, 2, 3) for c in "xyz"} <= names
    # the points up to a rigid motion of the nest (a change of the measured frame) that the
    # model's 1 mm / 1 mrad errors set: measured 0.96 mm
    points = np.array(r["reflector"])
    assert np.abs(points - np.array(NEST, dtype=float)).max() < 10e-3
    assert r["training_errors"]["mean_position"] < CALIBRATED_MEAN_POSITION
    # the fixture's calibration with the three points
    r = json.loads(nest["report"].read_text())
    assert r["measure"] == "reflectors"
    assert r["poses"] == 60
    assert r["training_errors"]["mean_position"] < CALIBRATED_MEAN_POSITION


def test_identifiability_of_a_nest_with_unknown_points(capsys):
    """3 points in place of the frame's twist: 4r + 2p + 3k = 48 + 6 + 9 on the 3-PRRU, and
    the derivation and the numerical rank agree."""
    argv = ("identifiability", "--measure", "reflectors", *NEST_ARGS, "--poses", "30")
    d = run_json(capsys, *argv, "--unknown-points")
    counts = (d["identifiable_formula"], d["identifiable_analytic"], d["identifiable_numeric"])
    assert counts == (63, 63, 63) and d["agree"]
    assert "marker3.z" in d["minimal_parameters"]
    rc, out, err = run(capsys, "identifiability", "--unknown-points")
    assert_one_line_error(rc, out, err, "--measure reflectors with a guess of each point")


def test_validate_reads_the_nest_from_the_report(capsys, nest):
    rc, _, err = run(capsys, "validate", nest["csv"], "--device", nest["report"])
    assert rc == 0, err
    # the calibrated model in the report's frame, the nest from the report: its training errors
    d = run_json(
        capsys, "validate", nest["csv"], "--urdf", nest["urdf"], "--device", nest["report"]
    )
    assert d["measure"] == "reflectors"
    report = json.loads(nest["report"].read_text())
    np.testing.assert_allclose(
        d["mean_position"],
        report["training_errors"]["mean_position"],
        rtol=0,
        atol=EXPORT_FK_TOL,
    )


# ------------------------------------------------------------------------------------- never lies
def test_identifiability_disagreement_is_loud(capsys):
    """A case the derivation does not cover: the 3-RUU measured at one point (its translational
    platform's loops leave one more global direction unseen, 45 analytic, 44 numeric, also over
    3 times more poses): exit 3, the warning line, the JSON verdict."""
    argv = ["--robot", "3-RUU", "--measure", "position", "--reflector", "0.05", "0.02", "0.03"]
    code = main(["identifiability", *argv, "--poses", "30", "--json"])
    captured = capsys.readouterr()
    assert code == 3  # the documented exit status of a disagreement
    d = json.loads(captured.out)
    assert (d["identifiable_analytic"], d["identifiable_numeric"], d["agree"]) == (45, 44, False)
    assert d["disagreement"]["cause"] == "architecture" and d["disagreement"]["richer_poses"] == 90
    assert captured.err.startswith("prru-pin: warning: the derivation over-counts this mechanism")
    assert captured.err.count("\n") == 1


def test_identifiability_table_names_the_step_of_every_removal(capsys):
    d = run_json(capsys, "identifiability", "--robot", "3-PRS", "--poses", "30")
    assert d["agree"] and d["identifiable_analytic"] == 42
    # 108 parameters, 42 kept: steps 1 to 3 removed the other 66 (step 3: 6 per spherical joint)
    assert d["removed_by_step"] == {"1": 36, "2": 12, "3": 18, "4": 0}
    s1 = next(b for b in d["blocks"] if b["block"] == "limb1_s_2")
    assert s1["kept"] == ["vz"]
    assert {r["step"] for r in s1["removed"]} == {1, 2, 3}


def test_identifiability_agreement_exits_0(capsys):
    code = main(["identifiability", "--poses", "30", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["agree"] and d["disagreement"] is None


# ------------------------------------------------------------------------------ any robot's CLI
@pytest.fixture(scope="module")
def ur5_urdf() -> str:
    return str(pp.locate_example_robot("ur_description/urdf/ur5_joint_limited_robot.urdf"))


def test_fk_on_a_serial_arm_with_a_measured_frame(capsys, ur5_urdf):
    q = ["0.1", "-1.2", "1.3", "-0.4", "0.5", "0.6"]
    d = run_json(capsys, "fk", *q, "--urdf", ur5_urdf, "--measured-frame", "tool0")
    assert d["closure_residual"] == 0.0 and d["closure_condition_number"] == 1.0
    clm = pp.load_model(ur5_urdf, measured_frame="tool0")
    expected = pp.solve_forward_kinematics(clm, [float(v) for v in q]).oMplatform
    np.testing.assert_allclose(d["platform"]["position"], expected.translation, atol=1e-12)


def test_ik_with_a_named_task_on_a_serial_arm(capsys, ur5_urdf):
    """Six actuators: the whole pose by default; the solution reaches it (FK of the result)."""
    target = ["0.3", "0.2", "0.4", "0.1", "0.2", "0.3"]
    d = run_json(capsys, "ik", *target, "--urdf", ur5_urdf, "--measured-frame", "tool0")
    assert d["task"] == ["x", "y", "z", "rx", "ry", "rz"] and d["residual"] <= 1e-12
    clm = pp.load_model(ur5_urdf, measured_frame="tool0")
    reached = pp.pose_components(pp.solve_forward_kinematics(clm, d["actuators"]).oMplatform)
    np.testing.assert_allclose(reached, [float(v) for v in target], atol=1e-9)


def test_ik_task_is_declared_by_the_model(capsys):
    d = run_json(capsys, "ik", "0.40", "0.02", "-0.01")
    assert d["task"] == ["z", "rx", "ry"]  # <ik_task components="z rx ry"/> in prru.urdf
    reordered = run_json(capsys, "ik", "0.02", "0.40", "-0.01", "--task", "rx,z,ry")
    np.testing.assert_allclose(reordered["actuators"], d["actuators"], atol=1e-12)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["ik", "0.40", "0.02", "--task", "z,rx"], r"fewer leave the pose under-determined"),
        (["ik", "0.40", "0.02"], r"3 task components .* and as many target values"),
        (["ik", "0.4", "0", "0", "--task", "z,z,rx"], r"expected distinct names among"),
        (["ik", "0.4", "0", "0", "--task", "z,tilt,rx"], r"expected distinct names among"),
        (["fk", "0", "0", "0", "--measured-frame", "nope"], r"measured frame 'nope' is not a link"),
    ],
    ids=["under-determined", "too-few-values", "repeated", "unknown", "bad-frame"],
)
def test_task_and_frame_errors(capsys, args, match):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(match, err), err


def test_info_prints_actuator_units_by_joint_type(capsys, ur5_urdf):
    assert main(["info", "--urdf", ur5_urdf, "--measured-frame", "tool0"]) == 0
    out = capsys.readouterr().out
    assert "shoulder_pan_joint [-3.142, +3.142] rad" in out
    assert main(["info"]) == 0
    assert "limb1_p [-0.100, +0.100] m" in capsys.readouterr().out


# ------------------------------------------------------------------------------ model sources
ONSHAPE = Path(__file__).parent / "data" / "onshape"


def test_robot_option_loads_a_library_mechanism(capsys):
    info = run_json(capsys, "info", "--robot", "6-UPS")
    assert len(info["actuated_joints"]) == 6
    rc, _, err = run(capsys, "info", "--robot", "6-UPS", "--urdf", pp.locate_urdf())
    assert rc == 2 and "--urdf" in err and "--robot" in err


@pytest.mark.parametrize(
    ("argv", "n_closures"),
    [
        (("--urdf", ONSHAPE / "rusr_ball.urdf", "--mjcf", ONSHAPE / "rusr_ball.xml"), 1),
        (("--urdf", ONSHAPE / "rusr_ball.urdf", "--closure", "s=3d"), 1),
    ],
    ids=["mjcf", "closure"],
)
def test_onshape_closures_from_the_command_line(capsys, argv, n_closures):
    info = run_json(capsys, "info", *argv)
    assert len(info["closures"]) == n_closures


@pytest.mark.parametrize(
    ("value", "match"),
    [("s", "NAME=TYPE"), ("=3d", "NAME=TYPE"), ("s=", "NAME=TYPE")],
    ids=["no-equals", "no-name", "no-type"],
)
def test_closure_option_is_validated(capsys, value, match):
    rc, _, err = run(capsys, "info", "--urdf", ONSHAPE / "rusr_ball.urdf", "--closure", value)
    assert rc == 2 and match in err and len(err.strip().splitlines()) == 1


def test_untyped_closing_pair_is_one_line(capsys):
    rc, _, err = run(capsys, "info", "--urdf", ONSHAPE / "rusr_ball.urdf")
    assert rc == 2 and "closing_" in err and len(err.strip().splitlines()) == 1


def test_sdf_from_the_command_line(capsys):
    cassie = pp.locate_example_robot("cassie_description/robots/cassie.sdf")
    motors = ",".join(f"left-{m}-op" for m in ("roll", "yaw", "pitch", "knee", "foot"))
    springs = ("knee-shin-joint", "knee-spring-joint", "shin-spring-joint", "tarsus-spring-joint")
    locks = [a for j in springs for a in ("--lock", f"left-{j}")] + ["--lock", "right-*"]
    info = run_json(
        capsys,
        "info",
        "--urdf",
        cassie,
        "--actuated",
        motors,
        *locks,
        "--closure",
        "left-achilles-spring-joint=3d",
        "--measured-frame",
        "left-foot",
    )
    assert len(info["actuated_joints"]) == 5 and len(info["closures"]) == 2


def test_demo_refuses_model_options_it_would_ignore(capsys, tmp_path):
    rc, _, err = run(capsys, "demo", "--out", tmp_path / "d", "--robot", "3-PRS")
    assert rc == 2 and "--robot" in err and "only --urdf" in err


@pytest.mark.parametrize(
    ("region", "poses"), [("measured", 7), ("workspace", 7)], ids=["measured", "workspace"]
)
def test_accuracy_region(capsys, noisy_file, tmp_path, region, poses):
    """The predicted accuracy at measured rows (the default: where the data can check it) or at
    poses drawn from the whole actuator range."""
    argv = ["calibrate", noisy_file, "--out", tmp_path / "a.urdf", "--level", "full"]
    rc, out, err = run(capsys, *argv, "--accuracy-poses", str(poses), "--accuracy-region", region)
    assert rc == 0, err
    assert f"predicted accuracy over {poses} {region} poses" in out


def test_marker_noise_pooled_is_passed_to_the_fit(capsys, tmp_path, monkeypatch):
    """--marker-noise reaches the fit (the estimate itself: tests/test_reflectors.py)."""
    seen = {}

    def fake(clm, meas, **options):
        seen.update(options)
        raise KeyboardInterrupt  # stop before the work: only the options matter here

    monkeypatch.setattr(cal, "calibrate", fake)
    clm = pp.load_model()
    path = tmp_path / "m.csv"
    pp.write_measurements(path, cal.simulate(clm, 12, seed=5).measurements)
    argv = ["calibrate", path, "--out", tmp_path / "m.urdf", "--level", "full"]
    rc, _, _ = run(capsys, *argv, "--marker-noise", "pooled")
    assert rc == 130
    assert seen["marker_noise"] == "pooled"


# ------------------------------------------------------- files as exporters write them (loading)
def _rounded_3rrr(tmp_path: Path) -> Path:
    """The planar 3-RRR with an anchor 5e-7 m off its plane, as a rounding exporter leaves it:
    its loops close to 5e-7 in least squares only."""
    xml = pp.load_mechanism("3-RRR").urdf_xml
    anchor = 'xyz="-0.12990381056766578 -0.07500000000000001 0"'
    assert xml.count(anchor) == 1
    path = tmp_path / "rounded.urdf"
    path.write_text(xml.replace(anchor, anchor[:-2] + ' 5e-7"'))
    return path


def test_rounded_file_warns_and_fk_refuses_without_the_repair(capsys, tmp_path):
    path = _rounded_3rrr(tmp_path)
    rc, _, err = run(capsys, "fk", "--urdf", path, "0", "0", "0")
    assert rc == 2
    lines = err.strip().splitlines()
    assert lines[0].startswith("prru-pin: warning: ") and "inconsistent loops" in lines[0]
    assert "--repair-geometry" in lines[0]
    assert lines[-1].startswith("prru-pin: error: forward kinematics")


def test_repair_geometry_option_closes_the_loops_and_prints_the_change(capsys, tmp_path):
    path = _rounded_3rrr(tmp_path)
    rc, out, err = run(capsys, "fk", "--urdf", path, "--repair-geometry", "0", "0", "0", "--json")
    assert rc == 0, err
    assert re.search(
        r"note: geometry repaired: closure residual 5\.00e-07 -> \d\.\d\de-1[4-9]", err
    )
    assert re.search(r"note: repair limb\d_\w\.(v|w)[xyz]: [+-]\d\.\d{3}e-\d\d (m|rad)", err)
    assert json.loads(out)["closure_residual"] <= CLOSURE_TOL


def test_limit_and_start_options_reach_the_model(capsys, tmp_path):
    xml = pp.load_mechanism("5-bar").urdf_xml
    root = ET.fromstring(xml)
    limit = next(j for j in root.findall("joint") if j.get("name") == "limb1_a").find("limit")
    assert limit is not None
    del limit.attrib["lower"], limit.attrib["upper"]
    path = tmp_path / "nolimits.urdf"
    path.write_text(ET.tostring(root, encoding="unicode"))
    rc, _, err = run(capsys, "info", "--urdf", path, "--json")
    assert rc == 0, err
    assert "warning: " in err and "without lower/upper limits" in err and "limb1_a [" in err
    d = run_json(
        capsys, "info", "--urdf", path, "--limit", "limb1_a=-0.25,0.35", "--start", "limb1_a=0.1"
    )
    assert d["actuator_limits"]["limb1_a"] == [-0.25, 0.35]
    assert d["home"]["actuators"][0] == 0.1  # the start's actuated value is held exactly


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["--limit", "limb1_a=0.3"], r"'limb1_a=0.3' is invalid; expected JOINT=LO,HI"),
        (["--limit", "limb1_a=0.3,-0.3"], r"expected JOINT=LO,HI with finite LO < HI"),
        (
            ["--limit", "x=-1,1", "--limit", "x=-2,2"],
            r"--limit = \['x'\] .*each joint limited once",
        ),
        (["--start", "limb1_bb=0"], r"unknown joint \(start\) 'limb1_bb'; valid: limb1_b"),
        (["--limit", "nope=-1,1"], r"unknown joint \(limits\) 'nope'"),
        (["--robot", "5-bar", "--start", "limb1_b=0"], r"--start = 'given with --robot'"),
    ],
    ids=[
        "limit-one-number",
        "limit-reversed",
        "limit-twice",
        "start-unknown",
        "limit-unknown",
        "robot",
    ],
)
def test_bad_load_options_are_one_line_exit_2(capsys, tmp_path, argv, match):
    if "--robot" not in argv:
        path = tmp_path / "fivebar.urdf"
        path.write_text(pp.load_mechanism("5-bar").urdf_xml)
        argv = ["--urdf", str(path), *argv]
    rc, _, err = run(capsys, "info", *argv)
    assert rc == 2
    assert re.search(match, err), err
    assert err.strip().splitlines()[-1].startswith("prru-pin: error: ") or "usage:" in err


def test_identifiability_names_an_under_count_as_a_defect(capsys, monkeypatch):
    """A derivation whose count is below the numerical rank is reported as an under-count, never
    as a direction "lost by the mechanism"; exit 3. No mechanism of the library or the test data
    under-counts (the Gepetto ball-loop five-bar did, below): here the 5-bar's derivation is made
    to call its measured frame's vx unidentifiable."""
    from prru_pin.identifiability import MinimalParameters

    def wrong(em, *args, **kwargs):
        true = pp.minimal_parameters(em, *args, **kwargs)
        extra = np.eye(em.n)[em.index("platform.vx")]
        keep = [i for i in true.indices if i != em.index("platform.vx")]
        return MinimalParameters(
            indices=np.array(keep),
            names=tuple(em.names[i] for i in keep),
            units=tuple(em.units[i] for i in keep),
            removed=true.removed,
            null_space=np.column_stack([true.null_space, extra]),
            null_directions=true.null_directions,
        )

    monkeypatch.setattr("prru_pin.identifiability._report.minimal_parameters", wrong)
    code, out, err = run(capsys, "identifiability", "--robot", "5-bar")
    assert code == 3
    assert "the analytic count is the lower one" in err
    assert "identified, though called unidentifiable:" in out
    assert "lost by the mechanism" not in out


def test_identifiability_of_the_ball_loop_five_bar_agrees(capsys):
    """The Gepetto spatial five-bar with a ball loop (a third-party zoo row) under-counted, 22
    against a rank of 24: its loop holds a joint where a sweep across it does not hold."""
    from prru_pin.zoo import thirdparty

    path = thirdparty("thirdparty:gepetto/5bar_linkage_iso3d").path
    argv = ("identifiability", "--urdf", str(path), "--measured-frame", "effector")
    code, out, err = run(capsys, *argv)
    assert code == 0, err
    assert "the analytic count is the lower one" not in err
    assert "identified, though called unidentifiable" not in out


@pytest.mark.parametrize(
    ("given", "why"),
    [
        (("--units", "mm"), "the actuators moved at most 0.10% of their ranges (below 1%)"),
        # the file's noise is 1e-5 m: a reduced chi-square near 1e6, 100 times the threshold
        (("--noise-position", "1e-8"), "reduced chi-square"),
    ],
    ids=["metres-read-as-mm", "noise-1000-times-too-small"],
)
@pytest.mark.parametrize("force_write", [False, True], ids=["refused", "force-write"])
def test_a_fit_that_cannot_be_right_is_not_written(
    capsys, pose_file, tmp_path, given, why, force_write
):
    urdf, report = tmp_path / "c.urdf", tmp_path / "r.json"
    argv = ["calibrate", pose_file, "--out", urdf, "--report", report, "--level", "offsets"]
    rc, out, err = run(capsys, *argv, *given, *(["--force-write"] if force_write else []))
    assert "Traceback" not in err
    if not force_write:
        assert rc == EXIT_IMPLAUSIBLE_FIT == 4
        assert out == "" and len(err.splitlines()) == 1, err
        assert err.startswith("prru-pin: error: the fit cannot be right: "), err
        assert why in err and "--force-write writes" in err
        assert not urdf.exists() and not report.exists()
    else:
        assert rc == 0, err
        assert f"prru-pin: warning: the fit cannot be right: {why}" in err
        assert urdf.is_file() and report.is_file()


def test_the_plausibility_bounds_leave_good_fits_alone(capsys, pose_file, tmp_path):
    # the simulated noise (10 um, 20 urad) is 1000 and 2500 times below the bounds
    assert MAX_NOISE_ESTIMATE == {"m": 0.01, "rad": 0.05}
    urdf, report = tmp_path / "c.urdf", tmp_path / "r.json"
    rc, _, err = run(capsys, "calibrate", pose_file, "--out", urdf, "--report", report, *FULL)
    assert rc == 0, err
    details = json.loads(report.read_text())["details"]
    assert details["noise_estimate"]["m"] < MAX_NOISE_ESTIMATE["m"] / 100
    assert details["noise_estimate"]["rad"] < MAX_NOISE_ESTIMATE["rad"] / 100


# ----------------------------------------------------------------------------------------------
# What a report becomes: exports from the report, the HTML report of an existing run


@pytest.fixture(scope="module")
def exported(workflow, tmp_path_factory) -> dict[str, Path]:
    """One calibrate run that writes the HTML report and the xacro overlay in one go."""
    d = tmp_path_factory.mktemp("exported")
    paths = {"urdf": d / "c.urdf", "report": d / "r.json", "html": d / "r.html"}
    paths["overlay"] = d / "overlay.yaml"
    argv = ["calibrate", workflow["csv"], "--out", paths["urdf"], "--report", paths["report"]]
    argv += ["--html", paths["html"], "--export", f"xacro-yaml={paths['overlay']}"]
    assert run_quiet(*argv) == 0
    return paths


def test_calibrate_writes_html_and_export(exported):
    doc = json.loads(exported["report"].read_text())
    (check,) = doc["exports"]
    # the reload check's own bound (export.EXPORT_TOL): beyond it nothing would be written
    assert check["kind"] == "xacro-yaml" and check["max_position_m"] <= 1e-12
    assert exported["overlay"].is_file() and exported["html"].stat().st_size > 100_000
    assert {"calibrated_model", "robot_load", "provenance"} <= set(doc)


@pytest.mark.parametrize("kind", ["urdf", "xacro-yaml", "mjcf"], ids=str)
def test_export_from_report(capsys, exported, tmp_path, kind):
    out = tmp_path / f"model.{kind}"
    d = run_json(capsys, "export", exported["report"], "--as", kind, "--out", out, "--poses", 5)
    # 1e-12: the writer's bound; the reload reproduces the calibrated model to rounding
    assert d["max_position_m"] <= 1e-12 and d["max_orientation_rad"] <= 1e-12
    assert out.is_file()


def test_export_refuses_a_changed_robot(capsys, workflow, tmp_path):
    urdf = tmp_path / "robot.urdf"
    urdf.write_text(Path(pp.locate_urdf("prru.urdf")).read_text())
    report = tmp_path / "r.json"
    argv = ["calibrate", workflow["csv"], "--urdf", urdf, "--out", tmp_path / "c.urdf"]
    assert run_quiet(*argv, "--report", report, "--level", "offsets") == 0
    urdf.write_text(urdf.read_text() + "\n<!-- edited -->\n")
    rc, out, err = run(capsys, "export", report, "--as", "urdf", "--out", tmp_path / "e.urdf")
    assert_one_line_error(rc, out, err, "changed since")
    assert not (tmp_path / "e.urdf").exists()


def test_report_renders_an_existing_run(capsys, exported, tmp_path):
    out = tmp_path / "again.html"
    rc, _, err = run(capsys, "report", exported["report"], "--html", out)
    assert rc == 0, err
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")


@pytest.mark.parametrize(
    "argv, match",
    [
        (["export", "{truth}", "--as", "urdf", "--out", "{tmp}/x.urdf"], "no calibrated_model"),
        (["report", "{truth}", "--html", "{tmp}/x.html"], "it has no model"),
        (["calibrate", "{csv}", "--out", "{tmp}/c.urdf", "--export", "step={tmp}/x"], "KIND=PATH"),
    ],
    ids=["export-of-a-truth", "report-of-a-truth", "unknown-export-kind"],
)
def test_record_commands_refuse(capsys, workflow, tmp_path, argv, match):
    fill = {"truth": workflow["truth"], "csv": workflow["csv"], "tmp": tmp_path}
    rc, out, err = run(capsys, *[a.format(**fill) for a in argv])
    assert rc == 2 and not out and match in err and len(err.strip().splitlines()) <= 2, err
