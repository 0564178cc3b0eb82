"""How the commands read their inputs: the robot (``--urdf``, ``--robot`` and the options that
shape a published file) and a measurement file, the loaders' notes and warnings on stderr.
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InvalidValueError, PrruWarning
from ..formats.measurements import PLAUSIBLE_RANGE, read_measurements
from ..loading import load_model
from ..measures import (
    MeasurementKind,
    Measurements,
    measurement_kind,
    measurement_kinds,
)
from ..model import ClosedLoopModel, locate_urdf
from ..outputs import check_input_files

#: Largest noise and error standard deviations accepted [m, rad]: a larger one is no measurement
#: noise nor manufacturing error (and an angle above pi wraps around).
MAX_STD_LENGTH = 1.0


MAX_STD_ANGLE = math.pi


#: Largest coordinate accepted [m] in a reflector point and a device frame (``--device``): the
#: plausible range of a measured length in ``read_measurements``; larger values are unit or
#: typing errors, and values near 1e308 overflow the solvers (their squares are inf).
MAX_COORDINATE = PLAUSIBLE_RANGE


#: Largest ``--poses`` and ``--trials``: guards against a typo that would run for days.
MAX_POSES = 100_000


MAX_TRIALS = 10_000


def load_robot(args) -> ClosedLoopModel:
    check_input_files(
        {"--urdf": args.urdf, "--params": args.params, "--mjcf": args.mjcf, "--loops": args.loops}
    )
    if args.robot is not None:
        inputs = (
            ("--urdf", args.urdf),
            ("--params", args.params),
            ("--mjcf", args.mjcf),
            ("--loops", args.loops),
        )
        given = [f for f, v in inputs if v]
        if given:
            raise InvalidValueError(" and ".join(given), "given with --robot", "one or the other")
        shaping = [
            f for f, v in (("--limit", _cli_limits(args)), ("--start", _cli_start(args))) if v
        ]
        if shaping:
            raise InvalidValueError(" and ".join(shaping), "given with --robot", "a --urdf")
        from ..library import load_mechanism  # only --robot needs the library

        return _repaired(args, load_mechanism(args.robot))
    xacro_args = None
    urdf, mjcf = args.urdf, args.mjcf
    if urdf is None and mjcf is not None and args.params is None:  # a MuJoCo model on its own
        urdf, mjcf = mjcf, None
    if args.params is not None:
        urdf = args.urdf or locate_urdf("prru.urdf.xacro")
        if not str(urdf).endswith(".xacro"):
            raise InvalidValueError("--params", args.params, "used with a .xacro --urdf (or none)")
        xacro_args = {"params": str(Path(args.params).resolve())}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PrruWarning)
        clm = load_model(
            urdf,
            xacro_args=xacro_args,
            measured_frame=args.measured_frame,
            closures=_closure_types(args.closure),
            mjcf=mjcf,
            actuated=[j for j in (args.actuated or "").split(",") if j],
            locked=args.lock,
            root_link=args.root,
            # the values of joints the model holds; the reader takes those of the joints it keeps
            hold=dict(getattr(args, "hold", [])),
            limits=_cli_limits(args),
            start=_cli_start(args),
            loops=args.loops,
        )
    warned = set()
    for w in caught:
        if issubclass(w.category, PrruWarning):
            warned.add(str(w.message))
            print(f"prru-pin: warning: {w.message}", file=sys.stderr)
        else:  # not the loader's: shown as Python would have
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    for note in clm.notes:
        if f"{clm.source}: {note}" not in warned:  # a warning already said it
            print(f"prru-pin: note: {note}", file=sys.stderr)
    return _repaired(args, clm)


def _repaired(args, clm: ClosedLoopModel) -> ClosedLoopModel:
    """The model, its geometry repaired when ``--repair-geometry`` is given (the table as notes)."""
    if not getattr(args, "repair_geometry", False):
        return clm
    from ..repair import repair_geometry  # only --repair-geometry needs it

    fix = repair_geometry(clm)
    for line in fix.notes():
        print(f"prru-pin: note: {line}", file=sys.stderr)
    return fix.model


def _cli_limits(args) -> dict[str, tuple[float, float]]:
    """``--limit JOINT=LO,HI`` (repeatable) as a mapping; each joint once."""
    pairs = getattr(args, "limit", [])
    limits = dict(pairs)
    if len(limits) != len(pairs):
        names = [n for n, _ in pairs]
        twice = sorted({n for n in names if names.count(n) > 1})
        raise InvalidValueError("--limit", twice, "each joint limited once")
    return limits


def _cli_start(args) -> dict[str, float]:
    """``--start JOINT=VALUE,...`` (repeatable) as a mapping; each joint once."""
    pairs = [pair for group in getattr(args, "start", []) for pair in group]
    start = dict(pairs)
    if len(start) != len(pairs):
        names = [n for n, _ in pairs]
        twice = sorted({n for n in names if names.count(n) > 1})
        raise InvalidValueError("--start", twice, "each joint started once")
    return start


def _closure_types(values: list[str]) -> dict[str, str] | None:
    """``--closure NAME=TYPE`` (repeatable) as a mapping; None when not given."""
    types: dict[str, str] = {}
    for value in values:
        name, sep, kind = value.partition("=")
        if not (sep and name and kind):
            raise InvalidValueError("--closure", value, "NAME=TYPE, e.g. knee=3d")
        if name in types:
            raise InvalidValueError("--closure", value, f"one type per closure ({name!r} twice)")
        types[name] = kind
    return types or None


def model_inputs(args, clm: ClosedLoopModel) -> list[str | None]:
    """The files a model was read from (no output may replace them)."""
    source = clm.source if Path(clm.source).is_file() else None
    return [args.urdf, args.params, source]


def read_file(path: str, clm: ClosedLoopModel, args=None) -> Measurements:
    """``read_measurements`` of a regular file (a FIFO would block the reader for ever), with the
    command's ``--units``, ``--angles``, ``--orientation`` and ``--hold``; the reader's notes and
    warnings go to stderr, one line each (``prru-pin: note: ...``, ``prru-pin: warning: ...``).

    ``read_measurements`` refuses coordinates beyond a plausible range (values such as 1e308
    overflow the registration's least squares); any numerical failure left ends in one line too
    (``main`` catches ``ValueError``).
    """
    check_input_files({"measurement file": path})
    options: dict[str, Any] = {}
    if args is not None:
        hold = dict(args.hold)
        if len(hold) != len(args.hold):
            names = [n for n, _ in args.hold]
            twice = sorted({n for n in names if names.count(n) > 1})
            raise InvalidValueError("--hold", twice, "each joint held once")
        options = {"units": args.units, "hold": hold or None, "angles": args.angles}
        options["orientation"] = args.orientation
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PrruWarning)
        meas = read_measurements(path, clm, **options)
    warned = set()
    for w in caught:
        if issubclass(w.category, PrruWarning):
            warned.add(str(w.message))
        else:  # not the reader's: shown as Python would have
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    for note in meas.notes:
        line = f"{meas.source}: {note}"
        print(f"prru-pin: {'warning' if line in warned else 'note'}: {line}", file=sys.stderr)
    return meas


def check_reflector(args, kind: MeasurementKind) -> None:
    """Refuse ``--reflector`` with a kind that measures no point (a pose): it would do nothing."""
    if args.reflector and not kind.takes_reflector:
        points = [k for k in measurement_kinds() if measurement_kind(k).takes_reflector]
        raise InvalidValueError(
            "--reflector",
            args.reflector,
            f"left out with {kind.name} measurements, which measure no point (--reflector is "
            f"the point of {', '.join(points)} measurements)",
        )


def reflector_arg(args) -> np.ndarray | None:
    """``--reflector`` given k times: None, a (3,) point, or a (k, 3) nest [m]."""
    if not args.reflector:
        return None
    points = np.array(args.reflector, dtype=float)
    return points[0] if len(points) == 1 else points
