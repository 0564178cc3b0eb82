"""The scripts of ``examples/`` run as a user runs them and print what their docstrings promise."""

from __future__ import annotations

import re
import runpy
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(capsys, monkeypatch, name: str, *args: str) -> str:
    monkeypatch.setattr(sys, "argv", [str(EXAMPLES / name), *args])
    runpy.run_path(str(EXAMPLES / name), run_name="__main__")
    return capsys.readouterr().out


def _number(pattern: str, text: str) -> float:
    match = re.search(pattern, text)
    assert match, (pattern, text)
    return float(match.group(1))


def test_every_example_is_tested():
    tested = {"forward_kinematics.py", "identifiability.py", "calibrate_simulated.py"}
    tested |= {"serial_arm.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_forward_kinematics(capsys, monkeypatch):
    out = _run(capsys, monkeypatch, "forward_kinematics.py")
    # the solver closes the loops to 1e-12; the IK round trip meets the same tolerance
    assert _number(r"closure residual: (\S+)", out) < 1e-10
    assert _number(r"command back to (\S+) m", out) < 1e-9


def test_identifiability(capsys, monkeypatch):
    out = _run(capsys, monkeypatch, "identifiability.py")
    lines = out.splitlines()
    assert len(lines) == 3 and all(line.endswith(": agree") for line in lines), out
    assert "analytic  60, numeric  60" in lines[0]  # the 3-PRRU's 4r + 2p + 6


def test_calibrate_simulated(capsys, monkeypatch, tmp_path):
    out = _run(capsys, monkeypatch, "calibrate_simulated.py", str(tmp_path))
    assert (tmp_path / "calibrated.urdf").is_file()
    # 10 um noise per axis over 100 poses: a few um held out (3.5 um seen); the nominal robot
    # with a fitted registration is a fraction of a millimetre off
    assert _number(r"calibrated (\S+) um", out) < 15
    assert _number(r"nominal (\S+) mm", out) > 0.1


@pytest.mark.parametrize("name", ["serial_arm.py"], ids=["ur10"])
def test_serial_arm(capsys, monkeypatch, name):
    out = _run(capsys, monkeypatch, name)
    # 10 um noise, 60 reflector readings, 27 unknowns: 7.3 um seen held out; the nominal arm is
    # millimetres off
    assert _number(r"calibrated (\S+) um", out) < 20
    assert _number(r"nominal (\S+) mm", out) > 1
