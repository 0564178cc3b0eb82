"""Inputs that can never hurt: one table of malformed and hazardous inputs to ``prru-pin``.

Every row runs ``prru_pin.cli.main`` in-process and states the exact outcome: the exit code and a
regular expression that the one line on stderr must match in full (``re.fullmatch``), or None
when stderr must be empty (a hazard that is handled and succeeds). No row may print a traceback,
and a row may check afterwards what stayed untouched (inputs, outputs, temporary files).

Categories: numeric arguments (0, negative, NaN, inf, 1e308 where they apply), output paths
(inputs, twice one path, devices, FIFOs, folders, missing folders, links, stale temporary files),
input files (URDFs, measurement CSVs, device-frame JSON: empty, binary, BOM, wrong delimiters,
1e308, FIFOs, devices) and signals (Ctrl-C while parsing, computing and writing).

The tests aimed at device nodes forbid ``os.replace`` (see ``env``) so that a regression can never
replace ``/dev/null`` on the machine running them.
"""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import prru_pin as pp
import prru_pin.cli as cli
import prru_pin.outputs as outputs
from prru_pin import calibration as cal
from prru_pin.io import write_measurements

E = "prru-pin: error: "  # every error line starts so
SHIPPED = pp.locate_urdf().read_text()


@dataclass
class Env:
    """What a row's setup may use: its own folder, monkeypatch, a valid measurement text."""

    tmp: Path
    monkeypatch: pytest.MonkeyPatch
    good_csv: str
    notes: dict[str, object] = field(default_factory=dict)

    def file(self, name: str, content: str | bytes = "") -> Path:
        path = self.tmp / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content, encoding="utf-8")
        return path

    def csv(self, text: str | bytes | None = None, name: str = "m.csv") -> Path:
        return self.file(name, self.good_csv if text is None else text)

    def edited_csv(self, row: int, column: str, value: str) -> Path:
        """The valid file with one cell replaced (row 1-based, header not counted)."""
        lines = self.good_csv.splitlines()
        header = lines[0].split(",")
        cells = lines[row].split(",")
        cells[header.index(column)] = value
        lines[row] = ",".join(cells)
        return self.csv("\n".join(lines) + "\n")

    def urdf(self, old: str, new: str) -> Path:
        assert old in SHIPPED, old
        return self.file("robot.urdf", SHIPPED.replace(old, new, 1))

    def fifo(self, name: str = "pipe") -> Path:
        path = self.tmp / name
        os.mkfifo(path)
        return path

    def interrupt(self, target: object, name: str) -> None:
        """Make ``target.name`` raise KeyboardInterrupt (Ctrl-C) when called."""

        def ctrl_c(*args, **kwargs):
            raise KeyboardInterrupt

        self.monkeypatch.setattr(target, name, ctrl_c)

    def temps(self) -> list[str]:
        return sorted(p.name for p in self.tmp.iterdir() if p.name.endswith(".tmp"))


Setup = Callable[[Env], list]
Check = Callable[[Env], None]


def case(ident: str, setup: Setup, rc: int, line: str | None, check: Check | None = None):
    return pytest.param(setup, rc, line, check, id=ident)


def _unchanged_csv(env: Env) -> None:
    assert (env.tmp / "m.csv").read_text() == env.good_csv
    assert env.temps() == []


def _nothing_written(env: Env) -> None:
    names = sorted(p.name for p in env.tmp.iterdir())
    assert names == sorted(env.notes.get("expected", [])), names


def _simulate(env: Env, *extra: object) -> list:
    return ["simulate", "--out", env.tmp / "s.csv", "--poses", "3", *extra]


def _calibrate(env: Env, *extra: object) -> list:
    return ["calibrate", env.csv(), "--out", env.tmp / "c.urdf", *extra]


def _inf(option: str, unit: str, low: str = "> 0", high: str = "1") -> str:
    bounds = f"{low} and <= {high}" if high else low
    return rf"argument {option}: '(.*)' is invalid; expected a finite number {bounds} \[{unit}\]"


NOISE_P = _inf("--noise-position", "m")
NOISE_O = _inf("--noise-orientation", "rad", high="3.14159")
ERROR_P = _inf("--error-position", "m", low=">= 0")
ERROR_O = _inf("--error-orientation", "rad", low=">= 0", high="3.14159")
REFLECTOR = (
    r"argument --reflector: '(.*)' is invalid; expected a finite number >= -100 and <= 100 \[m\]"
)
FINITE = r"argument (Q|z|rx|ry): '(.*)' is invalid; expected a finite number"
POSES = (
    r"argument --poses: '(.*)' is (invalid|not an integer); expected an integer >= 1 and <= 100000"
)
SEED = r"argument --seed: '(.*)' is (invalid|not an integer); expected an integer >= 0"
TRIALS = (
    r"argument --trials: '(.*)' is (invalid|not an integer); expected an integer >= 0 and <= 10000"
)
OUT_OF_REACH = (
    r"inverse kinematics did not converge: residual .* after 0 iterations; target \{.*\} is out "
    r"of reach: "
)
NEVER = r"which is never replaced, even with force \(only a file is\)"
INPUT = r"an input is never replaced, even with force"


NUMERIC = [
    case("noise-position-0", lambda e: _simulate(e, "--noise-position", "0"), 2, E + NOISE_P),
    case("noise-position-nan", lambda e: _simulate(e, "--noise-position", "nan"), 2, E + NOISE_P),
    case("noise-position-inf", lambda e: _simulate(e, "--noise-position", "inf"), 2, E + NOISE_P),
    case(
        "noise-position-minus-inf",
        lambda e: _simulate(e, "--noise-position", "-inf"),
        2,
        E + NOISE_P,
    ),
    case(
        "noise-position-negative-exponent",
        lambda e: _simulate(e, "--noise-position", "-1e-5"),
        2,
        E + NOISE_P,
    ),
    case(
        "noise-position-1e308", lambda e: _simulate(e, "--noise-position", "1e308"), 2, E + NOISE_P
    ),
    case(
        "noise-position-not-a-number",
        lambda e: _simulate(e, "--noise-position", "1mm"),
        2,
        E + r"argument --noise-position: invalid float value: '1mm'",
    ),
    case("noise-orientation-0", lambda e: _simulate(e, "--noise-orientation", "0"), 2, E + NOISE_O),
    case(
        "noise-orientation-negative",
        lambda e: _simulate(e, "--noise-orientation", "-2e-5"),
        2,
        E + NOISE_O,
    ),
    case(
        "noise-orientation-above-pi",
        lambda e: _simulate(e, "--noise-orientation", "4"),
        2,
        E + NOISE_O,
    ),
    case(
        "noise-orientation-nan",
        lambda e: _simulate(e, "--noise-orientation", "NaN"),
        2,
        E + NOISE_O,
    ),
    case(
        "error-position-negative", lambda e: _simulate(e, "--error-position", "-1"), 2, E + ERROR_P
    ),
    case("error-position-nan", lambda e: _simulate(e, "--error-position", "nan"), 2, E + ERROR_P),
    case(
        "error-position-1e308", lambda e: _simulate(e, "--error-position", "1e308"), 2, E + ERROR_P
    ),
    case(
        "error-orientation-inf",
        lambda e: _simulate(e, "--error-orientation", "inf"),
        2,
        E + ERROR_O,
    ),
    case(
        "error-orientation-negative",
        lambda e: _simulate(e, "--error-orientation", "-0.001"),
        2,
        E + ERROR_O,
    ),
    case(
        "calibrate-noise-position-0",
        lambda e: _calibrate(e, "--noise-position", "0"),
        2,
        E + NOISE_P,
    ),
    case(
        "calibrate-noise-orientation-inf",
        lambda e: _calibrate(e, "--noise-orientation", "inf"),
        2,
        E + NOISE_O,
    ),
    case("poses-0", lambda e: _simulate(e, "--poses", "0"), 2, E + POSES),
    case("poses-negative", lambda e: _simulate(e, "--poses", "-3"), 2, E + POSES),
    case("poses-fraction", lambda e: _simulate(e, "--poses", "2.5"), 2, E + POSES),
    case("poses-1e308", lambda e: _simulate(e, "--poses", "1e308"), 2, E + POSES),
    case("poses-nan", lambda e: _simulate(e, "--poses", "nan"), 2, E + POSES),
    case("poses-huge", lambda e: _simulate(e, "--poses", "100000000000"), 2, E + POSES),
    case("identifiability-poses-0", lambda e: ["identifiability", "--poses", "0"], 2, E + POSES),
    case("seed-negative", lambda e: _simulate(e, "--seed", "-1"), 2, E + SEED),
    case("seed-nan", lambda e: _simulate(e, "--seed", "nan"), 2, E + SEED),
    case("seed-1e308", lambda e: _simulate(e, "--seed", "1e308"), 2, E + SEED),
    case(
        "identifiability-seed-negative", lambda e: ["identifiability", "--seed", "-5"], 2, E + SEED
    ),
    case(
        "demo-seed-negative", lambda e: ["demo", "--out", e.tmp / "d", "--seed", "-1"], 2, E + SEED
    ),
    case(
        "demo-trials-negative",
        lambda e: ["demo", "--out", e.tmp / "d", "--trials", "-1"],
        2,
        E + TRIALS,
    ),
    case(
        "demo-trials-inf",
        lambda e: ["demo", "--out", e.tmp / "d", "--trials", "inf"],
        2,
        E + TRIALS,
    ),
    case(
        "demo-trials-huge",
        lambda e: ["demo", "--out", e.tmp / "d", "--trials", "10001"],
        2,
        E + TRIALS,
    ),
    case(
        "reflector-nan",
        lambda e: _simulate(e, "--position-only", "--reflector", "nan", "0", "0"),
        2,
        E + REFLECTOR,
    ),
    case(
        "reflector-1e308",
        lambda e: ["identifiability", "--measure", "position", "--reflector", "0", "0", "1e308"],
        2,
        E + REFLECTOR,
    ),
    case(
        "reflector-minus-inf",
        lambda e: ["validate", e.csv(), "--reflector", "-inf", "0", "0"],
        2,
        E + REFLECTOR,
    ),
    case(
        "reflector-overflowing-literal",
        lambda e: _calibrate(e, "--reflector", "1e999", "0", "0"),
        2,
        E + REFLECTOR,
    ),
    case("fk-nan", lambda e: ["fk", "nan", "0", "0"], 2, E + FINITE),
    case("fk-inf", lambda e: ["fk", "0", "inf", "0"], 2, E + FINITE),
    case("fk-minus-inf", lambda e: ["fk", "0", "0", "-inf"], 2, E + FINITE),
    case(
        "fk-1e308",
        lambda e: ["fk", "1e308", "0", "0"],
        2,
        E + r"actuator limb1_p = 1e\+308 is outside its limits \[-0\.1, 0\.1\]",
    ),
    case(
        "fk-text",
        lambda e: ["fk", "0", "zero", "0"],
        2,
        E + r"argument Q: invalid float value: 'zero'",
    ),
    case("ik-nan", lambda e: ["ik", "nan", "0", "0"], 2, E + FINITE),
    case("ik-inf-tilt", lambda e: ["ik", "0.4", "0", "inf"], 2, E + FINITE),
    case(
        "ik-1e308",
        lambda e: ["ik", "1e308", "0", "0"],
        2,
        E
        + OUT_OF_REACH
        + r"z is 1e\+308 m from the start pose, more than the 50 m \(10000 continuation steps\) that a solve may travel",
    ),
    case(
        "ik-minus-1e308",
        lambda e: ["ik", "-1e308", "0", "0"],
        2,
        E + OUT_OF_REACH + r"z is 1e\+308 m from the start pose, .*",
    ),
    case(
        "ik-1e10-returns",
        lambda e: ["ik", "1e10", "0", "0"],
        2,
        E + OUT_OF_REACH + r"z is 1e\+10 m from the start pose, .*",
    ),
    case(
        "ik-tilt-1e308",
        lambda e: ["ik", "0.4", "1e308", "0"],
        2,
        E + OUT_OF_REACH + r"the rotation-vector components \(rx, ry\) have norm 1e\+308 rad > pi",
    ),
    case(
        "ik-tilt-above-pi",
        lambda e: ["ik", "0.4", "-4", "0"],
        2,
        E + OUT_OF_REACH + r"the rotation-vector components \(rx, ry\) have norm 4 rad > pi",
    ),
]


def _calibrate_into(env: Env, out: object, report: object) -> list:
    return ["calibrate", env.csv(), "--out", out, "--report", report, "--force"]


def _linked(env: Env, kind: str) -> Path:
    data = env.csv()
    link = env.tmp / f"{kind}.csv"
    (os.link if kind == "hard" else os.symlink)(data, link)
    return link


def _stale_then_simulate(env: Env) -> list:
    env.file(".s.csv.0123456789ab.tmp", "half of a killed run")
    env.notes["expected"] = ["s.csv", ".s.csv.0123456789ab.tmp"]
    return _simulate(env)


def _no_replace(env: Env) -> None:
    def forbidden(src, dst):
        raise AssertionError(f"os.replace({src!r}, {dst!r}) must not be reached")

    env.monkeypatch.setattr(os, "replace", forbidden)


def _dev_null(env: Env, command: str) -> list:
    _no_replace(env)
    if command == "simulate":
        return ["simulate", "--out", "/dev/null", "--force"]
    return ["calibrate", env.csv(), "--out", "o.urdf", "--report", "/dev/null", "--force"]


def _dev_null_kept(env: Env) -> None:
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


OUTPUT_PATHS = [
    case(
        "out-is-the-input-csv",
        lambda e: _calibrate_into(e, e.tmp / "m.csv", e.tmp / "r.json"),
        2,
        E + rf"cannot write .*m\.csv: it is the input .*m\.csv; {INPUT}",
        _unchanged_csv,
    ),
    case(
        "report-is-the-input-csv",
        lambda e: _calibrate_into(e, e.tmp / "c.urdf", "m.csv"),
        2,
        E + rf"cannot write .*m\.csv: it is the input .*m\.csv; {INPUT}",
        _unchanged_csv,
    ),
    case(
        "out-is-a-hard-link-to-the-input",
        lambda e: ["calibrate", e.csv(), "--out", _linked(e, "hard"), "--force"],
        2,
        E
        + rf"cannot write .*hard\.csv: it is the same file as the input .*m\.csv \(a hard link\); {INPUT}",
        _unchanged_csv,
    ),
    case(
        "report-is-a-symlink-to-the-input",
        lambda e: [
            "calibrate",
            e.csv(),
            "--out",
            e.tmp / "c.urdf",
            "--report",
            _linked(e, "soft"),
            "--force",
        ],
        2,
        E + rf"cannot write .*soft\.csv: it is the input .*m\.csv; {INPUT}",
        _unchanged_csv,
    ),
    case(
        "out-is-the-urdf-input",
        lambda e: [
            "simulate",
            "--urdf",
            e.urdf("<robot", "<robot"),
            "--out",
            e.tmp / "robot.urdf",
            "--force",
        ],
        2,
        E + rf"cannot write .*robot\.urdf: it is the input .*robot\.urdf; {INPUT}",
    ),
    case(
        "truth-is-the-urdf-input",
        lambda e: [
            "simulate",
            "--urdf",
            e.urdf("<robot", "<robot"),
            "--out",
            e.tmp / "s.csv",
            "--truth",
            e.tmp / "robot.urdf",
            "--force",
        ],
        2,
        E + rf"cannot write .*robot\.urdf: it is the input .*robot\.urdf; {INPUT}",
    ),
    case(
        "out-equals-report",
        lambda e: ["calibrate", e.csv(), "--out", e.tmp / "o", "--report", e.tmp / "o"],
        2,
        E
        + r"cannot write .*/o: it is also the output .*/o; every output of a run needs its own path",
    ),
    case(
        "out-equals-truth-spelled-differently",
        lambda e: ["simulate", "--out", e.tmp / "s.csv", "--truth", f"{e.tmp}/./s.csv"],
        2,
        E
        + r"cannot write .*/\./s\.csv: it is also the output .*/s\.csv; every output of a run needs its own path",
    ),
    case(
        "out-dev-null-force",
        lambda e: _dev_null(e, "simulate"),
        2,
        E + rf"cannot write /dev/null: it is a character device, {NEVER}",
        _dev_null_kept,
    ),
    case(
        "report-dev-null-force",
        lambda e: _dev_null(e, "calibrate"),
        2,
        E + rf"cannot write /dev/null: it is a character device, {NEVER}",
        _dev_null_kept,
    ),
    case(
        "out-fifo-force",
        lambda e: ["simulate", "--out", e.fifo(), "--force"],
        2,
        E + rf"cannot write .*pipe: it is a FIFO \(named pipe\), {NEVER}",
    ),
    case(
        "out-folder-force",
        lambda e: ["simulate", "--out", e.tmp, "--force"],
        2,
        E + rf"cannot write .*: it is a folder, {NEVER}",
    ),
    case(
        "out-missing-folder",
        lambda e: ["simulate", "--out", e.tmp / "no" / "s.csv"],
        2,
        E
        + r"cannot write .*/no/s\.csv: the folder .*/no does not exist \(outputs go into an existing folder\)",
    ),
    case(
        "out-below-a-file",
        lambda e: ["simulate", "--out", e.csv() / "s.csv"],
        2,
        E + r"cannot write .*m\.csv/s\.csv: .*m\.csv is not a folder",
    ),
    case(
        "out-exists-without-force",
        lambda e: ["simulate", "--out", e.csv()],
        2,
        E + r".*m\.csv exists; pass --force to overwrite it",
        _unchanged_csv,
    ),
    case(
        "stale-temp-of-a-killed-run-does-not-block", _stale_then_simulate, 0, None, _nothing_written
    ),
    case(
        "demo-out-is-a-file",
        lambda e: ["demo", "--out", e.csv()],
        2,
        E + r"cannot write .*m\.csv: it is a file, and the files go into a folder",
    ),
    case(
        "demo-out-dev-null",
        lambda e: ["demo", "--out", "/dev/null"],
        2,
        E + r"cannot write /dev/null: it is a character device, and the files go into a folder",
    ),
    case(
        "demo-out-fifo",
        lambda e: ["demo", "--out", e.fifo()],
        2,
        E + r"cannot write .*pipe: it is a FIFO \(named pipe\), and the files go into a folder",
    ),
]


def _bad_urdf(old: str, new: str, *command: str) -> Setup:
    return lambda e: [*(command or ["info"]), "--urdf", e.urdf(old, new)]


U = E + r".*robot\.urdf: "
URDFS = [
    case(
        "urdf-zero-length-axis",
        _bad_urdf('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'),
        2,
        U
        + r"joint 'limb1_r1' <axis> xyz='0 0 0' has zero length \(norm 0 < 1e-12\); a movable joint needs a direction",
    ),
    case(
        "urdf-axis-without-xyz",
        _bad_urdf('<axis xyz="0 1 0"/>', "<axis/>", "fk", "0", "0", "0"),
        2,
        U
        + r"joint 'limb1_r1' <axis> has no xyz attribute \(Pinocchio reads a zero axis\); give xyz, or leave <axis> out for the URDF default 1 0 0",
    ),
    case(
        "urdf-nan-axis",
        _bad_urdf('<axis xyz="0 1 0"/>', '<axis xyz="0 nan 0"/>'),
        2,
        U + r"joint 'limb1_r1' <axis>: xyz='0 nan 0' is not finite \(NaN or inf\)",
    ),
    case(
        "urdf-inf-origin",
        _bad_urdf('xyz="0.12500000000000003 0 0.21650635094610965"', 'xyz="inf 0 0"'),
        2,
        U + r"joint 'limb1_r2' <origin>: xyz='inf 0 0' is not finite \(NaN or inf\)",
    ),
    case(
        "urdf-closure-to-itself",
        _bad_urdf('frame_b="platform_anchor2"', 'frame_b="limb2_end"'),
        2,
        U
        + r"loop_closure 'limb2_closure': frame_a and frame_b are both 'limb2_end'; a frame closed to itself is no closure",
    ),
    case(
        "urdf-closure-on-one-body",
        _bad_urdf('frame_a="limb3_end"', 'frame_a="platform"', "ik", "0.4", "0", "0"),
        2,
        U
        + r"loop_closure 'limb3_closure': frame_a 'platform' and frame_b 'platform_anchor3' are on the same rigid body \(both move with Pinocchio joint 'limb1_r4'\); the closure can never be violated, so it is no closure",
    ),
    case(
        "urdf-limits-inverted",
        _bad_urdf('lower="-0.1" upper="0.1"', 'lower="0.1" upper="-0.1"'),
        2,
        U + r"actuated joint 'limb1_p' <limit>: lower='0\.1' is above upper='-0\.1'",
    ),
    case(
        "urdf-measured-frame-without-link",
        _bad_urdf("</robot>", "<measured_frame/></robot>"),
        2,
        U
        + r"<measured_frame> has no link attribute \(attributes: \{\}\); write <measured_frame link=\"LINK\"/>",
    ),
    case(
        "urdf-empty",
        lambda e: ["info", "--urdf", e.file("robot.urdf", "")],
        2,
        U + r"malformed XML: no element found: line 1, column 0",
    ),
    case(
        "urdf-binary",
        lambda e: ["info", "--urdf", e.file("robot.urdf", bytes(range(256)))],
        2,
        U + r"not UTF-8 text \(byte 128: invalid start byte\)",
    ),
    case(
        "urdf-fifo",
        lambda e: ["info", "--urdf", e.fifo()],
        2,
        E
        + r"--urdf = '.*pipe' is invalid; expected a regular file to read \(it is a FIFO \(named pipe\)\)",
    ),
    case(
        "urdf-dev-null",
        lambda e: ["info", "--urdf", "/dev/null"],
        2,
        E
        + r"--urdf = '/dev/null' is invalid; expected a regular file to read \(it is a character device\)",
    ),
    case(
        "urdf-folder",
        lambda e: ["info", "--urdf", e.tmp],
        2,
        E + r"--urdf = '.*' is invalid; expected a regular file to read \(it is a folder\)",
    ),
    case(
        "params-fifo",
        lambda e: ["info", "--params", e.fifo()],
        2,
        E
        + r"--params = '.*pipe' is invalid; expected a regular file to read \(it is a FIFO \(named pipe\)\)",
    ),
]


def _unchanged_bom(env: Env) -> None:
    assert (env.tmp / "m.csv").read_bytes().startswith(b"\xef\xbb\xbf")


C = E + r".*m\.csv: "
ROW1 = r"data row 1 \(1-based, header not counted; file line 2\)"
CSVS = [
    case(
        "csv-x-1e308-validate",
        lambda e: ["validate", e.edited_csv(1, "x", "1e308")],
        2,
        C
        + ROW1
        + r", column 'x': 1e\+308 m is not a plausible measured length \(more than 100\.0 m from the device\); check the file's units",
    ),
    case(
        "csv-z-minus-1e308-calibrate",
        lambda e: ["calibrate", e.edited_csv(1, "z", "-1e308"), "--out", e.tmp / "c.urdf"],
        2,
        C
        + ROW1
        + r", column 'z': -1e\+308 m is not a plausible measured length \(more than 100\.0 m from the device\); check the file's units",
    ),
    case(
        "csv-quaternion-1e308",
        lambda e: ["validate", e.edited_csv(1, "qw", "1e308")],
        2,
        C + ROW1 + r": .*quaternion.*",
    ),
    case(
        "csv-actuator-1e308",
        lambda e: ["validate", e.edited_csv(1, "q1", "1e308")],
        2,
        C
        + ROW1
        + r", column 'q1' \(actuator limb1_p\): 1e\+308 is outside its limits \[-0\.1, 0\.1\]",
    ),
    case(
        "csv-nan",
        lambda e: ["validate", e.edited_csv(1, "y", "nan")],
        2,
        C + ROW1 + r", column 'y': 'nan' is not finite \(NaN or inf\)",
    ),
    case(
        "csv-empty",
        lambda e: ["validate", e.csv("")],
        2,
        C + r"the file is empty \(no header row\)",
    ),
    case(
        "csv-header-only",
        lambda e: ["calibrate", e.csv("q1,q2,q3,x,y,z\n"), "--out", e.tmp / "c.urdf"],
        2,
        C + r"no data rows after the header \['q1', 'q2', 'q3', 'x', 'y', 'z'\]",
    ),
    case(
        "csv-binary-garbage",
        lambda e: ["validate", e.csv(bytes(range(128, 256)) * 4)],
        2,
        C + r"cannot read the file as UTF-8 CSV: .*",
    ),
    case(
        "csv-nul-byte",
        lambda e: ["validate", e.edited_csv(1, "q2", "0.0\x002")],
        2,
        C + ROW1 + r", column 'q2': '0\.0\\x002' is not a number",
    ),
    case(
        "csv-utf16-bom",
        lambda e: ["validate", e.csv(e.good_csv.encode("utf-16"))],
        2,
        C + r"cannot read the file as UTF-8 CSV: .*",
    ),
    case(
        "csv-utf8-bom-is-read",
        lambda e: ["validate", e.csv(b"\xef\xbb\xbf" + e.good_csv.encode()), "--json"],
        0,
        None,
        _unchanged_bom,
    ),
    case(
        "csv-semicolons",
        lambda e: ["validate", e.csv(e.good_csv.replace(",", ";"))],
        2,
        C
        + r"missing column\(s\) .*; the header is a single column: the file must be comma-separated",
    ),
    case(
        "csv-tabs",
        lambda e: ["validate", e.csv(e.good_csv.replace(",", "\t"))],
        2,
        C
        + r"missing column\(s\) .*; the header is a single column: the file must be comma-separated",
    ),
    case(
        "csv-fifo",
        lambda e: ["validate", e.fifo("m.csv")],
        2,
        E
        + r"measurement file = '.*m\.csv' is invalid; expected a regular file to read \(it is a FIFO \(named pipe\)\)",
    ),
    case(
        "csv-dev-null",
        lambda e: ["calibrate", "/dev/null", "--out", e.tmp / "c.urdf"],
        2,
        E
        + r"measurement file = '/dev/null' is invalid; expected a regular file to read \(it is a character device\)",
    ),
    case(
        "csv-folder",
        lambda e: ["validate", e.tmp],
        2,
        E
        + r"measurement file = '.*' is invalid; expected a regular file to read \(it is a folder\)",
    ),
    case(
        "device-json-1e308",
        lambda e: [
            "validate",
            e.csv(),
            "--device",
            e.file(
                "d.json",
                '{"device_frame": {"base_in_device": {"position": [1e308, 0, 0], "quaternion_xyzw": [0, 0, 0, 1]}}}',
            ),
        ],
        2,
        E
        + r"--device = '.*d\.json' is invalid; expected .*: finite values, a position within 100 m, a unit quaternion",
    ),
    case(
        "device-json-reflector-garbage",
        lambda e: [
            "validate",
            e.csv(),
            "--device",
            e.file(
                "d.json",
                '{"device_frame": {"base_in_device": {"position": [0, 0, 0], "quaternion_xyzw": [0, 0, 0, 1]}}, "reflector": ["a", 1]}',
            ),
        ],
        2,
        E
        + r"--device = '.*d\.json' is invalid; expected a reflector of 3 finite numbers within 100 m \(or null\); got \['a', 1\]",
    ),
    case(
        "device-json-binary",
        lambda e: ["validate", e.csv(), "--device", e.file("d.json", b"\xff\xfe\x00garbage")],
        2,
        E
        + r"--device = '.*d\.json' is invalid; expected a calibration report or truth JSON .*\(UnicodeDecodeError: .*\)",
    ),
    case(
        "device-fifo",
        lambda e: ["validate", e.csv(), "--device", e.fifo()],
        2,
        E
        + r"--device = '.*pipe' is invalid; expected a regular file to read \(it is a FIFO \(named pipe\)\)",
    ),
]


def _ctrl_c_writing(env: Env) -> list:
    """Ctrl-C while write_outputs writes its second temporary file (the first one is written)."""
    real = outputs._write_temp
    calls: list[object] = []

    def second_interrupted(*args):
        calls.append(args)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args)

    env.monkeypatch.setattr(outputs, "_write_temp", second_interrupted)
    env.notes["expected"] = []  # no output, no temporary file
    return _simulate(env, "--truth", env.tmp / "t.json")


def _ctrl_c_in_command(env: Env) -> list:
    env.interrupt(cli, "cmd_info")
    return ["info"]


def _ctrl_c_while_parsing(env: Env) -> list:
    env.interrupt(cli, "_parser")
    return ["fk", "0", "0", "0"]


def _ctrl_c_calibrating(env: Env) -> list:
    argv = _calibrate(env, "--report", env.tmp / "r.json")
    env.interrupt(cal, "calibrate")
    env.notes["expected"] = ["m.csv"]
    return argv


INTERRUPTED = r"prru-pin: interrupted"
SIGNALS = [
    case("ctrl-c-in-a-command", _ctrl_c_in_command, 130, INTERRUPTED),
    case("ctrl-c-while-parsing", _ctrl_c_while_parsing, 130, INTERRUPTED),
    case("ctrl-c-while-calibrating", _ctrl_c_calibrating, 130, INTERRUPTED, _nothing_written),
    case("ctrl-c-while-writing-outputs", _ctrl_c_writing, 130, INTERRUPTED, _nothing_written),
]

HAZARDS = NUMERIC + OUTPUT_PATHS + URDFS + CSVS + SIGNALS


@pytest.fixture(scope="module")
def good_csv(clm, tmp_path_factory) -> str:
    """A valid 12-pose measurement file (pose kind), as text."""
    path = tmp_path_factory.mktemp("hazards") / "good.csv"
    write_measurements(path, cal.simulate(clm, 12, seed=5).measurements)
    return path.read_text()


@pytest.fixture()
def env(tmp_path, monkeypatch, good_csv) -> Env:
    monkeypatch.chdir(tmp_path)  # relative outputs ("o.urdf") land in the row's folder
    return Env(tmp_path, monkeypatch, good_csv)


def test_the_table_is_large_and_its_ids_are_unique():
    ids = [p.id for p in HAZARDS]
    assert len(ids) >= 60 and len(set(ids)) == len(ids)


@pytest.mark.parametrize(("setup", "rc", "line", "check"), HAZARDS)
def test_hazard(capsys, env, setup, rc, line, check):
    argv = [str(a) for a in setup(env)]
    code = cli.main(argv)
    captured = capsys.readouterr()
    err = captured.err
    if os.environ.get("HAZARD_DUMP"):
        with open(os.environ["HAZARD_DUMP"], "a") as fh:
            fh.write(f"{code} {err.strip()}\n")
    assert "Traceback" not in err
    assert code == rc, err
    if line is None:
        assert err == ""
    else:
        lines = err.splitlines()
        assert len(lines) == 1, err
        assert captured.out == "", captured.out
        assert re.fullmatch(line, lines[0]), f"\n{lines[0]}\ndoes not match\n{line}"
    if check is not None:
        check(env)
