"""Measurement files (CSV) and URDF export of a nominal or calibrated model.

Measurement CSV: a header row of named columns, then one data row per measurement. Column order
is free and other columns (timestamps, passive joints, labels, ...) are ignored.

- the actuator positions [m or rad], named one of two ways (not both in one header):

  - ``q1`` .. ``q{n_act}``, in the order of ``ClosedLoopModel.actuated_joints``; all of them;
  - the URDF names of the actuated joints (``limb1_p``, ...), in any order, as ROS exports and
    FIGAROH's files have them; an actuated joint the file does not list is *held*: its actuator
    column is one value on every row (``hold=``, default 0), recorded in ``Measurements.held``;

- the columns of one measurement kind (:mod:`prru_pin.measures`), in the device frame: ``x, y, z``
  [m] for one point (``position``); ``x, y, z, qx, qy, qz, qw`` for a pose (unit quaternion,
  scalar last). The kind is the registered one whose columns are all present (the most columns
  wins); a kind whose columns are only partly present is refused.

Lengths are in metres, or in millimetres with ``units="mm"`` (the kind's length columns and the
prismatic actuators are scaled; revolute actuators stay in rad). The file is read as a stream,
row by row, with a size limit (``max_bytes``) and a line-length limit (2**20 characters).

URDF export: the model's URDF text is the template; every ``<joint>``'s ``<origin>`` is rewritten
from the Pinocchio model (so a calibrated model is exported with its identified geometry), every
other element (limits, axes, transmissions, ``<loop_closure>``, ``<measured_frame>``, comments) is
kept.

Every writer writes atomically (a temporary file in the target folder, then ``os.replace``) and
refuses to overwrite an existing file unless ``force=True``.
"""

from __future__ import annotations

import array
import csv
import io
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Generator, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ._json import to_json
from .exceptions import (
    InvalidValueError,
    MeasurementError,
    UnknownNameError,
    UrdfError,
)
from .measures import (
    MeasurementKind,
    Measurements,
    detect_kind,
    kinds_description,
    measurement_kind,
    measurement_kinds,
    missing_columns,
)
from .model import ClosedLoopModel
from .outputs import write_outputs

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer

_ACTUATOR_COLUMN = re.compile(r"q(\d+)")
# A link's Pinocchio frame that is offset from its parent joint by more than this [m, rad] cannot
# be written: in a URDF, a link's frame is its parent joint's frame.
_FRAME_TOL = 1e-14
# The exported URDF must rebuild the model's placements to this [m, rad] (repr precision gives
# about 1e-16; rpy near pitch = +-pi/2 loses some digits).
_EXPORT_TOL = 1e-9

#: Largest measurement file :func:`read_measurements` reads by default [bytes] (512 MiB, about
#: 6 million pose rows): a bigger file is almost surely not a measurement file.
DEFAULT_MAX_BYTES = 512 * 2**20
# Longest line accepted [characters, line terminator not counted]. A pose row is about 200
# characters; a longer line is a file that is not line-oriented CSV (or has lost its newlines).
# Lines are read with readline(limit), so an endless line costs at most this much memory.
_MAX_LINE = 1 << 20
# Units of the lengths in a file -> factor to metres.
_UNITS = {"m": 1.0, "mm": 1e-3}
# Largest plausible |length| [m] of a measured coordinate: no laser tracker or camera measures a
# robot 100 m away, so a larger value is a file in other units (millimetres, most likely).
PLAUSIBLE_RANGE = 100.0
_MM_HINT = 'the file looks like millimetres: pass units="mm" (--units mm)'


def _where(k: int, line: int) -> str:
    return f"data row {k} (1-based, header not counted; file line {line})"


def _size(n: int) -> str:
    return f"{n} bytes" + (f" ({n / 2**20:.1f} MiB)" if n >= 2**20 else "")


class _CountingReader(io.RawIOBase):
    """A read-only binary file that counts the bytes read from it (``count``)."""

    def __init__(self, raw: io.RawIOBase) -> None:
        super().__init__()
        self._raw = raw
        self.count = 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: WriteableBuffer) -> int | None:
        n = self._raw.readinto(buffer)
        self.count += n or 0
        return n


def _lines(
    fh: io.TextIOWrapper, counter: _CountingReader, size: int, limit: int, source: str
) -> Iterator[str]:
    """The file's lines (terminators kept), each checked against ``_MAX_LINE``, the bytes read so
    far against ``limit`` (a file can grow after its size was read, or report a wrong size)."""
    number = 0
    while True:
        # readline(size) stops after size characters: an endless line is never held whole
        line = fh.readline(_MAX_LINE + 2)
        if counter.count > limit:
            raise MeasurementError(
                source,
                f"the file is larger than the limit max_bytes={_size(limit)}: {counter.count} "
                f"bytes read by file line {number + 1}, although it reported {size} bytes (it "
                "grows, or does not report its size); pass a larger max_bytes to read it",
            )
        if not line:
            return
        number += 1
        if len(line.rstrip("\r\n")) > _MAX_LINE:
            raise MeasurementError(
                source,
                f"file line {number} is longer than {_MAX_LINE} characters (the longest line "
                "accepted; a measurement row has a few hundred): not a line-oriented CSV file, "
                "or its newlines are lost",
            )
        yield line


def _rows(path: Path, source: str, max_bytes: int) -> Generator[tuple[int, list[str]], None, None]:
    """Non-blank CSV rows with their file line numbers, read as a stream."""
    reader = None
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise MeasurementError(
                source,
                f"the file has {_size(size)}, more than the limit max_bytes={_size(max_bytes)}; "
                "pass a larger max_bytes to read it",
            )
        # mode "rb": the file is only ever read; utf-8-sig drops a spreadsheet's byte-order mark
        with open(path, "rb", buffering=0) as raw:
            counter = _CountingReader(raw)
            fh = io.TextIOWrapper(io.BufferedReader(counter), encoding="utf-8-sig", newline="")
            reader = csv.reader(_lines(fh, counter, size, max_bytes, source))
            for row in reader:
                if any(c.strip() for c in row):
                    yield reader.line_num, row
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        # decoding runs on chunks ahead of the csv reader: only a csv error has an exact line
        where = f" (file line {reader.line_num})" if isinstance(exc, csv.Error) and reader else ""
        raise MeasurementError(source, f"cannot read the file as UTF-8 CSV{where}: {exc}") from exc


def _header_index(header: list[str], source: str) -> dict[str, int]:
    """Column name -> position, refusing a name that appears twice."""
    index: dict[str, int] = {}
    for k, name in enumerate(c.strip() for c in header):
        if not name:
            continue
        if name in index:
            raise MeasurementError(
                source,
                f"column {name!r} appears twice in the header (columns {index[name] + 1} "
                f"and {k + 1}, 1-based)",
            )
        index[name] = k
    return index


def _unit(clm: ClosedLoopModel, joint: str) -> str:
    return "m" if clm.joint_kind(joint) == "prismatic" else "rad"


def _check_hold(hold: object, clm: ClosedLoopModel) -> dict[str, float]:
    """The held values by joint name, each a finite value within its joint's limits."""
    if hold is None:
        return {}
    if not isinstance(hold, Mapping):
        raise InvalidValueError(
            "hold", hold, "a mapping actuated joint name -> value [m or rad], or None"
        )
    limits = dict(zip(clm.actuated_joints, clm.actuator_limits.tolist(), strict=True))
    out: dict[str, float] = {}
    for name, value in hold.items():
        if name not in limits:
            raise UnknownNameError("actuated joint", name, clm.actuated_joints)
        lower, upper = limits[name]
        valid = (
            f"a finite value within the limits of actuated joint {name}, "
            f"[{lower!r}, {upper!r}] [{_unit(clm, name)}]"
        )
        number = isinstance(value, (int, float, np.integer, np.floating))
        if isinstance(value, bool) or not number or not lower <= float(value) <= upper:
            # NaN fails lower <= v <= upper too
            raise InvalidValueError(f"hold[{name!r}]", value, valid)
        out[name] = float(value)
    return out


def _actuator_columns(
    index: dict[str, int], clm: ClosedLoopModel, hold: dict[str, float], source: str
) -> tuple[list[tuple[str, int]], tuple[tuple[str, float], ...]]:
    """(column name, index in ``clm.actuated_joints``) of the actuator columns, in joint order,
    and the held joints. Numbered style (or no actuator column): all of q1..qn, some maybe
    absent from the file (the caller reports them). A column named as an actuated joint is read
    by its name, even when the name looks like ``q<k>``."""
    joints, n_act = clm.actuated_joints, len(clm.actuated_joints)
    numbered = []
    for name in index:
        match = _ACTUATOR_COLUMN.fullmatch(name)
        if match and name not in joints:
            if not 1 <= int(match.group(1)) <= n_act:
                raise MeasurementError(
                    source,
                    f"column {name!r} has no actuator: the model has {n_act} actuated joints "
                    f"(q1..q{n_act} = {', '.join(joints)})",
                )
            numbered.append(name)
    named = [j for j in joints if j in index]
    if named and numbered:
        raise MeasurementError(
            source,
            f"the header mixes numbered actuator columns ({', '.join(numbered)}) and URDF names "
            f"of actuated joints ({', '.join(named)}); name every actuator one way: "
            f"q1..q{n_act} (in the order {', '.join(joints)}) or the joint names",
        )
    if not named:
        if numbered and hold:
            raise MeasurementError(
                source,
                f"hold gives {', '.join(hold)}, but the file numbers its actuators q1..q{n_act}, "
                "which must all be present; hold applies to files that name the actuated "
                "joints by their URDF names and omit some",
            )
        return [(f"q{j + 1}", j) for j in range(n_act)], ()
    listed = [name for name in hold if name in index]
    if listed:
        raise MeasurementError(
            source,
            f"hold gives {', '.join(listed)}, which the file lists (column "
            f"{', '.join(str(index[n] + 1) for n in listed)}, 1-based): a joint is either "
            "read from the file or held; hold only the actuated joints the file does not list ("
            f"{', '.join(j for j in joints if j not in index) or 'none: it lists them all'})",
        )
    held = tuple((j, hold.get(j, 0.0)) for j in joints if j not in index)
    limits = dict(zip(joints, clm.actuator_limits.tolist(), strict=True))
    for name, value in held:
        lower, upper = limits[name]
        if not lower <= value <= upper:
            raise MeasurementError(
                source,
                f"actuated joint {name} is not in the file, so it is held, at {value!r} by "
                f"default, which is outside its limits [{lower!r}, {upper!r}]; give its value "
                f"with hold={{{name!r}: value}}",
            )
    return [(j, joints.index(j)) for j in named], held


@dataclass(frozen=True)
class _Layout:
    """What the used values of a data row are and where they are.

    Attributes:
        names: the used columns, the file's actuators first (in actuated-joint order), then the
            kind's columns.
        positions: their positions in a row (0-based).
        joints: for each actuator column, its index in ``clm.actuated_joints``.
        held: the held joints and their values [m or rad].
        kind: the measurement kind.
        scale: (len(names),) factor to SI units of each used column.
        lengths: indices into ``names`` of the kind's length columns.
        units: the unit of the file's lengths (a key of ``_UNITS``).
    """

    names: tuple[str, ...]
    positions: tuple[int, ...]
    joints: tuple[int, ...]
    held: tuple[tuple[str, float], ...]
    kind: MeasurementKind
    scale: np.ndarray
    lengths: tuple[int, ...]
    units: str


def _columns(
    header: list[str], clm: ClosedLoopModel, hold: dict[str, float], units: str, source: str
) -> _Layout:
    """The layout of the file's rows, from its header."""
    names = [c.strip() for c in header]
    index = _header_index(header, source)
    actuators, held = _actuator_columns(index, clm, hold, source)
    kind = detect_kind(list(index), source)
    missing = [c for c, _ in actuators if c not in index]
    if kind is None:
        missing += missing_columns(list(index))
    if missing or kind is None:
        hint = ""
        if len(names) == 1 and any(sep in names[0] for sep in ";\t|"):
            hint = "; the header is a single column: the file must be comma-separated"
        numbered = ", ".join(f"q{j}" for j in range(1, len(clm.actuated_joints) + 1))
        joints = ", ".join(clm.actuated_joints)
        raise MeasurementError(
            source,
            f"missing column(s) {', '.join(missing)}; the header has {names}; required: "
            f"{numbered} (actuators {joints} [m or rad]; the actuated joints may also be named "
            f"by their URDF names {joints}, in any order, the unlisted ones then held) "
            f"and the columns of one measurement kind ({kinds_description()}){hint}",
        )
    factor = _UNITS[units]
    scale = [factor if _unit(clm, clm.actuated_joints[j]) == "m" else 1.0 for _, j in actuators]
    scale += [factor if u == "m" else 1.0 for u in kind.column_units]
    n_file = len(actuators)
    return _Layout(
        names=tuple([c for c, _ in actuators] + list(kind.columns)),
        positions=tuple(index[c] for c in [c for c, _ in actuators] + list(kind.columns)),
        joints=tuple(j for _, j in actuators),
        held=held,
        kind=kind,
        scale=np.array(scale),
        lengths=tuple(n_file + k for k, u in enumerate(kind.column_units) if u == "m"),
        units=units,
    )


def _parse_row(
    row: list[str], layout: _Layout, n_fields: int, where: str, source: str
) -> np.ndarray:
    """The used values of one data row, in ``layout.names`` order, as floats (file units)."""
    if len(row) != n_fields:
        raise MeasurementError(source, f"{where} has {len(row)} fields; the header has {n_fields}")
    values = np.empty(len(layout.names))
    for k, (name, col) in enumerate(zip(layout.names, layout.positions, strict=True)):
        text = row[col].strip()
        if not text:
            raise MeasurementError(source, f"{where}, column {name!r}: the value is empty")
        try:
            value = float(text)
        except ValueError:
            raise MeasurementError(
                source, f"{where}, column {name!r}: {text!r} is not a number"
            ) from None
        if not math.isfinite(value):
            raise MeasurementError(
                source, f"{where}, column {name!r}: {text!r} is not finite (NaN or inf)"
            )
        values[k] = value
    return values


def _check_options(
    min_poses: object,
    quaternion_tol: object,
    n_parameters: object,
    units: object,
    max_bytes: object,
) -> None:
    if isinstance(min_poses, bool) or not isinstance(min_poses, (int, np.integer)) or min_poses < 1:
        raise InvalidValueError("min_poses", min_poses, "an integer >= 1")
    if not (isinstance(quaternion_tol, (int, float)) and 0 <= quaternion_tol < 1):
        raise InvalidValueError("quaternion_tol", quaternion_tol, "a number in [0, 1)")
    if n_parameters is not None and (
        isinstance(n_parameters, bool)
        or not isinstance(n_parameters, (int, np.integer))
        or n_parameters < 0
    ):
        raise InvalidValueError("n_parameters", n_parameters, "an integer >= 0 or None")
    if not isinstance(units, str) or units not in _UNITS:
        raise InvalidValueError(
            "units", units, f"one of {', '.join(map(repr, _UNITS))} (the unit of the lengths)"
        )
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, (int, np.integer)) or max_bytes < 1:
        raise InvalidValueError("max_bytes", max_bytes, "an integer >= 1 [bytes]")


def _check_values(
    v: np.ndarray, raw: np.ndarray, layout: _Layout, clm: ClosedLoopModel, where: str, source: str
) -> None:
    """Actuators within their limits (with a hint for a file in mm), lengths plausible."""
    limits, in_mm, mm = clm.actuator_limits, layout.units == "mm", _UNITS["mm"]
    for k, j in enumerate(layout.joints):
        (lower, upper), value = limits[j].tolist(), float(v[k])
        if lower <= value <= upper:
            continue
        joint = clm.actuated_joints[j]
        shown = repr(value)
        if layout.scale[k] != 1.0:
            shown += f" (the file's {float(raw[k])!r} mm)"
        message = (
            f"{where}, column {layout.names[k]!r} (actuator {joint}): {shown} is outside its "
            f"limits [{lower!r}, {upper!r}]"
        )
        if not in_mm and _unit(clm, joint) == "m" and lower <= value * mm <= upper:
            message += f"; {_MM_HINT}"
        raise MeasurementError(source, message)
    for k in layout.lengths:
        value = float(v[k])
        if abs(value) <= PLAUSIBLE_RANGE:
            continue
        message = (
            f"{where}, column {layout.names[k]!r}: {value!r} m is not a plausible measured "
            f"length (more than {PLAUSIBLE_RANGE!r} m from the device)"
        )
        if in_mm:
            message += f" even read as millimetres (the file's {float(raw[k])!r}); check its units"
        elif abs(value) * mm <= PLAUSIBLE_RANGE:
            message += f"; {_MM_HINT}"
        else:
            message += "; check the file's units"
        raise MeasurementError(source, message)


def _parse_data(
    rows: Iterator[tuple[int, list[str]]],
    layout: _Layout,
    n_fields: int,
    clm: ClosedLoopModel,
    quaternion_tol: float,
    source: str,
) -> np.ndarray:
    """(m, len(layout.names)) SI values of the data rows, validated row by row as they stream."""
    n_file = len(layout.joints)
    out = array.array("d")  # 8 bytes a value: no per-row object is kept
    seen: dict[bytes, tuple[int, int]] = {}
    k = 0
    for k, (line, row) in enumerate(rows, start=1):
        where = _where(k, line)
        raw = _parse_row(row, layout, n_fields, where, source)
        v = raw * layout.scale
        _check_values(v, raw, layout, clm, where, source)
        reading, problem = layout.kind.check_row(v[n_file:], quaternion_tol)
        if problem is not None:
            raise MeasurementError(source, f"{where}: {problem}")
        # a real repeat of one actuator setting differs by its measurement noise; identical
        # values in every used column are a row copied twice (+ 0.0: -0.0 equals 0.0)
        key = (v + 0.0).tobytes()
        if key in seen:
            first, first_line = seen[key]
            raise MeasurementError(
                source,
                f"data rows {first} and {k} (1-based, header not counted; file lines "
                f"{first_line} and {line}) are identical in every used column "
                f"({', '.join(layout.names)})",
            )
        seen[key] = (k, line)
        out.extend(v[:n_file].tolist())
        out.extend(np.asarray(reading, dtype=float).tolist())
    return np.frombuffer(out, dtype=float).reshape(k, len(layout.names))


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
            multiplied by 1e-3 before any check; revolute actuators are in rad either way.
        hold: actuated joint name -> value [m or rad, SI whatever ``units``] for the actuated
            joints a file with URDF-named actuator columns does not list; an unlisted joint
            without a value is held at 0.0. Only for such files; None: nothing given.
        max_bytes: largest file accepted [bytes], checked on its size and while reading.

    Returns:
        The measurements, SI units: ``actuators`` (m, n_act) [m or rad] in
        ``clm.actuated_joints`` order (a held joint's column is its held value),
        ``values`` (m, kind.width), ``kind`` from the columns, ``source`` the path, and ``held``
        ``((name, value), ...)`` the held joints in ``clm.actuated_joints`` order.

    Raises:
        MeasurementError: missing, unreadable, empty or too large (``max_bytes``) file, a line
            longer than 2**20 characters, no data rows, missing columns, actuators both numbered
            and named, only some of a kind's columns, a non-numeric, empty, NaN or inf value, a
            non-unit quaternion, an actuator outside its limits, a length beyond 100 m (with a
            hint when the file looks like millimetres), a ``hold`` of a joint the file lists (or
            of a numbered file), a held joint outside its limits, two identical rows, or too few
            rows. Row numbers in the messages count data rows from 1 (header not counted).
        InvalidValueError: bad ``min_poses``, ``quaternion_tol``, ``n_parameters``, ``units`` or
            ``max_bytes``; a ``hold`` value that is not finite or outside its joint's limits.
        UnknownNameError: a ``hold`` name that is not an actuated joint.
    """
    _check_options(min_poses, quaternion_tol, n_parameters, units, max_bytes)
    held_values = _check_hold(hold, clm)
    path = Path(path)
    source = str(path)
    if not path.exists():
        raise MeasurementError(source, "no such file")
    if not path.is_file():
        raise MeasurementError(source, "not a regular file")
    rows = _rows(path, source, int(max_bytes))
    try:
        first = next(rows, None)
        if first is None:
            raise MeasurementError(source, "the file is empty (no header row)")
        header = first[1]
        layout = _columns(header, clm, held_values, units, source)
        values = _parse_data(rows, layout, len(header), clm, quaternion_tol, source)
    finally:
        rows.close()
    if not len(values):
        raise MeasurementError(
            source, f"no data rows after the header {[c.strip() for c in header]}"
        )
    _check_count(len(values), layout.kind, min_poses, n_parameters, source)
    n_file = len(layout.joints)
    actuators = np.empty((len(values), len(clm.actuated_joints)))
    actuators[:, list(layout.joints)] = values[:, :n_file]
    for name, value in layout.held:
        actuators[:, clm.actuated_joints.index(name)] = value
    return Measurements(actuators, values[:, n_file:], layout.kind, source, layout.held)


def _check_count(
    m: int, kind: MeasurementKind, min_poses: int, n_parameters: int | None, source: str
) -> None:
    required, why = min_poses, f"at least {min_poses} poses are required (min_poses={min_poses})"
    if n_parameters is not None:
        needed = math.ceil(n_parameters / kind.dim)
        required = max(required, needed)
        why = (
            f"{n_parameters} parameters need at least {required} poses "
            f"({kind.dim} equations per {kind.name} measurement)"
        )
    if m < required:
        raise MeasurementError(source, f"the file has {m} data row(s); {why}")


def _format_float(value: float) -> str:
    """Shortest text that reads back as exactly ``value`` (repr); -0.0 is written 0.0."""
    return repr(float(value) + 0.0)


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
    cells = [[_format_float(v) for v in row] for row in np.hstack([meas.actuators, meas.values])]
    reserved = {c for k in measurement_kinds() for c in measurement_kind(k).columns}
    for name, values in (extra_columns or {}).items():
        if (
            not isinstance(name, str)
            or not name
            or name != name.strip()
            or name in reserved
            or (_ACTUATOR_COLUMN.fullmatch(name))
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
            row.append(_format_float(v) if numeric else str(v))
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
    return _atomic_write(path, measurements_csv(meas, extra_columns=extra_columns), force)


def _atomic_write(path: str | Path, text: str, force: bool) -> Path:
    """Write text through :func:`prru_pin.outputs.write_outputs` (one output): a temporary file
    beside ``path``, then a rename; never onto anything but a regular file.

    Returns:
        ``path`` as given.
    """
    write_outputs({path: text}, force=force)
    return Path(path)


def write_json(path: str | Path, obj: object, *, force: bool = False) -> Path:
    """Write a JSON document (indented, NaN written as null) atomically; see :func:`write_urdf`."""
    return _atomic_write(path, to_json(obj) + "\n", force)


def _parse_template(xml: str, source: str) -> tuple[list[str], ET.Element]:
    """Parse URDF text keeping comments: (comments before the root, root element)."""
    builder = ET.TreeBuilder(insert_comments=True)
    parser = ET.XMLPullParser(events=("start", "comment"), _parser=ET.XMLParser(target=builder))
    prolog: list[str] = []
    root: ET.Element | None = None
    try:
        parser.feed(xml)
        for event, element in parser.read_events():  # type: ignore[misc]  # typeshed: 2-tuples
            if not isinstance(element, ET.Element):  # start and comment events give elements
                continue
            if event == "start" and root is None:
                root = element
            elif event == "comment" and root is None:
                prolog.append(element.text or "")
        parser.close()
    except ET.ParseError as exc:
        raise UrdfError(source, f"malformed XML: {exc}") from exc
    if root is None or root.tag != "robot":
        raise UrdfError(source, "the URDF template has no <robot> root element")
    return prolog, root


def _body_frame(model: pin.Model, link: str | None, joint: str, source: str) -> pin.Frame:
    if link is None or not model.existFrame(link, pin.FrameType.BODY):
        raise UrdfError(
            source, f"joint {joint!r} names link {link!r}, which is not a link of the model"
        )
    return model.frames[model.getFrameId(link, pin.FrameType.BODY)]


def _origin_of(element: ET.Element, source: str) -> pin.SE3:
    """``parent_M_child`` of a URDF joint's ``<origin>`` (identity when absent)."""
    origin = element.find("origin")
    attrs = {} if origin is None else origin.attrib
    try:
        xyz = np.array([float(v) for v in attrs.get("xyz", "0 0 0").split()])
        rpy = np.array([float(v) for v in attrs.get("rpy", "0 0 0").split()])
    except ValueError as exc:
        raise UrdfError(source, f"joint {element.get('name')!r}: bad <origin> {attrs}") from exc
    if xyz.shape != (3,) or rpy.shape != (3,):
        raise UrdfError(source, f"joint {element.get('name')!r}: bad <origin> {attrs}")
    return pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz)


def _set_origin(element: ET.Element, parent_M_child: pin.SE3) -> None:
    origin = element.find("origin")
    if origin is None:
        origin = ET.SubElement(element, "origin")
    rpy = pin.rpy.matrixToRpy(parent_M_child.rotation)
    origin.set("rpy", " ".join(_format_float(v) for v in rpy))
    origin.set("xyz", " ".join(_format_float(v) for v in parent_M_child.translation))


def _joint_origins(clm: ClosedLoopModel, root: ET.Element) -> dict[str, pin.SE3]:
    """``parent_M_child`` of every URDF joint, from the Pinocchio model."""
    model, source = clm.model, clm.source
    origins: dict[str, pin.SE3] = {}
    children: set[str] = set()
    movable = []
    for element in root.findall("joint"):  # direct children: <transmission> has <joint> too
        name, jtype = str(element.get("name")), element.get("type")
        parent_el, child_el = element.find("parent"), element.find("child")
        parent = None if parent_el is None else parent_el.get("link")
        child = None if child_el is None else child_el.get("link")
        children.add(str(child))
        parent_frame = _body_frame(model, parent, name, source)
        child_frame = _body_frame(model, child, name, source)
        j_M_parent = parent_frame.placement
        if jtype == "fixed":
            # Pinocchio merged the fixed joint: both links are frames of one supporting joint
            if parent_frame.parentJoint != child_frame.parentJoint:
                raise UrdfError(
                    source,
                    f"fixed joint {name!r}: links {parent!r} and {child!r} hang from different "
                    "Pinocchio joints; the model was not built from this URDF",
                )
            origins[name] = j_M_parent.actInv(child_frame.placement)
            continue
        if not model.existJointName(name):
            raise UrdfError(
                source,
                f"URDF joint {name!r} ({jtype}) is not a joint of the Pinocchio model; "
                f"its joints: {', '.join(list(model.names)[1:])}",
            )
        jid = model.getJointId(name)
        movable.append(name)
        if model.parents[jid] != parent_frame.parentJoint:
            raise UrdfError(
                source,
                f"joint {name!r}: its parent link {parent!r} is not on its Pinocchio "
                "parent joint; the model was not built from this URDF",
            )
        offset = np.max(np.abs(child_frame.placement.homogeneous - np.eye(4)))
        if child_frame.parentJoint != jid or offset > _FRAME_TOL:
            raise UrdfError(
                source,
                f"link {child!r} is offset from its parent joint {name!r} (by up to {offset:.3g} "
                "in its placement) in the Pinocchio model; a URDF link frame is its parent "
                "joint's frame, so this model cannot be exported (perturb the joint placement "
                "instead of the link's frame)",
            )
        # Pinocchio: jointPlacements[J] = j_M_parent * origin_J
        origins[name] = j_M_parent.actInv(model.jointPlacements[jid])
    missing = sorted(set(list(model.names)[1:]) - set(movable))
    if missing:
        raise UrdfError(
            source,
            f"Pinocchio joints {', '.join(missing)} have no movable <joint> in the URDF "
            "template; the model was not built from it",
        )
    for link in root.findall("link"):
        name = str(link.get("name"))
        if name in children:
            continue
        frame = _body_frame(model, name, "(root)", source)
        offset = np.max(np.abs(frame.placement.homogeneous - np.eye(4)))
        if frame.parentJoint != 0 or offset > _FRAME_TOL:
            raise UrdfError(
                source,
                f"root link {name!r} is moved from the world origin (by up to "
                f"{offset:.3g}) in the Pinocchio model; a URDF cannot express that",
            )
    return origins


def _check_export(clm: ClosedLoopModel, xml: str) -> None:
    """Rebuild the model from the exported text and compare every placement with ``clm.model``."""
    model = clm.model
    try:
        rebuilt = pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as exc:
        raise UrdfError(clm.source, f"the exported URDF does not load in Pinocchio: {exc}") from exc
    worst, what = 0.0, ""
    for jid in range(1, model.njoints):
        other = rebuilt.getJointId(model.names[jid])
        diff = np.max(
            np.abs(
                model.jointPlacements[jid].homogeneous - rebuilt.jointPlacements[other].homogeneous
            )
        )
        if diff > worst:
            worst, what = diff, f"joint {model.names[jid]!r}"
    for frame in model.frames:
        if frame.type != pin.FrameType.BODY:
            continue
        other = rebuilt.frames[rebuilt.getFrameId(frame.name, pin.FrameType.BODY)]
        same_joint = model.names[frame.parentJoint] == rebuilt.names[other.parentJoint]
        diff = np.max(np.abs(frame.placement.homogeneous - other.placement.homogeneous))
        if not same_joint or diff > worst:
            worst, what = (math.inf if not same_joint else diff), f"link {frame.name!r}"
    if worst > _EXPORT_TOL:
        raise UrdfError(
            clm.source,
            f"the exported URDF rebuilds {what} with an error of {worst:.3g} "
            f"(tolerance {_EXPORT_TOL:g})",
        )


def _comment_text(text: str) -> str:
    # "--" may not appear inside an XML comment
    return text.replace("--", "- -")


def urdf_string(clm: ClosedLoopModel) -> str:
    """The URDF text of a (nominal or calibrated) model.

    ``clm.urdf_xml`` is the template: every ``<joint>``'s ``<origin xyz rpy>`` is rewritten so the
    URDF describes ``clm.model`` (joint placements and link frames, e.g. after
    :meth:`ErrorModel.apply`), to 17 significant digits; everything else is kept. The measured
    frame is declared with ``<measured_frame>`` when it differs from the template's.

    Args:
        clm: the model.

    Returns:
        The URDF text, with a comment saying prru_pin wrote it and whether it is calibrated
        (some origin differs from the template's by more than 1e-12 m or rad).

    Raises:
        UrdfError: ``clm.model`` has a link frame that a URDF cannot express (a link offset from
            its parent joint, a moved root link), or was not built from ``clm.urdf_xml``.
    """
    from . import __version__  # the package imports this module: read it at call time

    prolog, root = _parse_template(clm.urdf_xml, clm.source)
    origins = _joint_origins(clm, root)
    changed = []
    for element in root.findall("joint"):
        name = str(element.get("name"))
        template_M = _origin_of(element, clm.source)
        if not template_M.isApprox(origins[name], 1e-12):
            changed.append(name)
        _set_origin(element, origins[name])

    declared = root.find("measured_frame")
    declared_link = "platform" if declared is None else declared.get("link")
    if declared_link != clm.measured_frame:
        if declared is None:
            declared = ET.SubElement(root, "measured_frame")
        declared.set("link", clm.measured_frame)

    if changed:
        state = (
            f"calibrated model: {len(changed)} of {len(origins)} joint origins differ from the "
            f"template {clm.source}"
        )
    else:
        state = f"nominal model: joint origins as in the template {clm.source}"
    header = [
        f" Written by prru_pin {__version__}: {state}. Joint origins are computed from the "
        "Pinocchio model (repr precision); every other element is the template's. ",
    ]
    if prolog:
        header.append(" The template's leading comments follow. ")
    comments = "\n".join(f"<!--{_comment_text(c)}-->" for c in header + prolog)
    text = f'<?xml version="1.0" ?>\n{comments}\n{ET.tostring(root, encoding="unicode")}\n'
    _check_export(clm, text)
    return text


def write_urdf(clm: ClosedLoopModel, path: str | Path, *, force: bool = False) -> Path:
    """Write the URDF of a (nominal or calibrated) model; see :func:`urdf_string`.

    Args:
        clm: the model.
        path: the output file; its folder must exist.
        force: overwrite an existing file.

    Returns:
        The path written.

    Raises:
        OutputExistsError: the file exists and ``force`` is false.
        UrdfError: the model cannot be expressed as a URDF (see :func:`urdf_string`).
        InvalidValueError: a path that cannot be written.
    """
    return _atomic_write(path, urdf_string(clm), force)


__all__ = [
    "DEFAULT_MAX_BYTES",
    "PLAUSIBLE_RANGE",
    "read_measurements",
    "urdf_string",
    "write_json",
    "write_measurements",
    "write_urdf",
]
