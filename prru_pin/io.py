"""Measurement files (CSV) and URDF export of a nominal or calibrated model.

Measurement CSV: a header row of named columns, then one data row per measurement. Column order
is free and other columns are ignored.

- ``q1`` .. ``q{n_act}``: actuator positions [m or rad], in the order of
  ``ClosedLoopModel.actuated_joints``;
- the columns of one measurement kind (:mod:`prru_pin.measures`), in the device frame: ``x, y, z``
  [m] for one point (``position``); ``x, y, z, qx, qy, qz, qw`` for a pose (unit quaternion,
  scalar last). The kind is the registered one whose columns are all present (the most columns
  wins); a kind whose columns are only partly present is refused.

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
import math
import os
import re
import uuid
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._json import to_json
from .exceptions import InvalidValueError, MeasurementError, OutputExistsError, UrdfError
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

_ACTUATOR_COLUMN = re.compile(r"q(\d+)")
# A link's Pinocchio frame that is offset from its parent joint by more than this [m, rad] cannot
# be written: in a URDF, a link's frame is its parent joint's frame.
_FRAME_TOL = 1e-14
# The exported URDF must rebuild the model's placements to this [m, rad] (repr precision gives
# about 1e-16; rpy near pitch = +-pi/2 loses some digits).
_EXPORT_TOL = 1e-9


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


def _columns(
    header: list[str], clm: ClosedLoopModel, source: str
) -> tuple[dict[str, int], MeasurementKind]:
    """Map of used column names to their position, and the kind the file holds."""
    names = [c.strip() for c in header]
    index = _header_index(header, source)
    n_act = len(clm.actuated_joints)
    for name in index:
        match = _ACTUATOR_COLUMN.fullmatch(name)
        if match and not 1 <= int(match.group(1)) <= n_act:
            raise MeasurementError(
                source,
                f"column {name!r} has no actuator: the model has {n_act} actuated joints "
                f"(q1..q{n_act} = {', '.join(clm.actuated_joints)})",
            )
    actuators = [f"q{i}" for i in range(1, n_act + 1)]
    kind = detect_kind(list(index), source)
    missing = [c for c in actuators if c not in index]
    if kind is None:
        missing += missing_columns(list(index))
    if missing or kind is None:
        hint = ""
        if len(names) == 1 and any(sep in names[0] for sep in ";\t|"):
            hint = "; the header is a single column: the file must be comma-separated"
        raise MeasurementError(
            source,
            f"missing column(s) {', '.join(missing)}; the header has {names}; required: "
            f"{', '.join(actuators)} (actuators {', '.join(clm.actuated_joints)} [m or rad]) "
            f"and the columns of one measurement kind ({kinds_description()}){hint}",
        )
    return {c: index[c] for c in actuators + list(kind.columns)}, kind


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


def _check_options(min_poses: object, quaternion_tol: object, n_parameters: object) -> None:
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


def _parse_data(
    data: list[tuple[int, list[str]]],
    columns: dict[str, int],
    n_fields: int,
    clm: ClosedLoopModel,
    kind: MeasurementKind,
    quaternion_tol: float,
    source: str,
) -> np.ndarray:
    """(m, n_act + kind.width) values of the data rows, validated row by row."""
    n_act = len(clm.actuated_joints)
    limits = clm.actuator_limits.tolist()
    values = np.empty((len(data), len(columns)))
    seen: dict[tuple[float, ...], int] = {}
    for k, (line, row) in enumerate(data, start=1):
        where = _where(k, line)
        v = _parse_row(row, columns, n_fields, where, source)
        for j, (lower, upper) in enumerate(limits):
            value = float(v[j])
            if not lower <= value <= upper:
                raise MeasurementError(
                    source,
                    f"{where}, column 'q{j + 1}' (actuator {clm.actuated_joints[j]}): "
                    f"{value!r} is outside its limits [{lower!r}, {upper!r}]",
                )
        reading, problem = kind.check_row(v[n_act:], quaternion_tol)
        if problem is not None:
            raise MeasurementError(source, f"{where}: {problem}")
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
        values[k - 1, :n_act] = v[:n_act]
        values[k - 1, n_act:] = reading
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
            required row count to ``ceil(n_parameters / e)`` (``e`` = the kind's residual rows per
            measurement) and explains the requirement in the error message.

    Returns:
        The measurements, ``source`` the path, their kind from the columns.

    Raises:
        MeasurementError: missing, unreadable or empty file, no data rows, missing columns, only
            some of a kind's columns, a non-numeric, empty, NaN or inf value, a non-unit
            quaternion, an actuator outside its limits, two identical rows, or too few rows. Row
            numbers in the messages count data rows from 1 (header not counted).
        InvalidValueError: bad ``min_poses``, ``quaternion_tol`` or ``n_parameters``.
    """
    _check_options(min_poses, quaternion_tol, n_parameters)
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
    columns, kind = _columns(header, clm, source)
    if not data:
        raise MeasurementError(
            source, f"no data rows after the header {[c.strip() for c in header]}"
        )
    values = _parse_data(data, columns, len(header), clm, kind, quaternion_tol, source)
    required, why = min_poses, f"at least {min_poses} poses are required (min_poses={min_poses})"
    if n_parameters is not None:
        needed = math.ceil(n_parameters / kind.dim)
        required = max(required, needed)
        why = (
            f"{n_parameters} parameters need at least {required} poses "
            f"({kind.dim} equations per {kind.name} measurement)"
        )
    if len(data) < required:
        raise MeasurementError(source, f"the file has {len(data)} data row(s); {why}")
    n_act = len(clm.actuated_joints)
    return Measurements(values[:, :n_act], values[:, n_act:], kind, source)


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
            column names (``q<k>`` or a measurement kind's columns).

    Returns:
        The path written.

    Raises:
        OutputExistsError: the file exists and ``force`` is false.
        InvalidValueError: a bad extra column, or a path that cannot be written.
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
    "read_measurements",
    "urdf_string",
    "write_json",
    "write_measurements",
    "write_urdf",
]
