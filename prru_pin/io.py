"""Measurement files (CSV) and URDF export of a nominal or calibrated model.

Measurement CSV: a header row of named columns, then one data row per measured pose. Column order
is free and other columns are ignored.

- ``q1`` .. ``q{n_act}``: actuator positions [m or rad], in the order of
  ``ClosedLoopModel.actuated_joints``;
- ``x``, ``y``, ``z``: measured position of the measured frame (or reflector) [m], device frame;
- optionally all four of ``qx``, ``qy``, ``qz``, ``qw``: measured orientation as a unit quaternion
  (scalar last), device frame. Without them the file holds position measurements.

URDF export: the model's URDF text is the template; every ``<joint>``'s ``<origin>`` is rewritten
from the Pinocchio model (so a calibrated model is exported with its identified geometry), every
other element (limits, axes, transmissions, ``<loop_closure>``, ``<measured_frame>``, comments) is
kept.

Every writer writes atomically (a temporary file in the target folder, then ``os.replace``) and
refuses to overwrite an existing file unless ``force=True``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import uuid
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import InvalidValueError, MeasurementError, OutputExistsError, UrdfError
from .model import ClosedLoopModel

#: Position columns of a measurement file [m].
POSITION_COLUMNS = ("x", "y", "z")
#: Quaternion columns of a measurement file (unit quaternion, scalar last).
QUATERNION_COLUMNS = ("qx", "qy", "qz", "qw")
_ACTUATOR_COLUMN = re.compile(r"q(\d+)")
# A quaternion within this many units of 1 in its norm is left as read: normalising it again
# could change its last bits, and write -> read must return the exact values written.
_UNIT_SLACK = 8 * np.finfo(float).eps
# A link's Pinocchio frame that is offset from its parent joint by more than this [m, rad] cannot
# be written: in a URDF, a link's frame is its parent joint's frame.
_FRAME_TOL = 1e-14
# The exported URDF must rebuild the model's placements to this [m, rad] (repr precision gives
# about 1e-16; rpy near pitch = +-pi/2 loses some digits).
_EXPORT_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class Measurements:
    """Measured poses or positions of the measured frame, with the actuator positions.

    The arrays are copied to float arrays and made read-only. ``eq=False``: two instances compare
    by identity (an element-wise array comparison has no single truth value).

    Attributes:
        actuators: (m, n_act) [m or rad] actuator positions, in ``clm.actuated_joints`` order.
        positions: (m, 3) [m] measured positions, device frame.
        quaternions: (m, 4) unit quaternions ``x, y, z, w`` (device frame), or None for position
            measurements.
        source: where the measurements come from (a file path, or ``"<array>"``).

    Raises:
        MeasurementError: arrays of inconsistent shapes, no rows, or non-finite values.
    """

    actuators: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray | None
    source: str = "<array>"

    def __post_init__(self) -> None:
        src = str(self.source)
        act = _matrix(self.actuators, "actuators", None, None, src)
        m = act.shape[0]
        pos = _matrix(self.positions, "positions", m, 3, src)
        quat = (
            None
            if self.quaternions is None
            else _matrix(self.quaternions, "quaternions", m, 4, src)
        )
        # frozen dataclass: object.__setattr__ is the documented way to normalise fields
        object.__setattr__(self, "source", src)
        object.__setattr__(self, "actuators", act)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "quaternions", quat)

    @property
    def measure(self) -> str:
        """``"pose"`` if orientations were measured, else ``"position"``."""
        return "pose" if self.quaternions is not None else "position"

    @property
    def n(self) -> int:
        """Number of measurements (rows)."""
        return self.actuators.shape[0]

    @property
    def n_actuators(self) -> int:
        """Number of actuators per row."""
        return self.actuators.shape[1]

    def subset(self, idx: int | slice | Sequence[int] | np.ndarray) -> Measurements:
        """The measurements of some rows (same source).

        Args:
            idx: row indices (0-based), a slice, or an (m,) boolean mask.

        Returns:
            A new Measurements with the selected rows, in the order given.

        Raises:
            InvalidValueError: indices out of range, a mask of the wrong length, or no row selected.
        """
        valid = (
            f"row indices in [0, {self.n}) or a boolean mask of {self.n} values, selecting >= 1 row"
        )
        try:
            rows = np.atleast_1d(np.arange(self.n)[idx])
        except (IndexError, TypeError, ValueError) as exc:
            raise InvalidValueError("idx", idx, valid) from exc
        if rows.size == 0:
            raise InvalidValueError("idx", idx, valid)
        quat = None if self.quaternions is None else self.quaternions[rows]
        return Measurements(self.actuators[rows], self.positions[rows], quat, self.source)

    def poses(self) -> list[pin.SE3]:
        """The measured poses ``device_M_measured`` (pose measurements only).

        Returns:
            m poses, position [m] and orientation of the measured frame in the device frame.

        Raises:
            MeasurementError: position-only measurements (no quaternion columns).
        """
        if self.quaternions is None:
            raise MeasurementError(
                self.source,
                "position-only measurements have no orientation; poses() needs the quaternion "
                f"columns {', '.join(QUATERNION_COLUMNS)}",
            )
        xyzquat = np.hstack([self.positions, self.quaternions])
        return [pin.XYZQUATToSE3(row) for row in xyzquat]


def _matrix(value, name: str, rows: int | None, cols: int | None, source: str) -> np.ndarray:
    """A read-only float copy of a 2-D array of the given shape (None: any, >= 1), all finite."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MeasurementError(source, f"{name} is not a numeric array: {exc}") from exc
    want = f"({'m' if rows is None else rows}, {'k' if cols is None else cols})"
    if (
        arr.ndim != 2
        or arr.shape[0] == 0
        or arr.shape[1] == 0
        or (rows is not None and arr.shape[0] != rows)
        or (cols is not None and arr.shape[1] != cols)
    ):
        raise MeasurementError(source, f"{name} has shape {arr.shape}; expected {want}, non-empty")
    if not np.isfinite(arr).all():
        r, c = np.argwhere(~np.isfinite(arr))[0]
        raise MeasurementError(source, f"{name}[{r}, {c}] = {float(arr[r, c])!r} is not finite")
    arr.setflags(write=False)
    return arr


def _where(k: int, line: int) -> str:
    return f"data row {k} (1-based, header not counted; file line {line})"


def _read_rows(path: Path, source: str) -> list[tuple[int, list[str]]]:
    """Non-blank CSV rows with their file line numbers."""
    try:
        # mode "r": the file is only ever read; utf-8-sig drops a spreadsheet's byte-order mark
        with open(path, encoding="utf-8-sig", newline="") as fh:
            reader = csv.reader(fh)
            return [(reader.line_num, row) for row in reader if any(c.strip() for c in row)]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise MeasurementError(source, f"cannot read the file as UTF-8 CSV: {exc}") from exc


def _column_index(header: list[str], clm: ClosedLoopModel, source: str) -> dict[str, int]:
    """Map of used column names to their position; validates the header."""
    names = [c.strip() for c in header]
    index: dict[str, int] = {}
    for k, name in enumerate(names):
        if not name:
            continue
        if name in index:
            raise MeasurementError(
                source,
                f"column {name!r} appears twice in the header (columns {index[name] + 1} "
                f"and {k + 1}, 1-based)",
            )
        index[name] = k
    n_act = len(clm.actuated_joints)
    for name in index:
        match = _ACTUATOR_COLUMN.fullmatch(name)
        if match and not 1 <= int(match.group(1)) <= n_act:
            raise MeasurementError(
                source,
                f"column {name!r} has no actuator: the model has {n_act} actuated joints "
                f"(q1..q{n_act} = {', '.join(clm.actuated_joints)})",
            )
    required = [f"q{i}" for i in range(1, n_act + 1)] + list(POSITION_COLUMNS)
    missing = [c for c in required if c not in index]
    if missing:
        hint = ""
        if len(names) == 1 and any(sep in names[0] for sep in ";\t|"):
            hint = "; the header is a single column: the file must be comma-separated"
        raise MeasurementError(
            source,
            f"missing column(s) {', '.join(missing)}; the header has {names}; required: "
            f"{', '.join(required)} (q1..q{n_act}: actuators {', '.join(clm.actuated_joints)} "
            f"[m or rad]; x, y, z [m]), optional: all of {', '.join(QUATERNION_COLUMNS)}{hint}",
        )
    quat = [c for c in QUATERNION_COLUMNS if c in index]
    if 0 < len(quat) < len(QUATERNION_COLUMNS):
        absent = [c for c in QUATERNION_COLUMNS if c not in index]
        raise MeasurementError(
            source,
            f"only some quaternion columns: has {', '.join(quat)}, missing {', '.join(absent)}; "
            f"give all of {', '.join(QUATERNION_COLUMNS)} (pose measurements) or none (positions)",
        )
    return {c: index[c] for c in required + quat}


def _parse_row(
    row: list[str], columns: dict[str, int], n_fields: int, where: str, source: str
) -> np.ndarray:
    """The used values of one data row, in ``columns`` order, as floats."""
    if len(row) != n_fields:
        raise MeasurementError(source, f"{where} has {len(row)} fields; the header has {n_fields}")
    values = np.empty(len(columns))
    for k, (name, col) in enumerate(columns.items()):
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


def read_measurements(
    path: str | Path,
    clm: ClosedLoopModel,
    *,
    min_poses: int = 1,
    quaternion_tol: float = 1e-6,
    n_parameters: int | None = None,
) -> Measurements:
    """Read and validate a measurement CSV file (the file is opened read-only).

    Args:
        path: the CSV file (format: module docstring).
        clm: the model; gives the number, order and limits of the actuators.
        min_poses: fewest data rows accepted.
        quaternion_tol: largest accepted ``| |q| - 1 |`` of a quaternion; within it, the
            quaternion is normalised.
        n_parameters: number of parameters the measurements will identify, or None; raises the
            required row count to ``ceil(n_parameters / e)`` (``e`` = 6 equations per pose, 3 per
            position) and explains the requirement in the error message.

    Returns:
        The measurements, ``source`` the path; quaternions present iff the file has them.

    Raises:
        MeasurementError: missing, unreadable or empty file, no data rows, missing columns, only
            some quaternion columns, a non-numeric, empty, NaN or inf value, a non-unit quaternion,
            an actuator outside its limits, two identical rows, or too few rows. Row numbers in the
            messages count data rows from 1 (header not counted).
        InvalidValueError: bad ``min_poses``, ``quaternion_tol`` or ``n_parameters``.
    """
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
    path = Path(path)
    source = str(path)
    if not path.exists():
        raise MeasurementError(source, "no such file")
    if not path.is_file():
        raise MeasurementError(source, "not a regular file")

    rows = _read_rows(path, source)
    if not rows:
        raise MeasurementError(source, "the file is empty (no header row)")
    (_, header), data = rows[0], rows[1:]
    columns = _column_index(header, clm, source)
    if not data:
        raise MeasurementError(
            source, f"no data rows after the header {[c.strip() for c in header]}"
        )

    n_act = len(clm.actuated_joints)
    has_quat = len(columns) == n_act + 3 + 4
    limits = clm.actuator_limits
    values = np.empty((len(data), len(columns)))
    seen: dict[tuple[float, ...], int] = {}
    for k, (line, row) in enumerate(data, start=1):
        where = _where(k, line)
        v = _parse_row(row, columns, len(header), where, source)
        for j, (lower, upper) in enumerate(limits.tolist()):
            value = float(v[j])
            if not lower <= value <= upper:
                raise MeasurementError(
                    source,
                    f"{where}, column 'q{j + 1}' (actuator {clm.actuated_joints[j]}): "
                    f"{value!r} is outside its limits [{lower!r}, {upper!r}]",
                )
        if has_quat:
            quat = v[n_act + 3 :]
            norm = float(np.linalg.norm(quat))
            if abs(norm - 1.0) > quaternion_tol:
                raise MeasurementError(
                    source,
                    f"{where}: quaternion (qx, qy, qz, qw) = {tuple(quat.tolist())} has norm "
                    f"{norm!r}; expected a unit quaternion (| norm - 1 | <= {quaternion_tol:g})",
                )
        # a real repeat of one actuator setting differs by its measurement noise; identical
        # values in every used column are a row copied twice
        key = tuple(v.tolist())
        if key in seen:
            raise MeasurementError(
                source,
                f"data rows {seen[key]} and {k} (1-based, header not counted; file lines "
                f"{data[seen[key] - 1][0]} and {line}) are identical in every used column "
                f"({', '.join(columns)})",
            )
        seen[key] = k
        if has_quat and abs(norm - 1.0) > _UNIT_SLACK:
            v[n_act + 3 :] = quat / norm
        values[k - 1] = v

    required, why = min_poses, f"at least {min_poses} poses are required (min_poses={min_poses})"
    if n_parameters is not None:
        per = 6 if has_quat else 3
        needed = math.ceil(n_parameters / per)
        if needed > required:
            required = needed
        why = (
            f"{n_parameters} parameters need at least {required} poses "
            f"({per} equations per {'pose' if has_quat else 'position'} measurement)"
        )
    if len(data) < required:
        raise MeasurementError(source, f"the file has {len(data)} data row(s); {why}")

    quats = values[:, n_act + 3 :] if has_quat else None
    return Measurements(values[:, :n_act], values[:, n_act : n_act + 3], quats, source)


def _format_float(value: float) -> str:
    """Shortest text that reads back as exactly ``value`` (repr); -0.0 is written 0.0."""
    return repr(float(value) + 0.0)


def write_measurements(
    path: str | Path,
    meas: Measurements,
    *,
    force: bool = False,
    extra_columns: dict[str, np.ndarray] | None = None,
) -> Path:
    """Write measurements as CSV, in the format :func:`read_measurements` reads, exactly.

    Args:
        path: the output file; its folder must exist.
        meas: the measurements.
        force: overwrite an existing file.
        extra_columns: more columns, after the standard ones: name -> (m,) values (numbers are
            written with full precision, other values with ``str``). Names must not be standard
            column names (``q<k>``, ``x``, ``y``, ``z``, ``qx``.. ``qw``).

    Returns:
        The path written.

    Raises:
        OutputExistsError: the file exists and ``force`` is false.
        InvalidValueError: a bad extra column, or a path that cannot be written.
    """
    if not isinstance(meas, Measurements):
        raise InvalidValueError("meas", type(meas).__name__, "a Measurements instance")
    header = [f"q{i}" for i in range(1, meas.n_actuators + 1)] + list(POSITION_COLUMNS)
    blocks = [meas.actuators, meas.positions]
    if meas.quaternions is not None:
        header += list(QUATERNION_COLUMNS)
        blocks.append(meas.quaternions)
    cells = [[_format_float(v) for v in row] for row in np.hstack(blocks)]
    for name, values in (extra_columns or {}).items():
        reserved = name in POSITION_COLUMNS or name in QUATERNION_COLUMNS
        if (
            not isinstance(name, str)
            or not name
            or name != name.strip()
            or reserved
            or (_ACTUATOR_COLUMN.fullmatch(name))
        ):
            raise InvalidValueError(
                "extra column name",
                name,
                "a non-empty name without surrounding spaces, not q<k>, x, y, z, qx, qy, qz or qw",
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
    return _atomic_write(path, buffer.getvalue(), force)


def _atomic_write(path: str | Path, text: str, force: bool) -> Path:
    """Write text to a temporary file beside ``path``, then rename it onto ``path``.

    A reader never sees a half-written file, and a failure leaves the old file (if any) intact.
    """
    path = Path(path)
    if path.is_dir():
        raise InvalidValueError("path", str(path), "a file path (it is a folder)")
    if not path.parent.is_dir():
        raise InvalidValueError("path", str(path), f"a file in an existing folder ({path.parent})")
    if path.exists() and not force:
        raise OutputExistsError(str(path))
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        # os.open with mode 0o666 lets the umask decide the permissions, as open() would
        # (tempfile.mkstemp would leave the output readable by its owner only)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InvalidValueError("path", str(path), f"a writable location ({exc})") from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_json(path: str | Path, obj: object, *, force: bool = False) -> Path:
    """Write a JSON document (indented, NaN written as null) atomically; see :func:`write_urdf`."""
    return _atomic_write(path, to_json(obj) + "\n", force)


def to_json(obj: object) -> str:
    """JSON text of plain data with numpy values; non-finite floats become null."""

    def clean(value):
        if isinstance(value, dict):
            return {str(k): clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        if isinstance(value, np.ndarray):
            return clean(value.tolist())
        if isinstance(value, (np.floating, float)):
            return float(value) if math.isfinite(value) else None
        if isinstance(value, np.integer):
            return int(value)
        if isinstance(value, np.bool_):
            return bool(value)
        return value

    return json.dumps(clean(obj), indent=2, allow_nan=False)


def _parse_template(xml: str, source: str) -> tuple[list[str], ET.Element]:
    """Parse URDF text keeping comments: (comments before the root, root element)."""
    builder = ET.TreeBuilder(insert_comments=True)
    parser = ET.XMLPullParser(events=("start", "comment"), _parser=ET.XMLParser(target=builder))
    prolog: list[str] = []
    root = None
    try:
        parser.feed(xml)
        for event, element in parser.read_events():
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
        name, jtype = element.get("name"), element.get("type")
        parent_el, child_el = element.find("parent"), element.find("child")
        parent = None if parent_el is None else parent_el.get("link")
        child = None if child_el is None else child_el.get("link")
        children.add(child)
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
        name = link.get("name")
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
        name = element.get("name")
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
    "POSITION_COLUMNS",
    "QUATERNION_COLUMNS",
    "Measurements",
    "read_measurements",
    "to_json",
    "urdf_string",
    "write_json",
    "write_measurements",
    "write_urdf",
]
