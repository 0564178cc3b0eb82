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

import http.server
import os
import re
import socket
import stat
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import prru_pin as pp
import prru_pin.cli as cli
import prru_pin.outputs as outputs
from prru_pin import calibration as cal
from prru_pin import loading
from prru_pin.formats.measurements import write_measurements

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


def err(template: str) -> str:
    """The regex of one error line: the template literally, ``<>`` standing for any path."""
    return re.escape(E + template).replace("<>", ".*")


def arg(ident: str, command: Setup, option: str, value: str, valid: str, *rest: str):
    """A row: ``COMMAND OPTION VALUE [REST]`` refused by the type check of OPTION (argparse)."""
    how = "is invalid"
    if valid.startswith("an integer"):
        try:
            int(value)
        except ValueError:
            how = "is not an integer"
    line = err(f"argument {option}: {value!r} {how}; expected {valid}")
    return case(ident, lambda e: [*command(e), option, value, *rest], 2, line)


def positional(ident: str, argv: list[str], name: str, value: str):
    """A row: fk / ik with a positional number that is not finite."""
    line = err(f"argument {name}: {value!r} is invalid; expected a finite number")
    return case(ident, lambda e: argv, 2, line)


def ik_far(ident: str, target: tuple[str, str, str], message: str):
    """A row: ik refused before iterating (the continuation would never end)."""
    return case(ident, lambda e: ["ik", *target], 2, err(IK + message))


NOISE_P = "a finite number > 0 and <= 1 [m]"
NOISE_O = "a finite number > 0 and <= 3.14159 [rad]"
ERROR_P = "a finite number >= 0 and <= 1 [m]"
ERROR_O = "a finite number >= 0 and <= 3.14159 [rad]"
COORD = "a finite number >= -100 and <= 100 [m]"
POSES = "an integer >= 1 and <= 100000"
SEED = "an integer >= 0"
TRIALS = "an integer >= 0 and <= 10000"
IK = "inverse kinematics did not converge: residual "
REACH = "more than the 50 m (10000 continuation steps) that a solve may travel"
NEVER = "which is never replaced, even with force (only a file is)"
INPUT = "an input is never replaced, even with force"


def _sim(e: Env) -> list:
    return _simulate(e)


def _cal(e: Env) -> list:
    return _calibrate(e)


def _ident(e: Env) -> list:
    return ["identifiability"]


def _demo(e: Env) -> list:
    return ["demo", "--out", e.tmp / "d"]


def _sim_position(e: Env) -> list:
    return _simulate(e, "--position-only")


def _validate(e: Env) -> list:
    return ["validate", e.csv()]


NUMERIC = [
    arg("noise-position-0", _sim, "--noise-position", "0", NOISE_P),
    arg("noise-position-nan", _sim, "--noise-position", "nan", NOISE_P),
    arg("noise-position-inf", _sim, "--noise-position", "inf", NOISE_P),
    arg("noise-position-minus-inf", _sim, "--noise-position", "-inf", NOISE_P),
    arg("noise-position-negative-exponent", _sim, "--noise-position", "-1e-5", NOISE_P),
    arg("noise-position-1e308", _sim, "--noise-position", "1e308", NOISE_P),
    case(
        "noise-position-with-unit",
        lambda e: _simulate(e, "--noise-position", "1mm"),
        2,
        err("argument --noise-position: invalid float value: '1mm'"),
    ),
    arg("noise-orientation-0", _sim, "--noise-orientation", "0", NOISE_O),
    arg("noise-orientation-negative", _sim, "--noise-orientation", "-2e-5", NOISE_O),
    arg("noise-orientation-above-pi", _sim, "--noise-orientation", "4", NOISE_O),
    arg("noise-orientation-nan", _sim, "--noise-orientation", "NaN", NOISE_O),
    arg("error-position-negative", _sim, "--error-position", "-1", ERROR_P),
    arg("error-position-nan", _sim, "--error-position", "nan", ERROR_P),
    arg("error-position-1e308", _sim, "--error-position", "1e308", ERROR_P),
    arg("error-orientation-inf", _sim, "--error-orientation", "inf", ERROR_O),
    arg("error-orientation-negative", _sim, "--error-orientation", "-0.001", ERROR_O),
    arg("calibrate-noise-position-0", _cal, "--noise-position", "0", NOISE_P),
    arg("calibrate-noise-orientation-inf", _cal, "--noise-orientation", "inf", NOISE_O),
    arg("poses-0", _sim, "--poses", "0", POSES),
    arg("poses-negative", _sim, "--poses", "-3", POSES),
    arg("poses-fraction", _sim, "--poses", "2.5", POSES),
    arg("poses-1e308", _sim, "--poses", "1e308", POSES),
    arg("poses-nan", _sim, "--poses", "nan", POSES),
    arg("poses-huge", _sim, "--poses", "100000000000", POSES),
    arg("identifiability-poses-0", _ident, "--poses", "0", POSES),
    arg("seed-negative", _sim, "--seed", "-1", SEED),
    arg("seed-nan", _sim, "--seed", "nan", SEED),
    arg("seed-1e308", _sim, "--seed", "1e308", SEED),
    arg("identifiability-seed-negative", _ident, "--seed", "-5", SEED),
    arg("demo-seed-negative", _demo, "--seed", "-1", SEED),
    arg("demo-trials-negative", _demo, "--trials", "-1", TRIALS),
    arg("demo-trials-inf", _demo, "--trials", "inf", TRIALS),
    arg("demo-trials-huge", _demo, "--trials", "10001", TRIALS),
    arg("reflector-nan", _sim_position, "--reflector", "nan", COORD, "0", "0"),
    arg("reflector-1e308", _ident, "--reflector", "1e308", COORD, "0", "0"),
    arg("reflector-minus-inf", _validate, "--reflector", "-inf", COORD, "0", "0"),
    arg("reflector-overflowing-literal", _cal, "--reflector", "1e999", COORD, "0", "0"),
    arg("reflector-beyond-100-m", _sim_position, "--reflector", "-150", COORD, "0", "0"),
    positional("fk-nan", ["fk", "nan", "0", "0"], "Q", "nan"),
    positional("fk-inf", ["fk", "0", "inf", "0"], "Q", "inf"),
    positional("fk-minus-inf", ["fk", "0", "0", "-inf"], "Q", "-inf"),
    positional("ik-nan", ["ik", "nan", "0", "0"], "VALUE", "nan"),
    positional("ik-inf-tilt", ["ik", "0.4", "0", "inf"], "VALUE", "inf"),
    case(
        "fk-1e308",
        lambda e: ["fk", "1e308", "0", "0"],
        2,
        err(
            "actuator limb1_p = 1e+308 is outside its limits [-0.1, 0.1] by 1e+308 (compared "
            "exactly: tolerance 0)"
        ),
    ),
    case(
        "fk-just-beyond-a-limit",  # the digits that put it outside are printed
        lambda e: ["fk", "0.1000000001", "0", "0"],
        2,
        err(
            "actuator limb1_p = 0.1000000001 is outside its limits [-0.1, 0.1] by 1e-10 "
            "(compared exactly: tolerance 0)"
        ),
    ),
    case(
        "fk-text", lambda e: ["fk", "0", "0", "x"], 2, err("argument Q: invalid float value: 'x'")
    ),
    ik_far(
        "ik-1e308",
        ("1e308", "0", "0"),
        "1.000e+308 > tolerance 1.0e-12 after 0 iterations; target {'z': 1e+308, 'rx': 0.0, "
        f"'ry': 0.0}} is out of reach: z is 1e+308 m from the start pose, {REACH}",
    ),
    ik_far(
        "ik-minus-1e308",
        ("-1e308", "0", "0"),
        "1.000e+308 > tolerance 1.0e-12 after 0 iterations; target {'z': -1e+308, 'rx': 0.0, "
        f"'ry': 0.0}} is out of reach: z is 1e+308 m from the start pose, {REACH}",
    ),
    ik_far(
        "ik-1e10-returns-at-once",
        ("1e10", "0", "0"),
        "1.000e+10 > tolerance 1.0e-12 after 0 iterations; target {'z': 10000000000.0, "
        f"'rx': 0.0, 'ry': 0.0}} is out of reach: z is 1e+10 m from the start pose, {REACH}",
    ),
    ik_far(
        "ik-tilt-1e308",
        ("0.4", "1e308", "0"),
        "1.000e+308 > tolerance 1.0e-12 after 0 iterations; target {'z': 0.4, 'rx': 1e+308, "
        "'ry': 0.0} is out of reach: the rotation-vector components (rx, ry) have norm 1e+308 "
        "rad > pi",
    ),
    ik_far(
        "ik-tilt-above-pi",
        ("0.4", "-4", "0"),
        "4.000e+00 > tolerance 1.0e-12 after 0 iterations; target {'z': 0.4, 'rx': -4.0, "
        "'ry': 0.0} is out of reach: the rotation-vector components (rx, ry) have norm 4 rad > pi",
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
    assert not (env.tmp / "o.urdf").exists()


def _robot(env: Env) -> Path:
    return env.urdf("<robot", "<robot")  # a copy of the shipped URDF, an input of the run


IS_INPUT = f"cannot write <>/m.csv: it is the input <>/m.csv; {INPUT}"
IS_ROBOT = f"cannot write <>/robot.urdf: it is the input <>/robot.urdf; {INPUT}"
TWICE = "; every output of a run needs its own path"
OUTPUT_PATHS = [
    case(
        "out-is-the-input-csv",
        lambda e: _calibrate_into(e, e.tmp / "m.csv", e.tmp / "r.json"),
        2,
        err(IS_INPUT),
        _unchanged_csv,
    ),
    case(
        "report-is-the-input-csv",
        lambda e: _calibrate_into(e, e.tmp / "c.urdf", "m.csv"),
        2,
        err(f"cannot write m.csv: it is the input <>/m.csv; {INPUT}"),
        _unchanged_csv,
    ),
    case(
        "out-is-a-hard-link-to-the-input",
        lambda e: ["calibrate", e.csv(), "--out", _linked(e, "hard"), "--force"],
        2,
        err(
            "cannot write <>/hard.csv: it is the same file as the input <>/m.csv (a hard link); "
            + INPUT
        ),
        _unchanged_csv,
    ),
    case(
        "report-is-a-symlink-to-the-input",
        lambda e: _calibrate_into(e, e.tmp / "c.urdf", _linked(e, "soft")),
        2,
        err(f"cannot write <>/soft.csv: it is the input <>/m.csv; {INPUT}"),
        _unchanged_csv,
    ),
    case(
        "out-is-the-urdf-input",
        lambda e: ["simulate", "--urdf", _robot(e), "--out", e.tmp / "robot.urdf", "--force"],
        2,
        err(IS_ROBOT),
    ),
    case(
        "truth-is-the-urdf-input",
        lambda e: _simulate(e, "--urdf", _robot(e), "--truth", e.tmp / "robot.urdf", "--force"),
        2,
        err(IS_ROBOT),
    ),
    case(
        "out-equals-report",
        lambda e: ["calibrate", e.csv(), "--out", e.tmp / "o", "--report", e.tmp / "o"],
        2,
        err("cannot write <>/o: it is also the output <>/o" + TWICE),
    ),
    case(
        "out-equals-truth-spelled-differently",
        lambda e: _simulate(e, "--truth", f"{e.tmp}/./s.csv"),
        2,
        err("cannot write <>/./s.csv: it is also the output <>/s.csv" + TWICE),
    ),
    case(
        "out-dev-null-force",
        lambda e: _dev_null(e, "simulate"),
        2,
        err(f"cannot write /dev/null: it is a character device, {NEVER}"),
        _dev_null_kept,
    ),
    case(
        "report-dev-null-force",
        lambda e: _dev_null(e, "calibrate"),
        2,
        err(f"cannot write /dev/null: it is a character device, {NEVER}"),
        _dev_null_kept,
    ),
    case(
        "out-fifo-force",
        lambda e: ["simulate", "--out", e.fifo(), "--force"],
        2,
        err(f"cannot write <>/pipe: it is a FIFO (named pipe), {NEVER}"),
    ),
    case(
        "out-folder-force",
        lambda e: ["simulate", "--out", e.tmp, "--force"],
        2,
        err(f"cannot write <>: it is a folder, {NEVER}"),
    ),
    case(
        "out-missing-folder",
        lambda e: ["simulate", "--out", e.tmp / "no" / "s.csv"],
        2,
        err(
            "cannot write <>/no/s.csv: the folder <>/no does not exist (outputs go into an "
            "existing folder)"
        ),
    ),
    case(
        "out-below-a-file",
        lambda e: ["simulate", "--out", e.csv() / "s.csv"],
        2,
        err("cannot write <>/m.csv/s.csv: <>/m.csv is not a folder"),
    ),
    case(
        "out-exists-without-force",
        lambda e: ["simulate", "--out", e.csv()],
        2,
        err("<>/m.csv exists; pass --force to overwrite it"),
        _unchanged_csv,
    ),
    case(
        "stale-temp-of-a-killed-run-does-not-block", _stale_then_simulate, 0, None, _nothing_written
    ),
    case(
        "demo-out-is-a-file",
        lambda e: ["demo", "--out", e.csv()],
        2,
        err("cannot write <>/m.csv: it is a file, and the files go into a folder"),
    ),
    case(
        "demo-out-dev-null",
        lambda e: ["demo", "--out", "/dev/null"],
        2,
        err("cannot write /dev/null: it is a character device, and the files go into a folder"),
    ),
    case(
        "demo-out-fifo",
        lambda e: ["demo", "--out", e.fifo()],
        2,
        err("cannot write <>/pipe: it is a FIFO (named pipe), and the files go into a folder"),
    ),
]


def _bad_urdf(old: str, new: str, *command: str) -> Setup:
    return lambda e: [*(command or ["info"]), "--urdf", e.urdf(old, new)]


def urdf_row(ident: str, setup: Setup, message: str):
    """A row: a URDF refused at load, the message after the file's path."""
    return case(ident, setup, 2, err("<>/robot.urdf: " + message))


def regular(option: str, kind: str) -> str:
    return err(f"{option} = '<>' is invalid; expected a regular file to read (it is {kind})")


FIFO = "a FIFO (named pipe)"
URDFS = [
    urdf_row(
        "urdf-zero-length-axis",
        _bad_urdf('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'),
        "joint 'limb1_r1' <axis> xyz='0 0 0' has zero length (norm 0 < 1e-12); a movable joint "
        "needs a direction",
    ),
    urdf_row(
        "urdf-axis-without-xyz",
        _bad_urdf('<axis xyz="0 1 0"/>', "<axis/>", "fk", "0", "0", "0"),
        "joint 'limb1_r1' <axis> has no xyz attribute (Pinocchio reads a zero axis); give xyz, "
        "or leave <axis> out for the URDF default 1 0 0",
    ),
    urdf_row(
        "urdf-nan-axis",
        _bad_urdf('<axis xyz="0 1 0"/>', '<axis xyz="0 nan 0"/>'),
        "joint 'limb1_r1' <axis>: xyz='0 nan 0' is not finite (NaN or inf)",
    ),
    urdf_row(
        "urdf-inf-origin",
        _bad_urdf('xyz="0.12500000000000003 0 0.21650635094610965"', 'xyz="inf 0 0"'),
        "joint 'limb1_r2' <origin>: xyz='inf 0 0' is not finite (NaN or inf)",
    ),
    urdf_row(
        "urdf-closure-to-itself",
        _bad_urdf('frame_b="platform_anchor2"', 'frame_b="limb2_end"'),
        "loop_closure 'limb2_closure': frame_a and frame_b are both 'limb2_end'; a frame closed "
        "to itself is no closure",
    ),
    urdf_row(
        "urdf-closure-on-one-body",
        _bad_urdf('frame_a="limb3_end"', 'frame_a="platform"', "ik", "0.4", "0", "0"),
        "loop_closure 'limb3_closure': frame_a 'platform' and frame_b 'platform_anchor3' are on "
        "the same rigid body (both move with Pinocchio joint 'limb1_r4'); the closure can never "
        "be violated, so it is no closure",
    ),
    urdf_row(
        "urdf-limits-inverted",
        _bad_urdf('lower="-0.1" upper="0.1"', 'lower="0.1" upper="-0.1"'),
        "actuated joint 'limb1_p' <limit>: lower='0.1' is above upper='-0.1'",
    ),
    urdf_row(
        "urdf-measured-frame-without-link",
        _bad_urdf("</robot>", "<measured_frame/></robot>"),
        "<measured_frame> has no link attribute (attributes: {}); write "
        '<measured_frame link="LINK"/>',
    ),
    urdf_row(
        "urdf-empty",
        lambda e: ["info", "--urdf", e.file("robot.urdf", "")],
        "malformed XML: no element found: line 1, column 0",
    ),
    urdf_row(
        "urdf-binary",
        lambda e: ["info", "--urdf", e.file("robot.urdf", bytes(range(256)))],
        "not UTF-8 text (byte 128: invalid start byte)",
    ),
    case("urdf-fifo", lambda e: ["info", "--urdf", e.fifo()], 2, regular("--urdf", FIFO)),
    case(
        "urdf-dev-null",
        lambda e: ["info", "--urdf", "/dev/null"],
        2,
        regular("--urdf", "a character device"),
    ),
    case("urdf-folder", lambda e: ["info", "--urdf", e.tmp], 2, regular("--urdf", "a folder")),
    case("params-fifo", lambda e: ["info", "--params", e.fifo()], 2, regular("--params", FIFO)),
]


def _unchanged_bom(env: Env) -> None:
    assert (env.tmp / "m.csv").read_bytes().startswith(b"\xef\xbb\xbf")


def csv_row(ident: str, setup: Setup, message: str, check: Check | None = None):
    """A row: a measurement file refused by read_measurements, the message after its path."""
    return case(ident, setup, 2, err("<>/m.csv: " + message), check)


def device_row(ident: str, json_text: str | bytes, message: str):
    """A row: ``validate --device`` with a device-frame JSON that is refused."""

    def setup(e: Env) -> list:
        return ["validate", e.csv(), "--device", e.file("d.json", json_text)]

    return case(ident, setup, 2, err("--device = '<>/d.json' is invalid; expected " + message))


ROW1 = "data row 1 (1-based, header not counted; file line 2)"
FAR = (
    "m is not a plausible measured length (more than 100.0 m from the device); check the file's "
    "units"
)
NOT_UTF8 = "cannot read the file as UTF-8 CSV: 'utf-8' codec can't decode byte "
MISSING = (
    "missing column(s) q1, q2, q3, z; the header has [<>]; required: q1, q2, q3 <>; the header "
    "is a single column: the file must be comma-separated"
)
DEVICE = (
    "a calibration report or truth JSON (calibrate --report, simulate --truth) with "
    "device_frame.base_in_device.position and .quaternion_xyzw"
)
FRAME = (
    '"device_frame": {"base_in_device": {"position": [%s, 0, 0], "quaternion_xyzw": [0, 0, 0, 1]}}'
)
CSVS = [
    csv_row(
        "csv-x-1e308-validate",
        lambda e: ["validate", e.edited_csv(1, "x", "1e308")],
        f"{ROW1}, column 'x': 1e+308 {FAR}",
    ),
    csv_row(
        "csv-z-minus-1e308-calibrate",
        lambda e: ["calibrate", e.edited_csv(1, "z", "-1e308"), "--out", e.tmp / "c.urdf"],
        f"{ROW1}, column 'z': -1e+308 {FAR}",
        lambda e: None if not (e.tmp / "c.urdf").exists() else pytest.fail("c.urdf written"),
    ),
    csv_row(
        "csv-quaternion-1e308",
        lambda e: ["validate", e.edited_csv(1, "qw", "1e308")],
        f"{ROW1}: quaternion (qx, qy, qz, qw) = (<>, 1e+308) has norm 1e+308; expected a unit "
        "quaternion (| norm - 1 | <= 1e-06)",
    ),
    csv_row(
        "csv-actuator-1e308",
        lambda e: ["validate", e.edited_csv(1, "q1", "1e308")],
        f"{ROW1}, column 'q1' (actuator limb1_p): 1e+308 is outside its limits [-0.1, 0.1]",
    ),
    csv_row(
        "csv-nan",
        lambda e: ["validate", e.edited_csv(1, "y", "nan")],
        f"{ROW1}, column 'y': 'nan' is not finite (NaN or inf)",
    ),
    csv_row("csv-empty", lambda e: ["validate", e.csv("")], "the file is empty (no header row)"),
    csv_row(
        "csv-rx-ry-rz-without-orientation",
        lambda e: ["validate", e.csv("q1,q2,q3,x,y,z,rx,ry,rz\n0,0,0,0.1,0.2,0.3,0,0,0\n")],
        "columns rx, ry, rz may hold roll-pitch-yaw angles or a rotation vector (a UR "
        "controller's pose); say which: orientation='rpy' or 'rotvec' (--orientation rpy, "
        "--orientation rotvec)",
    ),
    csv_row(
        "csv-some-roll-pitch-yaw-columns",
        lambda e: ["validate", e.csv("q1,q2,q3,x1,y1,z1,phix1,phiy1\n0,0,0,0.1,0.2,0.3,0,0\n")],
        "only some orientation columns: has phix1, phiy1, missing phiz1; give all of phix1, "
        "phiy1, phiz1 or none",
    ),
    csv_row(
        "csv-actuator-just-beyond-the-end-stop-slack",
        lambda e: ["validate", e.edited_csv(1, "q1", "0.1011")],
        f"{ROW1}, column 'q1' (actuator limb1_p): 0.1011 is outside its limits [-0.1, 0.1]",
    ),
    csv_row(
        "csv-header-only",
        lambda e: ["calibrate", e.csv("q1,q2,q3,x,y,z\n"), "--out", e.tmp / "c.urdf"],
        "no data rows after the header ['q1', 'q2', 'q3', 'x', 'y', 'z']",
    ),
    csv_row(
        "csv-binary-garbage",
        lambda e: ["validate", e.csv(bytes(range(128, 256)) * 4)],
        NOT_UTF8 + "0x80 in position 0: invalid start byte",
    ),
    csv_row(
        "csv-nul-byte",
        lambda e: ["validate", e.edited_csv(1, "q2", "0.0\x002")],
        f"{ROW1}, column 'q2': '0.0\\x002' is not a number",
    ),
    csv_row(
        "csv-utf16-bom",
        lambda e: ["validate", e.csv(e.good_csv.encode("utf-16"))],
        NOT_UTF8 + "0xff in position 0: invalid start byte",
    ),
    case(
        "csv-utf8-bom-is-read",
        lambda e: ["validate", e.csv(b"\xef\xbb\xbf" + e.good_csv.encode()), "--json"],
        0,
        None,
        _unchanged_bom,
    ),
    csv_row("csv-semicolons", lambda e: ["validate", e.csv(e.good_csv.replace(",", ";"))], MISSING),
    csv_row("csv-tabs", lambda e: ["validate", e.csv(e.good_csv.replace(",", "\t"))], MISSING),
    case("csv-fifo", lambda e: ["validate", e.fifo("m.csv")], 2, regular("measurement file", FIFO)),
    case(
        "csv-dev-null",
        lambda e: ["calibrate", "/dev/null", "--out", e.tmp / "c.urdf"],
        2,
        regular("measurement file", "a character device"),
    ),
    case("csv-folder", lambda e: ["validate", e.tmp], 2, regular("measurement file", "a folder")),
    device_row(
        "device-json-position-1e308",
        "{" + FRAME % "1e308" + "}",
        DEVICE + ": finite values, a position within 100 m, a unit quaternion",
    ),
    device_row(
        "device-json-position-overflowing-literal",
        "{" + FRAME % "1e999" + "}",
        DEVICE + ": finite values, a position within 100 m, a unit quaternion",
    ),
    device_row(
        "device-json-reflector-garbage",
        "{" + FRAME % "0" + ', "reflector": ["a", 1]}',
        "a reflector of 3 finite numbers within 100 m, or a list of such points (or null); "
        "got ['a', 1]",
    ),
    device_row(
        "device-json-binary",
        b"\xff\xfe\x00garbage",
        DEVICE + " (UnicodeDecodeError: 'utf-8' codec can't decode byte 0xff in position 0: "
        "invalid start byte)",
    ),
    device_row("device-json-empty", "", DEVICE + " (JSONDecodeError: Expecting value: <>)"),
    case(
        "device-fifo",
        lambda e: ["validate", e.csv(), "--device", e.fifo()],
        2,
        regular("--device", FIFO),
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
    env.interrupt(cal, "select_model")  # the default calibrate chooses the model size
    env.notes["expected"] = ["m.csv"]
    return argv


INTERRUPTED = re.escape("prru-pin: interrupted")
SIGNALS = [
    case("ctrl-c-in-a-command", _ctrl_c_in_command, 130, INTERRUPTED),
    case("ctrl-c-while-parsing", _ctrl_c_while_parsing, 130, INTERRUPTED),
    case("ctrl-c-while-calibrating", _ctrl_c_calibrating, 130, INTERRUPTED, _nothing_written),
    case("ctrl-c-while-writing-outputs", _ctrl_c_writing, 130, INTERRUPTED, _nothing_written),
]

PRRU_LINKS = (
    "base, limb1_carriage, limb1_cross, limb1_end, limb1_link1, limb1_link2, limb1_link4, "
    "limb2_carriage, limb2_cross, limb2_end, limb2_link1, limb2_link2, limb2_link4, "
    "limb3_carriage, limb3_cross, limb3_end, limb3_link1, limb3_link2, limb3_link4"
)
#: Options naming what is not there, or what does not fit the file or the robot: one line that
#: names the bad value and the valid ones (the likely meaning of a typo first).
OPTIONS = [
    case(
        "hold-typo",
        lambda e: _calibrate(e, "--hold", "limb9_p=0"),
        2,
        err("unknown joint (--hold) 'limb9_p'; valid: limb1_p, limb2_p, limb3_p"),
    ),
    case(
        "hold-of-a-numbered-file",
        lambda e: _calibrate(e, "--hold", "limb1_p=0"),
        2,
        err(
            "<>/m.csv: --hold gives limb1_p, but the file numbers its actuators q1..q3, which "
            "must all be present; hold applies to files that name the actuated joints by their "
            "URDF names and omit some"
        ),
    ),
    case(
        "lock-typo",
        lambda e: ["info", "--lock", "limb1_pp"],
        2,
        err(
            "unknown joint (--lock pattern) 'limb1_pp'; valid: limb1_p, limb2_p, limb3_p, "
            "limb1_r1, limb1_r2, limb1_r3, limb1_r4, limb2_r1, limb2_r2, limb2_r3, limb2_r4, "
            "limb3_r1, limb3_r2, limb3_r3, limb3_r4"
        ),
    ),
    case(
        "orientation-not-the-files",
        lambda e: ["validate", e.csv(), "--orientation", "rpy"],
        2,
        err(
            "<>/m.csv: orientation='rpy' reads roll, pitch, yaw as pinocchio.rpy: R = Rz(yaw) "
            "Ry(pitch) Rx(roll), from columns phix, phiy, phiz; roll, pitch, yaw; rx, ry, rz "
            "(with the same number suffix as x, y, z, if any); its orientation columns are qx, "
            "qy, qz, qw: pass --orientation wxyz or --orientation xyzw, or leave --orientation "
            "out; the header has ['q1', 'q2', 'q3', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw']"
        ),
    ),
    case(
        "measured-frame-typo",
        lambda e: ["info", "--measured-frame", "platfrom"],
        2,
        err(
            "<>/prru.urdf: measured frame 'platfrom' is not a link (closest: platform); links: "
            f"{PRRU_LINKS}, platform, platform_anchor1, platform_anchor2, platform_anchor3"
        ),
    ),
    case(
        "measured-frame-default-absent",
        lambda e: [
            "info",
            "--urdf",
            e.file("plate.urdf", SHIPPED.replace('"platform"', '"plate"')),
        ],
        2,
        err(
            "<>/plate.urdf: measured frame 'platform' is not a link (the default: the file "
            f"declares no <measured_frame>; pass --measured-frame); links: {PRRU_LINKS}, plate, "
            "platform_anchor1, platform_anchor2, platform_anchor3"
        ),
    ),
    case(
        "conventional-with-cmc-options",
        lambda e: _calibrate(e, "--model", "conventional", "--noise-position", "1e-5"),
        2,
        err(
            "--noise-position = 'given with --model conventional' is invalid; expected options "
            "of --model cmc only"
        ),
    ),
]


def _renamed(env: Env, old: str, new: str) -> Path:
    """The valid file with one header cell renamed."""
    header, rest = env.good_csv.split("\n", 1)
    return env.csv(",".join(new if c == old else c for c in header.split(",")) + "\n" + rest)


def _named(env: Env, misspelt: str) -> Path:
    """The valid file with its actuators named by their joints, limb3_p spelt ``misspelt``."""
    path = _renamed(env, "q1", "limb1_p")
    env.good_csv = path.read_text()
    path = _renamed(env, "q2", "limb2_p")
    env.good_csv = path.read_text()
    return _renamed(env, "q3", misspelt)


def _only_the_csv(env: Env) -> None:
    assert sorted(p.name for p in env.tmp.iterdir()) == ["m.csv"]


def _shrunk(env: Env) -> Path:
    """The valid file with its actuators 1000 times smaller (metres written as kilometres)."""
    lines = env.good_csv.splitlines()
    rows = [
        ",".join([*(repr(float(c) * 1e-3) for c in cells[:3]), *cells[3:]])
        for cells in (line.split(",") for line in lines[1:])
    ]
    return env.csv("\n".join([lines[0], *rows]) + "\n")


_STUDY = ["montecarlo", "--trials", "1", "--seed", "0", "--out"]
_LONG = "a" * 240  # a legal name whose temporary name (18 bytes more) is not
#: A fit that cannot be right is not written (exit 4), and everything is checked before the work:
#: a misspelt actuator column, the units, output folders and names, optional dependencies and
#: options that would do nothing.
FITS = [
    case(
        "csv-misspelt-actuator-column",
        lambda e: ["calibrate", _named(e, "limb3"), "--out", e.tmp / "c.urdf"],
        2,
        err(
            "<>/m.csv: column 'limb3' (column 3, 1-based) names no joint of the model, and its "
            "closest actuated joint 'limb3_p' is not in the file: a misspelt actuator column? "
            "Rename it 'limb3_p', or hold the joint deliberately (--hold limb3_p=VALUE, "
            "hold={'limb3_p': value}); actuated joints: limb3_p, limb1_p, limb2_p"
        ),
        _only_the_csv,
    ),
    case(
        "calibrate-metres-read-as-mm",
        lambda e: _calibrate(e, "--units", "mm", "--report", e.tmp / "r.json"),
        cli.EXIT_IMPLAUSIBLE_FIT,
        err(
            "the fit cannot be right: the actuators moved at most <>% of their ranges (below "
            "1%): the poses see too little of the robot, or the file is read in the wrong units "
            "(--units mm, --angles rad); nothing written (--force-write writes <>/c.urdf, "
            "<>/r.json anyway)"
        ),
        _only_the_csv,
    ),
    case(
        "calibrate-noise-far-below-the-residuals",  # chi-square about 1e6 on this file
        lambda e: _calibrate(e, "--noise-position", "1e-8", "--level", "offsets"),
        cli.EXIT_IMPLAUSIBLE_FIT,
        err(
            "the fit cannot be right: reduced chi-square <> at the given noise (0.01 um), "
            "beyond 10000 (residuals 100 times the noise): a wrong file, units or noise; nothing "
            "written (--force-write writes <>/c.urdf anyway)"
        ),
        _only_the_csv,
    ),
    case(
        "calibrate-many-actuators-that-barely-move",  # refused before the fits
        lambda e: ["calibrate-many", _shrunk(e), "--out", e.tmp / "fleet"],
        cli.EXIT_IMPLAUSIBLE_FIT,
        err(
            "the fit cannot be right: m: the actuators moved at most <>% of their ranges (below "
            "1%): the poses see too little of the robot, or the file is read in the wrong units; "
            "nothing written (--force-write writes <>/fleet anyway)"
        ),
        _only_the_csv,
    ),
    case(
        "reflector-with-pose-data",
        lambda e: _calibrate(e, "--reflector", "0", "0", "0.1"),
        2,
        err(
            "--reflector = [[0.0, 0.0, 0.1]] is invalid; expected left out with pose "
            "measurements, which measure no point (--reflector is the point of position, "
            "height, reflectors measurements)"
        ),
        _only_the_csv,
    ),
    case(
        "simulate-reflector-with-pose",
        lambda e: _simulate(e, "--reflector", "0", "0", "0.1"),
        2,
        err(
            "--reflector = [[0.0, 0.0, 0.1]] is invalid; expected left out with pose "
            "measurements, which measure no point (--reflector is the point of position, "
            "height, reflectors measurements)"
        ),
    ),
    case(
        "calibrate-name-whose-temporary-name-is-too-long",
        lambda e: ["calibrate", e.csv(), "--out", e.tmp / f"{_LONG}.urdf"],
        2,
        err(
            f"cannot write <>/{_LONG}.urdf: its name 'aaaaaaaaaaaaaaaaaaaa'... is 245 bytes "
            "long; its temporary name (.NAME.<hex>.tmp) is 263 bytes, beyond the file system's "
            "longest name, 255 bytes: use a name of at most 237 bytes"
        ),
        _only_the_csv,
    ),
    case(
        "montecarlo-out-below-a-file",
        lambda e: [*_STUDY, e.file("plain") / "mc"],
        2,
        err(
            "cannot write <>/plain/mc: the folder cannot be created: <>/plain is a file, not a "
            "folder"
        ),
    ),
    case(
        "montecarlo-out-too-long-a-name",
        lambda e: [*_STUDY, e.tmp / ("b" * 256)],
        2,
        err("cannot write <>: it cannot be examined (File name too long)"),
    ),
    case(
        "accuracy-plot-without-matplotlib",
        lambda e: (
            e.monkeypatch.setitem(sys.modules, "matplotlib", None),
            _calibrate(e, "--accuracy-plot", e.tmp / "a.png", "--accuracy-poses", "5"),
        )[1],
        2,
        err(
            "--accuracy-plot = '<>/a.png' is invalid; expected matplotlib installed: pip "
            'install "prru_pin[demo]"'
        ),
        _only_the_csv,
    ),
    case(
        "demo-without-matplotlib",
        lambda e: (
            e.monkeypatch.setitem(sys.modules, "matplotlib", None),
            ["demo", "--out", e.tmp / "demo", "--trials", "1"],
        )[1],
        2,
        err(
            "plots = 'matplotlib' is invalid; expected matplotlib installed: pip install "
            '"prru_pin[demo]"'
        ),
        _nothing_written,
    ),
    case(
        "scheduler-without-distributed",
        lambda e: (
            e.monkeypatch.setitem(sys.modules, "distributed", None),
            [*_STUDY, e.tmp / "mc", "--scheduler", "tcp://127.0.0.1:1"],
        )[1],
        2,
        err(
            "--scheduler = 'tcp://127.0.0.1:1' is invalid; expected the optional Dask scheduler "
            'client installed: pip install "prru_pin[cluster]"'
        ),
    ),
]

_NO_DASK = (
    "expected the address of a running Dask scheduler (tcp://HOST:PORT) that connects and "
    "answers within 3s"
)


def _silent_scheduler(env: Env) -> str:
    """A port the kernel accepts connections on (the listen backlog) and nothing answers."""
    listener = socket.create_server(("127.0.0.1", 0))
    env.notes["close"] = listener.close
    return f"tcp://127.0.0.1:{listener.getsockname()[1]}"


def _http_scheduler(env: Env) -> str:
    """An HTTP server on a thread (it answers the Dask handshake with 400 Bad Request)."""

    class Quiet(http.server.BaseHTTPRequestHandler):
        def log_message(self, fmt, *args):
            """Not on stderr (the row checks it)."""

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    env.notes["close"] = lambda: (server.shutdown(), server.server_close())
    return f"tcp://127.0.0.1:{server.server_address[1]}"


def _closed(env: Env) -> None:
    env.notes["close"]()
    assert not (env.tmp / "mc").exists()


_NONE_ANSWERED = "(none answered: the connection was refused, or what listens does not speak Dask)"
#: Network calls bounded end to end: connect and handshake within the stated 3 s, one line, the
#: client closed quietly (nothing printed later at exit).
NETWORK = [
    case(
        "scheduler-accepts-never-answers",
        lambda e: [*_STUDY, e.tmp / "mc", "--scheduler", _silent_scheduler(e)],
        2,
        err(f"scheduler = 'tcp://127.0.0.1:<>' is invalid; {_NO_DASK} {_NONE_ANSWERED}"),
        _closed,
    ),
    case(
        "scheduler-is-an-http-server",
        lambda e: [*_STUDY, e.tmp / "mc", "--scheduler", _http_scheduler(e)],
        2,
        err(f"scheduler = 'tcp://127.0.0.1:<>' is invalid; {_NO_DASK} {_NONE_ANSWERED}"),
        _closed,
    ),
    case(
        "scheduler-not-an-address",
        lambda e: [*_STUDY, e.tmp / "mc", "--scheduler", "nonsense"],
        2,
        err(
            f"scheduler = 'nonsense' is invalid; {_NO_DASK} (ValueError: missing port number "
            "in address 'nonsense')"
        ),
    ),
]

XACRO = (
    '<?xml version="1.0"?>\n<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="r">\n'
    "  {}\n</robot>\n"
)


def _xacro(body: str, *setattrs: tuple) -> Setup:
    """``info --urdf`` of a xacro whose <robot> holds ``body`` (after monkeypatching setattrs)."""

    def setup(e):
        for target, name, value in setattrs:
            e.monkeypatch.setattr(target, name, value)
        return ["info", "--urdf", e.file("robot.urdf.xacro", XACRO.format(body))]

    return setup


def xacro_row(ident, setup, message):
    return case(ident, setup, 2, err("<>/robot.urdf.xacro: " + message))


_MM = (
    "beyond 100 m (each of |x|, |y|, |z| at most 100 m): no robot is that large (lengths in "
    "millimetres? URDF lengths are metres)"
)
#: Bounded inputs: descriptions that cannot be a robot, refused with the element named.
BOUNDED = [
    urdf_row(
        "urdf-joint-to-itself",
        _bad_urdf('<child link="limb1_link1"/>', '<child link="limb1_carriage"/>'),
        "joint 'limb1_r1': parent and child are both link 'limb1_carriage'; a joint joins two "
        "different links",
    ),
    urdf_row(
        "urdf-duplicate-link",
        _bad_urdf('<link name="base"/>', '<link name="base"/><link name="base"/>'),
        "link name 'base' is used by 2 <link> elements; each <link> needs its own name",
    ),
    urdf_row(
        "urdf-duplicate-joint",
        _bad_urdf('<joint name="limb2_r1"', '<joint name="limb1_r1"'),
        "joint name 'limb1_r1' is used by 2 <joint> elements; each <joint> needs its own name",
    ),
    urdf_row(
        "urdf-link-with-two-parents",
        _bad_urdf('<child link="limb1_link1"/>', '<child link="limb1_link2"/>'),
        "link 'limb1_link2' is the child of joints 'limb1_r1' and 'limb1_r2'; in a URDF each "
        "link has one parent joint (declare a loop with <loop_closure>)",
    ),
    urdf_row(
        "urdf-two-roots",
        _bad_urdf('<link name="base"/>', '<link name="base"/><link name="lost"/>'),
        "the joints leave 2 root links (base, lost); a URDF is one tree: every link but its "
        "root is one joint's child",
    ),
    urdf_row(
        "urdf-origin-1e300",
        _bad_urdf('xyz="0.12500000000000003 0 0.21650635094610965"', 'xyz="1e300 0 0"'),
        f"joint 'limb1_r2' <origin>: xyz='1e300 0 0' is 1e+300 m along an axis of its parent "
        f"frame, {_MM}",
    ),
    urdf_row(
        "urdf-origin-in-millimetres",
        _bad_urdf(
            'xyz="0.12500000000000003 0 0.21650635094610965"',
            'xyz="125.00000000000003 0 216.50635094610965"',
        ),
        "joint 'limb1_r2' <origin>: xyz='125.00000000000003 0 216.50635094610965' is "
        f"125.00000000000003 m along an axis of its parent frame, {_MM}",
    ),
    xacro_row(
        "xacro-huge-value",
        _xacro("<link name=\"${'x' * (4 * 1024**3)}\"/>"),
        "xacro evaluation needed more than 1 GiB of memory (a property or expression that "
        "builds a huge value?); stopped",
    ),
    xacro_row(
        "xacro-never-ends",
        # 7 ** 10 ** 7 takes ~8 s: a 0.5 s bound keeps the row short
        _xacro('<link name="l${7 ** (10 ** 7) % 3}"/>', (loading, "XACRO_SECONDS", 0.5)),
        "xacro evaluation ran longer than 0.5 s (a macro or expression that does not end?); "
        "stopped",
    ),
    xacro_row(
        "xacro-macro-calls-itself",
        _xacro('<xacro:macro name="m"><xacro:m/></xacro:macro><xacro:m/>'),
        "xacro evaluation recursed too deeply (a macro that calls itself, or includes that "
        "include each other?)",
    ),
    xacro_row(
        "xacro-find-missing-package",
        _xacro('<xacro:include filename="$(find my_arm_description)/urdf/arm.xacro"/>'),
        "$(find my_arm_description): package 'my_arm_description' not found; $(find) needs a "
        "ROS package path (a sourced ROS 2 workspace with ament_index_python). Without ROS, "
        "expand the xacro where it is installed (xacro FILE > robot.urdf) and pass that URDF, "
        "or write the path instead of $(find my_arm_description) ($(dirname) is this file's "
        "folder)",
    ),
]


def _raising(env: Env, target: object, name: str, make: Callable[[], BaseException]) -> None:
    """Make ``target.name`` raise ``make()`` when called (an unforeseen failure, a signal)."""

    def fail(*args, **kwargs):
        raise make()

    env.monkeypatch.setattr(target, name, fail)
    env.monkeypatch.delenv("PRRU_PIN_DEBUG", raising=False)  # its traceback is not the row's


def _failing_command(make: Callable[[], BaseException]) -> Setup:
    def setup(env: Env) -> list:
        _raising(env, cli, "cmd_info", make)
        return ["info"]

    return setup


def _failing_fit(make: Callable[[], BaseException]) -> Setup:
    """calibrate --report whose model-size selection (the first fit) fails with ``make()``."""

    def setup(env: Env) -> list:
        argv = _calibrate(env, "--report", env.tmp / "r.json")
        _raising(env, cal, "select_model", make)
        env.notes["expected"] = ["m.csv"]  # no output, no temporary file
        return argv

    return setup


def _terminated() -> BaseException:
    from prru_pin._boundary import Terminated  # what the entry point's SIGTERM handler raises

    return Terminated()


def _huge_array() -> BaseException:
    """numpy's own MemoryError: 728 TiB refused before anything is allocated."""
    import numpy as np

    try:
        np.empty((10**8, 10**6))
    except MemoryError as exc:
        return exc
    raise AssertionError("numpy allocated 728 TiB")


def _sigterm_writing(env: Env) -> list:
    """SIGTERM while write_outputs writes its second temporary file (the first one is written)."""
    real = outputs._write_temp
    calls: list[object] = []

    def second_terminated(*args):
        calls.append(args)
        if len(calls) == 2:
            raise _terminated()
        return real(*args)

    env.monkeypatch.setattr(outputs, "_write_temp", second_terminated)
    env.notes["expected"] = []
    return _simulate(env, "--truth", env.tmp / "t.json")


def _little_memory(env: Env) -> list:
    """A machine that gives 100 MB now: the estimate refuses the fit before it starts."""
    env.monkeypatch.setattr("prru_pin.cli._calibrate.available_memory", lambda: 1e8)
    env.monkeypatch.setattr(cal, "calibrate", _must_not_run)
    env.monkeypatch.setattr(cal, "select_model", _must_not_run)
    env.notes["expected"] = ["good.csv"]
    env.csv(name="good.csv")
    return ["calibrate", "good.csv", "--out", env.tmp / "c.urdf"]  # relative: the row's folder


def _must_not_run(*args, **kwargs):
    raise AssertionError("the fit ran although its memory was refused")


INTERNAL = "prru-pin: internal error (a bug, please report it): "
RERUN = "; rerun with --debug for the traceback"
TERMINATED = re.escape("prru-pin: terminated")
OUT_OF_MEMORY = (
    re.escape("prru-pin: error: out of memory (Unable to allocate ")
    + r"\d.* TiB"  # numpy's rounding of the size
    + re.escape(
        " for an array with shape (100000000, 1000000) and data type float64); the run needs more "
        "memory than this machine gives it: fewer rows, a smaller model, or a machine with more "
        "memory"
    )
)
#: One boundary for every failure: what no check anticipated, memory, SIGTERM, the --debug option.
FAILURES = [
    case(
        "internal-error-in-a-command",
        _failing_command(lambda: RuntimeError("state lost\n  in two lines")),
        70,
        re.escape(f"{INTERNAL}RuntimeError: state lost; in two lines{RERUN}"),
    ),
    case(
        "internal-error-while-calibrating",
        _failing_fit(lambda: KeyError("limb9_p")),
        70,
        re.escape(f"{INTERNAL}KeyError: 'limb9_p'{RERUN}"),
        _nothing_written,
    ),
    case(
        "out-of-memory-while-calibrating",
        _failing_fit(_huge_array),
        71,
        OUT_OF_MEMORY,
        _nothing_written,
    ),
    case("sigterm-in-a-command", _failing_command(_terminated), 143, TERMINATED),
    case("sigterm-while-calibrating", _failing_fit(_terminated), 143, TERMINATED, _nothing_written),
    case("sigterm-while-writing-outputs", _sigterm_writing, 143, TERMINATED, _nothing_written),
    case(
        "debug-after-the-command",  # a global option: before the subcommand
        lambda e: ["info", "--debug"],
        2,
        err("unrecognized arguments: --debug"),
    ),
    case("debug-on-a-run-that-succeeds", lambda e: ["--debug", "info"], 0, None),
    case(
        "fit-needs-more-memory-than-the-machine-gives",
        _little_memory,
        2,
        err(
            "measurement file = 'good.csv (12 rows)' is invalid; expected a file whose fit fits "
            "in the memory this machine gives now: it needs about 0.6 GB (600 MB and 250 bytes "
            "per measured value), 0.1 GB is available; fewer rows, or a machine with more memory"
        ),
        _nothing_written,
    ),
]

HAZARDS = (
    NUMERIC + OUTPUT_PATHS + URDFS + CSVS + OPTIONS + SIGNALS + FITS + NETWORK + BOUNDED + FAILURES
)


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
    stderr = captured.err
    assert "Traceback" not in stderr
    assert code == rc, stderr
    if line is None:
        assert stderr == ""
    else:
        lines = stderr.splitlines()
        assert len(lines) == 1, stderr
        assert captured.out == "", captured.out
        assert re.fullmatch(line, lines[0]), f"\n{lines[0]}\ndoes not match\n{line}"
    if check is not None:
        check(env)
