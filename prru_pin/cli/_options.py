"""The argparse vocabulary of ``prru-pin``: checked argument types (finite, in range, with their
units), the parser with one-line errors, and the option groups several commands share.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable
from typing import NoReturn

from .. import calibration as cal
from ..conventions import POSE_COMPONENTS
from ..error_model import ADMISSIBLE_MODES, DEFAULT_ADMISSIBLE
from ..formats.measurements import ORIENTATIONS
from ..measures import NOISE_ORIENTATION, NOISE_POSITION, measurement_kinds
from ._inputs import MAX_COORDINATE, MAX_POSES, MAX_STD_ANGLE, MAX_STD_LENGTH
from ._render import one_line

# argparse (3.10-3.12) reads "-1e-05" as an unknown option: only "-1" and "-1.5" look like negative
# numbers to it. The CLI's own JSON writes such values (repr), so accept exponents too; "-inf" and
# "-nan" are read as values too, so that they are refused with the option's own message.
_NEGATIVE_NUMBER = re.compile(
    r"^-(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|inf(?:inity)?|nan)$", re.IGNORECASE
)


class UsageError(SystemExit):
    """argparse's exit on a bad command line (code 2), holding its line for ``--json``.

    Attributes:
        line: the ``prru-pin: error: ...`` line printed on stderr.
    """

    def __init__(self, line: str):
        super().__init__(2)
        self.line = line


class Parser(argparse.ArgumentParser):
    """argparse with the CLI's one-line errors (argparse prints its usage on a line before)."""

    def error(self, message: str) -> NoReturn:
        """Print ``prru-pin: error: MESSAGE`` on stderr and exit with code 2.

        Raises:
            UsageError: always (a ``SystemExit`` with code 2).
        """
        line = f"prru-pin: error: {one_line(message)}"
        sys.stderr.write(line + "\n")
        raise UsageError(line)


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid float value: {text!r}") from None


def real(
    low: float | None = None,
    high: float | None = None,
    *,
    above: bool = False,
    unit: str = "",
) -> Callable[[str], float]:
    """An argparse type: a finite float in [low, high] ((low, high] when ``above``) [unit]."""
    parts = []
    if low is not None:
        parts.append(f"{'>' if above else '>='} {low:g}")
    if high is not None:
        parts.append(f"<= {high:g}")
    valid = "a finite number" + (" " + " and ".join(parts) if parts else "")
    valid += f" [{unit}]" if unit else ""

    def parse(text: str) -> float:
        value = _float(text)
        ok = math.isfinite(value)
        ok = ok and (low is None or (value > low if above else value >= low))
        ok = ok and (high is None or value <= high)
        if not ok:
            raise argparse.ArgumentTypeError(f"{text!r} is invalid; expected {valid}")
        return value

    return parse


def integer(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer in [low, high]."""
    valid = f"an integer >= {low}" + (f" and <= {high}" if high is not None else "")

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not an integer; expected {valid}"
            ) from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{text!r} is invalid; expected {valid}")
        return value

    return parse


def task_names(text: str) -> tuple[str, ...]:
    """An argparse type: comma-separated distinct pose components (``z,rx,ry``)."""
    names = tuple(c.strip() for c in text.split(","))
    if not names or any(c not in POSE_COMPONENTS for c in names) or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"{text!r} is invalid; expected distinct names among {','.join(POSE_COMPONENTS)}"
        )
    return names


def hold_value(text: str) -> tuple[str, float]:
    """An argparse type: ``JOINT=VALUE`` with a finite value [m or rad]."""
    name, sep, value = text.partition("=")
    number = _float(value) if sep else math.nan
    if not (sep and name.strip() and math.isfinite(number)):
        raise argparse.ArgumentTypeError(
            f"{text!r} is invalid; expected JOINT=VALUE with a finite value [m or rad]"
        )
    return name.strip(), number


def limit_value(text: str) -> tuple[str, tuple[float, float]]:
    """An argparse type: ``JOINT=LO,HI`` with finite LO < HI [m or rad]."""
    name, sep, values = text.partition("=")
    parts = values.split(",")
    numbers = [_float(v) if v.strip() else math.nan for v in parts] if len(parts) == 2 else []
    if not (
        sep and name.strip() and len(numbers) == 2 and all(map(math.isfinite, numbers))
    ) or not (numbers[0] < numbers[1]):
        raise argparse.ArgumentTypeError(
            f"{text!r} is invalid; expected JOINT=LO,HI with finite LO < HI [m or rad]"
        )
    return name.strip(), (numbers[0], numbers[1])


def start_values(text: str) -> list[tuple[str, float]]:
    """An argparse type: ``JOINT=VALUE,...`` with finite values [m or rad]."""
    return [hold_value(item) for item in text.split(",")]


FINITE = real()


SEED = integer(0)


POSES = integer(1, MAX_POSES)


COORDINATE = real(-MAX_COORDINATE, MAX_COORDINATE, unit="m")


def accept_negative_exponents(parsers) -> None:
    for p in parsers:
        if hasattr(p, "_negative_number_matcher"):  # private, present in 3.10-3.13
            p._negative_number_matcher = _NEGATIVE_NUMBER


def _data_options() -> argparse.ArgumentParser:
    """The parent parser of the options that say how to read a measurement file."""
    data = argparse.ArgumentParser(add_help=False)
    data.add_argument(
        "--units",
        choices=("m", "mm"),
        default="m",
        help="unit of the file's lengths and prismatic actuators (default m)",
    )
    data.add_argument(
        "--angles",
        choices=("rad", "deg"),
        default="rad",
        help="unit of the file's revolute actuators and roll-pitch-yaw or rotation-vector "
        "columns (default rad)",
    )
    data.add_argument(
        "--orientation",
        choices=ORIENTATIONS,
        default=None,
        help="convention of a pose's orientation columns (default: from the header): xyzw "
        "(qx, qy, qz, qw by name), wxyz (the 4 quaternion columns in file order are w, x, y, z), "
        "rpy (phix, phiy, phiz; roll, pitch, yaw; or rx, ry, rz: pinocchio.rpy, R = Rz(yaw) "
        "Ry(pitch) Rx(roll), fixed axes), rotvec (rvx, rvy, rvz or rx, ry, rz: axis times "
        "angle); a number suffix as in x1, .., phiz1 is one pose",
    )
    data.add_argument(
        "--hold",
        type=hold_value,
        action="append",
        default=[],
        metavar="JOINT=VALUE",
        help="value [m or rad] of a joint the file does not list, or of a held one; repeatable",
    )
    return data


def _add_file_shaping_options(common: argparse.ArgumentParser) -> None:
    """The options that fit a file as an exporter wrote it: limits, start, rounded geometry."""
    common.add_argument(
        "--limit",
        type=limit_value,
        action="append",
        default=[],
        metavar="JOINT=LO,HI",
        help="limits [m or rad] of a joint, replacing the file's (a joint without lower/upper "
        "gets its start +- pi rad or +- 0.1 m, with a warning); repeatable",
    )
    common.add_argument(
        "--start",
        type=start_values,
        action="append",
        default=[],
        metavar="JOINT=VALUE,..",
        help="configuration [m or rad] the loops are closed from (a file not assembled at q = 0; "
        "actuated values are held, other joints start at 0); repeatable",
    )
    common.add_argument(
        "--repair-geometry",
        action="store_true",
        help="close loops that the file's rounded numbers leave inconsistent by the smallest "
        "change of the geometry (prru_pin.repair.repair_geometry); the change goes to stderr",
    )


def shared_options() -> dict[str, argparse.ArgumentParser]:
    """Parent parsers of options that several subcommands share."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--urdf", default=None, help="URDF or xacro of the robot (default: the shipped 3-PRRU)"
    )
    common.add_argument(
        "--params",
        default=None,
        metavar="YAML",
        help="geometry parameters for the xacro (default: the shipped prru_params.yaml)",
    )
    common.add_argument(
        "--measured-frame",
        default=None,
        metavar="LINK",
        help="the measured link (default: the file's <measured_frame>, else 'platform')",
    )
    common.add_argument(
        "--robot",
        default=None,
        metavar="NAME",
        help="a mechanism of the library instead of --urdf (prru-pin zoo lists them)",
    )
    common.add_argument(
        "--closure",
        action="append",
        default=[],
        metavar="NAME=TYPE",
        help="type of a loop the file does not type (onshape-to-robot closing_NAME pairs; an SDF "
        "joint to cut): 6d, 3d or revolute; repeatable",
    )
    common.add_argument(
        "--mjcf",
        default=None,
        metavar="PATH",
        help="a MuJoCo model (MJCF) to load, its <equality> connects and welds as loops; with an "
        "onshape-to-robot --urdf: the MJCF exported with it (its <equality> types the loops)",
    )
    common.add_argument(
        "--loops",
        default=None,
        metavar="YAML",
        help="loops and motors of a --urdf in a sidecar YAML (closed_loop frame pairs, type, "
        "name_mot: the Gepetto parallel-robot descriptions' robot.yaml); default: <stem>.yaml "
        "beside the URDF when it has closed_loop and the URDF no <loop_closure>",
    )
    common.add_argument(
        "--actuated",
        default=None,
        metavar="J1,J2,..",
        help="SDF: the actuated joints, in actuator order (an SDF has no transmissions)",
    )
    common.add_argument(
        "--lock",
        action="append",
        default=[],
        metavar="PATTERN",
        help="joints (fnmatch patterns) held fixed at --hold, else 0 or mid-limits; repeatable",
    )
    common.add_argument("--root", default=None, metavar="LINK", help="SDF: the tree's root link")
    _add_file_shaping_options(common)
    common.add_argument("--json", action="store_true", help="machine-readable output")
    refl = argparse.ArgumentParser(add_help=False)
    refl.add_argument(
        "--reflector",
        type=COORDINATE,
        nargs=3,
        action="append",
        metavar=("X", "Y", "Z"),
        default=None,
        help="reflector point in the measured frame [m] (point measurements; once per reflector "
        "of a nest)",
    )
    data = _data_options()
    noise = argparse.ArgumentParser(add_help=False)
    noise.add_argument(
        "--noise-position",
        type=real(0.0, MAX_STD_LENGTH, above=True, unit="m"),
        default=NOISE_POSITION,
        metavar="M",
        help="position noise std per axis [m] (default %(default)g)",
    )
    noise.add_argument(
        "--noise-orientation",
        type=real(0.0, MAX_STD_ANGLE, above=True, unit="rad"),
        default=NOISE_ORIENTATION,
        metavar="RAD",
        help="orientation noise std per axis [rad] (default %(default)g)",
    )
    force = argparse.ArgumentParser(add_help=False)
    force.add_argument("--force", action="store_true", help="overwrite existing outputs")
    return {"common": common, "reflector": refl, "noise": noise, "force": force, "data": data}


def add_measure(p: argparse.ArgumentParser) -> None:
    """``--measure``: the measurement kind (:func:`prru_pin.measures.measurement_kinds`)."""
    p.add_argument(
        "--measure",
        choices=measurement_kinds(),
        default="pose",
        help="what the instrument measures: the measured frame's pose, its position, a point "
        "(--reflector) or a marker set, ... (default %(default)s)",
    )


def add_admissible(p) -> None:
    """``--admissible``: the error model of a redundant closure system."""
    p.add_argument(
        "--admissible",
        choices=ADMISSIBLE_MODES,
        default=DEFAULT_ADMISSIBLE,
        help="errors of an overconstrained closure system: the single components that keep it "
        "assemblable, the exactly admissible subspace (coupled parameters), or auto (default): "
        "the subspace where a cheap test finds directions the components miss, the components "
        "otherwise; a subspace decision without a clear gap warns and keeps the components",
    )


def export_kinds() -> tuple[str, ...]:
    from ..formats.export import EXPORT_KINDS

    return EXPORT_KINDS


def export_value(text: str) -> tuple[str, str]:
    """An argparse type: ``KIND=PATH``, a kind of :data:`prru_pin.formats.export.EXPORT_KINDS`."""
    from ..formats.export import EXPORT_KINDS

    kind, sep, path = text.partition("=")
    if not (sep and path) or kind not in EXPORT_KINDS:
        raise argparse.ArgumentTypeError(
            f"{text!r} is invalid; expected KIND=PATH with KIND one of {', '.join(EXPORT_KINDS)}"
        )
    return kind, path


def add_level_options(p: argparse.ArgumentParser) -> None:
    """How the model size is chosen on a large file."""
    p.add_argument(
        "--selection-poses",
        type=integer(10, 10**9),
        default=cal.SELECTION_POSES,
        metavar="N",
        help="most poses the model size is chosen on (default %(default)s): a larger file is "
        "chosen on a seeded subsample of N poses, and the kept candidate is fitted on all of "
        "them",
    )


def add_fit_options(p: argparse.ArgumentParser) -> None:
    """The options of the CMC fit: noise, model size, solver, loss, prior, predicted accuracy."""
    p.add_argument(
        "--noise-position",
        type=real(0.0, MAX_STD_LENGTH, above=True, unit="m"),
        default=None,
        metavar="M",
        help="position noise std per axis [m] (default: estimated from the residuals)",
    )
    p.add_argument(
        "--noise-orientation",
        type=real(0.0, MAX_STD_ANGLE, above=True, unit="rad"),
        default=None,
        metavar="RAD",
        help="orientation noise std per axis [rad] (default: estimated from the residuals)",
    )
    add_level_options(p)
    p.add_argument(
        "--level",
        choices=cal.LEVELS,
        default=None,
        help="unknowns: registration (device and measured frames), offsets (+ joint zero "
        "offsets), full (+ every placement, with the prior); default: chosen by "
        "cross-validation",
    )
    p.add_argument(
        "--solver",
        choices=tuple(cal.SOLVERS),
        default=None,
        help="least-squares solver (default lm; trf with a robust loss)",
    )
    p.add_argument(
        "--loss",
        choices=tuple(cal.LOSSES),
        default="linear",
        help="robust loss, its scale the MAD of the residuals (default linear)",
    )
    prior = cal.DEFAULT_PRIOR
    p.add_argument(
        "--prior-position",
        type=real(0.0, MAX_STD_LENGTH, above=True, unit="m"),
        default=prior.position,
        metavar="M",
        help="prior std of every linear placement error but the measured frame's and the "
        "actuators' zero offsets [m] (default %(default)g)",
    )
    p.add_argument(
        "--prior-orientation",
        type=real(0.0, MAX_STD_ANGLE, above=True, unit="rad"),
        default=prior.orientation,
        metavar="RAD",
        help="prior std of every angular placement error but the measured frame's and the "
        "actuators' zero offsets [rad] (default %(default)g)",
    )
    p.add_argument(
        "--prior-reflector",
        type=real(0.0, MAX_COORDINATE, above=True, unit="m"),
        default=prior.reflector,
        metavar="M",
        help="prior std of the reflector's (measured frame's) translation and of the prismatic "
        "actuators' zero offsets [m] (default %(default)g)",
    )
    p.add_argument(
        "--prior-frame-orientation",
        type=real(0.0, MAX_STD_ANGLE, above=True, unit="rad"),
        default=prior.frame_orientation,
        metavar="RAD",
        help="prior std of the measured frame's own rotation (a camera or marker frame on the "
        "tool) and of the revolute actuators' zero offsets [rad] "
        "(default %(default)g: never binds)",
    )
    p.add_argument(
        "--no-prior",
        action="store_true",
        help="maximum likelihood only: refuse data that do not identify every parameter",
    )
    p.add_argument(
        "--accuracy-poses",
        type=integer(0, 10_000),
        default=50,
        metavar="N",
        help="poses of the predicted accuracy in the report (default %(default)s; 0: none)",
    )
    p.add_argument(
        "--accuracy-region",
        choices=("measured", "workspace"),
        default="measured",
        help="where the accuracy is predicted: at the measured poses (default; the region the data "
        "cover) or at poses drawn from the whole actuator range",
    )
    p.add_argument(
        "--marker-noise",
        choices=("auto", "pooled"),
        default="auto",
        help="a marker set's noise when estimated: each marker its own std where the residuals "
        "say they differ (auto, Bartlett's test), or one pooled std",
    )
    p.add_argument(
        "--accuracy-plot", default=None, metavar="PNG", help="plot of the predicted accuracy"
    )


def add_run_records(p) -> None:
    """``calibrate --html``, ``--export``: the run's report page and the model's other forms."""
    p.add_argument(
        "--html",
        default=None,
        metavar="PATH",
        help="the run as one self-contained HTML report (figures embedded; the report extra)",
    )
    p.add_argument(
        "--export",
        type=export_value,
        action="append",
        default=[],
        metavar="KIND=PATH",
        help="the calibrated model also as urdf, xacro-yaml (the xacro's overlay), "
        "ur-kinematics (UR's kinematics YAML) or mjcf, each reloaded and compared; repeatable",
    )


def still_options() -> argparse.ArgumentParser:
    """The stillness rule's options and ``--out`` of the importers."""
    from ..formats.bags import MAX_OFFSET
    from ..formats.stillness import MIN_DURATION, STILL_JOINTS

    still = argparse.ArgumentParser(add_help=False)
    still.add_argument(
        "--still-joints",
        type=real(0.0, 1.0, above=True, unit="m or rad"),
        default=STILL_JOINTS,
        metavar="Q",
        help="largest peak-to-peak range of every joint in a still window [m or rad] "
        "(default %(default)g)",
    )
    still.add_argument(
        "--min-duration",
        type=real(0.0, 3600.0, above=True, unit="s"),
        default=MIN_DURATION,
        metavar="S",
        help="shortest still window, joints and measurement together [s] (default %(default)g)",
    )
    still.add_argument(
        "--max-offset",
        type=real(0.0, 10.0, above=True, unit="s"),
        default=MAX_OFFSET,
        metavar="S",
        help="largest clock offset accepted between the joints and the measurement [s] "
        "(default %(default)g)",
    )
    still.add_argument("--out", required=True, help="measurement CSV to write")
    return still
