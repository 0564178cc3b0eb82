"""The argparse tree of ``prru-pin``: global options, every command, its description and example.

A command's function is not bound here: :mod:`prru_pin.cli` runs ``cmd_<name>`` of its own
namespace (the tree is built on every call of ``main``, cheaply, and knows no command module
but for the constants its help texts quote).
"""

from __future__ import annotations

import argparse

from .. import calibration as cal
from .. import studies
from ._calibrate import EXIT_IMPLAUSIBLE_FIT
from ._inputs import MAX_STD_ANGLE, MAX_STD_LENGTH, MAX_TRIALS
from ._options import (
    FINITE,
    POSES,
    SEED,
    Parser,
    accept_negative_exponents,
    add_admissible,
    add_fit_options,
    add_measure,
    add_run_records,
    export_kinds,
    integer,
    real,
    shared_options,
    still_options,
    task_names,
)
from ._studies import MAX_WORKERS


def _add_model_commands(sub, parents) -> None:
    """``info``, ``fk``, ``ik``, ``identifiability``."""
    common = parents["common"]
    p = sub.add_parser("info", parents=[common], help="joints, closures, home, limits")

    p = sub.add_parser(
        "fk", parents=[common], help="forward kinematics: actuators -> pose of the measured frame"
    )
    p.add_argument(
        "actuators",
        type=FINITE,
        nargs="+",
        metavar="Q",
        help="actuator positions in actuator order [m or rad]",
    )

    p = sub.add_parser(
        "ik", parents=[common], help="inverse kinematics: task target (z, rx, ry) -> actuators"
    )
    p.add_argument(
        "target",
        type=FINITE,
        nargs="+",
        metavar="VALUE",
        help="values of the task components [m, rad] (the 3-PRRU: z rx ry)",
    )
    p.add_argument(
        "--task",
        type=task_names,
        default=None,
        metavar="C1,C2,..",
        help="prescribed pose components among x,y,z,rx,ry,rz, one per actuator (default: the "
        "model's <ik_task>)",
    )

    p = sub.add_parser(
        "identifiability",
        parents=[common, parents["reflector"]],
        help="the identifiable parameters",
    )
    add_measure(p)
    p.add_argument(
        "--unknown-points",
        action="store_true",
        help="--measure reflectors: the points are identified, 3 unknowns each, in place of the "
        "measured frame's twist (the --reflector points are where they are guessed)",
    )
    p.add_argument("--poses", type=POSES, default=60, help="workspace poses of the rank study")
    p.add_argument("--seed", type=SEED, default=0, help="seed of the workspace poses (default 0)")
    add_admissible(p)

    p = sub.add_parser(
        "zoo",
        help="identifiability and calibration figures of every mechanism of the library",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument(
        "--robots",
        nargs="+",
        default=None,
        metavar="NAME",
        help="library mechanisms to include (default: all; the 3-PRRU, the reference, always)",
    )
    p.add_argument(
        "--poses",
        type=POSES,
        default=100,
        help="poses of the rank study and training poses of each calibration (default %(default)s)",
    )
    p.add_argument(
        "--test-poses",
        type=POSES,
        default=50,
        metavar="N",
        help="held-out poses per calibration (default %(default)s)",
    )
    p.add_argument(
        "--trials",
        type=integer(1, MAX_TRIALS),
        default=5,
        metavar="N",
        help="random true robots calibrated per mechanism (default %(default)s)",
    )
    p.add_argument("--seed", type=SEED, default=0, help="seed of the first trial (default 0)")
    p.add_argument(
        "--thirdparty",
        action="store_true",
        help="add the rows of the closed-loop descriptions published by others that ship with "
        "the package (prru_pin/urdf/thirdparty: source and licence in its README)",
    )
    add_admissible(p)


def _add_force_write(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--force-write",
        action="store_true",
        help=f"write the outputs of a fit that cannot be right (otherwise: exit "
        f"{EXIT_IMPLAUSIBLE_FIT}, nothing written)",
    )


def _add_calibration_commands(sub, parents) -> None:
    """``simulate``, ``calibrate``, ``validate``, ``demo``."""
    common, refl, noise, force = (parents[k] for k in ("common", "reflector", "noise", "force"))
    p = sub.add_parser(
        "simulate", parents=[common, refl, noise, force], help="simulate a measurement file"
    )
    p.add_argument("--out", required=True, help="CSV to write")
    p.add_argument(
        "--poses", type=POSES, default=100, help="poses to simulate (default %(default)s)"
    )
    p.add_argument(
        "--seed", type=SEED, default=0, help="seed of the true robot, poses and noise (default 0)"
    )
    p.add_argument("--truth", default=None, help="JSON to write the true parameters to")
    p.add_argument(
        "--error-position",
        type=real(0.0, MAX_STD_LENGTH, unit="m"),
        default=cal.ERROR_POSITION,
        metavar="M",
        help="std of every linear placement error [m] (default %(default)g)",
    )
    p.add_argument(
        "--error-orientation",
        type=real(0.0, MAX_STD_ANGLE, unit="rad"),
        default=cal.ERROR_ORIENTATION,
        metavar="RAD",
        help="std of every angular placement error [rad] (default %(default)g)",
    )
    add_measure(p)
    p.add_argument("--position-only", action="store_true", help="the same as --measure position")
    add_admissible(p)

    p = sub.add_parser(
        "calibrate",
        parents=[common, refl, force, parents["data"]],
        help="calibrate from a measurement file",
        description="Calibrate a robot from a measurement file (joint columns by URDF name, "
        "the readings in the device frame). With no option the fit needs nothing but the file "
        "and the robot: the measurement noise is estimated from the residuals (--noise-* fix "
        "it), and the model size is chosen by 10-fold cross-validation by pose among "
        "registration, + joint offsets, + every placement with the prior at 0.3, 1, 3 and 10 "
        "times its stds (--level forces one). "
        "Marker points not given (--reflector) are identified. Writes the calibrated URDF "
        "(--out) and, with --report, a JSON report of the fit.",
    )
    p.add_argument("file", help="measurement CSV")
    p.add_argument("--out", required=True, help="calibrated URDF to write")
    p.add_argument("--report", default=None, help="JSON report to write")
    add_run_records(p)
    _add_force_write(p)
    p.add_argument(
        "--model",
        choices=("cmc", "conventional"),
        default="cmc",
        help="cmc (default): placement errors of every joint, any robot; conventional: the "
        "3-PRRU's limb model (rails, links, U centres), for comparison on that robot only",
    )
    add_fit_options(p)
    add_admissible(p)

    p = sub.add_parser(
        "validate",
        parents=[common, refl, parents["data"]],
        help="errors of a model against a measurement file",
    )
    p.add_argument("file", help="measurement CSV")
    p.add_argument(
        "--device",
        default=None,
        help="calibration report JSON whose device frame to use (it belongs to the model "
        "that calibration produced: with another model, leave it out to fit the frame)",
    )
    p.add_argument(
        "--baseline",
        default=None,
        metavar="URDF",
        help="a reference model (the robot's nominal URDF) validated beside the model, loaded "
        "with the same options (measured frame, --lock, --hold, ...), with its own device frame "
        "fitted to the file (and its own marker points when they are fitted)",
    )

    p = sub.add_parser(
        "demo", parents=[common, force], help="the whole calibration, simulated, with plots"
    )
    p.add_argument("--out", default="demo_out", help="folder for plots, URDF, CSV and report")
    p.add_argument("--seed", type=SEED, default=1, help="seed of the whole demo (default 1)")
    p.add_argument(
        "--trials",
        type=integer(0, MAX_TRIALS),
        default=20,
        help="Monte Carlo trials (random true robots)",
    )


def _add_record_commands(sub, parents) -> None:
    """``export``, ``report``: what a run's report becomes."""
    force = parents["force"]
    p = sub.add_parser(
        "export",
        parents=[force],
        help="a calibrated model from its report, as urdf, xacro-yaml, ur-kinematics or mjcf",
        description="Write the calibrated model of a report (calibrate --report) in another "
        "form, reload what was written and compare its forward kinematics with the calibrated "
        "model over a seeded pose sample (the largest difference is printed; beyond 1e-12 m or "
        "rad nothing is written). The robot is loaded again from the report's files and options "
        "(their sha256 must not have changed).",
    )
    p.add_argument("report", help="calibration report JSON (calibrate --report)")
    p.add_argument(
        "--as",
        dest="kind",
        required=True,
        choices=export_kinds(),
        help="the form to write: " + ", ".join(export_kinds()),
    )
    p.add_argument(
        "--out",
        required=True,
        help="file to write (only when the reloaded file reproduces the calibrated model's "
        "forward kinematics to 1e-12 m and rad)",
    )
    p.add_argument(
        "--poses",
        type=integer(1, MAX_TRIALS),
        default=20,
        help="seeded assembled poses the reload is compared at (default %(default)s)",
    )
    p.add_argument("--seed", type=SEED, default=0, help="seed of the compared poses (default 0)")
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = sub.add_parser(
        "report",
        parents=[force],
        help="the HTML report of an existing run (calibrate --report)",
    )
    p.add_argument("report", help="calibration report JSON (calibrate --report)")
    p.add_argument("--html", required=True, metavar="PATH", help="HTML file to write")
    p.add_argument("--json", action="store_true", help="machine-readable output")


def _add_recorder_commands(sub, parents) -> None:
    """``import-bag``, ``import-c3d``."""
    from ..formats.stillness import STILL_MARKERS, STILL_ORIENTATION, STILL_POSITION

    common, force, still = parents["common"], parents["force"], still_options()
    p = sub.add_parser(
        "import-bag",
        parents=[common, force, still],
        help="ROS 2 bag -> measurement CSV: one row per still pose",
    )
    p.add_argument(
        "bag", help="rosbag2 folder (sqlite3 or mcap), its .db3/.mcap file, or a ROS 1 .bag"
    )
    p.add_argument(
        "--joints",
        default="/joint_states",
        metavar="TOPIC",
        help="sensor_msgs/JointState topic (default %(default)s)",
    )
    p.add_argument(
        "--measure",
        required=True,
        metavar="TOPIC",
        help="PoseStamped, PoseWithCovarianceStamped, TransformStamped, TFMessage (/tf) or "
        "PointStamped topic",
    )
    p.add_argument(
        "--frame",
        default=None,
        metavar="CHILD",
        help="child frame of a /tf or TransformStamped topic (default: its only one)",
    )
    p.add_argument(
        "--still-position",
        type=real(0.0, 1.0, above=True, unit="m"),
        default=STILL_POSITION,
        metavar="M",
        help="largest peak-to-peak range of each measured coordinate [m] (default %(default)g)",
    )
    p.add_argument(
        "--still-orientation",
        type=real(0.0, 1.0, above=True, unit="rad"),
        default=STILL_ORIENTATION,
        metavar="RAD",
        help="largest orientation change in a still window [rad] (default %(default)g)",
    )

    p = sub.add_parser(
        "import-c3d",
        parents=[common, force, still],
        help="C3D motion capture and a joint CSV -> marker-set measurement CSV",
    )
    p.add_argument("c3d", help="C3D file (marker trajectories)")
    p.add_argument(
        "--joints",
        required=True,
        metavar="CSV",
        help="joint CSV on the C3D's clock: a time column [s] and the actuated joints by URDF "
        "name [m or rad]",
    )
    p.add_argument(
        "--markers",
        required=True,
        type=lambda text: [m for m in text.split(",") if m],
        metavar="A,B,C",
        help="labels of the platform's markers, in marker order",
    )
    p.add_argument(
        "--still-markers",
        type=real(0.0, 1.0, above=True, unit="m"),
        default=STILL_MARKERS,
        metavar="M",
        help="largest peak-to-peak range of each marker coordinate [m] (default %(default)g)",
    )
    p.add_argument(
        "--time-column",
        default="time",
        metavar="NAME",
        help="the joint CSV's time column (default %(default)s)",
    )


def _add_study_commands(sub, parents) -> None:
    """``montecarlo``, ``calibrate-many``."""
    common, force = parents["common"], parents["force"]
    run = argparse.ArgumentParser(add_help=False)
    run.add_argument(
        "--workers",
        type=integer(1, MAX_WORKERS),
        default=None,
        metavar="K",
        help="local processes (default 1: this process); not with --scheduler",
    )
    run.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="a running Dask scheduler (tcp://HOST:PORT) whose workers run the jobs "
        f"({studies.CLUSTER_EXTRA}; connection timeout {studies.CONNECT_TIMEOUT})",
    )
    p = sub.add_parser(
        "montecarlo",
        parents=[common, force, run],
        help="Monte Carlo study: accuracy against the noise level and the number of poses",
    )
    p.add_argument(
        "--trials",
        type=integer(1, MAX_TRIALS),
        required=True,
        metavar="N",
        help="random true robots per level",
    )
    p.add_argument("--seed", type=SEED, required=True, help="seed of the study (robot seeds)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder of the outputs")
    p.add_argument(
        "--noise-levels",
        type=real(0.0, MAX_STD_LENGTH, above=True, unit="m"),
        nargs="+",
        default=list(studies.NOISE_LEVELS),
        metavar="M",
        help="position noise std per axis of the noise sweep [m] (orientation: "
        f"{studies.ORIENTATION_PER_POSITION:g} rad per m of it; default %(default)s)",
    )
    p.add_argument(
        "--pose-counts",
        type=POSES,
        nargs="+",
        default=list(studies.POSE_COUNTS),
        metavar="N",
        help="training poses of the poses sweep (at the default noise; default %(default)s)",
    )
    p.add_argument(
        "--poses",
        type=POSES,
        default=studies.BASE_POSES,
        help="training poses of the noise sweep (default %(default)s)",
    )
    p.add_argument(
        "--test-poses",
        type=POSES,
        default=studies.TEST_POSES,
        metavar="N",
        help="held-out poses per trial (default %(default)s)",
    )
    add_measure(p)

    p = sub.add_parser(
        "calibrate-many",
        parents=[common, force, run],
        help="CMC calibration of a fleet: one measurement file per robot",
    )
    p.add_argument("files", nargs="+", metavar="CSV", help="measurement files, one per robot")
    p.add_argument(
        "--out", required=True, metavar="DIR", help="folder of the reports, URDFs and fleet.csv"
    )
    _add_force_write(p)


#: Largest ``--threads``: more BLAS threads than this per process is a typo.
MAX_THREADS = 256

#: Each command's description (its ``--help`` text) and example; calibrate and export carry
#: theirs where they are added.
_ABOUT: dict[str, tuple[str | None, str]] = {
    "info": (
        "The model's joints (kind, role, home value), its closures, measured frame and actuator "
        "limits.",
        "prru-pin info --robot UR5",
    ),
    "fk": (
        "Forward kinematics: the actuator positions, in actuator order (prismatic in m, "
        "revolute in rad), to the pose of the measured frame in the base frame (the platform of "
        "a parallel robot, the tool of a serial arm), with the configuration that closes the "
        "loops, their residual and the Newton iterations.",
        "prru-pin fk 0.01 0 -0.01",
    ),
    "ik": (
        "Inverse kinematics: prescribed components of the measured frame's pose (--task; "
        "default the model's <ik_task>, the 3-PRRU's z rx ry) to the actuator positions; the "
        "components left free (parasitic motion) are printed.",
        "prru-pin ik 0.395 0.01 0",
    ),
    "identifiability": (
        "The identifiable error parameters of the model for a measurement kind: the four-step "
        "derivation (Kong et al. 2021) as a table by block, checked against the numerical rank "
        "of the stacked identification Jacobian over seeded workspace poses. Exit 3 when the "
        "two disagree (the warning says whether the poses or the mechanism lose directions).",
        "prru-pin identifiability --robot UR5 --measure position --poses 100",
    ),
    "zoo": (
        "Identifiability and calibration figures of every mechanism of the library: the "
        "analytic count against the numerical rank, and the held-out error of seeded simulated "
        "calibrations. Exit 3 when a row fails, its analytic count differs from its numerical "
        "rank, or its held-out error exceeds 1.5x the 3-PRRU's.",
        "prru-pin zoo --robots UR5 --trials 1",
    ),
    "simulate": (
        "A simulated measurement file: a random true robot (placement errors of the given "
        "stds), seeded workspace poses and their noisy measurements, in the CSV that calibrate "
        "and validate read; --truth writes the true parameters.",
        "prru-pin simulate --out poses.csv --poses 100 --seed 0 --truth truth.json",
    ),
    "calibrate": (None, "prru-pin calibrate poses.csv --out calibrated.urdf --report report.json"),
    "validate": (
        "The errors of a model (the --urdf: a calibrated URDF, say) against a measurement file: "
        "RMS, mean, median, 95th percentile and max per marker and of the orientation, with the "
        "device frame fitted to the file or read from a report (--device); --baseline adds a "
        "reference model beside it.",
        "prru-pin validate held_out.csv --urdf calibrated.urdf --device report.json",
    ),
    "demo": (
        "The whole calibration of the 3-PRRU, simulated: identifiability, a measurement file, "
        "the CMC and conventional fits, validation on held-out poses, a Monte Carlo study over "
        "random true robots, and the plots, all written to --out.",
        "prru-pin demo --out demo_out --trials 5",
    ),
    "export": (None, "prru-pin export report.json --as xacro-yaml --out calibrated.yaml"),
    "report": (
        "The self-contained HTML report of a calibration run (figures embedded), from the "
        "report JSON that calibrate --report wrote; needs the report extra.",
        "prru-pin report report.json --html report.html",
    ),
    "import-bag": (
        "A ROS 2 bag (or a ROS 1 .bag) of joint states and a measurement topic to a measurement "
        "CSV: the windows where the joints and the measurement stand still together, one row "
        "per still pose.",
        "prru-pin import-bag run/ --joints /joint_states --measure /tracker/pose --out poses.csv",
    ),
    "import-c3d": (
        "Marker trajectories of a C3D file and the joints of a CSV on the same clock to a "
        "marker-set measurement CSV: one row per pose where joints and markers stand still.",
        "prru-pin import-c3d run.c3d --joints joints.csv --markers A,B,C --out poses.csv",
    ),
    "montecarlo": (
        "Monte Carlo study of the calibration: random true robots per level, simulated, "
        "calibrated with the CMC and the conventional model and judged on held-out poses, "
        "against the noise level and the number of poses; writes trials.csv, summary.json and "
        "two plots to --out.",
        "prru-pin montecarlo --trials 10 --seed 0 --out study --workers 2",
    ),
    "calibrate-many": (
        "CMC calibration of a fleet of one design: one measurement file per robot, each "
        "calibrated on its own (local processes or a Dask cluster); the reports, calibrated "
        "URDFs and fleet.csv go to --out.",
        "prru-pin calibrate-many robot_a.csv robot_b.csv --out fleet",
    ),
}


def _describe(sub: argparse._SubParsersAction) -> None:
    """Give every command its description (default: its one-line help) and example."""
    for name, parser in sub.choices.items():
        description, example = _ABOUT[name]
        parser.description = parser.description or description
        parser.epilog = f"example: {example}"


def _add_global_options(parser: argparse.ArgumentParser) -> None:
    """``--version``, ``--debug``, ``--threads`` (the last two before the command)."""
    from .._version import __version__

    parser.add_argument(
        "--version",
        action="version",
        version=f"prru-pin {__version__}",
        help="print the version and exit",
    )
    parser.add_argument(
        "--debug",
        action="store_true",
        help="print the traceback of an internal error (a bug) above its line; also "
        "PRRU_PIN_DEBUG=1; before the command",
    )
    parser.add_argument(
        "--threads",
        type=integer(1, MAX_THREADS),
        default=None,
        metavar="N",
        help="BLAS threads of each process (numpy's OpenBLAS, MKL or OpenMP pool); default 1, "
        "or what OPENBLAS_NUM_THREADS, OMP_NUM_THREADS or MKL_NUM_THREADS say when one is set: "
        "the products of a calibration are small, so more threads wait on each other, and "
        "parallel runs use processes (--workers); before the command, set before numpy loads "
        "(the console script and python -m prru_pin)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argparse tree of ``prru-pin``: the global options and every command."""
    parser = Parser(
        prog="prru-pin",
        description="URDF-driven kinematic calibration of parallel (closed-loop) and serial "
        "robots. prru-pin COMMAND --help shows a command's options; prru-pin alone lists the "
        "commands.",
        epilog="example: prru-pin calibrate poses.csv --out calibrated.urdf",
    )
    _add_global_options(parser)
    sub = parser.add_subparsers(dest="command", required=True, help="the command to run")
    parents = shared_options()
    _add_model_commands(sub, parents)
    _add_calibration_commands(sub, parents)
    _add_record_commands(sub, parents)
    _add_recorder_commands(sub, parents)
    _add_study_commands(sub, parents)
    _describe(sub)
    accept_negative_exponents([parser, *sub.choices.values()])
    return parser


def command_summaries(parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    """(name, one-line help) of every command of the CLI's parser, in the order of ``--help``."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [(a.dest, a.help or "") for a in sub._choices_actions]
