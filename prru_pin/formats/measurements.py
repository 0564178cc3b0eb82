"""Measurement files (CSV), read and written.

Measurement CSV: a header row of named columns, then one data row per measurement. Column order
is free; the columns the reader does not use (timestamps, passive joints, labels, ...) are listed
in a note (``Measurements.notes``), never dropped silently.

- the actuator positions [m or rad], named one of two ways (not both in one header):

  - ``q1`` .. ``q{n_act}``, in the order of ``ClosedLoopModel.actuated_joints``; all of them;
  - the URDF names of the actuated joints (``limb1_p``, ...), in any order, as ROS exports and
    FIGAROH's files have them; an actuated joint the file does not list is *held*: its actuator
    column is one value on every row (``hold=``, default its home value, or the middle of its
    limits when the home is outside them), recorded in ``Measurements.held`` and a note; but a
    column that names no joint of the model and whose closest actuated joint
    (:func:`prru_pin.formats.reduction.close_matches`; an absent joint first among equals) is one
    the file does not list is a misspelt actuator column (``elbow`` for ``elbow_joint``): an error
    naming both, unless ``hold=`` gives that joint (its absence is then deliberate);

- the columns of one measurement kind (:mod:`prru_pin.measures`), in the device frame: ``x, y, z``
  [m] for one point (``position``); ``x, y, z, qx, qy, qz, qw`` for a pose (unit quaternion,
  scalar last); ``x1, y1, z1 .. xk, yk, zk`` for a set of k markers (``reflectors``, their points
  in the measured frame unknown). The kind is the registered one whose columns are all present
  (the most columns wins); a kind whose columns are only partly present is refused.
- a pose's orientation in the other conventions tools write, converted to the quaternion as it is
  read (``orientation=``; by default from the header): roll-pitch-yaw ``phix, phiy, phiz``
  (FIGAROH) or ``roll, pitch, yaw``, as ``pinocchio.rpy``: ``R = Rz(yaw) Ry(pitch) Rx(roll)``;
  a rotation vector ``rvx, rvy, rvz`` (``R = exp3(v)``); ``rx, ry, rz`` as either, with
  ``orientation`` saying which; a quaternion scalar first (``orientation="wxyz"``: the four
  quaternion columns in file order are ``w, x, y, z``). Position and orientation may carry one
  number suffix: ``x1, y1, z1, phix1, phiy1, phiz1`` is one pose.

Lengths are in metres, or in millimetres with ``units="mm"`` (the kind's length columns and the
prismatic actuators are scaled); angles in radians, or in degrees with ``angles="deg"`` (the
revolute actuators, roll-pitch-yaw and rotation-vector columns). An actuator reading beyond its
limit by at most the end-stop slack (:data:`LIMIT_SLACK_FRACTION` of its range, at most
:data:`LIMIT_SLACK`) is set to the limit with a warning; farther is an error. The file is read as
a stream, row by row, with a size limit (``max_bytes``) and a line-length limit (2**20
characters).

Every writer writes atomically (a temporary file in the target folder, then ``os.replace``) and
refuses to overwrite an existing file unless ``force=True``.
"""

from __future__ import annotations

import csv
import io
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..exceptions import InvalidValueError, MeasurementError, PrruWarning
from ..measures import Measurements, measurement_kind, measurement_kinds
from ..model import ClosedLoopModel
from ._csv_columns import (
    ACTUATOR_COLUMN,
    ORIENTATIONS,
    check_hold,
    check_options,
    column_layout,
    loader_held,
    read_notes,
)
from ._csv_stream import csv_rows, regular_file
from ._csv_values import (
    LIMIT_SLACK,
    LIMIT_SLACK_FRACTION,
    PLAUSIBLE_RANGE,
    RIGID_BODY_STD,
    SAME_MARKER_TOL,
    check_count,
    check_ranges,
    marker_set,
    moving_locked_joints,
    parse_data,
)
from ._files import atomic_write, format_float, write_json
from .reduction import REASON_LOCKED

# prru_pin.formats.measurements, this module's old path, also named the URDF writers
from .urdf import urdf_string, write_urdf

#: Largest measurement file :func:`read_measurements` reads by default [bytes] (512 MiB, about
#: 6 million pose rows): a bigger file is almost surely not a measurement file.
DEFAULT_MAX_BYTES = 512 * 2**20


def read_measurements(
    path: str | Path,
    clm: ClosedLoopModel,
    *,
    min_poses: int = 1,
    quaternion_tol: float = 1e-6,
    n_parameters: int | None = None,
    units: str = "m",
    hold: Mapping[str, float] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    orientation: str | None = None,
    angles: str = "rad",
) -> Measurements:
    """Read and validate a measurement CSV file (opened read-only, read as a stream).

    Args:
        path: the CSV file (format: module docstring).
        clm: the model; gives the names, number, order, kinds and limits of the actuators.
        min_poses: fewest data rows accepted.
        quaternion_tol: largest accepted ``| |q| - 1 |`` of a quaternion; within it, the
            quaternion is normalised.
        n_parameters: number of parameters the measurements will identify, or None; raises the
            required row count to ``ceil(n_parameters / e)`` (``e`` = the kind's residual rows per
            measurement) and explains the requirement in the error message.
        units: unit of the file's lengths, ``"m"`` or ``"mm"``. With ``"mm"`` the kind's length
            columns (``MeasurementKind.column_units`` ``"m"``) and the prismatic actuators are
            multiplied by 1e-3 before any check.
        hold: actuated joint name -> value [m or rad, SI whatever ``units``] for the actuated
            joints a file with URDF-named actuator columns does not list; an unlisted joint
            without a value is held at its home value (``clm.q_home``) when within its limits,
            else at the middle of its limits, with a note. Only for such files; None: nothing
            given. A joint the model's loader held (``clm.held_joints``) is accepted and left
            out (the loader applied its value; a different value is noted, not applied).
        max_bytes: largest file accepted [bytes], checked on its size and while reading.
        orientation: the convention of a pose's orientation columns (:data:`ORIENTATIONS`;
            module docstring); None: from the header. ``"rpy"`` is
            :func:`pinocchio.rpy.rpyToMatrix`, ``R = Rz(yaw) Ry(pitch) Rx(roll)``; ``rx, ry,
            rz`` columns need it given (roll-pitch-yaw or a UR controller's rotation vector).
        angles: unit of the file's angles, ``"rad"`` or ``"deg"``: the revolute actuators and
            the roll-pitch-yaw and rotation-vector columns (``"deg"``: multiplied by pi/180).

    Returns:
        The measurements, SI units: ``actuators`` (m, n_act) [m or rad] in
        ``clm.actuated_joints`` order (a held joint's column is its held value),
        ``values`` (m, kind.width), ``kind`` from the columns, ``source`` the path, ``held``
        ``((name, value), ...)`` the held joints in ``clm.actuated_joints`` order, and
        ``notes``, one line each: the columns not used, the held joints, the orientation
        convention read, and the warnings (also issued as :class:`PrruWarning`): readings
        beyond a limit by less than the end-stop slack (:data:`LIMIT_SLACK_FRACTION` of the
        range, at most :data:`LIMIT_SLACK`) set to the limit, with the worst excess; markers
        of a set repeating another on every row (to :data:`SAME_MARKER_TOL`), dropped; and the
        note of a rigid-body export (inter-marker distances steadier than
        :data:`RIGID_BODY_STD`). A marker set (``x1, y1, z1 .. zk``) is read as
        ``ReflectorsMeasurement(count=k)``: no points, to be identified or given.

    Raises:
        MeasurementError: missing, unreadable, empty or too large (``max_bytes``) file, a line
            longer than 2**20 characters, no data rows, missing columns, a misspelt actuator
            column (module docstring), actuators both numbered
            and named, only some of a kind's (or an orientation's) columns, several orientation
            sets, ``rx, ry, rz`` without ``orientation``, a non-numeric, empty, NaN or inf
            value, a non-unit quaternion, an actuator outside its limits by more than the slack
            (with a hint when the file looks like millimetres or degrees: the whole file fits
            in them and the numbers are off by more than the joint's range), a length beyond
            100 m (with both readings when the file looks like millimetres), a ``hold`` of a
            joint the file lists (or of a numbered file), two identical rows, or too few rows.
            Row numbers in the messages count data rows from 1 (header not counted).
        InvalidValueError: bad ``min_poses``, ``quaternion_tol``, ``n_parameters``, ``units``,
            ``angles``, ``orientation`` or ``max_bytes``; a ``hold`` value that is not finite or
            outside its joint's limits.
        UnknownNameError: a ``hold`` name that is not an actuated joint.
    """
    check_options(min_poses, quaternion_tol, n_parameters, units, max_bytes, orientation, angles)
    held_values, hold_notes = check_hold(hold, clm)
    path, source = regular_file(path)
    rows = csv_rows(path, source, int(max_bytes))
    try:
        first = next(rows, None)
        if first is None:
            raise MeasurementError(source, "the file is empty (no header row)")
        header = first[1]
        layout = column_layout(header, clm, held_values, units, angles, orientation, source)
        locked = {n for n, (_, why) in loader_held(clm).items() if why == REASON_LOCKED}
        watched = {c.strip(): k for k, c in enumerate(header) if c.strip() in locked}
        values, lines, spans = parse_data(
            rows, layout, len(header), quaternion_tol, source, watched
        )
    finally:
        rows.close()
    if not len(values):
        raise MeasurementError(
            source, f"no data rows after the header {[c.strip() for c in header]}"
        )
    moving = moving_locked_joints(spans, clm, source)
    return _measurements(
        values, lines, header, layout, clm, hold_notes + moving, min_poses, n_parameters, source
    )


def _measurements(
    values, lines, header, layout, clm, hold_notes, min_poses, n_parameters, source
) -> Measurements:
    """The parsed rows checked (ranges, marker sets, count) and turned into measurements."""
    values, warned = check_ranges(values, lines, layout, clm, source)
    n_file = len(layout.joints)
    values, kind, repeated, rigid = marker_set(values, n_file, layout.kind)
    check_count(len(values), kind, min_poses, n_parameters, source)
    actuators = np.empty((len(values), len(clm.actuated_joints)))
    actuators[:, list(layout.joints)] = values[:, :n_file]
    for name, value, _ in layout.held:
        actuators[:, clm.actuated_joints.index(name)] = value
    for text in warned + repeated:
        warnings.warn(PrruWarning(f"{source}: {text}"), stacklevel=3)
    notes = hold_notes + read_notes(header, layout, clm) + warned + repeated + rigid
    held = tuple((name, value) for name, value, _ in layout.held)
    return Measurements(actuators, values[:, n_file:], kind, source, held, tuple(notes))


def measurements_csv(
    meas: Measurements, *, extra_columns: dict[str, np.ndarray] | None = None
) -> str:
    """The CSV text of measurements, in the format :func:`read_measurements` reads, exactly.

    Args:
        meas: the measurements.
        extra_columns: more columns, after the standard ones: name -> (m,) values (numbers are
            written with full precision, other values with ``str``). Names must not be standard
            column names (``q<k>`` or a measurement kind's columns).

    Raises:
        InvalidValueError: a bad extra column.
    """
    if not isinstance(meas, Measurements):
        raise InvalidValueError("meas", type(meas).__name__, "a Measurements instance")
    header = [f"q{i}" for i in range(1, meas.n_actuators + 1)] + list(meas.kind.columns)
    cells = [[format_float(v) for v in row] for row in np.hstack([meas.actuators, meas.values])]
    reserved = {c for k in measurement_kinds() for c in measurement_kind(k).columns}
    for name, values in (extra_columns or {}).items():
        if (
            not isinstance(name, str)
            or not name
            or name != name.strip()
            or name in reserved
            or (ACTUATOR_COLUMN.fullmatch(name))
        ):
            raise InvalidValueError(
                "extra column name",
                name,
                "a non-empty name without surrounding spaces, not q<k> nor a measurement "
                f"column ({', '.join(sorted(reserved))})",
            )
        col = np.asarray(values)
        if col.shape != (meas.n,):
            raise InvalidValueError(
                f"extra column {name!r}", f"shape {col.shape}", f"({meas.n},) values, one per row"
            )
        numeric = np.issubdtype(col.dtype, np.number) or col.dtype == bool
        for row, v in zip(cells, col.tolist(), strict=True):
            row.append(format_float(v) if numeric else str(v))
        header.append(name)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(cells)
    return buffer.getvalue()


def write_measurements(
    path: str | Path,
    meas: Measurements,
    *,
    force: bool = False,
    extra_columns: dict[str, np.ndarray] | None = None,
) -> Path:
    """Write measurements as CSV (:func:`measurements_csv`), atomically.

    Args:
        path: the output file; its folder must exist.
        meas: the measurements.
        force: overwrite an existing (regular) file.
        extra_columns: see :func:`measurements_csv`.

    Returns:
        The path written.

    Raises:
        OutputExistsError: the file exists and ``force`` is false.
        OutputPathError: a path that is not a regular file (a device, a folder), or in no
            writable folder.
        InvalidValueError: a bad extra column.
    """
    return atomic_write(path, measurements_csv(meas, extra_columns=extra_columns), force)


__all__ = [
    "DEFAULT_MAX_BYTES",
    "LIMIT_SLACK",
    "LIMIT_SLACK_FRACTION",
    "ORIENTATIONS",
    "PLAUSIBLE_RANGE",
    "RIGID_BODY_STD",
    "SAME_MARKER_TOL",
    "measurements_csv",
    "read_measurements",
    "urdf_string",
    "write_json",
    "write_measurements",
    "write_urdf",
]
